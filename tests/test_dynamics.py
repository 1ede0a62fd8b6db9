"""The paper's ODE (quadplan.flight.dynamics) against MuJoCo flying the same MJCF.

Both read the same compiled model, so agreement checks the MJCF's geometry and gears and our reading of
eq. (1)-(4); the perturbation tests show the comparison is tight enough to notice a wrong parameter.
"""

import dataclasses

import mujoco
import numpy as np
import pytest

from quadplan.flight import dynamics as dyn
from quadplan.flight.airframe import asset_path

POS_TOL = 1e-3  # m
ATT_TOL = np.radians(0.1)  # rad
T_END = 1.0  # s

PARAMS = dyn.QuadParams.from_model()


def _rk4_model() -> mujoco.MjModel:
    model = mujoco.MjModel.from_xml_path(str(asset_path()))
    # Semi-implicit Euler drifts by ~2.5 mm / 0.05 deg over 1 s here: compare like with like.
    model.opt.integrator = mujoco.mjtIntegrator.mjINT_RK4
    return model


def _profile(t: float) -> np.ndarray:
    """Rotor thrusts for a wrench that climbs, rolls, pitches and yaws (biased so yaw accumulates)."""
    mg = PARAMS.mass * PARAMS.gravity
    w = 2.0 * np.pi
    wrench = np.array(
        [
            mg * (1.05 + 0.05 * np.sin(w * 1.1 * t)),
            0.02 * np.sin(w * 1.3 * t) + 0.005,
            -0.015 * np.sin(w * 0.9 * t + 0.5),
            0.004 + 0.003 * np.cos(w * 1.7 * t),
        ]
    )
    return np.linalg.solve(PARAMS.allocation, wrench)


def _x0() -> np.ndarray:
    """Mid-air, tilted, moving and spinning, motors at hover: every term of eq. (1)-(4) is live."""
    x0 = np.zeros(dyn.N_STATE)
    x0[0:3] = [0.2, -0.1, 2.0]
    x0[3:6] = [0.1, -0.05, 0.3]
    x0[6:9] = [0.5, -0.2, 0.1]
    x0[9:12] = [0.3, -0.2, 1.0]
    x0[12:16] = PARAMS.hover_thrusts()
    return x0


def _attitude_error(q_a: np.ndarray, q_b: np.ndarray) -> float:
    """rad: angle of the rotation between two unit quaternions (w, x, y, z)."""
    rel = np.empty(4)
    neg = np.empty(4)
    mujoco.mju_negQuat(neg, q_a)
    mujoco.mju_mulQuat(rel, neg, q_b)
    return 2.0 * float(np.arctan2(np.linalg.norm(rel[1:]), abs(rel[0])))


@pytest.fixture(scope="module")
def mujoco_run():
    """MuJoCo states after each step of the profile (ctrl set once per step, held by mj_step)."""
    model = _rk4_model()
    data = mujoco.MjData(model)
    qpos, qvel, act = dyn.state_to_mujoco(_x0())
    data.qpos[:], data.qvel[:], data.act[:] = qpos, qvel, act
    dt = model.opt.timestep
    n = round(T_END / dt)
    qpos_log = np.empty((n, 7))
    for k in range(n):
        data.ctrl[:] = _profile(k * dt)
        mujoco.mj_step(model, data)
        assert not any(w.number for w in data.warning)
        qpos_log[k] = data.qpos
    return dt, qpos_log


def _errors(params: dyn.QuadParams, dt: float, qpos_log: np.ndarray) -> tuple[float, float]:
    traj = dyn.simulate(_profile, _x0(), T_END, dt, params)
    pos = np.max(np.linalg.norm(traj.x[1:, 0:3] - qpos_log[:, 0:3], axis=1))
    att = max(
        _attitude_error(dyn.quat_from_euler(x[3:6]), q[3:7])
        for x, q in zip(traj.x[1:], qpos_log, strict=True)
    )
    return float(pos), float(att)


def test_profile_is_a_manoeuvre_within_range(mujoco_run):
    dt, qpos_log = mujoco_run
    u = np.array([_profile(k * dt) for k in range(len(qpos_log))])
    lo, hi = PARAMS.thrust_range.T
    assert np.all(u > lo) and np.all(u < hi)
    euler = np.array([dyn.euler_from_quat(q[3:7]) for q in qpos_log])
    swing = np.degrees(euler.max(axis=0) - euler.min(axis=0))
    assert np.all(swing > 10.0), swing  # rolls, pitches and yaws by more than 10 deg each


def test_ode_matches_mujoco(mujoco_run):
    pos, att = _errors(PARAMS, *mujoco_run)
    print(f"max position error {pos * 1e3:.3g} mm, attitude error {np.degrees(att):.3g} deg")
    assert pos < POS_TOL
    assert att < ATT_TOL


def _scaled_inertia(p, i, f):
    inertia = p.inertia.copy()
    inertia[i, i] *= f
    return dataclasses.replace(p, inertia=inertia)


def _scaled_rows(p, rows, f):
    alloc = p.allocation.copy()
    alloc[rows] *= f
    return dataclasses.replace(p, allocation=alloc)


@pytest.mark.parametrize(
    "perturb",
    [
        pytest.param(lambda p: _scaled_inertia(p, 0, 1.1), id="Ixx*1.1"),
        pytest.param(lambda p: _scaled_inertia(p, 2, 1.1), id="Izz*1.1"),
        pytest.param(lambda p: _scaled_rows(p, slice(1, 3), 1.05), id="arm*1.05"),
        pytest.param(lambda p: _scaled_rows(p, 3, 1.1), id="moment_constant*1.1"),
        pytest.param(lambda p: dataclasses.replace(p, mass=p.mass * 1.01), id="mass*1.01"),
        pytest.param(lambda p: dataclasses.replace(p, time_constant=p.time_constant * 1.2), id="tau*1.2"),
    ],
)
def test_comparison_detects_a_wrong_parameter(mujoco_run, perturb):
    pos, att = _errors(perturb(PARAMS), *mujoco_run)
    assert pos > POS_TOL or att > ATT_TOL


def test_derivative_matches_mujoco_accelerations():
    """Instantaneous check of eq. (2)-(5) at random states: no integrator involved."""
    model = _rk4_model()
    data = mujoco.MjData(model)
    rng = np.random.default_rng(7)
    lo, hi = PARAMS.thrust_range.T
    h = 1e-6
    for _ in range(20):
        x = np.concatenate(
            (
                rng.uniform(-1, 1, 3),
                rng.uniform([-1.2, -1.2, -np.pi], [1.2, 1.2, np.pi]),
                rng.uniform(-2, 2, 3),
                rng.uniform(-4, 4, 3),
                rng.uniform(lo, hi),
            )
        )
        u = rng.uniform(lo, hi)
        xdot = dyn.derivative(x, u, PARAMS)
        data.qpos[:], data.qvel[:], data.act[:] = dyn.state_to_mujoco(x)
        data.ctrl[:] = u
        mujoco.mj_forward(model, data)
        np.testing.assert_allclose(xdot[6:9], data.qacc[0:3], atol=1e-9)
        np.testing.assert_allclose(xdot[9:12], data.qacc[3:6], atol=1e-9)
        np.testing.assert_allclose(xdot[12:16], data.act_dot, atol=1e-9)
        # Euler rates (eq. 2): rotate the quaternion by the body rates for a tiny time.
        qpos = data.qpos.copy()
        mujoco.mj_integratePos(model, qpos, data.qvel, h)
        np.testing.assert_allclose(
            (dyn.euler_from_quat(qpos[3:7]) - x[3:6]) / h, xdot[3:6], rtol=1e-4, atol=1e-4
        )


def test_euler_quaternion_conversions():
    rng = np.random.default_rng(3)
    for _ in range(50):
        euler = rng.uniform([-np.pi, -1.5, -np.pi], [np.pi, 1.5, np.pi])
        q = dyn.quat_from_euler(euler)
        ref = np.empty(4)
        mujoco.mju_euler2Quat(ref, euler, "XYZ")  # extrinsic x-y-z = intrinsic z-y'-x''
        np.testing.assert_allclose(q, ref, atol=1e-12)
        np.testing.assert_allclose(dyn.euler_from_quat(q), euler, atol=1e-9)
        mat = np.empty(9)
        mujoco.mju_quat2Mat(mat, q)
        np.testing.assert_allclose(dyn.rotation_matrix(euler), mat.reshape(3, 3), atol=1e-12)


def test_params_come_from_the_model():
    model = mujoco.MjModel.from_xml_path(str(asset_path()))
    model.body_inertia[1, 0] *= 2.0
    model.actuator_dynprm[0, 0] = 0.05
    p = dyn.QuadParams.from_model(model)
    assert p.inertia[0, 0] == pytest.approx(2.0 * PARAMS.inertia[0, 0])
    assert p.time_constant[0] == 0.05
    np.testing.assert_allclose(
        PARAMS.allocation @ PARAMS.hover_thrusts(), [PARAMS.mass * PARAMS.gravity, 0, 0, 0], atol=1e-12
    )


def test_simulate_holds_and_clamps_the_input():
    hi = PARAMS.thrust_range[:, 1]
    traj = dyn.simulate(lambda t: 2.0 * hi * (1.0 + t), _x0(), 0.01, 0.002)
    assert traj.x.shape == (6, dyn.N_STATE) and traj.u.shape == (5, 4)
    np.testing.assert_array_equal(traj.u, np.tile(hi, (5, 1)))
    with pytest.raises(ValueError):
        dyn.simulate(_profile, _x0(), 0.0101, 0.002)


def test_params_refuse_a_model_the_equations_cannot_represent():
    model = mujoco.MjModel.from_xml_path(str(asset_path()))
    sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "thrust1")
    model.site_quat[sid] = [np.cos(0.1), np.sin(0.1), 0.0, 0.0]  # rotor tilted about x
    with pytest.raises(ValueError, match="body z"):
        dyn.QuadParams.from_model(model)

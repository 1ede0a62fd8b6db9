"""The paper's nonlinear quadrotor model (§2, eq. 1-4, after Mahony et al.) as a reference ODE.

MuJoCo flies the airframe of assets/quadrotor.xml. This module integrates the textbook equations with
every parameter (mass, inertia, gravity, rotor positions, gears, motor time constant, thrust limits)
read from the same compiled model, never retyped, so that agreement between the two checks the MJCF
and our reading of the paper at once (tests/test_dynamics.py).

State ``x`` (16,), SI units, radians:

    x[0:3]    position of the centre of mass, world frame (x, y, z up)
    x[3:6]    Euler angles ZYX: roll phi, pitch theta, yaw psi;  R = Rz(psi) Ry(theta) Rx(phi)
    x[6:9]    linear velocity, world frame                         (the paper's k, l, m)
    x[9:12]   body rates p, q, r (body frame, as MuJoCo's free-joint qvel[3:6])
    x[12:16]  rotor thrusts T_i, N (MuJoCo's ``act``)

Input ``u`` (4,): commanded rotor thrusts, N (MuJoCo's ``ctrl``), clamped to the actuators' ctrlrange
as MuJoCo does.

Equations (ours, z up):

    (1) p_dot     = v
    (2) eul_dot   = W(phi, theta) omega                    (printed correctly in the paper)
    (3) v_dot     = R e3 (sum T_i) / m - g e3
    (4) omega_dot = I^-1 (tau - omega x I omega),    tau = A_tau T
    (5) T_dot     = (u - T) / tau_m                        (motor lag, not in the paper)

Corrections to the equations as printed, and deviations:

1. Eq. (3), z row: the paper has ``c_phi c_psi``; the third component of R e3 is ``c_phi c_theta``
   (standard model, and what any tilt-only attitude demands: yaw cannot change the vertical thrust).
2. Frames: the paper is z down (thrust along -z_b, gravity +g, hence its leading minus signs and the
   ``g - ...`` in the third row). We use MuJoCo's z up: thrust along +z_b and gravity -g e3. Rows 1-2
   then read ``+T/m (c_phi s_theta c_psi + s_phi s_psi)`` and ``+T/m (c_phi s_theta s_psi - s_phi c_psi)``.
3. Inputs: the paper writes eq. (4) in rotor speeds squared (thrust b w^2, lever d, yaw coefficient k).
   We take thrusts T_i = b w_i^2 as inputs and yaw moments k_m T_i, so b and k disappear into the
   allocation. The paper's w^2 combinations belong to one rotor numbering; ours comes from the MJCF's
   thrust-site positions and gears: with lever l = arm / sqrt(2) and k_m the moment constant,
       tau_x = l (T2 + T3 - T1 - T4)       (same combination as the paper's roll row)
       tau_y = l (T2 + T4 - T1 - T3)       (nose-down positive, y left)
       tau_z = k_m (T3 + T4 - T1 - T2)     (CW pair 3, 4 up yaws the craft CCW, +z)
   ``allocation`` is built from the compiled model, so the combinations above are checked, not assumed.
4. Gyroscopic terms: the printed signs, ``-(I_z - I_y)/I_x q r`` etc., agree with Euler's equations
   I omega_dot = tau - omega x I omega for a diagonal I; we evaluate the vector form, so an inertia with
   products (or a rotated principal frame in the MJCF) is handled too.
5. Motor lag (5) is added so the ODE sees the same rotor thrusts as MuJoCo's ``filter`` actuators, which
   integrate act_dot = (ctrl - act) / dynprm[0] inside the same integrator step.

Neglected, as in the MJCF: rotor inertia and gyroscopic precession of the rotors, rotor and body drag,
ground effect.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import mujoco
import numpy as np

from quadplan.flight.airframe import airframe_model

N_STATE = 16
N_ROTOR = 4


@dataclass(frozen=True)
class QuadParams:
    """Vehicle parameters as data, read from a compiled MJCF by :meth:`from_model`."""

    mass: float
    """kg: mass of the quadrotor body."""
    inertia: np.ndarray
    """(3, 3) kg m^2: inertia tensor about the centre of mass, body frame."""
    gravity: float
    """m/s^2: magnitude of gravity, which points along world -z."""
    allocation: np.ndarray
    """(4, 4): [collective thrust N; tau_x; tau_y; tau_z N m] = allocation @ rotor thrusts."""
    time_constant: np.ndarray
    """(4,) s: first-order motor lag of each rotor's thrust."""
    thrust_range: np.ndarray
    """(4, 2) N: each rotor's commanded thrust limits (the actuators' ctrlrange)."""

    @classmethod
    def from_model(cls, model: mujoco.MjModel | None = None, body: str = "quadrotor") -> QuadParams:
        """Read the parameters of ``body`` and the actuators on its sites from a compiled model.

        Refuses models the paper's equations cannot represent (thrust not along body z, centre of mass
        off the free joint's origin, actuators other than first-order filters with fixed gain), so a
        change to the MJCF fails loudly here instead of silently diverging from the ODE.
        """
        m = airframe_model() if model is None else model
        bid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, body)
        if bid < 0:
            raise ValueError(f"no body named {body!r}")
        com = m.body_ipos[bid]
        if np.linalg.norm(com) > 1e-12:
            raise ValueError(
                "centre of mass must sit at the body origin (free-joint velocity = COM velocity)"
            )
        g = np.asarray(m.opt.gravity, dtype=float)
        if np.linalg.norm(g[:2]) > 1e-12 or g[2] >= 0:
            raise ValueError("gravity must point along world -z")

        r_inertia = _quat_matrix(m.body_iquat[bid])
        inertia = r_inertia @ np.diag(m.body_inertia[bid]) @ r_inertia.T

        cols, taus, ranges = [], [], []
        for a in range(m.nu):
            if int(m.actuator_trntype[a]) != int(mujoco.mjtTrn.mjTRN_SITE):
                continue
            sid = m.actuator_trnid[a, 0]
            if m.site_bodyid[sid] != bid:
                continue
            if int(m.actuator_dyntype[a]) not in (
                int(mujoco.mjtDyn.mjDYN_FILTER),
                int(mujoco.mjtDyn.mjDYN_FILTEREXACT),
            ):
                raise ValueError(f"actuator {a}: expected a filter (motor lag)")
            fixed = int(m.actuator_gaintype[a]) == int(mujoco.mjtGain.mjGAIN_FIXED)
            if not fixed or int(m.actuator_biastype[a]) != int(mujoco.mjtBias.mjBIAS_NONE):
                raise ValueError(f"actuator {a}: expected fixed gain and no bias (force = gain * act)")
            gain = m.actuator_gainprm[a, 0]
            r_site = _quat_matrix(m.site_quat[sid])
            force = gain * r_site @ m.actuator_gear[a, :3]
            torque = gain * r_site @ m.actuator_gear[a, 3:] + np.cross(m.site_pos[sid] - com, force)
            if np.linalg.norm(force[:2]) > 1e-9 * np.linalg.norm(force):
                raise ValueError(f"actuator {a}: thrust must act along body z")
            cols.append(np.concatenate(([force[2]], torque)))
            taus.append(m.actuator_dynprm[a, 0])
            ranges.append(m.actuator_ctrlrange[a])
        if len(cols) != N_ROTOR:
            raise ValueError(f"expected {N_ROTOR} rotor actuators on {body!r}, found {len(cols)}")
        return cls(
            mass=float(m.body_mass[bid]),
            inertia=inertia,
            gravity=float(-g[2]),
            allocation=np.array(cols).T,
            time_constant=np.array(taus),
            thrust_range=np.array(ranges),
        )

    def hover_thrusts(self) -> np.ndarray:
        """(4,) N: rotor thrusts that balance gravity with zero torque."""
        return np.linalg.solve(self.allocation, [self.mass * self.gravity, 0.0, 0.0, 0.0])


@dataclass(frozen=True)
class Trajectory:
    """A fixed-step simulation: states at t[k], and the input held over [t[k], t[k+1])."""

    t: np.ndarray
    """(n+1,) s."""
    x: np.ndarray
    """(n+1, 16) states."""
    u: np.ndarray
    """(n, 4) N: commanded thrusts, after clamping to the thrust range."""


def rotation_matrix(euler: np.ndarray) -> np.ndarray:
    """Body-to-world rotation R = Rz(psi) Ry(theta) Rx(phi) for Euler angles (phi, theta, psi)."""
    phi, theta, psi = euler
    cf, sf = np.cos(phi), np.sin(phi)
    ct, st = np.cos(theta), np.sin(theta)
    cp, sp = np.cos(psi), np.sin(psi)
    return np.array(
        [
            [ct * cp, sf * st * cp - cf * sp, cf * st * cp + sf * sp],
            [ct * sp, sf * st * sp + cf * cp, cf * st * sp - sf * cp],
            [-st, sf * ct, cf * ct],
        ]
    )


def quat_from_euler(euler: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z, MuJoCo's order) of the ZYX Euler angles (phi, theta, psi)."""
    hf, ht, hp = 0.5 * np.asarray(euler, dtype=float)
    cf, sf = np.cos(hf), np.sin(hf)
    ct, st = np.cos(ht), np.sin(ht)
    cp, sp = np.cos(hp), np.sin(hp)
    # q = q_z(psi) * q_y(theta) * q_x(phi), multiplied out.
    return np.array(
        [
            cp * ct * cf + sp * st * sf,
            cp * ct * sf - sp * st * cf,
            cp * st * cf + sp * ct * sf,
            sp * ct * cf - cp * st * sf,
        ]
    )


def euler_from_quat(quat: np.ndarray) -> np.ndarray:
    """ZYX Euler angles (phi, theta, psi) of a quaternion (w, x, y, z); theta in [-pi/2, pi/2]."""
    w, x, y, z = np.asarray(quat, dtype=float) / np.linalg.norm(quat)
    phi = np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    theta = np.arcsin(np.clip(2.0 * (w * y - z * x), -1.0, 1.0))
    psi = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return np.array([phi, theta, psi])


def derivative(x: np.ndarray, u: np.ndarray, params: QuadParams) -> np.ndarray:
    """x_dot of eq. (1)-(5) for state x (16,) and commanded thrusts u (4,), already in range."""
    phi, theta, _ = x[3:6]
    omega = x[9:12]
    thrusts = x[12:16]
    wrench = params.allocation @ thrusts

    cf, sf = np.cos(phi), np.sin(phi)
    ct, tt = np.cos(theta), np.tan(theta)
    p, q, r = omega
    euler_dot = np.array([p + sf * tt * q + cf * tt * r, cf * q - sf * r, (sf * q + cf * r) / ct])

    accel = rotation_matrix(x[3:6])[:, 2] * (wrench[0] / params.mass)
    accel[2] -= params.gravity

    inertia = params.inertia
    omega_dot = np.linalg.solve(inertia, wrench[1:] - np.cross(omega, inertia @ omega))
    thrust_dot = (u - thrusts) / params.time_constant
    return np.concatenate((x[6:9], euler_dot, accel, omega_dot, thrust_dot))


def rk4_step(x: np.ndarray, u: np.ndarray, dt: float, params: QuadParams) -> np.ndarray:
    """One classical Runge-Kutta step with u held constant over the step (zero-order hold)."""
    k1 = derivative(x, u, params)
    k2 = derivative(x + 0.5 * dt * k1, u, params)
    k3 = derivative(x + 0.5 * dt * k2, u, params)
    k4 = derivative(x + dt * k3, u, params)
    return x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def simulate(
    thrust_profile: Callable[[float], np.ndarray],
    x0: np.ndarray,
    t_end: float,
    dt: float,
    params: QuadParams | None = None,
) -> Trajectory:
    """Integrate from x0 to t_end with fixed RK4 steps of dt.

    The profile is sampled once at the start of each step and held (clamped to the thrust range), as
    MuJoCo holds ``ctrl`` over a step; feeding both the same profile therefore gives both the same
    piecewise-constant input.
    """
    params = QuadParams.from_model() if params is None else params
    n = round(t_end / dt)
    if n < 1 or abs(n * dt - t_end) > 1e-9 * max(1.0, t_end):
        raise ValueError("t_end must be a positive whole number of steps dt")
    x0 = np.asarray(x0, dtype=float)
    if x0.shape != (N_STATE,):
        raise ValueError(f"x0 must have shape ({N_STATE},)")
    lo, hi = params.thrust_range[:, 0], params.thrust_range[:, 1]
    t = np.arange(n + 1) * dt
    xs = np.empty((n + 1, N_STATE))
    us = np.empty((n, N_ROTOR))
    xs[0] = x0
    for k in range(n):
        us[k] = np.clip(np.asarray(thrust_profile(t[k]), dtype=float), lo, hi)
        xs[k + 1] = rk4_step(xs[k], us[k], dt, params)
    return Trajectory(t=t, x=xs, u=us)


def state_from_mujoco(qpos: np.ndarray, qvel: np.ndarray, act: np.ndarray) -> np.ndarray:
    """16-state from a free joint's qpos (7: pos, quat wxyz), qvel (6: world lin, body ang) and act (4)."""
    return np.concatenate((qpos[:3], euler_from_quat(qpos[3:7]), qvel[:3], qvel[3:6], act[:4]))


def state_to_mujoco(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(qpos 7, qvel 6, act 4) of a 16-state, the inverse of :func:`state_from_mujoco`."""
    qpos = np.concatenate((x[:3], quat_from_euler(x[3:6])))
    return qpos, np.concatenate((x[6:9], x[9:12])), np.array(x[12:16], dtype=float)


def _quat_matrix(quat: np.ndarray) -> np.ndarray:
    mat = np.empty(9)
    mujoco.mju_quat2Mat(mat, np.asarray(quat, dtype=float))
    return mat.reshape(3, 3)

"""Cascaded quadrotor controller: position -> velocity -> acceleration -> attitude -> body rate -> mixer.

    outer loop (default 100 Hz)   position P -> velocity PI -> desired acceleration, tilt-limited
                                  -> collective thrust and desired attitude (thrust direction + yaw)
    inner loop (default 500 Hz)   quaternion attitude error -> desired body rates (P)
                                  -> rate PI on the gyro -> torques -> allocation -> rotor thrusts

The allocation matrix is derived from the compiled MuJoCo model (rotor site positions about the
centre of mass and the actuator gears), never typed by hand. Saturation is resolved with priority:
collective thrust first, then roll/pitch, then yaw (yaw is the cheapest axis to give up).

The inner loop runs at the physics rate, so it is written with plain floats: numpy's per-call
overhead on 3-vectors costs more than the arithmetic. The episode loop runs it through `stepper()`,
which uses the compiled twin in quadplan/flight/_fastctl.c when it was built (and the process's backend,
quadplan.kernels.BACKEND, is not python): the same operations in the same order, so the thrusts are
identical to the bit (tests/test_fastctl.py), at a fraction of the cost. Its parameters reach C as a
named structure (quadplan/flight/segment_layout.py). This module stays the reference and the documentation
of the controller.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import mujoco
import numpy as np

from quadplan import kernels
from quadplan.flight import segment_layout

try:  # the compiled fast path, built from quadplan/flight/_fastctl.c when a C compiler was at hand
    from quadplan.flight import _fastctl
except ImportError:  # pragma: no cover - depends on the installation
    _fastctl = None
if _fastctl is not None and (getattr(_fastctl, "LAYOUT_DIGEST", None) != segment_layout.DIGEST
                             or getattr(_fastctl, "LAYOUT", None) != segment_layout.layout()):  # pragma: no cover
    warnings.warn("quadplan.flight._fastctl was not built from this quadplan/flight/segment_layout.py: rebuild it "
                  "(pip install . or python setup.py build_ext --inplace); flying the Python reference",
                  RuntimeWarning, stacklevel=1)
    _fastctl = None

GRAVITY = 9.81


@dataclass(frozen=True)
class Gains:
    """Controller gains (SI units; 1/s for P gains on position/attitude)."""

    kp_xy: float = 1.6          # position -> velocity
    kp_z: float = 2.0
    kv_xy: float = 3.2          # velocity -> acceleration (PI)
    ki_xy: float = 0.4
    kv_z: float = 5.0
    ki_z: float = 5.0
    v_max_xy: float = 2.0       # m/s, velocity command limit in position mode
    v_max_z: float = 1.0        # m/s
    tilt_max: float = math.radians(30.0)  # rad, the tilt the airframe must never exceed
    tilt_margin: float = math.radians(1.0)  # rad, commanded tilt stays this far inside tilt_max to
    #                                         absorb the attitude loop's transient overshoot
    kq_rp: float = 8.0          # attitude error -> body rate
    kq_yaw: float = 3.0
    rate_max_rp: float = 6.0    # rad/s
    rate_max_yaw: float = 2.0
    kw_rp: float = 22.0         # body-rate PI (1/s, scaled by inertia)
    ki_w_rp: float = 8.0
    kw_yaw: float = 10.0
    ki_w_yaw: float = 2.0
    i_limit: float = 2.0        # anti-windup bound on each integral (in the integrand's units x s); the
    #                             horizontal velocity integrals have a wider one (Controller: wind hold)


@dataclass(frozen=True)
class Target:
    """A controller reference, with yaw `yaw` (rad) held throughout:

    - hold `position` (x, y) and altitude `z`;
    - fly `velocity` (vx, vy) and hold `z`, or with `vz` climb (or descend) at vz m/s instead;
    - a trajectory: `position` and `z` tracked with `velocity` (and `vz`) as velocity feed-forward and
      `acceleration` (ax, ay, az) as acceleration feed-forward.
    Velocities stay within the controller's v_max_xy and v_max_z."""

    z: float
    yaw: float = 0.0
    position: tuple[float, float] | None = None
    velocity: tuple[float, float] | None = None
    vz: float | None = None
    acceleration: tuple[float, float, float] | None = None

    def __post_init__(self):
        if self.position is None and self.velocity is None:
            raise ValueError("a Target has a position, a velocity or both (a trajectory)")
        if self.acceleration is not None and (self.position is None or self.velocity is None):
            raise ValueError("an acceleration feed-forward belongs to a trajectory (position and velocity)")

    @classmethod
    def heading(cls, theta: float, speed: float, z: float, yaw: float = 0.0) -> Target:
        """Heading mode: fly along `theta` (rad, 0 = +x, CCW) at `speed` m/s at altitude `z`."""
        return cls(z=z, yaw=yaw, velocity=(speed * math.cos(theta), speed * math.sin(theta)))


def wrap_angle(a: float) -> float:
    """Wrap to [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def allocation_matrix(model: mujoco.MjModel, body_id: int, actuator_ids) -> np.ndarray:
    """4 x n matrix mapping rotor thrusts to [collective thrust, tau_x, tau_y, tau_z] in the body frame.

    Read from the compiled model: each actuator's site position relative to the body's centre of
    mass, its force direction (gear[0:3], in the site frame = body frame) and its yaw moment
    (gear[5]). The controller therefore cannot disagree with the MJCF about arm length or spin.
    """
    com = model.body_ipos[body_id]
    cols = []
    for a in actuator_ids:
        site = model.actuator_trnid[a, 0]
        if model.site_bodyid[site] != body_id:
            raise ValueError("rotor site is not on the quadrotor body")
        r = model.site_pos[site] - com
        rot = np.empty(9)
        mujoco.mju_quat2Mat(rot, model.site_quat[site])
        rot = rot.reshape(3, 3)
        force = rot @ model.actuator_gear[a, 0:3]
        moment = rot @ model.actuator_gear[a, 3:6] + np.cross(r, force)
        cols.append([force[2], moment[0], moment[1], moment[2]])
    return np.array(cols).T


class Controller:
    """The cascaded controller for one quadrotor in one MuJoCo model.

    `update(pos, vel, quat, gyro, target)` is called every physics step; the outer loop runs every
    `physics_rate / outer_rate` calls and the inner loop every `physics_rate / inner_rate` calls, the
    rotor thrusts being held in between. Inputs: world position and linear velocity, body quaternion
    (w, x, y, z) and the gyro's body rates. Output: rotor thrusts (N), within the actuators' ctrlrange.
    """

    def __init__(self, model: mujoco.MjModel, body: str = "quadrotor", actuators=None,
                 gains: Gains | None = None, outer_rate: float = 100.0, inner_rate: float = 500.0,
                 mass: float | None = None):
        self.gains = gains or Gains()
        self.body_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, body)
        if self.body_id < 0:
            raise ValueError(f"no body {body!r} in the model")
        if actuators is None:
            actuators = [a for a in range(model.nu)
                         if model.site_bodyid[model.actuator_trnid[a, 0]] == self.body_id]
        self.actuator_ids = list(actuators)
        if len(self.actuator_ids) != 4:
            raise ValueError("the controller expects four rotor actuators")
        # The controller's belief about the vehicle; deliberately separate from the simulated plant
        # (tests change the plant's mass and check the integrators absorb it).
        self.mass = float(model.body_subtreemass[self.body_id] if mass is None else mass)
        self.inertia = tuple(float(v) for v in model.body_inertia[self.body_id])
        self.A = allocation_matrix(model, self.body_id, self.actuator_ids)
        self.A_inv = np.linalg.inv(self.A)
        lo_hi = model.actuator_ctrlrange[self.actuator_ids]
        if not (lo_hi == lo_hi[0]).all():
            raise ValueError("the mixer expects four identical rotors (one ctrlrange)")
        self._f_lo, self._f_hi = float(lo_hi[0, 0]), float(lo_hi[0, 1])
        # Rows of A^-1 as tuples: thrusts from (T, tx, ty, tz) in plain floats.
        self._ainv = tuple(tuple(float(v) for v in row) for row in self.A_inv)

        dt = float(model.opt.timestep)
        physics_rate = 1.0 / dt
        self.outer_every = max(1, round(physics_rate / outer_rate))
        self.inner_every = max(1, round(physics_rate / inner_rate))
        self.dt_outer = self.outer_every * dt
        self.dt_inner = self.inner_every * dt
        g = self.gains
        self._tan_tilt = math.tan(g.tilt_max - g.tilt_margin)
        # The wind hold. A steady push (a wind's drag) is held with zero error only by the horizontal
        # velocity integrals, so their bound is the integral that alone demands the largest horizontal
        # acceleration the tilt cone allows in level flight, g tan(tilt_max - tilt_margin) = 5.44 m/s^2
        # (13.6 m s with the default gains): a steady wind the airframe can hold at all is held in every
        # setpoint mode (windy's 3 m/s needs 1.56 m/s^2; measured, winds up to 5 m/s are held, and at
        # 5.5 m/s this airframe no longer settles its climb), and a larger integral could only wind up.
        # Anti-windup: while the cone clipped the last demand (a manoeuvre the airframe cannot follow)
        # they may not grow past i_limit, the calm-air bound, so calm flight, whose integrals stay far
        # inside i_limit, is unchanged to the bit.
        self._iv_limit_xy = max(g.i_limit, GRAVITY * self._tan_tilt / g.ki_xy) if g.ki_xy > 0.0 else g.i_limit
        self._inner_gains = (2.0 * g.kq_rp, 2.0 * g.kq_yaw, g.rate_max_rp, g.rate_max_yaw, g.kw_rp, g.ki_w_rp,
                             g.kw_yaw, g.ki_w_yaw, g.i_limit)
        self.reset()

    def reset(self) -> None:
        self._tick = 0
        self._iv = [0.0, 0.0, 0.0]       # velocity-error integrals (x, y, z)
        self._clipped = False            # the tilt cone clipped the last outer update's demand
        self._iw = [0.0, 0.0, 0.0]       # body-rate-error integrals
        self._qd = (1.0, 0.0, 0.0, 0.0)  # desired attitude
        self._thrust = self.mass * GRAVITY
        self._cmd = [0.0, 0.0, 0.0, 0.0]
        self.last_acc = (0.0, 0.0, 0.0)      # desired acceleration of the last outer update (for logs)
        self.last_vel_sp = (0.0, 0.0, 0.0)   # velocity setpoint of the last outer update

    @property
    def attitude_setpoint(self) -> tuple[float, float, float, float]:
        return self._qd

    # ---------------------------------------------------------------- outer loop
    def _outer(self, pos, vel, quat, target: Target) -> None:
        g = self.gains
        if target.position is not None:
            vx = g.kp_xy * (target.position[0] - pos[0])
            vy = g.kp_xy * (target.position[1] - pos[1])
            if target.velocity is not None:      # a trajectory: its velocity is the feed-forward
                vx, vy = vx + target.velocity[0], vy + target.velocity[1]
            n = math.sqrt(vx * vx + vy * vy)   # not math.hypot: the compiled path must match to the bit
            if n > g.v_max_xy:
                vx, vy = vx * g.v_max_xy / n, vy * g.v_max_xy / n
        else:
            vx, vy = target.velocity
        if target.vz is None:
            vz = g.kp_z * (target.z - pos[2])
        elif target.position is None:           # climb mode
            vz = target.vz
        else:                                   # a trajectory's climb feed-forward
            vz = g.kp_z * (target.z - pos[2]) + target.vz
        vz = min(max(vz, -g.v_max_z), g.v_max_z)

        dt = self.dt_outer
        ex, ey, ez = vx - vel[0], vy - vel[1], vz - vel[2]
        iv = self._iv
        lim = g.i_limit
        if self._clipped:              # the wind hold's anti-windup (see __init__)
            lx, ly = max(lim, abs(iv[0])), max(lim, abs(iv[1]))
        else:
            lx = ly = self._iv_limit_xy
        iv[0] = min(max(iv[0] + ex * dt, -lx), lx)
        iv[1] = min(max(iv[1] + ey * dt, -ly), ly)
        iv[2] = min(max(iv[2] + ez * dt, -lim), lim)
        ax = g.kv_xy * ex + g.ki_xy * iv[0]
        ay = g.kv_xy * ey + g.ki_xy * iv[1]
        az = g.kv_z * ez + g.ki_z * iv[2]
        if target.acceleration is not None:
            ax, ay, az = ax + target.acceleration[0], ay + target.acceleration[1], az + target.acceleration[2]

        # Tilt limit: keep the vertical demand, shrink the horizontal part to fit the cone.
        fz = max(az + GRAVITY, 0.2 * GRAVITY)
        a_xy_max = fz * self._tan_tilt
        n = math.sqrt(ax * ax + ay * ay)
        self._clipped = n > a_xy_max
        if self._clipped:
            ax, ay = ax * a_xy_max / n, ay * a_xy_max / n
        self.last_acc = (ax, ay, fz - GRAVITY)
        self.last_vel_sp = (vx, vy, vz)

        # Desired body z along the thrust vector; collective = its projection on the current body z.
        fn = math.sqrt(ax * ax + ay * ay + fz * fz)
        b3 = (ax / fn, ay / fn, fz / fn)
        w, x, y, z = quat
        body_z = (2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y))
        self._thrust = self.mass * max(fn * (b3[0] * body_z[0] + b3[1] * body_z[1] + b3[2] * body_z[2]), 0.0)
        self._qd = _attitude_from_thrust_and_yaw(b3, target.yaw)

    # ---------------------------------------------------------------- inner loop
    def _inner(self, quat, gyro) -> None:
        kq_rp, kq_yaw, rr, ry, kw_rp, ki_rp, kw_yaw, ki_yaw, lim = self._inner_gains
        # Attitude error q_e = q^-1 * q_d, taken the short way (w >= 0) so that a yaw setpoint
        # across +-180 deg turns through the smaller angle.
        w, x, y, z = quat
        dw, dx, dy, dz = self._qd
        ew = w * dw + x * dx + y * dy + z * dz
        ex = w * dx - x * dw - y * dz + z * dy
        ey = w * dy + x * dz - y * dw - z * dx
        ez = w * dz - x * dy + y * dx - z * dw
        if ew < 0.0:
            ex, ey, ez = -ex, -ey, -ez
        wx = _clip(kq_rp * ex, rr)
        wy = _clip(kq_rp * ey, rr)
        wz = _clip(kq_yaw * ez, ry)

        p, q, r = gyro
        ix, iy, iz = self.inertia
        dt = self.dt_inner
        iw = self._iw
        e0, e1, e2 = wx - p, wy - q, wz - r
        i0 = iw[0] = _clip(iw[0] + e0 * dt, lim)
        i1 = iw[1] = _clip(iw[1] + e1 * dt, lim)
        i2 = iw[2] = _clip(iw[2] + e2 * dt, lim)
        # Rate PI scaled by inertia, plus the gyroscopic term w x Jw.
        tx = ix * (kw_rp * e0 + ki_rp * i0) + (iz - iy) * q * r
        ty = iy * (kw_rp * e1 + ki_rp * i1) + (ix - iz) * p * r
        tz = iz * (kw_yaw * e2 + ki_yaw * i2) + (iy - ix) * p * q
        self._cmd = self._mix(self._thrust, tx, ty, tz)

    def _mix(self, thrust: float, tx: float, ty: float, tz: float) -> list[float]:
        """Rotor thrusts for (T, tau) within [f_min, f_max]: thrust, then roll/pitch, then yaw.

        Unrolled for four rotors: this runs at the physics rate."""
        (c00, c01, c02, c03), (c10, c11, c12, c13), (c20, c21, c22, c23), (c30, c31, c32, c33) = self._ainv
        lo, hi = self._f_lo, self._f_hi
        thrust = min(max(thrust, 4.0 * lo), 4.0 * hi)
        b0, b1, b2, b3 = c00 * thrust, c10 * thrust, c20 * thrust, c30 * thrust
        d0, d1, d2, d3 = c01 * tx + c02 * ty, c11 * tx + c12 * ty, c21 * tx + c22 * ty, c31 * tx + c32 * ty
        e0, e1, e2, e3 = c03 * tz, c13 * tz, c23 * tz, c33 * tz
        f0, f1, f2, f3 = b0 + d0 + e0, b1 + d1 + e1, b2 + d2 + e2, b3 + d3 + e3
        if lo <= f0 <= hi and lo <= f1 <= hi and lo <= f2 <= hi and lo <= f3 <= hi:
            return [f0, f1, f2, f3]          # nothing saturates: the common case, no priorities needed
        k = _fit(b0, b1, b2, b3, d0, d1, d2, d3, lo, hi)
        b0, b1, b2, b3 = b0 + k * d0, b1 + k * d1, b2 + k * d2, b3 + k * d3
        d0, d1, d2, d3 = e0, e1, e2, e3
        k = _fit(b0, b1, b2, b3, d0, d1, d2, d3, lo, hi)
        return [min(max(b0 + k * d0, lo), hi), min(max(b1 + k * d1, lo), hi),
                min(max(b2 + k * d2, lo), hi), min(max(b3 + k * d3, lo), hi)]

    # ---------------------------------------------------------------- entry point
    def update(self, pos, vel, quat, gyro, target: Target) -> list[float]:
        """One physics step; returns the four rotor thrusts (N). Inputs may be numpy arrays or lists
        of floats (faster: numpy scalars are slow in plain arithmetic)."""
        if self._tick % self.outer_every == 0:
            self._outer(pos, vel, quat, target)
        if self._tick % self.inner_every == 0:
            self._inner(quat, gyro)
        self._tick += 1
        return self._cmd


    # ---------------------------------------------------------------- bound to one MjData
    def stepper(self, data: mujoco.MjData, qpos_adr: int, qvel_adr: int, quat_adr: int, gyro_adr: int,
                ctrl_adr: int, compiled: bool | None = None):
        """This controller bound to `data`: `set_target(target)` when the target changes, `step()`
        every physics step (reads the state from qpos/qvel/sensordata, writes the thrusts into ctrl).

        The compiled stepper (quadplan/flight/_fastctl.c) repeats this module's arithmetic to the bit and
        costs a fraction of the Python one. `compiled=None` (the episode's choice) follows the
        process's backend: the compiled stepper when it was built, unless quadplan.kernels.BACKEND is
        python. True requires it and False refuses it: for the tests that fly both in one process.
        Starts from this controller's current state only when that is the reset state.
        """
        if compiled is None:
            compiled = compiled_flight()
        if not compiled:
            return _PyStepper(self, data, qpos_adr, qvel_adr, quat_adr, gyro_adr, ctrl_adr)
        if _fastctl is None:
            raise RuntimeError("quadplan.flight._fastctl was not built (no C compiler at install time?)")
        g = self.gains
        kq2_rp, kq2_yaw, rate_max_rp, rate_max_yaw, kw_rp, ki_w_rp, kw_yaw, ki_w_yaw, i_limit = self._inner_gains
        params = segment_layout.pack(
            segment_layout.StepperParams, qpos_adr=qpos_adr, qvel_adr=qvel_adr, quat_adr=quat_adr,
            gyro_adr=gyro_adr, ctrl_adr=ctrl_adr, outer_every=self.outer_every, inner_every=self.inner_every,
            dt_outer=self.dt_outer, dt_inner=self.dt_inner, mass=self.mass, inertia=self.inertia, f_lo=self._f_lo,
            f_hi=self._f_hi, ainv=[v for row in self._ainv for v in row], kp_xy=g.kp_xy, kp_z=g.kp_z,
            kv_xy=g.kv_xy, ki_xy=g.ki_xy, kv_z=g.kv_z, ki_z=g.ki_z, v_max_xy=g.v_max_xy, v_max_z=g.v_max_z,
            tan_tilt=self._tan_tilt, kq2_rp=kq2_rp, kq2_yaw=kq2_yaw, rate_max_rp=rate_max_rp,
            rate_max_yaw=rate_max_yaw, kw_rp=kw_rp, ki_w_rp=ki_w_rp, kw_yaw=kw_yaw, ki_w_yaw=ki_w_yaw,
            i_limit=i_limit, i_limit_xy=self._iv_limit_xy, hover_thrust=self.mass * GRAVITY)
        return _fastctl.Stepper(data.qpos, data.qvel, data.sensordata, data.ctrl, params)


class _PyStepper:
    """The pure-Python stepper: the reference the compiled one is tested against."""

    def __init__(self, ctl: Controller, data, qa: int, va: int, quat_adr: int, gyro_adr: int, ctrl0: int):
        self._ctl, self._target = ctl, None
        self._qpos, self._qvel, self._sens, self._ctrl = data.qpos, data.qvel, data.sensordata, data.ctrl
        self._adr = (qa, va, quat_adr, gyro_adr, ctrl0)

    def set_target(self, target: Target) -> None:
        self._target = target

    def step(self) -> None:
        qa, va, qu, gy, c0 = self._adr
        s = self._sens
        self._ctrl[c0:c0 + 4] = self._ctl.update(self._qpos[qa:qa + 3].tolist(), self._qvel[va:va + 3].tolist(),
                                                 s[qu:qu + 4].tolist(), s[gy:gy + 3].tolist(), self._target)

    @property
    def attitude_setpoint(self):
        return self._ctl.attitude_setpoint

    @property
    def last_vel_sp(self):
        return self._ctl.last_vel_sp


def compiled_flight() -> bool:
    """Whether this process flies the compiled stepper (and, where it is bound, the compiled segment):
    quadplan.kernels.BACKEND, the one switch (QUADPLAN_BACKEND, QUADPLAN_PURE_PYTHON=1 = python),
    is not python and quadplan.flight._fastctl was built."""
    return _fastctl is not None and kernels.BACKEND != "python"


def _clip(v: float, limit: float) -> float:
    """v clamped to [-limit, limit]."""
    return limit if v > limit else (-limit if v < -limit else v)


def _fit(b0, b1, b2, b3, d0, d1, d2, d3, lo: float, hi: float) -> float:
    """Largest k in [0, 1] with lo <= b_i + k * d_i <= hi for the four rotors (b_i feasible)."""
    k = 1.0
    for b, d in ((b0, d0), (b1, d1), (b2, d2), (b3, d3)):
        if d > 1e-12:
            k = min(k, (hi - b) / d)
        elif d < -1e-12:
            k = min(k, (lo - b) / d)
    return max(k, 0.0)


def _attitude_from_thrust_and_yaw(b3, yaw: float) -> tuple[float, float, float, float]:
    """Quaternion (w, x, y, z) whose body z is `b3` and whose heading is `yaw`."""
    cx, cy = math.cos(yaw), math.sin(yaw)
    # b2 = b3 x (cos yaw, sin yaw, 0), normalised; b1 = b2 x b3.
    b2 = (-b3[2] * cy, b3[2] * cx, b3[0] * cy - b3[1] * cx)
    n = math.sqrt(b2[0] * b2[0] + b2[1] * b2[1] + b2[2] * b2[2])   # not ** 2 (libm pow): C squares by multiplying
    b2 = (b2[0] / n, b2[1] / n, b2[2] / n)
    b1 = (b2[1] * b3[2] - b2[2] * b3[1], b2[2] * b3[0] - b2[0] * b3[2], b2[0] * b3[1] - b2[1] * b3[0])
    # Rotation matrix with columns b1, b2, b3 -> quaternion (Shepperd's method).
    m00, m01, m02 = b1[0], b2[0], b3[0]
    m10, m11, m12 = b1[1], b2[1], b3[1]
    m20, m21, m22 = b1[2], b2[2], b3[2]
    tr = m00 + m11 + m22
    if tr > 0.0:
        s = math.sqrt(tr + 1.0) * 2.0
        q = (0.25 * s, (m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s)
    elif m00 > m11 and m00 > m22:
        s = math.sqrt(1.0 + m00 - m11 - m22) * 2.0
        q = ((m21 - m12) / s, 0.25 * s, (m01 + m10) / s, (m02 + m20) / s)
    elif m11 > m22:
        s = math.sqrt(1.0 + m11 - m00 - m22) * 2.0
        q = ((m02 - m20) / s, (m01 + m10) / s, 0.25 * s, (m12 + m21) / s)
    else:
        s = math.sqrt(1.0 + m22 - m00 - m11) * 2.0
        q = ((m10 - m01) / s, (m02 + m20) / s, (m12 + m21) / s, 0.25 * s)
    return q if q[0] >= 0.0 else (-q[0], -q[1], -q[2], -q[3])


def tilt_of(quat) -> float:
    """Angle (rad) between the body z axis and the world z axis."""
    _, x, y, _ = quat
    return math.acos(min(max(1.0 - 2.0 * (x * x + y * y), -1.0), 1.0))


def yaw_of(quat) -> float:
    """Heading (rad) of the body x axis projected on the horizontal plane."""
    w, x, y, z = quat
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))

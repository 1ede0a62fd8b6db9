"""Closed-loop response of the cascaded controller, flown in MuJoCo through the four rotor actuators.

Every case starts from the `hover` keyframe of assets/scene.xml (1 m altitude) and measures:

* position step of 2 m in x: rise time (10-90 %), overshoot, settling time to within 5 cm and to
  within 2 % of the step, peak altitude error, peak tilt;
* heading mode at 1 m/s along +x: time to first reach 95 % of the speed, time after which the speed
  stays within 5 %, speed overshoot, peak altitude error;
* heading reversal (0 -> 180 deg at 1 m/s): altitude loss, time until the reversed along-track speed
  stays within 5 %;
* climb and descent steps of 1 m (a 3-D position setpoint): rise time, overshoot, settling time to
  within 5 cm and 2 % of the step, peak climb rate (the controller limits it to v_max_z), horizontal drift;
* climb mode (a 3-D velocity setpoint, vz = 0.8 m/s with zero horizontal velocity): time to 95 % of
  the rate, rate error once settled;
* yaw step 170 -> -170 deg: direction and amount turned (the short way is +20 deg), settling time;
* plant 30 % heavier than the controller believes: worst altitude error after 3 s;
* over-aggressive commands (position 100 m away, velocity 10 m/s): peak tilt against Gains().tilt_max;
* steady wind of 3 m/s (the `windy` condition's, through MuJoCo's ellipsoid fluid model as the worlds
  have it): downwind offset of the position hold after 10 s and 55 s, then the drift over 20 s of a
  zero-velocity setpoint (the wind hold).

Prints a table, writes controller_response.json and controller_response.png to --out.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import matplotlib
import mujoco
import numpy as np

from quadplan.flight.airframe import asset_path
from quadplan.flight.control import Controller, Gains, Target, tilt_of, wrap_angle, yaw_of

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

Z0 = 1.0          # m, hover altitude of the keyframe and of every target
STEP_X = 2.0      # m
STEP_Z = 1.0      # m, the climb and descent steps
CLIMB = 0.8       # m/s, the climb mode's rate
T_PRE = 6.0       # s: the descent step starts from STEP_Z above Z0, held this long
SPEED = 1.0       # m/s, heading-mode speed
T_REVERSE = 3.0   # s, when the heading reverses
T_YAW = 1.0       # s, when the yaw setpoint steps
T_HEADING = 5.0   # s, duration of the heading-mode run
YAW_A, YAW_B = math.radians(170.0), math.radians(-170.0)
WIND = 3.0        # m/s along +x, the `windy` condition's
T_STILL = 55.0    # s of position hold in the wind before the zero-velocity setpoint (the integral settles)


def fly(target_fn, duration, mass_scale=1.0, yaw0=0.0, wind=0.0):
    """Fly from the hover keyframe; returns a dict of time series (index 0 = initial state)."""
    spec = mujoco.MjSpec.from_file(str(asset_path("scene.xml")))
    if wind:                             # as quadplan.worlds.world.compose_mjcf writes a windy world
        spec.option.wind, spec.option.density, spec.option.viscosity = [wind, 0.0, 0.0], 1.2, 1.8e-5
        spec.geom("collision").fluid_ellipsoid = 1
    m = spec.compile()
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key("hover").id)
    d.qpos[3:7] = (math.cos(yaw0 / 2), 0.0, 0.0, math.sin(yaw0 / 2))
    mujoco.mj_forward(m, d)
    ctl = Controller(m)  # built before the mass change: it believes the nominal mass
    m.body_mass[m.body("quadrotor").id] *= mass_scale
    gyro = m.sensor("body_gyro").adr[0]

    def sample():
        q = d.qpos[3:7]
        return (d.time, *d.qpos[0:3], *d.qvel[0:3], tilt_of(q), yaw_of(q))

    rows = [sample()]
    for _ in range(round(duration / m.opt.timestep)):
        d.ctrl[:] = ctl.update(d.qpos[0:3], d.qvel[0:3], d.qpos[3:7], d.sensordata[gyro:gyro + 3],
                               target_fn(d.time))
        mujoco.mj_step(m, d)
        rows.append(sample())
    if any(w.number for w in d.warning):
        raise RuntimeError("MuJoCo raised a simulation warning")
    a = np.array(rows)
    log = dict(zip(("t", "x", "y", "z", "vx", "vy", "vz", "tilt", "yaw"), a.T, strict=True))
    log["speed"] = np.hypot(log["vx"], log["vy"])
    return log


def first_reach(t, y, level, t0=0.0):
    """First time (s, after t0) at which y >= level; nan if never."""
    idx = np.nonzero((t >= t0) & (y >= level))[0]
    return float(t[idx[0]] - t0) if idx.size else math.nan


def settling(t, err, tol, t0=0.0):
    """Time (s, after t0) after which |err| stays <= tol; nan if still outside at the end."""
    after = t >= t0
    outside = np.nonzero(after & (np.abs(err) > tol))[0]
    if outside.size == 0:
        return 0.0
    if outside[-1] == len(t) - 1:
        return math.nan
    return float(t[outside[-1] + 1] - t0)


def position_step():
    log = fly(lambda t: Target(z=Z0, position=(STEP_X, 0.0)), 8.0)
    t, x = log["t"], log["x"]
    e = x - STEP_X
    res = {
        "rise_time_s": first_reach(t, x, 0.9 * STEP_X) - first_reach(t, x, 0.1 * STEP_X),
        "overshoot_pct": 100.0 * max(x.max() - STEP_X, 0.0) / STEP_X,
        "settling_5cm_s": settling(t, e, 0.05),
        "settling_2pct_s": settling(t, e, 0.02 * STEP_X),
        "peak_altitude_error_m": float(np.abs(log["z"] - Z0).max()),
        "peak_tilt_deg": math.degrees(log["tilt"].max()),
    }
    return res, log


def altitude_step(dz: float):
    """A 3-D position setpoint dz above (or below) the altitude the quad holds, as `Setpoint(position=(x,
    y, z))` becomes in the episode loop. A descent first climbs dz and holds there for T_PRE s."""
    t0 = 0.0 if dz > 0 else T_PRE
    z0 = Z0 if dz > 0 else Z0 - dz
    target = z0 + dz
    log = fly(lambda t: Target(z=target if t >= t0 else z0, position=(0.0, 0.0)), t0 + 6.0)
    after = log["t"] >= t0
    t, z = log["t"][after] - t0, log["z"][after]
    rise = (z - z0) / dz                       # 0 -> 1 whichever the direction
    res = {
        "rise_time_s": first_reach(t, rise, 0.9) - first_reach(t, rise, 0.1),
        "overshoot_pct": 100.0 * max(rise.max() - 1.0, 0.0),
        "settling_5cm_s": settling(t, z - target, 0.05),
        "settling_2pct_s": settling(t, z - target, 0.02 * abs(dz)),
        "peak_climb_rate_m_s": float(np.abs(log["vz"][after]).max()),
        "peak_horizontal_drift_m": float(np.hypot(log["x"], log["y"]).max()),
    }
    return res, {"t": t, "z": z}


def climb_mode():
    """A 3-D velocity setpoint: climb at CLIMB m/s, hold the horizontal position still."""
    log = fly(lambda t: Target(z=Z0, velocity=(0.0, 0.0), vz=CLIMB), 3.0)
    t, vz = log["t"], log["vz"]
    settle = settling(t, vz - CLIMB, 0.05 * CLIMB)
    res = {"time_to_95pct_s": first_reach(t, vz, 0.95 * CLIMB),
           "settling_5pct_s": settle,
           "rate_error_after_settling_m_s": float(np.abs(vz[t >= settle] - CLIMB).max()) if not math.isnan(settle)
           else math.nan}
    return res, log


def heading_mode():
    log = fly(lambda t: Target.heading(0.0, SPEED, Z0), T_HEADING)
    t, s = log["t"], log["speed"]
    res = {
        "time_to_95pct_s": first_reach(t, s, 0.95 * SPEED),
        "settling_5pct_s": settling(t, s - SPEED, 0.05 * SPEED),
        "speed_overshoot_pct": 100.0 * max(s.max() - SPEED, 0.0) / SPEED,
        "peak_altitude_error_m": float(np.abs(log["z"] - Z0).max()),
        "speed_at_end_m_s": float(s[-1]),
    }
    return res, log


def heading_reversal():
    log = fly(lambda t: Target.heading(0.0 if t < T_REVERSE else math.pi, SPEED, Z0), T_REVERSE + 5.0)
    t = log["t"]
    after = t >= T_REVERSE
    along = -log["vx"]  # speed along the reversed heading (180 deg = -x)
    res = {
        "altitude_loss_m": float(max(Z0 - log["z"][after].min(), 0.0)),
        "peak_altitude_error_m": float(np.abs(log["z"][after] - Z0).max()),
        "time_to_reversed_speed_within_5pct_s": settling(t, along - SPEED, 0.05 * SPEED, T_REVERSE),
        "peak_cross_track_speed_m_s": float(np.abs(log["vy"][after]).max()),
    }
    return res, log


def yaw_step():
    log = fly(lambda t: Target(z=Z0, position=(0.0, 0.0), yaw=YAW_A if t < T_YAW else YAW_B), 5.0,
              yaw0=YAW_A)
    t = log["t"]
    log["yaw_unwrapped"] = np.unwrap(log["yaw"])
    after = t >= T_YAW
    yu = log["yaw_unwrapped"][after]
    turned = math.degrees(yu[-1] - yu[0])
    step = abs(math.degrees(wrap_angle(YAW_B - YAW_A)))
    err = np.array([wrap_angle(y - YAW_B) for y in log["yaw"]])
    res = {
        "direction": "CCW (+, short way)" if turned > 0 else "CW (-, long way)",
        "turned_deg": turned,
        "largest_swing_against_turn_deg": math.degrees(max(-np.diff(yu).min(initial=0.0), 0.0)),
        "overshoot_deg": max(math.degrees((yu - yu[0]).max()) - step, 0.0),
        "settling_2pct_s": settling(t, err, math.radians(0.02 * step), T_YAW),
        "settling_1deg_s": settling(t, err, math.radians(1.0), T_YAW),
        "final_error_deg": math.degrees(err[-1]),
    }
    return res, log


def heavy_plant():
    log = fly(lambda t: Target(z=Z0, position=(0.0, 0.0)), 6.0, mass_scale=1.3)
    e = np.abs(log["z"] - Z0)
    late = log["t"] >= 3.0
    res = {
        "peak_altitude_error_m": float(e.max()),
        "max_altitude_error_after_3s_m": float(e[late].max()),
        "final_altitude_error_m": float(e[-1]),
    }
    return res, log


def aggressive():
    tilt_max = math.degrees(Gains().tilt_max)
    d = 100.0 / math.sqrt(2.0)
    cases = {"position_100m": Target(z=Z0, position=(d, d)),
             "velocity_10m_s": Target.heading(math.radians(-30.0), 10.0, Z0)}
    res = {"tilt_max_deg": tilt_max}
    for name, target in cases.items():
        log = fly(lambda t, target=target: target, 5.0)
        peak = math.degrees(log["tilt"].max())
        res[name] = {"peak_tilt_deg": peak, "margin_to_limit_deg": tilt_max - peak,
                     "within_limit": bool(peak <= tilt_max),
                     "peak_altitude_error_m": float(np.abs(log["z"] - Z0).max())}
    return res, None


def wind_hold():
    log = fly(lambda t: Target(z=Z0, position=(0.0, 0.0)) if t < T_STILL else Target(z=Z0, velocity=(0.0, 0.0)),
              T_STILL + 20.0, wind=WIND)
    t, x, y = log["t"], log["x"], log["y"]
    still = t >= T_STILL
    moved = np.hypot(x[still] - x[still][0], y[still] - y[still][0])
    res = {"offset_after_10s_m": float(x[np.searchsorted(t, 10.0)]),
           "offset_after_55s_m": float(x[np.searchsorted(t, T_STILL)]),
           "zero_velocity_drift_20s_m": float(moved.max())}
    return res, None


def print_table(results):
    rows = []

    def add(case, metric, value, unit=""):
        v = value if isinstance(value, str) else ("n/a" if math.isnan(value) else f"{value:.3f}")
        rows.append((case, metric, v, unit))

    r = results["position_step_2m"]
    add("2 m step in x", "rise time 10-90 %", r["rise_time_s"], "s")
    add("", "overshoot", r["overshoot_pct"], "%")
    add("", "settling time, 5 cm", r["settling_5cm_s"], "s")
    add("", "settling time, 2 % (4 cm)", r["settling_2pct_s"], "s")
    add("", "peak altitude error", r["peak_altitude_error_m"], "m")
    add("", "peak tilt", r["peak_tilt_deg"], "deg")
    r = results["heading_mode_1m_s"]
    add("heading 1 m/s", "time to 95 % speed", r["time_to_95pct_s"], "s")
    add("", "time to stay within 5 %", r["settling_5pct_s"], "s")
    add("", "speed overshoot", r["speed_overshoot_pct"], "%")
    add("", "peak altitude error", r["peak_altitude_error_m"], "m")
    add("", f"speed at t = {T_HEADING:.0f} s", r["speed_at_end_m_s"], "m/s")
    r = results["heading_reversal_180deg"]
    add("180 deg reversal", "altitude loss", r["altitude_loss_m"], "m")
    add("", "reversed speed within 5 % after", r["time_to_reversed_speed_within_5pct_s"], "s")
    add("", "peak cross-track speed", r["peak_cross_track_speed_m_s"], "m/s")
    for key, label in (("climb_step_1m", "1 m climb step"), ("descent_step_1m", "1 m descent step")):
        r = results[key]
        add(label, "rise time 10-90 %", r["rise_time_s"], "s")
        add("", "overshoot", r["overshoot_pct"], "%")
        add("", "settling time, 5 cm", r["settling_5cm_s"], "s")
        add("", "settling time, 2 % (2 cm)", r["settling_2pct_s"], "s")
        add("", "peak climb rate", r["peak_climb_rate_m_s"], "m/s")
        add("", "peak horizontal drift", r["peak_horizontal_drift_m"], "m")
    r = results["climb_mode_0.8m_s"]
    add(f"climb mode {CLIMB:g} m/s", "time to 95 % rate", r["time_to_95pct_s"], "s")
    add("", "time to stay within 5 %", r["settling_5pct_s"], "s")
    add("", "rate error after that", r["rate_error_after_settling_m_s"], "m/s")
    r = results["yaw_step_170_to_-170deg"]
    add("yaw 170 -> -170 deg", "direction", r["direction"])
    add("", "amount turned", r["turned_deg"], "deg")
    add("", "overshoot", r["overshoot_deg"], "deg")
    add("", "settling time, 2 % (0.4 deg)", r["settling_2pct_s"], "s")
    add("", "settling time, 1 deg", r["settling_1deg_s"], "s")
    r = results["plant_mass_+30pct"]
    add("+30 % plant mass", "peak altitude error", r["peak_altitude_error_m"], "m")
    add("", "max altitude error after 3 s", r["max_altitude_error_after_3s_m"], "m")
    add("", "altitude error at t = 6 s", r["final_altitude_error_m"], "m")
    r = results["aggressive_command"]
    for name, label in (("position_100m", "position 100 m"), ("velocity_10m_s", "velocity 10 m/s")):
        add("aggressive" if name == "position_100m" else "", f"{label}: peak tilt",
            r[name]["peak_tilt_deg"], f"deg (limit {r['tilt_max_deg']:.1f})")
    r = results["wind_3m_s"]
    add(f"wind {WIND:g} m/s", "position hold: offset after 10 s", r["offset_after_10s_m"], "m")
    add("", f"position hold: offset after {T_STILL:g} s", r["offset_after_55s_m"], "m")
    add("", "zero velocity: drift in 20 s", r["zero_velocity_drift_20s_m"], "m")
    widths = [max(len(row[i]) for row in rows) for i in range(4)]
    header = ("case", "metric", "value", "unit")
    widths = [max(w, len(h)) for w, h in zip(widths, header, strict=True)]
    line = "  ".join("-" * w for w in widths)
    fmt = "  ".join(f"{{:{'>' if i == 2 else '<'}{w}}}" for i, w in enumerate(widths))
    print(fmt.format(*header))
    print(line)
    for row in rows:
        if row[0] and row is not rows[0]:
            print(line)
        print(fmt.format(*row))


def plot(logs, results, path):
    plt.rcParams.update({"font.size": 10, "axes.titlesize": 11, "axes.labelsize": 10,
                         "legend.fontsize": 8.5, "lines.linewidth": 1.6})
    fig, ax = plt.subplots(3, 2, figsize=(10, 10.5), constrained_layout=True)

    a, log, r = ax[0, 0], logs["step"], results["position_step_2m"]
    a.axhspan(STEP_X - 0.05, STEP_X + 0.05, color="tab:green", alpha=0.2, label="±5 cm band")
    a.axhline(STEP_X, color="k", ls="--", lw=1, label="target")
    a.plot(log["t"], log["x"], color="tab:blue", label="x")
    a.axvline(r["settling_5cm_s"], color="tab:green", ls=":", lw=1.2,
              label=f"settled (5 cm): {r['settling_5cm_s']:.2f} s")
    a.set(title=f"(a) 2 m position step in x (overshoot {r['overshoot_pct']:.1f} %)",
          xlabel="time (s)", ylabel="x (m)", xlim=(0, log["t"][-1]))
    a.legend(loc="lower right")

    a, log, r = ax[0, 1], logs["heading"], results["heading_mode_1m_s"]
    a.axhspan(0.95 * SPEED, 1.05 * SPEED, color="tab:green", alpha=0.2, label="±5 % band")
    a.axhline(SPEED, color="k", ls="--", lw=1, label="command")
    a.plot(log["t"], log["speed"], color="tab:blue", label="horizontal speed")
    a.axvline(r["settling_5pct_s"], color="tab:green", ls=":", lw=1.2,
              label=f"within 5 %: {r['settling_5pct_s']:.2f} s")
    a.set(title="(b) heading mode, 1 m/s along +x", xlabel="time (s)", ylabel="speed (m/s)",
          xlim=(0, log["t"][-1]))
    a.legend(loc="lower right")

    a, log, r = ax[1, 0], logs["reversal"], results["heading_reversal_180deg"]
    a.axhline(Z0, color="k", ls="--", lw=1, label="altitude setpoint")
    a.plot(log["t"], log["z"], color="tab:blue", label="z")
    a.axvline(T_REVERSE, color="tab:red", ls=":", lw=1.2, label="heading reversed (0 → 180°)")
    a.set(title=f"(c) 180° heading reversal at 1 m/s (altitude loss {100 * r['altitude_loss_m']:.1f} cm)",
          xlabel="time (s)", ylabel="z (m)", xlim=(0, log["t"][-1]))
    lo = min(log["z"].min(), Z0) - 0.01
    hi = max(log["z"].max(), Z0) + 0.01
    a.set_ylim(lo - 0.3 * (hi - lo), hi + 0.1 * (hi - lo))
    a.legend(loc="lower right")

    a, log, r = ax[1, 1], logs["yaw"], results["yaw_step_170_to_-170deg"]
    yaw_b = math.degrees(YAW_A) + math.degrees(wrap_angle(YAW_B - YAW_A))  # -170 deg seen from +170
    a.axhline(math.degrees(YAW_A), color="tab:gray", ls="--", lw=1, label="initial setpoint 170°")
    a.axhline(yaw_b, color="k", ls="--", lw=1, label=f"new setpoint −170° (≡ {yaw_b:.0f}°)")
    a.plot(log["t"], np.degrees(log["yaw_unwrapped"]), color="tab:blue", label="yaw (unwrapped)")
    a.axvline(T_YAW, color="tab:red", ls=":", lw=1.2, label="setpoint step")
    a.set(title=f"(d) yaw step 170° → −170° (turned {r['turned_deg']:+.1f}°)",
          xlabel="time (s)", ylabel="yaw (deg)", xlim=(0, log["t"][-1]))
    a.set_ylim(math.degrees(YAW_A) - 5, yaw_b + 8)
    a.legend(loc="center right")

    for a, key, name, sign in ((ax[2, 0], "climb_step_1m", "climb", 1.0),
                               (ax[2, 1], "descent_step_1m", "descent", -1.0)):
        log, r = logs[key], results[key]
        target = Z0 + STEP_Z if sign > 0 else Z0
        a.axhspan(target - 0.05, target + 0.05, color="tab:green", alpha=0.2, label="±5 cm band")
        a.axhline(target, color="k", ls="--", lw=1, label="target")
        a.plot(log["t"], log["z"], color="tab:blue", label="z")
        a.axvline(r["settling_5cm_s"], color="tab:green", ls=":", lw=1.2,
                  label=f"settled (5 cm): {r['settling_5cm_s']:.2f} s")
        a.set(title=f"({'e' if sign > 0 else 'f'}) 1 m {name} (overshoot {r['overshoot_pct']:.1f} %, "
                    f"peak {r['peak_climb_rate_m_s']:.2f} m/s)", xlabel="time (s)", ylabel="z (m)",
              xlim=(0, log["t"][-1]))
        a.legend(loc="lower right" if sign > 0 else "upper right")

    for a in ax.flat:
        a.grid(True, alpha=0.3)
    fig.savefig(path, dpi=200)
    plt.close(fig)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=Path("benchmarks/out"),
                   help="output directory for controller_response.{json,png} (default: benchmarks/out/)")
    args = p.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)

    results, logs = {}, {}
    results["position_step_2m"], logs["step"] = position_step()
    results["heading_mode_1m_s"], logs["heading"] = heading_mode()
    results["heading_reversal_180deg"], logs["reversal"] = heading_reversal()
    results["climb_step_1m"], logs["climb_step_1m"] = altitude_step(STEP_Z)
    results["descent_step_1m"], logs["descent_step_1m"] = altitude_step(-STEP_Z)
    results["climb_mode_0.8m_s"], _ = climb_mode()
    results["yaw_step_170_to_-170deg"], logs["yaw"] = yaw_step()
    results["plant_mass_+30pct"], _ = heavy_plant()
    results["aggressive_command"], _ = aggressive()
    results["wind_3m_s"], _ = wind_hold()

    print_table(results)
    json_path = args.out / "controller_response.json"
    png_path = args.out / "controller_response.png"
    json_path.write_text(json.dumps(results, indent=2, allow_nan=True) + "\n")
    plot(logs, results, png_path)
    print(f"\nwrote {json_path} and {png_path}")


if __name__ == "__main__":
    main()

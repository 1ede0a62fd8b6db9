"""The episode record (SPEC §4) from what the episode loop tallied.

The loop accumulates its metrics inline (path length, control effort, clearances, contact events,
planner tick times): at 500 Hz a method call per quantity would cost more than the quantity. This
module turns the tallies into the record, in one place.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from quadplan.flight.schema import RECORD_KEYS, WALL_CLOCK_KEYS  # noqa: F401 - defined once, there


@functools.lru_cache(maxsize=256)
def world_fingerprint(scenario) -> str:
    """Which world flew (quadplan.worlds.scenario.fingerprint), once per world and process."""
    from quadplan.worlds.scenario import fingerprint

    return fingerprint(scenario)


def flight_figures(t: np.ndarray, pos: np.ndarray, vel: np.ndarray, since: float | None) -> dict:
    """Smoothness, speed and altitude over the flight (from `since`, when the planner took over, to
    the end), from the telemetry's samples (50 Hz): acceleration and jerk are differences of the sampled
    velocity, so ∫‖a‖² dt and ∫‖j‖² dt are FlightBench's figures at that rate (a 20 ms difference
    smooths what the 2 ms physics step would show as rotor transients). None where the flight is too
    short to tell (fewer than 2, 3 or 4 samples)."""
    keep = t >= since if since is not None else np.ones(len(t), dtype=bool)
    keep[1:] &= np.diff(t) > 0.0        # the closing sample may repeat the last one's time
    t, pos, vel = t[keep], pos[keep], vel[keep]
    out = {"accel_integral": None, "jerk_integral": None, "max_speed": None, "altitude_min": None,
           "altitude_max": None}
    if len(t) >= 1:
        out["max_speed"] = float(np.sqrt((vel ** 2).sum(axis=1)).max())
        out["altitude_min"], out["altitude_max"] = float(pos[:, 2].min()), float(pos[:, 2].max())
    if len(t) >= 3:
        dt = np.diff(t)
        acc = np.diff(vel, axis=0) / dt[:, None]
        out["accel_integral"] = float(((acc ** 2).sum(axis=1) * dt).sum())
        if len(t) >= 4:
            ta = 0.5 * (t[1:] + t[:-1])
            jerk = np.diff(acc, axis=0) / np.diff(ta)[:, None]
            out["jerk_integral"] = float(((jerk ** 2).sum(axis=1) * np.diff(ta)).sum())
    return out


def _finite_or_none(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def episode_record(*, scenario, planner: str, seed: int, planner_params: dict | None = None,
                   condition: str = "oracle", conditions: dict | None = None, status: str, message: str | None,
                   error: str | None,
                   time_to_goal: float | None, sim_time: float, wall_time: float, path_length: float,
                   optimal_length: float, clearance_static: float | None, clearance_moving: float | None,
                   collisions: int, first_collision: dict | None, tick_ms: list[float], control_effort: float,
                   final_position, goal, config: dict, path_length_3d: float | None = None,
                   optimal_length_method: str | None = None, flight: dict | None = None,
                   difficulty: dict | None = None) -> dict:
    """The record. Clearances are None where the world has no such obstacle (or none was measured)."""
    clear_s = None if clearance_static is None else _finite_or_none(clearance_static)
    clear_d = None if clearance_moving is None else _finite_or_none(clearance_moving)
    clear_all = [c for c in (clear_s, clear_d) if c is not None]
    ticks = np.asarray(tick_ms) if tick_ms else np.zeros(1)
    final = [float(v) for v in final_position]
    return {
        "scenario": scenario.source, "scenario_sha256": world_fingerprint(scenario), "planner": planner,
        "seed": int(seed),
        "planner_params": dict(planner_params or {}), "condition": condition, "conditions": dict(conditions or {}),
        "status": status,
        "time_to_goal": time_to_goal, "sim_time": float(sim_time), "path_length": float(path_length),
        "optimal_length": _finite_or_none(optimal_length),
        "min_clearance": min(clear_all) if clear_all else None,
        "min_clearance_static": clear_s, "min_clearance_dynamic": clear_d,
        "collisions": int(collisions), "first_collision": first_collision,
        "planner_tick_mean_ms": float(ticks.mean()), "planner_tick_p95_ms": float(np.percentile(ticks, 95)),
        "planner_ticks": len(tick_ms),
        "control_effort": float(control_effort),
        "wall_time": wall_time, "real_time_factor": sim_time / wall_time if wall_time > 0 else None,
        "error": error, "message": message,
        "final_position": final,
        "goal_distance": math.hypot(goal[0] - final[0], goal[1] - final[1]),
        "config": config,
        "path_length_3d": None if path_length_3d is None else float(path_length_3d),
        "optimal_length_method": optimal_length_method,
        **(flight or dict.fromkeys(("accel_integral", "jerk_integral", "max_speed", "altitude_min", "altitude_max"))),
        "difficulty": difficulty,
    }

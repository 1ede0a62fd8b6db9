"""`minsnap`: a voxel A* path pruned to waypoints, turned into a minimum-snap trajectory, flown by
trajectory setpoints.

The front end is `astar3d`'s search (quadplan.planners.grid3d: the voxel grid, the static cost-to-go,
movers swept along their velocity). Its path is pruned to the waypoints where the line of sight breaks
(from each waypoint, the farthest voxel of the path still in sight), and the waypoints, from the quad's
position and velocity to the goal at rest, become a minimum-snap piecewise polynomial (quadplan.planners.
snap: the QP solved exactly, durations scaled until the sampled speed and acceleration are within
`speed` and `accel`). The trajectory is checked against the grid, sampled every `check_step` s: where a
sample falls in a blocked voxel (the polynomial bulges past a corner), the leg's midpoint on the A*
path becomes a waypoint and it is solved again (up to `refinements` times, then every third voxel of
the A* path is a waypoint).

Each tick flies `Setpoint.trajectory(p, v, a)` at the time one tick ahead, with velocity and
acceleration feed-forward. A trajectory is kept while it is good: it is replaced (from where the quad is,
at the velocity it has) when the trajectory ahead (the next `check_horizon` s) runs into a voxel a mover
now blocks, when a static obstacle is first seen, when the quad is more than `max_deviation` from it,
or, while movers are about, every `replan_period` s (a new path may have opened). Replanning a static
world periodically would only ever fly the smooth start of new trajectories.
"""

from __future__ import annotations

import numpy as np

from quadplan.kernels import voxel_search as vs
from quadplan.planners import register
from quadplan.planners.base import Observation, PlannerStuck, Setpoint
from quadplan.planners.grid3d import SPACE, VoxelBase, nearest_free
from quadplan.planners.params import Param
from quadplan.planners.snap import allocate

TICK_AHEAD = 0.05      # s: the setpoint is the trajectory's state one planner tick (20 Hz) ahead
MAX_LEG = 1.0          # m: legs are subdivided to at most this (see `subdivide`)
FALLBACK_STEP = 3      # voxels between the waypoints when the refinements did not clear a trajectory


def _segment_distance(x: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    d = b - a
    u = 0.0 if not d.any() else float(np.clip((x - a) @ d / (d @ d), 0.0, 1.0))
    return float(np.linalg.norm(a + u * d - x))


def subdivide(points: np.ndarray, max_leg: float) -> np.ndarray:
    """The polyline with points inserted evenly so that no leg is longer than `max_leg`: one polynomial
    from rest to rest peaks at 2.19 times its mean speed, so a long straight leg flown as one would be
    flown at under half the speed limit; through evenly spaced points it cruises."""
    out = [points[0]]
    for a, b in zip(points[:-1], points[1:], strict=True):
        n = max(int(np.ceil(np.linalg.norm(b - a) / max_leg)), 1)
        out += [a + (b - a) * (k / n) for k in range(1, n + 1)]
    return np.array(out)


def prune(blocked: np.ndarray, voxels: np.ndarray) -> list[int]:
    """Indices into `voxels` of the waypoints: from each one, the farthest later voxel still in sight."""
    keep, i = [0], 0
    while i < len(voxels) - 1:
        j = len(voxels) - 1
        while j > i + 1 and not vs.line_of_sight(blocked, *voxels[i], *voxels[j]):
            j -= 1
        keep.append(j)
        i = j
    return keep


@register
class MinSnap(VoxelBase):
    name = "minsnap"
    description = "voxel A* path pruned to waypoints, a minimum-snap trajectory under speed and acceleration limits"
    uses_reverse = True
    params = VoxelBase.params[:3] + (
        Param("replan_period", float, 1.0, "s of sim time between new trajectories", 0.0, 60.0, exclusive_minimum=True),
        Param("sweep_horizon", float, 1.0, "s a mover is swept along its velocity", 0.0, 10.0),
        Param("stuck_timeout", float, 10.0, "s without a path before stuck", 0.0, 600.0, exclusive_minimum=True),
        Param("accel", float, 2.0, "acceleration limit of the trajectory, m/s^2", 0.1, 5.0),
        Param("check_step", float, 0.05, "s between the samples checked against the grid", 0.005, 1.0),
        Param("check_horizon", float, 2.0, "s of trajectory ahead checked against the movers each tick", 0.0, 30.0),
        Param("refinements", int, 4, "waypoints added where a trajectory cuts a corner, at most", 0, 50),
        Param("max_deviation", float, 0.5, "distance from the trajectory that makes a new one, m", 0.01, 10.0),
    )

    def __init__(self, speed: float = 1.0, resolution: float = 0.1, margin: float = 0.15, replan_period: float = 1.0,
                 sweep_horizon: float = 1.0, stuck_timeout: float = 10.0, accel: float = 2.0, check_step: float = 0.05,
                 check_horizon: float = 2.0, refinements: int = 4, max_deviation: float = 0.5):
        super().__init__(speed, resolution, margin, replan_period, sweep_horizon, stuck_timeout)
        self.accel, self.check_step, self.check_horizon = float(accel), float(check_step), float(check_horizon)
        self.refinements, self.max_deviation = int(refinements), float(max_deviation)

    def reset(self, obs: Observation | None) -> None:
        super().reset(obs)
        self._traj, self._t0 = None, 0.0

    def search(self, blocked, start, goal, reverse):
        work, search = SPACE.arrays(blocked.size)
        return vs.voxel_search(blocked, start, goal, False, *reverse(), *work, search)

    # -- the trajectory -----------------------------------------------------------------------------

    def _samples_blocked(self, blocked: np.ndarray, traj, t_from: float, t_to: float) -> float | None:
        """The first sample time in [t_from, t_to] whose voxel is blocked (or outside the grid), else None."""
        t = np.arange(t_from, min(t_to, traj.duration) + 1e-9, self.check_step)
        if not len(t):
            return None
        grid = self._static
        idx = np.floor((traj.at(t) - grid.origin) / grid.resolution).astype(np.int64)
        outside = ((idx < 0) | (idx >= np.array(grid.shape))).any(axis=1)
        idx = np.clip(idx, 0, np.array(grid.shape) - 1)
        bad = outside | blocked[idx[:, 0], idx[:, 1], idx[:, 2]]
        return float(t[np.argmax(bad)]) if bad.any() else None

    def _trajectory(self, blocked: np.ndarray, p: np.ndarray, v: np.ndarray, voxels: np.ndarray, goal: np.ndarray):
        centres = self._static.centre(voxels)
        keep = prune(blocked, voxels)
        start = np.array([v, np.zeros(3), np.zeros(3)])
        for _ in range(self.refinements + 1):
            points = subdivide(np.vstack([p, centres[keep[1:-1]], goal]), MAX_LEG)
            traj = allocate(points, self.speed, self.accel, start)
            bad = self._samples_blocked(blocked, traj, 0.0, traj.duration)
            if bad is None:
                return traj
            # the pruned leg holding the bad sample: the one whose end is nearest along the path
            where = traj.evaluate(bad)
            leg = int(np.argmin([_segment_distance(where, q, r) for q, r in
                                 zip(np.vstack([p, centres[keep[1:-1]]]), np.vstack([centres[keep[1:-1]], goal]),
                                     strict=True)]))
            a, b = keep[leg], keep[leg + 1]
            if b - a < 2:
                break
            keep.insert(leg + 1, (a + b) // 2)
        dense = centres[1:-1][::FALLBACK_STEP]    # the A* path itself, every FALLBACK_STEP-th voxel
        return allocate(subdivide(np.vstack([p, dense, goal]), MAX_LEG), self.speed, self.accel, start)

    def plan(self, obs: Observation) -> Setpoint:
        self._replanned = False
        grown = self._update_map(obs)
        moving = bool(obs.moving_obstacles)
        blocked = self.current_grid(obs) if moving else self._static.blocked
        p = self._position(obs)
        v = np.array(obs.velocity, dtype=float) if obs.dims == 3 else np.array([*obs.velocity[:2], 0.0])
        t = obs.time - self._t0
        due = moving and obs.time - self._last_replan >= self.replan_period
        if (self._traj is None or due or grown
                or float(np.linalg.norm(self._traj.evaluate(t) - p)) > self.max_deviation
                or (moving and self._samples_blocked(blocked, self._traj, t, t + self.check_horizon) is not None)):
            self._replanned, self._replans, self._last_replan = True, self._replans + 1, obs.time
            start = nearest_free(blocked, self._static.index_of(p))
            voxels = np.empty((0, 3), dtype=np.int64)
            if start is not None and self._goal_voxel is not None:
                voxels, _ = self.search(blocked, np.array(start), np.array(self._goal_voxel),
                                        self._reverse_from(start))
            self._traj = None if not len(voxels) else self._trajectory(blocked, p, v, voxels, self._goal(obs))
            self._t0, t = obs.time, 0.0
        if self._traj is None:
            self._no_path_since = obs.time if self._no_path_since is None else self._no_path_since
            if obs.time - self._no_path_since >= self.stuck_timeout:
                raise PlannerStuck(f"{self.name}: no path to the goal for {self.stuck_timeout:g} s")
            return Setpoint(velocity=(0.0, 0.0) if obs.dims == 2 else (0.0, 0.0, 0.0))
        self._no_path_since = None
        at = t + TICK_AHEAD
        pos, vel, acc = self._traj.derivatives(at, 3)
        n = 2 if obs.dims == 2 else 3
        return Setpoint.trajectory(pos[:n].tolist(), vel[:n].tolist(), acc[:n].tolist())

    def debug(self) -> dict:
        path = np.empty((0, 3)) if self._traj is None else self._traj.sample(8)
        return {"path": path, "replanned": self._replanned, "replans": self._replans}

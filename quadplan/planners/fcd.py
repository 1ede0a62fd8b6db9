"""`fcd`, `fcdapf` and `fcd-online`: fuzzy cell decomposition planners, with and without the modified
potential field.

Reference: "Quadrotor Path Planning Based On Modified Fuzzy Cell Decomposition Algorithm":
FCD = §3.1–3.2 (map of Fig. 3, built once, and the fuzzy rule base of Fig. 6); FCDAPF = §3.3–3.4
(weights of eqs. 7–10, re-created in the main loop as in Fig. 8 "modified cell decomposition").

Each tick: find the cell that holds the quad, evaluate its eight neighbours on the weight map
(`cells.CellMap`), infer a heading from them (`fuzzy.HeadingInference`), and turn it into a setpoint.

- `fcd` freezes its map in `reset(obs)`, before take-off, from the obstacles it sees then: a moving
  obstacle stays where it stood at t = 0 as far as FCD knows.
- `fcdapf` re-creates its map from every observation, with separate static (k_rs) and moving (k_rd)
  repulsion and an attraction gain k_a (defaults in `cells.FCDAPF_GAINS`, with their reasons).
- `fcd-online` is the ablation between the two: FCD's weights, re-created every tick. FCD → fcd-online
  isolates the online update, fcd-online → FCDAPF the gains.

Following the grid (`follow`):
- "grid" (default for the paper rules): the paper's "moves in each grid" with a controller that does
  not creep. From the current cell, the rule's choice is rolled forward along the map (`ahead` cells,
  default 3, stopping where the map stops descending or at the goal cell) and the quad flies at cruise
  speed toward the centre of the last cell of that roll-out, re-deciding every tick from the cell it is
  in. The first cell of the roll-out is exactly the paper's next cell; looking a few cells further only
  smooths the 45° steps. A position setpoint one cell (0.1 m) away would make a position controller
  creep at gain × 0.1 m/s.
- "next": the paper literally. A position setpoint at the centre of the chosen neighbour, held until
  the quad is within `capture` (default K/2) of it; then decide again from the quad's new cell. With
  quadplan's controller (position gain 1.6 /s) it creeps at about 0.1 m/s and runs out of time on
  paper-static: there for comparison, not for use.
- "continuous" (default for the Mamdani rules): fly the inferred heading at cruise speed
  (`Setpoint.heading`), re-decided every tick from the current cell.
Once the goal's cell is the current cell or one of its neighbours, the setpoint is the goal itself
(the goal cell has the minimum value R_G ≈ 0; flying at it avoids circling it at coarse K).

No escape heuristic. Two checks raise `PlannerStuck`:
- local minimum: no neighbour is lower than the current cell (ties count: a minimum shared by two
  cells, e.g. on the symmetry line of a U, is still a minimum). The quad holds its cell meanwhile (the
  paper's rule would step uphill to the best neighbour and come back). A minimum of a map that cannot
  change (FCD, or no moving obstacle in view) ends the episode at once; one that a moving obstacle may
  take away ends it after `patience` s without a lower minimum.
- oscillation: the quad has flown `churn` m (default 4 m) without leaving a disc of radius `confine`
  (default 1 m) about the point where it entered it. Flight that makes progress never folds 4 m into
  1 m. Measured in metres, not in cells, because a real quadrotor at cruise speed overshoots a
  minimum and circles it through many cells (and skips cells between ticks on a fine grid); and in
  path flown, not in time, so that creeping (the literal "next" mode) or hovering is not mistaken for
  it.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from quadplan.planners import register
from quadplan.planners.base import SPEED, Observation, Planner, PlannerStuck, Setpoint
from quadplan.planners.cells import (
    DISTANCE_MODES,
    FCD_GAINS,
    FCDAPF_GAINS,
    NEIGHBOUR_OFFSETS,
    CellGrid,
    CellMap,
    Gains,
    PaddedPart,
)
from quadplan.planners.fuzzy import RULE_MODES, HeadingInference
from quadplan.planners.params import Param

FOLLOW_MODES = ("grid", "next", "continuous")
_CHURN_STEP = 0.05   # m, resolution of the path flown that the oscillation check counts


class FuzzyCellPlanner(Planner):
    """Shared loop of the three planners; subclasses say how the map is made (`_make_map`)."""

    online: bool = True     # re-create the map every tick (False: frozen in reset)
    params = (
        SPEED,
        Param("cell", float, 0.1, "cell size K, m (0.1: the paper's 100 x 100 grid)", 0.01, 1.0),
        Param("rules", str, "paper", "fuzzy rules: the paper's Fig. 6, or a normalised Mamdani system",
              choices=RULE_MODES),
        Param("distance", str, "surface", "obstacle distance: to the inflated footprint, or the paper's "
              "distance to the centre", choices=DISTANCE_MODES),
        Param("follow", str, None, "how the decision is flown (auto: grid for paper rules, else continuous)",
              choices=FOLLOW_MODES),
        Param("ahead", int, 3, "cells the decision is rolled forward in grid mode", 1, 50),
        Param("capture", float, None, "next mode: distance at which a cell counts as reached, m (auto: K/2)",
              0.0, 5.0, exclusive_minimum=True),
        Param("patience", float, 1.0, "s at a local minimum before stuck, while a mover may lift it", 0.0, 60.0),
        Param("confine", float, 1.0, "oscillation check: radius of the disc, m", 0.0, 10.0,
              exclusive_minimum=True),
        Param("churn", float, 4.0, "oscillation check: m flown inside the disc before stuck (> 2 confine)",
              0.0, 100.0, exclusive_minimum=True),
    )

    def __init__(self, speed: float = 1.0, cell: float = 0.1, rules: str = "paper",
                 distance: str = "surface", follow: str | None = None, ahead: int = 3,
                 capture: float | None = None, patience: float = 1.0, confine: float = 1.0,
                 churn: float = 4.0):
        super().__init__(speed)
        if not cell > 0:
            raise ValueError("cell must be > 0 m")
        if rules not in RULE_MODES:
            raise ValueError(f"rules must be one of {RULE_MODES}, got {rules!r}")
        if distance not in DISTANCE_MODES:
            raise ValueError(f"distance must be one of {DISTANCE_MODES}, got {distance!r}")
        follow = follow or ("grid" if rules == "paper" else "continuous")
        if follow not in FOLLOW_MODES:
            raise ValueError(f"follow must be one of {FOLLOW_MODES}, got {follow!r}")
        if ahead < 1 or patience < 0 or not confine > 0 or not churn > 2 * confine:
            raise ValueError("need ahead >= 1, patience >= 0, confine > 0 and churn > 2 confine")
        self.cell = float(cell)
        self.rules = rules
        self.distance = distance
        self.follow = follow
        self.ahead = int(ahead)
        self.capture = 0.5 * self.cell if capture is None else float(capture)
        self.patience = float(patience)
        self.confine = float(confine)
        self.churn = float(churn)
        self.inference = HeadingInference(rules)
        self._clear()

    # -- the map -----------------------------------------------------------------------------------

    def _make_map(self, grid: CellGrid, obs: Observation) -> CellMap:
        """The map of this observation: a function of its obstacles, goal and quad radius only (an online
        planner shown the same obstacles tuple, goal and radius as on its last tick keeps its map)."""
        raise NotImplementedError

    def _remade(self, grid: CellGrid, goal, static, moving, quad_radius, gains: Gains, lookahead: float):
        """The map in hand (`CellMap.remade`) with this goal, radius and obstacles when it has this grid and
        these parameters (an online planner's, made with them on an earlier tick), else None."""
        m = self._map
        if (m is None or m.grid is not grid or m.gains is not gains or m.distance != self.distance
                or m.lookahead != lookahead):
            return None
        return m.remade(goal, static, moving, quad_radius)

    def weight_map(self) -> np.ndarray | None:
        """The full current map, shape (nx, ny), index [i, j] = [x index, y index] (None before the
        first observation). Computed on request, for figures and recordings."""
        if self._map is None:
            return None
        if self._padded is not None:        # what the patches slice: the kept terms are not evaluated again
            return self._map.whole(self._padded)
        return self._map.array(self._static_part)

    # -- life cycle --------------------------------------------------------------------------------

    def _clear(self) -> None:
        self._grid: CellGrid | None = None
        self._map: CellMap | None = None
        # The goal-and-static terms over the whole grid (`CellMap.static_array`) while they stay the same;
        # an online map is checked against `_static_of`, since it changes only in its moving terms.
        self._static_part: np.ndarray | None = None
        self._padded: PaddedPart | None = None               # _static_part padded for the patches, or else
        self._goal_padded: tuple | None = None               # (goal, its term padded) while the statics change
        self._static_of: CellMap | None = None
        self._map_of: tuple | None = None                    # the obstacles tuple the online map was made from
        self._goal_cell: tuple | None = None                 # (goal, its cell)
        self._target_cell: tuple[int, int] | None = None     # "next" mode: the neighbour being flown to
        self._anchor: tuple | None = None                    # centre of the disc the quad is in
        self._churned = 0.0                                   # m flown since it entered that disc
        self._last_xy: tuple | None = None
        self._stall: tuple[float, float] | None = None       # (since, value) of the current local minimum
        self._debug: dict = {}

    def reset(self, obs: Observation) -> None:
        self._clear()
        self._grid = CellGrid(tuple(obs.arena), self.cell)
        self._map = self._make_map(self._grid, obs)
        if not self.online:       # a frozen map is evaluated around the quad every tick: keep its values
            self._set_static_part(self._map.static_array())

    def plan(self, obs: Observation) -> Setpoint:
        if self._grid is None:
            self.reset(obs)
        grid = self._grid
        goal = (float(obs.goal[0]), float(obs.goal[1]))
        if self.online and not (
                # The same obstacles (a world without movers hands out one tuple), goal and radius as the
                # map in hand, whose static part is kept: the new map would be this one.
                obs.obstacles is self._map_of and self._static_part is not None
                and self._map.goal == goal and self._map.quad_radius == obs.quad_radius):
            self._map = self._make_map(grid, obs)
            self._map_of = obs.obstacles
            self._keep_static_part()
        cmap = self._map
        x, y = np.asarray(obs.position[:2], dtype=float).tolist()   # floats: the checks below need no arrays
        xy = (x, y)
        here = grid.cell_of(xy)
        if self._goal_cell is None or self._goal_cell[0] != goal:
            self._goal_cell = (goal, grid.cell_of(goal))
        goal_cell = self._goal_cell[1]

        # Values of the cells a decision (and the roll-out) can reach, in one vectorised call.
        patch = _Patch(cmap, here, self._radius, self._static_part, self._padded)
        u = patch.neighbours(here)
        heading, direction = self.inference.decide(u)
        value = patch[here]
        self._debug = {"cell": here, "neighbours": u, "value": value, "heading": heading, "follow": self.follow}

        if max(abs(here[0] - goal_cell[0]), abs(here[1] - goal_cell[1])) <= 1:
            return self._aim(goal, position=True)

        lowest = min(u)
        if value <= lowest:
            return self._at_local_minimum(obs, here, value, lowest, frozen=not (
                self.online and obs.moving_obstacles))
        self._stall = None
        self._check_oscillation(xy)

        if self.follow == "continuous":
            target = tuple(np.array(xy) + self.speed * np.array([math.cos(heading), math.sin(heading)]))
            self._debug["target"] = target
            return Setpoint.heading(heading, self.speed)
        if self.follow == "next":
            if self._target_cell is None or math.dist(xy, grid.centre(self._target_cell)) <= self.capture:
                self._target_cell = _step(here, direction)
            return self._aim(grid.centre(self._target_cell), position=True)
        # "grid": roll the decision forward while the map keeps descending.
        cell = _step(here, direction)
        path = [cell]
        while len(path) < self.ahead and cell != goal_cell:
            nxt = _step(cell, self.inference.direction(patch.neighbours(cell)))
            if not patch[nxt] < patch[cell]:
                break
            path.append(nxt)
            cell = nxt
        self._debug["rollout"] = path
        target = goal if cell == goal_cell else grid.centre(cell)
        return self._aim(target, position=False, xy=xy)

    def debug(self) -> dict:
        return dict(self._debug)

    # -- helpers -----------------------------------------------------------------------------------

    @property
    def _radius(self) -> int:
        """Patch radius: the cells a decision (and the roll-out) can reach."""
        # The roll-out asks for the neighbours of its cells but the last, ahead - 1 cells away at most.
        return self.ahead if self.follow == "grid" else 1

    def _set_static_part(self, part: np.ndarray | None) -> None:
        self._static_part = part
        self._padded = None if part is None else PaddedPart(self._grid, part, self._radius, self._map.clip)

    def _keep_static_part(self) -> None:
        """Reuse the static part while the new map has the same (computed on the second tick that does,
        so that a map whose "static" obstacles move, fcd-online's, or seem to, under noise, never pays for
        the whole grid). While they change, the patches add the static terms to the goal term, padded
        once per goal (not on the first tick: a world whose statics stand still never needs it)."""
        if self._static_of is None or not self._map.same_static(self._static_of):
            first = self._static_of is None
            self._static_of = self._map
            self._set_static_part(None)
            if not first:
                if self._goal_padded is None or self._goal_padded[0] != self._map.goal:
                    self._goal_padded = (self._map.goal, PaddedPart(self._grid, self._map.goal_array(), self._radius,
                                                                    self._map.clip, static=False))
                self._padded = self._goal_padded[1]
        elif self._static_part is None:
            self._set_static_part(self._map.static_array())

    def _aim(self, target, position: bool, xy=None) -> Setpoint:
        self._debug["target"] = target
        if position:
            return Setpoint(position=target)
        # np.asarray(target) - xy, element by element: the same floats
        return Setpoint.heading(math.atan2(target[1] - xy[1], target[0] - xy[0]), self.speed)

    def _check_oscillation(self, xy: tuple[float, float]) -> None:
        """Has the quad flown `churn` m without leaving `confine` of one point?"""
        if self._anchor is None or math.dist(xy, self._anchor) > self.confine:
            self._anchor, self._churned, self._last_xy = xy, 0.0, xy
        elif (step := math.dist(xy, self._last_xy)) >= _CHURN_STEP:
            # Counted in steps of a few cm so that hover jitter does not add up to a path.
            self._churned += step
            self._last_xy = xy
        if self._churned >= self.churn:
            x, y = self._anchor
            raise PlannerStuck(f"{self.name}: oscillating: flew {self._churned:.2f} m without leaving "
                               f"{self.confine:g} m around ({x:.2f}, {y:.2f}) m")

    def _at_local_minimum(self, obs: Observation, here, value: float, best_neighbour: float,
                          frozen: bool) -> Setpoint:
        x, y = self._grid.centre(here)
        message = (f"{self.name}: local minimum at cell {here} ({x:.2f}, {y:.2f}) m: no neighbour is lower "
                   f"than its value {value:.6g} (lowest neighbour {best_neighbour:.6g})")
        if frozen:
            raise PlannerStuck(message)
        self._anchor = None                      # holding is this check's business, not the oscillation's
        if self._stall is None or value < self._stall[1]:
            self._stall = (obs.time, value)      # a new, lower minimum counts as progress
        self._debug["stuck_since"] = self._stall[0]
        if obs.time - self._stall[0] >= self.patience:
            raise PlannerStuck(f"{message}, for {obs.time - self._stall[0]:.2f} s with moving obstacles")
        return self._aim((x, y), position=True)


class _Patch:
    """Map values of the (2r+1)² cells around a centre cell, evaluated in one call (sliced from the padded
    static part when the planner keeps one, the terms it does not hold added: `CellMap.patch`, the same
    floats)."""

    def __init__(self, cmap: CellMap, centre: tuple[int, int], radius: int, static_part=None,
                 padded: PaddedPart | None = None):
        if padded is not None and radius <= padded.pad:
            self.values = cmap.patch(centre, radius, padded)
        else:
            self.values = cmap.values(_patch_offsets(radius) + np.asarray(centre), static_part).tolist()  # floats
        self.origin = (centre[0] - radius, centre[1] - radius)

    def __getitem__(self, cell) -> float:
        return self.values[cell[0] - self.origin[0]][cell[1] - self.origin[1]]

    def neighbours(self, cell) -> list[float]:
        """u1..u8 in NEIGHBOUR_OFFSETS order: (1, 0), (1, 1), (0, 1), (-1, 1), (-1, 0), (-1, -1), (0, -1), (1, -1)."""
        i, j = cell[0] - self.origin[0], cell[1] - self.origin[1]
        a, b, c = self.values[i + 1], self.values[i], self.values[i - 1]
        return [a[j], a[j + 1], b[j + 1], c[j + 1], c[j], c[j - 1], b[j - 1], a[j - 1]]


@functools.cache
def _patch_offsets(radius: int) -> np.ndarray:
    """(2r+1, 2r+1, 2) integer offsets of a patch, index [i, j] = (di, dj) + radius."""
    steps = np.arange(-radius, radius + 1)
    return np.stack(np.meshgrid(steps, steps, indexing="ij"), axis=-1)


def _step(cell, direction: int) -> tuple[int, int]:
    di, dj = NEIGHBOUR_OFFSETS[direction]
    return (cell[0] + di, cell[1] + dj)


@register
class FCD(FuzzyCellPlanner):
    name = "fcd"
    description = "fuzzy cell decomposition (paper §3.1–3.2): map A = R_G + Σ 1/R_O frozen before take-off"
    online = False

    def _make_map(self, grid: CellGrid, obs: Observation) -> CellMap:
        return CellMap.fcd(grid, obs.goal, obs.obstacles, distance=self.distance, quad_radius=obs.quad_radius)


@register
class FCDOnline(FuzzyCellPlanner):
    name = "fcd-online"
    description = "ablation: FCD's weights re-created every tick from the observed obstacles"

    def _make_map(self, grid: CellGrid, obs: Observation) -> CellMap:
        # CellMap.fcd(grid, goal, obs.obstacles): every obstacle in the sum with gain 1. Written as the
        # obstacles up to the first mover in the static sum and the rest in the moving one (gain k_rd = 1,
        # lookahead 0: at its position): the same terms in the same order, so the same floats, and the
        # static part is kept while the static obstacles stay the same objects.
        obstacles = obs.obstacles
        split = len(obstacles)
        for k, o in enumerate(obstacles):
            if o.moving:
                split = k
                break
        goal = (float(obs.goal[0]), float(obs.goal[1]))
        static, moving = tuple(obstacles[:split]), tuple(obstacles[split:])
        return (self._remade(grid, goal, static, moving, obs.quad_radius, FCD_GAINS, 0.0)
                or CellMap(grid, goal, static=static, moving=moving, gains=FCD_GAINS, distance=self.distance,
                           quad_radius=obs.quad_radius))


@register
class FCDAPF(FuzzyCellPlanner):
    name = "fcdapf"
    description = ("fuzzy cell decomposition with the modified potential field (paper §3.3–3.4): "
                   "F = k_a R_G + Σ k_rs/R_s + Σ k_rd/R_d re-created every tick")
    params = FuzzyCellPlanner.params + (
        Param("k_a", float, None, "attraction gain (auto: the distance mode's default, cells.FCDAPF_GAINS)",
              0.0, 1e6),
        Param("k_rs", float, None, "static repulsion gain (auto: the distance mode's default)", 0.0, 1e6),
        Param("k_rd", float, None, "moving repulsion gain (auto: the distance mode's default)", 0.0, 1e6),
        Param("lookahead", float, 0.0, "s a mover's observed velocity is extrapolated", 0.0, 10.0),
    )

    def __init__(self, speed: float = 1.0, cell: float = 0.1, rules: str = "paper",
                 distance: str = "surface", follow: str | None = None, k_a: float | None = None,
                 k_rs: float | None = None, k_rd: float | None = None, lookahead: float = 0.0, **kwargs):
        super().__init__(speed=speed, cell=cell, rules=rules, distance=distance, follow=follow, **kwargs)
        # Unset gains take the defaults of the distance mode (cells.FCDAPF_GAINS, with the reasons).
        default = FCDAPF_GAINS[distance]
        self.gains = Gains(default.k_a if k_a is None else k_a, default.k_rs if k_rs is None else k_rs,
                           default.k_rd if k_rd is None else k_rd)
        if lookahead < 0:
            raise ValueError("lookahead must be >= 0 s")
        self.lookahead = float(lookahead)

    def _make_map(self, grid: CellGrid, obs: Observation) -> CellMap:
        obstacles = obs.obstacles
        moving = tuple([o for o in obstacles if o.moving])
        static = tuple([o for o in obstacles if not o.moving]) if moving else tuple(obstacles)
        goal = (float(obs.goal[0]), float(obs.goal[1]))
        return (self._remade(grid, goal, static, moving, obs.quad_radius, self.gains, self.lookahead)
                or CellMap.fcdapf(grid, obs.goal, static, moving, self.gains, distance=self.distance,
                                  quad_radius=obs.quad_radius, lookahead=self.lookahead))

"""Approximate cell decomposition of the arena and the weight maps of FCD and FCDAPF.

Reference: "Quadrotor Path Planning Based On Modified Fuzzy Cell Decomposition Algorithm"
(FCD / FCDAPF), §3.1 and Fig. 3 (the FCD environment matrix), §3.3–3.4, eqs. (7)–(10) and Figs. 8–9
(the FCDAPF matrix built from the modified potential field).

The grid. The arena [0, size_x] × [0, size_y] is cut into square cells of side K (default 0.1 m: the
paper's 100 × 100 cells over 10 m, where `/10` turns an index into metres). Cell (i, j) covers
[iK, (i+1)K) × [jK, (j+1)K) and is valued at its centre ((i + 0.5)K, (j + 0.5)K); a point on the far
boundary (a goal at y = size_y) belongs to the last cell. The paper samples at `index/10`, i.e. at cell
corners 0.1 … 10.0 m; centres are symmetric and put the goal's own cell within K/√2 of R_G = 0.

The weights, with every value clipped at 300 (the paper's limit):

    FCD (Fig. 3):        A = R_G + Σ_obstacles 1 / R_O
    FCDAPF (eqs. 7–10):  F = k_a·R_G + Σ_static k_rs / R_s + Σ_moving k_rd / R_d

R_G is the Euclidean distance from the cell centre to the goal, in metres. The printed formulas have a
difference under the square root and `Y_G/10 − Y_G` in eq. (7); the evident intent, implemented here, is
sqrt((Y_R/10 − Y)² + (X_R/10 − X)²) (docs/paper-corrections.md). With k_a = k_rs = k_rd = 1 and no
moving obstacle the two maps are the same map; FCD is `CellMap` with unit gains and every obstacle in
the static sum.

Obstacle distance R, two modes:
- "centre" (as printed): distance to the obstacle's centre. The paper's obstacles are small cylinders,
  for which this is a fair proxy; the paper reproduction uses it.
- "surface" (default everywhere else): distance to the footprint surface inflated by the quad's
  radius, `obstacle.distance(p) − quad_radius`. A centre distance means nothing for a 4 m wall or a box:
  its repulsion would peak in the middle and vanish along the faces the quad actually hits.
R ≤ 0 (the centre itself, or inside the inflated footprint) is the singularity of 1/R: the cell gets the
clip value 300, as do neighbours outside the arena (the walls).

Evaluation. A decision needs only the eight neighbours of the current cell, so `CellMap.neighbour_values`
evaluates those eight centres directly: O(obstacles) per tick and independent of the grid size. The
whole map (`CellMap.array`) is computed, vectorised, only on request (figures, recordings); both go
through the same element-wise arithmetic in the same order, so they agree bit for bit. The goal and
static terms come first in every sum, so a planner whose static obstacles stay the same keeps them for
the whole grid (`CellMap.static_array`, passed back as `static_part`) and then evaluates only the moving
terms: the same floats. A planner that keeps the static part also keeps it padded by the patch radius
(`PaddedPart`): a decision's patch is then a slice of it (`CellMap.patch`), with its moving terms added
by a kernel (quadplan.kernels.cells.window) operation for operation as `_plus_moving` (tests/test_cells.py).
While the static obstacles change (under position noise they seem to move every tick) the padded part is
the goal term alone and the static terms are added the same way.

Moving obstacles enter at their observed position now, or, with `lookahead` > 0 s (off by default),
at position + lookahead · velocity: a short constant-velocity prediction the paper does not make.
"""

from __future__ import annotations

import functools
import math
import operator
from dataclasses import dataclass

import numpy as np

from quadplan.flight.airframe import QUAD_RADIUS
from quadplan.kernels import cells as kernels
from quadplan.planners import packing
from quadplan.planners.base import ObstacleState

CLIP = 300.0
"""The paper's limit on a cell value (Fig. 3: `if (A(I,J) > 300), (A(I,J) = 300)`)."""

NEIGHBOUR_OFFSETS = ((1, 0), (1, 1), (0, 1), (-1, 1), (-1, 0), (-1, -1), (0, -1), (1, -1))
"""Index steps to the eight neighbours in the fuzzy inputs' order u1..u8: 0°, 45°, …, 315° (0° = +x,
counter-clockwise)."""

DISTANCE_MODES = ("surface", "centre")


@dataclass(frozen=True)
class Gains:
    """The modified potential-field gains of eqs. (7)–(9)."""

    k_a: float = 1.0    # attraction of the goal, per metre of R_G
    k_rs: float = 1.0   # repulsion of a static obstacle, m (k_rs / R_s)
    k_rd: float = 1.0   # repulsion of a moving obstacle, m (k_rd / R_d)

    def __post_init__(self):
        if not (self.k_a > 0 and self.k_rs >= 0 and self.k_rd >= 0):
            raise ValueError(f"gains need k_a > 0 and k_rs, k_rd >= 0, got {self}")


FCD_GAINS = Gains(1.0, 1.0, 1.0)
"""Fig. 3 has no gains: A = R_G + Σ 1/R_O."""

FCDAPF_GAINS = {
    "surface": Gains(k_a=1.0, k_rs=0.25, k_rd=3.0),
    "centre": Gains(k_a=1.0, k_rs=1.0, k_rd=8.0),
}
"""Default FCDAPF gains per distance mode. The paper prints none; these make FCDAPF differ from FCD the
way the paper says it does (Figs. 10–11: shorter paths, and avoiding the mover). Only the ratios to k_a
matter for the decision (apart from where the clip at 300 starts), so k_a = 1 keeps F in metres of
goal distance, like FCD.

surface (R from the inflated footprint, R → 0 at contact, so 1/R is a hard barrier):
- k_rs = 0.25: a quarter of FCD's static repulsion, so the valleys of the map hug static obstacles and
  the path gets shorter (paper-static, kinematic point: 13.3 m against FCD's 14.9 m). Head on, or
  sliding along a wall, the descent settles where k_a = k_rs/R², at R = √(k_rs/k_a) = 0.5 m from the
  inflated surface: clearance stays about 0.4–0.5 m, room for a real controller's tracking error.
- k_rd = 3: a mover's repulsion twelve times the static one; its head-on balance is √3 ≈ 1.7 m and
  its gradient at 1 m three times the goal's, enough to turn aside at 1 m/s before a 0.6–1.5 m/s
  mover arrives (paper-dynamic, kinematic point: FCD grazes or penetrates the mover at 1.0–1.2 m/s,
  FCDAPF keeps ≥ 0.36 m).

centre (as printed, R to the obstacle's centre, so R at contact is the obstacle's radius plus the
quad's, 0.77 m for the paper's r = 0.5 m cylinders, and 1/R there is only 1.3: a soft barrier):
- k_rs = 1: any k_rs < 1 lets the descent cut through the paper's inflated cylinders (k_rs = 0.5:
  −0.13 m clearance), so on static worlds in centre mode FCDAPF coincides with FCD.
- k_rd = 8: the soft barrier needs a strong gain to keep a crossing mover off (k_rd = 3 grazes it at
  1 m/s; 8 keeps ≥ 0.2 m over mover speeds 0.6–1.5 m/s).
"""


@dataclass(frozen=True)
class CellGrid:
    """The approximate cell decomposition of an arena: square cells of side `cell` (m)."""

    size: tuple[float, float]
    cell: float = 0.1

    def __post_init__(self):
        if not self.cell > 0 or not (self.size[0] > 0 and self.size[1] > 0):
            raise ValueError(f"need cell > 0 and a positive arena, got cell={self.cell}, size={self.size}")

    @functools.cached_property
    def shape(self) -> tuple[int, int]:
        """(nx, ny): number of cells along x and y (a partial last cell counts as a cell)."""
        # The small tolerance keeps 10 m / 0.1 m at 100 cells despite 10 / 0.1 = 100.00000000000001.
        return (math.ceil(self.size[0] / self.cell - 1e-9), math.ceil(self.size[1] / self.cell - 1e-9))

    def cell_of(self, xy) -> tuple[int, int]:
        """The cell that contains point `xy` (clamped into the grid, so the far boundary belongs to it)."""
        nx, ny = self.shape
        i = min(max(math.floor(float(xy[0]) / self.cell), 0), nx - 1)
        j = min(max(math.floor(float(xy[1]) / self.cell), 0), ny - 1)
        return i, j

    def centre(self, cell) -> tuple[float, float]:
        """Centre (m) of cell (i, j)."""
        return ((cell[0] + 0.5) * self.cell, (cell[1] + 0.5) * self.cell)

    def centres(self, cells: np.ndarray) -> np.ndarray:
        """Centres (..., 2) of integer cells (..., 2)."""
        return (np.asarray(cells, dtype=float) + 0.5) * self.cell

    def inside(self, cells: np.ndarray) -> np.ndarray:
        """Whether each cell (..., 2) lies in the grid."""
        cells = np.asarray(cells)
        nx, ny = self.shape
        return (cells[..., 0] >= 0) & (cells[..., 0] < nx) & (cells[..., 1] >= 0) & (cells[..., 1] < ny)

    def neighbours(self, cell) -> np.ndarray:
        """The eight neighbour cells (8, 2) of `cell`, in direction order 0°, 45°, …, 315°."""
        return np.asarray(cell, dtype=int) + np.asarray(NEIGHBOUR_OFFSETS, dtype=int)


@dataclass(frozen=True)
class CellMap:
    """A weight map: the grid, the goal, a snapshot of obstacles and the formula's parameters.

    The map is a pure function of the cell; nothing is stored per cell. FCD freezes one `CellMap` before
    take-off; FCDAPF makes a new one from every observation.
    """

    grid: CellGrid
    goal: tuple[float, float]
    static: tuple[ObstacleState, ...] = ()
    moving: tuple[ObstacleState, ...] = ()
    gains: Gains = FCD_GAINS
    distance: str = "surface"
    quad_radius: float = QUAD_RADIUS
    clip: float = CLIP
    lookahead: float = 0.0          # s of constant-velocity prediction for moving obstacles

    def __post_init__(self):
        if self.distance not in DISTANCE_MODES:
            raise ValueError(f"distance must be one of {DISTANCE_MODES}, got {self.distance!r}")
        if self.lookahead < 0:
            raise ValueError("lookahead must be >= 0 s")

    @classmethod
    def fcd(cls, grid: CellGrid, goal, obstacles, **kwargs) -> CellMap:
        """Fig. 3: A = R_G + Σ 1/R_O over every obstacle where it stands in `obstacles`."""
        return cls(grid, tuple(map(float, goal)), static=tuple(obstacles), gains=FCD_GAINS, **kwargs)

    @classmethod
    def fcdapf(cls, grid: CellGrid, goal, static, moving, gains: Gains | None = None, **kwargs) -> CellMap:
        """Eq. (10): F = k_a·R_G + Σ k_rs/R_s + Σ k_rd/R_d (gains default per distance mode)."""
        gains = gains or FCDAPF_GAINS[kwargs.get("distance", "surface")]
        return cls(grid, tuple(map(float, goal)), static=tuple(static), moving=tuple(moving), gains=gains,
                   **kwargs)

    # -- the formula -------------------------------------------------------------------------------

    def _obstacle_range(self, obstacle: ObstacleState, points: np.ndarray, position) -> np.ndarray:
        """R_O of eqs. (8)–(9): distance (m) from points to the obstacle, per the distance mode."""
        if self.distance == "centre":
            d = points - np.asarray(position, dtype=float)
            return np.hypot(d[..., 0], d[..., 1])
        return obstacle.distance(points, position) - self.quad_radius

    def _repulsion(self, gain: float, r: np.ndarray) -> np.ndarray:
        # gain / R, and +inf at and inside the singularity so that the sum clips to 300 there.
        return np.divide(gain, r, out=np.full_like(r, np.inf), where=r > 0)

    def weights_at(self, points) -> np.ndarray:
        """F (or A) at points (..., 2), clipped at `clip`. Arena bounds are not applied here."""
        points = np.asarray(points, dtype=float)
        return self._plus_moving(self._goal_and_static(points), points)

    def _goal_and_static(self, points: np.ndarray) -> np.ndarray:
        return self._plus_static(self._goal_term(points), points)

    def _goal_term(self, points: np.ndarray) -> np.ndarray:
        d = points - np.asarray(self.goal, dtype=float)
        return self.gains.k_a * np.hypot(d[..., 0], d[..., 1])

    def _plus_static(self, value: np.ndarray, points: np.ndarray) -> np.ndarray:
        # One obstacle at a time, always in the same order: the sum is the same float for any batch.
        for obstacle in self.static:
            r = self._obstacle_range(obstacle, points, obstacle.position)
            value = value + self._repulsion(self.gains.k_rs, r)
        return value

    def _plus_moving(self, value: np.ndarray, points: np.ndarray) -> np.ndarray:
        for obstacle in self.moving:
            position = obstacle.position + self.lookahead * np.asarray(obstacle.velocity, dtype=float)
            r = self._obstacle_range(obstacle, points, position)
            value = value + self._repulsion(self.gains.k_rd, r)
        return np.minimum(value, self.clip)

    # -- cells -------------------------------------------------------------------------------------

    def values(self, cells, static_part: np.ndarray | None = None) -> np.ndarray:
        """Values of integer cells (..., 2); cells outside the arena get the clip value (walls).

        static_part: this map's `static_array()` (or that of a map with `same_static`), kept by the
        caller: then only the moving terms are evaluated. The floats are the same."""
        cells = np.asarray(cells, dtype=int)
        inside = self.grid.inside(cells)
        if static_part is None:
            value = self.weights_at(self.grid.centres(cells))
        else:
            # Cells outside the grid read some other cell here; `where` below gives them the wall value.
            part = static_part.take(cells[..., 0] * static_part.shape[1] + cells[..., 1], mode="wrap")
            value = self._plus_moving(part, self.grid.centres(cells))
        return np.where(inside, value, self.clip)

    def patch(self, centre, radius: int, padded: PaddedPart) -> list[list[float]]:
        """Values of the (2 radius + 1)² cells around `centre` (a cell of the grid), index [di + radius][dj +
        radius]: the same floats as `values(offsets + centre)`, sliced from `padded` (radius <= padded.pad):
        this map's static part (or that of a map with `same_static`: only the moving terms are added), or
        its goal term only (`padded.static` False: the static terms are added too, while they change)."""
        i, j = centre[0] + padded.pad - radius, centre[1] + padded.pad - radius
        return self._window(padded, i, j, 2 * radius + 1, 2 * radius + 1).tolist()

    def whole(self, padded: PaddedPart) -> np.ndarray:
        """The whole map, as `array`, sliced from `padded` as `patch` slices a decision's cells (the kept
        terms are not evaluated again): the same floats."""
        nx, ny = self.grid.shape
        return self._window(padded, padded.pad, padded.pad, nx, ny)

    def _window(self, padded: PaddedPart, i0: int, j0: int, rows: int, cols: int) -> np.ndarray:
        """The values of padded cells [i0, i0 + rows) x [j0, j0 + cols): `padded` sliced, the terms it does not
        hold added (the moving ones, and the static ones to a goal-only part), walls outside the grid."""
        statics = () if padded.static else self.static
        if not self.moving and not statics and self.clip == padded.clip:
            return padded.clipped[i0:i0 + rows, j0:j0 + cols].copy()   # no term to add: made once
        out = np.empty((rows, cols))
        kernels.window(padded.part, padded.centres, padded.inside, i0, j0, out, _packed(statics),
                       float(self.gains.k_rs), _packed(self.moving), float(self.gains.k_rd), float(self.lookahead),
                       self.distance == "centre", float(self.quad_radius), float(self.clip))
        return out

    def value(self, cell) -> float:
        """Value of one cell."""
        return float(self.values(np.asarray(cell, dtype=int)[None])[0])

    def neighbour_values(self, cell) -> list[float]:
        """The fuzzy inputs u1..u8: values of the eight neighbours of `cell` at 0°, 45°, …, 315°."""
        return self.values(self.grid.neighbours(cell)).tolist()

    def array(self, static_part: np.ndarray | None = None) -> np.ndarray:
        """The whole map, shape (nx, ny), index [i, j] = [x index, y index]. For figures and recordings.
        static_part: as for `values`."""
        points = self._all_centres()
        return self._plus_moving(self._goal_and_static(points) if static_part is None else static_part, points)

    def static_array(self) -> np.ndarray:
        """The goal and static-obstacle terms over the whole grid (unclipped): they come first in every sum.
        The static terms are added by a kernel, in the order of `_goal_and_static`."""
        points = self._all_centres()
        value = self._goal_term(points)
        if not self.static:
            return value
        out = np.empty(value.shape)
        kernels.static_terms(value, points, _packed(self.static), float(self.gains.k_rs), self.distance == "centre",
                             float(self.quad_radius), out)
        return out

    def goal_array(self) -> np.ndarray:
        """The goal term over the whole grid: the static part of this map without its static obstacles."""
        return self._goal_term(self._all_centres())

    def same_static(self, other: CellMap) -> bool:
        """Whether `other` has this map's grid, goal, parameters and static obstacles (the same objects)."""
        # The obstacles first: under noise they are new every tick.
        return (len(self.static) == len(other.static) and all(map(operator.is_, self.static, other.static))
                and (self.grid is other.grid or self.grid == other.grid) and self.goal == other.goal
                and (self.gains is other.gains or self.gains == other.gains)
                and self.distance == other.distance and self.quad_radius == other.quad_radius)

    def remade(self, goal: tuple[float, float], static: tuple, moving: tuple, quad_radius: float) -> CellMap:
        """This map's grid, gains and parameters (validated when it was made) with another goal, radius and
        obstacles: the map the constructor would make, without its cost every tick."""
        new = object.__new__(type(self))
        d = new.__dict__
        d.update(self.__dict__)
        d["goal"], d["static"], d["moving"], d["quad_radius"] = goal, static, moving, quad_radius
        return new

    def _all_centres(self) -> np.ndarray:
        nx, ny = self.grid.shape
        return self.grid.centres(np.stack(np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij"), axis=-1))


def _packed(obstacles) -> tuple:
    """(positions, velocities, shapes) of the obstacles, as the kernels take them."""
    if not obstacles:
        return _NONE
    return (*packing.states(obstacles), packing.shapes(obstacles))


_NONE = (np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 6)))


class PaddedPart:
    """A map's goal-and-static part (`CellMap.static_array`, or with `static` False its goal term only,
    `CellMap.goal_array`) padded by `pad` cells on every side, with the centres of the padded cells, which
    of them are inside the grid, and the part as a map without moving obstacles gives it (clipped at
    `clip`, walls outside): what `CellMap.patch` slices. Made once per part; the floats are those
    `CellMap.values` computes cell by cell."""

    def __init__(self, grid: CellGrid, static_part: np.ndarray, pad: int, clip: float = CLIP, static: bool = True):
        nx, ny = grid.shape
        if static_part.shape != (nx, ny) or pad < 0:
            raise ValueError("static_part must have the grid's shape, pad >= 0")
        self.pad, self.clip, self.static = int(pad), float(clip), bool(static)
        self.part = np.zeros((nx + 2 * pad, ny + 2 * pad))
        self.part[pad:pad + nx, pad:pad + ny] = static_part
        self.inside = np.zeros(self.part.shape, dtype=bool)
        self.inside[pad:pad + nx, pad:pad + ny] = True
        cells = np.stack(np.meshgrid(np.arange(-pad, nx + pad), np.arange(-pad, ny + pad), indexing="ij"), axis=-1)
        self.centres = grid.centres(cells)
        self.clipped = np.where(self.inside, np.minimum(self.part, self.clip), self.clip)

"""The fcd, fcdapf and fcd-online planners (quadplan/planners/fcd.py) on synthetic observations.

A kinematic point that moves to each setpoint (at most `speed` per second toward a position setpoint,
or exactly at a velocity setpoint) stands in for the quadrotor: a test harness only, no MuJoCo.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from quadplan.planners import REGISTRY, make_planner
from quadplan.planners.base import Observation, ObstacleState, PlannerStuck
from quadplan.planners.cells import FCDAPF_GAINS, NEIGHBOUR_OFFSETS, CellGrid, CellMap, Gains
from quadplan.planners.fcd import FCD, FCDAPF, FCDOnline

R_QUAD = 0.27
ARENA = (10.0, 10.0)


def cylinder(x, y, r, moving=False, velocity=(0.0, 0.0), name="c"):
    return ObstacleState(name, "cylinder", np.array([x, y], float), np.array(velocity, float), radius=r,
                         moving=moving)


def box(x, y, sx, sy, name="b"):
    return ObstacleState(name, "box", np.array([x, y], float), np.zeros(2), half_size=(sx / 2, sy / 2))


def observe(t, xy, goal, obstacles, tolerance=0.3, arena=ARENA):
    return Observation(time=t, position=np.array([xy[0], xy[1], 1.0]), velocity=np.zeros(3), yaw=0.0,
                       goal=np.array(goal, float), goal_tolerance=tolerance, arena=arena, altitude=1.0,
                       quad_radius=R_QUAD, obstacles=tuple(obstacles))


def fly(planner, start, goal, world, dt=0.05, t_max=60.0, tolerance=0.3, arena=ARENA):
    """Run the kinematic point; `world(t)` gives the obstacles at time t. Returns (status, t, path,
    min clearance to the inflated footprints, setpoints)."""
    xy = np.array(start, float)
    path, setpoints, clearance = [xy.copy()], [], math.inf
    planner.reset(observe(0.0, xy, goal, world(0.0), tolerance, arena))
    t = 0.0
    while t < t_max:
        obstacles = world(t)
        clearance = min([clearance] + [float(o.distance(xy)) - R_QUAD for o in obstacles])
        if math.dist(xy, goal) < tolerance:
            return "success", t, np.array(path), clearance, setpoints
        sp = planner.plan(observe(t, xy, goal, obstacles, tolerance, arena))
        setpoints.append(sp)
        if sp.velocity is not None:
            xy = xy + np.array(sp.velocity) * dt
        else:
            step = np.array(sp.position) - xy
            n = np.linalg.norm(step)
            xy = xy + (step if n <= planner.speed * dt else step / n * planner.speed * dt)
        path.append(xy.copy())
        t += dt
    return "timeout", t, np.array(path), clearance, setpoints


def static(*obstacles):
    return lambda t: list(obstacles)


def path_length(path):
    return float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())


PLANNERS = [FCD, FCDAPF, FCDOnline]
VARIANTS = [dict(), dict(follow="next"), dict(follow="continuous"), dict(rules="mamdani"),
            dict(rules="mamdani", follow="grid"), dict(distance="centre")]


def test_registered_by_name():
    for cls in PLANNERS:
        assert REGISTRY[cls.name] is cls
    assert isinstance(make_planner("fcdapf", cell=0.2, rules="mamdani"), FCDAPF)
    assert {"fcd", "fcdapf", "fcd-online"} <= set(REGISTRY)


@pytest.mark.parametrize("cls", PLANNERS)
@pytest.mark.parametrize("params", VARIANTS)
def test_reaches_the_goal_in_an_empty_arena(cls, params):
    status, t, path, _, _ = fly(cls(**params), (1.0, 1.0), (9.0, 10.0), static())
    assert status == "success"
    # At worst the octile detour of the grid (≤ 8.3 % longer than the straight line).
    assert path_length(path) <= 1.09 * math.dist((1, 1), (9, 10))


@pytest.mark.parametrize("cls", PLANNERS)
@pytest.mark.parametrize("params", VARIANTS)
def test_flies_around_a_single_pillar(cls, params):
    pillar = cylinder(5.0, 5.2, 0.6)
    status, t, path, clearance, _ = fly(cls(**params), (1.0, 1.0), (9.0, 9.0), static(pillar))
    assert status == "success"
    assert clearance > 0.05            # went round the inflated pillar, not through it


def test_paper_static_world_fcdapf_is_shorter_than_fcd():
    world = static(cylinder(3, 3, 0.5), cylinder(3, 6, 0.5), cylinder(6, 2.5, 0.5), cylinder(6, 7, 0.5))
    lengths = {}
    for cls in (FCD, FCDAPF):
        status, _, path, clearance, _ = fly(cls(), (1.0, 1.0), (9.0, 10.0), world)
        assert status == "success" and clearance > 0.2
        lengths[cls.name] = path_length(path)
    assert lengths["fcdapf"] < lengths["fcd"] - 0.5


def test_setpoints_of_each_follow_mode():
    goal, obstacles = (9.0, 10.0), [cylinder(5, 5, 0.5)]
    grid = CellGrid(ARENA, 0.1)
    for follow in ("grid", "continuous"):
        planner = FCDAPF(follow=follow, speed=1.3)
        obs = observe(0.0, (1.03, 1.07), goal, obstacles)
        planner.reset(obs)
        sp = planner.plan(obs)
        assert sp.velocity is not None and math.hypot(*sp.velocity) == pytest.approx(1.3)
    planner = FCD(follow="next")
    obs = observe(0.0, (1.03, 1.07), goal, obstacles)
    planner.reset(obs)
    sp = planner.plan(obs)
    here = grid.cell_of(obs.xy)
    centres = [grid.centre((here[0] + di, here[1] + dj)) for di, dj in NEIGHBOUR_OFFSETS]
    assert any(sp.position == pytest.approx(c) for c in centres)
    # Held until captured (within K/2), then re-decided from the new cell.
    sp2 = planner.plan(observe(0.05, (1.06, 1.07), goal, obstacles))
    assert sp2.position == sp.position
    sp3 = planner.plan(observe(0.1, sp.position, goal, obstacles))
    assert sp3.position != sp.position


def test_grid_roll_out_follows_the_paper_decision():
    planner = FCD()
    obs = observe(0.0, (2.02, 2.04), (9.0, 10.0), [cylinder(4, 4, 0.5)])
    planner.reset(obs)
    planner.plan(obs)
    d = planner.debug()
    assert set(d) >= {"neighbours", "heading", "target", "cell", "value", "rollout"}
    here, u = d["cell"], d["neighbours"]
    k = int(np.argmin(u))
    assert d["heading"] == pytest.approx(k * math.pi / 4)
    first = d["rollout"][0]
    assert first == (here[0] + NEIGHBOUR_OFFSETS[k][0], here[1] + NEIGHBOUR_OFFSETS[k][1])
    assert 1 <= len(d["rollout"]) <= planner.ahead
    assert d["target"] == pytest.approx(CellGrid(ARENA, 0.1).centre(d["rollout"][-1]))


@pytest.mark.parametrize("cls", PLANNERS)
@pytest.mark.parametrize("rules", ["paper", "mamdani"])
def test_neighbours_equal_the_full_map(cls, rules):
    mover = cylinder(6.0, 3.0, 0.3, moving=True, velocity=(-1.0, 0.5))
    obstacles = [cylinder(3, 3, 0.5), box(6.0, 7.0, 2.0, 0.5), mover]
    planner = cls(rules=rules)
    planner.reset(observe(0.0, (1.0, 1.0), (9.0, 10.0), obstacles))
    for xy in [(1.0, 1.0), (4.23, 2.17), (0.01, 9.99), (8.5, 9.5)]:
        planner.plan(observe(0.5, xy, (9.0, 10.0), obstacles))
        full = planner.weight_map()
        d = planner.debug()
        i, j = d["cell"]
        expected = [full[i + di, j + dj] if 0 <= i + di < 100 and 0 <= j + dj < 100 else 300.0
                    for di, dj in NEIGHBOUR_OFFSETS]
        assert d["neighbours"] == expected
        assert d["value"] == full[i, j]


def test_fcd_keeps_its_t0_map_while_fcdapf_sees_the_mover():
    goal = (9.0, 10.0)
    start_mover = cylinder(8.0, 2.0, 0.4, moving=True, velocity=(-1.0, 1.0), name="m")
    moved = cylinder(4.0, 6.0, 0.4, moving=True, velocity=(-1.0, 1.0), name="m")
    pillar = cylinder(2.0, 8.0, 0.5, name="p")
    planners = {cls.name: cls() for cls in PLANNERS}
    for p in planners.values():
        p.reset(observe(0.0, (1.0, 1.0), goal, [pillar, start_mover]))
    before = {name: p.weight_map() for name, p in planners.items()}
    for p in planners.values():
        p.plan(observe(4.0, (3.5, 3.0), goal, [pillar, moved]))
    after = {name: p.weight_map() for name, p in planners.items()}

    # FCD's map is the one made before take-off, with the mover at its t = 0 position.
    t0 = CellMap.fcd(CellGrid(ARENA, 0.1), goal, [pillar, start_mover], quad_radius=R_QUAD).array()
    assert np.array_equal(after["fcd"], before["fcd"]) and np.array_equal(after["fcd"], t0)
    near_now = (slice(35, 46), slice(55, 66))        # cells around (4, 6) m
    near_t0 = (slice(75, 86), slice(15, 26))         # cells around (8, 2) m
    for name in ("fcdapf", "fcd-online"):
        rise = after[name][near_now] - before[name][near_now]
        assert np.all(rise > 0) and rise.max() > 1.0
        assert np.all(after[name][near_t0] < before[name][near_t0])
    # FCDAPF weighs the mover more than FCD's unit gain does.
    gains = FCDAPF_GAINS["surface"]
    assert gains.k_rd > 1.0
    x = CellMap.fcdapf(CellGrid(ARENA, 0.1), goal, [pillar], [moved], Gains(gains.k_a, gains.k_rs, 0.0),
                       quad_radius=R_QUAD).array()
    assert np.all(after["fcdapf"][near_now] >= x[near_now])


def test_fcdapf_avoids_a_crossing_mover_that_fcd_hits():
    # The paper's dynamic experiment in spirit: a mover from (9, 1) to (1, 7) across the quad's line.
    a, b = np.array([9.0, 1.0]), np.array([1.0, 7.0])
    unit, length, speed = (b - a) / 10.0, 10.0, 1.2

    def world(t):
        s = min(speed * t, length)
        v = unit * speed if speed * t < length else np.zeros(2)
        return [cylinder(5, 7, 0.5, name="s"), cylinder(*(a + unit * s), 0.3, moving=True, velocity=v, name="m")]

    def mover_clearance(planner):
        status, t, path, _, _ = fly(planner, (1.0, 1.0), (9.0, 10.0), world)
        ts = np.arange(len(path)) * 0.05
        movers = [world(ti)[1] for ti in ts]
        return status, min(float(m.distance(p)) - R_QUAD for m, p in zip(movers, path, strict=True))

    status, fcd_clearance = mover_clearance(FCD())
    assert fcd_clearance < 0                      # FCD flies through where the mover is
    status, apf_clearance = mover_clearance(FCDAPF())
    assert status == "success" and apf_clearance > 0.2


def u_trap(y_centre):
    """Three boxes forming a U open toward the start (x < 3), the goal behind its back wall."""
    return [box(5.0, y_centre, 0.4, 3.0, name="back"), box(4.2, y_centre + 1.3, 2.0, 0.4, name="top"),
            box(4.2, y_centre - 1.3, 2.0, 0.4, name="bottom")]


@pytest.mark.parametrize("cls", PLANNERS)
@pytest.mark.parametrize("follow", ["grid", "next", "continuous"])
def test_u_trap_local_minimum_raises(cls, follow):
    # Centred on a row of cell centres: a strict local minimum on the axis of the U.
    planner = cls(follow=follow)
    with pytest.raises(PlannerStuck, match="local minimum at cell") as info:
        fly(planner, (1.0, 5.05), (9.0, 5.05), static(*u_trap(5.05)))
    assert planner.name in str(info.value)


def test_u_trap_on_a_cell_boundary_is_a_tied_minimum_and_raises():
    # Centred on a cell boundary, the minimum is shared by two rows: no cell is strictly below all its
    # neighbours, but no neighbour is lower either, and that is what counts.
    planner = FCD()
    with pytest.raises(PlannerStuck, match="local minimum"):
        fly(planner, (1.0, 5.0), (9.0, 5.0), static(*u_trap(5.0)))
    d = planner.debug()
    assert d["value"] == min(d["neighbours"])
    assert abs(d["cell"][1] - 49.5) == 0.5            # on one of the two rows either side of y = 5


def feed(planner, points, dt=0.05, goal=(9.0, 9.0)):
    """Call plan() along a given sequence of positions (the planner's setpoints are ignored)."""
    planner.reset(observe(0.0, points[0], goal, []))
    for k, xy in enumerate(points):
        planner.plan(observe(k * dt, xy, goal, []))


def test_oscillation_is_path_flown_inside_a_small_disc():
    t = np.arange(0, 10, 0.05)
    circling = np.c_[3 + 0.4 * np.cos(t / 0.4), 3 + 0.4 * np.sin(t / 0.4)]    # 1 m/s round a 0.4 m circle
    with pytest.raises(PlannerStuck, match="oscillating: flew 4.0") as info:
        feed(FCD(), circling)
    assert "around (3.40, 3.00) m" in str(info.value)
    feed(FCD(), circling[:75])                                                  # 3.75 m: not yet
    creeping = np.c_[2 + 0.05 * t, 2 + 0.05 * t]                                # 5 cm/s straight on
    feed(FCD(), creeping)
    jitter = 4 + np.random.default_rng(0).normal(0, 0.005, (20 * len(t), 2))   # hovering for 100 s
    feed(FCD(), jitter)
    with pytest.raises(PlannerStuck, match="oscillating"):
        feed(FCD(churn=2.5), circling[:55])                                     # 2.7 m of circling


def test_local_minimum_with_moving_obstacles_waits_patience():
    far_mover = cylinder(9.0, 1.0, 0.2, moving=True, velocity=(0.0, 0.1))
    world = static(*u_trap(5.05), far_mover)
    seen = {}
    for planner in (FCD(), FCDAPF(patience=2.0), FCDOnline(patience=0.5)):
        with pytest.raises(PlannerStuck, match="local minimum") as info:
            fly(planner, (1.0, 5.05), (9.0, 5.05), world)
        seen[planner.name] = (planner.debug(), str(info.value))
    # FCD's map cannot change: it stops at the first minimum. The online ones wait their patience.
    assert "stuck_since" not in seen["fcd"][0]
    for name, patience in (("fcdapf", 2.0), ("fcd-online", 0.5)):
        debug, message = seen[name]
        assert "with moving obstacles" in message
        assert float(message.split(", for ")[1].split(" s")[0]) >= patience


def test_patience_is_measured_in_sim_time():
    far_mover = cylinder(9.0, 1.0, 0.2, moving=True, velocity=(0.0, 0.1))
    obstacles = [*u_trap(5.05), far_mover]
    planner = FCDAPF(patience=1.0)
    with pytest.raises(PlannerStuck):
        fly(planner, (1.0, 5.05), (9.0, 5.05), static(*obstacles))
    since = planner.debug()["stuck_since"]
    # At the minimum it holds its cell; before `since + patience` it does not raise.
    cell = planner.debug()["cell"]
    xy = CellGrid(ARENA, 0.1).centre(cell)
    fresh = FCDAPF(patience=1.0)
    fresh.reset(observe(0.0, (1.0, 5.05), (9.0, 5.05), obstacles))
    sp = fresh.plan(observe(since, xy, (9.0, 5.05), obstacles))
    assert sp.position == pytest.approx(xy)
    fresh.plan(observe(since + 0.99, xy, (9.0, 5.05), obstacles))
    with pytest.raises(PlannerStuck, match="for 1.00 s"):
        fresh.plan(observe(since + 1.0, xy, (9.0, 5.05), obstacles))


@pytest.mark.parametrize("cell", [0.1, 0.5])
def test_heads_into_the_goal_cell(cell):
    # With a tolerance far below the cell size the point must still settle on the goal.
    planner = FCDAPF(cell=cell)
    status, t, path, _, setpoints = fly(planner, (1.0, 1.0), (7.3, 6.1), static(cylinder(4, 4, 0.4)),
                                        tolerance=0.01)
    assert status == "success"
    assert setpoints[-1].position == pytest.approx((7.3, 6.1))


def test_goal_on_the_arena_boundary():
    status, *_ = fly(FCD(), (5.0, 1.0), (9.0, 10.0), static(), tolerance=0.05)
    assert status == "success"


def test_flat_tick_cost_does_not_scan_the_grid():
    # The map is evaluated only around the quad: a finer grid must not change what a tick evaluates. The
    # goal-and-static part over the whole grid is made once, on the second tick with the same statics.
    calls, wholes = [], []

    class Counting(CellMap):
        def values(self, cells, static_part=None):
            calls.append(np.asarray(cells).size // 2)
            return super().values(cells, static_part)

        def patch(self, centre, radius, padded):
            calls.append((2 * radius + 1) ** 2)
            return super().patch(centre, radius, padded)

        def static_array(self):
            wholes.append(self.grid.shape)
            return super().static_array()

    class CountingFCDAPF(FCDAPF):
        name = "counting"

        def _make_map(self, grid, obs):
            m = super()._make_map(grid, obs)
            return Counting(**{f: getattr(m, f) for f in m.__dataclass_fields__})

    pillar = cylinder(5, 5, 0.5)
    for cell in (0.2, 0.025):
        calls.clear()
        wholes.clear()
        planner = CountingFCDAPF(cell=cell)
        planner.reset(observe(0.0, (1.0, 1.0), (9.0, 10.0), [pillar]))
        for k in range(4):
            planner.plan(observe(0.05 * k, (1.0, 1.0 + 0.05 * k), (9.0, 10.0), [pillar]))
            assert calls[-1] == (2 * planner.ahead + 1) ** 2
        assert len(calls) == 4 and wholes == [planner._grid.shape]


@pytest.mark.parametrize("ahead", [1, 2, 3, 6])
@pytest.mark.parametrize("noisy", [False, True])
def test_the_patch_holds_every_cell_the_roll_out_reads(ahead, noisy):
    """A patch of radius `ahead` (the roll-out asks for the neighbours of its cells but the last) gives the
    ticks of a patch much larger: no read falls outside it (where a list index would wrap around)."""

    class Wide(FCDAPF):
        _radius = property(lambda self: self.ahead + 5)

    rng = np.random.default_rng(ahead)
    planners = [FCDAPF(ahead=ahead), Wide(ahead=ahead)]
    assert planners[0]._radius == ahead and planners[1]._radius == ahead + 5
    xy = np.array([1.0, 1.0])
    for k in range(120):
        jitter = rng.normal(0.0, 0.05 if noisy else 0.0, (3, 2))
        obstacles = (cylinder(3 + jitter[0, 0], 3 + jitter[0, 1], 0.5), cylinder(6 + jitter[1, 0], 6.5, 0.7),
                     cylinder(5.0 - 0.03 * k, 2.0 + 0.04 * k + jitter[2, 1], 0.3, moving=True, velocity=(-0.6, 0.8)))
        obs = observe(0.05 * k, xy, (9.0, 9.0), obstacles)
        try:
            a = planners[0].plan(obs)
        except PlannerStuck as e:
            with pytest.raises(PlannerStuck, match=str(e)[:20]):
                planners[1].plan(obs)
            break
        assert a == planners[1].plan(obs) and planners[0].debug() == planners[1].debug()
        v = np.asarray(a.velocity if a.velocity is not None else np.subtract(a.position, xy))
        xy = xy + 0.05 * v / max(np.hypot(*v), 1e-9)
    assert k > 40


def test_parameters_are_validated():
    for bad in (dict(rules="x"), dict(distance="edge"), dict(follow="astar"), dict(cell=0), dict(speed=0),
                dict(ahead=0), dict(confine=0), dict(churn=0.5)):
        with pytest.raises(ValueError):
            FCD(**bad)
    with pytest.raises(ValueError):
        FCDAPF(k_a=0)
    with pytest.raises(ValueError):
        FCDAPF(lookahead=-0.1)
    assert FCD(rules="mamdani").follow == "continuous" and FCD().follow == "grid"
    assert FCDAPF().gains == FCDAPF_GAINS["surface"]
    assert FCDAPF(distance="centre").gains == FCDAPF_GAINS["centre"]
    assert FCDAPF(k_rd=5.0).gains.k_rd == 5.0
    assert FCD().weight_map() is None


def test_fcdapf_weight_map_follows_the_static_obstacles_it_is_shown():
    """weight_map keeps the goal-and-static part between ticks; a new static set must not reuse it."""
    goal = (9.0, 10.0)
    mover = cylinder(8.0, 2.0, 0.4, moving=True, velocity=(-1.0, 1.0), name="m")
    planner = FCDAPF()
    planner.reset(observe(0.0, (1.0, 1.0), goal, [cylinder(2.0, 8.0, 0.5, name="p"), mover]))
    planner.weight_map()
    for t, statics in [(0.5, [cylinder(5.0, 5.0, 0.5, name="p")]), (1.0, [box(6.0, 7.0, 2.0, 0.5)])]:
        obstacles = [*statics, cylinder(8.0 - t, 2.0 + t, 0.4, moving=True, velocity=(-1.0, 1.0), name="m")]
        planner.plan(observe(t, (1.0, 1.0), goal, obstacles))
        fresh = CellMap.fcdapf(CellGrid(ARENA, 0.1), goal, statics, obstacles[-1:], quad_radius=R_QUAD).array()
        assert np.array_equal(planner.weight_map(), fresh)


@pytest.mark.parametrize("cls", [FCDAPF, FCDOnline])
def test_online_map_kept_for_the_same_obstacles_gives_the_same_ticks(cls):
    """A world without movers hands the planner one obstacles tuple every tick: the online planners keep
    their map (and its padded static part) then. The ticks are those of a planner that remakes it."""
    obstacles = (cylinder(3, 3, 0.5), cylinder(6, 6.5, 0.7), cylinder(4.5, 5.0, 0.3))
    kept, remade = cls(), cls()
    xy = np.array([1.0, 1.0])
    for k in range(120):
        obs = observe(0.05 * k, xy, (9.0, 9.0), obstacles)
        remade._map_of = None                           # never the same tuple: a new map every tick
        try:
            a = kept.plan(obs)
        except PlannerStuck as e:
            with pytest.raises(PlannerStuck, match=str(e)[:20]):
                remade.plan(obs)
            break
        b = remade.plan(obs)
        assert a == b and kept.debug() == remade.debug()
        if k > 2:
            assert kept._map is not remade._map and kept._map_of is obstacles
        v = np.asarray(a.velocity if a.velocity is not None else np.subtract(a.position, xy))
        xy = xy + 0.05 * v / max(np.hypot(*v), 1e-9)
    assert np.array_equal(kept.weight_map(), remade.weight_map())


@pytest.mark.parametrize("cls", [FCDAPF, FCDOnline])
def test_static_obstacles_that_seem_to_move_give_the_ticks_of_a_map_made_afresh(cls):
    """Under position noise the static obstacles are new, slightly moved, every tick: the planner adds their
    terms in each patch, to its goal term padded once. Its ticks are those of the full map of each
    observation, evaluated cell by cell (`CellMap.neighbour_values`, `value`)."""
    rng = np.random.default_rng(4)
    planner = cls()
    mover = cylinder(6.0, 2.0, 0.3, moving=True, velocity=(-0.4, 0.6))
    xy = np.array([1.0, 1.0])
    for k in range(60):
        jitter = rng.normal(0.0, 0.05, (3, 2))
        obstacles = (cylinder(3 + jitter[0, 0], 3 + jitter[0, 1], 0.5),
                     cylinder(6 + jitter[1, 0], 6.5 + jitter[1, 1], 0.7),
                     ObstacleState("b", "box", np.array([4.5, 5.0]) + jitter[2], np.zeros(2), half_size=(0.3, 0.2),
                                   yaw=0.3),
                     ObstacleState("m", "cylinder", mover.position + 0.05 * k * mover.velocity, mover.velocity,
                                   radius=0.3, moving=True))
        obs = observe(0.05 * k, xy, (9.0, 9.0), obstacles)
        try:
            sp = planner.plan(obs)
        except PlannerStuck:
            break
        d = planner.debug()
        cmap = planner._map
        assert d["neighbours"] == cmap.neighbour_values(d["cell"]) and d["value"] == cmap.value(d["cell"])
        if k >= 1:
            assert planner._static_part is None and planner._padded is not None and not planner._padded.static
        v = np.asarray(sp.velocity if sp.velocity is not None else np.subtract(sp.position, xy))
        xy = xy + 0.05 * v / max(np.hypot(*v), 1e-9)
    assert k > 20


def test_fcd_online_map_is_fcds_map_of_the_observation():
    """fcd-online keeps its static obstacles apart from the movers (so that their part is kept between
    ticks): the weights are exactly CellMap.fcd's over every observed obstacle."""
    mover = cylinder(5.0, 5.0, 0.4, moving=True, velocity=(0.3, -0.8))
    obstacles = (cylinder(3, 3, 0.5), cylinder(6, 6.5, 0.7), mover)
    planner = FCDOnline()
    obs = observe(0.0, (1.0, 1.0), (9.0, 9.0), obstacles)
    planner.plan(obs)
    reference = CellMap.fcd(planner._grid, obs.goal, obstacles, quad_radius=R_QUAD)
    assert planner._map.moving == (mover,)
    assert np.array_equal(planner._map.array(), reference.array())
    assert np.array_equal(planner.weight_map(), reference.array())

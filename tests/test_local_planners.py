"""Planners closed-loop on a kinematic point (a test harness, not the product, which flies MuJoCo).

The point follows the commanded velocity through a first-order lag (time constant 0.2 s), a crude
stand-in for the quadrotor's velocity loop so that a planner relying on instant response fails."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import pytest

from quadplan.flight.airframe import QUAD_RADIUS
from quadplan.planners.apf import APF
from quadplan.planners.astar import AStar
from quadplan.planners.base import Observation, ObstacleState, PlannerStuck
from quadplan.planners.dstar_lite import DStarLitePlanner
from quadplan.planners.follower import PathFollower
from quadplan.planners.straight import Straight
from quadplan.planners.thetastar import ThetaStar
from quadplan.planners.vo import VelocityObstacle

DT = 0.05          # s, planner tick
LAG = 0.2          # s, velocity response time constant


def cylinder(name, x, y, r, velocity=(0.0, 0.0)):
    v = np.asarray(velocity, dtype=float)
    return ObstacleState(name, "cylinder", np.array([x, y], dtype=float), v, radius=r, moving=bool(v.any()))


def box(name, x, y, sx, sy, yaw=0.0):
    return ObstacleState(name, "box", np.array([x, y], dtype=float), np.zeros(2), half_size=(sx / 2, sy / 2),
                         yaw=yaw)


@dataclass
class Outcome:
    reached: bool
    time: float
    min_clearance: float    # m, smallest distance between the quad's disc and any footprint


def fly(planner, start, goal, obstacles=(), arena=(10.0, 10.0), time_limit=40.0) -> Outcome:
    """Close the loop; moving obstacles move at constant velocity. PlannerStuck propagates."""
    p = np.asarray(start, dtype=float)
    v = np.zeros(2)
    goal = np.asarray(goal, dtype=float)
    clearance = math.inf
    for k in range(int(round(time_limit / DT))):
        t = k * DT
        now = tuple(replace(o, position=o.position + o.velocity * t) for o in obstacles)
        obs = Observation(time=t, position=np.array([p[0], p[1], 1.0]), velocity=np.array([v[0], v[1], 0.0]),
                          yaw=0.0, goal=goal, goal_tolerance=0.3, arena=arena, altitude=1.0,
                          quad_radius=QUAD_RADIUS, obstacles=now)
        if k == 0:
            planner.reset(obs)
        sp = planner.plan(obs)
        assert sp.velocity is not None and math.hypot(*sp.velocity) <= planner.speed + 1e-9
        v = v + (np.asarray(sp.velocity) - v) * (DT / LAG)
        p = p + v * DT
        for o in now:
            clearance = min(clearance, float(o.distance(p, position=o.position + o.velocity * DT)) - QUAD_RADIUS)
        if math.dist(p, goal) < 0.3:
            return Outcome(True, t + DT, clearance)
    return Outcome(False, time_limit, clearance)


GRID_PLANNERS = [AStar, ThetaStar, DStarLitePlanner]

# A U of boxes opening towards the start, the goal straight behind its bottom.
U_TRAP = (box("back", 5.6, 5.0, 0.4, 3.4), box("top", 4.5, 6.5, 2.6, 0.4), box("bottom", 4.5, 3.5, 2.6, 0.4))
# Three staggered walls: the straight line is blocked, the way through zig-zags.
SLALOM = (box("w1", 3.0, 6.5, 0.4, 7.0), box("w2", 5.5, 3.5, 0.4, 7.0), box("w3", 8.0, 6.5, 0.4, 7.0))
# A wall across the arena with one 1.2 m gap, off the straight line.
WALL_GAP = (box("left", 3.0, 5.0, 6.0, 0.4), box("right", 8.6, 5.0, 2.8, 0.4))


def test_apf_reaches_the_goal_in_an_open_field():
    out = fly(APF(), (1.0, 1.0), (9.0, 8.0))
    assert out.reached
    assert out.time < 1.3 * math.dist((1, 1), (9, 8)) + 3.0


def test_apf_avoids_a_single_pillar():
    out = fly(APF(), (1.0, 4.9), (9.0, 5.0), obstacles=(cylinder("c", 5.0, 5.0, 0.5),))
    assert out.reached and out.min_clearance > 0


def test_apf_is_stuck_in_a_u_trap_where_astar_gets_through():
    with pytest.raises(PlannerStuck, match="apf"):
        fly(APF(), (1.5, 5.0), (8.0, 5.0), obstacles=U_TRAP, time_limit=60.0)
    out = fly(AStar(), (1.5, 5.0), (8.0, 5.0), obstacles=U_TRAP)
    assert out.reached and out.min_clearance > 0


def test_apf_progress_rule_alone_reports_the_trap():
    # With the vanishing-gradient test off, the 0.5 m in 10 s progress rule must catch it.
    with pytest.raises(PlannerStuck, match="progress"):
        fly(APF(min_gradient=0.0), (1.5, 5.0), (8.0, 5.0), obstacles=U_TRAP, time_limit=60.0)


def test_apf_repulsion_is_the_sum_over_the_obstacles_in_range_and_kept_rows_change_nothing():
    """Every obstacle goes to the kernel: the same floats as the repulsion of only those whose bounding disc
    comes within rho0 (the others add no term); a planner that keeps its static rows across ticks gives
    the same floats as a fresh one, with movers packed anew, and new static objects replace the kept rows."""
    from quadplan.kernels import local
    from quadplan.planners import packing

    rng = np.random.default_rng(4)
    planner = APF(rho0=1.0)

    def shapes(n, moving):
        out = tuple(cylinder(f"c{k}", *rng.uniform(0, 10, 2), rng.uniform(0.1, 1.0)) if rng.random() < 0.5 else
                    box(f"b{k}", *rng.uniform(0, 10, 2), *rng.uniform(0.1, 3.0, 2), rng.uniform(-3, 3))
                    for k in range(n))
        return tuple(replace(o, velocity=rng.uniform(-1, 1, 2), moving=True) for o in out) if moving else out

    statics = shapes(6, False)
    for tick in range(300):
        if tick % 50 == 49:
            statics = shapes(int(rng.integers(0, 8)), False)       # another world: the kept rows replaced
        obstacles = statics + shapes(int(rng.integers(0, 4)), True)
        xy = rng.uniform(0, 10, 2)
        obs = Observation(time=0.0, position=np.array([*xy, 1.0]), velocity=np.zeros(3), yaw=0.0,
                          goal=np.array([9.0, 9.0]), goal_tolerance=0.2, arena=(10.0, 10.0), altitude=1.0,
                          quad_radius=QUAD_RADIUS, obstacles=obstacles)
        near = [(*packing.floats(o.position), 0.0, 0.0, *packing.footprint(o)[1]) for o in obstacles
                if math.hypot(*(np.asarray(o.position) - xy)) - o.bounding_radius - QUAD_RADIUS <= 1.0 + 1e-6]
        pruned = local.apf_repulsion(float(xy[0]), float(xy[1]), np.array(near, dtype=float).reshape(-1, 10),
                                     QUAD_RADIUS, 1.0, planner.eta, 1e-4, 0.01, 2.0)
        kept, fresh = planner.forces(obs), APF(rho0=1.0).forces(obs)
        assert np.array_equal(kept[1], np.array(pruned)) and np.array_equal(fresh[1], kept[1])
        assert np.array_equal(kept[0], fresh[0])


def head_on():
    # A pillar flying straight at the quad along the start-goal line.
    return (cylinder("mover", 8.0, 5.0, 0.5, velocity=(-1.0, 0.0)),)


def test_straight_collides_with_a_head_on_cylinder():
    assert fly(Straight(), (1.0, 5.0), (9.0, 5.0), obstacles=head_on()).min_clearance < 0


def test_vo_keeps_clear_of_a_head_on_cylinder():
    planner = VelocityObstacle()
    out = fly(planner, (1.0, 5.0), (9.0, 5.0), obstacles=head_on())
    assert out.reached and out.min_clearance > 0.05
    assert set(planner.debug()) >= {"velocity", "preferred", "path"}


def test_vo_keeps_clear_of_a_crossing_cylinder_among_static_pillars():
    obstacles = (cylinder("p1", 4.0, 3.0, 0.5), cylinder("p2", 6.0, 7.0, 0.5),
                 cylinder("mover", 5.0, 9.5, 0.5, velocity=(0.0, -0.8)))
    out = fly(VelocityObstacle(), (1.0, 1.0), (9.0, 9.0), obstacles=obstacles)
    assert out.reached and out.min_clearance > 0


def test_vo_adds_a_static_obstacle_seen_later_to_its_global_path():
    """Limited sensing: a wall across the straight line is out of view at the first plan. Once it is
    seen, it joins VO's static map and the global path goes round it (as the grid planners' memory)."""
    wall = box("wall", 5.0, 5.0, 0.4, 6.0)
    start, goal = np.array([1.0, 5.0]), np.array([9.0, 5.0])

    def observe(t, xy, obstacles):
        return Observation(time=t, position=np.array([xy[0], xy[1], 1.0]), velocity=np.zeros(3), yaw=0.0,
                           goal=goal, goal_tolerance=0.3, arena=(10.0, 10.0), altitude=1.0,
                           quad_radius=QUAD_RADIUS, obstacles=obstacles)

    vo = VelocityObstacle()
    vo.reset(observe(0.0, start, ()))
    vo.plan(observe(0.0, start, ()))
    blind = vo.route.path.copy()
    assert np.allclose(blind[:, 1], 5.0, atol=0.2)           # straight through where the wall stands
    vo.plan(observe(0.05, start + [0.05, 0.0], (wall,)))
    seen = vo.route.path
    inflated = QUAD_RADIUS + vo.margin
    assert all(np.hypot(max(abs(x - 5.0) - 0.2, 0.0), max(abs(y - 5.0) - 3.0, 0.0)) >= inflated - 0.1
               for x, y in seen)                               # round the wall (waypoints at grid cell centres)
    assert max(abs(y - 5.0) for _, y in seen) > 3.0
    # Out of view again, the wall stays on the map: the path is not straightened.
    vo.plan(observe(0.1, start + [0.1, 0.0], ()))
    assert np.array_equal(vo.route.path, seen) or max(abs(y - 5.0) for _, y in vo.route.path) > 3.0


@pytest.mark.parametrize("planner", GRID_PLANNERS, ids=lambda p: p.name)
@pytest.mark.parametrize("world", ["slalom", "wall-gap"])
def test_grid_planners_reach_the_goal(planner, world):
    obstacles, start, goal = {"slalom": (SLALOM, (1.5, 2.0), (9.0, 2.0)),
                              "wall-gap": (WALL_GAP, (2.0, 2.0), (2.0, 8.5))}[world]
    p = planner()
    out = fly(p, start, goal, obstacles=obstacles, time_limit=60.0)
    assert out.reached and out.min_clearance > 0
    path = p.debug()["path"]
    assert path.ndim == 2 and path.shape[1] == 2 and len(path) >= 2


@pytest.mark.parametrize("planner", GRID_PLANNERS, ids=lambda p: p.name)
def test_grid_planners_dodge_a_crossing_cylinder(planner):
    # The mover crosses the straight line just as the quad gets there; its swept footprint frees cells
    # behind it as it goes (dstar-lite must see them reopen to take the short way again).
    obstacles = (cylinder("mover", 5.0, 9.0, 0.5, velocity=(0.0, -1.0)),)
    out = fly(planner(), (1.0, 5.0), (9.0, 5.0), obstacles=obstacles)
    assert out.reached and out.min_clearance > 0
    assert out.time < 16.0


def test_grid_planner_without_a_path_brakes_then_reports_stuck():
    # The goal inside a closed ring of boxes: no path, so the planner hovers, then gives up.
    ring = (box("n", 8.0, 9.0, 2.4, 0.4), box("s", 8.0, 7.0, 2.4, 0.4),
            box("e", 9.0, 8.0, 0.4, 2.4), box("w", 7.0, 8.0, 0.4, 2.4))
    planner = AStar(stuck_timeout=2.0)
    with pytest.raises(PlannerStuck, match="no path"):
        fly(planner, (1.0, 1.0), (8.0, 8.0), obstacles=ring)
    assert len(planner.debug()["path"]) == 0


def test_follower_carrot_is_lookahead_along_the_path():
    f = PathFollower(lookahead=0.6)
    f.set_path([(0.0, 0.0), (2.0, 0.0), (2.0, 2.0)])
    sp = f.setpoint((1.0, 0.1), speed=1.0)
    np.testing.assert_allclose(f.carrot, [1.6, 0.0], atol=1e-12)
    assert math.hypot(*sp.velocity) == pytest.approx(1.0)
    f.setpoint((2.0, 1.9), speed=1.0)          # near the end: carrot at the end, slowed down
    np.testing.assert_allclose(f.carrot, [2.0, 2.0], atol=1e-12)
    sp = f.setpoint((2.0, 1.9), speed=1.0)
    assert math.hypot(*sp.velocity) == pytest.approx(0.25)
    # Never backwards: from the far end, a point near the start keeps the progress made.
    f.setpoint((0.0, 0.0), speed=1.0)
    assert f.progress == pytest.approx(3.9)


def test_planner_names_and_defaults():
    for cls, name in [(AStar, "astar"), (ThetaStar, "thetastar"), (DStarLitePlanner, "dstar-lite"),
                      (APF, "apf"), (VelocityObstacle, "vo")]:
        p = cls()
        assert p.name == name and p.description and "\n" not in p.description
        assert p.speed == 1.0

"""`mppi` and the kernels in space: the flat quad's clearance to solids, the roll-outs, the planner."""

from __future__ import annotations

import math

import numpy as np
import pytest

from quadplan import kernels
from quadplan.flight.sim import EpisodeConfig, run_episode
from quadplan.kernels import space, voxel_search
from quadplan.planners import make_planner
from quadplan.planners.base import Observation, ObstacleState
from quadplan.planners.packing import rows3d
from quadplan.worlds.geometry import footprint_distance, solid_distance
from quadplan.worlds.scenario import load_scenario, parse_scenario

R, H = 0.27, 0.04            # the quad's collision cylinder
WALL = {"wall_time", "real_time_factor", "planner_tick_mean_ms", "planner_tick_p95_ms"}


def _random_states(rng, n):
    out = []
    for k in range(n):
        shape = ("cylinder", "box", "sphere")[k % 3]
        radius = float(rng.uniform(0.2, 0.8))
        out.append(ObstacleState(name=f"o{k}", shape=shape, position=rng.uniform(0, 10, 2),
                                 velocity=rng.normal(0, 1, 2),
                                 radius=0.0 if shape == "box" else radius,
                                 half_size=tuple(rng.uniform(0.1, 1.0, 2)) if shape == "box" else (0.0, 0.0),
                                 yaw=float(rng.uniform(0, math.pi)) if shape == "box" else 0.0,
                                 height=2 * radius if shape == "sphere" else float(rng.uniform(0.3, 3.0)),
                                 z=float(rng.uniform(0.5, 3.0)), vz=float(rng.normal())))
    return out


def _quad_points(n=24):
    """Points filling the quad's cylinder (rings on three levels and the axis), about the origin."""
    pts = [(0.0, 0.0, dz) for dz in (-H, 0.0, H)]
    for r in (R / 2, R):
        for a in np.linspace(0, 2 * math.pi, n, endpoint=False):
            pts += [(r * math.cos(a), r * math.sin(a), dz) for dz in (-H, 0.0, H)]
    return np.array(pts)


def test_clearance_is_the_distance_between_the_quad_cylinder_and_the_solid():
    """Outside the Minkowski sum, the kernel's clearance is the least distance from any point of the quad's
    cylinder to the solid: brute force over points filling the cylinder (an upper bound, within the
    sampling's spacing) and never below the kernel's value by more than rounding."""
    rng = np.random.default_rng(7)
    quad = _quad_points()
    states = _random_states(rng, 30)
    rows = rows3d(states)
    for o, row in zip(states, rows, strict=True):
        centre = np.array([*o.position, o.z])
        for _ in range(20):
            p = centre + rng.uniform(-2.0, 2.0, 3)
            t = float(rng.uniform(0.0, 1.5))
            moved = centre + np.array([*o.velocity, o.vz]) * t
            c = space.clearance(row, *p, t, R, H)
            brute = solid_distance(p + quad, o.shape, moved, o.radius, o.half_size, o.yaw, o.height / 2).min()
            if c > 0.02:
                assert brute >= c - 1e-9 and brute <= c + 0.03, (o.shape, c, brute)
            if brute < -1e-9:
                assert c < 0.0


def test_near_clearance_is_the_least_clearance_wherever_it_is_below_the_margin():
    """Skipping the rows clear beyond the margin by their bounds changes nothing MPPI reads: where the least
    clearance over every row is below the margin, near_clearance is that value (the same float); elsewhere
    it is at least the margin. Compiled and interpreted alike; points near the bounds' edges included."""
    ref = kernels.interpreted(space)
    rng = np.random.default_rng(11)
    for case in range(40):
        states = _random_states(rng, int(rng.integers(1, 10)))
        rows = rows3d(states)
        margin = float(rng.choice([0.05, 0.3, 1.0]))
        reach = space.reaches(rows, R, H, margin)
        np.testing.assert_array_equal(reach, ref.reaches(rows, R, H, margin))
        below = 0
        for _ in range(200):
            o = states[int(rng.integers(len(states)))]
            p = np.array([*o.position, o.z]) + rng.uniform(-1.5, 1.5, 3)
            t = float(rng.uniform(0.0, 2.0))
            least = min(space.clearance(row, *p, t, R, H) for row in rows)
            near = space.near_clearance(rows, reach, *p, t, R, H)
            assert near == ref.near_clearance(rows, reach, *p, t, R, H)
            if least < margin:
                assert near == least
                below += 1
            else:
                assert near >= margin
        assert below > 0, case


def test_the_kernels_compiled_equal_the_kernels_interpreted():
    ref = kernels.interpreted(space)
    rng = np.random.default_rng(3)
    rows = rows3d(_random_states(rng, 12))
    state = np.array([1.0, 5.0, 1.5, 0.5, 0.0, 0.0])
    nominal = rng.normal(0, 0.5, (20, 3))
    noise = rng.normal(0, 1.5, (64, 20, 3))
    bounds = np.array([0.0, 10.0, 0.0, 10.0, 0.14, 3.9])
    weights = np.array([1.0, 1.0, 0.05, 20.0, 1e4])
    blocked = rng.random((20, 20, 8)) < 0.2
    blocked[18, 10, 3] = blocked[2, 10, 3] = False
    outs = []
    for mod in (space, ref):
        vsm = kernels.interpreted(voxel_search) if mod is ref else voxel_search
        reverse = vsm.reverse_search(blocked, np.array([18, 10, 3]), np.array([2, 10, 3]))
        costs, controls = np.empty(64), np.empty((64, 20, 3))
        mod.mppi_rollouts(state, nominal, noise, rows, 0.1, 3.0, 2.0, 1.5, 1.0, R, H, 0.3, bounds, np.zeros(3), 0.5,
                          reverse, np.array([9.0, 5.0, 1.5]), weights, False, costs, controls)
        outs.append((costs, controls, mod.integrate(state, nominal, 0.1, 1.5, 1.0)))
    for a, b in zip(*outs, strict=True):
        assert np.array_equal(a, b)


def test_a_completed_reverse_search_scores_as_the_resumed_one():
    """The roll-outs read a search run to its end (`completed_reverse`, MPPI's map) in one look-up per step, and
    resume a search begun at the goal as they go: the costs are the same floats, compiled and interpreted, with
    obstacles in reach and without."""
    rng = np.random.default_rng(8)
    state = np.array([1.0, 5.0, 1.5, 0.5, 0.0, 0.0])
    nominal, noise = rng.normal(0, 0.5, (20, 3)), rng.normal(0, 1.5, (64, 20, 3))
    bounds, weights = np.array([0.0, 10.0, 0.0, 10.0, 0.14, 3.9]), np.array([1.0, 1.0, 0.05, 20.0, 1e4])
    blocked = rng.random((20, 20, 8)) < 0.25
    blocked[18, 10, 3] = blocked[2, 10, 3] = False
    goal = np.array([9.0, 5.0, 1.5])
    for mod, vsm in ((space, voxel_search), (kernels.interpreted(space), kernels.interpreted(voxel_search))):
        for rows in (rows3d(_random_states(rng, 12)), np.zeros((0, space.ROW_WIDTH))):
            costs = []
            for reverse in (vsm.completed_reverse(blocked, np.array([18, 10, 3])),
                            vsm.reverse_search(blocked, np.array([18, 10, 3]), np.array([2, 10, 3]))):
                out = np.empty(64)
                mod.mppi_rollouts(state, nominal, noise, rows, 0.1, 3.0, 2.0, 1.5, 1.0, R, H, 0.3, bounds, np.zeros(3),
                                  0.5, reverse, goal, weights, False, out, np.empty((64, 20, 3)))
                costs.append(out)
            assert np.array_equal(*costs) and np.isfinite(costs[0]).all()


def _obs(**kw) -> Observation:
    base = dict(time=2.0, position=np.array([1.0, 5.0, 1.5]), velocity=np.array([0.3, 0.1, 0.0]), yaw=0.0,
                goal=np.array([9.0, 5.0]), goal_tolerance=0.3, arena=(10.0, 10.0), altitude=1.5, quad_radius=R,
                obstacles=(), goal_z=1.5, arena_height=4.0, dims=3)
    base.update(kw)
    return Observation(**base)


def test_without_noise_it_flies_its_nominal():
    p = make_planner("mppi[noise=0]")
    p.seed(1)
    obs = _obs()
    p.reset(obs)
    sp = p.plan(obs)           # every sample is the nominal (zero): its velocity is the one it has
    assert sp.velocity == pytest.approx(tuple(obs.velocity))
    path = p.debug()["path"]
    assert np.allclose(path, space.integrate(np.concatenate([obs.position, obs.velocity]), np.zeros((30, 3)), 0.1,
                                              1.0, 1.0))


def test_the_same_seed_gives_the_same_record_another_seed_another():
    s = load_scenario("paper-dynamic")
    a = run_episode(s, "mppi", seed=4).record
    b = run_episode(s, "mppi", seed=4).record
    c = run_episode(s, "mppi", seed=5).record
    assert {k: v for k, v in a.items() if k not in WALL} == {k: v for k, v in b.items() if k not in WALL}
    assert a["path_length"] != c["path_length"]


def test_it_avoids_a_mover_that_straight_hits():
    s = load_scenario("head-on")
    calm = EpisodeConfig(gust_std=0.0)
    assert run_episode(s, "straight", config=calm).record["status"] == "collision"
    rec = run_episode(s, "mppi", config=calm).record
    assert rec["status"] == "success" and rec["min_clearance_dynamic"] > 0.0


def test_in_3d_it_climbs_to_a_goal_above_and_flies_in_the_plane_of_a_2d_world():
    doc = {"name": "up", "time_limit": 20.0, "arena": {"size": [10.0, 10.0, 4.0]},
           "start": {"position": [1.0, 5.0, 1.0]}, "goal": {"position": [8.0, 5.0, 3.0]},
           "obstacles": [{"name": "low-wall", "shape": "box", "position": [4.5, 5.0, 0.75], "size": [0.3, 10.0, 1.5]}]}
    rec = run_episode(parse_scenario(doc, "up.toml"), "mppi").record
    assert rec["status"] == "success" and rec["altitude_max"] > 2.5      # over the low wall, up to the goal
    flat = run_episode(load_scenario("paper-static"), "mppi").record
    assert abs(flat["altitude_max"] - 1.0) < 0.05 and abs(flat["altitude_min"] - 1.0) < 0.06


# --------------------------------------------------------------------------------------- apf3d

def test_apf3d_repulsion_against_an_independent_field():
    """The kernel's repulsion equals eta (1/rho - 1/rho0) / rho^2 x grad rho summed by hand: rho the
    distance between the quad's cylinder and a separated prism, from numpy's footprint distance (the
    footprint grown by R, the extent by H: the corner of two slabs), the gradient by numpy differences;
    the floor and the ceiling push as planes."""
    rng = np.random.default_rng(11)
    states = [s for s in _random_states(rng, 9) if s.shape != "sphere"]
    rows = rows3d(states)
    eta, rho0, eps = 0.05, 1.0, 1e-4

    def rho(o, p):
        across = float(footprint_distance(p[:2], o.shape, o.position, o.radius, o.half_size, o.yaw)) - R
        up = abs(p[2] - o.z) - o.height / 2 - H
        return math.hypot(max(across, 0.0), max(up, 0.0)) if max(across, up) > 0 else max(across, up)

    ref = kernels.interpreted(space)
    for _ in range(40):
        p = np.array([*rng.uniform(0, 10, 2), rng.uniform(0.3, 3.5)])
        expect = np.zeros(3)
        for o in states:
            r = rho(o, p)
            if r > rho0 or r < 0.02:
                continue
            grad = np.array([(rho(o, p + e) - rho(o, p - e)) / (2 * eps) for e in np.eye(3) * eps])
            expect += eta * (1 / r - 1 / rho0) / r ** 2 * grad
        for plane, sign in ((p[2] - H, 1.0), (4.0 - p[2] - H, -1.0)):
            if plane <= rho0:
                expect[2] += sign * eta * (1 / max(plane, 0.01) - 1 / rho0) / max(plane, 0.01) ** 2
        if all(rho(o, p) > rho0 or rho(o, p) >= 0.02 for o in states):
            got = space.apf_repulsion(*p, rows, R, H, rho0, eta, eps, 0.01, 2.0, 0.0, 4.0)
            assert np.allclose(got, expect, rtol=1e-4, atol=1e-6)
            assert got == ref.apf_repulsion(*p, rows, R, H, rho0, eta, eps, 0.01, 2.0, 0.0, 4.0)


def test_over_a_low_wall_mppi_climbs_apf3d_is_trapped_and_a_2d_planner_blocked():
    doc = {"name": "over", "time_limit": 30.0, "arena": {"size": [10.0, 10.0, 4.0]},
           "start": {"position": [1.0, 5.0, 1.6]}, "goal": {"position": [9.0, 5.0, 1.6]},
           "obstacles": [{"name": "low-wall", "shape": "box", "position": [5.0, 5.0, 0.775],
                          "size": [0.3, 10.0, 1.55]}]}
    s = parse_scenario(doc, "over.toml")
    over = run_episode(s, "mppi").record
    assert over["status"] == "success" and over["altitude_max"] > 1.6 + 0.3
    assert run_episode(s, "apf3d").record["status"] == "stuck"        # the face's repulsion points back
    assert run_episode(s, "astar").record["status"] == "stuck"        # a wall across its 2-D map
    doc["goal"]["position"] = [8.0, 3.0, 3.2]
    doc["obstacles"] = []
    rec = run_episode(parse_scenario(doc, "up.toml"), "apf3d").record
    assert rec["status"] == "success" and rec["altitude_max"] > 3.0


def test_mppi_is_not_held_by_a_trap_its_cost_to_go_goes_round():
    """u-trap: the straight-line cost-to-go has its minimum inside the U; the global one does not."""
    s = load_scenario("u-trap")
    assert run_episode(s, "mppi", config=EpisodeConfig(gust_std=0.0)).record["status"] == "success"
    assert run_episode(s, "mppi[map_resolution=0]", config=EpisodeConfig(gust_std=0.0)).record["status"] != "success"

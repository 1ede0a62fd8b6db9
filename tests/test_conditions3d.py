"""Sensing in 3-D worlds (SPEC §6, §7): range to the solid, occlusion rays in space, the vertical field of
view, noise and latency on the obstacles' height.

Two kinds of test: a sensor on a world held still (the quad put at a point in the compiled MuJoCo world, the
true observation made here), checked against independent computations written below (a solid's signed
distance by quadplan.worlds.geometry, lines of sight by marching along segments, elevations over points
sampled from the solids); and whole episodes through `EpisodeRun`, comparing the planner's view with the
truth tick by tick."""

import math

import mujoco
import numpy as np
import pytest

from quadplan.flight.conditions import parse_condition
from quadplan.flight.sensing import Sensor, latency_ticks
from quadplan.flight.sim import EpisodeConfig, EpisodeRun
from quadplan.planners import Observation, ObstacleState, Planner, Setpoint
from quadplan.worlds.geometry import solid_distance
from quadplan.worlds.scenario import parse_scenario
from quadplan.worlds.world import build_world
from tests.helpers import fly_run

PATIENT = EpisodeConfig(stuck_window=1e9)


def world3(obstacles, start=(1.0, 5.0, 1.0), goal=(9.0, 5.0, 1.0), height=8.0, **top):
    data = {"name": "t3", "arena": {"size": [10.0, 10.0, height]}, "start": {"position": list(start)},
            "goal": {"position": list(goal)}, "obstacles": list(obstacles), **top}
    return parse_scenario(data, "test")


def box(name, x, y, z, sx, sy, sz, yaw=0.0):
    return {"name": name, "shape": "box", "position": [x, y, z], "size": [sx, sy, sz], "yaw": yaw}


def three_solids(slab_z: float):
    """A yawed slab in the air, a short floating post and a ball: one solid of each shape."""
    return world3([box("slab", 5.0, 5.0, slab_z, 2.0, 1.0, 0.4, yaw=30.0),
                   {"name": "post", "shape": "cylinder", "position": [2.5, 7.5, 1.5], "radius": 0.4, "height": 1.0},
                   {"name": "ball", "shape": "sphere", "position": [7.5, 2.5, 5.0], "radius": 0.6}])


def state(o) -> ObstacleState:
    """An obstacle's true state at t = 0, made from the scenario (not from the episode loop)."""
    return ObstacleState(name=o.name, shape=o.shape, position=np.array(o.position, dtype=float),
                         velocity=np.zeros(2), radius=o.radius, half_size=o.half_size, yaw=o.yaw, height=o.height,
                         moving=o.moving, z=o.center_z)


def still(scenario, condition, quad):
    """A sensor on the world with the quad held at `quad` (x, y, z), and the true observation there."""
    w = build_world(scenario)
    w.data.qpos[w.qpos_adr:w.qpos_adr + 3] = quad
    mujoco.mj_forward(w.model, w.data)
    handles = [h for h in w.obstacles if h.mocap_id < 0] + w.moving
    truth = Observation(time=0.0, position=np.array(quad, dtype=float), velocity=np.zeros(3), yaw=0.0,
                        goal=np.array(scenario.goal), goal_tolerance=0.3, arena=scenario.arena,
                        altitude=scenario.altitude, quad_radius=w.quad_radius,
                        obstacles=tuple(state(h.spec) for h in handles), goal_z=scenario.goal_z,
                        arena_height=scenario.arena_height, ceiling=scenario.ceiling)
    return Sensor(parse_condition(condition), w, [h.geom_id for h in handles], 20.0, 0), truth


def seen(sensor, truth) -> set[str]:
    return {o.name for o, v in zip(truth.obstacles, sensor.visible(truth), strict=True) if v}


class Fly3(Planner):
    """A 3-D planner (shown every obstacle) flying east at 0.5 m/s at the scenario's altitude, or holding its
    start point in space (`hold`)."""

    name, dims = "test-fly3", 3

    def __init__(self, hold=False):
        super().__init__()
        self.hold = hold

    def reset(self, obs):
        self.home = (float(obs.position[0]), float(obs.position[1]), float(obs.goal3[2]))

    def plan(self, obs):
        return Setpoint(position=self.home) if self.hold else Setpoint(velocity=(0.5, 0.0))


def fly(scenario, planner, condition, seed=0, config=None):
    run = EpisodeRun(scenario, planner.name, seed, config, planner=planner, condition=condition)
    return fly_run(run, planner)


# --------------------------------------------------------------------------- independent references

def solid_points(o, n=9) -> np.ndarray:
    """Points filling an obstacle's solid (its surface included, a hair inside), (m, 3)."""
    cx, cy, cz = float(o.position[0]), float(o.position[1]), o.z
    u = np.linspace(-0.999, 0.999, n)
    if o.shape == "sphere":
        a, b, c = np.meshgrid(u, u, u, indexing="ij")
        p = np.stack([a, b, c], -1).reshape(-1, 3)
        p = p[np.linalg.norm(p, axis=1) <= 0.999]
        shell = np.stack(np.meshgrid(np.linspace(0, np.pi, 4 * n), np.linspace(0, 2 * np.pi, 8 * n)), -1).reshape(-1, 2)
        p = np.concatenate([p, 0.999 * np.stack([np.sin(shell[:, 0]) * np.cos(shell[:, 1]),
                                                 np.sin(shell[:, 0]) * np.sin(shell[:, 1]), np.cos(shell[:, 0])], -1)])
        return np.array([cx, cy, cz]) + o.radius * p
    h = o.height / 2.0
    if o.shape == "cylinder":
        r, t = np.meshgrid(np.linspace(0.0, 0.999, n), np.linspace(0, 2 * np.pi, 8 * n), indexing="ij")
        flat = np.stack([o.radius * r * np.cos(t), o.radius * r * np.sin(t)], -1).reshape(-1, 2)
    else:
        a, b = np.meshgrid(u * o.half_size[0], u * o.half_size[1], indexing="ij")
        c, s = math.cos(o.yaw), math.sin(o.yaw)
        flat = np.stack([c * a - s * b, s * a + c * b], -1).reshape(-1, 2)
    z = cz + h * u
    return np.array([[cx + x, cy + y, zz] for x, y in flat for zz in z])


def distance(o, q) -> float:
    return float(solid_distance(np.asarray(q, dtype=float), o.shape, (*o.position, o.z), o.radius, o.half_size,
                                o.yaw, o.height / 2.0))


def clear_lines(target, others, q, steps=160) -> np.ndarray:
    """For each point of the target's solid: whether the segment from q to it stays out of every other solid."""
    p = solid_points(target, 6)
    s = np.linspace(0.0, 1.0, steps)[None, :, None]
    along = np.asarray(q, dtype=float)[None, None, :] + s * (p[:, None, :] - np.asarray(q, dtype=float))
    ok = np.ones(len(p), dtype=bool)
    for o in others:
        d = solid_distance(along, o.shape, (*o.position, o.z), o.radius, o.half_size, o.yaw, o.height / 2.0)
        ok &= (d > 0.0).all(axis=1)
    return ok


def min_elevation(o, q) -> float:
    """The smallest |elevation| of the solid's sampled points, seen from q (an upper bound of the exact one)."""
    d = solid_points(o, 25) - np.asarray(q, dtype=float)
    return float(np.abs(np.arctan2(d[:, 2], np.hypot(d[:, 0], d[:, 1]))).min())


# --------------------------------------------------------------------------- range


def test_a_beam_overhead_is_as_far_as_its_solid_in_flight():
    """Flying east under a beam 3 m above the quad's centre: it is observed exactly while the solid's
    surface is within the range (the footprint, which the quad passes under, would say 0 m)."""
    scenario = world3([box("beam", 5.0, 5.0, 4.65, 0.3, 10.0, 0.3)], altitude=1.5, start=(1.0, 5.0, 1.5),
                      goal=(9.5, 5.0, 1.5))
    pairs = fly(scenario, Fly3(), "sensing.range=3.5")
    beam = scenario.obstacles[0]
    inside = outside = under = 0
    for truth, view in pairs[1:]:
        d = distance(state(beam), truth.position)
        assert d == pytest.approx(float(beam.distance3(truth.position, truth.time)), abs=1e-12)
        assert ("beam" in {o.name for o in view.obstacles}) == (d <= 3.5), (truth.position, d)
        inside += d <= 3.5
        outside += d > 3.5
        under += float(beam.distance(truth.xy)) < 0.0 and d > 2.9
    assert inside > 10 and outside > 10 and under > 0
    for truth, view in fly(scenario, Fly3(), "sensing.range=2.9")[1:]:
        assert not view.obstacles and distance(state(beam), truth.position) > 2.9


def test_range_is_the_solid_distance_for_every_shape_and_side():
    rng = np.random.default_rng(5)
    scenario = three_solids(slab_z=3.0)
    for _ in range(40):
        q = rng.uniform([0.5, 0.5, 0.3], [9.5, 9.5, 7.5])
        r = rng.uniform(0.5, 6.0)
        sensor, truth = still(scenario, f"sensing.range={r:.6f}", q)
        want = {o.name for o in truth.obstacles if distance(o, q) <= float(f"{r:.6f}")}
        assert seen(sensor, truth) == want


# --------------------------------------------------------------------------- occlusion


@pytest.mark.parametrize("wall_height,visible", [(2.0, True), (8.0, False)])
def test_an_obstacle_in_the_air_behind_a_wall(wall_height, visible):
    """A box floating 4-5 m up behind a wall, the quad at 1 m: over a 2 m wall the line of sight to the
    box's height is open (a ray at the quad's own height would hit the wall), a wall to the top hides it.
    The brute-force lines of sight agree."""
    scenario = world3([box("wall", 5.0, 5.0, wall_height / 2.0, 0.2, 6.0, wall_height),
                       box("high", 8.0, 5.0, 4.5, 1.0, 1.0, 1.0)])
    q = (2.0, 5.0, 1.0)
    sensor, truth = still(scenario, "occluded", q)
    wall, high = truth.obstacles
    assert seen(sensor, truth) == ({"wall", "high"} if visible else {"wall"})
    lines = clear_lines(high, [wall], q)
    assert lines.any() == visible
    # A horizontal ray from the quad toward the box's footprint meets the wall first in both cases.
    assert distance(wall, (5.0, 5.0, 1.0)) < 0


def test_a_pillar_behind_a_low_wall_is_seen_from_above_it():
    """A 1 m wall 1 m ahead of the quad hides a 1.5 m pillar beyond it from 0.5 m up (no line to any point
    of it clears the wall), not from 2 m up."""
    scenario = world3([box("low", 3.0, 5.0, 0.5, 0.2, 6.0, 1.0),
                       {"name": "pillar", "shape": "cylinder", "position": [8.0, 5.0], "radius": 0.3,
                        "height": 1.5}])
    for z, visible in ((2.0, True), (0.5, False)):
        sensor, truth = still(scenario, "occluded", (2.0, 5.0, z))
        assert ("pillar" in seen(sensor, truth)) == visible, z
        assert clear_lines(truth.obstacles[1], truth.obstacles[:1], (2.0, 5.0, z)).any() == visible


def test_occlusion_agrees_with_brute_force_lines_of_sight():
    """Random worlds of four solids: an obstacle the sensor sees has an open line to some point of it, and
    one with no open line to any sampled point is not seen."""
    rng = np.random.default_rng(11)
    checked = hidden = shown = 0
    for _ in range(16):
        specs = []
        for k in range(4):
            x, y = rng.uniform(2.0, 8.0, 2)
            kind = rng.integers(3)
            if kind == 0:
                sx, sy, sz = rng.uniform(0.3, 3.0, 3)
                specs.append(box(f"o{k}", x, y, rng.uniform(sz / 2, 7.5 - sz / 2), sx, sy, sz, rng.uniform(0, 90)))
            elif kind == 1:
                r, h = rng.uniform(0.2, 1.0), rng.uniform(0.5, 5.0)
                specs.append({"name": f"o{k}", "shape": "cylinder", "position": [x, y, rng.uniform(h / 2, 7.5 - h / 2)],
                              "radius": r, "height": h})
            else:
                r = rng.uniform(0.2, 1.0)
                specs.append({"name": f"o{k}", "shape": "sphere", "position": [x, y, rng.uniform(r, 7.5 - r)],
                              "radius": r})
        try:
            scenario = world3(specs, start=(0.5, 0.5, 1.0), goal=(9.5, 9.5, 1.0))
        except Exception:           # overlapping the start or goal: another draw
            continue
        for _ in range(4):
            q = rng.uniform([0.3, 0.3, 0.3], [9.7, 9.7, 7.7])
            sensor, truth = still(scenario, "occluded", q)
            if any(distance(o, q) <= 0.05 for o in truth.obstacles):
                continue
            names = seen(sensor, truth)
            for i, o in enumerate(truth.obstacles):
                lines = clear_lines(o, [p for j, p in enumerate(truth.obstacles) if j != i], q)
                if o.name in names:
                    assert lines.any(), (o.name, q)
                    shown += 1
                if not lines.any():
                    assert o.name not in names, (o.name, q)
                    hidden += 1
                checked += 1
    assert checked > 80 and hidden > 5 and shown > 40


# --------------------------------------------------------------------------- vertical field of view


def test_a_vertical_field_of_view_leaves_out_an_obstacle_far_above():
    scenario = world3([box("above", 3.0, 5.0, 7.0, 1.0, 1.0, 0.5), box("level", 8.0, 5.0, 1.0, 1.0, 1.0, 2.0)])
    q = (2.0, 5.0, 1.0)
    for vfov, want in ((180, {"above", "level"}), (170, {"above", "level"}), (120, {"level"}), (1, {"level"})):
        sensor, truth = still(scenario, f"sensing.vfov={vfov}", q)
        assert seen(sensor, truth) == want, vfov
    # The exact bound: the box's nearest face is 5.75 m above, its farthest footprint corner sqrt(1.5^2 + 0.5^2)
    # away horizontally.
    edge = math.degrees(math.atan2(5.75, math.hypot(1.5, 0.5)))
    for vfov, inside in ((2 * edge + 0.01, True), (2 * edge - 0.01, False)):
        sensor, truth = still(scenario, f"sensing.vfov={vfov:.6f}", q)
        assert ("above" in seen(sensor, truth)) == inside


def test_the_vertical_field_of_view_is_the_sampled_solids_smallest_elevation():
    rng = np.random.default_rng(3)
    scenario = three_solids(slab_z=5.0)
    tested = 0
    for _ in range(12):
        q = rng.uniform([0.5, 0.5, 0.3], [9.5, 9.5, 7.5])
        truth = still(scenario, "oracle", q)[1]
        for o in truth.obstacles:
            m = math.degrees(min_elevation(o, q))
            if m < 0.5:
                continue
            tested += 1
            for half, inside in ((m + 0.3, True), (m - 0.3, False)):
                sensor, _ = still(scenario, f"sensing.vfov={min(2 * half, 180.0):.6f}", q)
                assert (o.name in seen(sensor, truth)) == inside, (o.name, q, m)
    assert tested > 15


@pytest.mark.parametrize("spec", ["sensing.vfov=0", "sensing.vfov=181", "sensing.vfov=-10", "sensing.vfov=nan",
                                  "sensing.vfov=wide"])
def test_bad_vertical_fields_of_view_are_one_line_and_exit_2(spec, capsys):
    from quadplan.cli import main

    assert main(["run", "empty", "--planner", "straight", "--condition", spec]) == 2
    out = capsys.readouterr()
    assert out.out == "" and out.err.count("\n") == 1 and "Traceback" not in out.err
    assert out.err.startswith("error: --condition") and "sensing.vfov" in out.err


def test_the_vertical_field_of_view_is_documented_and_labelled():
    from quadplan.flight.conditions import describe

    (line,) = [x for x in describe() if x.strip().startswith("sensing.vfov")]
    assert "default 180" in line and "(0, 180]" in line and "deg" in line
    assert parse_condition("sensing.vfov=180").label == "oracle"
    assert parse_condition("sensing.vfov=60").label == "sensing.vfov=60"


# --------------------------------------------------------------------------- noise and latency in height


def _thrown():
    return world3([box("shelf", 7.0, 7.0, 3.0, 1.0, 1.0, 0.5),
                   {"name": "ball", "shape": "sphere", "position": [6.5, 1.0, 1.0], "radius": 0.2,
                    "motion": {"kind": "ballistic", "velocity": [0.0, 1.0, 6.0], "start_time": 4.0}}],
                  start=(2.0, 5.0, 1.5), goal=(9.0, 5.0, 1.5), time_limit=20.0)


def test_noise_on_the_obstacles_height_is_seeded_and_has_its_std():
    scenario = _thrown()
    cond = "noise.position=0.1,noise.velocity=0.2"

    def errors(seed):
        dz, dvz, dxy = [], [], []
        for truth, view in fly(scenario, Fly3(hold=True), cond, seed=seed, config=PATIENT):
            by_name = {o.name: o for o in truth.obstacles}
            for o in view.obstacles:
                t = by_name[o.name]
                dz.append(o.z - t.z)
                dvz.append(o.vz - t.vz)
                dxy.append(o.position - t.position)
                assert o.height == t.height and o.radius == t.radius
        return np.array(dz), np.array(dvz), np.concatenate(dxy)

    dz, dvz, dxy = errors(4)
    assert dz.size > 400
    for x, sd in ((dz, 0.1), (dvz, 0.2), (dxy, 0.1)):
        assert abs(np.std(x) / sd - 1.0) < 4.0 / math.sqrt(2 * x.size), (sd, np.std(x))
        assert abs(np.mean(x)) < 4 * sd / math.sqrt(x.size)
    assert abs(np.corrcoef(dz, dvz)[0, 1]) < 4 / math.sqrt(dz.size)
    again = errors(4)
    assert all(np.array_equal(a, b) for a, b in zip((dz, dvz, dxy), again, strict=True))
    assert not np.array_equal(dz, errors(5)[0])


def test_a_two_d_world_keeps_its_heights_exact_under_noise():
    from quadplan.worlds.scenario import load_scenario

    for truth, view in fly(load_scenario("paper-dynamic"), Fly3(hold=True), "noise.position=0.1,noise.velocity=0.1",
                           config=PATIENT)[:40]:
        assert all(o.z == t.z and o.vz == t.vz == 0.0 for o, t in zip(view.obstacles, truth.obstacles, strict=True))


def test_latency_delays_the_thrown_ball_s_height_too():
    scenario = _thrown()
    lag = latency_ticks(0.2, 20.0)
    pairs = fly(scenario, Fly3(hold=True), "noise.latency=0.2", config=PATIENT)
    ticks = pairs[1:]
    rising = 0
    for k, (_, view) in enumerate(ticks):
        then = ticks[max(k - lag, 0)][0]
        ball, was = view.obstacles[1], then.obstacles[1]
        assert (ball.z, ball.vz) == (was.z, was.vz) and view.time == then.time
        rising += ball.vz > 1.0 and ticks[k][0].obstacles[1].z != ball.z
    assert rising >= 5

"""Perception behind the planner's observation (SPEC §8, issue 24): the condition keys, the pipeline's
cadence and output against the true world, and every planner flying from what it senses."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

from quadplan.flight.conditions import DEFAULTS, parse_condition
from quadplan.flight.sensing import SENSOR_STREAMS
from quadplan.flight.sim import EpisodeRun, run_episode
from quadplan.perception.occupancy import DEFAULT_RESOLUTION
from quadplan.perception.rays import DEPTH, LIDAR
from quadplan.planners import Planner, PlannerStuck, Setpoint, planner_class, planner_names
from quadplan.planners.base import BAND_MARGIN
from quadplan.planners.params import SpecError
from quadplan.worlds.scenario import parse_scenario
from tests.helpers import fly_run, stable
from tests.test_sim import Quiet

PILLAR = (3.0, 3.9, 0.4)        # x, y, radius: beside the start-goal line of both small worlds


def flat_world(movers=True, time_limit=6.0):
    """A 6 x 6 m 2-D world: a pillar beside the route and a quad-sized mover crossing it."""
    obstacles = [{"name": "pillar", "shape": "cylinder", "position": list(PILLAR[:2]), "radius": PILLAR[2]}]
    if movers:
        obstacles.append({"name": "walker", "shape": "cylinder", "position": [4.0, 0.6], "radius": 0.3,
                          "motion": {"kind": "waypoints", "points": [[4.0, 5.4]], "speed": 0.8}})
    return parse_scenario({"name": "flat", "time_limit": time_limit, "arena": {"size": [6.0, 6.0]},
                           "start": {"position": [1.0, 3.0]}, "goal": {"position": [5.0, 3.0]},
                           "obstacles": obstacles}, "test")


def space_world(time_limit=6.0):
    """A 6 x 6 x 3 m 3-D world: the pillar floor to ceiling, a beam overhead and a ball crossing the route."""
    return parse_scenario({
        "name": "space", "time_limit": time_limit, "arena": {"size": [6.0, 6.0, 3.0]},
        "start": {"position": [1.0, 3.0, 1.0]}, "goal": {"position": [5.0, 3.0, 1.0]},
        "obstacles": [
            {"name": "pillar", "shape": "cylinder", "position": [*PILLAR[:2], 1.5], "radius": PILLAR[2],
             "height": 3.0},
            {"name": "beam", "shape": "box", "position": [2.6, 3.0, 2.6], "size": [0.3, 4.0, 0.3]},
            {"name": "ball", "shape": "sphere", "position": [4.0, 0.6, 1.0], "radius": 0.25,
             "motion": {"kind": "waypoints", "points": [[4.0, 5.4, 1.0]], "speed": 0.8}}]}, "test")


class Feeler(Planner):
    """A plug-in that flies at the goal from the raw perception: it slows down when the last scan has points
    within a metre ahead, and reads the occupancy map it is given."""

    name = "test-feeler"
    description = "test plug-in: straight at the goal, slower near scanned points"

    def plan(self, obs):
        to_goal = obs.goal3 - obs.position
        heading = math.atan2(to_goal[1], to_goal[0])
        speed = self.speed
        if obs.points is not None and len(obs.points):
            near = np.linalg.norm(obs.points - obs.position, axis=1) < 1.0
            speed *= 0.5 if near.any() else 1.0
        if obs.occupancy is not None:
            assert obs.occupancy.array.ndim == 3
        return Setpoint.heading(heading, speed)


class Hold(Planner):
    """Hovers where it is (the scene moves past a still sensor)."""

    name = "test-hold"
    description = "test: hover"

    def reset(self, obs):
        self.at = tuple(obs.position[:2])

    def plan(self, obs):
        return Setpoint(position=self.at)


def fly(scenario, planner, condition, seed=0):
    run = EpisodeRun(scenario, planner.name, seed, None, None, planner, condition=condition)
    return run, fly_run(run, planner)


# --------------------------------------------------------------------------- the condition keys


def test_sensor_defaults_are_the_sensors_and_the_map_s():
    for prefix, sensor in (("depth", DEPTH), ("lidar", LIDAR)):
        assert {k: DEFAULTS[f"{prefix}.{k}"] for k in sensor} == dict(sensor)
    assert DEFAULTS["map.resolution"] == DEFAULT_RESOLUTION
    assert DEFAULTS["sensing.source"] == "oracle"


def test_presets_and_labels():
    assert parse_condition("sensing.source=depth").label == "depth"
    assert parse_condition("sensing.source=lidar").label == "lidar-16"
    assert parse_condition("lidar-16")["lidar.channels"] == 16
    c = parse_condition("depth,depth.range=5,map.resolution=0.15")
    assert c.label == "depth.range=5,map.resolution=0.15,sensing.source=depth" and c.source == "depth"
    # oracle spelled out with its defaults is oracle: the label, the changes and the sensor-less path
    o = parse_condition("sensing.source=oracle")
    assert o.label == "oracle" and o.is_oracle and o.senses_everything
    assert not parse_condition("depth").senses_everything


@pytest.mark.parametrize("spec, words", [
    ("depth.range=5", "applies only under sensing.source=depth"),
    ("depth,lidar.channels=32", "applies only under sensing.source=lidar"),
    ("map.resolution=0.15", "applies only under perception"),
    ("lidar-16,sensing.range=3", "does not apply under sensing.source=lidar"),
    ("depth,noise.position=0.1", "does not apply under sensing.source=depth"),
    ("depth,sensing.occlusion=true", "does not apply"),
    ("sensing.source=sonar", "must be one of oracle, depth, lidar"),
    ("depth,depth.width=0", "depth.width must be in"),
])
def test_keys_that_would_do_nothing_are_refused(spec, words):
    with pytest.raises(SpecError, match=words):
        parse_condition(spec)


def test_a_bad_perception_condition_is_one_line_and_exit_2():
    p = subprocess.run([sys.executable, "-m", "quadplan", "run", "empty", "--planner", "straight", "--condition",
                        "depth,sensing.range=3"], capture_output=True, text=True, timeout=120)
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2 and p.stdout == "" and len(lines) == 1 and lines[0].startswith("error: --condition")


def test_the_existing_sensor_streams_keep_their_places():
    assert SENSOR_STREAMS["noise"] == 0 and SENSOR_STREAMS["dropout"] == 1
    assert list(SENSOR_STREAMS)[-1] == "perception"
    assert set(SENSOR_STREAMS.values()) == set(range(len(SENSOR_STREAMS)))


# --------------------------------------------------------------------------- the pipeline against the truth


@pytest.mark.parametrize("condition, every", [("depth", 1), ("lidar-16", 2), ("depth,depth.rate=5", 4),
                                              ("depth,depth.rate=50", 1)])
def test_scans_come_at_the_sensor_s_rate_and_tracks_are_predicted_between(condition, every):
    run = EpisodeRun(flat_world(), "test-hold", 0, None, None, Hold(), condition=condition)
    planner = Hold()
    view = run.start()
    planner.reset(view)
    perception = run._sensor._perception
    scans, ticks = [], 0
    while (view := run.next_tick()) is not None and ticks < 40:
        scans.append(perception.last_scan)
        ticks += 1
        run.apply(planner.plan(view))
    new = [i for i in range(1, len(scans)) if scans[i] is not scans[i - 1]]
    assert np.all(np.diff(new) == every)


@pytest.mark.parametrize("condition, columns, rows, phases", [
    ("depth,depth.width=17,depth.height=5", 17, 5, 4),
    ("depth,depth.width=3,depth.height=5", 3, 5, 2),        # two thinned columns: two phases, not four
    ("depth,depth.width=9,depth.height=5,depth.rate=10", 9, 5, 2),
    ("lidar-16,lidar.azimuth_samples=10", 10, 16, 1),
    ("lidar-16,lidar.azimuth_samples=13,lidar.rate=30", 13, 16, 3)])
def test_free_space_is_cleared_by_every_other_column_and_row_in_turn(condition, columns, rows, phases):
    """The rays that walk free space: a depth image's even columns of its even rows, a LiDAR's even azimuths of
    every ring (rings are already far apart in elevation); a sensor at rate r takes those columns in turn over
    r / CLEAR_RATE scans (a 20 Hz camera every 4th even column a scan, a 10 Hz LiDAR every even column every
    scan), so that each is walked at CLEAR_RATE. Checked on the rays each scan hands the map."""
    from quadplan.perception import pipeline

    assert pipeline.CLEAR_STRIDE == 2 and dict(pipeline.CLEAR_RATE) == {"depth": 5.0, "lidar": 10.0}
    hold = Hold()
    run = EpisodeRun(flat_world(), "test-hold", 0, None, None, hold, condition=condition)
    obs = run.start()
    hold.reset(obs)
    perception = run._sensor._perception
    done = perception._scans             # the scans before these (the first tick's)
    assert done == 1
    walked = []
    integrate = perception.map.integrate
    perception.map.integrate = lambda origin, ends, hit, walk: walked.append(walk.copy()) or integrate(origin, ends,
                                                                                                        hit, walk)
    while len(walked) < 2 * phases and (obs := run.next_tick()) is not None:
        run.apply(hold.plan(obs))
    assert len(walked) == 2 * phases
    even = np.zeros((rows, columns), bool)
    even[::2 if condition.startswith("depth") else 1, ::2] = True
    for k, walk in enumerate(walked):
        phase = (done + k) % phases
        want = even.copy()
        want[:, [j for j in range(columns) if j % (2 * phases) != 2 * phase]] = False
        np.testing.assert_array_equal(walk.reshape(rows, columns), want, err_msg=str(k))
    assert np.array_equal(np.logical_or.reduce(walked[:phases]).reshape(rows, columns), even)


def test_points_lie_on_true_surfaces_and_floor_and_overhead_returns_are_dropped():
    _, pairs = fly(flat_world(movers=False), Hold(), "depth")
    x, y, r = PILLAR
    tolerance = 5 * DEPTH["noise"] * DEPTH["range"]      # five standard deviations at full range
    seen, tops = 0, 0.0
    for _, view in pairs:
        p = view.points
        assert p.shape[1] == 3 and np.all(p[:, 2] >= DEFAULT_RESOLUTION)
        assert np.all(np.abs(np.hypot(p[:, 0] - x, p[:, 1] - y) - r) <= tolerance)
        seen += len(p)
        tops = max(tops, float(p[:, 2].max(initial=0.0)))
    assert seen > 100
    # The pillar (3 m) rises above the map of a 2-D world (twice the altitude): returns there cannot be
    # mapped, and would reach the tracker as unexplained points; they are dropped.
    assert tops <= 2.0 * flat_world(movers=False).altitude < 3.0


def test_a_2d_planner_sees_a_scanned_pillar_as_boxes_in_its_band():
    s = space_world()
    run, pairs = fly(s, Hold(), "depth")
    x, y, r = PILLAR
    lo = s.altitude - run.world.quad_half_height - BAND_MARGIN
    hi = s.altitude + run.world.quad_half_height + BAND_MARGIN
    last = pairs[-1][1]           # a 2-D planner in a 3-D world: its altitude band only
    boxes = [o for o in last.static_obstacles]
    assert boxes and all(o.shape == "box" and o.name.startswith("map:") for o in boxes)
    assert all(o.bottom <= hi and o.top >= lo for o in boxes)
    # every box of the band is part of the pillar (the beam overhead is above the band), and together
    # they cover its near side: the pillar's point nearest the quad is inside or next to a box
    for o in boxes:
        corners = o.position + np.array([[a * o.half_size[0], b * o.half_size[1]] for a in (-1, 1) for b in (-1, 1)])
        nearest = np.min(np.abs(np.hypot(*(np.vstack([corners, o.position]) - (x, y)).T) - r))
        assert nearest <= 2 * DEFAULT_RESOLUTION
    quad = last.position[:2]
    near = np.array([x, y]) + r * (quad - (x, y)) / np.linalg.norm(quad - (x, y))
    assert min(float(o.distance(near[None])[0]) for o in boxes) <= DEFAULT_RESOLUTION
    # a 3-D planner is shown the beam's boxes too
    run3, pairs3 = fly(s, planner_class("astar3d")(), "depth")
    assert any(o.bottom > hi for _, view in pairs3 for o in view.static_obstacles)


def test_a_map_box_is_the_obstacle_the_dataclass_makes():
    """The pipeline sets a map box's fields directly: the same fields, values (to the bit) and types as
    ObstacleState(...) of the corners OccupancyMap.boxes() gives."""
    from dataclasses import fields

    from quadplan.perception.occupancy import OccupancyMap
    from quadplan.perception.pipeline import _STILL, _boxes
    from quadplan.planners.base import ObstacleState

    grid = OccupancyMap((0.3, -0.1, 0.0), (10.0, 10.0, 4.0), 0.2)
    rng = np.random.default_rng(4)
    ends = rng.uniform((0.3, -0.1, 0.0), (10.0, 9.9, 4.0), (400, 3))
    grid.integrate(np.array([5.0, 5.0, 2.0]), ends, np.ones(400, bool))
    cells, boxes = grid.box_cells(), grid.boxes()
    assert len(cells) > 100
    for cell, box, got in zip(cells.tolist(), boxes.tolist(), _boxes(cells[:, :3], boxes), strict=True):
        x0, y0, z0, x1, y1, z1 = box
        want = ObstacleState(name="map:{},{},{}".format(*cell[:3]), shape="box",
                             position=np.array([(x0 + x1) / 2, (y0 + y1) / 2]), velocity=_STILL,
                             half_size=((x1 - x0) / 2, (y1 - y0) / 2), height=2 * ((z1 - z0) / 2), z=(z0 + z1) / 2)
        assert type(got) is ObstacleState and list(vars(got)) == [f.name for f in fields(ObstacleState)]
        for f in fields(ObstacleState):
            a, b = getattr(got, f.name), getattr(want, f.name)
            assert type(a) is type(b) and np.array_equal(a, b), f.name
    with pytest.raises(AttributeError):
        got.z = 0.0                     # still frozen


def test_a_crossing_mover_is_tracked_near_its_truth():
    _, pairs = fly(flat_world(), Hold(), "depth")
    errors = []
    for truth, view in pairs:
        walker = next(o for o in truth.obstacles if o.name == "walker")
        for o in view.moving_obstacles:
            assert o.name.startswith("track:") and o.shape == "cylinder"
            errors.append(float(np.linalg.norm(o.position - walker.position)))
    assert len(errors) >= 10 and np.median(errors) <= 0.3


def test_the_occupancy_is_a_read_only_view_of_the_arena_map():
    s = flat_world(movers=False)
    _, pairs = fly(s, Hold(), "lidar-16")
    occ = pairs[-1][1].occupancy
    assert occ.resolution == DEFAULT_RESOLUTION and np.array_equal(occ.origin, np.zeros(3))
    assert occ.array.shape == tuple(math.ceil(v / DEFAULT_RESOLUTION - 1e-9) for v in (*s.arena, 2 * s.altitude))
    with pytest.raises(ValueError):
        occ.array[0, 0, 0] = 1.0
    assert not occ.array.flags.writeable
    # the pillar's voxels are occupied: the voxel of its surface point facing the start
    x, y, r = PILLAR
    i, j, k = (int((v - o) / occ.resolution) for v, o in zip((x - r - 0.02, y, s.altitude), occ.origin, strict=True))
    assert occ.array[i - 1:i + 2, j - 1:j + 2, k].max() > 0


def test_the_observer_is_shown_the_truth_and_which_obstacles_the_scan_returned_from():
    seen = []

    class Watch(Quiet):
        def on_truth(self, t, truth, visible):
            seen.append(([o.name for o in truth.obstacles], visible))

    run_episode(flat_world(), Hold(), seed=0, observer=Watch(), condition="depth")
    assert seen and all(names == ["pillar", "walker"] for names, _ in seen)
    assert all(len(v) == 2 for _, v in seen) and any(v[0] for _, v in seen) and any(v[1] for _, v in seen)


def test_latency_delays_the_whole_capture_map_included():
    run, pairs = fly(flat_world(), Hold(), "depth,noise.latency=0.1,noise.ego_position=0.05")
    views = [v for _, v in pairs[1:]]
    truths = [t for t, _ in pairs[1:]]
    assert all(v.time == pytest.approx(t.time - 0.1) for v, t in zip(views[2:], truths[2:], strict=True))
    live = run._sensor._perception.map.view().array
    assert not np.shares_memory(views[-1].occupancy.array, live)
    assert not np.array_equal(views[-1].occupancy.array, views[3].occupancy.array)
    offsets = np.array([v.position - t.position for v, t in zip(views[2:], truths[:-2], strict=True)])
    assert 0.02 < offsets.std() < 0.1        # the ego noise on top, on the delayed capture's truth


# --------------------------------------------------------------------------- episodes


def _planners(dims):
    return [n for n in planner_names() if planner_class(n).dims == dims and not n.startswith("test-")]


@pytest.mark.parametrize("condition", ["depth", "lidar-16"])
@pytest.mark.parametrize("planner", _planners(2) + _planners(3) + ["plug-in"])
def test_every_planner_flies_from_perception(planner, condition):
    if planner == "plug-in":
        planner, scenario = Feeler(), space_world()
    else:
        scenario = flat_world() if planner_class(planner).dims == 2 else space_world()
    rec = run_episode(scenario, planner, seed=0, condition=condition).record
    assert rec["status"] != "error", rec["error"]
    assert rec["condition"] == condition and rec["conditions"]["sensing.source"] in ("depth", "lidar")


def test_a_2d_planner_flies_a_3d_world_from_perception():
    rec = run_episode(space_world(), "vo", seed=0, condition="depth").record
    assert rec["status"] != "error", rec["error"]


def test_same_seed_same_record_other_seed_other_record():
    s = flat_world()
    a = stable(run_episode(s, "apf", seed=3, condition="depth").record)
    assert a == stable(run_episode(s, "apf", seed=3, condition="depth").record)
    b = stable(run_episode(s, "apf", seed=4, condition="depth").record)
    assert a["path_length"] != b["path_length"]


def test_oracle_has_no_perception():
    s = flat_world()
    run = EpisodeRun(s, "apf", 0, condition="sensing.source=oracle")
    obs = run.start()
    assert run._sensor is None and obs.points is None and obs.occupancy is None
    plain = stable(run_episode(s, "apf", seed=0).record)
    assert stable(run_episode(s, "apf", seed=0, condition="sensing.source=oracle").record) == plain
    assert plain["condition"] == "oracle"


def test_a_stuck_planner_under_perception_is_stuck_not_an_error():
    class Quits(Hold):
        name = "test-quits"

        def plan(self, obs):
            raise PlannerStuck("nothing to do")

    rec = run_episode(flat_world(), Quits(), seed=0, condition="lidar-16").record
    assert rec["status"] == "stuck"


# --------------------------------------------------------------------------- the report


def test_perception_conditions_make_a_degradation_curve_in_the_report(tmp_path):
    import json

    from quadplan.outputs import report
    from quadplan.sweeps.bench import EPISODES
    from tests.test_report import conditioned, degradation_table, record

    wins = {"oracle": 3, "depth": 2, "lidar-16": 1}      # successes of 3 worlds x 1 seed, per condition
    recs = [record(p, f"crossing:{w}", 0, "success" if w < wins[c] else "collision", 10.0 + w, **conditioned(c))
            for c in wins for p in ("fcdapf", "astar") for w in range(3)]
    md = report.summary_markdown(recs, reference="fcdapf")
    for c in wins:
        assert f"## Condition `{c}`" in md
    rows, header = degradation_table(md, "sensing.source")
    assert header == "| planner | depth (`depth`) | lidar (`lidar-16`) | oracle (`oracle`) |"
    assert rows["astar"] == rows["fcdapf"] == [(2, 3), (1, 3), (3, 3)]
    out = tmp_path / "sweep"
    out.mkdir()
    (out / EPISODES).write_text("".join(json.dumps(r) + "\n" for r in recs))
    assert report.main([str(out)]) == 0
    assert (out / "plots" / "degradation_sensing_source.png").is_file()


@pytest.mark.parametrize("dims", [2, 3])
def test_a_tracked_mover_is_the_obstacle_the_dataclass_makes(dims):
    """A moving track's obstacle is set field by field at once (quadplan.common.frozen.make): the same fields,
    values and types as ObstacleState(...) of the same track, a cylinder or (3-D, as tall as wide) a sphere."""
    from dataclasses import fields
    from types import SimpleNamespace

    from quadplan.perception.pipeline import Perception
    from quadplan.perception.tracking import Track
    from quadplan.planners.base import ObstacleState

    owner = SimpleNamespace(resolution=0.2, dims=dims)
    for radius, half_height in ((0.3, 0.32), (0.25, 1.5), (0.05, 0.05)):
        track = Track(7, np.array([1.0, 2.0, 1.5]), np.array([0.5, -0.25, 0.1]), radius, half_height, True, 9, 1.2)
        got = Perception._mover(owner, track)
        r, h = max(radius, 0.2), max(half_height, 0.2)
        ball = dims == 3 and max(r, h) <= 1.25 * min(r, h)
        if ball:
            r = h = max(r, h)
        want = ObstacleState(name="track:7", shape="sphere" if ball else "cylinder", position=np.array([1.0, 2.0]),
                             velocity=np.array([0.5, -0.25]), radius=r, height=2.0 * h, moving=True, z=1.5, vz=0.1)
        assert list(vars(got)) == [f.name for f in fields(ObstacleState)]
        for f in fields(ObstacleState):
            a, b = getattr(got, f.name), getattr(want, f.name)
            assert type(a) is type(b) and np.array_equal(a, b), (f.name, a, b)

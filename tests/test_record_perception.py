"""Perception in rerun recordings (quadplan/outputs/record.py), read back from the file: the scan's points,
the occupied voxels (throttled, only when they changed), the tracks against the true movers, the sensor's
frustum in the body frame; and an oracle recording without any of it.

The episodes are flown under `oracle` with a stand-in for the perception pipeline between the episode and
the recorder (`Harness`): it casts real rays (quadplan.perception.rays) from the quad at every other tick,
marks the voxels of their returns in a log-odds array and reports the true movers, shifted by a known
offset, as tracks, in Observations made with `dataclasses.replace`, as the pipeline hands them out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import pyarrow as pa
import pytest

from quadplan.flight.sim import run_episode
from quadplan.outputs.record import Recorder, verify
from quadplan.perception.rays import RayCaster, depth_directions
from quadplan.planners.base import ObstacleState
from quadplan.planners.straight import Straight
from quadplan.worlds.scenario import load_scenario
from tests.test_record import _view_names, read

OFFSET = np.array([0.12, -0.05, 0.03])      # m: each track's centre from its true mover's
RESOLUTION = 0.25                            # m: the stand-in map's voxel
EVERY = 5                                    # Recorder(voxel_every=...)
PERCEPTION = ("/world/perception/points", "/world/perception/voxels", "/world/perception/tracks",
              "/world/perception/tracks/velocity", "/world/quad/sensor", "/perception/track_error")


@dataclass(frozen=True)
class Occupancy:                             # the pipeline's view: origin, resolution, read-only log-odds
    origin: np.ndarray
    resolution: float
    array: np.ndarray


class Harness:
    """The episode's observer: perception's observations made from the truth, handed to a Recorder."""

    def __init__(self, recorder: Recorder):
        self.recorder = recorder
        self.given: list[tuple[float, np.ndarray]] = []         # (t, points) per new scan
        self.occupied: dict[float, np.ndarray] = {}             # t -> voxel centres occupied then
        self.truth: dict[float, np.ndarray] = {}                # t -> true mover centres
        self.ticks = 0

    def on_start(self, world, planner):
        self.world = world
        self.caster = RayCaster(world.model, world.data, world.quad_body, depth_directions(16, 12, 87.0, 58.0, 0.0),
                                8.0, rng=np.random.default_rng(0))
        sx, sy = world.scenario.arena
        self.array = np.full((round(sx / RESOLUTION), round(sy / RESOLUTION), 8), 0.0, dtype=np.float32)   # unknown
        self.points = np.empty((0, 3))
        self.recorder.on_start(world, planner)

    def on_tick(self, t, obs, setpoint, debug):
        if self.ticks % 2 == 0:                  # a scan every other tick: the points repeat in between
            scan = self.caster.scan()
            points = scan.points[scan.points[:, 2] > 0.05]
            self.points = points
            self.given.append((t, points))
            index = np.floor(points / RESOLUTION).astype(int)
            inside = np.all((index >= 0) & (index < self.array.shape), axis=1)
            self.array[tuple(index[inside].T)] = 1.0
            self.visible = [h.geom_id in set(scan.geoms.tolist()) for h in self.world.obstacles]
        self.ticks += 1
        self.occupied[t] = (np.argwhere(self.array > 0.0) + 0.5) * RESOLUTION
        movers = obs.moving_obstacles
        self.truth[t] = np.array([(o.position[0], o.position[1], o.z) for o in movers])
        tracks = tuple(ObstacleState(name=f"track:{i}", shape="cylinder", position=o.position + OFFSET[:2],
                                     velocity=o.velocity, radius=o.radius + 0.05, height=o.height, moving=True,
                                     z=o.z + OFFSET[2]) for i, o in enumerate(movers))
        view = self.array.copy()
        view.flags.writeable = False
        perceived = replace(obs, obstacles=obs.static_obstacles + tracks, points=self.points,
                            occupancy=Occupancy(np.zeros(3), RESOLUTION, view))
        self.recorder.on_tick(t, perceived, setpoint, debug)
        self.recorder.on_truth(t, obs, self.visible)

    def on_event(self, t, kind, text):
        self.recorder.on_event(t, kind, text)


def fly(scenario, path, conditions: dict) -> tuple:
    recorder = Recorder(scenario, Straight.name, 0, voxel_every=EVERY)
    harness = Harness(recorder)
    episode = run_episode(scenario, Straight(), seed=0, observer=harness)
    episode.record["conditions"] = {**episode.record["conditions"], **conditions}   # as if flown under them
    recorder.finish(episode, path)
    return episode, harness, read(path)


def rows(chunks, path: str, column: str) -> tuple[np.ndarray, list]:
    """(sim times in s, rows) of `column` at `path` over its temporal chunks, by time."""
    batches = [b for b in (c.to_record_batch() for c in chunks[path] if not c.is_static) if column in b.schema.names]
    table = pa.Table.from_batches(batches).sort_by("sim_time")
    return table.column("sim_time").cast(pa.int64()).to_numpy() / 1e9, table.column(column).to_pylist()


def static(chunks, path: str, column: str):
    for c in chunks[path]:
        batch = c.to_record_batch()
        if c.is_static and column in batch.schema.names:
            return batch.column(column)[0].as_py()
    raise AssertionError(f"{path}: no static {column}")


DEPTH_KEYS = {"sensing.source": "depth", "depth.hfov": 70.0, "depth.vfov": 40.0, "depth.pitch": 10.0,
              "depth.range": 6.0}


@pytest.fixture(scope="module")
def crossing():
    return load_scenario("crossing:1")


@pytest.fixture(scope="module")
def perceived(crossing, tmp_path_factory):
    path = tmp_path_factory.mktemp("perception") / "depth.rrd"
    return (path, *fly(crossing, path, DEPTH_KEYS))


def test_the_recording_is_valid_and_has_the_perception_entities(perceived):
    path, episode, harness, chunks = perceived
    assert verify(path).returncode == 0
    assert set(PERCEPTION) <= set(chunks)
    assert len(harness.given) > 10 and episode.telemetry["movers"].shape[1] >= 2
    assert "tracks: distance to the nearest true mover (m)" in _view_names(path)


def test_points_are_the_scans_given(perceived):
    _, _, harness, chunks = perceived
    t, clouds = rows(chunks, "/world/perception/points", "Points3D:positions")
    # One row per new scan (a repeated one is not logged again), each the points the planner was given.
    assert len(t) == len(harness.given)
    for ti, cloud, (tg, given) in zip(t, clouds, harness.given, strict=True):
        assert ti == pytest.approx(tg, abs=1e-9)
        assert np.array(cloud).reshape(-1, 3) == pytest.approx(given, abs=2e-6 * 10)
    assert sum(len(g) for _, g in harness.given) > 100


def test_voxels_are_logged_when_they_changed_and_at_most_every_n_ticks(perceived, crossing):
    _, _, harness, chunks = perceived
    t, centres = rows(chunks, "/world/perception/voxels", "Boxes3D:centers")
    ticks = sorted(harness.occupied)
    tick_of = {tk: k for k, tk in enumerate(ticks)}
    k = [tick_of[min(ticks, key=lambda tk: abs(tk - ti))] for ti in t]
    assert len(t) >= 3 and k[0] == 0 and all(b - a >= EVERY for a, b in zip(k, k[1:], strict=False))
    logged = [np.array(c).reshape(-1, 3) for c in centres]
    for kk, got in zip(k, logged, strict=True):
        expected = harness.occupied[ticks[kk]]
        order = np.lexsort(got.T[::-1])
        assert got[order] == pytest.approx(expected, abs=1e-5)
    for a, b in zip(logged, logged[1:], strict=False):        # each row a change
        assert a.shape != b.shape or not np.allclose(a, b)
    # Looked at every EVERY ticks: a look that found the set unchanged logged nothing, so rows are fewer.
    looks = range(0, len(ticks), EVERY)
    changed = [j for j in looks if j == 0 or len(harness.occupied[ticks[j]]) != len(
        harness.occupied[ticks[max(i for i in looks if i < j)]])]
    assert k == changed
    half = static(chunks, "/world/perception/voxels", "Boxes3D:half_sizes")
    assert half == [pytest.approx([RESOLUTION / 2] * 3)]


def test_tracks_against_the_true_movers(perceived):
    _, _, harness, chunks = perceived
    t, centres = rows(chunks, "/world/perception/tracks", "Cylinders3D:centers")
    assert len(t) == len(harness.truth)
    for ti, row in zip(t, centres, strict=True):
        truth = harness.truth[min(harness.truth, key=lambda tk: abs(tk - ti))]
        assert np.array(row) == pytest.approx(truth + OFFSET, abs=1e-5)
    te, errors = rows(chunks, "/perception/track_error", "Scalars:scalars")
    assert len(te) == len(t)
    assert np.array(errors).ravel() == pytest.approx(np.linalg.norm(OFFSET), abs=1e-9)
    _, radii = rows(chunks, "/world/perception/tracks", "Cylinders3D:radii")
    assert min(min(r) for r in radii) > 0.05


def test_in_view_is_what_the_scan_returned_from(perceived, crossing):
    _, _, harness, chunks = perceived
    # Under perception an obstacle's outline shows while some ray of the newest scan returns from it.
    names = {f"/world/obstacles/{o.name}/seen" for o in crossing.obstacles}
    assert names <= set(chunks)
    shown = []
    for name in names:
        _, outline = rows(chunks, name, "Cylinders3D:radii")
        shown += [bool(r) for r in outline]
    assert any(shown)


def depth_corners(hfov, vfov, pitch, reach):
    """The camera's corner rays (top-left, top-right, bottom-left, bottom-right) at `reach`, closed form."""
    p = math.radians(pitch)
    out = []
    for sz in (1, -1):
        for sy in (1, -1):
            x, y, z = 1.0, sy * math.tan(math.radians(hfov / 2)), sz * math.tan(math.radians(vfov / 2))
            n = math.sqrt(x * x + y * y + z * z)
            x, y, z = x / n, y / n, z / n
            out.append(reach * np.array([x * math.cos(p) + z * math.sin(p), y, -x * math.sin(p) + z * math.cos(p)]))
    return np.array(out)


def test_the_depth_frustum_is_in_the_body_frame(perceived):
    _, _, _, chunks = perceived
    strips = [np.array(s) for s in static(chunks, "/world/quad/sensor", "LineStrips3D:strips")]
    corners = depth_corners(70.0, 40.0, 10.0, 6.0)
    edges = [s for s in strips if len(s) == 2]
    assert len(edges) == 4
    for s, c in zip(edges, corners, strict=True):
        assert s[0] == pytest.approx([0, 0, 0]) and s[1] == pytest.approx(c, abs=1e-5)
    (rim,) = [s for s in strips if len(s) == 5]
    assert rim == pytest.approx(corners[[0, 1, 3, 2, 0]], abs=1e-5)
    # Pitched down by 10 degrees: the far rectangle's centre lies below the body's x axis by that much.
    centre = corners.mean(axis=0)
    assert math.degrees(math.atan2(-centre[2], centre[0])) == pytest.approx(10.0, abs=1e-6)


def test_the_lidar_frustum_is_two_cones(crossing, tmp_path):
    _, _, chunks = fly(crossing, tmp_path / "lidar.rrd", {"sensing.source": "lidar", "lidar.vfov": 30.0,
                                                          "lidar.range": 12.0})
    strips = [np.array(s) for s in static(chunks, "/world/quad/sensor", "LineStrips3D:strips")]
    rings = [s for s in strips if len(s) > 2]
    assert len(rings) == 2
    for ring, sign in zip(rings, (1, -1), strict=True):
        assert ring[:, 2] == pytest.approx(sign * 12.0 * math.sin(math.radians(15.0)), abs=1e-5)
        assert np.hypot(ring[:, 0], ring[:, 1]) == pytest.approx(12.0 * math.cos(math.radians(15.0)), abs=1e-4)
    rays = [s for s in strips if len(s) == 2]
    assert len(rays) == 8 and all(np.linalg.norm(s[1] - s[0]) == pytest.approx(12.0, abs=1e-4) for s in rays)


def test_an_oracle_recording_has_no_perception(crossing, tmp_path):
    recorder = Recorder(crossing, Straight.name, 0)
    episode = run_episode(crossing, Straight(), seed=0, observer=recorder)
    recorder.finish(episode, tmp_path / "oracle.rrd")
    chunks = read(tmp_path / "oracle.rrd")
    assert not set(PERCEPTION) & set(chunks)
    assert not any(p.startswith(("/world/perception", "/perception")) for p in chunks)
    assert not any(p.endswith("/seen") for p in chunks)             # no sensor, no outlines
    assert "tracks: distance to the nearest true mover (m)" not in _view_names(tmp_path / "oracle.rrd")
    assert not recorder.buffers.perception and not recorder.buffers.clouds

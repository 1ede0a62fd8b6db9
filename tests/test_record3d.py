"""Rerun recordings of 3-D worlds, read back from the file: spheres, floating boxes at their height, the
ceiling, the goal ball, a thrown ball's height over time against the closed form, the flown 3-D path and
a planner's path in 3-D (and a 2-D planner's at its altitude)."""

import math

import numpy as np
import pyarrow as pa
import pytest

from quadplan.flight.sim import run_episode
from quadplan.outputs.record import Recorder, verify
from quadplan.planners.straight import Straight
from quadplan.worlds.scenario import load_scenario
from quadplan.worlds.world import CEILING_THICKNESS
from tests.test_record import _view_names, read, static_values

H, Z, G = 4.0, 1.5, 9.81
BALL = {"origin": (5.5, 1.0, 1.0), "v": (0.0, 1.0, 3.0), "t0": 1.0, "r": 0.2}

WORLD = f"""
name = "window-ball"
time_limit = 20.0
[arena]
size = [8.0, 6.0, {H}]
ceiling = true
[start]
position = [1.0, 3.0, {Z}]
[goal]
position = [7.0, 3.0, {Z}]
[[obstacles]]
name = "beam"
shape = "box"
position = [3.0, 3.0, 2.8]
size = [0.3, 6.0, 0.3]
[[obstacles]]
name = "orb"
shape = "sphere"
position = [4.0, 5.0, 2.5]
radius = 0.4
[[obstacles]]
name = "post"
shape = "cylinder"
position = [6.0, 5.2]
radius = 0.2
height = 2.0
[[obstacles]]
name = "ball"
shape = "sphere"
position = [{BALL["origin"][0]}, {BALL["origin"][1]}, {BALL["origin"][2]}]
radius = {BALL["r"]}
[obstacles.motion]
kind = "ballistic"
velocity = [{BALL["v"][0]}, {BALL["v"][1]}, {BALL["v"][2]}]
start_time = {BALL["t0"]}
"""


class Planner3D(Straight):
    """`straight` as a 3-D planner whose debug path is 3-D on four ticks of eight (rising with the tick) and
    2-D on the others, whose target is a point in the air and whose velocity command climbs."""

    name = "test-3d"
    dims = 3

    def reset(self, obs):
        super().reset(obs)
        self.ticks = 0

    def plan(self, obs):
        sp = super().plan(obs)
        k, self.ticks = self.ticks, self.ticks + 1
        if k % 8 < 4:
            path = np.array([[1.0, 3.0, 1.0 + 0.01 * k], [4.0, 3.0, 2.0], [7.0, 3.0, Z]])
        else:
            path = np.array([[1.0, 3.0], [7.0, 3.0 + 0.01 * k]])
        self._debug = {"path": path, "target": (7.0, 3.0, 2.0 + 0.01 * k), "velocity": (0.5, 0.1, 0.01 * k)}
        return sp

    def debug(self):
        return dict(self._debug)


def temporal(chunks, path: str, column: str) -> tuple[np.ndarray, list]:
    """(sim times in s, rows) of `column` at `path`, over the temporal chunks that hold it, by time."""
    batches = [b for b in (c.to_record_batch() for c in chunks[path] if not c.is_static) if column in b.schema.names]
    table = pa.Table.from_batches(batches).sort_by("sim_time")
    return table.column("sim_time").cast(pa.int64()).to_numpy() / 1e9, table.column(column).to_pylist()


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    d = tmp_path_factory.mktemp("w3")
    (d / "window-ball.toml").write_text(WORLD)
    return load_scenario(str(d / "window-ball.toml"))


@pytest.fixture(scope="module")
def recorded(world, tmp_path_factory):
    path = tmp_path_factory.mktemp("rec3") / "w.rrd"
    recorder = Recorder(world, Planner3D.name, 0)
    episode = run_episode(world, Planner3D(), seed=0, observer=recorder)
    recorder.finish(episode, path)
    return episode, recorder, path, read(path)


def test_the_3d_recording_is_valid_and_flies(recorded):
    episode, _, path, chunks = recorded
    assert episode.record["status"] == "success", episode.record["status"]
    assert verify(path).returncode == 0
    assert {"/world/ceiling", "/world/obstacles/orb", "/world/obstacles/ball", "/world/obstacles/beam",
            "/world/trail", "/world/path", "/world/target"} <= set(chunks)


def test_sphere_floating_box_and_cylinder_stand_where_they_are(recorded):
    _, _, _, chunks = recorded
    orb = static_values(chunks, "/world/obstacles/orb")
    assert orb["Ellipsoids3D:half_sizes"] == [pytest.approx([0.4, 0.4, 0.4])]
    assert orb["Ellipsoids3D:centers"] == [pytest.approx([4.0, 5.0, 2.5])]
    beam = static_values(chunks, "/world/obstacles/beam")
    assert beam["Boxes3D:centers"] == [pytest.approx([3.0, 3.0, 2.8])]          # in the air, at its z
    assert beam["Boxes3D:half_sizes"] == [pytest.approx([0.15, 3.0, 0.15])]
    post = static_values(chunks, "/world/obstacles/post")                        # on the floor, 2 m tall
    assert post["Cylinders3D:centers"] == [pytest.approx([6.0, 5.2, 1.0])]
    assert post["Cylinders3D:lengths"] == pytest.approx([2.0])
    ball = static_values(chunks, "/world/obstacles/ball")                        # placed by its transform
    assert ball["Ellipsoids3D:half_sizes"] == [pytest.approx([0.2, 0.2, 0.2])]
    assert ball["Ellipsoids3D:centers"] == [pytest.approx([0.0, 0.0, 0.0])]


def test_ceiling_goal_ball_and_arena_box(recorded, world):
    _, _, _, chunks = recorded
    ceiling = static_values(chunks, "/world/ceiling")
    assert ceiling["Boxes3D:centers"] == [pytest.approx([4.0, 3.0, H + CEILING_THICKNESS / 2])]
    assert ceiling["Boxes3D:half_sizes"] == [pytest.approx([4.0, 3.0, CEILING_THICKNESS / 2])]
    assert 0 < ceiling["Boxes3D:colors"][0] & 0xFF < 128                         # translucent
    goal = static_values(chunks, "/world/goal")
    assert goal["Ellipsoids3D:centers"] == [pytest.approx([7.0, 3.0, Z])]
    assert goal["Ellipsoids3D:half_sizes"] == [pytest.approx([world.goal_tolerance] * 3)]
    strips = [np.array(s) for s in static_values(chunks, "/world/arena")["LineStrips3D:strips"]]
    points = np.concatenate(strips)
    assert points[:, 2].min() == 0.0 and points[:, 2].max() == pytest.approx(H)
    assert len(strips) == 6                              # floor outline, top outline, four vertical edges


def test_thrown_ball_height_over_time_is_the_closed_form(recorded):
    """The ball's centre over time is the closed form of the throw. A telemetry row at t holds the movers
    where they stood during the physics step that ended at t (they are placed at its start): t - dt."""
    episode, recorder, _, chunks = recorded
    t, rows = temporal(chunks, "/world/obstacles/ball", "Transform3D:translation")
    xyz = np.array([r[0] for r in rows])
    x0, y0, z0 = BALL["origin"]
    vx, vy, vz = BALL["v"]
    r = BALL["r"]
    land = (vz + math.sqrt(vz * vz + 2 * G * (z0 - r))) / G          # z0 + vz tau - g tau^2 / 2 = r
    placed = np.maximum(t - recorder.buffers.scene["dt"], 0.0)
    tau = np.clip(placed - BALL["t0"], 0.0, land)
    expected = np.column_stack([x0 + vx * tau, y0 + vy * tau, np.maximum(z0 + vz * tau - G * tau ** 2 / 2, r)])
    assert xyz == pytest.approx(expected, abs=1e-5)
    assert t[0] == 0.0 and t[-1] == pytest.approx(episode.record["sim_time"])
    # It rose, came down, and rests where it landed.
    assert xyz[:, 2].max() == pytest.approx(z0 + vz ** 2 / (2 * G), abs=0.01)
    assert xyz[-1, 2] == pytest.approx(r) and t[-1] > BALL["t0"] + land


def test_trail_is_the_flown_3d_path(recorded, world):
    episode, _, _, chunks = recorded
    t, rows = temporal(chunks, "/world/trail", "LineStrips3D:strips")
    segments = np.array([row[0] for row in rows])                  # (n, 2, 3): one segment per row
    assert np.allclose(segments[1:, 0], segments[:-1, 1])           # joined end to start
    tele_t, pos = episode.telemetry["t"], episode.telemetry["pos"]
    ends = np.array([pos[np.argmin(np.abs(tele_t - ti))] for ti in t])
    assert segments[:, 1] == pytest.approx(ends, abs=1e-5)
    z = np.concatenate([segments[:, 0, 2], segments[-1:, 1, 2]])
    assert z[0] < 0.1 and z.max() == pytest.approx(Z, abs=0.15)     # from the floor up to the flight altitude
    assert segments[-1, 1] == pytest.approx(pos[-1], abs=1e-5)


def test_planner_path_in_3d_and_a_2d_path_at_the_altitude(recorded, world):
    _, recorder, _, chunks = recorded
    ticks = recorder.buffers.ticks
    t, rows = temporal(chunks, "/world/path", "LineStrips3D:strips")
    assert len(t) == len(ticks)                                      # the path changes every tick
    for ti, row in zip(t, rows, strict=True):
        k = int(np.argmin([abs(tk.t - ti) for tk in ticks]))
        given = np.asarray(ticks[k].debug["path"], dtype=float)
        drawn = np.array(row[0])
        if given.shape[1] == 3:
            assert drawn == pytest.approx(given, abs=1e-6)
        else:
            assert drawn[:, :2] == pytest.approx(given, abs=1e-6) and drawn[:, 2] == pytest.approx(world.altitude)
    assert {len(r[0]) for r in rows} == {2, 3}                       # both kinds occurred
    _, targets = temporal(chunks, "/world/target", "Points3D:positions")
    assert np.array([r[0] for r in targets]) == pytest.approx(np.array([tk.debug["target"] for tk in ticks]),
                                                              abs=1e-5)
    _, arrows = temporal(chunks, "/world/heading", "Arrows3D:vectors")
    assert np.array([r[0] for r in arrows]) == pytest.approx(np.array([tk.debug["velocity"] for tk in ticks]),
                                                             abs=1e-6)


def test_a_3d_world_opens_with_a_side_view(recorded):
    names = _view_names(recorded[2])
    assert "side view" in names and "top view" in names and "scene" in names


def test_a_3d_world_under_a_sensor_colours_the_sphere_over_time(world, tmp_path):
    """Under range-3 the ball (a sphere) gets its colour over time and an outline while in view."""
    recorder = Recorder(world, Planner3D.name, 0)
    episode = run_episode(world, Planner3D(), seed=0, observer=recorder, condition="range-3")
    recorder.finish(episode, tmp_path / "r.rrd")
    assert verify(tmp_path / "r.rrd").returncode == 0
    chunks = read(tmp_path / "r.rrd")
    _, colours = temporal(chunks, "/world/obstacles/orb", "Ellipsoids3D:colors")
    alpha = {r[0] & 0xFF for r in colours}
    _, outline = temporal(chunks, "/world/obstacles/orb/seen", "Ellipsoids3D:half_sizes")
    shown = [r[0] for r in outline if r]
    assert alpha <= {230, 80} and shown and all(s == pytest.approx([0.43] * 3) for s in shown)

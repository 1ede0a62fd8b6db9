"""Rerun recordings: contents read back from the file, validity, no effect on the episode, the CLI."""

import json
import math
import subprocess
import sys

import numpy as np
import pyarrow as pa
import pytest

from quadplan.cli import main
from quadplan.flight.sim import run_episode
from quadplan.outputs.record import _HEADING_RGBA, _VELOCITY_RGBA, Recorder, record_path, rerun_executable, verify, xyzw
from quadplan.planners import planner_names
from quadplan.planners.base import Setpoint
from quadplan.planners.straight import Straight
from quadplan.worlds.scenario import load_scenario

rr = pytest.importorskip("rerun")
from rerun.chunk import RrdReader  # noqa: E402

WALL_CLOCK = {"wall_time", "real_time_factor", "planner_tick_mean_ms", "planner_tick_p95_ms"}

SMALL = """
name = "small"
time_limit = 8.0
[arena]
size = [6.0, 4.0]
[start]
position = [1.0, 1.0]
heading = 60.0
[goal]
position = [5.0, 3.0]
[[obstacles]]
name = "crate"
shape = "box"
position = [3.0, 3.4]
size = [0.6, 0.4]
yaw = 30.0
[[obstacles]]
name = "drifter"
shape = "cylinder"
position = [5.0, 0.3]
radius = 0.2
[obstacles.motion]
kind = "waypoints"
points = [[1.0, 0.3]]
speed = 0.5
"""


class MapPlanner(Straight):
    """`straight` with a cell map (distance to the goal, 300 inside obstacles) and FCD-style debug."""

    name = "test-map"
    cell = 0.1

    def reset(self, obs):
        self.arena, self.goal = tuple(obs.arena), np.asarray(obs.goal, dtype=float)
        self._debug, self.ticks = {}, 0

    def weight_map(self):
        nx, ny = round(self.arena[0] / self.cell), round(self.arena[1] / self.cell)
        x = (np.arange(nx) + 0.5) * self.cell
        y = (np.arange(ny) + 0.5) * self.cell
        return np.hypot(x[:, None] - self.goal[0], y[None, :] - self.goal[1]) + 0.5

    def plan(self, obs):
        sp = super().plan(obs)
        k, self.ticks = self.ticks % 8, self.ticks + 1
        self._debug = {"neighbours": [float(k + i) for i in range(8)], "value": float(k),
                       "heading": math.atan2(sp.velocity[1], sp.velocity[0]),
                       "cell": (int(obs.xy[0] / self.cell), int(obs.xy[1] / self.cell))}
        return sp

    def debug(self):
        return dict(self._debug)


def read(path) -> dict[str, list]:
    """Entity path -> its chunks, from the file."""
    out: dict[str, list] = {}
    for c in RrdReader(path).stream().to_chunks():
        out.setdefault(c.entity_path, []).append(c)
    return out


def temporal(chunks, path: str) -> pa.Table:
    batches = [c.to_record_batch() for c in chunks[path] if not c.is_static]
    return pa.Table.from_batches(batches).sort_by("sim_time")


def seconds(column) -> np.ndarray:
    return column.cast(pa.int64()).to_numpy() / 1e9


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    d = tmp_path_factory.mktemp("small")
    (d / "small.toml").write_text(SMALL)
    return load_scenario(str(d / "small.toml"))


@pytest.fixture(scope="module")
def recorded(small, tmp_path_factory):
    path = tmp_path_factory.mktemp("rec") / "small.rrd"
    planner = MapPlanner()
    recorder = Recorder(small, planner.name, 0)
    episode = run_episode(small, planner, seed=0, observer=recorder)
    recorder.finish(episode, path)
    return episode, path, read(path)


def test_recording_holds_scene_decision_signals_and_events(recorded):
    episode, path, chunks = recorded
    assert episode.record["status"] == "success"
    expected = {"/world", "/world/floor", "/world/arena", "/world/goal", "/world/start", "/world/obstacles/crate",
                "/world/obstacles/drifter", "/world/quad", "/world/quad/rotors", "/world/quad/hull",
                "/world/trail", "/world/map", "/world/heading", "/planner/neighbours", "/planner/heading",
                "/signals/position/actual", "/signals/position/setpoint", "/signals/velocity/actual",
                "/signals/velocity/setpoint", "/signals/attitude/actual", "/signals/attitude/setpoint",
                "/signals/thrust", "/events", "/episode"}
    assert expected <= set(chunks), expected - set(chunks)
    quad = temporal(chunks, "/world/quad")
    t = seconds(quad.column("sim_time"))
    assert t[0] == 0.0 and t[-1] == pytest.approx(episode.record["sim_time"])
    assert len(t) == len(episode.telemetry["t"]) + 1
    steps = quad.column("step").to_numpy()
    assert steps[-1] == round(episode.record["sim_time"] / 0.002)


def test_rrd_verify_passes(recorded):
    p = verify(recorded[1])
    assert p.returncode == 0, p.stderr


def _view_names(path) -> list[str]:
    reader = RrdReader(path)
    (store,) = reader.blueprints()
    names = []
    for c in reader.stream(store=store).to_chunks():
        batch = c.to_record_batch()
        if "ViewBlueprint:display_name" in batch.schema.names:
            names += [row[0] for row in batch.column("ViewBlueprint:display_name").to_pylist()]
    return sorted(names)


def test_every_file_opens_on_the_default_layout(recorded, small, tmp_path):
    """The layout is rendered once per process and re-sent: the second file must carry it as well."""
    names = _view_names(recorded[1])
    assert {"scene", "cell map", "events", "rotor thrust (N)", "u1..u8 (0..315 deg)"} <= set(names)
    recorder = Recorder(small, MapPlanner.name, 1)
    recorder.finish(run_episode(small, MapPlanner(), seed=1, observer=recorder), tmp_path / "again.rrd")
    assert _view_names(tmp_path / "again.rrd") == names
    printed = subprocess.run([rerun_executable(), "rrd", "print", str(tmp_path / "again.rrd")], capture_output=True,
                             text=True, timeout=60).stdout
    assert "BlueprintActivationCommand" in printed and "make_default: true" in printed
    # A planner without a map or neighbour values gets the layout without those views.
    recorder = Recorder(small, "straight", 1)
    recorder.finish(run_episode(small, "straight", seed=1, observer=recorder), tmp_path / "plain.rrd")
    plain = _view_names(tmp_path / "plain.rrd")
    assert "top view" in plain and "cell map" not in plain and "u1..u8 (0..315 deg)" not in plain


def test_scene_made_once_per_world_is_each_files_own(recorded, small, tmp_path):
    """The static scene is built once per world and process: a second episode there gets the same
    shapes, another world gets its own."""
    first = recorded[2]
    recorder = Recorder(small, "straight", 2)
    recorder.finish(run_episode(small, "straight", seed=2, observer=recorder), tmp_path / "same.rrd")
    again = read(tmp_path / "same.rrd")
    for path in ("/world/obstacles/crate", "/world/floor", "/world/quad/rotors"):
        (a,), (b,) = ([c.to_record_batch() for c in chunks[path] if c.is_static] for chunks in (first, again))
        assert a.drop_columns(["rerun.controls.RowId"]).equals(b.drop_columns(["rerun.controls.RowId"]))
    other = load_scenario("slalom")
    recorder = Recorder(other, "straight", 0)
    recorder.finish(run_episode(other, "straight", seed=0, observer=recorder), tmp_path / "other.rrd")
    chunks = read(tmp_path / "other.rrd")
    names = {p.rsplit("/", 1)[1] for p in chunks if p.startswith("/world/obstacles/")}
    assert names == {o.name for o in other.obstacles}
    floor = [c.to_record_batch() for c in chunks["/world/floor"] if c.is_static][0]
    assert floor.column("Boxes3D:half_sizes")[0].as_py()[0][:2] == pytest.approx([a / 2 for a in other.arena])


def test_quad_pose_is_xyzw_and_follows_the_telemetry(recorded):
    episode, _, chunks = recorded
    quad = temporal(chunks, "/world/quad")
    q0 = np.array(quad.column("Transform3D:quaternion")[0].as_py()[0])
    half = math.radians(60.0) / 2                          # start heading 60 deg, level on the floor
    assert q0 == pytest.approx([0.0, 0.0, math.sin(half), math.cos(half)], abs=1e-6)
    q = np.array([r[0] for r in quad.column("Transform3D:quaternion").to_pylist()[1:]])
    assert q == pytest.approx(xyzw(episode.telemetry["quat"]), abs=1e-6)
    p = np.array([r[0] for r in quad.column("Transform3D:translation").to_pylist()[1:]])
    assert p == pytest.approx(episode.telemetry["pos"], abs=1e-5)


def test_obstacles_have_their_shapes_and_the_mover_moves(recorded):
    episode, _, chunks = recorded
    crate = [c.to_record_batch() for c in chunks["/world/obstacles/crate"] if c.is_static][0]
    assert crate.column("Boxes3D:half_sizes")[0].as_py()[0] == pytest.approx([0.3, 0.2, 1.5])
    q = crate.column("Boxes3D:quaternions")[0].as_py()[0]
    assert q == pytest.approx([0, 0, math.sin(math.radians(15)), math.cos(math.radians(15))], abs=1e-6)
    drifter = temporal(chunks, "/world/obstacles/drifter")
    xyz = np.array([r[0] for r in drifter.column("Transform3D:translation").to_pylist()])
    assert xyz[0] == pytest.approx([5.0, 0.3, 1.5])
    assert xyz[1:] == pytest.approx(episode.telemetry["movers"][:, 0, :], abs=1e-5)  # float32


def test_cell_map_rows_are_y_from_the_top(recorded, small):
    _, _, chunks = recorded
    static = [c.to_record_batch() for c in chunks["/world/map"] if c.is_static][0]
    fmt = static.column("GridMap:format")[0].as_py()[0]
    nx, ny = fmt["width"], fmt["height"]
    assert (nx, ny) == (60, 40) and static.column("GridMap:cell_size")[0].as_py()[0] == pytest.approx(0.1)
    maps = temporal(chunks, "/world/map")
    t = seconds(maps.column("sim_time"))
    assert len(t) == 1                    # the map never changes: one snapshot
    img = np.frombuffer(bytes(maps.column("GridMap:data")[0].as_py()[0]), dtype=np.uint8).reshape(ny, nx)
    row, col = np.unravel_index(np.argmin(img), img.shape)
    gi, gj = int(small.goal[0] / 0.1), int(small.goal[1] / 0.1)
    assert abs(col - gi) <= 1 and abs((ny - 1 - row) - gj) <= 1


def test_decision_neighbours_and_heading(recorded):
    episode, _, chunks = recorded
    bars = temporal(chunks, "/planner/neighbours")
    values = [r[0]["buffer"] for r in bars.column("BarChart:values").to_pylist()]
    assert len(values) == episode.record["planner_ticks"]
    assert values[0] == [float(i) for i in range(8)] and values[1] == [float(1 + i) for i in range(8)]
    relative = temporal(chunks, "/planner/neighbours_relative")
    assert [r[0]["buffer"] for r in relative.column("BarChart:values").to_pylist()][1] == [float(i) for i in range(8)]
    abscissa = [c.to_record_batch() for c in chunks["/planner/neighbours"] if c.is_static][0]
    assert abscissa.column("BarChart:abscissa")[0].as_py()[0]["buffer"] == [45.0 * k for k in range(8)]
    arrows = temporal(chunks, "/world/heading")
    assert arrows.num_rows == episode.record["planner_ticks"]


def test_signals_in_degrees_and_newtons(recorded):
    episode, _, chunks = recorded
    att = temporal(chunks, "/signals/attitude/actual")
    yaw0 = att.column("Scalars:scalars")[0].as_py()[2]
    assert yaw0 == pytest.approx(math.degrees(math.atan2(*reversed(_yaw_vec(episode.telemetry["quat"][0])))))
    thrust = temporal(chunks, "/signals/thrust")
    assert np.array(thrust.column("Scalars:scalars").to_pylist()) == pytest.approx(episode.telemetry["thrust"])


class MixedPlanner(Straight):
    """`straight` whose debug values take the branches no one planner takes together: a heading on even ticks,
    a velocity command on odd ones, a path on even ticks that changes every fourth tick, and a position
    setpoint (with no `target`) every third tick."""

    name = "test-mixed"

    def reset(self, obs):
        self._debug, self.ticks = {}, 0

    def plan(self, obs):
        sp = super().plan(obs)
        k, self.ticks = self.ticks, self.ticks + 1
        if k % 3 == 2:
            sp = Setpoint(position=(float(obs.xy[0]) + 0.5, float(obs.xy[1]) + 0.3))
        if k % 2 == 0:
            self._debug = {"heading": 0.1 * k, "path": np.array([[1.0, 1.0], [2.0, 1.0 + k // 4]])}
        else:
            self._debug = {"velocity": np.array([0.5, -0.25 * (k % 5)])}
        return sp

    def debug(self):
        return dict(self._debug)


def test_mixed_debug_values_each_have_their_rows(small, tmp_path):
    """Heading and velocity arrows in one episode: one row per tick in tick order, each with its own colour
    (no static one); the heading series only on heading ticks; position setpoints as targets and as the
    setpoint signal (after the start); a path row only where the path changed."""
    planner = MixedPlanner()
    recorder = Recorder(small, planner.name, 0)
    episode = run_episode(small, planner, seed=0, observer=recorder)
    recorder.finish(episode, tmp_path / "mixed.rrd")
    chunks = read(tmp_path / "mixed.rrd")
    ticks = recorder.buffers.ticks
    z = small.altitude
    assert len(ticks) > 12
    t = np.array([tk[0] for tk in ticks])
    heading = [tk[4].get("heading") for tk in ticks]

    arrows = temporal(chunks, "/world/heading")
    assert seconds(arrows.column("sim_time")) == pytest.approx(t, abs=2e-9)
    colour = {c: rr.components.ColorBatch([c]).as_arrow_array().to_pylist()[0] for c in (_HEADING_RGBA,
                                                                                         _VELOCITY_RGBA)}
    assert [r[0] for r in arrows.column("Arrows3D:colors").to_pylist()] == \
        [colour[_HEADING_RGBA if h is not None else _VELOCITY_RGBA] for h in heading]
    assert [r[0] for r in arrows.column("Arrows3D:radii").to_pylist()] == pytest.approx([0.035] * len(ticks))
    assert not [c for c in chunks["/world/heading"] if c.is_static]
    vectors = np.array([r[0] for r in arrows.column("Arrows3D:vectors").to_pylist()])
    expected = np.array([(math.cos(h), math.sin(h), 0.0) if h is not None else (*tk[4]["velocity"], 0.0)
                         for h, tk in zip(heading, ticks, strict=True)])
    assert vectors == pytest.approx(expected, abs=1e-6)
    origins = np.array([r[0] for r in arrows.column("Arrows3D:origins").to_pylist()])
    assert origins == pytest.approx(np.array([tk[1] for tk in ticks]), abs=1e-5)

    degrees = temporal(chunks, "/planner/heading")
    assert seconds(degrees.column("sim_time")) == pytest.approx(t[0::2], abs=2e-9)
    assert [r[0] for r in degrees.column("Scalars:scalars").to_pylist()] == \
        pytest.approx([math.degrees(h) for h in heading[0::2]])

    given = [tk for tk in ticks if tk[2] is not None]
    assert given and len(given) == len(ticks) // 3
    targets = temporal(chunks, "/world/target")
    assert seconds(targets.column("sim_time")) == pytest.approx([tk[0] for tk in given], abs=2e-9)
    assert np.array([r[0] for r in targets.column("Points3D:positions").to_pylist()]) == \
        pytest.approx(np.array([(*tk[2], z) for tk in given]), abs=1e-5)
    setpoints = temporal(chunks, "/signals/position/setpoint")
    assert seconds(setpoints.column("sim_time")) == pytest.approx([0.0] + [tk[0] for tk in given], abs=2e-9)
    assert np.array(setpoints.column("Scalars:scalars").to_pylist()) == \
        pytest.approx(np.array([(*small.start, z)] + [(*tk[2], z) for tk in given]))

    paths = temporal(chunks, "/world/path")
    changed = [k for k in range(0, len(ticks), 2) if k % 4 == 0]
    assert seconds(paths.column("sim_time")) == pytest.approx(t[changed], abs=2e-9)
    strips = paths.column("LineStrips3D:strips").to_pylist()
    assert np.array([s[0] for s in strips]) == pytest.approx(np.array([[[1.0, 1.0, z], [2.0, 1.0 + k // 4, z]]
                                                                   for k in changed]))


def _yaw_vec(q):
    w, x, y, z = q
    return (1 - 2 * (y * y + z * z), 2 * (w * z + x * y))


def test_events_text_log(recorded):
    episode, _, chunks = recorded
    log = temporal(chunks, "/events")
    texts = [r[0] for r in log.column("TextLog:text").to_pylist()]
    assert [s.split(":")[0] for s in texts] == [kind for _, kind, _ in episode.events]
    assert texts[-1].startswith("goal:")


def test_collision_is_an_error_event_with_a_point(tmp_path):
    scenario = load_scenario("head-on")
    path = tmp_path / "head-on.rrd"
    recorder = Recorder(scenario, "straight", 0)
    episode = run_episode(scenario, "straight", observer=recorder)
    recorder.finish(episode, path)
    assert episode.record["status"] == "collision"
    chunks = read(path)
    log = temporal(chunks, "/events")
    last = (log.column("TextLog:text")[-1].as_py()[0], log.column("TextLog:level")[-1].as_py()[0])
    assert last[0].startswith("collision: hit oncoming") and last[1] == "ERROR"
    point = temporal(chunks, "/world/collision")
    assert seconds(point.column("sim_time"))[0] == pytest.approx(episode.record["first_collision"]["time"])
    assert rr.get_global_data_recording() is None          # no global recording state left behind


def _without_wall_clock(rec):
    return {k: v for k, v in rec.items() if k not in WALL_CLOCK}


@pytest.mark.parametrize("planner", ["straight", "map", "astar", "fcdapf"])
def test_recording_does_not_change_the_episode(planner, small, tmp_path):
    if planner not in ("map", *planner_names()):
        pytest.skip(f"{planner} is not registered")

    def fly(observer):
        return run_episode(small, MapPlanner() if planner == "map" else planner, seed=3, observer=observer)

    plain = fly(None)
    recorder = Recorder(small, planner, 3)
    recorded = fly(recorder)
    recorder.finish(recorded, tmp_path / "x.rrd")
    assert _without_wall_clock(recorded.record) == _without_wall_clock(plain.record)
    for k, v in plain.telemetry.items():
        np.testing.assert_array_equal(recorded.telemetry[k], v)
    assert verify(tmp_path / "x.rrd").returncode == 0
    chunks = read(tmp_path / "x.rrd")
    if planner == "astar":
        assert "/world/path" in chunks
    if planner == "fcdapf":
        assert {"/world/map", "/planner/neighbours", "/world/heading"} <= set(chunks)


def test_cli_run_writes_a_recording(tmp_path, capsys):
    path = tmp_path / "run.rrd"
    assert main(["run", "empty", "--planner", "straight", "--rerun", str(path)]) == 0
    assert path.stat().st_size > 0 and verify(path).returncode == 0
    assert "/world/quad" in read(path)
    assert f"quadplan view {path}" in capsys.readouterr().out


@pytest.mark.parametrize("name, what", [("missing.rrd", "no such file"), ("notes.txt", "expected a .rrd")])
def test_view_bad_file_is_one_line_and_exit_2(tmp_path, name, what):
    (tmp_path / "notes.txt").write_text("x")
    p = subprocess.run([sys.executable, "-m", "quadplan", "view", str(tmp_path / name)], capture_output=True,
                       text=True, timeout=60)
    assert p.returncode == 2 and p.stdout == ""
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: view: ") and what in lines[0]


def test_record_path_names_episode_by_its_whole_key(tmp_path, small):
    from quadplan.sweeps.episodelog import trajectory_name

    assert record_path(tmp_path, "paper-static", "fcdapf", 4) == tmp_path / "paper-static__fcdapf__4.rrd"
    assert record_path(tmp_path, "crossing:17", "fcdapf", 4).name == \
        trajectory_name(("crossing:17", "fcdapf", 4, "oracle")).replace(".npz", ".rrd")
    assert record_path("out", load_scenario("paper-static"), "dstar-lite", 2).name == "paper-static__dstar-lite__2.rrd"
    names = {record_path(tmp_path, ref, "straight", 0, cond).name for ref in ("a/w.toml", "b/w.toml")
             for cond in ("oracle", "range-3")}
    assert len(names) == 4


def test_finish_without_start_is_an_error(tmp_path, small):
    with pytest.raises(RuntimeError, match="on_start"):
        Recorder(small, "straight").finish(None, tmp_path / "x.rrd")


def test_bench_records_failures_only(tmp_path):
    out = tmp_path / "res"
    assert main(["bench", "--planners", "straight", "--scenarios", "empty,slalom", "--seeds", "0",
                     "--workers", "1", "--out", str(out), "--record", "failures", "--quiet"]) == 0
    files = sorted(p.name for p in (out / "recordings").iterdir())
    assert files == ["slalom__straight__0.rrd"]            # straight collides there, succeeds in empty
    lines = [json.loads(line) for line in (out / "episodes.jsonl").read_text().splitlines()]
    kept = {line["scenario"]: line.get("observer") for line in lines}
    assert kept["empty"] is None and kept["slalom"].endswith("slalom__straight__0.rrd")
    subprocess.run([rerun_executable(), "rrd", "verify", str(out / "recordings" / files[0])], check=True,
                   capture_output=True)


# -- recordings under a condition: what the planner saw against the truth -----------------------------

SENSED = ("/world/sensor", "/world/observed")


class Capture(Recorder):
    """A recorder that also keeps what the episode shows its observer at each tick: the planner's view
    (`on_tick`) and the truth with the sensor's `visible` (`on_truth`)."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.views, self.truths = [], []

    def on_tick(self, t, obs, setpoint, debug):
        self.views.append((t, obs))
        super().on_tick(t, obs, setpoint, debug)

    def on_truth(self, t, truth, visible):
        self.truths.append((t, truth, list(visible)))
        super().on_truth(t, truth, visible)


def fly_recorded(scenario, planner, condition, path, seed=0):
    recorder = Capture(scenario, planner, seed)
    episode = run_episode(scenario, planner, seed=seed, observer=recorder, condition=condition)
    recorder.finish(episode, path)
    return episode, recorder, read(path)


def temporal_with(chunks, path: str, suffix: str) -> pa.Table:
    """The temporal chunks at `path` that hold a column ending with `suffix` (a moving obstacle has its
    transform in chunks of their own)."""
    batches = [b for b in (c.to_record_batch() for c in chunks[path] if not c.is_static)
               if any(n.endswith(suffix) for n in b.schema.names)]
    return pa.Table.from_batches(batches).sort_by("sim_time")


def static_values(chunks, path: str) -> dict:
    """Component name -> its static value at `path`, over all the static chunks there."""
    out = {}
    for c in chunks[path]:
        if c.is_static:
            batch = c.to_record_batch()
            out.update({n: batch.column(n)[0].as_py() for n in batch.schema.names if ":" in n})
    return out


def seen_per_tick(chunks, name: str, ticks) -> np.ndarray:
    """The outline's presence (`/world/obstacles/NAME/seen`) at each tick time, as the viewer shows it
    (the latest row at or before the time)."""
    table = temporal(chunks, f"/world/obstacles/{name}/seen")
    column = next(c for c in ("Cylinders3D:radii", "Boxes3D:half_sizes") if c in table.schema.names)
    t = seconds(table.column("sim_time"))
    present = np.array([len(r) == 1 for r in table.column(column).to_pylist()])
    return present[np.searchsorted(t, np.asarray(ticks) + 1e-9, side="right") - 1]


@pytest.fixture(scope="module")
def range3(tmp_path_factory):
    path = tmp_path_factory.mktemp("range3") / "range3.rrd"
    scenario = load_scenario("paper-dynamic")
    episode, recorder, chunks = fly_recorded(scenario, "fcdapf", "range-3", path)
    return scenario, episode, recorder, chunks, path


def test_range_recording_highlights_what_the_sensor_saw(range3):
    """Under range-3 the outline and the colour of each obstacle follow the sensor's `visible` from the
    take-off view (t = 0, what planner.reset got) and then tick by tick (no latency: the planner's view
    is this tick's capture); both states occur for each obstacle."""
    scenario, episode, recorder, chunks, path = range3
    assert verify(path).returncode == 0
    names = [o.name for o in recorder.truths[0][1].obstacles]
    assert sorted(names) == sorted(o.name for o in scenario.obstacles)
    ticks = [t for t, _, _ in recorder.truths]
    assert ticks[0] == 0.0 and ticks[1] > 0.0                  # the take-off view, then the ticks
    assert len(ticks) - 1 == episode.record["planner_ticks"] == len(recorder.views)
    visible = np.array([v for _, _, v in recorder.truths])
    for k, name in enumerate(names):
        shown = seen_per_tick(chunks, name, ticks)
        np.testing.assert_array_equal(shown, visible[:, k], err_msg=name)
        assert shown.any() and not shown.all(), name            # seen at times, unseen at others
        colours = temporal_with(chunks, f"/world/obstacles/{name}", ":colors")
        column = next(c for c in colours.schema.names if c.endswith(":colors"))
        t = seconds(colours.column("sim_time"))
        alpha = np.array([r[0] & 0xFF for r in colours.column(column).to_pylist()])
        full = alpha[np.searchsorted(t, np.asarray(ticks) + 1e-9, side="right") - 1] == 230
        np.testing.assert_array_equal(full, visible[:, k], err_msg=name)
        assert t[0] == 0.0 and (alpha[0] == 230) == visible[0, k]   # the take-off view from t = 0
        # Under a sensor the obstacle's own colour is not static (it would hide the temporal one).
        static = [c.to_record_batch() for c in chunks[f"/world/obstacles/{name}"] if c.is_static][0]
        assert not [c for c in static.schema.names if c.endswith(":colors")]
    # ... and what the planner got is exactly those obstacles.
    for (_, obs), v in zip(recorder.views, visible[1:], strict=True):
        assert [o.name for o in obs.obstacles] == [n for n, s in zip(names, v, strict=True) if s]


def test_range_recording_has_the_sensing_disc_following_the_quad(range3):
    _, episode, _, chunks, _ = range3
    disc = static_values(chunks, "/world/sensor/range")
    assert disc["Cylinders3D:radii"] == [3.0]
    ring = np.array(disc["LineStrips3D:strips"][0])
    assert np.hypot(ring[:, 0], ring[:, 1]) == pytest.approx(3.0)
    frame = temporal(chunks, "/world/sensor")
    xyz = np.array([r[0] for r in frame.column("Transform3D:translation").to_pylist()])
    assert xyz[1:, :2] == pytest.approx(episode.telemetry["pos"][:, :2], abs=1e-5) and not xyz[:, 2].any()
    # No field of view, and the positions the planner got are the true ones: nothing more is drawn.
    assert "/world/sensor/fov" not in chunks
    assert not [p for p in chunks if p.startswith("/world/observed")]


def test_oracle_recording_has_no_sensing_entities(recorded):
    _, _, chunks = recorded
    assert not [p for p in chunks if p.startswith(SENSED) or p.endswith("/seen")]
    for name in ("crate", "drifter"):
        static = [c.to_record_batch() for c in chunks[f"/world/obstacles/{name}"] if c.is_static][0]
        assert [c for c in static.schema.names if c.endswith(":colors")]
        assert not [c for c in chunks[f"/world/obstacles/{name}"]
                    if not c.is_static and any(n.endswith(":colors") for n in c.to_record_batch().schema.names)]


def test_oracle_recorder_is_never_shown_the_truth(small):
    recorder = Capture(small, "straight", 0)
    run_episode(small, "straight", observer=recorder, condition="oracle")
    assert recorder.truths == [] and recorder.buffers.views == []


def test_latency_recording_shows_the_delayed_view_beside_the_truth(tmp_path):
    """With latency the highlight is the planner's view (the capture of L ticks ago, not this tick's
    `visible`), and the observed mover and quad positions are drawn where the planner was told they are."""
    scenario = load_scenario("paper-dynamic")
    lag = 5                                                   # ticks at 20 Hz
    episode, recorder, chunks = fly_recorded(scenario, "fcdapf", "sensing.range=3,noise.latency=0.25",
                                             tmp_path / "lag.rrd")
    truths = recorder.truths[1:]                              # the ticks (truths[0] is the take-off view)
    assert recorder.truths[0][0] == 0.0
    names = [o.name for o in truths[0][1].obstacles]
    ticks = np.array([t for t, _, _ in truths])
    visible = np.array([v for _, _, v in truths])
    earlier = np.maximum(np.arange(len(ticks)) - lag, 0)
    for k, name in enumerate(names):
        np.testing.assert_array_equal(seen_per_tick(chunks, name, ticks), visible[earlier, k], err_msg=name)
    assert (visible[earlier] != visible).any()               # the delay shows somewhere
    quad = temporal(chunks, "/world/observed/quad")
    at = seconds(quad.column("sim_time")) > 0.0               # the ticks' rows
    assert seconds(quad.column("sim_time"))[at] == pytest.approx(ticks)
    told = np.array([r[0] for r in quad.column("Points3D:positions").to_pylist()])[at]
    truth_then = np.array([truths[i][1].position for i in earlier])
    assert told == pytest.approx(truth_then, abs=1e-5)
    points = temporal(chunks, "/world/observed/obstacles")
    rows = [r for r, t in zip(points.column("Points3D:positions").to_pylist(), seconds(points.column("sim_time")),
                              strict=True) if t > 0.0]
    assert [len(r) for r in rows] == [int(v.sum()) for v in visible[earlier]]
    for i, row in zip(earlier, rows, strict=True):
        expected = [truths[i][1].obstacles[k].position for k in np.flatnonzero(visible[i])]
        assert np.array(row).reshape(-1, 3)[:, :2] == pytest.approx(np.array(expected).reshape(-1, 2), abs=1e-5)


def test_fov_wedge_turns_with_the_direction_of_flight(small, tmp_path):
    episode, recorder, chunks = fly_recorded(small, "straight", "sensing.fov=90", tmp_path / "fov.rrd")
    strip = np.array(static_values(chunks, "/world/sensor/fov")["LineStrips3D:strips"][0])
    angles = np.degrees(np.arctan2(strip[1:-1, 1], strip[1:-1, 0]))
    assert angles.min() == pytest.approx(-45.0) and angles.max() == pytest.approx(45.0)
    assert np.hypot(strip[1:-1, 0], strip[1:-1, 1]) == pytest.approx(math.hypot(*small.arena))  # unlimited range
    assert "/world/sensor/range" not in chunks
    turn = temporal(chunks, "/world/sensor/fov")
    q = np.array([r[0] for r in turn.column("Transform3D:quaternion").to_pylist()])
    heading = 2 * np.arctan2(q[:, 2], q[:, 3])
    v = np.array([truth.velocity[:2] for _, truth, _ in recorder.truths])
    moving = np.hypot(v[:, 0], v[:, 1]) > 0.1
    assert moving.any()
    assert heading[moving] == pytest.approx(np.arctan2(v[moving, 1], v[moving, 0]), abs=1e-6)


@pytest.mark.parametrize("condition", ["range-3", "noisy"])
def test_recording_under_a_condition_does_not_change_the_episode(condition, tmp_path):
    scenario = load_scenario("paper-dynamic")
    plain = run_episode(scenario, "fcdapf", seed=1, condition=condition)
    recorder = Recorder(scenario, "fcdapf", 1)
    recorded = run_episode(scenario, "fcdapf", seed=1, observer=recorder, condition=condition)
    recorder.finish(recorded, tmp_path / "x.rrd")
    assert _without_wall_clock(recorded.record) == _without_wall_clock(plain.record)
    for k, v in plain.telemetry.items():
        np.testing.assert_array_equal(recorded.telemetry[k], v)
    chunks = read(tmp_path / "x.rrd")
    if condition == "noisy":                                  # noisy positions: the observed ones are drawn
        assert {"/world/observed/obstacles", "/world/observed/quad"} <= set(chunks)
        assert "/world/sensor/range" not in chunks


def test_cli_run_under_a_condition_records_the_sensor(tmp_path):
    path = tmp_path / "x.rrd"
    assert main(["run", "paper-dynamic", "--planner", "fcdapf", "--condition", "range-3", "--rerun", str(path)]) == 0
    assert verify(path).returncode == 0
    chunks = read(path)
    assert {"/world/sensor", "/world/sensor/range", "/world/obstacles/intruder/seen"} <= set(chunks)

"""Rerun recordings of episodes: one `.rrd` file per episode, opened on a ready-made layout.

`Recorder` is an episode observer (`run_episode(..., observer=recorder)`). While the episode runs it
only buffers small Python values (per planner tick, and a copy of the cell map once per `map_period`
of sim time); `finish(episode, path)` then writes everything in columns (one chunk per entity, its arrow
arrays made from numpy at once; the chunks sent in three groups, which the stream's threads encode while
the next are made) from those buffers and the episode's 50 Hz telemetry, through a `RecordingStream` of
its own (application id "quadplan"; no global recording, no viewer). What every recording shares, the
default layout, the entities' styles and a world's static scene, is built once per process. Recording
reads, never writes, so a recorded episode is the same episode.

Entity paths, on the timelines `sim_time` (duration, s) and `step` (physics step index):

    world                      view coordinates (right-handed, z up)
    world/floor, world/arena   floor slab and arena boundary (static; a 3-D arena's box up to its height)
    world/ceiling              a 3-D world's solid ceiling, translucent (static)
    world/goal, world/start    goal disc of the tolerance radius (a goal with z: the ball it is reached in),
                               start marker (static)
    world/obstacles/NAME       true shape (cylinder, box, sphere as Ellipsoids3D), size and height; moving
                               ones follow their motion in 3-D (Transform3D)
    world/quad                 pose (Transform3D: translation + quaternion xyzw) with body axes
    world/quad/hull|arms|rotors|footprint   airframe in the body frame; rotors at the model's rotor sites
    world/trail                flown path (segments at 10 Hz, shown from t = 0 to the cursor)
    world/map                  the planner's cell map as a heat map (GridMap), if it has weight_map()
    world/heading              chosen heading (FCD planners) or velocity (vo, apf) as an arrow
    world/target               the planner's aim point, world/path its current path (grid planners): a 2-D
                               planner's at the flight altitude, a 3-D planner's (K, 3) path as it is
    world/collision            first contact point
    planner/neighbours         the eight neighbour values u1..u8 (bar chart over 0..315 deg)
    planner/neighbours_relative  the same minus the current cell's value (what the decision compares)
    planner/heading            chosen heading, deg
    signals/position/actual|setpoint, signals/velocity/actual|setpoint,
    signals/attitude/actual|setpoint (roll, pitch, yaw in deg), signals/thrust (rotors 1-4, N)
    events                     take-off, cruise, collision, stuck, goal, ... (TextLog)
    episode                    the episode record (TextDocument, static)

Under a condition that changes what the planner observes (an episode with a sensor, quadplan.flight.sensing;
the observer's `on_truth` is then shown each tick's truth), what the planner saw against the truth. None
of these exist under `oracle`, whose recordings are as they were:

    world/obstacles/NAME       its colour over time: the obstacle's own while it is in the planner's view
                               (the observation its tick was given, so after the latency), dimmed otherwise
                               (dimmed, too, before the first planner tick)
    world/obstacles/NAME/seen  an outline (wireframe) while it is in the planner's view
    world/sensor               follows the quad on the floor (Transform3D translation, 50 Hz)
    world/sensor/range         the sensing disc, radius `sensing.range` (Cylinders3D, with its edge as a
                               LineStrips3D ring), if the range is finite
    world/sensor/fov           the field-of-view wedge of `sensing.fov` (LineStrips3D), turned at each tick
                               to the direction of flight the sensor used (its Transform3D), if fov < 360
    world/observed/obstacles   the observed centres of the obstacles in the planner's view, one point on
                               top of each, where that view's positions differ from the truth (noise,
                               latency)
    world/observed/quad        where the planner's view puts the quad, where it differs (ego noise, latency)

Under perception (`sensing.source = depth | lidar`, SPEC §8: the planner's observation carries `points` and
`occupancy`), what the quad's own sensor made of the world, against the truth (none of it under `oracle`):

    world/perception/points    the scan's returns the planner was given (Points3D, world frame), each new scan
    world/perception/voxels    the map's occupied voxels (log-odds > 0) as boxes (Boxes3D), logged only when
                               the occupied set changed and at most every `voxel_every` planner ticks
    world/perception/tracks    the moving obstacles the planner observed (Cylinders3D wireframes of the
                               tracks' extents, a ball's as its bounding cylinder) against the true movers of
                               world/obstacles/NAME; their estimated velocity as arrows (.../velocity)
    world/quad/sensor          the sensor's frustum in the body frame, so it tilts with the quad: the depth
                               camera's four edge rays and far rectangle, or the LiDAR's two cones (its top
                               and bottom rings), out to the range (LineStrips3D, static)
    perception/track_error     per tick, the mean distance (m) from each track to the nearest true mover
                               (the truth of the tick: under latency the delay's error is in it too)
    world/obstacles/NAME       its colour over time as under a sensor above: bright while the newest scan
                               returned from it (the episode's `on_truth` visibility)

A 3-D world's layout adds a side view (from -y, level with the middle of the arena's height).
MuJoCo's w-x-y-z quaternions become rerun's x-y-z-w here and nowhere else.
"""

from __future__ import annotations

import functools
import json
import math
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import mujoco
import numpy as np

from quadplan.common.text import slug
from quadplan.flight.sensing import HOVER_SPEED as _HOVER_SPEED
from quadplan.outputs.viewer import (  # noqa: F401 - the viewer process, also as quadplan.outputs.record.*
    VULKAN_PACKAGE,
    ScreenshotError,
    rerun_executable,
    screenshot,
    verify,
    vulkan_drivers,
)
from quadplan.worlds.world import CEILING_THICKNESS

APPLICATION_ID = "quadplan"
NEIGHBOUR_ANGLES = [45.0 * k for k in range(8)]      # u1..u8: 0 deg = +x, counter-clockwise
_AXIS_RGB = [(230, 70, 60), (70, 190, 80), (70, 120, 230), (200, 160, 40)]
_LEVELS = {"collision": "ERROR", "diverged": "ERROR", "error": "ERROR", "stuck": "WARN", "timeout": "WARN"}


def _rr():
    import rerun as rr  # imported on use: a worker that never records never pays for it

    return rr


def scenario_label(scenario) -> str:
    """A short name for a scenario: its source ("paper-static", "crossing:17") or a file's stem."""
    src = scenario if isinstance(scenario, str) else (scenario.source or scenario.name)
    return Path(src).stem if src.endswith(".toml") else src


def record_path(out_dir, scenario, planner: str, seed: int, condition: str = "oracle") -> Path:
    """Where the recording of one episode goes: OUT_DIR/<the episode's file stem>.rrd, named by its whole
    key as its trajectory is (quadplan.sweeps.episodelog.episode_stem); `scenario` a reference or a Scenario."""
    from quadplan.sweeps.episodelog import episode_stem

    ref = scenario if isinstance(scenario, str) else (scenario.source or scenario.name)
    return Path(out_dir) / f"{episode_stem((ref, planner, int(seed), condition))}.rrd"


def record_episode(scenario, planner, path, seed: int = 0, config=None, planner_params=None, condition=None):
    """Fly one episode with a `Recorder` and write its recording to `path`; returns the Episode.
    `condition`: as `run_episode`'s (default `oracle`)."""
    from quadplan.flight.sim import run_episode
    from quadplan.planners import make_planner

    if isinstance(planner, str):
        planner = make_planner(planner, **(planner_params or {}))
    recorder = Recorder(scenario, planner.name, seed)
    extra = {} if condition is None else {"condition": condition}
    episode = run_episode(scenario, planner, seed=seed, config=config, observer=recorder, **extra)
    recorder.finish(episode, path)
    return episode


class Tick(NamedTuple):
    t: float
    position: np.ndarray            # the planner's view of the ego position
    setpoint_position: object       # the setpoint's position, or None
    setpoint_velocity: object       # the setpoint's velocity, or None
    debug: dict                     # the planner's debug values of the tick


class View(NamedTuple):             # under a sensor: what the planner saw at a tick
    t: float
    seen: tuple                     # indices (in the true observation) of the obstacles in view
    observed: list                  # their observed positions
    ego: np.ndarray                 # the ego position the planner was given
    heading: float                  # rad: the direction of flight (the fov's centre)


class Snapshot(NamedTuple):         # a planner's cell map at a time
    t: float
    values: np.ndarray


class Event(NamedTuple):
    t: float
    kind: str
    text: str


class Cloud(NamedTuple):            # under perception: a scan's returns as the planner was given them
    t: float
    points: np.ndarray              # (M, 3) float32, world frame


class Voxels(NamedTuple):           # under perception: the map's occupied voxels when they changed
    t: float
    centres: np.ndarray             # (K, 3) float32, world frame
    size: float                     # m, the voxel's edge


class Tracks(NamedTuple):           # under perception: the moving obstacles the planner observed at a tick
    t: float
    centres: np.ndarray             # (K, 3)
    velocities: np.ndarray          # (K, 3)
    radii: np.ndarray               # (K,)
    heights: np.ndarray             # (K,)
    error: float                    # m: mean distance to the nearest true mover (nan: no track or no mover)


@dataclass
class Buffers:
    """What a Recorder keeps of an episode, and all that the writer reads of it."""

    trail_period: float
    scene: dict | None = None                  # copied from the compiled world at on_start
    scene_key: object = None                   # the scene is a function of this (the scenario)
    ticks: list[Tick] = field(default_factory=list)
    maps: list[Snapshot] = field(default_factory=list)
    events: list[Event] = field(default_factory=list)
    views: list[View] = field(default_factory=list)
    differs: list[bool] = field(default_factory=lambda: [False, False])   # some observed obstacle, the ego, not true
    index: dict[str, int] | None = None        # obstacle name -> its index in the true observation
    perception: bool = False                   # the planner's observations carry points / occupancy
    clouds: list[Cloud] = field(default_factory=list)
    voxels: list[Voxels] = field(default_factory=list)
    tracks: list[Tracks] = field(default_factory=list)


class Recorder:
    """Episode observer that writes a rerun recording in `finish`. One instance per episode.

    Buffering costs little, so a sweep that keeps only some recordings (failures) attaches a
    recorder to every episode and calls `finish` for the ones it keeps, in the worker process that
    flew the episode (each `finish` opens its own `RecordingStream`, nothing is global).

    map_period: sim seconds between cell-map snapshots (planners with `weight_map()` only).
    trail_period: sim seconds between trail points.
    voxel_every: planner ticks at least between two looks at a perception map's occupied voxels.
    """

    def __init__(self, scenario, planner_name: str, seed: int = 0, *, map_period: float = 1.0,
                 trail_period: float = 0.1, voxel_every: int = 10):
        self.scenario = scenario
        self.planner_name = planner_name
        self.seed = int(seed)
        self.map_period = float(map_period)
        self.trail_period = float(trail_period)
        self.buffers = Buffers(trail_period=self.trail_period)
        self._planner = None
        self._next_map = -math.inf
        self._map_key: bytes | None = None
        self._obs = None                           # this tick's planner view, until on_truth takes it
        self.voxel_every = max(1, int(voxel_every))
        self._voxel_wait = 0                       # ticks until the occupied voxels are looked at again
        self._voxel_key: bytes | None = None
        self._points = None                        # the last scan's points seen (an array handed out per scan)

    # -- the observer protocol ---------------------------------------------------------------------

    def on_start(self, world, planner) -> None:
        """Copy what the scene needs from the compiled world (nothing is kept of it)."""
        self.buffers.scene = _scene_of(world)
        self.buffers.scene_key = world.scenario    # the scene is a function of it (and of the one airframe)
        self._planner = planner if callable(getattr(planner, "weight_map", None)) else None

    def on_tick(self, t, obs, setpoint, debug) -> None:
        self._obs = obs
        self.buffers.ticks.append(Tick(t, obs.position, setpoint.position, setpoint.velocity, debug))
        if obs.points is not None or obs.occupancy is not None:
            self._perceived(float(t), obs)
        # A planner's map is a function of the obstacles it observes, and only moving ones change:
        # while none has moved since the last snapshot, the map is not recomputed.
        if self._planner is not None and t >= self._next_map:
            self._next_map = t + self.map_period
            if self._movers_moved(obs):
                wmap = self._planner.weight_map()
                if wmap is not None:
                    wmap = np.asarray(wmap, dtype=np.float32)
                    maps = self.buffers.maps
                    if not maps or not np.array_equal(maps[-1].values, wmap):
                        maps.append(Snapshot(t, wmap.copy()))

    def on_truth(self, t, truth, visible) -> None:
        """Under a sensor only (never under `oracle`), right after the tick's `on_tick`: the true observation.
        What the recording highlights is the planner's view of the tick (`on_tick`'s observation: the
        capture of `latency` ticks ago), not `visible` (this tick's capture, before the latency); a call
        with no `on_tick` before it (a reset capture, never delayed) shows `visible` itself."""
        obs, self._obs = self._obs, None
        truths = truth.obstacles
        b = self.buffers
        index = b.index
        if index is None:
            index = b.index = {o.name: i for i, o in enumerate(truths)}
        if obs is None or b.perception:
            # Perception's obstacles are boxes and tracks, not the truth's: in view is what the newest scan
            # returned from (`visible`), at the truth's own positions.
            seen = tuple(o for o, v in zip(truths, visible, strict=True) if v)
            ego = truth.position if obs is None else obs.position
            if obs is not None and b.tracks and b.tracks[-1].t == float(t):
                b.tracks[-1] = b.tracks[-1]._replace(error=_track_error(b.tracks[-1].centres, truth))
        else:
            seen, ego = obs.obstacles, obs.position
        ids = tuple(index[o.name] for o in seen)
        # Compared until a difference shows. Without noise or latency the view holds the truth's own
        # obstacle states and ego position: nothing to compare.
        differs = b.differs
        if not differs[0]:
            differs[0] = any(o is not truths[i] and not np.array_equal(o.position, truths[i].position)
                             for o, i in zip(seen, ids, strict=True))
        if not differs[1]:
            differs[1] = ego is not truth.position and not np.array_equal(ego, truth.position)
        v = truth.velocity
        heading = math.atan2(v[1], v[0]) if v[0] * v[0] + v[1] * v[1] >= _HOVER_SPEED ** 2 else truth.yaw
        b.views.append(View(float(t), ids, [o.position for o in seen], ego, heading))

    def on_event(self, t, kind, text) -> None:
        self.buffers.events.append(Event(float(t), kind, text))

    def _perceived(self, t: float, obs) -> None:
        """Buffer what perception gave the planner: a new scan's points, the occupied voxels (when they
        changed, at most every `voxel_every` ticks) and the tracks."""
        b = self.buffers
        b.perception = True
        if obs.points is not None and obs.points is not self._points:
            self._points = obs.points
            b.clouds.append(Cloud(t, np.array(obs.points, dtype=np.float32).reshape(-1, 3)))
        occ = obs.occupancy
        self._voxel_wait -= 1
        if occ is not None and self._voxel_wait <= 0:
            self._voxel_wait = self.voxel_every
            occupied = np.argwhere(np.asarray(occ.array) > _OCCUPIED)
            origin, size = np.asarray(occ.origin, dtype=float), float(occ.resolution)
            key = occupied.tobytes() + origin.tobytes() + np.float64(size).tobytes()
            if key != self._voxel_key:
                self._voxel_key = key
                b.voxels.append(Voxels(t, (origin + (occupied + 0.5) * size).astype(np.float32), size))
        movers = obs.moving_obstacles
        b.tracks.append(Tracks(
            t, np.array([(o.position[0], o.position[1], o.z) for o in movers], dtype=float).reshape(-1, 3),
            np.array([(o.velocity[0], o.velocity[1], o.vz) for o in movers], dtype=float).reshape(-1, 3),
            np.array([o.bounding_radius for o in movers], dtype=float),
            np.array([o.height for o in movers], dtype=float), math.nan))

    def _movers_moved(self, obs) -> bool:
        key = b"".join(o.position.tobytes() for o in obs.moving_obstacles)
        moved = key != self._map_key
        self._map_key = key
        return moved

    # -- writing -----------------------------------------------------------------------------------

    def finish(self, episode, path) -> Path:
        """Write the recording of `episode` (whose run this recorder observed) to `path` (.rrd)."""
        if self.buffers.scene is None:
            raise RuntimeError("Recorder.finish before on_start: pass the recorder as run_episode's observer")
        rr = _rr()
        path = Path(path)
        rec = rr.RecordingStream(APPLICATION_ID, recording_id=uuid.uuid4())
        _save_with_layout(rec, path, self._layout_key())
        name = f"{scenario_label(self.scenario)} / {self.planner_name} / seed {self.seed}"
        condition = (episode.record.get("condition") or "oracle") if episode is not None else "oracle"
        rec.send_recording_name(name if condition == "oracle" else f"{name} / {condition}")
        try:
            _Writer(rr, rec, self.buffers, episode).write()
        finally:
            # `disconnect` flushes what was sent before it closes the file (writing its footer): a `flush`
            # of our own before it only waited for the same work, apart.
            rec.disconnect()
        return path

    def _layout_key(self) -> tuple:
        b = self.buffers
        height = (b.scene["arena_height"] or 0.0) if b.scene.get("dims") == 3 else None
        return (tuple(b.scene["arena"]), bool(b.maps), any("neighbours" in tk.debug for tk in b.ticks), height,
                b.perception)


def layout(arena, has_map: bool, has_fuzzy: bool, height: float | None = None, perception: bool = False):
    """The default blueprint: 3-D scene and top-down map, decision (FCD planners), signals, events; a 3-D
    world (`height`: its arena's, or 0 for an open top) gets a side view as well, and an episode under
    perception the tracks' error against the true movers."""
    import rerun.blueprint as rrb

    sx, sy = arena
    size = max(sx, sy)
    centre = (sx / 2, sy / 2, 0.0)
    scene = rrb.Spatial3DView(
        origin="/world", name="scene",
        eye_controls=rrb.EyeControls3D(position=(sx / 2 - 0.35 * size, -0.45 * size, 0.75 * size),
                                       look_target=centre, eye_up=(0, 0, 1)),
        overrides={"/world/trail": rrb.VisibleTimeRanges([_all_until_cursor(rrb)])})
    top = rrb.Spatial3DView(
        origin="/world", name="cell map" if has_map else "top view",
        contents=["+ /world/**", "- /world/quad/footprint"] + (["- /world/ceiling"] if height is not None else []),
        eye_controls=rrb.EyeControls3D(position=(sx / 2, sy / 2, 1.25 * size), look_target=centre,
                                       eye_up=(0, 1, 0)),
        overrides={"/world/trail": rrb.VisibleTimeRanges([_all_until_cursor(rrb)])})
    side = []
    if height is not None:        # from -y, level with the middle of the flight space
        hz = (height or 3.0) / 2
        side = [rrb.Spatial3DView(
            origin="/world", name="side view", contents=["+ /world/**", "- /world/quad/footprint", "- /world/ceiling"],
            eye_controls=rrb.EyeControls3D(position=(sx / 2, -0.8 * size, hz), look_target=(sx / 2, sy / 2, hz),
                                           eye_up=(0, 0, 1)),
            overrides={"/world/trail": rrb.VisibleTimeRanges([_all_until_cursor(rrb)])})]
    decision = ([rrb.Tabs(rrb.BarChartView(origin="/planner/neighbours_relative",
                                           name="u1..u8 minus the cell's value (0..315 deg)"),
                          rrb.BarChartView(origin="/planner/neighbours", name="u1..u8 (0..315 deg)")),
                 rrb.TimeSeriesView(origin="/planner/heading", name="chosen heading (deg)")]
                if has_fuzzy else [])
    signals = [rrb.TimeSeriesView(origin="/signals/position", name="position (m): actual, setpoint"),
               rrb.TimeSeriesView(origin="/signals/velocity", name="velocity (m/s): actual, setpoint"),
               rrb.TimeSeriesView(origin="/signals/attitude", name="roll, pitch, yaw (deg): actual, setpoint"),
               rrb.TimeSeriesView(origin="/signals/thrust", name="rotor thrust (N)")]
    if perception:
        signals.append(rrb.TimeSeriesView(origin="/perception", name="tracks: distance to the nearest true mover (m)"))
    left = rrb.Vertical(scene, rrb.TextLogView(origin="/events", name="events"), row_shares=[4, 1])
    middle = rrb.Vertical(top, *side, *decision, row_shares=[3] * (1 + len(side)) + [1] * len(decision))
    right = rrb.Vertical(*signals)
    return rrb.Blueprint(rrb.Horizontal(left, middle, right, column_shares=[4, 3, 3]),
                         rrb.TimePanel(timeline="sim_time"), collapse_panels=True)


@functools.lru_cache(maxsize=16)
def _layout_chunks(arena, has_map: bool, has_fuzzy: bool, height: float | None = None, perception: bool = False):
    """`layout(...)` as blueprint chunks, rendered once per process and layout.

    Logging a blueprint entity by entity costs about 5 ms of rerun's Python API per file, as much as
    the rest of an episode's scene; re-sending the same chunks costs a few tenths of that."""
    import tempfile

    from rerun.blueprint.api import create_in_memory_blueprint
    from rerun.chunk import ChunkStore, RrdReader

    memory = create_in_memory_blueprint(application_id=APPLICATION_ID,
                                        blueprint=layout(arena, has_map, has_fuzzy, height, perception))
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "layout.rbl"
        path.write_bytes(memory.storage.concat_as_bytes())
        reader = RrdReader(path)
        return ChunkStore.from_chunks(list(reader.stream(store=reader.blueprints()[0]).to_chunks()))


def _blueprint_stream():
    from rerun import RecordingStream, bindings

    # What rerun's own `save(default_blueprint=...)` creates for a blueprint: a stream of that kind.
    return RecordingStream._from_native(bindings.new_blueprint(application_id=APPLICATION_ID, make_default=False,
                                                               make_thread_default=False, default_enabled=True))


def _save_with_layout(rec, path: Path, key: tuple) -> None:
    """`rec.save(path, default_blueprint=layout(*key))`, with the blueprint sent from its cached chunks."""
    from rerun import bindings

    stream = _blueprint_stream()
    memory = stream.memory_recording()
    stream.send_chunks(_layout_chunks(*key))
    bindings.save(path=str(path), default_blueprint=memory.storage, recording=rec.to_native(), write_footer=True)


def _all_until_cursor(rrb):
    return rrb.VisibleTimeRange("sim_time", start=rrb.TimeRangeBoundary.infinite(),
                                end=rrb.TimeRangeBoundary.cursor_relative(seconds=0.0))


def _scene_of(world) -> dict:
    """Static scene facts read from the compiled model (and the t = 0 state)."""
    m, d, s = world.model, world.data, world.scenario
    body = world.quad_body
    rotors = []
    for a in world.actuators:
        site = int(m.actuator_trnid[a, 0])
        rotors.append((m.site_pos[site].copy(), float(np.sign(m.actuator_gear[a, 5]))))
    prop_r = _geom_size(m, "quadrotor/prop1", (0.1,))[0]
    hull = _geom_size(m, "quadrotor/hull", (0.05, 0.05, 0.03))
    obstacles = []
    for h in world.obstacles:
        g = h.geom_id
        size = m.geom_size[g].copy()
        xquat = np.empty(4)
        mujoco.mju_mat2Quat(xquat, d.geom_xmat[g])
        obstacles.append({"name": h.spec.name, "shape": _SHAPES.get(int(m.geom_type[g]), "box"), "size": size,
                          "pos": d.geom_xpos[g].copy(), "quat": xquat, "moving": h.mocap_id >= 0,
                          "rgba": m.geom_rgba[g].copy()})
    a = world.qpos_adr
    return {"arena": tuple(s.arena), "goal": tuple(s.goal), "goal_tolerance": s.goal_tolerance,
            "start": tuple(s.start), "altitude": s.altitude, "dt": float(m.opt.timestep),
            "dims": s.dims, "arena_height": s.arena_height, "ceiling": s.ceiling, "goal_z": s.goal_z,
            "start_altitude": s.start_altitude,
            "quad_radius": world.quad_radius, "rotors": rotors, "prop_radius": float(prop_r),
            "hull": np.asarray(hull, dtype=float), "obstacles": obstacles,
            "pose0": (float(d.time), d.qpos[a:a + 3].copy(), d.qpos[a + 3:a + 7].copy()),
            "body_com": m.body_ipos[body].copy()}


_SHAPES = {int(mujoco.mjtGeom.mjGEOM_CYLINDER): "cylinder", int(mujoco.mjtGeom.mjGEOM_SPHERE): "sphere"}


def _geom_size(m, name: str, default):
    try:
        return m.geom(name).size.copy()
    except KeyError:
        return np.asarray(default, dtype=float)


def xyzw(wxyz) -> np.ndarray:
    """MuJoCo w-x-y-z quaternions (..., 4) as rerun's x-y-z-w."""
    q = np.asarray(wxyz, dtype=float)
    return q[..., [1, 2, 3, 0]]


def euler_deg(wxyz) -> np.ndarray:
    """Roll, pitch, yaw (ZYX, deg) of w-x-y-z quaternions, shape (N, 3)."""
    q = np.asarray(wxyz, dtype=float).reshape(-1, 4)
    w, x, y, z = q.T
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.degrees(np.stack([roll, pitch, yaw], axis=1))


def _half_height(ob: dict) -> float:
    """An obstacle's vertical half-extent from its geom size (cylinder: r, h; box: x, y, z; sphere: r)."""
    return float(ob["size"][{"cylinder": 1, "box": 2, "sphere": 0}[ob["shape"]]])


def _at(p, z: float) -> tuple[float, float, float]:
    """A 2- or 3-component position as a point in space: a 2-D one at the altitude `z`."""
    return (float(p[0]), float(p[1]), float(p[2]) if len(p) > 2 else z)


def _rgba(c, alpha: int = 255) -> list[int]:
    return [int(c[0]), int(c[1]), int(c[2]), alpha]


def _lighter(c) -> tuple[int, int, int]:
    return tuple(int(v + 0.55 * (255 - v)) for v in c)


class _Writer:
    """Everything that `Recorder.finish` sends, entity by entity."""

    def __init__(self, rr, rec, buffers: Buffers, episode):
        self.rr, self.rec, self.r, self.ep = rr, rec, buffers, episode
        self.sc = buffers.scene
        self.dt = self.sc["dt"]
        self.chunks: list = []
        self._indexes: dict[bytes, list] = {}

    def index(self, t) -> list:
        """The time columns of the sim times `t` (s), as `rr.TimeColumn(...)` makes them, built once per
        distinct `t` (the telemetry's times index seven entities)."""
        import pyarrow as pa

        t = np.asarray(t, dtype=float)
        key = t.tobytes()
        index = self._indexes.get(key)
        if index is None:
            index = self._indexes[key] = [
                _Times("sim_time", pa.array((t * 1e9).astype("timedelta64[ns]"), pa.duration("ns"))),
                _Times("step", pa.array(np.rint(t / self.dt).astype(np.int64), pa.int64()))]
        return index

    def columns(self, path: str, t, cols) -> None:
        # Chunks made here and sent a group at a time (`send`): one `send_columns` per entity costs twice as much.
        if len(t):
            self.chunks.append(self.rr.chunk.Chunk.from_columns(path, self.index(t), cols))

    def static(self, path: str, *archetypes) -> None:
        # Static chunks sent with the others (one per archetype, as `rec.log` of each would make its own
        # row), which costs a fraction of `rec.log`.
        self.chunks += [_static_chunk(path, a) for a in archetypes]

    def style(self, key) -> None:
        self.chunks.append(_style_chunks()[key])

    def write(self) -> None:
        sensed = bool(self.r.views)
        key = (self.r.scene_key, "sensed") if sensed else self.r.scene_key
        self.chunks += _scene_chunks(key, functools.partial(self.scene_statics, sensed))
        self.scene()
        # The signals, most of the bytes, first: the stream's threads encode them while the rest is made.
        self.signals()
        self.send()
        if sensed:
            self.sensing()
        if self.r.perception:
            self.perception()
        self.quad()
        self.send()
        self.planner()
        self.events()
        self.send()

    def send(self) -> None:
        """Send the chunks made so far: the stream's threads encode and write them while the next are made."""
        if self.chunks:
            self.rec.send_chunks(self.chunks)
            self.chunks = []

    # -- the 3-D scene -----------------------------------------------------------------------------

    def scene_statics(self, sensed: bool = False) -> list:
        """The world and the airframe as static chunks: the same for every episode in one world.

        `sensed` (an episode with a sensor): the obstacles' colours are left out (they change over time,
        `sensing()`; a static colour would hide them) and each gets its outline's static part."""
        rr, sc = self.rr, self.sc
        sx, sy = sc["arena"]
        corners = np.array([[0, 0, 0], [sx, 0, 0], [sx, sy, 0], [0, sy, 0], [0, 0, 0]], dtype=float)
        top = sc.get("arena_height")
        # A 3-D arena's boundary is its box: the floor's outline, the top's and the four vertical edges.
        edges = [corners] if top is None else [corners, corners + [0, 0, top]] + [[c, c + [0, 0, top]]
                                                                                 for c in corners[:4]]
        gx, gy = sc["goal"]
        gz = sc.get("goal_z")
        goal = (rr.Cylinders3D(centers=[[gx, gy, 0.01]], radii=[sc["goal_tolerance"]], lengths=[0.02],
                               colors=[[30, 220, 60, 140]], labels=["goal"], fill_mode="solid") if gz is None else
                rr.Ellipsoids3D(centers=[[gx, gy, gz]], half_sizes=[[sc["goal_tolerance"]] * 3],
                                colors=[[30, 220, 60, 110]], labels=["goal"], fill_mode="solid"))
        chunks = [
            _static_chunk("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP),
            _static_chunk("world/floor", rr.Boxes3D(centers=[[sx / 2, sy / 2, -0.01]],
                                                    half_sizes=[[sx / 2, sy / 2, 0.01]], colors=[[45, 55, 65, 255]],
                                                    fill_mode="solid")),
            _static_chunk("world/arena", rr.LineStrips3D(edges, colors=[[220, 220, 220, 255]], radii=[0.02])),
            _static_chunk("world/goal", goal),
            _static_chunk("world/start", rr.Points3D([[sc["start"][0], sc["start"][1], 0.01]], radii=[0.06],
                                                     colors=[[240, 240, 240, 255]], labels=["start"]))]
        if sc.get("ceiling"):          # a solid top: translucent, so the scene stays visible through it
            chunks.append(_static_chunk("world/ceiling", rr.Boxes3D(
                centers=[[sx / 2, sy / 2, top + CEILING_THICKNESS / 2]],
                half_sizes=[[sx / 2, sy / 2, CEILING_THICKNESS / 2]], colors=[_CEILING_RGBA], fill_mode="solid",
                labels=["ceiling"], show_labels=False)))
        for ob in sc["obstacles"]:
            colour = [_rgba(np.asarray(ob["rgba"][:3]) * 255, 230)]
            local = np.zeros(3) if ob["moving"] else ob["pos"]          # a moving one is placed by its transform
            q = [xyzw(ob["quat"])]
            if sensed:
                colour = None
            if ob["shape"] == "cylinder":
                shape = rr.Cylinders3D.from_fields(centers=[local], radii=[ob["size"][0]],
                                                   lengths=[2 * ob["size"][1]], quaternions=q, colors=colour,
                                                   labels=[ob["name"]], fill_mode="solid")
                outline = rr.Cylinders3D.from_fields(centers=[local], quaternions=q, colors=[_SEEN_RGBA],
                                                     line_radii=[0.012], fill_mode="majorwireframe")
            elif ob["shape"] == "sphere":
                shape = rr.Ellipsoids3D.from_fields(centers=[local], half_sizes=[[ob["size"][0]] * 3], colors=colour,
                                                    labels=[ob["name"]], fill_mode="solid")
                outline = rr.Ellipsoids3D.from_fields(centers=[local], colors=[_SEEN_RGBA], line_radii=[0.012],
                                                      fill_mode="majorwireframe")
            else:
                shape = rr.Boxes3D.from_fields(centers=[local], half_sizes=[ob["size"]], quaternions=q, colors=colour,
                                               labels=[ob["name"]], fill_mode="solid")
                outline = rr.Boxes3D.from_fields(centers=[local], quaternions=q, colors=[_SEEN_RGBA], radii=[0.012],
                                                 fill_mode="majorwireframe")
            path = f"world/obstacles/{slug(ob['name'])}"
            chunks.append(_static_chunk(path, shape))
            if sensed:
                chunks.append(_static_chunk(f"{path}/seen", outline))
        rotors = sc["rotors"]
        centres = [p for p, _ in rotors]
        colours = [[220, 60, 40, 200] if spin < 0 else [40, 90, 220, 200] for _, spin in rotors]
        return chunks + [
            _static_chunk("world/quad", rr.TransformAxes3D(0.35)),
            _static_chunk("world/quad/rotors", rr.Cylinders3D(
                centers=centres, radii=[sc["prop_radius"]] * len(rotors), lengths=[0.006] * len(rotors),
                colors=colours, fill_mode="solid")),
            _static_chunk("world/quad/arms", rr.LineStrips3D([[np.zeros(3), c] for c in centres], radii=[0.008],
                                                             colors=[[90, 90, 95, 255]])),
            _static_chunk("world/quad/hull", rr.Boxes3D(half_sizes=[sc["hull"]], colors=[[40, 40, 45, 255]],
                                                        fill_mode="solid")),
            _static_chunk("world/quad/footprint", rr.Cylinders3D(radii=[sc["quad_radius"]], lengths=[0.08],
                                                                 colors=[[255, 255, 255, 60]],
                                                                 fill_mode="majorwireframe"))]

    def scene(self) -> None:
        rr, sc = self.rr, self.sc
        tele = self.ep.telemetry
        moving_k = 0
        for ob in sc["obstacles"]:
            path = f"world/obstacles/{slug(ob['name'])}"
            if ob["moving"]:
                xyz = tele["movers"][:, moving_k, :] if len(tele["t"]) else np.zeros((0, 3))
                t = np.concatenate([[0.0], tele["t"]])
                pos = np.concatenate([ob["pos"][None, :3], xyz])
                self.columns(path, t, [_column("Transform3D:translation", _vectors(pos, 3))])
                moving_k += 1
        fc = self.ep.record.get("first_collision")
        if fc:
            z = float(np.interp(fc["time"], tele["t"], tele["pos"][:, 2])) if len(tele["t"]) else sc["altitude"]
            self.columns("world/collision", [fc["time"]], rr.Points3D.columns(
                positions=[[fc["position"][0], fc["position"][1], z]], radii=[0.12], colors=[[255, 40, 40, 255]],
                labels=[f"contact: {fc['obstacle']}"]))

    def sensing(self) -> None:
        """What the planner saw against the truth (an episode with a sensor; module docstring)."""
        rr, sc, views, tele = self.rr, self.sc, self.r.views, self.ep.telemetry
        conditions = self.ep.record.get("conditions") or {}
        rng = conditions.get("sensing.range")
        rng = math.inf if rng is None else float(rng)
        fov = float(conditions.get("sensing.fov", 360.0))
        index = self.r.index
        t = np.array([v.t for v in views])
        # Each obstacle's state where it changes (rerun shows the latest), dimmed from t = 0 until the first tick.
        seen = np.zeros((len(views), len(index)), dtype=bool)
        counts = [len(v.seen) for v in views]
        seen[np.repeat(np.arange(len(views)), counts), [i for v in views for i in v.seen]] = True
        if t[0] > 0.0:
            t = np.concatenate([[0.0], t])
            seen = np.concatenate([np.zeros((1, seen.shape[1]), dtype=bool), seen])
        for ob in sc["obstacles"]:
            state = seen[:, index[ob["name"]]]
            change = np.flatnonzero(np.concatenate([[True], state[1:] != state[:-1]]))
            on = state[change]
            path = f"world/obstacles/{slug(ob['name'])}"
            own = np.asarray(ob["rgba"][:3]) * 255
            colours = np.where(on[:, None], _rgba(own, 230), _rgba(0.3 * own + 0.7 * np.array(_DIM_RGB), 80))
            kind = _ARCHETYPE[ob["shape"]]
            self.columns(path, t[change], [_column(f"{kind}:colors", _batch(f"{kind}:colors",
                                                                             colours.astype(np.uint8)))])
            n_on = int(on.sum())
            rows = np.concatenate([[0], np.cumsum(on, dtype=np.int32)]).astype(np.int32)
            if ob["shape"] == "cylinder":
                r, half = ob["size"][0], ob["size"][1]
                outline = [_column("Cylinders3D:radii", _batch("Cylinders3D:radii", [r + _OUTLINE_GAP] * n_on), rows),
                           _column("Cylinders3D:lengths", _batch("Cylinders3D:lengths",
                                                                 [2 * half + _OUTLINE_GAP] * n_on), rows)]
            elif ob["shape"] == "sphere":
                r = ob["size"][0] + _OUTLINE_GAP
                outline = [_column("Ellipsoids3D:half_sizes", _batch("Ellipsoids3D:half_sizes", [[r, r, r]] * n_on),
                                   rows)]
            else:
                outline = [_column("Boxes3D:half_sizes", _batch("Boxes3D:half_sizes",
                                                                [ob["size"] + _OUTLINE_GAP] * n_on), rows)]
            self.columns(f"{path}/seen", t[change], outline)
        # The sensor's frame follows the quad on the floor; the disc and the wedge are drawn in it.
        t0, p0, _ = sc["pose0"]
        tq = np.concatenate([[t0], tele["t"]])
        xy = np.concatenate([p0[None, :2], tele["pos"].reshape(-1, 3)[:, :2]])
        self.columns("world/sensor", tq, [_column("Transform3D:translation",
                                                  _vectors(np.column_stack([xy, np.zeros(len(tq))]), 3))])
        if math.isfinite(rng):
            a = np.linspace(0.0, 2 * math.pi, 97)
            ring = np.column_stack([rng * np.cos(a), rng * np.sin(a), np.full(len(a), 0.012)])
            self.static("world/sensor/range", rr.Cylinders3D(centers=[[0.0, 0.0, 0.008]], radii=[rng], lengths=[0.004],
                                                             colors=[_RANGE_FILL_RGBA], fill_mode="solid",
                                                             labels=[f"range {rng:g} m"], show_labels=False),
                        rr.LineStrips3D([ring], colors=[_RANGE_EDGE_RGBA], radii=[0.015]))
        if fov < 360.0:
            reach = rng if math.isfinite(rng) else math.hypot(*sc["arena"])
            half = math.radians(fov) / 2
            a = np.linspace(-half, half, max(8, round(fov / 5)))
            arc = np.column_stack([reach * np.cos(a), reach * np.sin(a), np.full(len(a), 0.014)])
            wedge = np.concatenate([[[0.0, 0.0, 0.014]], arc, [[0.0, 0.0, 0.014]]])
            self.static("world/sensor/fov", rr.LineStrips3D([wedge], colors=[_FOV_RGBA], radii=[0.015],
                                                            labels=[f"fov {fov:g} deg"], show_labels=False))
            h = np.array([v.heading for v in views]) / 2
            quat = np.column_stack([np.zeros((len(h), 2)), np.sin(h), np.cos(h)])
            self.columns("world/sensor/fov", [v.t for v in views],
                         [_column("Transform3D:quaternion", _vectors(quat, 4))])
        # Where the view's positions are not the truth's: what the planner was given, beside the bodies.
        if self.r.differs[0]:
            top = {index[ob["name"]]: float(ob["pos"][2] + _half_height(ob)) + 0.05 for ob in sc["obstacles"]}
            points = [(float(p[0]), float(p[1]), top[i])
                      for v in views for i, p in zip(v.seen, v.observed, strict=True)]
            self.static("world/observed/obstacles", rr.Points3D.from_fields(colors=[_OBSERVED_RGBA], radii=[0.06]))
            rows = np.concatenate([[0], np.cumsum(counts, dtype=np.int32)]).astype(np.int32)
            self.columns("world/observed/obstacles", [v.t for v in views], [_column(
                "Points3D:positions", _vectors(np.asarray(points, dtype=float).reshape(-1, 3), 3), rows)])
        if self.r.differs[1]:
            self.static("world/observed/quad", rr.Points3D.from_fields(colors=[_OBSERVED_QUAD_RGBA], radii=[0.05]))
            self.columns("world/observed/quad", [v.t for v in views], [_column(
                "Points3D:positions", _vectors(np.array([v.ego for v in views], dtype=float), 3))])

    def perception(self) -> None:
        """What the quad's own sensor made of the world (module docstring), in columns like the rest."""
        rr, b = self.rr, self.r
        if b.clouds:
            self.style("world/perception/points")
            self.columns("world/perception/points", [c.t for c in b.clouds], [_column(
                "Points3D:positions", _vectors(np.concatenate([c.points for c in b.clouds]), 3),
                _offsets([len(c.points) for c in b.clouds]))])
        if b.voxels:
            half = b.voxels[0].size / 2
            self.static("world/perception/voxels", rr.Boxes3D.from_fields(
                half_sizes=[[half, half, half]], colors=[_VOXEL_RGBA], fill_mode="solid"))
            self.columns("world/perception/voxels", [v.t for v in b.voxels], [_column(
                "Boxes3D:centers", _vectors(np.concatenate([v.centres for v in b.voxels]), 3),
                _offsets([len(v.centres) for v in b.voxels]))])
        if b.tracks and any(len(k.centres) for k in b.tracks):
            t, rows = [k.t for k in b.tracks], _offsets([len(k.centres) for k in b.tracks])
            self.style("world/perception/tracks")
            self.columns("world/perception/tracks", t, [
                _column("Cylinders3D:centers", _vectors(np.concatenate([k.centres for k in b.tracks]), 3), rows),
                _column("Cylinders3D:radii", _batch("Cylinders3D:radii", np.concatenate([k.radii for k in b.tracks])),
                        rows),
                _column("Cylinders3D:lengths", _batch("Cylinders3D:lengths",
                                                      np.concatenate([k.heights for k in b.tracks])), rows)])
            self.style("world/perception/tracks/velocity")
            self.columns("world/perception/tracks/velocity", t, [
                _column("Arrows3D:origins", _vectors(np.concatenate([k.centres for k in b.tracks]), 3), rows),
                _column("Arrows3D:vectors", _vectors(np.concatenate([k.velocities for k in b.tracks]), 3), rows)])
        errors = [(k.t, k.error) for k in b.tracks if math.isfinite(k.error)]
        if errors:
            self.style("perception/track_error")
            self.columns("perception/track_error", [t for t, _ in errors],
                         [_column("Scalars:scalars", _floats([e for _, e in errors]))])
        strips = _frustum((self.ep.record.get("conditions") or {}) if self.ep is not None else {})
        if strips:
            self.static("world/quad/sensor", rr.LineStrips3D(strips, colors=[_FOV_RGBA], radii=[0.01]))

    def quad(self) -> None:
        sc, tele = self.sc, self.ep.telemetry
        t0, p0, q0 = sc["pose0"]
        t = np.concatenate([[t0], tele["t"]])
        pos = np.concatenate([p0[None], tele["pos"].reshape(-1, 3)])
        quat = np.concatenate([q0[None], tele["quat"].reshape(-1, 4)])
        self.columns("world/quad", t, [_column("Transform3D:translation", _vectors(pos, 3)),
                                       _column("Transform3D:quaternion", _vectors(xyzw(quat), 4))])
        # The trail: one segment per trail_period; the blueprint shows all segments up to the cursor.
        spacing = float(np.median(np.diff(t))) if len(t) > 2 else self.r.trail_period
        every = max(1, round(self.r.trail_period / max(spacing, 1e-9)))
        idx = np.arange(0, len(t), every)
        if idx[-1] != len(t) - 1:
            idx = np.append(idx, len(t) - 1)
        if len(idx) > 1:
            strips = np.stack([pos[idx[:-1]], pos[idx[1:]]], axis=1)
            self.columns("world/trail", t[idx[1:]], [_column("LineStrips3D:strips", _strips(strips))])
            self.style("world/trail")

    # -- the planner -------------------------------------------------------------------------------

    def planner(self) -> None:
        """The planner's debug values, read key by key over all ticks (list comprehensions, not a loop that
        appends to ten lists)."""
        rr, sc, ticks = self.rr, self.sc, self.r.ticks
        if not ticks:
            return
        C = rr.components
        z = sc["altitude"]
        dbgs = [tk.debug for tk in ticks]
        # The arrow: the chosen heading, else a velocity or force command.
        hk = [k for k, d in enumerate(dbgs) if "heading" in d]
        heading = [float(dbgs[k]["heading"]) for k in hk]
        vk = [k for k, d in enumerate(dbgs) if "heading" not in d and ("velocity" in d or "force" in d)]
        if hk or vk:
            head = np.column_stack([[math.cos(h) for h in heading], [math.sin(h) for h in heading],
                                    [0.0] * len(heading)]).reshape(-1, 3)
            given = [d["velocity"] if "velocity" in d else d.get("force") for d in (dbgs[k] for k in vk)]
            try:        # the commands' x, y (and z: a 3-D command climbs), as float(v[i]) of each
                command = np.asarray(given, dtype=float).reshape(len(vk), -1)[:, :3] if vk else np.zeros((0, 3))
                if command.shape[1] < 2:
                    raise ValueError
            except (ValueError, TypeError):                     # ragged: one by one
                command = np.asarray([(float(v[0]), float(v[1]), float(v[2]) if len(v) > 2 else 0.0)
                                      for v in given]).reshape(-1, 3)
            command = np.pad(command, ((0, 0), (0, 3 - command.shape[1])))
            rows, xyz = hk + vk, np.concatenate([head, command])
            if hk and vk:
                order = np.argsort(rows, kind="stable")
                rows, xyz = [rows[i] for i in order], xyz[order]
            arrows = [_column("Arrows3D:origins", _vectors([ticks[k].position for k in rows], 3)),
                      _column("Arrows3D:vectors", _vectors(xyz, 3))]
            # Colour and radius are the same for a whole episode (one planner): logged once, statically.
            if not vk or not hk:
                self.style(("world/heading", _HEADING_RGBA if hk else _VELOCITY_RGBA))
            else:
                heads = set(hk)
                arrows += [_column("Arrows3D:colors", C.ColorBatch([_HEADING_RGBA if k in heads else _VELOCITY_RGBA
                                                                    for k in rows])),
                           _column("Arrows3D:radii", C.RadiusBatch([0.035] * len(rows)))]
            self.columns("world/heading", [ticks[k][0] for k in rows], arrows)
        nk = [k for k, d in enumerate(dbgs) if "neighbours" in d]
        if nk:
            u_n = np.asarray([dbgs[k]["neighbours"] for k in nk], dtype=float)
            du_n = u_n - np.asarray([float(dbgs[k].get("value", 0.0)) for k in nk])[:, None]
            t_n = [ticks[k][0] for k in nk]
            columns = _vector_columns(rr, (u_n, du_n), rr.BarChart.descriptor_values())
            for path, column in zip(("planner/neighbours", "planner/neighbours_relative"), columns, strict=True):
                self.style(path)
                self.columns(path, t_n, [column])
        if heading:
            self.style("planner/heading")
            self.columns("planner/heading", [ticks[k][0] for k in hk],
                         [_column("Scalars:scalars", _floats([math.degrees(h) for h in heading]))])
        targets = [(tk.t, tk.debug.get("target", tk.setpoint_position)) for tk in ticks]
        targets = [(t, _at(p, z)) for t, p in targets if p is not None]
        if targets:
            self.style("world/target")
            self.columns("world/target", [t for t, _ in targets],
                         [_column("Points3D:positions", _vectors([p for _, p in targets], 3))])
        t_p, paths, last_path = [], [], None
        for k in [k for k, d in enumerate(dbgs) if "path" in d]:
            p = np.asarray(dbgs[k]["path"], dtype=float)
            # (K, 2): a 2-D planner's path, at the flight altitude; (K, 3): a 3-D planner's, as it is.
            p = p.reshape(-1, 3 if p.ndim == 2 and p.shape[1] == 3 else 2)
            if last_path is None or p.shape != last_path.shape or not np.array_equal(p, last_path):
                t_p.append(ticks[k][0])
                paths.append(p if p.shape[1] == 3 else np.column_stack([p, np.full(len(p), z)]))
                last_path = p
        if t_p:
            self.style("world/path")
            self.columns("world/path", t_p, [_column("LineStrips3D:strips", _strips(paths))])
        self.cell_map()

    def cell_map(self) -> None:
        """Snapshots of the weight map as a GridMap: log-scaled over the episode's range, viridis."""
        import pyarrow as pa

        rr, maps = self.rr, self.r.maps
        if not maps:
            return
        stack = np.stack([m for _, m in maps])                  # (frames, nx, ny)
        nx, ny = stack.shape[1:]
        cell = self.sc["arena"][0] / nx
        finite = stack[np.isfinite(stack)]
        if not finite.size:
            return
        lo = max(float(finite.min()), 1e-6)
        hi = max(float(finite.max()), lo * (1 + 1e-6))
        v = np.log(np.clip(np.nan_to_num(stack, nan=hi, posinf=hi), lo, hi) / lo) / math.log(hi / lo)
        # Image columns are x, rows y from the top (the last row is at the lower-left corner).
        images = np.ascontiguousarray(np.rint(255 * v).astype(np.uint8).transpose(0, 2, 1)[:, ::-1])
        self.chunks.append(_map_static(nx, ny, cell))
        # One image buffer (its bytes, as rerun's Blob batch holds them) per snapshot: made from the array at
        # once, where `ImageBufferBatch(list of bytes)` converts each buffer in Python.
        data = pa.ListArray.from_arrays(pa.array(_rows_of(len(images), nx * ny)), pa.array(images.reshape(-1)),
                                        type=rr.components.ImageBufferBatch._ARROW_DATATYPE)
        self.columns("world/map", [t for t, _ in maps], [_column("GridMap:data", _Values(data))])

    # -- signals and events ------------------------------------------------------------------------

    def signals(self) -> None:
        sc, tele = self.sc, self.ep.telemetry
        t = tele["t"]
        if not len(t):
            return

        def series(path, t, values):
            self.style(path)
            values = np.asarray(values, dtype=float)
            self.columns(path, t, [_column("Scalars:scalars", _floats(values), _rows_of(*values.shape))])

        series("signals/position/actual", t, tele["pos"])
        # Position setpoints where the planner gave one (a take-off target first), as points; a 2-D one holds
        # the flight altitude.
        z = sc["altitude"]
        given = [(tk.t, tk.setpoint_position) for tk in self.r.ticks if tk.setpoint_position is not None]
        sp_t = [0.0] + [t for t, _ in given]
        sp = [(sc["start"][0], sc["start"][1], sc.get("start_altitude", z))] + [_at(p, z) for _, p in given]
        series("signals/position/setpoint", sp_t, sp)
        series("signals/velocity/actual", t, tele["vel"])
        series("signals/velocity/setpoint", t, tele["vel_sp"])
        series("signals/attitude/actual", t, euler_deg(tele["quat"]))
        series("signals/attitude/setpoint", t, euler_deg(tele["att_sp"]))
        series("signals/thrust", t, tele["thrust"])

    def events(self) -> None:
        rr = self.rr
        events = self.r.events or list(self.ep.events)
        if events:
            self.columns("events", [e[0] for e in events], [
                _column("TextLog:text", rr.components.TextBatch([f"{kind}: {text}" for _, kind, text in events])),
                _column("TextLog:level", rr.components.TextLogLevelBatch([_LEVELS.get(kind, "INFO")
                                                                           for _, kind, _ in events]))])
        rec = {k: v for k, v in self.ep.record.items() if k != "config"}
        body = "```json\n" + json.dumps(rec, indent=1, default=_jsonable) + "\n```"
        self.chunks.append(rr.chunk.Chunk.from_columns("episode", [], [
            _column("TextDocument:text", rr.components.TextBatch([body])),
            _column("TextDocument:media_type", rr.components.MediaTypeBatch(["text/markdown"]))]))


_ARCHETYPE = {"cylinder": "Cylinders3D", "box": "Boxes3D", "sphere": "Ellipsoids3D"}
_CEILING_RGBA = (170, 200, 230, 45)     # a solid ceiling, seen through
_SEEN_RGBA = (255, 255, 255, 255)       # an obstacle's outline while in the planner's view
_DIM_RGB = (45, 55, 65)                 # unseen obstacles fade toward the floor's colour
_OUTLINE_GAP = 0.03                     # m: the outline stands this far off the body
_RANGE_FILL_RGBA = (110, 190, 255, 40)
_RANGE_EDGE_RGBA = (110, 190, 255, 220)
_FOV_RGBA = (150, 230, 255, 220)
_OBSERVED_RGBA = (40, 240, 255, 255)    # an observed obstacle centre (noise, latency)
_OBSERVED_QUAD_RGBA = (255, 90, 220, 255)
_POINTS_RGBA = (255, 90, 60, 255)       # perception: a scan's returns
_VOXEL_RGBA = (120, 200, 255, 110)      # the map's occupied voxels, seen through
_TRACK_RGBA = (255, 255, 80, 255)       # a tracked mover's estimated extent
_OCCUPIED = 0.0                         # log-odds above which a voxel is occupied (as the map: unknown, 0, is not)
_FRUSTUM_RING = 72                      # points on each LiDAR cone's ring
_HEADING_RGBA = (255, 150, 40, 255)     # the paper planners' chosen heading
_VELOCITY_RGBA = (255, 60, 200, 255)    # a velocity or force command (vo, apf)


@functools.lru_cache(maxsize=1)
def _style_chunks() -> dict:
    """The static appearance that every recording shares, as chunks by entity path (or (path, colour)):
    built once per process. Making and logging them anew costs more than the data they style."""
    rr = _rr()
    strong = _AXIS_RGB[:3]
    light = [_lighter(c) for c in strong]

    def lines(names, colours, width):
        return rr.SeriesLines(names=names, colors=colours, widths=[width] * len(names))

    def bars(colour):
        return [rr.components.TensorDataBatch(np.array(NEIGHBOUR_ANGLES)).described(rr.BarChart.descriptor_abscissa()),
                rr.components.LengthBatch([30.0] * 8).described(rr.BarChart.descriptor_widths()),
                rr.components.ColorBatch([colour]).described(rr.BarChart.descriptor_color())]

    styles = {
        "world/trail": rr.LineStrips3D.from_fields(colors=[[255, 200, 40, 255]], radii=[0.025]),
        ("world/heading", _HEADING_RGBA): rr.Arrows3D.from_fields(colors=[_HEADING_RGBA], radii=[0.035]),
        ("world/heading", _VELOCITY_RGBA): rr.Arrows3D.from_fields(colors=[_VELOCITY_RGBA], radii=[0.035]),
        "world/target": rr.Points3D.from_fields(radii=[0.07], colors=[[255, 60, 200, 255]]),
        "world/path": rr.LineStrips3D.from_fields(colors=[[80, 230, 255, 255]], radii=[0.02]),
        "planner/neighbours": bars((90, 200, 170)),
        "planner/neighbours_relative": bars((240, 150, 60)),
        "planner/heading": rr.SeriesLines(names=["heading"], colors=[[255, 120, 30]]),
        "signals/position/actual": lines(["x", "y", "z"], strong, 2.0),
        "signals/position/setpoint": rr.SeriesPoints(names=["x setpoint", "y setpoint", "z setpoint"], colors=light,
                                                     marker_sizes=[1.5] * 3),
        "signals/velocity/actual": lines(["vx", "vy", "vz"], strong, 2.0),
        "signals/velocity/setpoint": lines(["vx setpoint", "vy setpoint", "vz setpoint"], light, 1.0),
        "signals/attitude/actual": lines(["roll", "pitch", "yaw"], strong, 2.0),
        "signals/attitude/setpoint": lines(["roll setpoint", "pitch setpoint", "yaw setpoint"], light, 1.0),
        "signals/thrust": lines([f"rotor{i}" for i in range(1, 5)], _AXIS_RGB, 1.5),
        "world/perception/points": rr.Points3D.from_fields(colors=[_POINTS_RGBA], radii=[0.04]),
        "world/perception/tracks": rr.Cylinders3D.from_fields(colors=[_TRACK_RGBA], line_radii=[0.015],
                                                              fill_mode="majorwireframe"),
        "world/perception/tracks/velocity": rr.Arrows3D.from_fields(colors=[_TRACK_RGBA], radii=[0.02]),
        "perception/track_error": rr.SeriesLines(names=["track error"], colors=[_TRACK_RGBA[:3]]),
    }
    return {key: _static_chunk(key if isinstance(key, str) else key[0], style) for key, style in styles.items()}


_SCENES: dict = {}    # world (its Scenario) -> `_Writer.scene_statics()` of it


@functools.lru_cache(maxsize=16)
def _map_static(nx: int, ny: int, cell: float):
    """The static part of the cell map's GridMap (format, cell size, placement, colours) as a chunk: the same for
    every episode of one map shape."""
    rr = _rr()
    fmt = rr.components.ImageFormat(width=nx, height=ny, color_model="L", channel_datatype="U8")
    return _static_chunk("world/map", rr.GridMap.from_fields(format=fmt, cell_size=cell, translation=[0.0, 0.0, 0.003],
                                                             colormap="viridis", opacity=0.85))


def _scene_chunks(key, build) -> list:
    """`build()` once per world and process: a sweep records many episodes of one world."""
    if key not in _SCENES:
        if len(_SCENES) >= 64:
            _SCENES.clear()
        _SCENES[key] = build()
    return _SCENES[key]


def _static_chunk(path: str, *archetypes):
    """A static chunk of `archetypes` (or lists of described component batches) at `path`: made once, it
    can be sent to any number of recordings (`send_chunks`)."""
    rr = _rr()
    columns = []
    for a in archetypes:
        for batch in (a.as_component_batches() if hasattr(a, "as_component_batches") else a):
            columns.append(rr.ComponentColumn(batch.component_descriptor(), batch).partition(
                [len(batch.as_arrow_array())]))
    return rr.chunk.Chunk.from_columns(path, [], columns)


class _Arrow:
    def __init__(self, array):
        self.array = array

    def as_arrow_array(self):
        return self.array


class _Times:
    """A time column as `Chunk.from_columns` reads one (`rr.TimeColumn`'s interface)."""

    __slots__ = ("name", "times")

    def __init__(self, name: str, times):
        self.name, self.times = name, times

    def timeline_name(self) -> str:
        return self.name

    def as_arrow_array(self):
        return self.times


class _Column:
    """A component column as `Chunk.from_columns` reads one: its descriptor and a list array, a row per list."""

    __slots__ = ("descriptor", "array")

    def __init__(self, descriptor, array):
        self.descriptor, self.array = descriptor, array

    def component_descriptor(self):
        return self.descriptor

    def as_arrow_array(self):
        return self.array


def _column(field: str, batch, offsets=None) -> _Column:
    """The component `field` ("Archetype:name") from `batch`, a rerun component batch (its values converted as
    the archetype converts them), cut into rows at `offsets` (int32 from 0; None: one value per row): what
    `Archetype.columns(name=values).partition(lengths)` makes, without the archetype's machinery (several
    times the cost)."""
    import pyarrow as pa

    values = batch.as_arrow_array()
    if offsets is None:
        offsets = np.arange(len(values) + 1, dtype=np.int32)
    return _Column(_descriptor(field), pa.ListArray.from_arrays(offsets, values))


class _Values:
    """Component values made here as rerun's batch classes make them (`as_arrow_array`), without their checks."""

    __slots__ = ("array",)

    def __init__(self, array):
        self.array = array

    def as_arrow_array(self):
        return self.array


def _vectors(values, k: int) -> _Values:
    """Rows of `k` floats as rerun's Vec3D / Quaternion batches hold them (positions, vectors, translations,
    quaternions): float32, in fixed-size lists."""
    import pyarrow as pa

    flat = np.ascontiguousarray(np.asarray(values, dtype=np.float32).ravel())
    return _Values(pa.FixedSizeListArray.from_arrays(flat, type=_vector_type(k)))


def _strips(strips) -> _Values:
    """Line strips, an array (strips, points, 3) or a list of (points, 3) arrays, as rerun's LineStrip3D batch
    holds them (which converts a list strip by strip, in Python)."""
    import pyarrow as pa

    if isinstance(strips, np.ndarray):
        m, n, _ = strips.shape
        offsets, points = _rows_of(m, n), strips
    else:
        offsets = np.zeros(len(strips) + 1, dtype=np.int32)
        np.cumsum([len(s) for s in strips], out=offsets[1:])
        points = np.concatenate(strips) if strips else np.zeros((0, 3))
    return _Values(pa.ListArray.from_arrays(pa.array(offsets), _vectors(points, 3).array,
                                            type=_rr().components.LineStrip3DBatch._ARROW_DATATYPE))


def _floats(values) -> _Values:
    """Floats as rerun's Float64 (Scalar) batch holds them."""
    import pyarrow as pa

    return _Values(pa.array(np.asarray(values, dtype=np.float64).ravel(), type=pa.float64()))


@functools.cache
def _vector_type(k: int):
    rr = _rr()
    return (rr.components.RotationQuatBatch if k == 4 else rr.components.Translation3DBatch)._ARROW_DATATYPE


def _offsets(lengths) -> np.ndarray:
    """Row offsets (int32 from 0) of rows of the given lengths."""
    offsets = np.zeros(len(lengths) + 1, dtype=np.int32)
    np.cumsum(lengths, out=offsets[1:])
    return offsets


def _track_error(centres: np.ndarray, truth) -> float:
    """Mean distance from each track centre to the nearest true mover's centre (nan: none of either)."""
    movers = truth.moving_obstacles
    if not len(centres) or not movers:
        return math.nan
    true = np.array([(o.position[0], o.position[1], o.z) for o in movers], dtype=float)
    return float(np.linalg.norm(centres[:, None, :] - true[None], axis=2).min(axis=1).mean())


def _frustum(conditions: dict) -> list:
    """The sensor's frustum in the body frame (line strips), from the episode's condition keys: the depth
    camera's four edge rays and its far rectangle, or the LiDAR's top and bottom cones (each its ring and
    four rays to it), out to the range. None under the object list."""
    from quadplan.perception.rays import DEPTH, LIDAR, depth_directions

    source = conditions.get("sensing.source", "oracle")
    if source == "depth":
        key = {k: conditions.get(f"depth.{k}", DEPTH[k]) for k in ("hfov", "vfov", "pitch", "range")}
        corners = key["range"] * depth_directions(2, 2, key["hfov"], key["vfov"], key["pitch"])   # TL, TR, BL, BR
        origin = np.zeros(3)
        return [np.array([origin, c]) for c in corners] + [corners[[0, 1, 3, 2, 0]]]
    if source == "lidar":
        reach = float(conditions.get("lidar.range", LIDAR["range"]))
        half = math.radians(float(conditions.get("lidar.vfov", LIDAR["vfov"]))) / 2
        a = np.linspace(0.0, 2 * math.pi, _FRUSTUM_RING + 1)
        strips = []
        for elevation in (half, -half):
            ring = reach * np.column_stack([math.cos(elevation) * np.cos(a), math.cos(elevation) * np.sin(a),
                                            np.full(len(a), math.sin(elevation))])
            strips += [ring] + [np.array([np.zeros(3), ring[k]]) for k in range(0, _FRUSTUM_RING, _FRUSTUM_RING // 4)]
        return strips
    return []


def _rows_of(n: int, k: int) -> np.ndarray:
    """Offsets of `n` rows of `k` values each."""
    return np.arange(0, n * k + 1, k, dtype=np.int32)


def _batch(field: str, values):
    """`values` converted by the batch class of the component `field` ("Archetype:name"), as the archetype
    converts them."""
    component = _descriptor(field).component_type.rsplit(".", 1)[-1]
    return getattr(_rr().components, f"{component}Batch")(values)


@functools.cache
def _descriptor(field: str):
    archetype, name = field.split(":")
    return getattr(getattr(_rr(), archetype), f"descriptor_{name}")()


@functools.lru_cache(maxsize=1)
def _tensor_type():
    """The arrow type of rerun's TensorData component."""
    return _rr().components.TensorDataBatch(np.zeros(8)).as_arrow_array().type


def _vector_columns(rr, arrays, descriptor) -> list:
    """Each of `arrays` (rows of equal-length vectors, all of one shape) as a column of 1-D tensors (BarChart
    values), the columns sharing what does not depend on the values.

    `BarChart.columns` cannot do this in 0.41 ("Tensors do not support batches"), and one
    `TensorDataBatch` per row costs about 0.1 ms, so the arrow array is built here, in the layout
    rerun itself produces for a single vector (the tests read the values back from the file)."""
    import pyarrow as pa

    arrays = [np.asarray(values, dtype=np.float64) for values in arrays]
    n, k = arrays[0].shape
    shape_f, names_f, buf_f, f64, code, children = _tensor_parts()
    shape = pa.ListArray.from_arrays(pa.array(np.arange(n + 1, dtype=np.int32)), pa.array(np.full(n, k, np.uint64)),
                                     type=shape_f.type)
    names = pa.nulls(n, type=names_f.type)
    offsets = pa.array(_rows_of(n, k))
    buffers = [None, pa.py_buffer(np.full(n, code, np.int8).tobytes()),
               pa.py_buffer(np.arange(n, dtype=np.int32).tobytes())]
    columns = []
    for values in arrays:
        members = list(children)
        members[f64] = pa.ListArray.from_arrays(offsets, pa.array(values.ravel()), type=buf_f.type.field(f64).type)
        buf = pa.UnionArray.from_buffers(buf_f.type, n, buffers, children=members)
        array = pa.StructArray.from_arrays([shape, names, buf], fields=[shape_f, names_f, buf_f])
        columns.append(rr.ComponentColumn(descriptor, _Arrow(array)))
    return columns


@functools.lru_cache(maxsize=1)
def _tensor_parts() -> tuple:
    """What `_vector_columns` needs of the TensorData type, read once: its shape, names and buffer fields, the
    buffer union's F64 member (index and type code) and the (empty) arrays of its other members."""
    import pyarrow as pa

    struct = _tensor_type()
    shape_f, names_f, buf_f = struct[0], struct[1], struct[2]
    ut = buf_f.type
    f64 = next(i for i in range(ut.num_fields) if ut.field(i).name == "F64")
    children = tuple(None if i == f64 else pa.array([], type=ut.field(i).type) for i in range(ut.num_fields))
    return shape_f, names_f, buf_f, f64, ut.type_codes[f64], children


def _jsonable(o):
    if hasattr(o, "tolist"):
        return o.tolist()
    return str(o)


class SweepRecordings:
    """Observer factory for `quadplan bench --record failures|all` (picklable: it crosses to workers).

    Every episode gets a `Recorder`; after it, the recording is written next to the results, in
    `OUT/recordings/`, for every episode (`all`) or only for those that did not succeed (`failures`),
    and its path is stored in the episode's line."""

    def __init__(self, out_dir, mode: str):
        if mode not in ("failures", "all"):
            raise ValueError(f"--record: {mode!r}: expected 'failures' or 'all'")
        self.out_dir = Path(out_dir) / "recordings"
        self.mode = mode

    def __call__(self, job, scenario) -> _SweepRecorder:
        return _SweepRecorder(self, scenario, job)


class _SweepRecorder(Recorder):
    def __init__(self, owner: SweepRecordings, scenario, job):
        super().__init__(scenario, job.planner, job.seed)
        self.owner, self.job = owner, job

    def episode_done(self, episode) -> str | None:
        if self.owner.mode == "failures" and episode.record["status"] == "success":
            return None
        from quadplan.common import safeio

        # Named by the episode's whole key (scenario reference, planner, seed, condition), as its
        # trajectory is: two files called w.toml in two folders, or two conditions, never share a name.
        path = record_path(safeio.make_dir(self.owner.out_dir), *self.job.key)
        with safeio.replacing(path) as tmp:   # never a half-written .rrd under the final name
            self.finish(episode, tmp)
        return str(path)

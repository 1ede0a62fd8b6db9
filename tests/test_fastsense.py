"""The sensor's noise kernel (quadplan/kernels/sense.py): compiled, interpreted and the numpy reference make
the same noisy views.

Three sensors of the same seed are shown the same true observations (every tick of whole episodes): one with
the compiled kernel, one with the kernel interpreted, one whose noisy view is made by the numpy below (the
truth plus the draws, array by array). They must hand out the same views, every field of every observation
and obstacle to the bit.
"""

import numpy as np
import pytest

import quadplan.flight.sensing as sensing
from quadplan.flight.conditions import parse_condition
from quadplan.flight.sensing import Sensor
from quadplan.flight.sim import EpisodeRun
from quadplan.kernels import interpreted
from quadplan.kernels import sense as sense_kernels
from quadplan.planners import make_planner
from quadplan.planners.base import Observation, ObstacleState
from quadplan.worlds.scenario import load_scenario
from tests.helpers import fly_run


def numpy_view(sensor, truth, visible, z):
    """The noisy view in numpy: true states (fresh arrays) plus the draws, rows handed out."""
    obstacles = truth.obstacles
    n = len(obstacles)
    seen = ()
    if n:
        pos = np.array([np.asarray(o.position, dtype=float)[:2] for o in obstacles]).reshape(n, 2)
        vel = np.array([np.asarray(o.velocity, dtype=float)[:2] for o in obstacles]).reshape(n, 2)
        pos += z[6:6 + 2 * n].reshape(n, 2)
        vel += z[6 + 2 * n:].reshape(n, 2)
        seen = tuple(sensing._with(o, p, v) for o, p, v, k in zip(obstacles, pos, vel, visible, strict=True) if k)
    ego = np.array([np.asarray(truth.position, dtype=float) + z[0:3], np.asarray(truth.velocity, dtype=float) + z[3:6]])
    return sensing._observation(truth, ego[0], ego[1], seen)


def _truths(scenario, planner, seed, condition):
    """The episode's world and its true observation at reset and at every planner tick."""
    run = EpisodeRun(load_scenario(scenario), planner, seed, condition=condition)
    return run, [truth for truth, _ in fly_run(run, make_planner(planner))]


def _views(run, condition, seed, truths, monkeypatch, how):
    """The sensor's views of `truths` (and its last captures and visibilities), the noise made `how`."""
    with monkeypatch.context() as m:
        if how == "interpreted":
            m.setattr(sensing, "sense", interpreted(sense_kernels))
        elif how == "numpy":
            m.setattr(Sensor, "_noisy_view", numpy_view)
        s = Sensor(parse_condition(condition), run.world, run._sensor._geoms, run.config.planner_rate, seed)
        views, captures = [s.reset_view(truths[0])], []
        for truth in truths[1:]:
            views.append(s.tick_view(truth))
            captures.append((s.last_capture, s.last_visible))
    return views, captures


def _same_value(a, b, where):
    assert type(a) is type(b), where
    if isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes(), where
    elif isinstance(a, tuple | list):
        assert len(a) == len(b), where
        for k, (x, y) in enumerate(zip(a, b, strict=True)):
            _same_value(x, y, f"{where}[{k}]")
    elif isinstance(a, ObstacleState | Observation):
        assert list(vars(a)) == list(vars(b)), where
        for name in vars(a):
            _same_value(getattr(a, name), getattr(b, name), f"{where}.{name}")
    else:
        assert a == b or (a != a and b != b), (where, a, b)


CONDITIONS = ["noisy", "noisy,sensing.range=3", "noisy,noise.dropout=0.4,sensing.fov=120",
              "noisy,sensing.occlusion=true", "noise.position=0.1,noise.latency=0.15", "noise.ego_velocity=0.3"]


@pytest.mark.parametrize("scenario,planner,seed", [("paper-static", "fcdapf", 0), ("paper-dynamic", "fcdapf", 1),
                                                   ("crossing:1", "dstar-lite", 0)])
def test_compiled_interpreted_and_numpy_views_are_the_same(scenario, planner, seed, monkeypatch):
    for condition in CONDITIONS:
        run, truths = _truths(scenario, planner, seed, condition)
        fast = _views(run, condition, seed, truths, monkeypatch, "compiled")
        for how in ("numpy", "interpreted") if condition == "noisy" else ("numpy",):
            _same_value(fast, _views(run, condition, seed, truths, monkeypatch, how), f"{condition} {how}")
        hidden = any(len(v.obstacles) < len(t.obstacles) for v, t in zip(fast[0], truths, strict=True))
        assert len(truths) > 50 and hidden == condition.startswith("noisy")     # its 5 % dropout


def test_obstacles_given_as_lists_and_float32_are_read_alike(monkeypatch):
    run, truths = _truths("paper-dynamic", "fcdapf", 0, "noisy")
    truth = truths[10]
    movers = [ObstacleState(**{**vars(o), "position": list(map(float, o.position)),
                               "velocity": np.asarray(o.velocity, dtype=np.float32)})
              for o in truth.moving_obstacles]
    odd = Observation(**{**vars(truth), "obstacles": truth.static_obstacles + tuple(movers),
                         "position": truth.position.tolist()})
    empty = Observation(**{**vars(truth), "obstacles": ()})
    for truths in ([truth, odd, truth], [truth, empty]):
        fast = _views(run, "noisy", 0, truths, monkeypatch, "compiled")
        _same_value(fast, _views(run, "noisy", 0, truths, monkeypatch, "numpy"), "numpy")
        _same_value(fast, _views(run, "noisy", 0, truths, monkeypatch, "interpreted"), "interpreted")

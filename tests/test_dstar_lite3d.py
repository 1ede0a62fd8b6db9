"""`dstar-lite3d`: D* Lite on the voxel grid stays equal to a fresh A* (and to scipy's Dijkstra on the
graph built from the stated rule) while voxels are blocked and freed and the robot moves; its path is a
path of that cost; compiled equals interpreted; the planner flies worlds with movers."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.sparse.csgraph import dijkstra

from quadplan import kernels
from quadplan.flight.sim import EpisodeConfig, run_episode
from quadplan.kernels import voxel_dstar
from quadplan.kernels import voxel_search as vs
from quadplan.planners.dstar_lite3d import DStarLite3D, DStarLite3DPlanner
from quadplan.worlds.scenario import load_scenario
from tests.test_voxel_search import _free_pair, _graph, _world


def _change(blocked, rng):
    """Blocks of voxels entering or leaving (a mover's footprint), or scattered voxels flipped."""
    now = blocked.copy()
    for _ in range(rng.integers(1, 4)):
        lo = rng.integers(0, np.array(now.shape) - 1)
        hi = lo + rng.integers(1, 4, size=3)
        box = tuple(slice(a, b) for a, b in zip(lo, hi, strict=True))
        now[box] = rng.random() < 0.5
    flips = rng.integers(0, now.size, size=rng.integers(0, 6))
    now.reshape(-1)[flips] ^= True
    return now


def _moved(blocked, start, rng):
    """The robot a step or two along, or somewhere else, on a free voxel when there is one near."""
    if rng.random() < 0.3:
        return _free_pair(blocked, rng)[0]
    target = np.clip(start + rng.integers(-2, 3, size=3), 0, np.array(blocked.shape) - 1)
    near = vs.nearest_free(blocked, *target)
    return np.array(near if near[0] >= 0 else target, dtype=np.int64)


def _check(dstar, blocked, start, goal, work, search):
    """D* Lite's cost equals a fresh A*'s and Dijkstra's; its path is a legal path of that cost."""
    _, expect = vs.voxel_search(blocked, start, goal, False, *vs.no_reverse(), *work, search)
    ref = dijkstra(_graph(blocked), indices=int(np.ravel_multi_index(goal, blocked.shape)))
    ref = ref[np.ravel_multi_index(start, blocked.shape)]
    assert dstar.cost == expect
    assert dstar.cost == pytest.approx(ref, abs=1e-9) or (math.isinf(ref) and math.isinf(dstar.cost))
    path = dstar.path()
    if math.isinf(expect):
        assert len(path) == 0
        return
    assert tuple(path[0]) == tuple(start) and tuple(path[-1]) == tuple(goal)
    assert not blocked[tuple(path.T)].any()
    length = 0.0
    for p, q in zip(path[:-1], path[1:], strict=True):
        d = np.abs(q - p)
        assert d.max() == 1
        box = blocked[tuple(slice(min(a, b), max(a, b) + 1) for a, b in zip(p, q, strict=True))]
        assert not box.any()                                  # no edge or corner cut
        length += (1.0, vs.SQRT2, vs.SQRT3)[d.sum() - 1]
    assert length == pytest.approx(expect, abs=1e-9)


@pytest.mark.parametrize("seed", range(6))
def test_dstar_lite3d_equals_a_fresh_astar_after_random_changes_and_moves(seed):
    rng = np.random.default_rng(300 + seed)
    blocked = _world(seed, shape=(12, 10, 7), density=0.15)
    start, goal = _free_pair(blocked, rng)
    work = vs.search_space(blocked.size)
    dstar = DStarLite3D(blocked, start, goal)
    _check(dstar, blocked, start, goal, work, 1)
    changes = 0
    for step in range(2, 26):
        if rng.random() < 0.8:
            blocked = _change(blocked, rng)
        if rng.random() < 0.6:
            start = _moved(blocked, start, rng)
        changes += dstar.update(blocked, start)
        _check(dstar, blocked, start, goal, work, step)
    assert changes > 0


def test_an_update_without_changes_keeps_the_cost_and_does_no_work():
    rng = np.random.default_rng(7)
    blocked = _world(3, shape=(10, 10, 6), density=0.1)
    start, goal = _free_pair(blocked, rng)
    dstar = DStarLite3D(blocked, start, goal)
    cost, queue = dstar.cost, dstar.queue_size
    assert dstar.update(blocked.copy(), start) == 0
    assert dstar.cost == cost and dstar.queue_size == queue


def test_compiled_kernels_equal_interpreted():
    ref = kernels.interpreted(voxel_dstar)
    rng = np.random.default_rng(11)
    blocked = _world(4, shape=(8, 7, 5), density=0.12)
    start, goal = _free_pair(blocked, rng)
    flat = [int(np.ravel_multi_index(v, blocked.shape)) for v in (start, goal)]
    steps = []                                                 # (new grid, start) per update
    for _ in range(6):
        blocked = _change(blocked, rng)
        start = _moved(blocked, start, rng)
        steps.append((blocked, int(np.ravel_multi_index(start, blocked.shape))))
    runs = []
    for m in (voxel_dstar, ref):
        cells = _world(4, shape=(8, 7, 5), density=0.12)
        s, t = flat
        g, rhs, near, mark, keys, verts, pos, n = m.dstar_init(cells, s, t)
        km, out = 0.0, [(n, g.copy(), rhs.copy(), m.dstar_path(cells, g, s, t))]
        for stamp, (new, start_now) in enumerate(steps, start=1):
            n, changed, km = m.dstar_update(cells, new, g, rhs, near, keys, verts, pos, n, mark, stamp, s, start_now,
                                            t, km)
            s = start_now
            out.append((n, changed, km, g.copy(), rhs.copy(), m.dstar_path(cells, g, s, t)))
        runs.append(out)
    for a, b in zip(*runs, strict=True):
        assert len(a) == len(b)
        for x, y in zip(a, b, strict=True):
            assert np.array_equal(x, y)


class Checked(DStarLite3DPlanner):
    """dstar-lite3d, each of its answers in flight checked against a fresh A* on the same grid."""

    name = "dstar-lite3d"

    def reset(self, obs) -> None:
        super().reset(obs)
        self.answers, self.changed = 0, 0

    def search(self, blocked, start, goal, reverse):
        path, cost = super().search(blocked, start, goal, reverse)
        work = vs.search_space(blocked.size)
        _, expect = vs.voxel_search(blocked, start, goal, False, *vs.no_reverse(), *work, 1)
        assert cost == expect, (self.answers, cost, expect)
        assert len(path) == 0 or (tuple(path[0]) == tuple(start) and tuple(path[-1]) == tuple(goal))
        self.answers, self.changed = self.answers + 1, self.changed + self._dstar.changed
        return path, cost


@pytest.mark.parametrize("world", ["window-beam-ball", "dodge:1"])
def test_the_planner_flies_worlds_with_movers_equal_to_a_fresh_astar_at_every_replan(world):
    """Movers thrown across the way (astar3d is hit by these balls as well: the shell's sweep, not the
    search, decides that): no error, and every incremental answer is a fresh A*'s."""
    planner = Checked()
    rec = run_episode(load_scenario(world), planner, config=EpisodeConfig(gust_std=0.0)).record
    assert rec["status"] in ("success", "collision", "timeout"), (rec["status"], rec.get("error"))
    assert planner.answers >= 3 and planner.changed > 0

"""`vo3d`: its kernel against brute-force sampling of the quad's cylinder against the solids, compiled against
interpreted, and the planner dodging movers and flying what only 3-D motion can, deterministically."""

from __future__ import annotations

import numpy as np
import pytest

from quadplan import kernels
from quadplan.flight.sim import EpisodeConfig, run_episode
from quadplan.kernels import space, vo3d
from quadplan.planners import make_planner
from quadplan.planners.base import Observation, ObstacleState
from quadplan.planners.packing import rows3d
from quadplan.planners.params import SpecError
from quadplan.worlds.geometry import solid_distance
from quadplan.worlds.scenario import load_scenario
from tests.test_mppi import WALL, _quad_points, _random_states
from tests.test_planners3d import WORLDS

R, H = 0.27, 0.04            # the quad's collision cylinder
CALM = EpisodeConfig(gust_std=0.0)


def _term(row, accel, horizon, samples, margin=0.0):
    """A term as the planner makes it: `samples` time samples, half the largest relative travel between two."""
    relative = 1.5 + float(np.linalg.norm(row[3:6])) + float(np.linalg.norm(accel)) * horizon
    return np.array([*row, *accel, horizon, samples, 0.5 * relative * horizon / (samples - 1), margin])


def _brute(o, accel, p, v, horizon, quad):
    """The least distance, over 400 times of the horizon and points filling the quad's cylinder, between the
    quad flying from p at v and the solid moving from its centre at its velocity and acceleration (the quad's
    points taken relative to the solid, which then stays put)."""
    centre, u = np.array([*o.position, o.z]), np.array([*o.velocity, o.vz])
    t = np.linspace(0.0, horizon, 400)[:, None]
    offsets = p + (v - u) * t - 0.5 * accel * t * t                                    # (400, 3)
    points = (offsets[:, None, :] + quad[None]).reshape(-1, 3)
    return float(solid_distance(points, o.shape, centre, o.radius, o.half_size, o.yaw, o.height / 2).min())


def test_the_horizon_clearance_is_a_tight_lower_bound_of_the_sampled_distance():
    """Against brute force: never above it (conservative, up to rounding), and below it by at most half the
    samples' relative travel plus the sampling's spacing in points and time (4 cm) where the two are apart."""
    rng = np.random.default_rng(5)
    quad = _quad_points()
    states = _random_states(rng, 18)
    checked = 0
    for o, row in zip(states, rows3d(states), strict=True):
        for _ in range(6):
            accel = rng.normal(0.0, 3.0, 3) if rng.random() < 0.5 else np.zeros(3)
            p = np.array([*o.position, o.z]) + rng.uniform(-2.5, 2.5, 3)
            v = np.array([*rng.uniform(-1.0, 1.0, 2), rng.uniform(-1.0, 1.0)])
            term = _term(row, accel, 1.0, int(rng.integers(3, 40)))
            c = vo3d.horizon_clearance(term, *p, *v, R, H)
            brute = _brute(o, accel, p, v, 1.0, quad)
            assert c <= brute + 1e-9, (o.shape, c, brute)
            if brute > 0.05:
                assert c >= brute - term[vo3d.HALF_STEP] - 0.04, (o.shape, c, brute)
                checked += 1
    assert checked > 30


def _reference_clearances(p, cand, terms, floor, top, level_horizon, level_margin):
    """Every term and both planes, no skipping: what candidate_clearances must equal."""
    out = np.empty(len(cand))
    for m, v in enumerate(cand):
        z_ends = (p[2], p[2] + v[2] * level_horizon)
        c = min(min(z_ends) - H - floor, top - max(z_ends) - H) - level_margin
        for term in terms:
            c = min(c, vo3d.horizon_clearance(term, *p, *v, R, H))
        out[m] = c
    return out


def _random_case(seed, n_terms=10, n_cand=60):
    rng = np.random.default_rng(seed)
    states = _random_states(rng, n_terms)
    terms = np.array([_term(row, rng.normal(0, 2, 3), float(rng.uniform(0.3, 2.0)), int(rng.integers(2, 80)),
                            float(rng.uniform(0, 0.2))) for row in rows3d(states)])
    cand = np.column_stack([rng.uniform(-1.5, 1.5, (n_cand, 2)), rng.uniform(-1, 1, n_cand)])
    return np.array([5.0, 5.0, float(rng.uniform(0.5, 3.0))]), cand, terms


def test_the_candidates_clearance_is_the_least_over_every_term_and_the_floor_and_top():
    """The bounding-ball skip changes nothing: equal to evaluating every term."""
    for seed in range(4):
        p, cand, terms = _random_case(seed)
        out = np.empty(len(cand))
        vo3d.candidate_clearances(*p, cand, terms, R, H, 0.0, 4.0, 0.5, 0.05, out)
        assert np.allclose(out, _reference_clearances(p, cand, terms, 0.0, 4.0, 0.5, 0.05), rtol=0, atol=1e-12)


def test_the_choice_is_the_nearest_admissible_to_the_preferred_and_previous_velocity():
    p, cand, terms = _random_case(8, n_terms=5)
    clearance = np.empty(len(cand))
    pref, prev = np.array([1.0, 0.2, 0.1]), np.array([0.5, -0.5, 0.0])
    vo3d.candidate_clearances(*p, cand, terms, R, H, 0.0, 4.0, 0.5, 0.05, clearance)
    k, n = vo3d.choose(cand, clearance, *pref, True, *prev, 0.5)
    ok = clearance > 0
    assert 0 < n == ok.sum() < len(cand)
    cost = np.linalg.norm(cand - pref, axis=1) + 0.5 * np.linalg.norm(cand - prev, axis=1)
    assert k == int(np.argmin(np.where(ok, cost, np.inf)))
    k, n = vo3d.choose(cand, clearance - 100.0, *pref, True, *prev, 0.5)       # none admissible
    assert n == 0 and k == int(np.argmax(clearance))


@pytest.mark.parametrize("seed", range(12))
def test_select_chooses_as_choose_on_every_clearance_with_fewer_of_them(seed):
    """`select` evaluates candidates in order of preference until the first admissible one: the same index
    as `choose` over every candidate's clearance (ties included: duplicated candidates), fewer clearances
    evaluated when some candidate is admissible, and all of them when none is."""
    rng = np.random.default_rng(seed)
    p, cand, terms = _random_case(seed, n_terms=int(rng.integers(1, 12)))
    cand = np.vstack([cand, cand[: len(cand) // 3]])                        # exact ties of cost
    pref, prev = rng.normal(0, 1, 3), rng.normal(0, 1, 3)
    for top, has_previous in ((4.0, True), (4.0, False), (p[2] + 0.05, True)):   # the last: none admissible
        every = np.empty(len(cand))
        vo3d.candidate_clearances(*p, cand, terms, R, H, 0.0, top, 0.5, 0.05, every)
        want, admissible = vo3d.choose(cand, every, *pref, has_previous, *prev, 0.5)
        some = np.empty(len(cand))
        got = vo3d.select(*p, cand, terms, R, H, 0.0, top, 0.5, 0.05, some, *pref, has_previous, *prev, 0.5)
        assert got == want
        done = ~np.isnan(some)
        assert np.array_equal(some[done], every[done])
        assert done.all() if admissible == 0 else done.sum() <= len(cand) - admissible + 1


def test_the_kernels_compiled_equal_the_kernels_interpreted():
    ref = kernels.interpreted(vo3d)
    for seed in range(3):
        p, cand, terms = _random_case(seed)
        outs = []
        for mod in (vo3d, ref):
            clearance = np.empty(len(cand))
            k = mod.select(*p, cand, terms, R, H, 0.0, 4.0, 0.5, 0.05, clearance, 1.0, 0.0, 0.0, True, 0.3, 0.1,
                           0.0, 0.5)
            outs.append((k, clearance))
        assert outs[0][0] == outs[1][0] and np.array_equal(outs[0][1], outs[1][1])


def test_a_movers_acceleration_is_its_change_of_velocity_and_a_jump_is_none():
    p = make_planner("vo3d")
    ball = dict(name="ball", shape="sphere", radius=0.15, height=0.3, moving=True, position=np.array([3.0, 4.0]),
                velocity=np.array([0.0, 4.0]), z=2.0)
    base = dict(position=np.array([1.0, 5.0, 1.5]), velocity=np.zeros(3), yaw=0.0, goal=np.array([9.0, 5.0]),
                goal_tolerance=0.3, arena=(10.0, 10.0), altitude=1.5, quad_radius=R, goal_z=1.5, arena_height=4.0,
                dims=3)

    def accel(t, vz):
        obs = Observation(time=t, obstacles=(ObstacleState(**ball, vz=vz),), **base)
        return p._accelerations(obs, rows3d(obs.obstacles), np.array([True]))[0]

    assert np.array_equal(accel(1.0, 2.0), np.zeros(3))                     # first seen
    assert accel(1.05, 2.0 - 9.81 * 0.05) == pytest.approx([0.0, 0.0, -9.81])
    assert np.array_equal(accel(1.10, 0.0), np.zeros(3))                     # landed: 30 m/s^2 is a jump


def test_it_avoids_the_movers_straight_hits():
    """Head-on (a 2-D world: flown in the plane) and a ball thrown across the route (dodge:1)."""
    for name in ("head-on", "dodge:1"):
        s = load_scenario(name)
        assert run_episode(s, "straight", config=CALM).record["status"] == "collision"
        rec = run_episode(s, "vo3d", config=CALM).record
        assert rec["status"] == "success" and rec["min_clearance_dynamic"] > 0.0, (name, rec["message"])


def test_it_passes_the_window_under_the_falling_ball():
    rec = run_episode(load_scenario("window-beam-ball"), "vo3d", config=CALM).record
    assert rec["status"] == "success" and rec["min_clearance"] > 0.0 and rec["min_clearance_dynamic"] > 0.0


@pytest.mark.parametrize("world", list(WORLDS))
def test_2d_vo_cannot_fly_the_worlds_only_3d_motion_can(world):
    """vo3d flies them (tests/test_planners3d.py); the 2-D vo at the cruise altitude finds no path."""
    rec = run_episode(WORLDS[world], "vo", config=CALM).record
    assert rec["status"] == "stuck" and rec["altitude_max"] < 1.2 + 0.1


def test_in_a_2d_world_it_flies_in_the_plane():
    seen = []

    class Spy:
        def on_start(self, world, planner):
            pass

        def on_tick(self, t, obs, sp, debug):
            seen.append((sp, debug))

        def on_event(self, t, kind, text):
            pass

    rec = run_episode(load_scenario("paper-dynamic"), "vo3d", config=CALM, observer=Spy()).record
    assert rec["status"] == "success" and abs(rec["altitude_max"] - 1.0) < 0.05
    assert all(len(sp.velocity) == 2 for sp, _ in seen)
    _, debug = seen[-1]
    assert np.all(debug["candidates"][:, 2] == 0.0) and len(debug["clearances"]) == len(debug["candidates"])
    assert debug["path"].shape[1] == 3 and debug["velocity"][:2] == pytest.approx(seen[-1][0].velocity)


def test_the_same_seed_gives_the_same_record():
    s = load_scenario("dodge:2")
    a = run_episode(s, "vo3d", seed=3).record
    b = run_episode(s, "vo3d", seed=3).record
    assert {k: v for k, v in a.items() if k not in WALL} == {k: v for k, v in b.items() if k not in WALL}


def test_its_parameters_are_declared_and_checked():
    assert make_planner("vo3d[n_climbs=1,horizon=1.5]").horizon == 1.5
    for bad in ("vo3d[n_climbs=0]", "vo3d[horizon=0]", "vo3d[accel_limit=-1]"):
        with pytest.raises(SpecError):
            make_planner(bad)


def test_a_static_obstacles_row_is_kept_with_it_and_a_movers_packed_afresh():
    """rows3d keeps a static obstacle's row with the obstacle: the same object gives the same row, an equal
    but other object its own (built again), a mover is packed every call, and a row written over by a
    caller does not reach the next one."""
    ball = ObstacleState("b", "sphere", np.array([1.0, 2.0]), np.zeros(2), radius=0.3, height=0.6, z=1.5)
    box = ObstacleState("w", "box", np.array([4.0, 5.0]), np.zeros(2), half_size=(0.2, 1.0), yaw=0.4, height=2.0)
    mover = ObstacleState("m", "cylinder", np.array([3.0, 3.0]), np.array([0.5, -0.2]), radius=0.2, moving=True)
    first = rows3d((ball, box, mover))
    first[0] = 0.0
    again = rows3d((ball, box, mover))
    assert np.array_equal(again[1], first[1])
    assert again[0, space.PX] == 1.0 and again[0, space.KIND] == 2.0 and again[0, space.RADIUS] == 0.3
    moved = ObstacleState("m", "cylinder", np.array([3.5, 2.8]), np.array([0.5, -0.2]), radius=0.2, moving=True)
    assert np.array_equal(rows3d((ball, box, moved))[2, :2], [3.5, 2.8])
    shifted = ObstacleState("w", "box", np.array([4.5, 5.0]), np.zeros(2), half_size=(0.2, 1.0), yaw=0.4, height=2.0)
    assert rows3d((shifted,))[0, 0] == 4.5


def _near_terms_numpy(rows, moving, accel, p, quad_radius, quad_half_height, own, horizon, static_horizon, margin,
                      static_margin):
    """vo3d's terms in numpy, as the planner built them before the kernel: the near rows by their bounding
    balls, movers then static ones, each with its horizon's samples and margin."""
    across = np.where(rows[:, space.KIND] == space.PRISM_BOX, np.hypot(rows[:, space.HX], rows[:, space.HY]),
                      rows[:, space.RADIUS])
    bound = np.hypot(across + quad_radius, rows[:, space.HH] + quad_half_height)
    h = np.where(moving, horizon, static_horizon)
    relative = own + np.linalg.norm(rows[:, space.VX:space.VZ + 1], axis=1) + np.linalg.norm(accel, axis=1) * h
    distance = np.linalg.norm(rows[:, space.PX:space.PZ + 1] - p, axis=1)
    near = distance <= relative * h + bound + np.where(moving, margin, static_margin)

    def terms(mask, span, room):
        n = np.maximum(2, np.ceil(relative[mask] * span / vo3d.SAMPLE) + 1)
        return np.hstack([rows[mask], np.column_stack([accel[mask], np.full(mask.sum(), span), n,
                                                       0.5 * relative[mask] * span / (n - 1),
                                                       np.full(mask.sum(), room)])])

    return np.vstack([terms(near & moving, horizon, margin), terms(near & ~moving, static_horizon, static_margin)])


def test_the_near_terms_kernel_equals_numpy_and_interpreted():
    """`near_terms` against the numpy it replaced (to the bit), compiled and interpreted: random movers and
    static solids, accelerations, horizons (a zero static one too) and positions, some rows at the reach."""
    ref = kernels.interpreted(vo3d)
    rng = np.random.default_rng(23)
    for trial in range(60):
        states = _random_states(rng, int(rng.integers(1, 25)))
        rows = rows3d(states)
        moving = rng.random(len(rows)) < 0.5
        accel = np.where(moving[:, None], rng.normal(0, 2, (len(rows), 3)), 0.0)
        p = rng.uniform(0, 10, 3)
        args = (0.27, 0.05, float(np.hypot(2.0, 1.0)), 2.0, (0.0, 0.5, 1.5)[trial % 3], 0.1, 0.05)
        want = _near_terms_numpy(rows, moving, accel, p, *args)
        assert 0 < len(want) < len(rows) or trial % 3 == 0 or len(rows) < 4
        for module in (vo3d, ref):
            out = np.empty((len(rows), vo3d.TERM_WIDTH))
            n = module.near_terms(rows, moving, accel, *p.tolist(), *args, out)
            assert n == len(want) and np.array_equal(out[:n], want), trial

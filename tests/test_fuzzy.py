"""Fuzzy heading inference (quadplan/planners/fuzzy.py): fast path against skfuzzy references.

skfuzzy's ControlSystemSimulation costs 1–10 ms a compute here, so the 10,000-input comparisons use the
vectorised references (`reference_headings`: Fig. 6 transcribed over arrays; the Mamdani rules through
`skfuzzy.interp_membership` on the sampled Fig. 5 terms), and the full ControlSystemSimulation runs on
a subset of several hundred inputs that includes all the adversarial ones.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
import skfuzzy
from hypothesis import given, settings
from hypothesis import strategies as st

from quadplan.planners import fuzzy
from quadplan.planners.cells import CellGrid, CellMap
from quadplan.planners.fuzzy import (
    BREAKPOINTS,
    CLIP,
    HEADINGS,
    UNIVERSE,
    HeadingInference,
    ReferenceHeading,
    membership_functions,
    paper_rule,
    reference_headings,
)


def angle_error(a, b):
    return np.abs((np.asarray(a) - np.asarray(b) + np.pi) % (2 * np.pi) - np.pi)


def adversarial_inputs(rng: np.random.Generator) -> np.ndarray:
    """Ties, equal values, clipped values and near-equal values (the 5.1 vs 5.2 case)."""
    rows = [np.full(8, 300.0), np.zeros(8), np.full(8, 5.0), np.arange(8.0), np.arange(8.0)[::-1].copy()]
    for a in range(8):
        for b in range(a + 1, 8):                      # every pair of tied minima
            u = np.full(8, 300.0)
            u[a] = u[b] = 1.0
            rows.append(u)
            v = rng.uniform(2, 300, 8)
            v[a] = v[b] = 1.0
            rows.append(v)
    for _ in range(300):
        u = rng.choice([0.0, 1.0, 2.0, 150.0, 299.0, 300.0], 8)          # many ties, clipped values
        rows.append(u)
        rows.append(5.0 + rng.choice([0.0, 0.1, 0.2], 8))                   # near-equal, all "small"
        w = rng.uniform(0, 300, 8)
        w[rng.random(8) < 0.5] = 300.0
        rows.append(w)
    return np.array(rows)


def random_inputs(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    # Mix uniform inputs over [0, 300] with realistic ones: smooth neighbourhoods near some value.
    uniform = rng.uniform(0, 300, (n // 2, 8))
    base = rng.uniform(0, 20, (n - n // 2, 1))
    smooth = base + rng.normal(0, 0.1, (n - n // 2, 8))
    return np.vstack([uniform, smooth, adversarial_inputs(rng)])


# -- memberships --------------------------------------------------------------------------------

def test_fig5_terms_form_a_partition_over_0_300():
    mf = membership_functions()
    assert set(mf) == {"small", "medium", "large"}
    assert np.allclose(mf["small"] + mf["medium"] + mf["large"], 1.0)
    assert mf["small"][0] == 1 and mf["large"][-1] == 1 and mf["medium"].max() == 1
    assert np.all(np.diff(mf["small"]) <= 0) and np.all(np.diff(mf["large"]) >= 0)
    assert UNIVERSE[0] == 0 and UNIVERSE[-1] == CLIP
    for abcd in BREAKPOINTS.values():               # breakpoints on the sampled universe: exact
        assert all(b in UNIVERSE.tolist() for b in abcd)


def test_fast_small_membership_matches_skfuzzy():
    rng = np.random.default_rng(0)
    u = np.vstack([rng.uniform(0, 300, (500, 8)), 7 + rng.normal(0, 0.1, (500, 8)), np.full((1, 8), 4.0)])
    small = skfuzzy.membership.trapmf(UNIVERSE, BREAKPOINTS["small"])
    for row in u:
        span = row.max() - row.min()
        x = (row - row.min()) * (CLIP / span) if span > 0 else np.zeros(8)
        ref = skfuzzy.interp_membership(UNIVERSE, small, x)
        assert np.max(np.abs(np.array(fuzzy.small_memberships(row.tolist())) - ref)) < 1e-9


# -- paper mode (Fig. 6) ------------------------------------------------------------------------

def test_paper_fast_path_equals_fig6_on_10000_inputs():
    u = random_inputs(10_000, seed=1)
    assert len(u) > 10_000
    ref = reference_headings(u, "paper")
    fast = HeadingInference("paper")
    got = np.array([fast(row) for row in u.tolist()])
    assert np.array_equal(got, ref)


def test_paper_fast_path_equals_skfuzzy_control_system():
    rng = np.random.default_rng(2)
    u = np.vstack([rng.uniform(0, 300, (200, 8)), adversarial_inputs(rng)[::3]])
    ref = ReferenceHeading("paper")
    fast = HeadingInference("paper")
    for row in u.tolist():
        a = ref.activations(row)
        assert sorted(a) == [0.0] * 7 + [1.0]            # crisp rules: exactly one fires, fully
        assert fast(row) == ref.heading(row)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.sampled_from([0.0, 1.5, 2.0, 7.25, 299.0, 300.0]) | st.floats(0, 300), min_size=8,
                max_size=8))
def test_fig6_is_argmin_with_ties_to_the_later_direction(u):
    k = paper_rule(u)
    assert u[k] == min(u)
    assert all(u[j] > u[k] for j in range(k + 1, 8))


def test_fig6_quirks_written_out():
    assert paper_rule([1, 9, 9, 9, 9, 9, 9, 1]) == 7          # 0° and 315° tied → 315°
    assert paper_rule([2, 1, 1, 9, 9, 9, 9, 9]) == 2          # 45° and 90° tied → 90°
    assert paper_rule([5] * 8) == 7                           # all equal → the final else, 315°
    assert paper_rule([9, 9, 9, 9, 9, 9, 9, 3]) == 7
    assert paper_rule([300, 300, 300, 0.5, 300, 300, 300, 300]) == 3


# -- mamdani mode -------------------------------------------------------------------------------

def test_mamdani_fast_path_matches_vectorised_reference_on_10000_inputs():
    u = random_inputs(10_000, seed=4)
    ref = reference_headings(u, "mamdani")
    fast = HeadingInference("mamdani")
    got = np.array([fast(row) for row in u.tolist()])
    assert np.degrees(angle_error(got, ref).max()) < 1.0


def test_mamdani_fast_path_matches_skfuzzy_control_system():
    rng = np.random.default_rng(5)
    u = np.vstack([rng.uniform(0, 300, (150, 8)), 10 + rng.normal(0, 0.2, (100, 8)),
                   adversarial_inputs(rng)[::10]])
    ref = ReferenceHeading("mamdani")
    fast = HeadingInference("mamdani")
    got = np.array([fast(row) for row in u.tolist()])
    want = np.array([ref.heading(row) for row in u.tolist()])
    assert np.degrees(angle_error(got, want).max()) < 1.0
    for row in u[:50].tolist():
        assert np.allclose(fuzzy.mamdani_activations(row), ref.activations(row), atol=1e-9)


def test_only_the_argmin_and_its_two_neighbours_can_fire():
    # The fast path evaluates three terms only; check the claim on all eight rules.
    u = random_inputs(3000, seed=6)
    for row in u.tolist():
        a = fuzzy.mamdani_activations(row)
        m = row.index(min(row))
        assert all(a[k] == 0 for k in range(8) if min((k - m) % 8, (m - k) % 8) > 1)
        heading = fuzzy.circular_defuzz(a)
        fast = HeadingInference("mamdani")(row)
        assert angle_error(fast, HEADINGS[paper_rule(row)] if heading is None else heading) < 1e-9


@settings(max_examples=300, deadline=None)
@given(st.lists(st.floats(0, 300), min_size=8, max_size=8))
def test_mamdani_heading_stays_within_45_degrees_of_a_minimum(u):
    h = HeadingInference("mamdani")(u)
    lowest = [HEADINGS[k] for k in range(8) if u[k] == min(u)]
    assert min(angle_error(h, m) for m in lowest) <= math.radians(45) + 1e-9


@pytest.mark.parametrize("rules, tolerance_deg", [("paper", 45.0), ("mamdani", 5.5)])
def test_heading_follows_the_goal_bearing_in_the_open(rules, tolerance_deg):
    # Diagonal neighbours are √2 K away, so a raw argmin takes the diagonal for any bearing strictly
    # between two axes (first order: cos β + sin β > cos β): the paper's rule errs by up to ~45°.
    grid, here = CellGrid((10.0, 10.0), 0.1), (50, 50)
    infer = HeadingInference(rules)
    worst = 0.0
    for bearing in np.linspace(0, 2 * np.pi, 97)[:-1]:
        goal = np.array(grid.centre(here)) + 4.0 * np.array([np.cos(bearing), np.sin(bearing)])
        u = CellMap.fcd(grid, goal, ()).neighbour_values(here)
        worst = max(worst, float(angle_error(infer(u), bearing)))
    assert math.degrees(worst) <= tolerance_deg + 1e-9
    if rules == "paper":
        assert math.degrees(worst) > 40.0          # the diagonal bias of Fig. 6 on raw values
    else:
        assert math.degrees(worst) > 1.0           # not trivially exact: the bias is reduced, not gone


def test_normalisation_separates_near_equal_values():
    # Absolute memberships call 5.1 and 5.2 both "small"; normalised, the 5.1 direction wins.
    u = [5.2, 5.2, 5.1, 5.2, 5.3, 5.3, 5.3, 5.2]
    assert HeadingInference("mamdani")(u) == pytest.approx(math.pi / 2)
    scaled = [100 * v - 400 for v in u]
    assert HeadingInference("mamdani")(scaled) == pytest.approx(HeadingInference("mamdani")(u))


def test_mamdani_fallback_when_no_rule_fires():
    # Two opposite equal minima inhibit each other: the fallback is Fig. 6 (ties → later direction).
    u = [1.0, 50, 50, 50, 1.0, 50, 50, 50]
    assert max(fuzzy.mamdani_activations(u)) == 0
    assert HeadingInference("mamdani")(u) == HEADINGS[4]
    assert HeadingInference("mamdani")([7.0] * 8) == HEADINGS[7]
    assert ReferenceHeading("mamdani").heading(u) == pytest.approx(HEADINGS[4])


def test_skfuzzy_centroid_is_wrong_on_the_circle():
    # h0 and h315 fire equally: the circular answer is 337.5°, skfuzzy's centroid is far from it.
    u = [0.0, 300, 300, 300, 300, 300, 300, 0.0]
    ref = ReferenceHeading("mamdani")
    a = ref.activations(u)
    assert a[0] == a[7] == 1.0 and a[1:7].sum() == 0
    assert math.degrees(ref.heading(u)) == pytest.approx(337.5)
    assert math.degrees(HeadingInference("mamdani")(u)) == pytest.approx(337.5)
    assert abs(ref.sim.output["heading"] - 337.5) > 90


def test_reference_filters_the_numpy_deprecation_warning_locally():
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        ReferenceHeading("mamdani").heading([3.0, 1, 2, 4, 5, 6, 7, 8])
        ReferenceHeading("paper").heading([3.0, 1, 2, 4, 5, 6, 7, 8])
    assert not [w for w in caught if "positional arguments" in str(w.message)]


def test_direction_and_validation():
    infer = HeadingInference("mamdani")
    u = [9.0, 9, 9, 9, 9, 9, 9, 9]
    u[3] = 1.0
    assert infer.direction(u) == 3
    with pytest.raises(ValueError):
        HeadingInference("sugeno")
    with pytest.raises(ValueError):
        reference_headings(np.zeros((1, 8)), "sugeno")

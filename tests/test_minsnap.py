"""Minimum-snap trajectories (quadplan/planners/snap.py) against their definition and a generic solver."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import minimize

from quadplan.planners import snap
from quadplan.planners.snap import allocate, leg_times, min_snap

WAYPOINTS = np.array([[0.0, 0.0, 1.0], [2.0, 1.0, 1.5], [3.0, 3.0, 2.5], [5.0, 3.5, 1.0]])
DURATIONS = np.array([2.0, 1.5, 2.5])


def test_it_passes_its_waypoints_starts_as_given_and_stops_at_rest():
    start = np.array([[0.5, -0.2, 0.1], [0.3, 0.0, 0.0], [0.0, 0.1, 0.0]])
    traj = min_snap(WAYPOINTS, DURATIONS, start)
    t = np.concatenate([[0.0], np.cumsum(DURATIONS)])
    for ti, wi in zip(t, WAYPOINTS, strict=True):
        assert np.allclose(traj.evaluate(ti), wi, atol=1e-9)
    for order in (1, 2, 3):
        assert np.allclose(traj.evaluate(0.0, order), start[order - 1], atol=1e-8)
        assert np.allclose(traj.evaluate(t[-1], order), 0.0, atol=1e-8)


def test_it_is_continuous_to_the_sixth_derivative():
    traj = min_snap(WAYPOINTS, DURATIONS)
    joints = np.cumsum(DURATIONS)[:-1]
    for tj in joints:
        i = int(np.searchsorted(np.cumsum(DURATIONS), tj))
        for order in range(7):
            left = (np.array([math.factorial(k) / math.factorial(k - order) if k >= order else 0.0
                              for k in range(8)]) @ traj.coefficients[i]) / DURATIONS[i] ** order
            right = traj.evaluate(tj + 1e-12, order)
            scale = max(1.0, float(np.abs(left).max()))
            assert np.allclose(left, right, atol=1e-6 * scale), (tj, order, left, right)
    # the seventh is not continuous: the optimum is C6, not smoother
    i = 0
    left7 = math.factorial(7) * traj.coefficients[i][7] / DURATIONS[i] ** 7
    right7 = math.factorial(7) * traj.coefficients[i + 1][7] / DURATIONS[i + 1] ** 7
    assert not np.allclose(left7, right7, rtol=1e-3)


def _hermite(p0, d0, p1, d1, T):
    """The degree-7 polynomial (coefficients in t, lowest first) with value and derivatives 1-3 given at 0
    and T: an independent construction of one segment, solved as a plain 8 x 8 system."""
    rows, rhs = [], []
    for t, p, d in ((0.0, p0, d0), (T, p1, d1)):
        for order, value in enumerate((p, *d)):
            rows.append([math.factorial(k) / math.factorial(k - order) * t ** (k - order) if k >= order else 0.0
                         for k in range(8)])
            rhs.append(value)
    return np.linalg.solve(np.array(rows), np.array(rhs))


def _snap_integral(c, T, n=4001):
    t = np.linspace(0.0, T, n)
    snap = sum(c[k] * math.factorial(k) / math.factorial(k - 4) * t ** (k - 4) for k in range(4, 8))
    return float(np.trapezoid(snap ** 2, t))


def test_its_cost_is_minimal_against_a_generic_solver():
    """One axis: scipy minimises the numerically integrated snap over the free velocity, acceleration and
    jerk at the interior waypoints (each segment the degree-7 Hermite polynomial of its ends); its
    optimum is ours, and no perturbation of ours does better."""
    x, T = WAYPOINTS[:, 0], DURATIONS

    def cost(free):
        ders = [np.zeros(3)] + [free[3 * i:3 * i + 3] for i in range(len(T) - 1)] + [np.zeros(3)]
        return sum(_snap_integral(_hermite(x[i], ders[i], x[i + 1], ders[i + 1], T[i]), T[i]) for i in range(len(T)))

    best = minimize(cost, np.zeros(3 * (len(T) - 1)), method="BFGS", options={"gtol": 1e-10, "maxiter": 500})
    traj = min_snap(WAYPOINTS[:, :1], T)
    ours = traj.snap_cost()
    assert ours == pytest.approx(best.fun, rel=1e-4)
    joints = np.cumsum(T)[:-1]
    free = np.concatenate([[traj.evaluate(tj, o)[0] for o in (1, 2, 3)] for tj in joints])
    assert cost(free) == pytest.approx(ours, rel=1e-4)
    rng = np.random.default_rng(0)
    for _ in range(5):
        assert cost(free + rng.normal(0, 0.05, free.shape)) > ours


def test_the_allocation_keeps_speed_and_acceleration_within_the_limits():
    for v_max, a_max in ((1.0, 1.0), (2.5, 3.0), (0.5, 4.0)):
        traj = allocate(WAYPOINTS, v_max, a_max)
        v = np.linalg.norm(traj.sample(60, 1), axis=1).max()
        a = np.linalg.norm(traj.sample(60, 2), axis=1).max()
        assert v <= v_max * 1.01 and a <= a_max * 1.01, (v_max, a_max, v, a)
        assert traj.duration >= leg_times(WAYPOINTS, v_max, a_max).sum() * 0.5
        assert v > 0.6 * v_max or a > 0.6 * a_max                  # not needlessly slow


@pytest.mark.parametrize("legs", [3, snap.SPARSE_LEGS, 40])
def test_the_dense_and_the_sparse_solve_agree(legs, monkeypatch):
    """min_snap solves its KKT system dense below SPARSE_LEGS legs and sparse from there: both give the same
    polynomials (to rounding) on the same waypoints, at either side of the switch."""
    rng = np.random.default_rng(legs)
    w = np.cumsum(rng.normal(0, 1, (legs + 1, 3)), axis=0)
    T = rng.uniform(0.3, 1.5, legs)
    start = rng.normal(0, 0.5, (3, 3))
    out = {}
    for name, switch in (("dense", legs + 1), ("sparse", 1)):
        monkeypatch.setattr(snap, "SPARSE_LEGS", switch)
        out[name] = snap.min_snap(w, T, start)
    t = np.linspace(0, T.sum(), 200)
    for order in range(5):
        a, b = out["dense"].at(t, order), out["sparse"].at(t, order)
        assert np.allclose(a, b, rtol=1e-7, atol=1e-7 * (1 + np.abs(a).max())), order


def test_evaluation_is_the_polynomial_of_each_segment():
    """evaluate and derivatives against numpy's polynomial derivative of each segment's coefficients, in time,
    at random times (clamped outside the trajectory), derivatives the same floats as evaluate one order at a
    time."""
    rng = np.random.default_rng(4)
    for _trial in range(20):
        legs = int(rng.integers(1, 6))
        traj = min_snap(rng.uniform(0, 5, (legs + 1, 3)), rng.uniform(0.5, 3.0, legs), rng.normal(size=(3, 3)))
        bounds = np.concatenate([[0.0], np.cumsum(traj.durations)])
        for t in (-1.0, 0.0, traj.duration, traj.duration + 2.0, *rng.uniform(0, traj.duration, 8)):
            got = traj.derivatives(t, 4)
            clamped = min(max(t, 0.0), traj.duration)
            i = min(int(np.searchsorted(bounds, clamped, side="right")) - 1, legs - 1)
            T = traj.durations[i]
            for k in range(4):
                assert np.array_equal(got[k], traj.evaluate(t, k))
                poly = np.polynomial.polynomial
                want = [poly.polyval((clamped - bounds[i]) / T, poly.polyder(traj.coefficients[i][:, d], k)) / T ** k
                        for d in range(3)]
                np.testing.assert_allclose(got[k], want, rtol=1e-9, atol=1e-9)

"""Minimum-snap piecewise polynomials through waypoints, and their time allocation under limits.

Reference: D. Mellinger, V. Kumar, "Minimum Snap Trajectory Generation and Control for Quadrotors",
ICRA 2011 (the QP); C. Richter, A. Bry, N. Roy, "Polynomial Trajectory Planning for Aggressive Quadrotor
Flight in Dense Indoor Environments", ISRR 2013 (time scaling of a polynomial trajectory).

Each segment i of duration T_i is a polynomial of degree 7 in normalised time s = t / T_i (eight
coefficients per axis; normalising keeps the system well conditioned whatever the durations). The
trajectory minimises J = sum over segments of the integral of |d^4 p / dt^4|^2 dt subject to: every
waypoint passed at its segment boundary; velocity, acceleration and jerk given at the start (the state
the quad is in) and zero at the end; velocity, acceleration and jerk continuous at every interior
waypoint. It is the equality-constrained QP min c'Qc s.t. Ac = b, solved exactly through its KKT
system (one LU factorisation for the three axes, sparse for many legs). The optimum is continuous to the
sixth derivative at interior waypoints (the Euler-Lagrange condition of J; tests/test_minsnap.py measures
it).

Time allocation: durations start from the trapezoidal time of each leg at `v_max`, `a_max`; then all
durations are scaled by one factor k (time scaling: velocity / k, acceleration / k^2, the shape kept)
until the sampled speed and acceleration are within the limits.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from functools import cached_property, lru_cache

import numpy as np
from scipy import sparse
from scipy.sparse.linalg import MatrixRankWarning, spsolve

DEGREE = 7
N_COEF = DEGREE + 1
CONTINUOUS = 3          # derivatives constrained continuous at interior waypoints (the optimum is C6)
SPARSE_LEGS = 15        # legs from which the KKT system is solved sparse (min_snap)


# k! / (k - order)!, the factor d^order/ds^order brings down from s^k (0 where k < order)
_FALLING = tuple(tuple(math.factorial(k) / math.factorial(k - order) if k >= order else 0.0 for k in range(N_COEF))
                 for order in range(N_COEF))


_FALLING_ROWS = tuple(np.array(f) for f in _FALLING)
_POWERS = tuple(np.maximum(np.arange(N_COEF) - order, 0) for order in range(N_COEF))


def _row(order: int, powers: list[float]) -> np.ndarray:
    """d^order/ds^order of (1, s, s^2, ..., s^7), given the powers [s^0, s^1, ..., s^7]."""
    falling = _FALLING[order]
    return np.array([0.0] * order + [falling[k] * powers[k - order] for k in range(order, N_COEF)])


def _derivative_row(order: int, s: float) -> np.ndarray:
    """d^order/ds^order of (1, s, s^2, ..., s^7) at s: the row that picks a coefficient vector's value."""
    return _row(order, [s ** m for m in range(N_COEF)])


def _derivative_rows(orders: int, s: float) -> list[np.ndarray]:
    """[_derivative_row(k, s) for k in range(orders)], the powers of s taken once."""
    powers = [s ** m for m in range(N_COEF)]
    return [_row(order, powers) for order in range(orders)]


def _basis(order: int, s: np.ndarray) -> np.ndarray:
    """`_derivative_row` at many s: (len(s), 8)."""
    return _FALLING_ROWS[order] * np.asarray(s, dtype=float)[:, None] ** _POWERS[order]


@lru_cache(maxsize=1)
def _snap_cost_unit() -> np.ndarray:
    """The integral over s in [0, 1] of (d^4/ds^4 p)^2 as a quadratic form in the coefficients."""
    q = np.zeros((N_COEF, N_COEF))
    for j in range(4, N_COEF):
        for k in range(4, N_COEF):
            fj = math.factorial(j) / math.factorial(j - 4)
            fk = math.factorial(k) / math.factorial(k - 4)
            q[j, k] = fj * fk / (j + k - 7)
    q.setflags(write=False)
    return q


@dataclass(frozen=True)
class PiecewisePolynomial:
    """Segments' coefficients (M, 8, D) in normalised time and their durations (M,), from t = 0."""

    coefficients: np.ndarray
    durations: np.ndarray

    @property
    def duration(self) -> float:
        return float(self.durations.sum())

    @cached_property
    def _bounds(self) -> tuple[np.ndarray, float]:
        """The segments' start times and the end, (M + 1,), and the end as a float (asked every tick)."""
        bounds = np.concatenate([[0.0], np.cumsum(self.durations)])
        return bounds, float(bounds[-1])

    def evaluate(self, t: float, order: int = 0) -> np.ndarray:
        """The `order`-th time derivative at time t (clamped to [0, duration])."""
        i, s, T = self._segment(t)
        return (_derivative_row(order, s) @ self.coefficients[i]) / T ** order

    def derivatives(self, t: float, orders: int = 3) -> list[np.ndarray]:
        """[evaluate(t, k) for k in range(orders)], the segment found once."""
        i, s, T = self._segment(t)
        c = self.coefficients[i]
        return [(row @ c) / T ** k for k, row in enumerate(_derivative_rows(orders, s))]

    def _segment(self, t: float) -> tuple[int, float, float]:
        """The segment holding time t (clamped to [0, duration]), t in its normalised time and its duration."""
        bounds, end = self._bounds
        t = min(max(float(t), 0.0), end)
        i = min(int(np.searchsorted(bounds, t, side="right")) - 1, len(self.durations) - 1)
        T = float(self.durations[i])
        return i, (t - bounds[i]) / T, T

    def sample(self, n_per_segment: int = 20, order: int = 0) -> np.ndarray:
        """The derivative at n evenly spaced points per segment, and at the end: (M * n + 1, D)."""
        s = np.arange(n_per_segment) / n_per_segment
        basis = _basis(order, s)                                            # (n, 8)
        out = [basis @ c / T ** order for c, T in zip(self.coefficients, self.durations, strict=True)]
        out.append(self.evaluate(self.duration, order)[None])
        return np.concatenate(out)

    def at(self, times, order: int = 0) -> np.ndarray:
        """The derivative at many times (clamped to [0, duration]): (len(times), D)."""
        bounds = self._bounds[0]
        t = np.clip(np.asarray(times, dtype=float), 0.0, bounds[-1])
        seg = np.minimum(np.searchsorted(bounds, t, side="right") - 1, len(self.durations) - 1)
        T = self.durations[seg]
        basis = _basis(order, (t - bounds[seg]) / T)
        return np.einsum("nk,nkd->nd", basis, self.coefficients[seg]) / (T ** order)[:, None]

    def snap_cost(self) -> float:
        """J = the integral of |snap|^2 over the trajectory."""
        q = _snap_cost_unit()
        return float(sum(np.einsum("kd,kl,ld->", c, q, c) / T ** 7 for c, T in zip(self.coefficients, self.durations,
                                                                                   strict=True)))


def min_snap(waypoints, durations, start_derivatives=None) -> PiecewisePolynomial:
    """The minimum-snap trajectory through `waypoints` (M + 1, D) with segment `durations` (M,).

    `start_derivatives` (3, D): velocity, acceleration and jerk at the start (default zero); the end is
    at rest (velocity, acceleration and jerk zero)."""
    w = np.asarray(waypoints, dtype=float)
    T = np.asarray(durations, dtype=float)
    m, dims = len(T), w.shape[1]
    if len(w) != m + 1 or m < 1 or not (T > 0).all():
        raise ValueError("need M >= 1 positive durations for M + 1 waypoints")
    start = np.zeros((3, dims)) if start_derivatives is None else np.asarray(start_derivatives, dtype=float)
    n = N_COEF * m
    rows, rhs = [], []

    def constrain(seg: int, order: int, s: float, value) -> None:
        row = np.zeros(n)
        row[seg * N_COEF:(seg + 1) * N_COEF] = _derivative_row(order, s) / T[seg] ** order
        rows.append(row)
        rhs.append(value)

    for i in range(m):                                    # the waypoints
        constrain(i, 0, 0.0, w[i])
        constrain(i, 0, 1.0, w[i + 1])
    for order in range(1, 4):                             # the ends
        constrain(0, order, 0.0, start[order - 1])
        constrain(m - 1, order, 1.0, np.zeros(dims))
    for i in range(m - 1):                                # continuity at interior waypoints
        for order in range(1, CONTINUOUS + 1):
            row = np.zeros(n)
            row[i * N_COEF:(i + 1) * N_COEF] = _derivative_row(order, 1.0) / T[i] ** order
            row[(i + 1) * N_COEF:(i + 2) * N_COEF] = -_derivative_row(order, 0.0) / T[i + 1] ** order
            rows.append(row)
            rhs.append(np.zeros(dims))
    a, b = np.array(rows), np.array(rhs)
    rhs = np.concatenate([np.zeros((n, dims)), b])
    # The constraints are independent, so the KKT matrix is regular (LU, not least squares; should it be
    # singular after all: least squares). It is sparse, each leg's coefficients meeting only its neighbours':
    # from SPARSE_LEGS legs on a sparse LU (O(M)) is the faster, 3 ms a solve at a dodge route's 60 legs
    # against 35 ms dense (O(M^3)); below, building the sparse matrix costs more (1 ms against 0.1-0.7 ms).
    if m < SPARSE_LEGS:
        q = np.zeros((n, n))
        for i in range(m):
            q[i * N_COEF:(i + 1) * N_COEF, i * N_COEF:(i + 1) * N_COEF] = _snap_cost_unit() / T[i] ** 7
        kkt = np.block([[2.0 * q, a.T], [a, np.zeros((len(a), len(a)))]])
        try:
            solution = np.linalg.solve(kkt, rhs)
        except np.linalg.LinAlgError:
            solution = np.linalg.lstsq(kkt, rhs, rcond=None)[0]
    else:
        a = sparse.csr_array(a)
        q = sparse.block_diag([_snap_cost_unit() / t ** 7 for t in T], format="csr")
        kkt = sparse.block_array([[2.0 * q, a.T], [a, None]], format="csc")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", MatrixRankWarning)
            solution = np.asarray(spsolve(kkt, rhs)).reshape(len(rhs), dims)
        if not np.all(np.isfinite(solution)):
            solution = np.linalg.lstsq(kkt.toarray(), rhs, rcond=None)[0]
    return PiecewisePolynomial(solution[:n].reshape(m, N_COEF, dims), T.copy())


def leg_times(waypoints, v_max: float, a_max: float) -> np.ndarray:
    """A first guess of each leg's time: its length at `v_max`, the first and last legs with the ramp to
    and from rest at `a_max` (v_max / 2 a_max each) and at least the time to cover them from rest (the
    interior legs are flown through, not from rest)."""
    d = np.linalg.norm(np.diff(np.asarray(waypoints, dtype=float), axis=0), axis=1)
    t = d / v_max
    t[0] = max(t[0] + v_max / (2.0 * a_max), math.sqrt(d[0] / a_max))
    t[-1] = max(t[-1] + v_max / (2.0 * a_max), math.sqrt(d[-1] / a_max))
    return t


def allocate(waypoints, v_max: float, a_max: float, start_derivatives=None, samples: int = 24,
             rounds: int = 8) -> PiecewisePolynomial:
    """A minimum-snap trajectory through the waypoints whose sampled speed and acceleration stay within
    `v_max` and `a_max`, and reach one of them: durations from `leg_times`, scaled together by the worst
    ratio k = max(v / v_max, sqrt(a / a_max)) (time scaling: velocity / k, acceleration / k^2) until k is
    within 2 % of 1 from below (a start velocity does not scale, so it may take a few rounds); the
    last trajectory within the limits is returned."""
    T = np.maximum(leg_times(waypoints, v_max, a_max), 1e-3)
    traj, ok = min_snap(waypoints, T, start_derivatives), None
    for _ in range(rounds):
        v = np.linalg.norm(traj.sample(samples, 1), axis=1).max()
        a = np.linalg.norm(traj.sample(samples, 2), axis=1).max()
        k = max(v / v_max, math.sqrt(a / a_max))
        if k <= 1.0:
            ok = traj
            if k >= 0.98:
                break
        T = T * k * 1.01
        traj = min_snap(waypoints, T, start_derivatives)
    return ok if ok is not None else traj

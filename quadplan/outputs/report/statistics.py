"""The report's statistics, chosen for small samples of binary and skewed outcomes; each from scipy.

- success rates with Wilson score intervals (`binomtest(k, n).proportion_ci(method="wilson")`; sane at
  0 % and 100 %, unlike the normal interval) where the episodes are independent;
- medians with percentile-bootstrap intervals (`scipy.stats.bootstrap`) from a fixed seed (times to goal
  are skewed, and the same episodes must give the same summary);
- pooled rows respect what is independent: the gust trials (seeds) of one world are not independent
  worlds, so rates and medians pooled over several worlds get a stratified bootstrap over worlds (strata:
  the families; a world resampled with all its trials; `resampling_units`), as `rliable` does;
- paired comparisons over the independent units (worlds): the exact sign test (McNemar when each world
  is one pair) and the Wilcoxon signed-rank test.
No interval and no test is computed from fewer than MIN_N (3) values.
"""

from __future__ import annotations

import math
import os
import re

import numpy as np

os.environ.setdefault("MUJOCO_GL", "disable")


CONFIDENCE = 0.95
BOOTSTRAP_SAMPLES = 4000
BOOTSTRAP_SEED = 0

# ------------------------------------------------------------------------------------------- statistics

MIN_N = 3
"""No interval and no test on fewer values than this: the cell prints `–` and its n."""


def wilson_interval(k: int, n: int, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """Wilson score interval for k successes in n trials (no continuity correction), from
    `scipy.stats.binomtest(k, n).proportion_ci(method="wilson")`; NaNs for n = 0."""
    from scipy.stats import binomtest

    if n <= 0:
        return (math.nan, math.nan)
    ci = binomtest(int(k), int(n)).proportion_ci(confidence_level=confidence, method="wilson")
    return (float(ci.low), float(ci.high))


def mcnemar_exact(b: int, c: int) -> float:
    """Two-sided exact McNemar p-value from the discordant counts b and c: under the null each
    discordant pair goes either way with probability 1/2, so it is `binomtest(b, b + c, 0.5)`; 1 when
    there is no discordant pair. (The same test on worlds that favour either side is the sign test.)"""
    from scipy.stats import binomtest

    if b + c == 0:
        return 1.0
    return float(binomtest(int(b), int(b + c), 0.5).pvalue)


def bootstrap_median_ci(values, confidence: float = CONFIDENCE, samples: int = BOOTSTRAP_SAMPLES,
                        seed: int = BOOTSTRAP_SEED) -> tuple[float, float]:
    """Percentile-bootstrap interval of the median (`scipy.stats.bootstrap`, method "percentile", a
    seeded generator: the same values give the same interval). NaNs if empty; the value itself for one."""
    from scipy.stats import bootstrap

    x = np.asarray([v for v in values if v is not None and np.isfinite(v)], dtype=float)
    if len(x) == 0:
        return (math.nan, math.nan)
    if len(x) == 1:
        return (float(x[0]), float(x[0]))
    res = bootstrap((x,), np.median, confidence_level=confidence, n_resamples=samples, method="percentile",
                    rng=np.random.default_rng(seed), vectorized=True)
    return (float(res.confidence_interval.low), float(res.confidence_interval.high))


def resampling_units(recs: list[dict]) -> list[list[list[dict]]]:
    """The independent units of a set of episodes, by stratum, for the stratified bootstrap and the
    tests pooled by world. Strata are the families; within a family the unit is the world (scenario),
    with all its trials together, since the gust trials of one world are not independent worlds. A
    family of a single world (a built-in or file scenario) has nothing but its trials to resample: there
    each trial is a unit. The report calls this on one condition's episodes at a time; given several
    conditions, a world's episodes under all of them stay one unit (they are not independent worlds)."""
    fams: dict[str, dict[str, list]] = {}
    for r in recs:
        fams.setdefault(r["family"], {}).setdefault(r["scenario"], []).append(r)
    strata = []
    for fam in sorted(fams, key=natural_key):
        worlds = fams[fam]
        if len(worlds) == 1:
            strata.append([[r] for r in next(iter(worlds.values()))])
        else:
            strata.append([worlds[w] for w in sorted(worlds, key=natural_key)])
    return strata


def stratified_bootstrap_ci(strata: list[list], statistic, confidence: float = CONFIDENCE,
                            samples: int = BOOTSTRAP_SAMPLES, seed: int = BOOTSTRAP_SEED) -> tuple[float, float]:
    """Percentile interval of a statistic from a bootstrap that resamples the units of every stratum
    with replacement within that stratum (the stratified bootstrap `rliable` uses for benchmark
    aggregates), drawn by `scipy.stats.bootstrap` on the units' indices, one sample per stratum. A
    stratum of one unit is held fixed.

    `statistic(weights)` gets, for a batch of resamples, how often each unit (in the order of
    `[u for s in strata for u in s]`) was drawn, shape (B, U), and returns shape (B,); it may return NaN
    (e.g. a median time of a resample without a success): such resamples are left out. NaNs when no
    stratum has two units."""
    from scipy.stats import bootstrap

    sizes = [len(s) for s in strata]
    offsets = np.concatenate([[0], np.cumsum(sizes)])[:-1].astype(int)
    n_units = int(sum(sizes))
    varying = [j for j, n in enumerate(sizes) if n >= 2]
    if not varying:
        return (math.nan, math.nan)
    base = np.zeros(n_units)
    for j, n in enumerate(sizes):
        if n == 1:
            base[offsets[j]] = 1.0

    def stat(*idx, axis=-1):
        idx = [np.asarray(ix) for ix in idx]
        batch = idx[0].shape[:-1]
        w = np.broadcast_to(base, (*batch, n_units)).reshape(-1, n_units).copy()
        b = w.shape[0]
        for j, ix in zip(varying, idx, strict=True):
            # How often each unit of stratum j was drawn in each resample: one bincount over
            # (resample, unit) pairs, the same integer counts np.add.at gives, far faster.
            flat = ix.reshape(b, -1).astype(int) + sizes[j] * np.arange(b)[:, None]
            w[:, offsets[j]:offsets[j] + sizes[j]] += np.bincount(flat.ravel(), minlength=b * sizes[j]).reshape(
                b, sizes[j])
        return np.asarray(statistic(w), dtype=float).reshape(batch)

    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a degenerate (constant) distribution is a fine answer here
        res = bootstrap(tuple(np.arange(sizes[j]) for j in varying), stat, confidence_level=confidence,
                        n_resamples=samples, method="percentile", rng=np.random.default_rng(seed),
                        vectorized=True)
    dist = np.asarray(res.bootstrap_distribution, dtype=float)
    dist = dist[np.isfinite(dist)]
    if len(dist) == 0:
        return (math.nan, math.nan)
    alpha = (1 - confidence) / 2
    lo, hi = np.quantile(dist, [alpha, 1 - alpha])
    return (float(lo), float(hi))


def weighted_median(values, weights) -> np.ndarray:
    """The median of each row's multiset in which values[i] occurs weights[:, i] times (integer
    weights): what `np.median` of the repeated values gives, for every row at once; NaN for an empty row."""
    v = np.asarray(values, dtype=float)
    w = np.atleast_2d(np.asarray(weights, dtype=float))
    if v.size == 0:
        return np.full(w.shape[0], math.nan)
    order = np.argsort(v, kind="stable")
    v, w = v[order], w[:, order]
    cum = np.cumsum(w, axis=1)
    total = cum[:, -1]
    out = np.full(w.shape[0], math.nan)
    ok = total > 0
    lo_pos, hi_pos = (total[ok] - 1) // 2, total[ok] // 2
    c = cum[ok]
    lo = (c <= lo_pos[:, None]).sum(axis=1)  # the first sorted value whose cumulative count passes the position
    hi = (c <= hi_pos[:, None]).sum(axis=1)
    out[ok] = (v[lo] + v[hi]) / 2
    return out


def wilcoxon_paired(a, b) -> tuple[int, float, float]:
    """(n, median of a − b, two-sided Wilcoxon signed-rank p); p is NaN when it is undefined (no pairs,
    or every difference zero)."""
    from scipy.stats import wilcoxon

    d = np.asarray(a, dtype=float) - np.asarray(b, dtype=float)
    d = d[np.isfinite(d)]
    if len(d) == 0:
        return (0, math.nan, math.nan)
    med = float(np.median(d))
    if not np.any(d != 0):
        return (len(d), med, math.nan)
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # scipy warns on ties / small n and then uses a normal approx.
        p = float(wilcoxon(d).pvalue)
    return (len(d), med, p)


_NUM = re.compile(r"(\d+)")


def natural_key(text: str):
    """`crossing:2` before `crossing:10`."""
    return [int(t) if t.isdigit() else t for t in _NUM.split(str(text))]

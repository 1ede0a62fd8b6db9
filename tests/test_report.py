"""quadplan.report: the statistics against scipy on known inputs, the flattened table, the summary's
paired counts, and regeneration of a sweep directory on its own (also without the cell map)."""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest
from scipy.stats import binomtest, wilcoxon

from quadplan import report
from quadplan.bench import EPISODES


@pytest.mark.parametrize("k, n", [(0, 1), (0, 5), (1, 5), (5, 5), (3, 7), (17, 40), (99, 100), (500, 1000)])
def test_wilson_matches_scipy(k, n):
    ci = binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
    assert report.wilson_interval(k, n) == pytest.approx((ci.low, ci.high), abs=1e-12)
    ci90 = binomtest(k, n).proportion_ci(confidence_level=0.9, method="wilson")
    assert report.wilson_interval(k, n, 0.9) == pytest.approx((ci90.low, ci90.high), abs=1e-12)


def test_wilson_empty_is_nan():
    assert all(math.isnan(x) for x in report.wilson_interval(0, 0))


@pytest.mark.parametrize("b, c", [(0, 0), (0, 1), (1, 0), (3, 3), (0, 6), (2, 9), (10, 4), (25, 40), (1, 60)])
def test_mcnemar_exact_matches_binomtest(b, c):
    expected = 1.0 if b + c == 0 else binomtest(b, b + c, 0.5).pvalue
    assert report.mcnemar_exact(b, c) == pytest.approx(expected, rel=1e-12, abs=1e-15)


def test_bootstrap_median_ci_contains_the_median_and_is_seeded():
    rng = np.random.default_rng(7)
    for n in (2, 5, 12, 40):
        x = rng.lognormal(2.0, 0.4, size=n)
        lo, hi = report.bootstrap_median_ci(x)
        assert lo <= np.median(x) <= hi and lo >= x.min() and hi <= x.max()
        assert report.bootstrap_median_ci(x) == (lo, hi)  # same seed, same interval
    x = rng.normal(10, 2, size=30)
    assert report.bootstrap_median_ci(x, seed=1) != report.bootstrap_median_ci(x, seed=2)
    wide, narrow = report.bootstrap_median_ci(x, 0.99), report.bootstrap_median_ci(x, 0.5)
    assert wide[0] <= narrow[0] and narrow[1] <= wide[1]
    assert report.bootstrap_median_ci([3.0]) == (3.0, 3.0)
    assert all(math.isnan(v) for v in report.bootstrap_median_ci([]))


def test_wilcoxon_paired_matches_scipy():
    a = np.array([10.1, 11.3, 9.8, 12.0, 10.6, 13.2, 9.9])
    b = np.array([10.0, 10.2, 10.4, 11.1, 10.0, 12.0, 10.0])
    n, med, p = report.wilcoxon_paired(a, b)
    assert n == 7 and med == pytest.approx(np.median(a - b)) and p == pytest.approx(wilcoxon(a - b).pvalue)
    assert math.isnan(report.wilcoxon_paired([1.0, 2.0], [1.0, 2.0])[2])  # no difference: undefined
    assert report.wilcoxon_paired([], [])[0] == 0


def record(planner, scenario, seed, status, t=None, family=None, **kw):
    rec = {"scenario": scenario, "planner": planner, "seed": seed, "status": status,
           "time_to_goal": t if status == "success" else None, "sim_time": t or 20.0,
           "path_length": 12.0, "optimal_length": 10.0, "min_clearance": 0.4, "min_clearance_static": 0.4,
           "min_clearance_dynamic": None, "collisions": int(status == "collision"),
           "first_collision": ({"time": 3.0, "position": [2.0, 2.5], "obstacle": "p1"}
                               if status == "collision" else None),
           "planner_tick_mean_ms": 0.1, "planner_tick_p95_ms": 0.2, "control_effort": 80.0, "wall_time": 0.5,
           "real_time_factor": 40.0, "error": "ValueError: x" if status == "error" else None,
           "final_position": [1.0, 2.0, 1.0], "config": {"planner_rate": 20.0, "gust_std": 0.05},
           "family": family or scenario.partition(":")[0], "trajectory": None}
    rec.update(kw)
    return rec


def test_flatten_names_every_nested_field():
    row = report.flatten(record("fcd", "crossing:3", 1, "collision"))
    assert (row["first_collision_time"], row["first_collision_x"], row["first_collision_y"],
            row["first_collision_obstacle"]) == (3.0, 2.0, 2.5, "p1")
    assert row["final_position_z"] == 1.0 and row["config_planner_rate"] == 20.0
    assert "first_collision" not in row and "config" not in row
    empty = report.flatten(record("fcd", "empty", 0, "success", 9.0))
    assert empty["first_collision_x"] is None and empty["first_collision_obstacle"] is None


def synthetic() -> list[dict]:
    """fcdapf vs astar on 10 crossing worlds: astar succeeds alone on 1, fcdapf alone on 6, both on 3;
    where both succeed astar is 1 s slower."""
    recs = []
    outcome = ["both"] * 3 + ["ref"] * 6 + ["astar"]
    for s, o in enumerate(outcome):
        ref_ok, a_ok = o in ("both", "ref"), o in ("both", "astar")
        recs.append(record("fcdapf", f"crossing:{s}", s, "success" if ref_ok else "collision", 10.0 + s))
        recs.append(record("astar", f"crossing:{s}", s, "success" if a_ok else "timeout", 11.0 + s))
    recs.append(record("astar", "paper-static", 0, "error"))
    return recs


def test_paired_counts_and_tests():
    pairs = report.paired(synthetic())
    c = pairs[("crossing", "astar")]
    assert (c["pairs"], c["both"], c["only_planner"], c["only_reference"], c["neither"]) == (10, 3, 1, 6, 0)
    assert c["mcnemar_p"] == pytest.approx(binomtest(1, 7, 0.5).pvalue)
    assert c["time_n"] == 3 and c["time_median_diff"] == pytest.approx(1.0)
    assert ("paper-static", "astar") not in pairs  # fcdapf did not run it: no pair


def test_summary_markdown_states_n_and_intervals():
    md = report.summary_markdown(synthetic())
    lo, hi = report.wilson_interval(4, 10)
    assert f"| crossing | astar | 10 | 4/10 (40 %) [{100 * lo:.0f}, {100 * hi:.0f}] % |" in md
    assert f"| crossing | astar | 10 | 3 | 1 | 6 | 0 | {binomtest(1, 7).pvalue:.3f} | 3 | +1.00 |" in md
    assert "## Errors" in md and "ValueError: x" in md and "How to read" in md
    assert "| all | astar | 11 |" in md


def test_report_regenerates_a_directory_standalone(tmp_path, monkeypatch, capsys):
    out = tmp_path / "sweep"
    out.mkdir()
    recs = synthetic()
    # one torn line at the end, as a killed sweep leaves it
    text = "".join(json.dumps(r) + "\n" for r in recs) + json.dumps(recs[0])[:30]
    (out / EPISODES).write_text(text)
    monkeypatch.setattr(report, "static_cell_map", lambda scenario: None)  # degrade: no cells module
    assert report.main([str(out)]) == 0
    df = pd.read_csv(out / "episodes.csv")
    assert len(df) == len(recs) and list(df.columns[:4]) == ["scenario", "planner", "seed", "family"]
    assert df.scenario.tolist()[:3] == ["crossing:0", "crossing:0", "crossing:1"]  # natural order
    assert len(pd.read_parquet(out / "episodes.parquet")) == len(recs)
    assert "## Paired comparison with fcdapf" in (out / "summary.md").read_text()
    pngs = {p.name for p in (out / "plots").iterdir()}
    assert {"success_rate.png", "time_to_goal.png", "trajectory_crossing-0.png",
            "trajectory_paper-static.png"} <= pngs
    assert report.main([str(tmp_path / "nothing")]) == 2
    assert capsys.readouterr().err.startswith("error: ")

"""quadplan.outputs.report: the statistics against pinned textbook values and scipy, the units pooled by world,
the flattened table, the summary's headline, arithmetic, n < 3 rule and paired counts, and regeneration
of a sweep directory on its own (also without the cell map)."""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest
from scipy.stats import binomtest, wilcoxon

from quadplan.outputs import report
from quadplan.sweeps.bench import EPISODES


@pytest.mark.parametrize("k, n", [(0, 1), (0, 5), (1, 5), (5, 5), (3, 7), (17, 40), (99, 100), (500, 1000)])
def test_wilson_matches_scipy(k, n):
    ci = binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
    assert report.wilson_interval(k, n) == pytest.approx((ci.low, ci.high), abs=1e-12)
    ci90 = binomtest(k, n).proportion_ci(confidence_level=0.9, method="wilson")
    assert report.wilson_interval(k, n, 0.9) == pytest.approx((ci90.low, ci90.high), abs=1e-12)


# Independent values: the Wilson score interval from the textbook formula (Wilson 1927, z = 1.959964,
# evaluated apart from scipy), and exact McNemar p-values from the binomial sum by hand:
# (1, 6): 2 · (C(7,0) + C(7,1)) / 2^7 = 16/128; (2, 9): 2 · (1 + 11 + 55) / 2^11 = 134/2048.
@pytest.mark.parametrize("k, n, low, high", [(7, 10, 0.3968, 0.8922), (4, 10, 0.1682, 0.6873),
                                             (0, 5, 0.0, 0.4345), (5, 5, 0.5655, 1.0), (3, 5, 0.2307, 0.8824)])
def test_wilson_pinned_values(k, n, low, high):
    assert report.wilson_interval(k, n) == pytest.approx((low, high), abs=5e-5)


@pytest.mark.parametrize("b, c, p", [(1, 6, 0.125), (6, 1, 0.125), (0, 6, 2 / 64), (2, 9, 134 / 2048),
                                     (0, 0, 1.0), (3, 3, 1.0)])
def test_mcnemar_pinned_values(b, c, p):
    assert report.mcnemar_exact(b, c) == pytest.approx(p, rel=1e-12)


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


def test_weighted_median_is_the_median_of_the_repeated_values():
    rng = np.random.default_rng(3)
    for _ in range(200):
        v = rng.integers(0, 20, size=rng.integers(1, 8)).astype(float)
        w = rng.integers(0, 3, size=(4, len(v)))
        expected = [np.median(np.repeat(v, row)) if row.sum() else math.nan for row in w]
        assert np.allclose(report.weighted_median(v, w), expected, equal_nan=True)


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
    c = pairs[("oracle", "crossing", "astar")]
    assert (c["pairs"], c["both"], c["only_planner"], c["only_reference"], c["neither"]) == (10, 3, 1, 6, 0)
    assert c["mcnemar_p"] == pytest.approx(binomtest(1, 7, 0.5).pvalue)
    assert c["time_n"] == 3 and c["time_median_diff"] == pytest.approx(1.0)
    assert ("oracle", "paper-static", "astar") not in pairs  # fcdapf did not run it: no pair


def test_summary_markdown_states_n_and_intervals():
    md = report.summary_markdown(synthetic())
    # Wilson 4/10 = [0.1682, 0.6873] (pinned above); McNemar (1, 6) = 0.125; each world ran once, so the
    # sign test over worlds is McNemar's.
    assert "| crossing | astar | 10 | 10 | 4/10 (40 %) [17, 69] % |" in md
    assert "| crossing | astar | 10 | 10 | 3 | 1 | 6 | 0 | 1/6 | 0.125 | 3 | +1.00 | 0.250 |" in md
    assert "## Errors" in md and "ValueError: x" in md and "How to read" in md
    assert "| all | astar | 11 | 11 |" in md
    # Zero-everywhere statuses are left out, the rest stay.
    header = next(line for line in md.splitlines() if line.startswith("| family | planner | N |"))
    assert header == "| family | planner | N | worlds | success [95 % CI] | collision | timeout | error |"
    assert "take-off (≈ 1.2 s" in md


def generated_sweep() -> list[dict]:
    """3 planners × (1 fixed world × 5 trials + 4 crossing worlds × 1 + 2 dense worlds × 1)."""
    recs = []
    for p, t0 in (("fcdapf", 12.0), ("astar", 10.0), ("straight", 8.0)):
        for seed in range(5):
            recs.append(record(p, "paper-dynamic", seed, "success" if p != "straight" else "collision", t0 + seed))
        for w in range(4):
            ok = p == "astar" or (p == "fcdapf" and w < 3)
            recs.append(record(p, f"crossing:{w}", w, "success" if ok else "collision", t0 + w))
        for w in range(2):
            recs.append(record(p, f"dense:{w}", w, "success" if p != "straight" else "stuck", t0 + 4 + w))
    return recs


def test_headline_pools_the_generated_families_first():
    md = report.summary_markdown(generated_sweep())
    assert md.index("## Headline") < md.index("## How to read") < md.index("## Outcomes")
    head = md[md.index("## Headline"):md.index("## How to read")]
    assert "crossing, dense" in head
    # astar: 6/6 generated worlds (the fixed world's 5 trials are not in the headline); every world
    # succeeded, so the interval is Wilson's on the 6 worlds, [0.6097, 1] by the textbook formula.
    rows = {line.split(" | ")[0].strip("| "): line for line in head.splitlines() if line.startswith("| ")}
    assert rows["astar"].startswith("| astar | 6 | 6 | 6/6 (100 %) [61, 100] %ʷ | ")
    # fcdapf: 5 of 6 worlds; times 12, 13, 14 (crossing) and 16, 17 (dense): the median is 14.00.
    assert rows["fcdapf"].startswith("| fcdapf | 6 | 6 | 5/6 (83 %) [")
    assert "| 14.00 [" in rows["fcdapf"] and rows["fcdapf"].endswith("| 5 | 1.200 | reference |")
    # vs fcdapf over the 6 generated worlds: astar better on 1 (crossing:3), worse on none: p = 1.
    assert rows["astar"].endswith("| 1/0 (1.000) |")
    # straight fails on all 6 generated worlds, fcdapf succeeds on 5: the sign test 0/5, p = 2/32.
    assert rows["straight"].startswith("| straight | 6 | 6 | 0/6 (0 %) [0, 39] %ʷ | – |")
    assert rows["straight"].endswith("| 0/5 (0.062) |")
    # The arithmetic of the header: worlds × trials.
    assert md.splitlines()[2].startswith(
        "33 episodes = 3 planners × (1 fixed world × 5 trials + 6 generated worlds × 1 trial), in 3 families")
    # The generated pool also has its rows in the detail tables, between the families and `all`.
    assert "| generated | astar | 6 | 6 |" in md and "| all | astar | 11 | 7 |" in md


def test_fewer_than_three_values_get_no_interval_and_no_test():
    recs = [record("fcdapf", "tiny", 0, "success", 19.3), record("fcdapf", "tiny", 1, "collision"),
            record("astar", "tiny", 0, "success", 18.0), record("astar", "tiny", 1, "success", 18.5)]
    md = report.summary_markdown(recs)
    assert "| tiny | fcdapf | 2 | 1 | 1/2 (50 %) [–] |" in md
    assert "19.30 [–, n = 1]" in md and "19.30 [19.30" not in md
    assert "| tiny | astar | 2 | 2 | 1 | 1 | 0 | 0 | 1/0 | – | 1 | -1.30 | – |" in md
    c = report.paired(recs)[("oracle", "tiny", "astar")]
    assert math.isnan(c["mcnemar_p"]) and math.isnan(c["wilcoxon_p"])
    s = report.cell_stats([r for r in recs if r["planner"] == "astar"])
    assert all(math.isnan(v) for v in (*s["success_ci"], *s["time_ci"]))


def test_trials_of_one_world_are_not_independent_worlds():
    # 10 worlds × 5 trials, every trial of a world alike: 4 worlds succeed. Treated as 50 independent
    # episodes the interval would be Wilson's 20/50 = [0.276, 0.538]; over the 10 worlds it must be about
    # as wide as for 4/10 (a binomial SD of 0.155 around 0.4).
    recs = [record("fcdapf", f"crossing:{w}", s, "success" if w < 4 else "collision", 10.0 + w)
            for w in range(10) for s in range(5)]
    strata = report.resampling_units(recs)
    assert len(strata) == 1 and len(strata[0]) == 10 and all(len(u) == 5 for u in strata[0])
    lo, hi, how = report.success_interval(recs)
    assert how == "bootstrap" and lo <= 0.2 and hi >= 0.6
    assert report.success_interval(recs) == (lo, hi, how)  # seeded
    # A fixed world's trials are its units; a generated world is one unit with all its trials.
    mixed = report.resampling_units(generated_sweep()[:11])  # strata: crossing, dense, paper-dynamic
    assert [len(s) for s in mixed] == [4, 2, 5] and all(len(u) == 1 for s in mixed for u in s)
    # Paired by world: 10 worlds with 5 pairs each count as 10 units, not 50.
    other = [dict(r, planner="astar", status="success") for r in recs]
    c = report.paired(recs + other)[("oracle", "crossing", "astar")]
    assert (c["pairs"], c["units"], c["units_better"], c["units_worse"]) == (50, 10, 6, 0)
    assert c["mcnemar_p"] == pytest.approx(2 / 64)  # the sign test: 6 of 6 worlds favour astar


def test_labels_are_readable_and_escaped():
    recs = [record("fcdapf[k_rd=3,rules=mamdani]", f"crossing:{w}", w, "success", 10.0) for w in range(3)]
    recs += [record("odd|name", f"crossing:{w}", w, "success", 11.0) for w in range(3)]
    md = report.summary_markdown(recs)
    assert "| crossing | fcdapf[k_rd=3,rules=mamdani] | 3 |" in md and "| crossing | odd\\|name | 3 |" in md
    assert report.plot_label("fcdapf[k_rd=3,rules=mamdani]") == "fcdapf\n[k_rd=3,rules=mamdani]"
    assert report.plot_label("fcdapf[k_rd=3,rules=mamdani,alpha=0.5]") == "fcdapf\n[k_rd=3,rules=mamdani,\n alpha=0.5]"
    assert report.plot_label("astar") == "astar" and report.plot_label("mine[speed=1.5]") == "mine[speed=1.5]"


def test_design_line_when_planners_ran_different_worlds_and_no_generated_family():
    recs = [record("fcdapf", "paper-static", s, "success", 10.0) for s in range(3)]
    recs += [record("astar", "paper-static", 0, "success", 9.0)]
    line = report.design_line(recs)
    assert line.startswith("4 episodes of 2 planners on 1 world in 1 family; the planners did not all run")
    md = report.summary_markdown(recs)
    assert "This sweep ran no generated family: the headline pools every scenario it ran." in md
    assert "| fcdapf | 1 | 3 | 3/3 (100 %) [44, 100] % |" in md  # Wilson 3/3 = [0.4385, 1]


def test_mover_tracks_draw_one_period():
    from types import SimpleNamespace as NS

    from quadplan.worlds.scenario import Motion

    loop1 = NS(position=(1.0, 1.0), motion=Motion(kind="waypoints", speed=1.0, points=((4.0, 5.0),), mode="loop"))
    ping = NS(position=(0.0, 0.0), motion=Motion(kind="waypoints", speed=1.0, points=((2.0, 0.0), (2.0, 2.0)),
                                                 mode="pingpong"))
    circ = NS(position=(3.0, 0.0), motion=Motion(kind="circle", speed=1.0, center=(0.0, 0.0)))
    a, b, c = report.mover_tracks(NS(moving_obstacles=[loop1, ping, circ]))
    assert a.tolist() == [[1.0, 1.0], [4.0, 5.0]]  # there and back once, not twice over itself
    assert b.tolist() == [[0.0, 0.0], [2.0, 0.0], [2.0, 2.0]]
    assert np.allclose(np.hypot(c[:, 0], c[:, 1]), 3.0) and np.allclose(c[0], c[-1])


def test_report_regenerates_a_directory_standalone(tmp_path, monkeypatch, capsys):
    out = tmp_path / "sweep"
    out.mkdir()
    recs = synthetic()
    # one torn line at the end, as a killed sweep leaves it
    text = "".join(json.dumps(r) + "\n" for r in recs) + json.dumps(recs[0])[:30]
    (out / EPISODES).write_text(text)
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


# ------------------------------------------------------------------------------------------ conditions

RANGES = {"oracle": math.inf, "range-5": 5.0, "range-3": 3.0, "range-2": 2.0}
# The smallest sensing range each planner needs on each world (and seed 1 of world 2 needs one more metre).
NEEDS = {"fcdapf": [2.0, 3.0, 5.0], "astar": [3.0, 5.0, 6.0]}


def conditioned(label: str, **kw) -> dict:
    """`condition` and `conditions` as the executor writes them (inf as null, vectors as lists)."""
    from quadplan.flight.conditions import parse_condition
    from quadplan.sweeps.episodelog import finite

    c = parse_condition(label)
    return {"condition": c.label, "conditions": finite(c.as_dict()), **kw}


def condition_sweep(extra: tuple[str, ...] = ("windy",)) -> list[dict]:
    """2 planners × 3 crossing worlds × 2 seeds under oracle, range-5, range-3, range-2 (+ `extra`):
    success iff the range reaches what the planner needs on that world (windy: fcdapf only)."""
    recs = []
    for label in (*RANGES, *extra):
        for p, t0 in (("fcdapf", 12.0), ("astar", 10.0)):
            for w in range(3):
                for seed in range(2):
                    if label in RANGES:
                        need = NEEDS[p][w] + (1.0 if (w, seed) == (2, 1) else 0.0)
                        ok = RANGES[label] >= need
                    else:
                        ok = p == "fcdapf"
                    recs.append(record(p, f"crossing:{w}", seed, "success" if ok else "collision",
                                       t0 + w + seed + (5.0 - min(RANGES.get(label, 5.0), 5.0)),
                                       **conditioned(label)))
    return recs


def expected_success(planner: str, label: str) -> int:
    """Computed apart from the report: successes of a planner under a range condition."""
    return sum(RANGES[label] >= NEEDS[planner][w] + (1.0 if (w, s) == (2, 1) else 0.0)
               for w in range(3) for s in range(2))


def _section(md: str, heading: str) -> str:
    start = md.index(heading + "\n")
    level = heading.split(" ")[0]
    rest = md[start + len(heading) + 1:]
    ends = [i for i in (rest.find("\n" + level + " "), rest.find("\n## ")) if i >= 0]
    return rest[:min(ends)] if ends else rest


def test_pairs_never_cross_conditions():
    recs = condition_sweep()
    pairs = report.paired(recs, "fcdapf")
    assert {k[0] for k in pairs} == {*RANGES, "windy"}
    for label in RANGES:
        c = pairs[(label, "crossing", "astar")]
        # Independently: per (world, seed) of this condition, who succeeded.
        mine = {(r["scenario"], r["seed"]): r["status"] == "success" for r in recs
                if r["condition"] == label and r["planner"] == "astar"}
        ref = {(r["scenario"], r["seed"]): r["status"] == "success" for r in recs
               if r["condition"] == label and r["planner"] == "fcdapf"}
        assert c["pairs"] == 6 and c["units"] == 3
        assert c["both"] == sum(mine[k] and ref[k] for k in mine)
        assert c["only_planner"] == sum(mine[k] and not ref[k] for k in mine)
        assert c["only_reference"] == sum(ref[k] and not mine[k] for k in mine)
    # Pairs across conditions would have been 6 × 5 conditions; within, 6 each. And every pair is
    # within one condition: the time differences are those of the same condition's times (1 s apart
    # per world by construction, the range offset cancels).
    assert pairs[("oracle", "crossing", "astar")]["time_median_diff"] == pytest.approx(-2.0)
    # A mis-keyed pairing would also pair old lines (no condition) with range-3 ones: an old line is oracle.
    old = [{k: v for k, v in r.items() if k not in ("condition", "conditions")} for r in recs
           if r["condition"] == "oracle"]
    mixed = report.paired(old + [r for r in recs if r["condition"] == "range-3"], "fcdapf")
    assert {k[0] for k in mixed} == {"oracle", "range-3"}
    assert mixed[("oracle", "crossing", "astar")]["pairs"] == 6
    assert mixed[("range-3", "crossing", "astar")]["pairs"] == 6


def test_aggregate_and_summary_have_a_section_per_condition():
    recs = condition_sweep()
    stats = report.aggregate(recs)
    for label in RANGES:
        for p in NEEDS:
            s = stats[(label, "crossing", p)]
            assert (s["success"], s["n"]) == (expected_success(p, label), 6)
    md = report.summary_markdown(recs, reference="fcdapf")
    assert md.splitlines()[2].startswith(
        "60 episodes = 2 planners × 3 generated worlds × 2 trials × 5 conditions, in 1 family")
    heads = [line for line in md.splitlines() if line.startswith("## Condition ")]
    assert heads == ["## Condition `oracle`", "## Condition `range-2`", "## Condition `range-3`",
                     "## Condition `range-5`", "## Condition `windy`"]
    # The sweep's own order (run.json) wins, oracle first.
    listed = report.summary_markdown(recs, {"conditions": ["windy", "range-5", "range-3", "range-2", "oracle"]},
                                     reference="fcdapf")
    assert [line for line in listed.splitlines() if line.startswith("## Condition ")] == [
        "## Condition `oracle`", "## Condition `windy`", "## Condition `range-5`", "## Condition `range-3`",
        "## Condition `range-2`"]
    for label in (*RANGES, "windy"):
        sec = _section(md, f"## Condition `{label}`")
        for sub in ("### Headline", "### Outcomes", "### Performance", "### Paired comparison with fcdapf"):
            assert sub in sec, (label, sub)
        # Each section counts its own 12 episodes: 6 per planner.
        for p in NEEDS:
            k = expected_success(p, label) if label in RANGES else (6 if p == "fcdapf" else 0)
            assert f"| crossing | {p} | 6 | 3 | {k}/6 (" in sec, (label, p)
    windy = _section(md, "## Condition `windy`")
    assert "wind.gust=0.15, wind.velocity=[3, 0]" in windy
    assert md.index("## Conditions") < md.index("## Headline across conditions") < md.index("## How to read") \
        < md.index("## Degradation") < md.index("## Condition `oracle`")
    across = _section(md, "## Headline across conditions")
    assert "| planner | `oracle` | `range-2` | `range-3` | `range-5` | `windy` |" in across
    # astar: 6/6 under oracle (unlimited range), 4/6 at 5 m (world 2 needs 6 and 7 m), 0/6 at 2 m.
    assert f"| astar | 6/6 (100 %) [44, 100] %ʷ | 0/6 (0 %) [0, 56] %ʷ | {expected_success('astar', 'range-3')}/6" \
        in across


def degradation_table(md: str, key: str) -> dict[str, list[tuple[int, int]]]:
    sec = _section(md, next(line for line in md.splitlines() if line.startswith(f"### `{key}`")))
    rows = {}
    table = sec[:sec.index("| planner, time to goal")]
    for line in table.splitlines():
        if line.startswith("| ") and not line.startswith("| planner"):
            cells = [c.strip() for c in line.strip("|").split(" | ")]
            rows[cells[0]] = [tuple(int(x) for x in c.split(" ")[0].split("/")) for c in cells[1:]]
    header = next(line for line in table.splitlines() if line.startswith("| planner |"))
    return rows, header


def test_degradation_table_counts_successes_along_the_range():
    recs = condition_sweep()
    md = report.summary_markdown(recs, reference="fcdapf")
    rows, header = degradation_table(md, "sensing.range")
    # Columns by value, oracle's unlimited range last.
    assert header == "| planner | 2 (`range-2`) | 3 (`range-3`) | 5 (`range-5`) | ∞ (`oracle`) |"
    for p in NEEDS:
        assert rows[p] == [(expected_success(p, label), 6) for label in ("range-2", "range-3", "range-5", "oracle")]
    # The same planner paired with itself under oracle, by world: astar at 2 m loses all 3 worlds
    # (sign test 2 · 1/8 = 0.25); at 5 m only world 2 (both its seeds need more than 5 m).
    assert "| astar | 0/3 (0.250) | 0/2 (0.500) | 0/1 (1.000) | reference |" in md
    # windy changes two keys from oracle: it is in no curve.
    assert "`windy`" not in _section(md, "## Degradation")
    assert [line for line in md.splitlines() if line.startswith("### `")] == [
        "### `sensing.range` (the other keys as in oracle): `plots/degradation_sensing_range.png`"]


def test_degradation_groups_are_the_conditions_differing_in_one_key():
    table = report.condition_table(condition_sweep())
    assert list(table) == ["oracle", "range-2", "range-3", "range-5", "windy"]
    assert table["oracle"]["sensing.range"] == math.inf  # written as null: the unlimited default
    groups = report.degradation_groups(table)
    assert [(g["key"], g["name"], [c for _, c in g["points"]]) for g in groups] == [
        ("sensing.range", "degradation_sensing_range", ["range-2", "range-3", "range-5", "oracle"])]
    # Another wind condition with windy's gust: a wind.velocity curve of two, around windy, not oracle.
    more = report.condition_table(condition_sweep(("windy", "windy,wind.velocity=[6,0]")))
    got = {g["name"]: [c for _, c in g["points"]] for g in report.degradation_groups(more)}
    assert got == {"degradation_sensing_range": ["range-2", "range-3", "range-5", "oracle"],
                   "degradation_wind_velocity__wind.gust_0.15": ["windy", "wind.gust=0.15,wind.velocity=[6,0]"]}
    # oracle and windy alone: no key alone separates them.
    assert report.degradation_groups(report.condition_table(condition_sweep(())[:0] + [
        record("a", "x", 0, "success", 1.0, **conditioned("oracle")),
        record("a", "x", 0, "success", 1.0, **conditioned("windy"))])) == []


def test_conditions_come_from_the_data():
    # A label this quadplan does not know, with its keys in the record: it joins the range curve.
    recs = [r for r in condition_sweep(()) if r["condition"] in ("oracle", "range-3")]
    recs += [dict(r, condition="future-range-4", conditions=dict(r["conditions"], **{"sensing.range": 4.0}))
             for r in recs if r["condition"] == "range-3"]
    # ... and one with neither a parseable label nor keys stands alone.
    recs += [dict(r, condition="mystery", conditions={}) for r in recs if r["condition"] == "oracle"]
    table = report.condition_table(recs)
    assert table["mystery"] == {"": "mystery"}
    groups = report.degradation_groups(table)
    assert [[c for _, c in g["points"]] for g in groups] == [["range-3", "future-range-4", "oracle"]]
    md = report.summary_markdown(recs, reference="fcdapf")
    assert "## Condition `future-range-4`" in md and "## Condition `mystery`" in md
    assert "| `mystery` | keys unknown here | 12 | 2 |" in md
    # A label not a preset gets its keys from parse_condition when the record has no dict.
    v = report.condition_values({"condition": "noise.position=0.05,sensing.range=3"})
    assert v["sensing.range"] == 3.0 and v["noise.position"] == 0.05 and v["sensing.occlusion"] is False


def test_old_lines_are_oracle_and_a_single_condition_keeps_the_old_layout():
    recs = [{k: v for k, v in r.items() if k not in ("condition", "conditions")} for r in synthetic()]
    md = report.summary_markdown(recs)
    assert "## Condition" not in md and "## Degradation" not in md
    assert md.index("## Headline") < md.index("## How to read") < md.index("## Outcomes")
    assert "| crossing | astar | 10 | 10 | 4/10 (40 %) [17, 69] % |" in md
    df = report.episodes_frame(recs)
    assert df["condition"].tolist() == ["oracle"] * len(recs) and list(df.columns[:5]) == [
        "scenario", "planner", "seed", "family", "condition"]
    # A sweep of one non-oracle condition says so, and has no curve.
    only = [r for r in condition_sweep(()) if r["condition"] == "range-3"]
    md = report.summary_markdown(only, reference="fcdapf")
    assert "Every episode ran under the condition `range-3` (sensing.range=3)." in md
    assert "## Condition" not in md and "degradation" not in md


def _write(out, recs):
    out.mkdir()
    (out / EPISODES).write_text("".join(json.dumps(r) + "\n" for r in recs))


def test_degradation_figure_only_with_two_values_of_a_key(tmp_path, monkeypatch):
    recs = condition_sweep()
    for name, subset, expected in [
            ("all", recs, {"degradation_sensing_range.png"}),
            ("two", [r for r in recs if r["condition"] in ("oracle", "range-3")], {"degradation_sensing_range.png"}),
            ("windy", [r for r in recs if r["condition"] in ("oracle", "windy")], set()),
            ("one", [r for r in recs if r["condition"] == "range-3"], set())]:
        out = tmp_path / name
        _write(out, subset)
        report.generate(out, baseline="fcdapf")
        pngs = {p.name for p in (out / "plots").iterdir()}
        assert {p for p in pngs if p.startswith("degradation_")} == expected, name
        conds = {r["condition"] for r in subset}
        # One trajectory figure per (scenario, condition); oracle's keeps its old name.
        traj = {p for p in pngs if p.startswith("trajectory_crossing-0")}
        assert traj == {"trajectory_crossing-0.png" if c == "oracle" else f"trajectory_crossing-0__{c}.png"
                        for c in conds}, name
    assert (tmp_path / "all" / "plots" / "degradation_sensing_range.png").stat().st_size > 20_000
    md = (tmp_path / "all" / "summary.md").read_text()
    assert "plots/degradation_<key>.png" in md and "## Condition `range-2`" in md
    df = pd.read_csv(tmp_path / "all" / "episodes.csv")
    assert len(df) == len(recs) and set(df["condition"]) == {*RANGES, "windy"}
    assert df.loc[df.condition == "oracle", "conditions_sensing.range"].isna().all()  # inf in JSON is null
    assert (df.loc[df.condition == "range-2", "conditions_sensing.range"] == 2.0).all()


def test_bench_sweep_with_two_conditions_end_to_end(tmp_path, capsys):
    """A real tiny sweep under oracle and range-3: the report's per-condition sections. (If the episode
    loop does not take conditions yet, range-3 episodes are `error` rows: the sections are still there.)"""
    from quadplan.cli import main

    tiny = tmp_path / "tiny.toml"
    tiny.write_text('name = "tiny"\ntime_limit = 8.0\n[arena]\nsize = [4.0, 4.0]\n[start]\nposition = [0.5, 0.5]\n'
                    '[goal]\nposition = [3.5, 0.5]\n')
    out = tmp_path / "res"
    rc = main(["bench", "--planners", "straight", "--scenarios", str(tiny), "--seeds", "0-1",
               "--condition", "oracle", "--condition", "range-3", "--workers", "1", "--out", str(out), "--quiet"])
    assert rc == 0
    md = (out / "summary.md").read_text()
    assert md.splitlines()[2].startswith("4 episodes = 1 planner × 1 fixed world × 2 trials × 2 conditions")
    assert "## Condition `oracle`" in md and "## Condition `range-3`" in md
    for label in ("oracle", "range-3"):
        sec = _section(md, f"## Condition `{label}`")
        assert "| tiny | straight | 2 | 1 |" in sec and "### Outcomes" in sec
    oracle = _section(md, "## Condition `oracle`")
    assert "| tiny | straight | 2 | 1 | 2/2 (100 %) [–] |" in oracle
    # One key, two values: the curve and its figure; one trajectory figure per condition.
    assert "| planner | 3 (`range-3`) | ∞ (`oracle`) |" in md
    pngs = {p.name for p in (out / "plots").iterdir()}
    assert {"degradation_sensing_range.png", "trajectory_tiny.png", "trajectory_tiny__range-3.png"} <= pngs
    df = pd.read_csv(out / "episodes.csv")
    assert sorted(df["condition"]) == ["oracle", "oracle", "range-3", "range-3"]


def test_trajectory_figures_for_fixed_scenarios_and_the_first_worlds_of_each_family():
    from quadplan.outputs.report import TRAJECTORY_WORLDS, _drawn_worlds

    recs = [{"scenario": s, "family": s.partition(":")[0] if ":" in s else s}
            for s in ["paper-static", "u-trap", *(f"crossing:{i}" for i in (10, 2, 1, 0, 7)), "swarm:3"]]
    drawn = _drawn_worlds(recs, all_trajectories=False)
    assert TRAJECTORY_WORLDS == 3
    assert drawn == {"paper-static", "u-trap", "crossing:0", "crossing:1", "crossing:2", "swarm:3"}
    assert _drawn_worlds(recs, all_trajectories=True) == {r["scenario"] for r in recs}


# ------------------------------------------------------------------------------ speed and honesty

def test_all_or_none_succeeded_gets_wilson_over_the_worlds_not_the_units():
    # 10 generated worlds × 1 trial + 1 fixed world × 10 trials, every episode a success: 20 units of
    # the bootstrap but 11 worlds, and the text says worlds. Wilson's lower bound for n of n is
    # n / (n + z²) (Wilson 1927, z = 1.959964): 11 → 0.7412 (20 would give 0.8392).
    recs = [record("astar", f"crossing:{w}", 0, "success", 10.0) for w in range(10)]
    recs += [record("astar", "paper-static", s, "success", 12.0) for s in range(10)]
    assert sum(len(s) for s in report.resampling_units(recs)) == 20
    lo, hi, how = report.success_interval(recs)
    z2 = 1.959964 ** 2
    assert how == "wilson-worlds" and lo == pytest.approx(11 / (11 + z2), abs=1e-5) and hi == pytest.approx(1.0)
    none = [dict(r, status="collision", time_to_goal=None) for r in recs]
    lo, hi, how = report.success_interval(none)
    assert how == "wilson-worlds" and lo == pytest.approx(0.0) and hi == pytest.approx(z2 / (11 + z2), abs=1e-5)
    # Two worlds are fewer than MIN_N, whatever their trials: no interval.
    two = [record("astar", w, s, "success", 10.0) for w in ("paper-static", "paper-dynamic") for s in range(5)]
    assert all(math.isnan(x) for x in report.success_interval(two)[:2])
    md = report.summary_markdown(recs)
    assert "| all | astar | 20 | 11 | 20/20 (100 %) [74, 100] %ʷ |" in md   # the pooled row: N 20, 11 worlds


def test_a_huge_error_message_is_one_bounded_line_in_the_summary():
    huge = "RuntimeError: " + "boom `x`\n" * 1_200_000          # about 10 MB, with backticks and newlines
    recs = synthetic() + [record("astar", "crossing:0", 9, "error", error=huge)]
    md = report.summary_markdown(recs)
    line = next(x for x in md.splitlines() if x.startswith("- crossing:0 / astar / seed 9"))
    shown = line.split(": ", 1)[1]
    assert shown.startswith("`RuntimeError: boom 'x' boom") and shown.endswith("…`")
    assert len(shown) == report.ERROR_CHARS + 2 and len(md) < 100_000
    assert f"cut at {report.ERROR_CHARS} characters" in md
    short = report.summary_markdown(synthetic() + [record("astar", "crossing:0", 9, "error", error="E: `a`\nb")])
    assert "- crossing:0 / astar / seed 9: `E: 'a' b`" in short


def test_stratified_bootstrap_weights_are_the_draw_counts():
    # The weights the statistic sees are how often each unit was drawn, per resample and stratum:
    # checked against counting the drawn indices one by one (and a stratum of one unit held at 1).
    strata = [[0, 1, 2], [3], [4, 5, 6, 7, 8]]
    seen = []

    def statistic(w):
        seen.append(w.copy())
        return w[:, 0] + 10 * w[:, 4]

    report.stratified_bootstrap_ci(strata, statistic, samples=50)
    from scipy.stats import bootstrap

    draws = []

    def record_draws(*idx, axis=-1):
        draws.append([np.asarray(i) for i in idx])
        return np.zeros(np.asarray(idx[0]).shape[:-1])

    bootstrap((np.arange(3), np.arange(5)), record_draws, n_resamples=50, method="percentile",
              rng=np.random.default_rng(report.BOOTSTRAP_SEED), vectorized=True)
    assert len(seen) == len(draws)
    for w, (a, b) in zip(seen, draws, strict=True):
        a, b = a.reshape(-1, 3), b.reshape(-1, 5)
        expected = np.zeros((len(a), 9))
        for row in range(len(a)):
            for i in a[row]:
                expected[row, i] += 1
            for i in b[row]:
                expected[row, 4 + i] += 1
        expected[:, 3] = 1
        assert np.array_equal(w, expected)


def test_the_report_is_the_same_drawn_here_or_on_workers(tmp_path):
    """generate() makes the statistics once and hands them to the summary and the figures, and draws the
    figures on worker processes (forked, or spawned while this process has another thread): the summary
    is the one summary_markdown makes on its own, and every figure the same bytes as drawn here."""
    import threading

    recs = generated_sweep()
    dirs = {how: tmp_path / how for how in ("here", "forked", "spawned")}
    for d in dirs.values():
        _write(d, recs)
    report.generate(dirs["here"], workers=1)
    report.generate(dirs["forked"], workers=2)
    other = threading.Event()
    thread = threading.Thread(target=other.wait)
    thread.start()
    try:
        report.generate(dirs["spawned"], workers=2)
    finally:
        other.set()
        thread.join()
    summary = (dirs["here"] / "summary.md").read_text()
    assert summary == report.summary_markdown(recs, None, report.choose_reference(recs, None))
    figures = sorted(p.name for p in (dirs["here"] / "plots").iterdir())
    assert {"success_rate.png", "time_to_goal.png"} <= set(figures) and len(figures) >= 4
    for d in (dirs["forked"], dirs["spawned"]):
        assert (d / "summary.md").read_text() == summary
        assert sorted(p.name for p in (d / "plots").iterdir()) == figures
        for name in figures:
            assert (d / "plots" / name).read_bytes() == (dirs["here"] / "plots" / name).read_bytes(), (d, name)

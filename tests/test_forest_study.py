"""benchmarks/forest_study.py end to end on a tiny configuration: the page it writes holds its records'
numbers (counts, rates, medians), a second run continues the first instead of flying again, and bad
input is one line and exit 2."""

from __future__ import annotations

import importlib.util
import json
import re
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent


def _study():
    spec = importlib.util.spec_from_file_location("forest_study", ROOT / "benchmarks" / "forest_study.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _records(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


ARGS = ["--planners", "fcdapf", "--spacings", "4,6", "--speeds", "1,3", "--worlds", "2", "--levels", "easy",
        "--dodge-worlds", "2", "--workers", "1", "--progress", "none"]


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    study = _study()
    out = tmp_path_factory.mktemp("study")
    doc = out / "page" / "forest-study.md"
    assert study.main([*ARGS, "--out", str(out), "--doc", str(doc)]) == 0
    return study, out, doc


def _rate_cell(text: str) -> tuple[int, int, float, float]:
    m = re.fullmatch(r"(\d+)/(\d+) = (\d+)% \[(\d+)%, (\d+)%\]", text)
    assert m, text
    k, n, pct, lo, hi = map(int, m.groups())
    assert pct == round(100 * k / n)
    return k, n, lo / 100, hi / 100


def _check_rates(rate_text: str, recs: list[dict], status: str):
    from quadplan.outputs.report.statistics import wilson_interval

    k, n, lo, hi = _rate_cell(rate_text)
    assert (k, n) == (sum(r["status"] == status for r in recs), len(recs))
    want = wilson_interval(k, n)
    assert abs(lo - want[0]) <= 0.005 and abs(hi - want[1]) <= 0.005


def test_forest_table_is_the_records(run):
    study, out, doc = run
    text = doc.read_text()
    recs = _records(out / "forest" / "episodes.jsonl")
    assert len(recs) == 1 * 2 * 2 * 2          # planners x spacings x speeds x worlds
    rows = study.parse_table(text, study.FOREST_COLUMNS)
    assert len(rows) == 4
    seen = set()
    for planner, spacing, speed, success, collision, time_cell, jerk_cell, vmax_cell in rows:
        # The records name the cell by its labels (defaults dropped): fcdapf at 1 m/s is "fcdapf".
        label = planner if float(speed) == 1 else f"{planner}[speed={speed}]"
        family = "forest" if float(spacing) == 4 else f"forest[spacing={spacing}]"
        cell = [r for r in recs if r["planner"] == label and r["family"] == family]
        assert len(cell) == 2 and {r["scenario"] for r in cell} == {f"{family}:0", f"{family}:1"}
        seen.update(r["scenario"] + r["planner"] for r in cell)
        _check_rates(success, cell, "success")
        _check_rates(collision, cell, "collision")
        times = [r["time_to_goal"] for r in cell if r["status"] == "success"]
        if times:
            assert float(time_cell.split()[0]) == pytest.approx(np.median(times), abs=0.051)
            jerks = [r["jerk_integral"] for r in cell if r["status"] == "success"]
            assert float(jerk_cell.split()[0]) == pytest.approx(np.median(jerks), abs=0.51)
        else:
            assert time_cell == jerk_cell == "—"
        assert float(vmax_cell) == pytest.approx(np.median([r["max_speed"] for r in cell]), abs=0.0051)
    assert len(seen) == len(recs)               # every record is in exactly one cell
    assert "1 planners × 2 spacings × 2 speeds × 2 worlds = 8 episodes" in text
    spent = float(re.search(r"forest [0-9.]+ min elapsed, ([0-9.]+) min of episodes", text)[1])
    assert spent == pytest.approx(sum(r["wall_time"] for r in recs) / 60, abs=0.051)
    assert (doc.parent / study.FOREST_FIGURE).stat().st_size > 0


def test_dodge_table_is_the_records(run):
    study, out, doc = run
    recs = _records(out / "dodge" / "episodes.jsonl")
    rows = study.parse_table(doc.read_text(), study.DODGE_COLUMNS)
    assert [r[:2] for r in rows] == [("fcdapf", "easy")]
    assert len(recs) == 2 and {r["family"] for r in recs} == {"dodge[level=easy]"}
    _check_rates(rows[0][2], recs, "success")
    _check_rates(rows[0][3], recs, "collision")
    assert (doc.parent / study.DODGE_FIGURE).stat().st_size > 0


def test_rerun_continues_instead_of_flying_again(run):
    study, out, doc = run
    before = (out / "forest" / "episodes.jsonl").read_bytes()
    page = doc.read_text()
    again = out / "page2.md"
    assert study.main([*ARGS, "--out", str(out), "--doc", str(again)]) == 0
    assert (out / "forest" / "episodes.jsonl").read_bytes() == before
    strip = re.compile(r"Wall time: [^\n]*|```\n[^\n]*\n```")   # the command and the summed wall time differ
    assert strip.sub("", again.read_text()) == strip.sub("", page)


def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys):
    study = _study()
    assert study.main(["--worlds", "0", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["error: --worlds: 0: need at least 1"]
    assert study.main(["--planners", "nosuch", "--out", str(tmp_path / "y")]) == 2
    assert capsys.readouterr().err.startswith("error: --planners: ")
    assert not (tmp_path / "x").exists() and not (tmp_path / "y").exists()

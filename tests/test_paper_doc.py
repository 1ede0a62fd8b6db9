"""docs/paper-reproduction.md is benchmarks/paper_reproduction.py's output and agrees with the code.

Cheap checks, not the whole reproduction (75 episodes): the page re-rendered from its own tables is
the page (so its text is the script's), and two of its rows, flown again now, are the rows on the page
(so its numbers are today's code's; a change in the simulation that moves a number fails here until
the page is regenerated with `python benchmarks/paper_reproduction.py`).
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def script():
    spec = importlib.util.spec_from_file_location("paper_reproduction", ROOT / "benchmarks" / "paper_reproduction.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def page(script):
    return script.DOC.read_text()


def test_the_page_is_the_scripts_rendering_of_its_own_tables(script, page):
    parsed = script.parse_doc(page)
    assert parsed["episodes"] and parsed["summary"] and parsed["verdict"]
    configurations = script.configurations()
    assert len(parsed["episodes"]) == len(configurations) * len(parsed["seeds"])
    assert len(parsed["summary"]) == len(configurations)
    assert script.render_doc(**parsed) == page
    assert len(parsed["sensing"]) == len(script.sensing_configurations()) and parsed["sensing_verdict"]
    assert len(parsed["perception"]) == len(script.perception_configurations()) and parsed["perception_verdict"]
    for fig in ("fig10-reproduction.png", "fig11-reproduction.png"):
        assert (script.DOC.parent / fig).is_file()


@pytest.mark.parametrize("exp, planner", [(2, "astar"), (1, "straight")])
def test_a_row_flown_again_is_the_row_on_the_page(script, page, exp, planner):
    """The first seed of paper-static with astar (a success) and of paper-dynamic with straight (ends
    in a collision: its static clearance is the one the terminal step decides); each under a second."""
    parsed = script.parse_doc(page)
    seed = parsed["seeds"][0]
    result = script.run_one((exp, planner, None, seed, parsed["gust_std"]))
    row = tuple(map(str, script.episode_rows([result])[0]))
    on_page = [r for r in parsed["episodes"] if r[0] == str(exp) and r[2] == planner and r[4] == str(seed)]
    assert on_page == [row], "docs/paper-reproduction.md is stale: rerun benchmarks/paper_reproduction.py"


def test_a_row_under_limited_sensing_flown_again_is_the_row_on_the_page(script, page):
    """FCD on paper-static under range-2, every seed (short episodes: each ends in a collision)."""
    parsed = script.parse_doc(page)
    jobs = [j for j in script.sensing_jobs(parsed["seeds"], parsed["gust_std"])
            if j[0] == 2 and j[1] == "fcd" and j[5] == "range-2"]
    assert len(jobs) == len(parsed["seeds"])
    row = tuple(map(str, script.sensing_rows([script.run_one(j) for j in jobs])[0]))
    on_page = [r for r in parsed["sensing"] if r[:3] == ("2", "range-2", "fcd")]
    assert on_page == [row], "docs/paper-reproduction.md is stale: rerun benchmarks/paper_reproduction.py"


def test_a_row_under_perception_flown_again_is_the_row_on_the_page(script, page):
    """FCD on paper-static under depth, every seed (its one-off map is what the camera saw before take-off)."""
    parsed = script.parse_doc(page)
    jobs = [j for j in script.perception_jobs(parsed["seeds"], parsed["gust_std"]) if j[0] == 2 and j[1] == "fcd"]
    assert len(jobs) == len(parsed["seeds"])
    row = tuple(map(str, script.perception_rows([script.run_one(j) for j in jobs])[0]))
    on_page = [r for r in parsed["perception"] if r[:3] == ("2", "depth", "fcd")]
    assert on_page == [row], "docs/paper-reproduction.md is stale: rerun benchmarks/paper_reproduction.py"

"""`quadplan bench`: the sweep end to end, durability under SIGKILL and torn writes, determinism across
worker counts, failing planners and dead workers, input validation, seed expansion, the default suite.

Kept fast with the `straight` planner (and `apf` for a second, non-trivial planner) on tiny scenarios."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from quadplan.cli import main
from quadplan.sweeps import bench
from tests.helpers import TINY

# A pillar on the line (straight collides), a box, and a mover on a pingpong path (a dashed track).
TINY_OBSTACLES = """name = "tinyobs"
time_limit = 8.0
[arena]
size = [5.0, 4.0]
[start]
position = [0.5, 2.0]
[goal]
position = [4.5, 2.0]
[[obstacles]]
name = "pillar"
shape = "cylinder"
position = [2.6, 2.0]
radius = 0.3
[[obstacles]]
name = "box"
shape = "box"
position = [2.5, 0.6]
size = [0.6, 0.3]
yaw = 30.0
[[obstacles]]
name = "mover"
shape = "cylinder"
position = [1.0, 3.4]
radius = 0.2
[obstacles.motion]
kind = "waypoints"
points = [[4.0, 3.4]]
speed = 0.5
mode = "pingpong"
"""

SPEC_KEYS = ["scenario", "planner", "seed", "status", "time_to_goal", "sim_time", "path_length", "optimal_length",
             "min_clearance", "min_clearance_static", "min_clearance_dynamic", "collisions", "first_collision",
             "planner_tick_mean_ms", "planner_tick_p95_ms", "control_effort", "wall_time", "real_time_factor",
             "error"]
FLAT_SPEC_COLUMNS = [k for k in SPEC_KEYS if k != "first_collision"] + [
    "first_collision_time", "first_collision_x", "first_collision_y", "first_collision_obstacle"]


@pytest.fixture
def worlds(tmp_path):
    tiny, obs = tmp_path / "tiny.toml", tmp_path / "tinyobs.toml"
    tiny.write_text(TINY)
    obs.write_text(TINY_OBSTACLES)
    return str(tiny), str(obs)


@pytest.fixture
def test_planners():
    sys.path.insert(0, str(Path(__file__).parent))
    import bench_planners

    bench_planners.install()
    yield bench_planners
    bench_planners.uninstall()


def lines(out) -> list[dict]:
    return [json.loads(x) for x in (Path(out) / bench.EPISODES).read_text().splitlines()]


def keys(records) -> list[tuple]:
    return [(r["scenario"], r["planner"], r["seed"]) for r in records]


def without_wall_clock(rec: dict) -> dict:
    return {k: v for k, v in rec.items() if k not in bench.WALL_CLOCK_FIELDS}


# ------------------------------------------------------------------------------------------- end to end

def test_end_to_end_cli(worlds, tmp_path, capsys):
    tiny, obs = worlds
    out = tmp_path / "res"
    rc = main(["bench", "--planners", "straight,apf", "--scenarios", f"{tiny},{obs}", "--seeds", "0-1",
               "--workers", "2", "--out", str(out), "--quiet"])
    assert rc == 0
    err = capsys.readouterr().err
    assert err.count("\n") == 8 and "[8/8]" in err  # --quiet: one plain line per episode

    df = pd.read_csv(out / "episodes.csv")
    assert len(df) == 8
    for col in FLAT_SPEC_COLUMNS + ["family", "config_planner_rate", "config_gust_std"]:
        assert col in df.columns, col
    assert list(df.columns[:4]) == ["scenario", "planner", "seed", "family"]
    # sorted by (scenario, planner, seed); family = the scenario's name for a file
    assert keys(df.to_dict("records")) == sorted(keys(df.to_dict("records")))
    assert set(df["family"]) == {"tiny", "tinyobs"}
    straight = df[(df.family == "tinyobs") & (df.planner == "straight")]
    assert (straight.status == "collision").all()
    assert straight.first_collision_obstacle.eq("pillar").all()
    assert straight.first_collision_x.between(1.5, 3.0).all() and straight.first_collision_time.gt(0).all()
    assert df[df.family == "tiny"].status.eq("success").all()
    assert df[df.family == "tiny"].first_collision_x.isna().all()

    pq = pd.read_parquet(out / "episodes.parquet")
    assert list(pq.columns) == list(df.columns) and len(pq) == 8
    assert pq["seed"].dtype == np.int64 and pq["time_to_goal"].dtype == np.float64

    run = json.loads((out / "run.json").read_text())
    assert run["planners"] == ["straight", "apf"] and run["seeds"] == [0, 1] and run["workers"] == 2
    assert run["episode_config"]["planner_rate"] == 20.0
    assert run["versions"]["mujoco"] and "dm-control" in run["versions"] and "rerun-sdk" in run["versions"]
    assert "commit" in run["git"] and run["machine"]["cpu_count"] == os.cpu_count()
    assert run["finished"] == 8 and run["duration_s"] > 0 and run["end"] and not run["interrupted"]

    summary = (out / "summary.md").read_text()
    assert "How to read" in summary and "Wilson" in summary and "| tinyobs | straight | 2 |" in summary
    for name in ("success_rate.png", "time_to_goal.png", "trajectory_tiny.png", "trajectory_tinyobs.png"):
        assert (out / "plots" / name).stat().st_size > 10_000, name

    recs = lines(out)
    assert all(r["trajectory"] for r in recs)
    with np.load(out / recs[0]["trajectory"]) as z:
        t, pos = z["t"], z["pos"]
    assert pos.shape == (len(t), 3) and 8 <= 1 / np.median(np.diff(t)) <= 12  # ~10 Hz
    obs_rec = next(r for r in recs if r["family"] == "tinyobs")
    with np.load(out / obs_rec["trajectory"]) as z:
        assert z["movers"].shape[1:] == (1, 3)


# ------------------------------------------------------------------------------------------ durability

def test_resume_after_sigkill(worlds, tmp_path):
    """A sweep killed with SIGKILL mid-run and resumed has every episode exactly once."""
    tiny, obs = worlds
    out = tmp_path / "res"
    args = ["bench", "--planners", "straight", "--scenarios", f"{tiny},{obs}", "--seeds", "0-14",
            "--workers", "1", "--out", str(out), "--quiet"]
    env = dict(os.environ, MUJOCO_GL="disable")
    proc = subprocess.Popen([sys.executable, "-m", "quadplan", *args], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True, env=env)
    path = out / bench.EPISODES
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and (not path.exists() or path.read_bytes().count(b"\n") < 4):
        time.sleep(0.02)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    before = path.read_bytes().count(b"\n")
    assert 4 <= before < 30, "the sweep should have been killed part-way"

    assert main(args + ["--resume"]) == 0
    recs = lines(out)
    assert len(recs) == 30 and len(set(keys(recs))) == 30
    assert len(pd.read_csv(out / "episodes.csv")) == 30
    assert all((out / r["trajectory"]).exists() for r in recs)
    run = json.loads((out / "run.json").read_text())
    assert run["episodes_resumed"] == before and run["episodes_run"] == 30 - before
    assert len(run["previous_sessions"]) == 1


def test_ctrl_c_stops_cleanly_and_prints_the_resume_command(worlds, tmp_path):
    tiny, obs = worlds
    out = tmp_path / "res"
    cmd = [sys.executable, "-m", "quadplan", "bench", "--planners", "straight", "--scenarios", f"{tiny},{obs}",
           "--seeds", "0-19", "--workers", "2", "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, env=dict(os.environ, MUJOCO_GL="disable"),
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    path = out / bench.EPISODES
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and (not path.exists() or path.read_bytes().count(b"\n") < 2):
        time.sleep(0.02)
    os.killpg(proc.pid, signal.SIGINT)  # what the terminal does: the whole process group
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 130
    assert "Traceback" not in err
    resume = err.strip().splitlines()[-1].strip()
    assert resume.startswith("quadplan bench ") and resume.endswith(f"--out {out} --resume")
    kept = lines(out)
    assert 2 <= len(kept) < 40 and len(set(keys(kept))) == len(kept)
    assert json.loads((out / "run.json").read_text())["interrupted"] is True


def test_torn_last_line_is_rerun_and_corruption_refused(worlds, tmp_path, capsys):
    tiny, _ = worlds
    out = tmp_path / "res"
    args = ["bench", "--planners", "straight", "--scenarios", tiny, "--seeds", "0-3", "--workers", "1",
            "--out", str(out), "--quiet"]
    assert main(args) == 0
    path = out / bench.EPISODES
    data = path.read_bytes()
    last_start = data.rstrip(b"\n").rfind(b"\n") + 1
    torn = json.loads(data[last_start:])
    path.write_bytes(data[:last_start + 40])  # killed in the middle of writing the last line
    assert main(args) == 2  # results present: no silent overwrite without --resume
    assert "--resume" in capsys.readouterr().err

    assert main(args + ["--resume"]) == 0
    recs = lines(out)
    assert sorted(keys(recs)) == [(tiny, "straight", s) for s in range(4)]
    rerun = next(r for r in recs if keys([r]) == keys([torn]))
    assert without_wall_clock(rerun) == without_wall_clock(torn)

    path.write_bytes(b"garbage\n" + path.read_bytes())  # corruption that is not a torn write
    capsys.readouterr()
    assert main(args + ["--resume"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1 and "line 1" in err


def test_resume_refuses_episodes_of_another_configuration(worlds, tmp_path, capsys):
    out = tmp_path / "res"
    args = ["bench", "--planners", "straight", "--scenarios", worlds[0], "--seeds", "0-1", "--workers", "1",
            "--out", str(out), "--quiet"]
    assert main(args) == 0
    recs = lines(out)
    recs[0]["config"]["gust_std"] = 0.0
    (out / bench.EPISODES).write_text("".join(json.dumps(r) + "\n" for r in recs))
    capsys.readouterr()
    assert main(args + ["--resume"]) == 2
    assert "another episode configuration" in capsys.readouterr().err


def test_same_records_on_one_and_two_workers(worlds, tmp_path):
    tiny, obs = worlds
    sweep = bench.plan_sweep("straight,apf", [tiny, obs], "0-1")
    one = bench.run_sweep(sweep, tmp_path / "w1", workers=1, progress="none")
    two = bench.run_sweep(sweep, tmp_path / "w2", workers=2, progress="none")
    assert one.ran == two.ran == 8
    a = sorted(lines(tmp_path / "w1"), key=lambda r: keys([r]))
    b = sorted(lines(tmp_path / "w2"), key=lambda r: keys([r]))
    assert [without_wall_clock(r) for r in a] == [without_wall_clock(r) for r in b]
    assert len({r["status"] for r in a}) > 1  # a non-trivial mix (success, collision, ...)
    for ra, rb in zip(a, b, strict=True):
        with np.load(tmp_path / "w1" / ra["trajectory"]) as za, np.load(tmp_path / "w2" / rb["trajectory"]) as zb:
            for k in ("t", "pos", "movers"):
                np.testing.assert_array_equal(za[k], zb[k])


# ---------------------------------------------------------------------------------------- failures

def test_raising_planner_is_an_error_row_and_the_sweep_goes_on(worlds, tmp_path, test_planners):
    tiny, _ = worlds
    out = tmp_path / "res"
    assert main(["bench", "--planners", "test-explode,straight", "--scenarios", tiny, "--seeds", "0-1",
                 "--workers", "1", "--out", str(out), "--quiet"]) == 0
    df = pd.read_csv(out / "episodes.csv")
    assert len(df) == 4
    bad = df[df.planner == "test-explode"]
    assert bad.status.eq("error").all()
    assert bad.error.eq("RuntimeError: boom at the first tick second line").all()  # one line
    assert df[df.planner == "straight"].status.eq("success").all()
    assert "## Errors" in (out / "summary.md").read_text()


def test_dead_worker_costs_only_its_episode(worlds, tmp_path, test_planners):
    """A worker process that dies (here os._exit in plan) records that episode as an error; the
    others, on the same and on replacement workers, finish."""
    tiny, _ = worlds
    sweep = bench.plan_sweep("test-crash,test-explode,straight", [tiny], "0-1")
    res = bench.run_sweep(sweep, tmp_path / "res", workers=2, progress="none", plugins=["bench_planners"])
    by = {(r["planner"], r["seed"]): r for r in lines(tmp_path / "res")}
    assert res.ran == 6 and len(by) == 6
    for s in (0, 1):
        assert by["test-crash", s]["status"] == "error"
        assert "worker process died (exit code 3)" in by["test-crash", s]["error"]
        assert by["test-explode", s]["error"].startswith("RuntimeError: boom")
        assert by["straight", s]["status"] == "success"


# ------------------------------------------------------------------------------------------ bad input

@pytest.mark.parametrize("extra, what", [
    (["--planners", "nope"], "--planners: unknown planner 'nope'"),
    (["--seeds", "5-2"], "--seeds: '5-2': empty range"),
    (["--seeds", "a-b"], "--seeds"),
    (["--workers", "0"], "--workers"),
    (["--scenarios", "no-such-world"], "no-such-world"),
    (["--scenarios", "missing.toml"], "missing.toml: file: cannot read"),
    (["--scenarios", "crossing:3-1"], "empty range"),
    (["--frobnicate"], "unrecognized"),
])
def test_bad_input_exits_2_with_one_line_and_writes_nothing(tmp_path, capsys, extra, what):
    out = tmp_path / "res"
    base = ["bench", "--planners", "straight", "--scenarios", "empty", "--seeds", "0", "--out", str(out)]
    assert main(base + extra) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1 and what in err, err
    assert not out.exists()


def test_bad_scenario_file_is_reported_before_anything_runs(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text(TINY.replace("[goal]\nposition = [3.5, 0.5]", "[goal]\nposition = [9.5, 0.5]"))
    assert main(["bench", "--scenarios", str(bad), "--out", str(tmp_path / "res")]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: {bad}: goal") and err.count("\n") == 1
    assert not (tmp_path / "res").exists()


def test_existing_results_without_resume_are_refused(worlds, tmp_path, capsys):
    out = tmp_path / "res"
    out.mkdir()
    (out / bench.EPISODES).write_text("")
    before = sorted(p.name for p in out.iterdir())
    assert main(["bench", "--planners", "straight", "--scenarios", worlds[0], "--out", str(out)]) == 2
    assert "--resume" in capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir()) == before


# -------------------------------------------------------------------------------- expansion, defaults

def test_seed_expansion_and_families():
    fams = bench.family_names()
    assert {"sparse", "dense", "crossing", "trap"} <= set(fams)
    sw = bench.plan_sweep("straight", "paper-static,crossing,dense:3,trap:1-2", "0-2")
    jobs = {j.key[:3] for j in sw.jobs}
    assert {j.condition for j in sw.jobs} == {"oracle"}
    # a built-in and a single FAMILY:S run at every seed; a bare family and a range: one world per seed
    assert {("paper-static", "straight", s) for s in range(3)} <= jobs
    assert {("dense:3", "straight", s) for s in range(3)} <= jobs
    assert {(f"crossing:{s}", "straight", s) for s in range(3)} <= jobs
    assert {("trap:1", "straight", 1), ("trap:2", "straight", 2)} <= jobs
    assert len(jobs) == len(sw.jobs) == 3 + 3 + 3 + 2
    assert sw.families["crossing:2"] == "crossing" and sw.families["paper-static"] == "paper-static"
    assert bench.parse_seeds("0-2,7,1") == [0, 1, 2, 7]


def test_default_suite_is_both_paper_experiments_and_every_family_on_every_planner():
    from quadplan.planners import planner_names

    sw = bench.plan_sweep()
    assert sw.planners == planner_names() and sw.seeds == list(range(20))     # N = 20 per planner × family
    scen = {j.scenario for j in sw.jobs}
    assert {"paper-static", "paper-dynamic"} <= scen
    for fam in bench.family_names():
        assert {f"{fam}:{s}" for s in range(20)} <= scen
    assert len(sw.jobs) == len(planner_names()) * (2 * 20 + 20 * len(bench.family_names()))
    full = bench.plan_sweep(full=True)
    assert len(full.jobs) > 5 * len(sw.jobs) and "u-trap" in {j.scenario for j in full.jobs}


def test_resume_command_repeats_the_options():
    from quadplan.cli import build_parser

    args = build_parser().parse_args(["bench", "--planners", "a,b", "--seeds", "0-2", "--out", "my dir"])
    assert bench.resume_command(args) == "quadplan bench --planners a,b --seeds 0-2 --out 'my dir' --resume"

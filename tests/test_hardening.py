"""Hostile results directories and inputs (issue 20): nothing outside --out can be changed through the
tool, nothing is read without a bound or blocks on a FIFO, the log is checked as the truth, inputs are
fingerprinted, and every bad input is one line with exit status 2."""

from __future__ import annotations

import errno
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from quadplan.cli import main
from quadplan.common import safeio
from quadplan.sweeps import bench
from quadplan.worlds.scenario import fingerprint, load_scenario
from tests.helpers import TINY, one_line_error, rows

BENCH = ["bench", "--planners", "straight", "--seeds", "0-1", "--workers", "1", "--quiet"]

# TINY with the goal elsewhere: another world under the same file name.
OTHER = TINY.replace("position = [3.5, 0.5]", "position = [3.5, 3.5]")


def _bench(world: str, out: Path, *extra: str) -> list[str]:
    return [*BENCH, "--scenarios", world, "--out", str(out), *extra]


def _files(folder: Path) -> list[Path]:
    return sorted(p for p in Path(folder).rglob("*")) if Path(folder).exists() else []


# -- files written through links --------------------------------------------------------------------


def test_a_symlinked_lock_does_not_truncate_its_target(world, tmp_path, capsys):
    target = tmp_path / "precious"
    target.write_text("do not touch\n")
    out = tmp_path / "d"
    out.mkdir()
    (out / ".lock").symlink_to(target)
    assert main(_bench(world, out)) == 2
    assert "is a symlink" in one_line_error(capsys)
    assert target.read_text() == "do not touch\n"


def test_a_symlinked_log_is_never_appended_through(world, tmp_path, capsys):
    out = tmp_path / "d"
    assert main(_bench(world, out, "--seeds", "0")) == 0
    target = tmp_path / "precious.jsonl"
    target.write_bytes((out / bench.EPISODES).read_bytes())
    before = target.read_bytes()
    (out / bench.EPISODES).unlink()
    (out / bench.EPISODES).symlink_to(target)
    capsys.readouterr()
    assert main(_bench(world, out, "--resume")) == 2
    assert "is a symlink" in one_line_error(capsys)
    assert target.read_bytes() == before


def test_links_in_the_results_directory_are_replaced_not_followed(world, tmp_path):
    out = tmp_path / "d"
    assert main(_bench(world, out, "--seeds", "0")) == 0
    (line,) = rows(out)
    victim = tmp_path / "victim"   # readable as the run.json it stands in for; never to be written
    victim.write_text((out / bench.RUN_JSON).read_text())
    keep = victim.read_text()
    # Every file the resumed sweep rewrites or adds, planted as a link to the victim.
    for name in (bench.RUN_JSON, "summary.md", "episodes.csv", "scenarios/index.json", "plots/success_rate.png"):
        (out / name).unlink()
        (out / name).symlink_to(victim)
    (out / line["trajectory"]).unlink()
    (out / line["trajectory"]).symlink_to(victim)
    name = bench.trajectory_name((world, "straight", 1, "oracle"))
    (out / "trajectories" / name).symlink_to(victim)
    assert main(_bench(world, out, "--resume", "--seeds", "0-1")) == 0
    assert victim.read_text() == keep
    assert not (out / bench.RUN_JSON).is_symlink() and not (out / "trajectories" / name).is_symlink()
    assert [r["seed"] for r in rows(out)] == [0, 1]


def test_a_results_subfolder_that_is_a_link_elsewhere_is_refused(world, tmp_path, capsys):
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    out = tmp_path / "d"
    out.mkdir()
    (out / "trajectories").symlink_to(elsewhere)
    assert main(_bench(world, out)) == 2
    assert "not a directory" in one_line_error(capsys)
    assert _files(elsewhere) == []


def test_write_atomic_leaves_no_temporary_behind_when_the_disk_is_full(tmp_path, monkeypatch):
    def full(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "fsync", full)
    with pytest.raises(OSError):
        safeio.write_atomic(tmp_path / "run.json", b"{}")
    assert _files(tmp_path) == []


def test_a_full_disk_mid_sweep_is_one_line_with_the_resume_command(world, tmp_path, capsys, monkeypatch):
    def full(self, *args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device", str(self.out / bench.EPISODES))

    monkeypatch.setattr(bench.EpisodeLog, "append", full)
    out = tmp_path / "d"
    assert main(_bench(world, out)) == 2
    err = one_line_error(capsys)
    assert "No space left on device" in err and "--resume" in err
    assert not [p for p in _files(out) if p.name.endswith(".tmp")]


# -- recordings -------------------------------------------------------------------------------------


def test_record_all_gives_one_recording_per_episode_across_folders_and_conditions(tmp_path):
    for folder in ("a", "b"):
        (tmp_path / folder).mkdir()
        (tmp_path / folder / "w.toml").write_text(TINY if folder == "a" else OTHER)
    out = tmp_path / "res"
    refs = f"{tmp_path / 'a' / 'w.toml'},{tmp_path / 'b' / 'w.toml'}"
    assert main([*BENCH, "--scenarios", refs, "--seeds", "0", "--condition", "oracle", "--condition", "range-3",
                 "--record", "all", "--workers", "2", "--out", str(out)]) == 0
    lines = rows(out)
    assert len(lines) == 4 and all(r["status"] != "error" for r in lines)
    recordings = {r["observer"] for r in lines}
    assert len(recordings) == 4 and all(Path(p).is_file() for p in recordings)
    assert not [p for p in _files(out / "recordings") if not p.name.endswith(".rrd")]


# -- inputs fingerprinted ---------------------------------------------------------------------------


def test_workers_fly_the_world_the_sweep_validated_not_the_file_as_it_is_later(world, tmp_path):
    sweep = bench.plan_sweep("straight", world, "0")
    Path(world).write_text(OTHER)          # edited after the sweep began
    out = tmp_path / "d"
    bench.run_sweep(sweep, out, workers=1, progress="none")
    (line,) = rows(out)
    tiny = sweep.worlds[world]
    assert line["scenario_sha256"] == fingerprint(tiny)
    assert line["status"] == "success" and line["final_position"][1] < 1.0   # TINY's goal, not OTHER's
    info = json.loads((out / bench.RUN_JSON).read_text())
    assert info["inputs"][world]["sha256"] == fingerprint(tiny)
    assert info["inputs"][world]["file"] == os.path.abspath(world)


def test_a_resume_over_an_edited_scenario_file_is_refused_naming_it(world, tmp_path, capsys):
    out = tmp_path / "d"
    assert main(_bench(world, out, "--seeds", "0")) == 0
    Path(world).write_text(OTHER)
    capsys.readouterr()
    assert main(_bench(world, out, "--seeds", "0-1", "--resume")) == 2
    err = one_line_error(capsys)
    assert f"scenario file {world} changed since the sweep began" in err
    assert len(rows(out)) == 1


def test_a_resume_of_a_finished_multi_condition_sweep_runs_nothing(world, tmp_path, capsys):
    out = tmp_path / "d"
    args = _bench(world, out, "--condition", "oracle", "--condition", "range-3", "--condition", "noisy")
    assert main(args) == 0
    before = rows(out)
    assert len(before) == 6
    capsys.readouterr()
    assert main(args + ["--resume"]) == 0
    assert "(0 run now, 6 from before)" in capsys.readouterr().out
    after = rows(out)
    assert after == before
    assert len({bench.read_episodes(out)[k]["condition"] for k in bench.read_episodes(out)}) == 3


def test_a_file_named_like_a_builtin_or_a_family_does_not_stand_in_for_it(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    for name in ("paper-static", "crossing:3"):
        Path(name).write_text(TINY)
        p = subprocess.run([sys.executable, "-m", "quadplan", "run", name, "--planner", "straight", "--json"],
                           capture_output=True, text=True, timeout=300, env=dict(os.environ, MUJOCO_GL="disable"))
        assert p.returncode == 0, p.stderr
        rec = json.loads(p.stdout)
        assert rec["scenario_sha256"] == fingerprint(load_scenario(name)) != fingerprint(load_scenario("./" + name))
        assert "scenario_file" not in rec
    p = subprocess.run([sys.executable, "-m", "quadplan", "run", "./paper-static", "--planner", "straight", "--json"],
                       capture_output=True, text=True, timeout=300, env=dict(os.environ, MUJOCO_GL="disable"))
    rec = json.loads(p.stdout)
    assert rec["scenario_file"] == str(tmp_path / "paper-static")
    assert rec["scenario_sha256"] == fingerprint(load_scenario("./paper-static"))


# -- special files ----------------------------------------------------------------------------------


def _cli(*args: str, cwd=None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "quadplan", *args], capture_output=True, text=True, timeout=120,
                          cwd=cwd, env=dict(os.environ, MUJOCO_GL="disable"))


def _refused(p: subprocess.CompletedProcess) -> str:
    assert p.returncode == 2, (p.returncode, p.stderr)
    assert p.stderr.startswith("error: ") and p.stderr.count("\n") == 1 and "Traceback" not in p.stderr, p.stderr
    return p.stderr


def test_a_fifo_as_scenario_or_as_recording_target_is_refused_at_once(tmp_path):
    fifo = tmp_path / "w.toml"
    os.mkfifo(fifo)
    assert "FIFO" in _refused(_cli("run", str(fifo), "--planner", "straight"))
    assert "FIFO" in _refused(_cli("bench", "--scenarios", str(fifo), "--out", str(tmp_path / "o")))
    rrd = tmp_path / "x.rrd"
    os.mkfifo(rrd)
    assert "not a regular file" in _refused(_cli("run", "empty", "--planner", "straight", "--rerun", str(rrd)))
    assert not (tmp_path / "o").exists()


def test_a_fifo_or_a_device_as_the_log_is_refused_at_once(world, tmp_path):
    out = tmp_path / "d"
    assert main(_bench(world, out, "--seeds", "0")) == 0
    (out / bench.EPISODES).unlink()
    os.mkfifo(out / bench.EPISODES)
    assert "FIFO" in _refused(_cli(*_bench(world, out, "--resume")))
    assert "FIFO" in _refused(_report(out))
    (out / bench.EPISODES).unlink()
    (out / bench.EPISODES).symlink_to("/dev/zero")
    assert "is a symlink" in _refused(_cli(*_bench(world, out, "--resume")))
    assert "character device" in _refused(_report(out))


def _report(out: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "quadplan.report", str(out), "--no-plots"], capture_output=True,
                          text=True, timeout=120, env=dict(os.environ, MUJOCO_GL="disable"))


# -- the log as the truth ---------------------------------------------------------------------------


def _edit(out: Path, change) -> None:
    lines = (out / bench.EPISODES).read_text().splitlines()
    lines = change(lines)
    (out / bench.EPISODES).write_text("".join(x + "\n" for x in lines) + "\n")


def _set(field: str, raw: str):
    """Replace the JSON value of `field` in the first line by the literal text `raw`."""
    def change(lines):
        rec = json.loads(lines[0])
        rec[field] = "@@"
        lines[0] = json.dumps(rec).replace('"@@"', raw)
        return lines
    return change


@pytest.mark.parametrize("change, problem", [
    (_set("sim_time", "NaN"), "not a number"),
    (_set("path_length", "Infinity"), "not a number"),
    (_set("control_effort", "1e999"), "non-finite"),
    (_set("sim_time", "-1.5"), "sim_time = -1.5 is out of range"),
    (_set("seed", "-3"), "seed = -3 is out of range"),
    (_set("seed", "1" + "0" * 30), "is out of range"),
    (_set("condition", "5"), "condition is int"),
    (_set("condition", '{"a": 1}'), "condition is dict"),
    (_set("error", json.dumps("x" * 10_000_000)), "longer than"),
    (_set("trajectory", '"../../etc/passwd"'), "is not a file in trajectories/"),
    (_set("planner_params", "[" * 5000 + "]" * 5000), "nested too deeply"),
    (lambda lines: lines + [lines[0].replace('"status":"success"', '"status":"collision"')], "a second record of"),
])
def test_an_edited_log_is_refused_naming_the_line(world, tmp_path, capsys, change, problem):
    out = tmp_path / "d"
    assert main(_bench(world, out)) == 0
    _edit(out, change)
    capsys.readouterr()
    assert main(_bench(world, out, "--resume")) == 2
    err = one_line_error(capsys)
    assert problem in err and "line " in err and len(err) < 600


def test_a_log_that_is_a_directory_and_a_run_json_that_is_not_one_are_refused(world, tmp_path, capsys):
    out = tmp_path / "d"
    assert main(_bench(world, out)) == 0
    run_json = (out / bench.RUN_JSON).read_text()
    for text, problem in (("[1, 2]", "a list, not an object"), ('{"plugins": 7}', "plugins is not a list"),
                          ('{"inputs": {"w": 3}}', "inputs is not a table")):
        (out / bench.RUN_JSON).write_text(text)
        capsys.readouterr()
        assert main(_bench(world, out, "--resume")) == 2
        assert problem in one_line_error(capsys)
    (out / bench.RUN_JSON).write_text(run_json)
    (out / bench.EPISODES).unlink()
    (out / bench.EPISODES).mkdir()
    assert main(_bench(world, out, "--resume")) == 2
    assert "is a directory" in one_line_error(capsys)


# -- every bad input one line -----------------------------------------------------------------------


@pytest.mark.parametrize("args, where", [
    (["bench", "--episode-timeout", "1e308"], "--episode-timeout"),
    (["bench", "--episode-timeout", "1e10"], "--episode-timeout"),
    (["bench", "--out", "/proc/quadplan-test"], "--out"),
    (["bench", "--out", "/tmp/" + "x" * 300], "--out"),
    (["bench", "--out", "/tmp/" + "/".join(["y" * 200] * 25)], "--out"),
    (["bench", "--out", ""], "--out"),
    (["bench", "--seeds", "١٢"], "--seeds"),
    (["bench", "--scenarios", "crossing", "--seeds", "0-1000000"], "--seeds"),
    (["bench", "--scenarios", "crossing", "--seeds", "0-999999"], "worlds in one sweep"),
    (["bench", "--workers", "١"], "--workers"),
    (["run", "empty", "--planner", "straight", "--planner-rate", "1e-300"], "--planner-rate"),
    (["run", "empty", "--planner", "straight", "--planner-rate", "1e308"], "--planner-rate"),
    (["run", "empty", "--planner", "straight", "--planner-rate", "30"], "--planner-rate"),
    (["run", "empty", "--planner", "straight", "--gust", "6"], "--gust"),
    (["run", "empty", "--planner", "straight", "--seed", "99999999999999999999"], "--seed"),
    (["run", "empty", "--planner", "straight", "--seed", "١٢"], "--seed"),
    (["run", "empty", "--planner", "straight", "--rerun", "/proc/x.rrd"], "--rerun"),
    (["run", "empty", "--planner", "straight", "--plugin", "/etc/passwd"], "--plugin"),
])
def test_bad_input_is_one_line_and_writes_nothing(tmp_path, args, where, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(args) == 2
    assert where in one_line_error(capsys)
    assert _files(tmp_path) == []


def test_rerun_into_a_directory_named_rrd_fails_before_flying(tmp_path, capsys):
    (tmp_path / "d.rrd").mkdir()
    assert main(["run", "empty", "--planner", "straight", "--rerun", str(tmp_path / "d.rrd")]) == 2
    assert "not a regular file" in one_line_error(capsys)
    assert capsys.readouterr().out == ""


def test_defaults_shown_as_auto_are_accepted_as_values():
    from quadplan.planners import make_planner

    assert make_planner("fcdapf[k_a=auto,k_rd=auto]").label == "fcdapf"
    assert make_planner("fcdapf[follow=auto,capture=auto]").label == "fcdapf"
    assert make_planner("fcdapf[k_a=2]").label == "fcdapf[k_a=2]"


def test_a_plugin_file_imports_its_sibling_module_in_every_worker(world, tmp_path):
    plug = tmp_path / "plug"
    plug.mkdir()
    (plug / "helper_speed.py").write_text("SPEED = 0.7\n")
    (plug / "sib.py").write_text(
        "from helper_speed import SPEED\n"
        "from quadplan.planners import register\n"
        "from quadplan.planners.straight import Straight\n\n\n"
        "@register\nclass Sib(Straight):\n    name = 'test-sib'\n    description = 'straight at a sibling speed'\n\n"
        "    def __init__(self, speed: float = SPEED):\n        super().__init__(speed)\n")
    out = tmp_path / "d"
    assert main(["bench", "--plugin", str(plug / "sib.py"), "--planners", "test-sib", "--scenarios", world,
                 "--seeds", "0-1", "--workers", "2", "--out", str(out), "--quiet"]) == 0
    assert [r["status"] for r in rows(out)] == ["success", "success"]


def test_the_report_command_rewrites_a_directory_and_refuses_a_missing_one(world, tmp_path, capsys):
    out = tmp_path / "d"
    assert main(_bench(world, out)) == 0
    (out / "summary.md").unlink()
    assert main(["report", str(out), "--no-plots"]) == 0
    assert (out / "summary.md").is_file()
    capsys.readouterr()
    assert main(["report", str(tmp_path / "nothing")]) == 2
    assert "no episodes.jsonl" in one_line_error(capsys)


def test_a_report_that_cannot_be_written_is_one_line(world, tmp_path, capsys, monkeypatch):
    out = tmp_path / "d"
    assert main(_bench(world, out)) == 0
    capsys.readouterr()

    def read_only(path, data):
        raise OSError(errno.EROFS, "Read-only file system", str(path))

    monkeypatch.setattr(bench, "atomic_write", read_only)
    monkeypatch.setattr("quadplan.sweeps.episodelog.atomic_write", read_only)
    assert main(["report", str(out), "--no-plots"]) == 2
    assert "cannot write the report: Read-only file system" in one_line_error(capsys)


def test_a_cold_kernel_cache_is_said_and_filled_once_in_the_driver(monkeypatch, capsys):
    from quadplan import kernels

    flown = []
    monkeypatch.setattr(kernels, "cold", lambda: True)
    monkeypatch.setattr("quadplan.flight.sim.run_episode", lambda world, name, **kw: flown.append((world.name, name,
                                                                                            kw["condition"])))
    bench.warm_kernels()
    err = capsys.readouterr().err
    assert err.startswith("compiling quadplan's numba kernels once") and "compiled in" in err
    assert flown == ([("paper-dynamic", p, "noisy") for p in bench.WARM_UP_PLANNERS]
                     + [("window-beam-ball", p, "oracle") for p in bench.WARM_UP_PLANNERS_3D]
                     + [("paper-dynamic", "straight", "depth")])
    monkeypatch.setattr(kernels, "cold", lambda: False)
    bench.warm_kernels()
    assert capsys.readouterr().err == ""

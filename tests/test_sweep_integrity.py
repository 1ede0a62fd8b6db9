"""Sweeps under hostile use: two sweeps on one directory, a hand-edited log, out-of-range seeds, a
results directory that cannot be made, an unwritable recording path, and the viewer's bind address."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from quadplan.cli import VIEWER_BIND, main, viewer_command
from quadplan.sweeps import bench
from tests.helpers import SLOW_PLANNER as SLOW
from tests.helpers import TINY, one_line_error


def test_a_second_sweep_on_a_busy_directory_is_refused_with_the_holders_pid(world, tmp_path, capsys):
    out = tmp_path / "res"
    slow = tmp_path / "slow.py"
    slow.write_text(SLOW)
    cmd = [sys.executable, "-m", "quadplan", "bench", "--plugin", str(slow), "--planners", "test-slow",
           "--scenarios", world, "--seeds", "0-5", "--workers", "1", "--out", str(out), "--quiet"]
    first = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
                             env=dict(os.environ, MUJOCO_GL="disable"))
    try:
        deadline = time.monotonic() + 60
        log = out / bench.EPISODES
        while time.monotonic() < deadline and not (log.exists() and log.read_bytes().count(b"\n") >= 1):
            time.sleep(0.02)
        assert main(cmd[3:] + ["--resume"]) == 2
        assert f"in use by another sweep (pid {first.pid})" in one_line_error(capsys)
    finally:
        os.killpg(first.pid, signal.SIGKILL)     # a crash: the kernel drops the lock with the process
        first.wait()
    kept = log.read_bytes().count(b"\n")
    assert kept < 6, "the first sweep should still have been running"
    assert main(cmd[3:] + ["--resume"]) == 0
    lines = [json.loads(x) for x in log.read_text().splitlines()]
    assert len(lines) == 6 and len({(r["scenario"], r["seed"]) for r in lines}) == 6 and kept >= 1
    from quadplan.planners import REGISTRY

    REGISTRY.pop("test-slow", None)


def test_a_hand_edited_line_missing_fields_is_named_on_resume_and_in_the_report(world, tmp_path, capsys):
    out = tmp_path / "res"
    args = ["bench", "--planners", "straight", "--scenarios", world, "--seeds", "0-2", "--workers", "1",
            "--out", str(out), "--quiet"]
    assert main(args) == 0
    log = out / bench.EPISODES
    recs = [json.loads(x) for x in log.read_text().splitlines()]
    del recs[1]["sim_time"]
    recs[2]["status"] = "great"
    log.write_text("".join(json.dumps(r) + "\n" for r in recs))
    capsys.readouterr()
    assert main(args + ["--resume"]) == 2
    assert "line 2: not an episode record (missing sim_time)" in one_line_error(capsys)
    from quadplan.outputs import report

    assert report.main([str(out), "--no-plots"]) == 2
    assert "line 2" in one_line_error(capsys)
    del recs[1]
    log.write_text("".join(json.dumps(r) + "\n" for r in recs))
    assert report.main([str(out), "--no-plots"]) == 2
    assert "line 2: not an episode record (status 'great' is not one of success" in one_line_error(capsys)


@pytest.mark.parametrize("extra, what", [
    (["--seeds", f"0-{2**31}"], f"seeds go up to {2**31 - 1}"),
    (["--seeds", "99999999999999999999"], "seeds go up to"),
    (["--episode-timeout", "0"], "--episode-timeout"),
    (["--episode-timeout", "inf"], "--episode-timeout"),
])
def test_out_of_range_sweep_options(extra, what, world, tmp_path, capsys):
    out = tmp_path / "res"
    assert main(["bench", "--planners", "straight", "--scenarios", world, "--out", str(out), *extra]) == 2
    assert what in one_line_error(capsys)
    assert not out.exists()


def test_an_out_that_cannot_be_created_is_one_line_and_nothing_is_written(world, tmp_path, capsys):
    blocker = tmp_path / "a-file"
    blocker.write_text("x")
    for out in (blocker / "res", tmp_path / ("x" * 300)):
        assert main(["bench", "--planners", "straight", "--scenarios", world, "--out", str(out)]) == 2
        assert "--out" in one_line_error(capsys)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a-file", "tiny.toml"]


def test_long_scenario_paths_make_bounded_file_names(tmp_path):
    deep = tmp_path / ("d" * 200) / ("w" * 200)
    deep.mkdir(parents=True)
    path = deep / ("world-" + "n" * 200 + ".toml")
    path.write_text(TINY)
    sweep = bench.plan_sweep("straight", [str(path)], "0")
    res = bench.run_sweep(sweep, tmp_path / "res", workers=1, progress="none")
    assert res.ran == 1
    (rec,) = [json.loads(x) for x in (tmp_path / "res" / bench.EPISODES).read_text().splitlines()]
    assert rec["status"] == "success" and (tmp_path / "res" / rec["trajectory"]).exists()
    for p in (tmp_path / "res").rglob("*"):
        assert len(p.name) < 160


def test_negative_seed_and_unwritable_recording_are_refused_before_flying(tmp_path, capsys):
    assert main(["run", "empty", "--planner", "straight", "--seed", "-1"]) == 2
    assert "--seed" in one_line_error(capsys)
    locked = tmp_path / "ro"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        if os.access(locked, os.W_OK):       # root ignores permission bits: use a path under a file
            target = tmp_path / "f"
            target.write_text("")
            rrd = target / "x.rrd"
        else:
            rrd = locked / "x.rrd"
        t0 = time.perf_counter()
        assert main(["run", "paper-static", "--planner", "fcdapf", "--rerun", str(rrd)]) == 2
        assert "--rerun" in one_line_error(capsys) and time.perf_counter() - t0 < 5   # nothing flew
    finally:
        locked.chmod(0o700)


def _listening(port: int) -> list[str]:
    """Local addresses listening on `port` (IPv4 and IPv6), from the kernel's socket tables."""
    found = []
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        with open(table) as f:
            for row in f.read().splitlines()[1:]:
                local, state = row.split()[1], row.split()[3]
                addr, p = local.rsplit(":", 1)
                if int(p, 16) == port and state == "0A":
                    found.append(addr)
    return found


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_the_viewer_listens_on_loopback_only(tmp_path):
    """`quadplan view`'s command line, run for real as a web viewer (no display here): every socket it
    listens on is 127.0.0.1."""
    from quadplan.outputs.record import rerun_executable

    rrd = tmp_path / "e.rrd"
    assert main(["run", "empty", "--planner", "straight", "--rerun", str(rrd)]) == 0
    cmd = viewer_command(rerun_executable(), str(rrd))
    assert cmd[1:3] == ["--bind", VIEWER_BIND] and VIEWER_BIND == "127.0.0.1"
    grpc, web = _free_port(), _free_port()
    # Its own process group: the `rerun` entry point starts the viewer binary as a child process.
    proc = subprocess.Popen([*cmd[:-1], "--web-viewer", "--port", str(grpc), "--web-viewer-port", str(web),
                             str(rrd)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and not (_listening(grpc) and _listening(web)):
            time.sleep(0.1)
        addresses = _listening(grpc) + _listening(web)
        assert addresses, "the viewer did not start listening"
        assert set(addresses) == {"0100007F"}, addresses      # 127.0.0.1, little-endian hex
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and (_listening(grpc) or _listening(web)):
        time.sleep(0.1)
    assert not (_listening(grpc) or _listening(web)), "the viewer outlived the test"


def test_viewer_command_is_what_view_runs(monkeypatch, tmp_path, capsys):
    rrd = tmp_path / "x.rrd"
    rrd.write_bytes(b"")
    calls = []
    monkeypatch.setattr(subprocess, "call", lambda cmd: calls.append(cmd) or 0)
    assert main(["view", str(rrd)]) == 0
    assert calls and calls[0][1:] == ["--bind", "127.0.0.1", str(rrd)]
    assert "--bind 127.0.0.1 --web-viewer" in capsys.readouterr().out


def test_run_json_command_is_recorded_as_typed(world, tmp_path):
    out = tmp_path / "res"
    assert main(["bench", "--planners", "straight", "--scenarios", world, "--seeds", "0", "--workers", "1",
                 "--out", str(out), "--quiet"]) == 0
    run = json.loads((out / "run.json").read_text())
    assert not run["command"].endswith("--resume") and "--quiet" in run["command"]
    assert Path(out / ".lock").read_text() == ""           # released

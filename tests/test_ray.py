"""The Ray executor on a real Ray cluster that the tests start themselves on loopback: a head node and a
second worker node (`ray start`), torn down at the end. Identical records to the local executor, a
plug-in planner on Ray, the driver's kernel backend on the workers, a worker process killed with
SIGKILL mid-episode, resume after the driver is killed, a bad address, and Ray missing. And the local
instance quadplan starts itself: what listens (loopback only), its token, and nothing of it left
seconds after its driver is SIGKILLed."""

from __future__ import annotations

import contextlib
import json
import os
import secrets
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from quadplan import kernels
from quadplan.cli import main
from quadplan.sweeps import bench
from tests.helpers import SLOW_PLANNER as SLOW
from tests.helpers import rows, stable

pytest.importorskip("ray")   # CI installs the test extra, which brings Ray: there this never skips

LOOPBACK = {"127.0.0.1", "::ffff:127.0.0.1", "::1"}
# Every process of the local instance that may listen, and each only on loopback: the driver's and every
# worker's gRPC server, gcs_server, the raylet (node manager and object manager) and the runtime-env
# agent (HTTP). The dashboard head, the dashboard agent, the monitor and the log monitor listen nowhere.
MAY_LISTEN = {"driver", "gcs_server", "raylet", "ray::RuntimeEnvAgent", "ray::_Actor", "ray::IDLE"}
MUST_LISTEN = {"driver", "gcs_server", "raylet", "ray::RuntimeEnvAgent", "ray::_Actor"}

def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _ray(*args, env=None):
    exe = Path(sys.executable).with_name("ray")
    return subprocess.run([str(exe), *args], capture_output=True, text=True, timeout=180, env=env)


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """`ray start --head` on 127.0.0.1 with one CPU, and a second node joining it with one CPU, with token
    authentication and a token of their own (`ray start` makes none since Ray 2.61, and one in ~/.ray, left by an
    earlier local cluster or not, is not this test's to rely on)."""
    pids = tmp_path_factory.mktemp("pids")
    env = dict(os.environ, RAY_AUTH_MODE="token", RAY_AUTH_TOKEN=secrets.token_hex(32), RAY_worker_niceness="0",
               QUADPLAN_TEST_PIDS=str(pids), MUJOCO_GL="disable")
    env.pop("RAY_AUTH_TOKEN_PATH", None)
    port = _free_port()
    head = _ray("start", "--head", "--node-ip-address", "127.0.0.1", "--port", str(port), "--num-cpus", "1",
                "--include-dashboard", "false", "--disable-usage-stats", env=env)
    assert head.returncode == 0, head.stderr[-2000:]
    try:
        node = _ray("start", "--address", f"127.0.0.1:{port}", "--node-ip-address", "127.0.0.1", "--num-cpus", "1",
                    env=env)
        assert node.returncode == 0, node.stderr[-2000:]
        yield {"address": f"127.0.0.1:{port}", "env": env, "pids": pids}
    finally:
        _ray("stop", "--force", env=env)


def quadplan(*args, env, timeout=600):
    return subprocess.run([sys.executable, "-m", "quadplan", *args], capture_output=True, text=True, env=env,
                          timeout=timeout)


def by_key(recs):
    return {(r["scenario"], r["planner"], r["seed"]): stable(r) for r in recs}


def test_records_on_a_two_node_cluster_equal_the_local_executors(cluster, world, tmp_path):
    sweep = ["--planners", "straight,apf,fcdapf[k_rd=4]", "--scenarios", f"{world},paper-dynamic", "--seeds", "0-1",
             "--quiet"]
    on_ray = quadplan("bench", *sweep, "--executor", "ray", "--ray-address", cluster["address"],
                      "--out", str(tmp_path / "ray"), env=cluster["env"])
    assert on_ray.returncode == 0, on_ray.stderr[-2000:]
    local = quadplan("bench", *sweep, "--workers", "2", "--out", str(tmp_path / "local"), env=cluster["env"])
    assert local.returncode == 0, local.stderr[-2000:]
    a, b = by_key(rows(tmp_path / "ray")), by_key(rows(tmp_path / "local"))
    assert len(a) == 12 and a == b
    run = json.loads((tmp_path / "ray" / "run.json").read_text())
    assert run["executor"] == "ray" and run["ray_address"] == cluster["address"]
    assert run["ray_nodes"] == 2 and run["ray_resources"]["CPU"] == 2.0 and run["ray_version"]


def test_a_plugin_planner_reaches_the_ray_workers(cluster, world, tmp_path):
    plugin = tmp_path / "slow_planner.py"
    (tmp_path / "slow_sibling.py").write_text("SIBLING = True\n")   # shipped with the file it sits beside
    plugin.write_text("from slow_sibling import SIBLING  # noqa: F401\n" + SLOW)
    out = tmp_path / "res"
    env = dict(cluster["env"], QUADPLAN_TEST_PIDS="")
    p = quadplan("bench", "--plugin", str(plugin), "--planners", "test-slow,straight", "--scenarios", world,
                 "--seeds", "0-1", "--executor", "ray", "--ray-address", cluster["address"], "--out", str(out),
                 "--quiet", env=env)
    assert p.returncode == 0, p.stderr[-2000:]
    recs = rows(out)
    assert sorted(r["planner"] for r in recs) == ["straight", "straight", "test-slow", "test-slow"]
    assert all(r["status"] == "success" for r in recs)
    slow = {r["seed"]: stable(r) for r in recs if r["planner"] == "test-slow"}
    fast = {r["seed"]: stable(r) for r in recs if r["planner"] == "straight"}
    for s in (0, 1):   # the same flight: the plug-in only sleeps
        assert {k: v for k, v in slow[s].items() if k not in ("planner", "trajectory")} == \
            {k: v for k, v in fast[s].items() if k not in ("planner", "trajectory")}


def test_the_drivers_kernel_backend_reaches_the_workers(cluster, world, tmp_path):
    """A driver whose backend is not the one the cluster's nodes would choose sends its own, and the
    planner on the workers sees it."""
    theirs = "python" if cluster["env"].get("QUADPLAN_BACKEND") == "python" or \
        cluster["env"].get("QUADPLAN_PURE_PYTHON") else "compiled"
    ours = {"python": "compiled", "compiled": "python"}[theirs]
    seen = tmp_path / "seen"
    seen.mkdir()
    plugin = tmp_path / "backend_planner.py"
    plugin.write_text(f"""
import os
import secrets
from quadplan import kernels
from quadplan.planners import register
from quadplan.planners.straight import Straight


@register
class Seen(Straight):
    name = "test-backend"

    def reset(self, *args, **kwargs):
        with open(os.path.join({str(seen)!r}, str(os.getpid())), "w") as f:
            f.write(kernels.BACKEND)
        return super().reset(*args, **kwargs)
""")
    env = dict(cluster["env"], QUADPLAN_BACKEND=ours, QUADPLAN_TEST_PIDS="")
    p = quadplan("bench", "--plugin", str(plugin), "--planners", "test-backend", "--scenarios", world, "--seeds",
                 "0-1", "--executor", "ray", "--ray-address", cluster["address"], "--out", str(tmp_path / "res"),
                 "--quiet", env=env)
    assert p.returncode == 0, p.stderr[-2000:]
    assert all(r["status"] == "success" for r in rows(tmp_path / "res"))
    assert {f.read_text() for f in seen.iterdir()} == {ours}


def test_a_worker_killed_mid_episode_is_retried_and_the_driver_killed_is_resumed(cluster, world, tmp_path):
    plugin = tmp_path / "slow_planner.py"
    plugin.write_text(SLOW)
    pids: Path = cluster["pids"]
    for f in pids.iterdir():
        f.unlink()
    out = tmp_path / "res"
    cmd = [sys.executable, "-m", "quadplan", "bench", "--plugin", str(plugin), "--planners", "test-slow",
           "--scenarios", world, "--seeds", "0-5", "--executor", "ray", "--ray-address", cluster["address"],
           "--out", str(out), "--quiet"]
    driver = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                              env=cluster["env"], start_new_session=True)
    try:
        deadline = time.monotonic() + 180
        while time.monotonic() < deadline and not any(pids.iterdir()):
            time.sleep(0.05)
        victim = int(next(pids.iterdir()).name)
        os.kill(victim, signal.SIGKILL)               # a Ray worker process, in the middle of an episode
        log = out / bench.EPISODES
        while time.monotonic() < deadline and not (log.exists() and log.read_text().count("\n") >= 3):
            time.sleep(0.05)
        assert log.read_text().count("\n") >= 3, "the sweep did not go on after the worker was killed"
        os.killpg(driver.pid, signal.SIGKILL)         # now the driver itself
    finally:
        if driver.poll() is None:
            os.killpg(driver.pid, signal.SIGKILL)
        driver.wait()
    kept = rows(out)
    assert 3 <= len(kept) < 6 and all(r["status"] == "success" for r in kept)   # the killed one was retried
    # Resumed locally, the sweep completes: every episode once.
    resumed = quadplan("bench", *cmd[4:cmd.index("--executor")], "--out", str(out), "--quiet", "--resume",
                       env=dict(cluster["env"], QUADPLAN_TEST_PIDS=""))
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    recs = rows(out)
    assert sorted(r["seed"] for r in recs) == list(range(6)) and all(r["status"] == "success" for r in recs)


def test_a_bad_ray_address_is_one_line_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "res"
    for address, what in (("127.0.0.1:1", "no Ray head answers there"), ("nonsense", "expected auto or HOST:PORT")):
        assert main(["bench", "--planners", "straight", "--scenarios", "empty", "--executor", "ray",
                     "--ray-address", address, "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert err.startswith("error: --ray-address") and what in err and err.count("\n") == 1
    assert main(["bench", "--planners", "straight", "--scenarios", "empty", "--ray-address", "auto",
                 "--out", str(out)]) == 2
    assert "only with --executor ray" in capsys.readouterr().err
    assert not out.exists()


def test_without_ray_installed_the_executor_is_one_line_with_the_install_command(tmp_path):
    blocker = tmp_path / "noray"
    blocker.mkdir()
    (blocker / "ray.py").write_text("raise ImportError('No module named ray')\n")
    env = dict(os.environ, PYTHONPATH=str(blocker), MUJOCO_GL="disable")
    p = quadplan("bench", "--planners", "straight", "--scenarios", "empty", "--executor", "ray",
                 "--out", str(tmp_path / "res"), env=env, timeout=120)
    assert p.returncode == 2 and p.stderr.strip() == ("error: --executor ray: Ray is not installed; "
                                                       "pip install 'quadplan[ray]'")
    assert not (tmp_path / "res").exists()


def test_losing_the_head_stops_the_sweep_with_the_resume_command(cluster, world, tmp_path):
    """Last in this module: it stops the cluster under a running sweep. The driver notices within its
    health timeout, keeps every finished episode, prints the command that resumes and exits 1; the
    sweep then completes locally."""
    plugin = tmp_path / "slow_planner.py"
    plugin.write_text(SLOW)
    out = tmp_path / "res"
    args = ["--plugin", str(plugin), "--planners", "test-slow", "--scenarios", world, "--seeds", "0-7",
            "--out", str(out), "--quiet"]
    driver = subprocess.Popen([sys.executable, "-m", "quadplan", "bench", *args, "--executor", "ray",
                               "--ray-address", cluster["address"]], stdout=subprocess.DEVNULL,
                              stderr=subprocess.PIPE, text=True, env=cluster["env"], start_new_session=True)
    try:
        log = out / bench.EPISODES
        deadline = time.monotonic() + 180
        while time.monotonic() < deadline and not (log.exists() and log.read_text().count("\n") >= 1):
            time.sleep(0.05)
        # The whole cluster goes (head, nodes, workers): what the driver sees when the head's machine or
        # the network to it is lost. (Killing the GCS alone lets running actors finish their queue.)
        assert _ray("stop", "--force", env=cluster["env"]).returncode == 0
        _, err = driver.communicate(timeout=150)
    finally:
        if driver.poll() is None:
            os.killpg(driver.pid, signal.SIGKILL)
            driver.wait()
    assert driver.returncode == 1, err[-3000:]
    lines = [x for x in err.strip().splitlines() if not x.startswith(("[", "20"))]   # progress and Ray's logs
    assert len(lines) >= 2, err[-3000:]
    assert lines[-2].startswith("lost the executor: the Ray cluster at ") and "continue with:" in lines[-2], \
        err[-3000:]
    resume = lines[-1].strip()
    assert resume.startswith("quadplan bench ") and resume.endswith("--resume") and "--executor ray" in resume
    kept = rows(out)
    assert 1 <= len(kept) < 8
    done = quadplan("bench", *args, "--resume", "--workers", "2", env=dict(cluster["env"], QUADPLAN_TEST_PIDS=""))
    assert done.returncode == 0, done.stderr[-2000:]
    assert sorted(r["seed"] for r in rows(out)) == list(range(8))


@pytest.fixture(scope="module")
def local_instance(tmp_path_factory):
    """A sweep on the local Ray instance quadplan starts, in a driver subprocess, caught mid-sweep: the
    driver and every process under it (Ray's, the watchdog) once episodes come back."""
    import psutil

    tmp = tmp_path_factory.mktemp("local")
    plugin = tmp / "slow_planner.py"
    plugin.write_text(SLOW)
    out = tmp / "res"
    env = dict(os.environ, MUJOCO_GL="disable", QUADPLAN_TEST_PIDS="")
    driver = subprocess.Popen([sys.executable, "-m", "quadplan", "bench", "--plugin", str(plugin), "--planners",
                               "test-slow", "--scenarios", "empty", "--seeds", "0-199", "--executor", "ray",
                               "--workers", "2", "--out", str(out), "--quiet"], stdout=subprocess.DEVNULL,
                              stderr=subprocess.PIPE, text=True, env=env, start_new_session=True)
    try:
        log = out / bench.EPISODES
        deadline = time.monotonic() + 180
        while time.monotonic() < deadline and driver.poll() is None and not (log.exists() and log.read_text()):
            time.sleep(0.1)
        assert driver.poll() is None and log.read_text(), driver.stderr.read()[-2000:] if driver.poll() else ""
        me = psutil.Process(driver.pid)
        yield {"driver": driver, "procs": [me, *me.children(recursive=True)]}
    finally:
        if driver.poll() is None:
            os.killpg(driver.pid, signal.SIGKILL)
        driver.wait()


def _kind(p, driver_pid: int) -> str:
    return "driver" if p.pid == driver_pid else p.name().split(".")[0]   # ray::_Actor.run -> ray::_Actor


def test_the_local_instance_listens_on_loopback_only_and_wants_its_token(local_instance):
    import urllib.error
    import urllib.request

    import psutil

    driver = local_instance["driver"]
    bound: dict = {}
    for p in local_instance["procs"]:
        for c in p.net_connections("inet"):
            if c.status == psutil.CONN_LISTEN or c.type == socket.SOCK_DGRAM:
                bound.setdefault(_kind(p, driver.pid), []).append(c.laddr)
    assert {a.ip for addrs in bound.values() for a in addrs} <= LOOPBACK, bound
    assert MUST_LISTEN <= bound.keys() <= MAY_LISTEN, bound
    assert len(bound["gcs_server"]) == 1 and len(bound["raylet"]) == 2 and len(bound["ray::RuntimeEnvAgent"]) == 1
    assert not any(c.type == socket.SOCK_DGRAM for p in local_instance["procs"] for c in p.net_connections("inet"))
    # The actors run the driver's kernel backend (this process resolves it from the same environment).
    actors = [p for p in local_instance["procs"] if _kind(p, driver.pid) == "ray::_Actor"]
    assert len(actors) == 2 and {p.environ().get("QUADPLAN_BACKEND") for p in actors} == {kernels.BACKEND}

    # Ray's token: the control store (GCS) refuses a client without it or with another; the
    # runtime-env agent's HTTP server answers 401 without it and 403 to another. The right one passes both.
    token = (Path.home() / ".ray" / "auth_token").read_text().strip()
    gcs = f"127.0.0.1:{bound['gcs_server'][0].port}"
    probe = ("from ray._raylet import GcsClient\n"
             "try:\n"
             f"    GcsClient(address={gcs!r}).internal_kv_get(b'x', None, timeout=20)\n"
             "    print('answered')\n"
             "except Exception as e:\n"
             "    print(type(e).__name__)\n")
    clean = {k: v for k, v in os.environ.items() if not k.startswith("RAY_AUTH")}
    for extra, expected in (({"RAY_AUTH_MODE": "disabled"}, "AuthenticationError"),
                            ({"RAY_AUTH_MODE": "token", "RAY_AUTH_TOKEN": "0" * 64}, "AuthenticationError"),
                            ({"RAY_AUTH_MODE": "token", "RAY_AUTH_TOKEN": token}, "answered")):
        p = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=60,
                           env={**clean, **extra})
        assert p.stdout.strip() == expected, (extra.get("RAY_AUTH_MODE"), p.stdout, p.stderr[-1000:])
    url = f"http://127.0.0.1:{bound['ray::RuntimeEnvAgent'][0].port}/get_or_create_runtime_env"
    for headers, refusal in (({}, 401), ({"Authorization": "Bearer " + "0" * 64}, 403),
                             ({"Authorization": f"Bearer {token}"}, None)):
        try:
            code = urllib.request.urlopen(urllib.request.Request(url, data=b"", headers=headers), timeout=20).status
        except urllib.error.HTTPError as e:
            code = e.code
        assert code == refusal if refusal else code not in (401, 403), (headers.keys(), code)


def test_nothing_of_the_local_instance_outlives_its_driver_killed(local_instance):
    """SIGKILL to the driver alone (not its group): Ray's fate-sharing takes gcs_server and the raylet,
    the watchdog the agents and workers (which would wait a minute), then itself, within seconds."""
    import psutil

    driver, procs = local_instance["driver"], local_instance["procs"]
    names = {p.pid: p.name() for p in procs}
    assert {"gcs_server", "raylet", "ray::DashboardAgent", "ray::RuntimeEnvAgent"} <= set(names.values())
    folders = {Path(f.path).parents[3] for p in procs if names[p.pid] == "raylet"   # DIR/ray/session_*/logs/
               for f in p.open_files() if f.path.endswith("raylet.out")}
    assert len(folders) == 1 and next(iter(folders)).name.startswith("quadplan-ray-")
    assert next(iter(folders)).stat().st_mode & 0o777 == 0o700      # Ray's own directory inside is 0777
    killed = time.monotonic()
    os.kill(driver.pid, signal.SIGKILL)
    driver.wait()

    def alive():
        left = []
        for p in procs[1:]:
            with contextlib.suppress(psutil.Error):
                if p.is_running() and p.status() != psutil.STATUS_ZOMBIE:
                    left.append(names[p.pid])
        return left

    while alive() and time.monotonic() - killed < 15:
        time.sleep(0.1)
    assert not alive(), f"left {time.monotonic() - killed:.0f} s after the driver's SIGKILL: {alive()}"
    assert not next(iter(folders)).exists()        # the instance's private directory went with it



def test_the_watchdog_finds_psutil_where_ray_keeps_it(tmp_path):
    """Ray ships psutil in ray/thirdparty_files and need not install it: the watchdog then uses that copy."""
    blocker = tmp_path / "nopsutil" / "psutil"
    blocker.mkdir(parents=True)
    (blocker / "__init__.py").write_text("raise ImportError('No module named psutil')\n")
    root = Path(__file__).resolve().parents[1]
    p = subprocess.run([sys.executable, "-c",
                        "from quadplan.sweeps.ray_watchdog import _psutil; print(_psutil().__file__)"],
                       capture_output=True, text=True, timeout=60,
                       env=dict(os.environ, PYTHONPATH=os.pathsep.join((str(blocker.parent), str(root)))))
    assert p.returncode == 0, p.stderr[-1000:]
    assert Path(p.stdout.strip()).parts[-4:] == ("ray", "thirdparty_files", "psutil", "__init__.py")

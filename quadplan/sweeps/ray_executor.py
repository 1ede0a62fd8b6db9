"""The Ray executor: a sweep's episodes on Ray actors, on this machine or on a cluster.

`quadplan bench --executor ray` starts a local Ray instance with `--workers` CPUs and stops it at the
end; `--ray-address auto` or `HOST:PORT` joins a running cluster instead (`ray start --head ...` on the
head, `ray start --address HEAD:PORT` on every other node) and leaves it running.

The local instance is as closed as Ray lets it be (`start_local`): every server of it (gcs_server,
raylet, the runtime-env agent, each worker's and the driver's gRPC server) listens on 127.0.0.1 only,
Ray's token authentication is on, there is no dashboard server and no metrics endpoint, its files and
sockets are in a private directory, and a watchdog (`quadplan.sweeps.ray_watchdog`) kills whatever of it is
left within seconds when the driver dies, even by SIGKILL.

The actors run the driver's kernel backend (`quadplan.kernels.BACKEND`, as QUADPLAN_BACKEND: in the
environment the local instance inherits, in the job's runtime environment on a cluster), so a
`QUADPLAN_BACKEND=python` sweep is python on every node.

One actor per CPU, each a long-lived worker process that keeps its compiled worlds (as the local
workers do), fed one job at a time and grouped by scenario (`ScenarioQueue`). The driver stays the
only writer of the durable log: actors only return results. Plug-ins reach every node as source: each
`--plugin` file, and a plug-in module that is a single file, is shipped to the actors, written to a
temporary directory there and imported (a plug-in package must be installed on the nodes, as quadplan
itself must be).

Faults. An actor that dies mid-episode (its process killed, its node gone): the episode is retried
once on a fresh actor, then recorded as an `error`. An episode past the wall-clock limit: its actor is
killed and the episode recorded as an error. The head or the connection lost (a cluster call fails or
does not answer within `HEALTH_TIMEOUT` s): `ExecutorLost`, and the driver stops with the command that
resumes, locally or on Ray.
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import time
from collections.abc import Iterable, Iterator
from pathlib import Path

from quadplan import kernels
from quadplan.sweeps.executor import Executor, ExecutorLost, ScenarioQueue, error_result, run_job, timeout_message
from quadplan.sweeps.suite import BenchError, Job, one_line

HEALTH_EVERY = 5.0      # s between checks that the cluster still answers while no episode finishes
HEALTH_TIMEOUT = 20.0   # s a check may take before the cluster counts as lost
STARTUP_TIMEOUT = 120.0  # s for the actors to start and import the plug-ins
INSTALL = "pip install 'quadplan[ray]'"


def check_address(address: str) -> None:
    """`auto`, or HOST:PORT where something answers: ray.init on a dead address retries for minutes."""
    import socket

    if address == "auto":
        return
    host, sep, port = address.rpartition(":")
    host = host.removeprefix("ray://").strip("[]")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise BenchError(f"--ray-address: {address!r}: expected auto or HOST:PORT")
    try:
        socket.create_connection((host, int(port)), timeout=5).close()
    except OSError as e:
        raise BenchError(f"--ray-address: {address}: no Ray head answers there ({e.strerror or e})") from None


def _import_ray():
    try:
        import ray
    except ImportError:
        raise BenchError(f"--executor ray: Ray is not installed; {INSTALL}") from None
    return ray


@contextlib.contextmanager
def _environ(**values: str):
    """os.environ with `values` set, and afterwards as it was: what the instance's processes inherit
    while it starts, and only that."""
    old = {k: os.environ.get(k) for k in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _watchdog(folder: str) -> subprocess.Popen:
    """`quadplan.sweeps.ray_watchdog` in a session of its own (a signal to the driver's group spares it), its
    stdin a pipe that only this process holds (subprocess makes it non-inheritable)."""
    root = str(Path(__file__).resolve().parents[2])
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, (root, os.environ.get("PYTHONPATH")))))
    return subprocess.Popen([sys.executable, "-m", "quadplan.sweeps.ray_watchdog", folder, str(os.getpid())],
                            stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env,
                            start_new_session=True)


def start_local(workers: int | None, env: dict[str, str]):
    """Start a local Ray instance, closed as far as Ray allows, its processes with `env` in their
    environment (a runtime_env would cost every actor seconds of start-up); return (ray, watchdog).

    - Loopback: Ray's servers listen on 127.0.0.1 only when the node address is 127.0.0.1 (its gRPC
      servers choose 127.0.0.1 over 0.0.0.0 then), but ray.init replaces a loopback node address by the
      machine's external one unless `ray_constants.ENABLE_RAY_CLUSTER` is off (Ray's loopback-only mode,
      RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0, read when Ray is imported): off while ray.init runs.
    - Token authentication: RAY_AUTH_MODE=token, which Ray reads once, when it is imported (its
      default from 2.59; the token is ~/.ray/auth_token, mode 0600, made by Ray if missing).
    - No dashboard (include_dashboard=False also leaves the agent's HTTP and metrics ports closed).
    - A private directory (mode 0700) around Ray's temporary directory, which Ray makes writable by
      everyone (as it does /tmp/ray): the session's files and Unix sockets out of other users' reach;
      the watchdog knows the instance's processes by their logs there.
    Both promises are checked afterwards: a Ray that ignores them is stopped and refused.
    """
    import tempfile
    import unittest.mock

    folder = tempfile.mkdtemp(prefix="quadplan-ray-")
    try:
        watchdog = _watchdog(folder)
    except OSError as e:
        os.rmdir(folder)
        raise BenchError(f"--executor ray: cannot start the watchdog: {one_line(e)}") from None
    # Ray's default nice 15 for its workers makes episodes several times slower on a loaded machine.
    nice = "RAY_worker_niceness"   # Ray's spelling
    with _environ(**env, **{"RAY_AUTH_MODE": "token", nice: os.environ.get(nice, "0")}):
        try:
            ray = _import_ray()
            from ray._private import ray_constants
            from ray._private.authentication.authentication_utils import is_token_auth_enabled

            with unittest.mock.patch.object(ray_constants, "ENABLE_RAY_CLUSTER", False):
                # address="local": a new instance, even if a cluster runs on this machine.
                ray.init(address="local", num_cpus=workers or os.cpu_count() or 1, include_dashboard=False,
                         _node_ip_address="127.0.0.1", _temp_dir=os.path.join(folder, "ray"),
                         log_to_driver=False, configure_logging=False, object_store_memory=256 * 1024**2)
            node = ray.util.get_node_ip_address()
            if node != "127.0.0.1" or not is_token_auth_enabled():
                raise RuntimeError(f"Ray {ray.__version__} started with node address {node} and token "
                                   f"authentication {'on' if is_token_auth_enabled() else 'off'}; "
                                   "quadplan needs 127.0.0.1 and on")
        except BaseException:
            with contextlib.suppress(Exception):
                sys.modules["ray"].shutdown()
            watchdog.stdin.close()
            raise
    return ray, watchdog


MAX_SIBLINGS_BYTES = 4 * 2**20   # the .py files shipped beside a --plugin file, in all


def plugin_sources(plugins: Iterable[str]) -> list[tuple[str, str, str, dict[str, str]]]:
    """(reference, file name, source, {sibling file name: source}) of every plug-in that can be shipped:
    a file goes with the .py modules beside it (it may import them, as it can here), up to
    MAX_SIBLINGS_BYTES; a single-file module alone."""
    import importlib

    from quadplan.common import safeio
    from quadplan.sweeps.plugins import is_file

    out = []
    for ref in plugins:
        if is_file(ref):
            path = Path(ref).expanduser().resolve()
            siblings, total = {}, 0
            for other in sorted(path.parent.glob("*.py")):
                if other != path and safeio.is_regular(other):
                    total += other.stat().st_size
                    if total > MAX_SIBLINGS_BYTES:
                        break
                    siblings[other.name] = other.read_text()
            out.append((ref, path.name, path.read_text(), siblings))
            continue
        module = importlib.import_module(ref)
        path = Path(getattr(module, "__file__", "") or "")
        if path.is_file() and path.name != "__init__.py":
            out.append((ref, f"{ref}.py", path.read_text(), {}))
        # A package: it must be installed on the nodes, as quadplan is.
    return out


class _Actor:
    """Runs in a Ray worker process: plug-ins imported once, then one episode per call."""

    def __init__(self, sources, observer_factory):
        import tempfile

        os.environ.setdefault("MUJOCO_GL", "disable")
        from quadplan.sweeps.plugins import load_plugins

        self.observer_factory = observer_factory
        self.error = None
        folder = Path(tempfile.mkdtemp(prefix="quadplan-plugins-"))
        refs = []
        for k, (ref, name, text, siblings) in enumerate(sources):
            if name == f"{ref}.py":              # a module: importable by its own name from `folder`
                (folder / name).write_text(text)
                refs.append(ref)
            else:                                # a file: its own subfolder, so equal names do not clash,
                (folder / str(k)).mkdir()        # with the modules that were beside it
                for sibling, code in siblings.items():
                    (folder / str(k) / sibling).write_text(code)
                (folder / str(k) / name).write_text(text)
                refs.append(str(folder / str(k) / name))
        sys.path.insert(0, str(folder))
        try:
            load_plugins(refs)
        except BaseException as e:  # every job then reports it
            self.error = f"importing planner plug-ins on {os.uname().nodename}: {one_line(e)}"

    def ready(self) -> int:
        return os.getpid()

    def run(self, job: Job, config) -> dict:
        if self.error is not None:
            return error_result(job, self.error, config)
        try:
            return run_job(job, config, self.observer_factory)
        except BaseException as e:  # SystemExit / KeyboardInterrupt from plug-in code outside the loop
            return error_result(job, f"{one_line(e)} raised outside the episode loop", config)


class RayExecutor(Executor):
    name = "ray"

    def __init__(self, workers: int | None, observer_factory=None, plugins: Iterable[str] = (),
                 episode_timeout: float | None = None, address: str | None = None):
        if address is not None:
            _import_ray()
            check_address(address)
        self.address, self.local = address, address is None
        self.episode_timeout = episode_timeout
        self.observer_factory = observer_factory
        self.sources = plugin_sources(plugins)
        self.t_start = time.perf_counter()
        self.watchdog = None
        backend = {"QUADPLAN_BACKEND": kernels.BACKEND}
        try:
            if self.local:
                self.ray, self.watchdog = start_local(workers, backend)
            else:
                self.ray = _import_ray()
                self.ray.init(address=address, runtime_env={"env_vars": backend}, log_to_driver=False,
                              configure_logging=False)
        except BenchError:
            raise
        except Exception as e:
            with contextlib.suppress(Exception):
                sys.modules["ray"].shutdown()
            where = "--executor ray" if self.local else f"--ray-address: {address}"
            raise BenchError(f"{where}: cannot start or join Ray: {one_line(e).splitlines()[0][:300]}") from None
        ray = self.ray
        cpus = int(ray.cluster_resources().get("CPU", 1))
        self.n = max(1, min(workers or cpus, cpus))
        self._remote = ray.remote(num_cpus=1, max_restarts=0, max_task_retries=0)(_Actor)
        self.actors = [self._new_actor() for _ in range(self.n)]
        try:
            ray.get([a.ready.remote() for a in self.actors], timeout=STARTUP_TIMEOUT)
        except Exception as e:
            self.kill()
            raise BenchError(f"--executor ray: the actors did not start: {one_line(e)[:300]}") from None
        self.startup_s = time.perf_counter() - self.t_start

    def _new_actor(self):
        # Creating an actor registers it with the cluster's control store (GCS), which blocks while the
        # head is gone: bounded like every other call that needs the head.
        return self._bounded(lambda: self._remote.remote(self.sources, self.observer_factory), "creating a worker")

    def _bounded(self, fn, what: str):
        """fn() in a daemon thread, at most HEALTH_TIMEOUT s: Ray retries a lost head for a minute and then
        ends the whole process, so the driver must notice first (and a hung thread must not keep it)."""
        import threading

        box: dict = {}

        def call():
            try:
                box["value"] = fn()
            except BaseException as e:  # handed to the caller's thread
                box["error"] = e

        thread = threading.Thread(target=call, daemon=True, name="quadplan-ray-call")
        thread.start()
        thread.join(HEALTH_TIMEOUT)
        where = self.address or "local"
        if thread.is_alive():
            raise ExecutorLost(f"the Ray cluster at {where} does not answer ({what})")
        if "error" in box:
            raise ExecutorLost(f"the Ray cluster at {where} failed ({what}: {one_line(box['error'])[:200]})")
        return box["value"]

    def info(self) -> dict:
        ray = self.ray
        info = {"executor": self.name, "workers": self.n, "ray_address": self.address or "local",
                "ray_startup_s": round(self.startup_s, 3)}
        with contextlib.suppress(Exception):
            info["ray_version"] = ray.__version__
            info["ray_resources"] = {k: v for k, v in ray.cluster_resources().items() if not k.startswith("node:")}
            info["ray_nodes"] = sum(1 for n in ray.nodes() if n.get("Alive"))
        return info

    def run(self, jobs: Iterable[Job], config) -> Iterator[tuple[Job, dict]]:
        ray = self.ray
        pending = ScenarioQueue(jobs)
        retried: set = set()
        flying: dict = {}            # ObjectRef -> (actor index, job, deadline)
        last: list = [None] * len(self.actors)

        def feed(i: int) -> None:
            if pending:
                job = pending.pop(last[i])
                last[i] = job.scenario
                deadline = time.monotonic() + self.episode_timeout if self.episode_timeout else float("inf")
                flying[self.actors[i].run.remote(job, config)] = (i, job, deadline)

        for i in range(len(self.actors)):
            feed(i)
        checked = time.monotonic()
        while flying:
            wait_for = min(HEALTH_EVERY, max(0.0, min(d for _, _, d in flying.values()) - time.monotonic()))
            try:
                done, _ = ray.wait(list(flying), num_returns=1, timeout=wait_for)
            except Exception as e:
                raise ExecutorLost(f"Ray: {one_line(e)[:300]}") from None
            now = time.monotonic()
            if not done and now - checked >= HEALTH_EVERY:
                self._check_alive()
                checked = now
            for ref in done:
                i, job, _ = flying.pop(ref)
                try:
                    result = ray.get(ref)
                except ray.exceptions.RayActorError as e:   # the worker process or its node died
                    self._check_alive()                     # a dead head also kills every actor
                    self.actors[i] = self._new_actor()
                    if job not in retried:
                        retried.add(job)
                        pending.push_front(job)
                        feed(i)
                        continue
                    result = error_result(job, f"Ray worker died during the episode, twice ({type(e).__name__})",
                                          config)
                except Exception as e:
                    raise ExecutorLost(f"Ray: {one_line(e)[:300]}") from None
                feed(i)
                yield job, result
            for ref, (i, job, deadline) in list(flying.items()):
                if now >= deadline:              # hung: kill its actor, record the episode, go on
                    del flying[ref]
                    self._bounded(lambda a=self.actors[i]: ray.kill(a, no_restart=True), "stopping a hung worker")
                    self.actors[i] = self._new_actor()
                    feed(i)
                    yield job, error_result(job, timeout_message(self.episode_timeout), config)

    def _check_alive(self) -> None:
        """A cheap call to the cluster's control store (GCS), bounded so that a dead head cannot hang us."""
        alive = self._bounded(lambda: sum(1 for n in self.ray.nodes() if n.get("Alive")), "listing its nodes")
        if not alive:
            raise ExecutorLost(f"the Ray cluster at {self.address or 'local'} has no live node")

    def close(self) -> None:
        self.kill()

    def kill(self) -> None:
        ray, actors = self.ray, getattr(self, "actors", [])
        self.actors = []

        def stop():
            for a in actors:
                with contextlib.suppress(Exception):
                    ray.kill(a, no_restart=True)
            ray.shutdown()      # a local instance stops with the driver's connection; a cluster stays

        with contextlib.suppress(ExecutorLost):
            self._bounded(stop, "shutting down")
        if self.watchdog is not None:       # the watchdog removes whatever shutdown left, then exits
            self.watchdog.stdin.close()
            with contextlib.suppress(subprocess.TimeoutExpired):
                self.watchdog.wait(HEALTH_TIMEOUT)
            self.watchdog = None

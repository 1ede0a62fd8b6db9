"""Executors: where a sweep's episodes run. One interface, `Executor`; the local one here, Ray's in
`quadplan.sweeps.ray_executor`.

An executor is handed the jobs and yields `(job, result)` as they finish, in any order; `close()` stops
it politely when the jobs are done, `kill()` at once (Ctrl-C: the episodes in flight are lost and rerun
on resume). `result` is what `run_job` returns: {"record", "trajectory", "observer"}. Whatever goes
wrong with an episode (the planner raises, the world does not build, the worker dies or hangs past the
wall-clock limit) comes back as an `error` record, and the executor goes on.

Local workers are spawned processes (`multiprocessing` "spawn": MuJoCo and fork do not mix), also
when there is only one, fed one job at a time over a pipe, so a worker that dies (a segfault, the OOM
killer, `os._exit`) or hangs costs exactly the episode it held. Jobs are grouped by scenario and a
worker keeps to one scenario while it has jobs, so each process compiles a world once. Records do not
depend on the executor or the number of workers: each episode builds its own world and planner from
(scenario, planner, seed).
"""

from __future__ import annotations

import contextlib
import math
import multiprocessing
import os
import signal
import time
from abc import ABC, abstractmethod
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from dataclasses import asdict
from multiprocessing.connection import wait

from quadplan.sweeps.suite import Job, one_line

os.environ.setdefault("MUJOCO_GL", "disable")  # workers never render; dm_control warns without it

TRAJECTORY_RATE = 10.0  # Hz: enough for a figure, a fifth of the 50 Hz telemetry

ObserverFactory = Callable[["Job", object], object]
"""`factory(job, scenario) -> observer | None`, called in the worker for every episode (it must be
picklable: a module-level function or an instance of a module-level class). The observer is passed to
`run_episode`; if it has `episode_done(episode)`, that is called after the episode, in the worker, and
whatever it returns (JSON-able) is stored in the line as `observer`. This is where rerun recordings of
selected episodes plug in."""


class ExecutorLost(RuntimeError):
    """The executor cannot go on (the Ray head or the connection to it is gone); `str(e)` says why.
    The driver keeps what finished and prints the command that resumes."""


class Executor(ABC):
    """Runs jobs and yields (job, result) as they finish."""

    name = ""

    @abstractmethod
    def run(self, jobs: Iterable[Job], config) -> Iterator[tuple[Job, dict]]:
        """Submit the jobs; yield each with its result as it finishes."""

    @abstractmethod
    def close(self) -> None:
        """Stop politely (all jobs done)."""

    @abstractmethod
    def kill(self) -> None:
        """Stop now; the jobs in flight are dropped."""

    def info(self) -> dict:
        """What run.json records about where the sweep ran."""
        return {"executor": self.name}




def error_record(job: Job, message: str, config=None, scenario=None) -> dict:
    """A record with every field (quadplan.flight.schema) for an episode that never got going (world build,
    worker death): status `error`, the one-line `message`, zero sim time."""
    from quadplan.flight.schema import empty_record

    scenario = scenario if scenario is not None else job.world
    optimal = sha = None
    if scenario is not None:
        from quadplan.flight.metrics import world_fingerprint

        sha = world_fingerprint(scenario)
        with contextlib.suppress(Exception):
            from quadplan.flight.airframe import QUAD_RADIUS
            from quadplan.worlds.optimal import optimal_length

            optimal = optimal_length(scenario, QUAD_RADIUS)
    return empty_record(scenario=job.scenario, scenario_sha256=sha, planner=job.planner, seed=job.seed,
                        status="error",
                        planner_params=_params_of(job.planner), condition=job.condition,
                        conditions=_conditions_of(job.condition), optimal_length=optimal, wall_time=0.0,
                        error=message, config=asdict(config) if config is not None else None)


def error_result(job: Job, message: str, config=None, scenario=None) -> dict:
    """What a worker hands back for an episode that failed outside the episode loop."""
    return {"record": error_record(job, message, config, scenario), "trajectory": None, "observer": None}


def _conditions_of(label: str) -> dict:
    with contextlib.suppress(Exception):
        from quadplan.flight.conditions import parse_condition

        return parse_condition(label).as_dict()
    return {}


def _params_of(label: str) -> dict:
    with contextlib.suppress(Exception):
        from quadplan.planners import parse_planner

        return parse_planner(label).kwargs
    return {}


def trajectory_of(telemetry: dict, rate: float = TRAJECTORY_RATE) -> dict:
    """Decimate the 50 Hz telemetry to ~`rate` Hz (always keeping the last sample), as float32."""
    t = telemetry.get("t", [])
    n = len(t)
    if n == 0:
        return {"t": [], "pos": [], "movers": []}
    step = max(1, round((n - 1) / max(t[-1] - t[0], 1e-9) / rate)) if n > 1 else 1
    idx = list(range(0, n, step))
    if idx[-1] != n - 1:
        idx.append(n - 1)
    return {k: telemetry[k][idx] for k in ("t", "pos", "movers") if k in telemetry}


_SCENARIO_CACHE: dict[str, object] = {}


def run_job(job: Job, config=None, observer_factory: ObserverFactory | None = None) -> dict:
    """Run one job and return {"record", "trajectory", "observer"}; never raises for an episode's failure.

    Runs in a worker (or in this process): anything that goes wrong, from loading the scenario to the
    observer, becomes an `error` record with a one-line message and the sweep goes on.
    """
    from quadplan.flight.sim import EpisodeConfig, run_episode
    from quadplan.worlds.scenario import load_scenario

    config = config or EpisodeConfig()
    scenario = None
    try:
        # The driver's validated copy when the job carries it (a sweep's jobs do): never the path again.
        scenario = job.world if job.world is not None else _SCENARIO_CACHE.get(job.scenario)
        if scenario is None:
            scenario = _SCENARIO_CACHE[job.scenario] = load_scenario(job.scenario)
        observer = observer_factory(job, scenario) if observer_factory is not None else None
        # Only a non-oracle condition is passed on: the episode loop's default is oracle.
        extra_args = {} if job.condition == "oracle" else {"condition": job.condition}
        episode = run_episode(scenario, job.planner, seed=job.seed, config=config, observer=observer, **extra_args)
        extra = None
        done = getattr(observer, "episode_done", None)
        if done is not None:
            extra = done(episode)
        record = dict(episode.record)
        record["scenario"] = job.scenario  # the key, whatever the loader calls its source
        record["planner"] = job.planner
        record["condition"] = job.condition
        return {"record": record, "trajectory": trajectory_of(episode.telemetry), "observer": extra}
    except Exception as e:
        return error_result(job, one_line(e), config, scenario)


def _worker_main(conn, observer_factory, plugins) -> None:
    """A worker process: run jobs from the pipe until told to stop or the parent goes away."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    os.environ.setdefault("MUJOCO_GL", "disable")
    from quadplan.sweeps.plugins import load_plugins

    plugin_error = None
    try:
        load_plugins(plugins)
    except BaseException as e:  # every job then reports it, rather than a silent dead pool
        plugin_error = f"importing planner plug-ins {list(plugins)}: {one_line(e)}"
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return
        if msg is None:
            return
        job, config = msg
        result = None
        if plugin_error is None:
            try:
                conn.send(STARTED)       # the wall-clock limit counts from here
            except (BrokenPipeError, OSError):
                return
            try:
                result = run_job(job, config, observer_factory)
            except BaseException as e:  # SystemExit or KeyboardInterrupt from a plug-in's code
                plugin_error_now = f"{one_line(e)} raised outside the episode loop"
                result = error_result(job, plugin_error_now, config)
        else:
            result = error_result(job, plugin_error, config)
        try:
            conn.send(result)
        except (BrokenPipeError, OSError):
            return


class _Worker:
    def __init__(self, ctx, observer_factory, plugins=()):
        self.conn, child = ctx.Pipe()
        self.proc = ctx.Process(target=_worker_main, args=(child, observer_factory, tuple(plugins)), daemon=True,
                                name="quadplan-bench-worker")
        # Started with SIGINT ignored, so the child is born ignoring it (Python keeps an inherited
        # SIG_IGN) and a Ctrl-C during its start-up prints no traceback.
        with _sigint_ignored():
            self.proc.start()
        child.close()
        self.job: Job | None = None
        self.last_scenario: str | None = None
        self.deadline = math.inf


STARTUP_GRACE = 30.0  # s: a new worker imports MuJoCo, the planners and the plug-ins before its first job
STARTED = "started"  # worker -> parent: the job was taken up


def _exit_text(proc) -> str:
    code = proc.exitcode
    if code is not None and code < 0:
        with contextlib.suppress(ValueError):
            return f"killed by {signal.Signals(-code).name}"
    return f"exit code {code}"



@contextlib.contextmanager
def _sigint_ignored():
    try:
        old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    except ValueError:  # not the main thread: nothing to do
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


class ScenarioQueue:
    """Jobs grouped by scenario, in order: a worker keeps to one scenario while it has jobs, so each
    process compiles a world once (see world.build_world) instead of every worker compiling all."""

    def __init__(self, jobs: Iterable[Job]):
        self.groups: dict[str, deque] = {}
        for job in jobs:
            self.groups.setdefault(job.scenario, deque()).append(job)

    def __bool__(self) -> bool:
        return bool(self.groups)

    def pop(self, last_scenario: str | None) -> Job:
        key = last_scenario if last_scenario in self.groups else next(iter(self.groups))
        group = self.groups[key]
        job = group.popleft()
        if not group:
            del self.groups[key]
        return job

    def push_front(self, job: Job) -> None:
        """A job to run next (a retry)."""
        self.groups.setdefault(job.scenario, deque()).appendleft(job)


def timeout_message(seconds: float) -> str:
    return f"planner exceeded the wall-clock limit of {seconds:g} s"


class LocalExecutor(Executor):
    """N spawned processes, one job each at a time; a dead or hung worker's job becomes an error record
    and the worker is replaced."""

    name = "local"

    def __init__(self, n: int, observer_factory: ObserverFactory | None = None, plugins: Iterable[str] = (),
                 episode_timeout: float | None = None):
        self.ctx = multiprocessing.get_context("spawn")
        self.observer_factory = observer_factory
        self.plugins = tuple(plugins)
        self.episode_timeout = episode_timeout
        self.workers = [_Worker(self.ctx, observer_factory, self.plugins) for _ in range(n)]

    def run(self, jobs: Iterable[Job], config) -> Iterator[tuple[Job, dict]]:
        pending = ScenarioQueue(jobs)
        for w in self.workers:
            self._feed(w, pending, config)
        while any(w.job is not None for w in self.workers):
            busy = [w for w in self.workers if w.job is not None]
            timeout = None
            if self.episode_timeout is not None:
                timeout = max(0.0, min(w.deadline for w in busy) - time.monotonic())
            ready = set(wait([w.conn for w in busy] + [w.proc.sentinel for w in busy], timeout))
            now = time.monotonic()
            for i, w in enumerate(self.workers):
                if w.job is None:
                    continue
                overdue = self.episode_timeout is not None and now >= w.deadline
                if not (w.conn in ready or w.proc.sentinel in ready or overdue):
                    continue
                job, result = w.job, None
                try:
                    while result is None and w.conn.poll():
                        result = w.conn.recv()
                        if result == STARTED:
                            w.deadline, result = now + (self.episode_timeout or 0.0), None
                            overdue = False
                except (EOFError, OSError):
                    result = None
                if result is None and w.proc.is_alive() and w.proc.sentinel not in ready and not overdue:
                    continue
                if result is None:  # the process died holding this job, or hangs past the limit
                    hung = overdue and w.proc.is_alive()
                    if hung:
                        w.proc.kill()
                    w.proc.join(5)
                    message = (timeout_message(self.episode_timeout) if hung
                               else f"worker process died ({_exit_text(w.proc)}) during the episode")
                    result = error_result(job, message, config)
                    w.conn.close()
                    w = self.workers[i] = _Worker(self.ctx, self.observer_factory, self.plugins)
                w.job = None
                self._feed(w, pending, config)   # before the caller's durable write: the worker never idles
                yield job, result

    def _feed(self, w: _Worker, pending: ScenarioQueue, config) -> None:
        if pending:
            w.job = pending.pop(w.last_scenario)
            w.last_scenario = w.job.scenario
            # Until the worker says it started the job, a fresh worker's start-up (imports) is not the
            # planner's fault: it gets STARTUP_GRACE on top.
            w.deadline = time.monotonic() + (self.episode_timeout or 0.0) + STARTUP_GRACE
            w.conn.send((w.job, config))

    def close(self) -> None:
        """Stop idle workers politely."""
        for w in self.workers:
            with contextlib.suppress(OSError):
                w.conn.send(None)
        for w in self.workers:
            w.proc.join(5)
            if w.proc.is_alive():
                w.proc.kill()
                w.proc.join()

    def info(self) -> dict:
        return {"executor": self.name, "workers": len(self.workers)}

    def kill(self) -> None:
        """Stop now (Ctrl-C): the episodes in flight are lost and will rerun on resume."""
        for w in self.workers:
            if w.proc.is_alive():
                w.proc.terminate()
        for w in self.workers:
            w.proc.join(2)
            if w.proc.is_alive():
                w.proc.kill()
                w.proc.join()

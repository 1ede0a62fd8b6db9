"""`quadplan bench`: the sweep driver. Validate (`quadplan.sweeps.suite`), run the missing episodes on an
executor (`quadplan.sweeps.executor`: local processes, or `quadplan.sweeps.ray_executor`), write each finished one to
the durable log (`quadplan.sweeps.episodelog`) as the single writer, then the report (`quadplan.outputs.report`).

The driver owns the progress bar, Ctrl-C and SIGTERM (stop the executor, keep what is finished, print
the command that resumes), `run.json`, and the checks that a resumed sweep is the same experiment
(episode configuration, plug-in code).
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import sys
import time
from collections import Counter
from collections.abc import Iterable
from dataclasses import asdict, dataclass, field
from pathlib import Path

from quadplan.common.safeio import UnsafeFile
from quadplan.flight.metrics import WALL_CLOCK_KEYS
from quadplan.sweeps.episodelog import (  # noqa: F401 - the sweep's public names, also as quadplan.sweeps.bench.*
    EPISODES,
    LOCK,
    RUN_JSON,
    SCENARIOS,
    TRAJECTORIES,
    DirectoryLock,
    EpisodeLog,
    atomic_write,
    check_out_dir,
    finite,
    has_results,
    read_episodes,
    read_run_json,
    record_problem,
    scenario_file_name,
    trajectory_name,
)
from quadplan.sweeps.executor import (  # noqa: F401
    Executor,
    ExecutorLost,
    LocalExecutor,
    ObserverFactory,
    error_record,
    run_job,
    trajectory_of,
)
from quadplan.sweeps.suite import (  # noqa: F401
    DEFAULT_EPISODE_TIMEOUT,
    DEFAULT_SEEDS,
    FULL_SEEDS,
    MAX_SEED,
    PAPER_SCENARIOS,
    BenchError,
    Job,
    Sweep,
    choose_baseline,
    default_scenarios,
    family_names,
    parse_seeds,
    plan_sweep,
    planner_labels,
)

os.environ.setdefault("MUJOCO_GL", "disable")

WALL_CLOCK_FIELDS = WALL_CLOCK_KEYS
"""Record fields that measure this machine, not the episode: they differ between runs."""


def _paragraphs(*texts: str) -> str:
    import textwrap

    return "\n\n".join(textwrap.fill(" ".join(t.split()), 100) for t in texts)


HELP_DESCRIPTION = _paragraphs(
    """Run every planner on every scenario and seed, headless, on worker processes, and write into --out:
    episodes.jsonl (one line per finished episode, written as it finishes), episodes.csv and
    episodes.parquet (one row per episode), summary.md (a headline, success rates and medians with
    intervals that treat worlds as the independent units, paired tests against the --baseline, one
    section per --condition and degradation curves across them), plots/ and run.json (configuration,
    plug-ins, package versions, git commit, machine, times).""",
    """Planners are specs (fcdapf, 'fcdapf[rules=mamdani,k_rd=3]'; `quadplan planners NAME` lists what can
    be set); --plugin FILE.py adds your own. --executor ray runs the episodes on Ray (a local instance, or
    the cluster at --ray-address).""",
    """With no options: the default suite, every planner on paper-static and paper-dynamic at seeds 0-19
    and on every generated family, 2-D and 3-D, at seeds 0-19 (N = 20 per planner and family; 4,420
    episodes in about 7 minutes on two quiet cores, measured, plus 3-4 minutes of compiling the kernels
    once after an install).
    --full: every built-in and every family at seeds 0-119, for papers.""")

HELP_EPILOG = _paragraphs(
    """Seeds: a family named without a seed (crossing) becomes crossing:A .. crossing:B, one world per
    --seeds value, each run once with its own seed as the episode seed; FAMILY:A-B does the same for an
    explicit range. Every other scenario (built-in, .toml file, FAMILY:S) runs once per --seeds value,
    the seed driving the gust disturbance.""",
    """A killed or interrupted sweep loses no finished episode: run the same command with --resume
    (Ctrl-C prints it). Regenerate the tables and figures alone with: python -m quadplan.outputs.report DIR""")


@contextlib.contextmanager
def _sigterm_as_interrupt():
    """SIGTERM (a scheduler, `timeout`) stops the sweep as cleanly as Ctrl-C does."""
    def handler(signum, frame):
        raise KeyboardInterrupt

    try:
        old = signal.signal(signal.SIGTERM, handler)
    except ValueError:  # not the main thread
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


@dataclass
class SweepResult:
    out: Path
    total: int                      # jobs in the sweep
    skipped: int                    # already complete on resume
    ran: int = 0                    # finished in this run
    interrupted: bool = False
    lost: str | None = None         # the executor was lost (Ray head or connection): why
    counts: Counter = field(default_factory=Counter)   # status -> episodes of this sweep
    duration: float = 0.0           # s, wall


_SHORT = {"success": "ok", "collision": "col", "timeout": "to", "stuck": "stuck", "diverged": "div",
          "error": "err"}


def _postfix(counts: Counter) -> str:
    return " ".join(f"{_SHORT[s]}={counts[s]}" for s in _SHORT if counts[s])


def versions() -> dict[str, str | None]:
    from importlib.metadata import PackageNotFoundError, version

    out = {}
    for pkg in ("quadplan", "mujoco", "numpy", "scipy", "dm-control", "scikit-fuzzy", "rerun-sdk", "pandas",
                "matplotlib"):
        try:
            out[pkg] = version(pkg)
        except PackageNotFoundError:
            out[pkg] = None
    return out


def git_commit() -> dict:
    """The commit of the package's source tree, and whether it had local changes; nulls without git."""
    import subprocess

    here = Path(__file__).resolve().parent
    info = {"commit": None, "dirty": None}
    try:
        info["commit"] = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True,
                                        timeout=10, check=True).stdout.strip() or None
        status = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=here,
                                capture_output=True, text=True, timeout=10, check=True).stdout
        info["dirty"] = bool(status.strip())
    except (OSError, subprocess.SubprocessError):
        pass
    return info


def _now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%S%z")


def _run_info(sweep: Sweep, command: str | None, resume: bool, plugins: list[dict], executor: dict,
              inputs: dict) -> dict:
    import platform

    return {
        "command": command,
        "resume": resume,
        "planners": sweep.planners, "baseline": sweep.baseline, "plugins": plugins,
        "conditions": list(sweep.conditions),
        "scenarios": sweep.scenarios, "seeds": sweep.seeds, "full": sweep.full,
        "episodes": len(sweep.jobs), **executor, "episode_timeout_s": sweep.episode_timeout,
        "backend": _backend(), "inputs": inputs,
        "episode_config": asdict(sweep.config),
        "versions": versions(), "git": git_commit(),
        "machine": {"platform": platform.platform(), "python": platform.python_version(),
                    "processor": platform.processor() or platform.machine(), "cpu_count": os.cpu_count()},
        "start": _now(), "end": None, "duration_s": None, "finished": None, "interrupted": None,
        "previous_sessions": [],
    }


def _backend() -> str:
    from quadplan import kernels

    return kernels.BACKEND


def sweep_inputs(sweep: Sweep) -> dict[str, dict]:
    """Each world's fingerprint, by reference: sha256 of its canonical TOML (what the workers fly), and
    for a file the path and the sha256 of its bytes, for a family the family and its seed."""
    import hashlib

    from quadplan.common import safeio
    from quadplan.worlds.scenario import MAX_FILE_BYTES, fingerprint, is_path

    inputs = {}
    for ref, world in sweep.worlds.items():
        entry = {"sha256": fingerprint(world)}
        if is_path(ref):
            entry["file"] = os.path.abspath(ref)
            with contextlib.suppress(OSError, ValueError):
                entry["file_sha256"] = hashlib.sha256(safeio.read_bounded(ref, MAX_FILE_BYTES)).hexdigest()
        elif ":" in ref:
            family, _, seed = ref.partition(":")
            entry.update(family=family, seed=int(seed))
        else:
            entry["builtin"] = ref
        inputs[ref] = entry
    return inputs


def make_executor(kind: str, workers: int, observer_factory=None, plugins=(), episode_timeout=None,
                  ray_address: str | None = None):
    """`local` (spawned processes on this machine) or `ray` (a local Ray instance, or the cluster at
    `ray_address`)."""
    if kind == "local":
        return LocalExecutor(workers, observer_factory, plugins, episode_timeout)
    if kind == "ray":
        from quadplan.sweeps.ray_executor import RayExecutor

        return RayExecutor(workers, observer_factory, plugins, episode_timeout, address=ray_address)
    raise BenchError(f"--executor: {kind!r}: expected local or ray")


def sweep_plugins(sweep: Sweep, extra=()) -> list[str]:
    """What every worker imports: the sweep's --plugin list, `extra`, and the modules (or files) of any
    other non-built-in planner the sweep runs (one registered in the caller's own code)."""
    from quadplan.sweeps.plugins import plugins_for, same_plugin

    plugins = list(dict.fromkeys((*sweep.plugins, *extra)))
    return plugins + [p for p in plugins_for(sweep.planners) if not any(same_plugin(p, q) for q in plugins)]


def run_sweep(sweep: Sweep, out: str | Path, workers: int | None = None, resume: bool = False,
              progress: str = "bar", observer_factory: ObserverFactory | None = None,
              command: str | None = None, plugins: Iterable[str] = (), executor: str | Executor = "local",
              ray_address: str | None = None) -> SweepResult:
    """Run the sweep's missing episodes into `out`; returns when done, interrupted (Ctrl-C, SIGTERM) or
    when the executor was lost (`result.lost`).

    progress: "bar" (tqdm on stderr), "log" (one plain line per finished episode on stderr) or "none".
    `command` is recorded in run.json. `plugins`: modules or files every worker imports first (planners
    registered outside quadplan), on top of the sweep's own. `executor`: "local" (spawned worker
    processes, also with one worker, so that a planner that crashes, exits or hangs costs only its own
    episode) or "ray", or an `Executor` made by the caller (`make_executor`; it is closed at the end).
    Call `check_out_dir` first; this writes whatever it is given.
    """
    from quadplan.sweeps.plugins import fingerprint

    out = Path(out)
    workers = (os.cpu_count() or 1) if workers is None else workers
    if workers < 1:
        raise BenchError(f"--workers: {workers}: need at least 1")
    t0 = time.perf_counter()
    if not resume and (out / EPISODES).exists():
        raise BenchError(f"--out: {out}: already holds a sweep; resume it or choose another directory")
    plugins = sweep_plugins(sweep, plugins)
    prints = fingerprint(plugins)
    with DirectoryLock(out):
        done = _resumable(sweep, out, prints) if resume else {}
        todo = [j for j in sweep.jobs if j.key not in done]
        result = SweepResult(out=out, total=len(sweep.jobs), skipped=len(sweep.jobs) - len(todo),
                             counts=Counter(done[j.key]["status"] for j in sweep.jobs if j.key in done))
        if isinstance(executor, Executor):
            pool = executor
        elif todo:
            pool = make_executor(executor, max(1, min(workers, len(todo))), observer_factory, plugins,
                                 sweep.episode_timeout, ray_address)
        else:
            pool = None
        try:
            inputs = sweep_inputs(sweep)
            info = _run_info(sweep, command, resume, prints,
                             pool.info() if pool else {"executor": getattr(executor, "name", executor)}, inputs)
            _start_run_json(out, info, resume)
            _write_scenarios(out, sweep)
            _drive(sweep, out, todo, pool, result, progress)
            pool = None                          # closed by _drive
        finally:
            if pool is not None:
                pool.kill()
        result.duration = time.perf_counter() - t0
        info.update(end=_now(), duration_s=round(result.duration, 3), interrupted=result.interrupted,
                    lost=result.lost, finished=result.skipped + result.ran, episodes_run=result.ran,
                    episodes_resumed=result.skipped, status_counts=dict(result.counts))
        atomic_write(out / RUN_JSON, (json.dumps(info, indent=2) + "\n").encode())
    return result


def _resumable(sweep: Sweep, out: Path, prints: list[dict]) -> dict:
    """The finished episodes of the sweep in `out`, after checking that they are the same experiment
    (plug-in code, episode configuration); a torn last line is cut off so that appending is safe."""
    info = read_run_json(out) or {}
    _check_same_plugins(out, info, prints)
    _check_same_inputs(out, info, sweep)
    done = read_episodes(out)
    # Resuming under another EpisodeConfig (changed defaults) would mix two experiments in one table.
    config, wanted = finite(asdict(sweep.config)), {j.key for j in sweep.jobs}
    for key, rec in done.items():
        if key in wanted and rec.get("config") is not None and rec["config"] != config:
            raise BenchError(f"--resume: {out}: {key[0]} / {key[1]} / seed {key[2]} / {key[3]} was run with another "
                             f"episode configuration ({rec['config']}); start a new --out")
    read_episodes(out, repair=True)
    return done


def _start_run_json(out: Path, info: dict, resume: bool) -> None:
    prev = read_run_json(out) if resume else None
    if prev is not None:
        info["previous_sessions"] = prev.pop("previous_sessions", []) + [prev]
        # Worlds of earlier sessions stay fingerprinted (a resume may name fewer scenarios).
        info["inputs"] = {**prev.get("inputs", {}), **info["inputs"]}
    atomic_write(out / RUN_JSON, (json.dumps(info, indent=2) + "\n").encode())


def _drive(sweep: Sweep, out: Path, todo: list[Job], pool, result: SweepResult, progress: str) -> None:
    """Feed the executor, write every finished episode durably, show progress; stop cleanly on Ctrl-C,
    SIGTERM or a lost executor."""
    bar = None
    if progress == "bar":
        from tqdm import tqdm

        bar = tqdm(total=result.total, initial=result.skipped, unit="ep", file=sys.stderr,
                   dynamic_ncols=True, desc="bench", smoothing=0.05)
        bar.set_postfix_str(_postfix(result.counts))
    log = EpisodeLog(out)
    polite = True
    try:
        with _sigterm_as_interrupt():
            for job, res in (pool.run(todo, sweep.config) if pool is not None else ()):
                line = log.append(job, sweep.families.get(job.scenario, job.scenario), res)
                result.ran += 1
                result.counts[line["status"]] += 1
                if bar is not None:
                    bar.set_postfix_str(_postfix(result.counts), refresh=False)
                    bar.update(1)
                elif progress == "log":
                    _log_line(result, job, line)
    except KeyboardInterrupt:
        result.interrupted, polite = True, False
    except ExecutorLost as e:
        result.lost, polite = str(e), False
    finally:
        if pool is not None:
            pool.close() if polite else pool.kill()
        log.close()
        if bar is not None:
            bar.close()


def _log_line(result: SweepResult, job: Job, line: dict) -> None:
    n = result.skipped + result.ran
    extra = f"  {line['error']}" if line.get("error") else ""
    cond = "" if job.condition == "oracle" else f" [{job.condition}]"
    print(f"[{n}/{result.total}] {job.scenario} {job.planner} seed={job.seed}{cond}: {line['status']}"
          f" ({line['sim_time']:.1f} s sim, {line['wall_time']:.2f} s wall){extra}", file=sys.stderr, flush=True)


def _check_same_plugins(out: Path, info: dict, prints: list[dict]) -> None:
    """A resumed sweep must run the plug-in code the finished episodes ran (by sha256 of the source)."""
    before = {p["plugin"]: p.get("sha256") for p in info.get("plugins", [])}
    for p in prints:
        if p["plugin"] in before and before[p["plugin"]] != p["sha256"]:
            raise BenchError(f"--resume: {out}: plug-in {p['plugin']} changed since the sweep began "
                             f"(sha256 {str(before[p['plugin']])[:12]}... -> {str(p['sha256'])[:12]}...); "
                             "start a new --out")


def _check_same_inputs(out: Path, info: dict, sweep: Sweep) -> None:
    """A resumed sweep must fly the worlds the finished episodes flew: a scenario file edited (or a
    generator changed) since the sweep began is refused, naming it."""
    from quadplan.worlds.scenario import fingerprint

    before = info.get("inputs", {})
    for ref, world in sweep.worlds.items():
        if ref in before and before[ref]["sha256"] != fingerprint(world):
            what = "scenario file" if "file" in before[ref] else "world"
            raise BenchError(f"--resume: {out}: {what} {ref} changed since the sweep began (sha256 "
                             f"{before[ref]['sha256'][:12]}... -> {fingerprint(world)[:12]}...); restore it, or "
                             "start a new --out")


def _write_scenarios(out: Path, sweep: Sweep) -> None:
    """The exact worlds of the sweep as TOML: the results stay plottable and re-runnable on their own."""
    from quadplan.common import safeio
    from quadplan.worlds.scenario import scenario_to_toml

    d = safeio.make_dir(out / SCENARIOS)
    index = {}
    for ref, scenario in sweep.worlds.items():
        name = scenario_file_name(ref)
        index[ref] = name
        path = d / name
        if not safeio.is_regular(path):
            atomic_write(path, scenario_to_toml(scenario).encode())
    old = d / "index.json"
    with contextlib.suppress(ValueError, OSError):
        earlier = json.loads(safeio.read_bounded(old, 64 * 2**20, "scenario index"))
        if isinstance(earlier, dict):
            index = {**{k: v for k, v in earlier.items() if isinstance(k, str) and isinstance(v, str)}, **index}
    atomic_write(old, (json.dumps(index, indent=1, sort_keys=True) + "\n").encode())


# ------------------------------------------------------------------------------------------ command

WARM_UP_PLANNERS = ("astar", "thetastar", "dstar-lite", "fcdapf", "vo", "apf")
"""Between them they call every kernel of the 2-D planners (grid, cells, local; under `noisy`, the sensor's)."""
WARM_UP_PLANNERS_3D = ("astar3d", "thetastar3d", "dstar-lite3d", "vo3d", "apf3d", "mppi")
"""Flown on `window-beam-ball` (a 3-D world with a thrown ball) they call the 3-D kernels (voxel marking and
searches, D* Lite, the clearance in space, VO in 3-D), and its record the 3-D optimal length's (solids)."""


def warm_kernels() -> None:
    """The first sweep after an install compiles the numba kernels (quadplan.kernels): say so, and do it
    here, once, by flying planners that call every kernel module on `paper-dynamic` (pillars and a
    mover) under `noisy` and once under `depth`, so that the workers start from the cache instead of
    each compiling the same code for minutes."""
    from quadplan import kernels

    if not kernels.cold():
        return
    from quadplan.flight.sim import EpisodeConfig, run_episode
    from quadplan.worlds.scenario import load_scenario

    t0 = time.perf_counter()
    print("compiling quadplan's numba kernels once (the first run after an install: a few minutes on "
          "two cores, then cached for every later run)...", file=sys.stderr, flush=True)
    world = load_scenario("paper-dynamic")
    for name in WARM_UP_PLANNERS:
        with contextlib.suppress(Exception):   # a planner that fails here fails in its episodes too, recorded
            run_episode(world, name, seed=0, config=EpisodeConfig(), condition="noisy")
    world3d = load_scenario("window-beam-ball")
    for name in WARM_UP_PLANNERS_3D:
        with contextlib.suppress(Exception):
            run_episode(world3d, name, seed=0, config=EpisodeConfig(), condition="oracle")
    with contextlib.suppress(Exception):    # perception: the rays' map, its box cover and the tracker's clusters
        run_episode(world, "straight", seed=0, config=EpisodeConfig(), condition="depth")
    print(f"compiled in {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)


def resume_command(args) -> str:
    """The command that continues this sweep: the same options plus --resume."""
    import shlex

    parts = ["quadplan", "bench"]
    for ref in getattr(args, "plugin", None) or ():
        parts += ["--plugin", ref]
    for spec in getattr(args, "condition", None) or ():
        parts += ["--condition", spec]
    for opt in ("planners", "baseline", "scenarios", "seeds", "workers", "episode_timeout", "ray_address"):
        value = getattr(args, opt, None)
        if value is not None:
            parts += [f"--{opt.replace('_', '-')}", format(value, "g") if isinstance(value, float) else str(value)]
    parts += ["--out", str(args.out)]
    if getattr(args, "executor", "local") != "local":
        parts += ["--executor", args.executor]
    if getattr(args, "record", "none") != "none":
        parts += ["--record", args.record]
    parts += [f"--{flag}" for flag in ("full", "quiet") if getattr(args, flag, False)]
    return shlex.join(parts + ["--resume"])


def cli(args, observer_factory: ObserverFactory | None = None) -> int:
    """`quadplan bench`: validate, sweep, report. Bad input raises BenchError before anything is written.

    `observer_factory` is handed to the workers (see ObserverFactory): the place for recordings.
    """
    import shlex

    if not str(args.out).strip():
        raise BenchError("--out: empty path; give a directory (default ./results)")
    if args.workers is not None and args.workers < 1:
        raise BenchError(f"--workers: {args.workers}: need at least 1")
    timeout = DEFAULT_EPISODE_TIMEOUT if args.episode_timeout is None else args.episode_timeout
    sweep = plan_sweep(args.planners, args.scenarios, args.seeds, full=args.full, baseline=args.baseline,
                       plugins=tuple(args.plugin or ()), episode_timeout=timeout,
                       conditions=getattr(args, "condition", None))
    out = Path(args.out)
    check_out_dir(out, args.resume)
    command = resume_command(args)
    typed = shlex.join(["quadplan", *args.argv]) if getattr(args, "argv", None) is not None else command
    executor = getattr(args, "executor", "local")
    if executor == "ray":   # connect (or start the local instance) first: a bad address writes nothing
        workers = args.workers or os.cpu_count() or 1
        executor = make_executor("ray", workers, observer_factory, sweep_plugins(sweep), sweep.episode_timeout,
                                 args.ray_address)
    elif args.ray_address is not None:
        raise BenchError("--ray-address: only with --executor ray")
    warm_kernels()
    try:
        result = run_sweep(sweep, out, workers=args.workers, resume=args.resume,
                           progress="log" if args.quiet else "bar", command=typed,
                           observer_factory=observer_factory, executor=executor)
    except UnsafeFile as e:   # a link or a special file planted in the results directory
        raise BenchError(f"--out: {e}") from None
    except OSError as e:   # the disk filled up, the directory went away or turned read-only
        from quadplan.common.safeio import os_error_text

        kept = f"the finished episodes are kept in {out / EPISODES}; continue with: {command}" \
            if (out / EPISODES).exists() else "nothing was run"
        raise BenchError(f"--out: {out}: {os_error_text(e)} ({getattr(e, 'filename', None) or 'writing'}); "
                         f"{kept}") from None
    done = result.skipped + result.ran
    if result.interrupted or result.lost:
        why = f"lost the executor: {result.lost}" if result.lost else "interrupted"
        print(f"{why}: {done} of {result.total} episodes are kept in {out / EPISODES}; "
              f"continue with:\n  {command}", file=sys.stderr)
        return 130 if result.interrupted else 1
    from quadplan.outputs import report

    try:
        report.generate(out, baseline=sweep.baseline)
    except OSError as e:
        from quadplan.common.safeio import os_error_text

        raise BenchError(f"--out: {out}: the episodes are in {out / EPISODES}, but the report could not be written: "
                         f"{os_error_text(e)}; once fixed, write it with: quadplan report {out}") from None
    print(f"{result.total} episodes ({result.ran} run now, {result.skipped} from before) in "
          f"{result.duration:.0f} s: {_postfix(result.counts) or 'none'}")
    print(f"results in {out}/: summary.md, episodes.csv, episodes.parquet, plots/, run.json")
    return 0

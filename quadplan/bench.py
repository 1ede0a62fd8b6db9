"""Sweeps: planners × scenarios × seeds on worker processes, written durably, resumable.

The pieces, in the order `quadplan bench` uses them:

- `plan_sweep` validates everything (planner names, scenario references and files, seeds) and
  expands the suite into `Job`s before anything runs or is written; bad input raises `BenchError`.
- `check_out_dir` refuses to mix a new sweep into a directory that already holds results unless the
  caller resumes.
- `run_sweep` runs the jobs that are not yet in `episodes.jsonl`, in this process (one worker) or on
  spawned worker processes, and hands each finished episode to `EpisodeLog`, which is the only writer.

Durability. A finished episode is one JSON line in `episodes.jsonl` (the SPEC §4 record plus `family`
and `trajectory`), appended, flushed and fsync'ed by the parent process: that line is the commit point.
Its trajectory (position at ~10 Hz and the movers' tracks) goes first into `trajectories/*.npz`
(temp file + `os.replace`), so a line never points at a missing or half-written file; a kill between
the two leaves an orphan `.npz` that the rerun overwrites. On resume a torn last line (a kill in the
middle of a write) is cut off and its episode runs again; every complete line is kept, so no finished
episode is lost and none is duplicated.

Seeds. `--seeds` expands a family named without a seed (`crossing` → `crossing:0` … ) and a
`FAMILY:A-B` range; each of those generated worlds runs once, with the family seed as its episode seed
(so `seed` in a row is the world's seed). Every other scenario (a built-in, a .toml file, a single
`FAMILY:S`) runs once per `--seeds` value, the seed driving the episode's gust disturbance.

Workers. One worker runs in this process; more are spawned (`multiprocessing` "spawn": MuJoCo and
fork do not mix) and fed one job at a time over a pipe, so a worker that dies (a segfault, the OOM
killer) costs exactly the episode it held, which is recorded as an `error`. Records do not depend on
the number of workers: each episode builds its own world and planner from (scenario, planner, seed).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import multiprocessing
import os
import re
import signal
import sys
import time
from collections import Counter, deque
from collections.abc import Callable, Iterable, Iterator
from dataclasses import asdict, dataclass, field
from multiprocessing.connection import wait
from pathlib import Path

from quadplan.metrics import WALL_CLOCK_KEYS

os.environ.setdefault("MUJOCO_GL", "disable")  # workers never render; dm_control warns without it

EPISODES = "episodes.jsonl"
TRAJECTORIES = "trajectories"
SCENARIOS = "scenarios"
RUN_JSON = "run.json"
LOCK = ".lock"

DEFAULT_SEEDS = "0-4"
FULL_SEEDS = "0-29"
PAPER_SCENARIOS = ("paper-static", "paper-dynamic")
MAX_SEED = 2**31 - 1             # seeds are non-negative and fit every C int on the way
DEFAULT_EPISODE_TIMEOUT = 300.0   # s of wall time: the slowest built-in on the largest default world
#                                   takes ~10 s, a world at the scenario limits a few minutes
TRAJECTORY_RATE = 10.0  # Hz: enough for a figure, a fifth of the 50 Hz telemetry

WALL_CLOCK_FIELDS = WALL_CLOCK_KEYS
"""Record fields that measure this machine, not the episode: they differ between runs."""

ObserverFactory = Callable[["Job", object], object]
"""`factory(job, scenario) -> observer | None`, called in the worker for every episode (it must be
picklable: a module-level function or an instance of a module-level class). The observer is passed to
`run_episode`; if it has `episode_done(episode)`, that is called after the episode, in the worker, and
whatever it returns (JSON-able) is stored in the line as `observer`. This is where rerun recordings of
selected episodes plug in."""


def _paragraphs(*texts: str) -> str:
    import textwrap

    return "\n\n".join(textwrap.fill(" ".join(t.split()), 100) for t in texts)


HELP_DESCRIPTION = _paragraphs(
    """Run every planner on every scenario and seed, headless, on worker processes, and write into --out:
    episodes.jsonl (one line per finished episode, written as it finishes), episodes.csv and
    episodes.parquet (one row per episode), summary.md (success rates with Wilson intervals, medians with
    bootstrap intervals, paired tests against fcdapf), plots/ and run.json (configuration, package
    versions, git commit, machine, times).""",
    """With no options: the default suite, every planner on paper-static and paper-dynamic at seeds 0-4
    and on every generated family at seeds 0-4 (about a minute on two cores). --full: every built-in and
    every family at seeds 0-29, for papers.""")

HELP_EPILOG = _paragraphs(
    """Seeds: a family named without a seed (crossing) becomes crossing:A .. crossing:B, one world per
    --seeds value, each run once with its own seed as the episode seed; FAMILY:A-B does the same for an
    explicit range. Every other scenario (built-in, .toml file, FAMILY:S) runs once per --seeds value,
    the seed driving the gust disturbance.""",
    """A killed or interrupted sweep loses no finished episode: run the same command with --resume
    (Ctrl-C prints it). Regenerate the tables and figures alone with: python -m quadplan.report DIR""")


class BenchError(ValueError):
    """Bad sweep input; `str(e)` is `"<where>: <what>"`."""


# ----------------------------------------------------------------------------------------- the suite

@dataclass(frozen=True, order=True)
class Job:
    """One episode of a sweep; (scenario, planner, seed) is its key everywhere."""

    scenario: str   # a scenario reference: built-in name, FAMILY:SEED or .toml path
    planner: str
    seed: int

    @property
    def key(self) -> tuple[str, str, int]:
        return (self.scenario, self.planner, self.seed)


@dataclass
class Sweep:
    """A validated sweep: what the user asked for and the jobs it expands to."""

    planners: list[str]
    scenarios: list[str]                  # the references as given
    seeds: list[int]
    jobs: list[Job]
    families: dict[str, str]              # expanded reference -> family (or scenario name)
    worlds: dict                          # expanded reference -> Scenario (validated in the parent)
    config: object                        # EpisodeConfig
    full: bool = False
    baseline: str | None = None           # the planner label paired comparisons are made against
    plugins: tuple[str, ...] = ()         # --plugin modules and files every worker imports
    episode_timeout: float = 300.0        # s of wall time per episode before the worker is killed


def parse_seeds(text: str) -> list[int]:
    """`A-B` (inclusive), `N`, or a comma-separated mix (`0-4,10`) -> sorted unique seeds."""
    seeds: set[int] = set()
    for part in str(text).split(","):
        part = part.strip()
        m = re.fullmatch(r"(\d+)(?:-(\d+))?", part)
        if not m:
            raise BenchError(f"--seeds: {text!r}: expected A-B, N or a comma-separated list of them "
                             "(non-negative integers)")
        a = int(m[1])
        b = int(m[2]) if m[2] is not None else a
        if a > b:
            raise BenchError(f"--seeds: {part!r}: empty range (need A <= B)")
        if b > MAX_SEED:
            raise BenchError(f"--seeds: {part!r}: seeds go up to {MAX_SEED}")
        if b - a > 1_000_000:
            raise BenchError(f"--seeds: {part!r}: more than a million seeds")
        seeds.update(range(a, b + 1))
    return sorted(seeds)


def family_names() -> list[str]:
    """The generated families, or none while quadplan.families is missing (the suite then skips them)."""
    try:
        from quadplan.families import FAMILIES
    except ImportError:
        return []
    return list(FAMILIES)


def default_scenarios(full: bool = False) -> list[str]:
    """The default suite's scenarios: both paper experiments and every family (seeded by --seeds);
    `full` adds every other built-in."""
    from quadplan.scenario import builtin_names

    builtins = list(PAPER_SCENARIOS)
    if full:
        builtins += [n for n in builtin_names() if n not in PAPER_SCENARIOS]
    return builtins + family_names()


def _split_list(text: str, option: str) -> list[str]:
    items = [x.strip() for x in str(text).split(",")]
    if not items or any(not x for x in items):
        raise BenchError(f"{option}: {text!r}: expected a comma-separated list without empty items")
    return list(dict.fromkeys(items))  # de-duplicated, order kept


def plan_sweep(planners: str | list[str] | None = None, scenarios: str | list[str] | None = None,
               seeds: str | list[int] | None = None, full: bool = False, config=None,
               baseline: str | None = None, plugins=(), episode_timeout: float = DEFAULT_EPISODE_TIMEOUT) -> Sweep:
    """Validate the options and expand them into jobs; nothing runs and nothing is written.

    None means the default: every registered planner, `default_scenarios(full)`, seeds 0-4 (0-29 with
    `full`). Planners are specs (`NAME` or `NAME[key=value,...]`), each validated against its declared
    parameters and constructed once; jobs carry their normalised labels. `plugins` (modules or .py
    files) are imported and checked first. `baseline` (a spec; default `fcdapf` when it is in the
    sweep, else the first planner) is what the summary's paired comparisons are made against. Every
    scenario is loaded (files read, families generated) so that a bad one fails here.
    """
    from quadplan.plugins import PluginError, check_plugins
    from quadplan.scenario import ScenarioError, expand_scenario_refs, load_scenario
    from quadplan.sim import EpisodeConfig

    try:
        check_plugins(plugins)
    except PluginError as e:
        raise BenchError(str(e)) from None
    planner_list = planner_labels(planners)
    baseline = choose_baseline(planner_list, baseline)
    if not (isinstance(episode_timeout, int | float) and math.isfinite(episode_timeout) and episode_timeout > 0):
        raise BenchError(f"--episode-timeout: {episode_timeout!r}: must be a positive number of seconds")

    if seeds is None:
        seed_list = parse_seeds(FULL_SEEDS if full else DEFAULT_SEEDS)
    elif isinstance(seeds, str):
        seed_list = parse_seeds(seeds)
    else:
        seed_list = sorted(set(seeds))
        if any(isinstance(s, bool) or not isinstance(s, int) or s < 0 for s in seed_list):
            raise BenchError(f"--seeds: {seeds!r}: seeds are non-negative integers")
    if not seed_list:
        raise BenchError("--seeds: no seed")

    if scenarios is None:
        refs = default_scenarios(full)
    else:
        refs = _split_list(scenarios, "--scenarios") if isinstance(scenarios, str) else list(scenarios)
    families = set(family_names())

    worlds: dict = {}
    fams: dict[str, str] = {}
    pairs: list[tuple[str, int]] = []        # (expanded reference, episode seed)
    for ref in refs:
        try:
            expanded = [r for r, _ in expand_scenario_refs([ref], seed_list)]
        except ScenarioError as e:
            raise BenchError(str(e)) from None
        generated = ref in families or (":" in ref and "-" in ref.partition(":")[2] and not _is_file(ref))
        for r in expanded:
            if r not in worlds:
                try:
                    worlds[r] = load_scenario(r)
                except ScenarioError as e:
                    raise BenchError(str(e)) from None
                except Exception as e:  # a generator bug is still the input's problem to report
                    raise BenchError(f"{r}: cannot build the scenario: {type(e).__name__}: {e}") from None
                family = r.partition(":")[0] if ":" in r and not _is_file(r) else worlds[r].name
                fams[r] = family
            if generated:
                pairs.append((r, int(r.rpartition(":")[2])))
            else:
                pairs.extend((r, s) for s in seed_list)

    jobs = list(dict.fromkeys(Job(r, p, s) for r, s in pairs for p in planner_list))
    return Sweep(planners=list(planner_list), scenarios=refs, seeds=seed_list, jobs=jobs, families=fams,
                 worlds=worlds, config=config or EpisodeConfig(), full=full, baseline=baseline,
                 plugins=tuple(plugins), episode_timeout=float(episode_timeout))


def planner_labels(planners: str | list[str] | None, option: str = "--planners") -> list[str]:
    """Planner specs -> their normalised labels (de-duplicated, order kept), each constructed once so
    that a bad spec or combination fails here. None: every registered planner with its defaults."""
    from quadplan.planners import SpecError, make_planner, planner_names

    if planners is None:
        specs = planner_names()
    else:
        specs = split_planner_specs(planners, option) if isinstance(planners, str) else list(planners)
    labels = []
    for spec in specs:
        try:
            labels.append(make_planner(spec).label)
        except KeyError as e:
            raise BenchError(f"{option}: {e.args[0]}") from None
        except SpecError as e:
            raise BenchError(f"{option}: {e}") from None
        except Exception as e:  # the planner's own checks of a combination, or a plug-in's constructor
            raise BenchError(f"{option}: {spec}: {_one_line(e)}") from None
    if not labels:
        raise BenchError(f"{option}: no planner to run")
    return list(dict.fromkeys(labels))


def split_planner_specs(text: str, option: str = "--planners") -> list[str]:
    """`a,b[k=1,m=2],c` -> ["a", "b[k=1,m=2]", "c"]: commas inside brackets belong to the spec."""
    items, depth, cur = [], 0, ""
    for ch in str(text):
        depth += (ch == "[") - (ch == "]")
        if depth < 0 or depth > 1:
            raise BenchError(f"{option}: {text!r}: unbalanced brackets")
        if ch == "," and depth == 0:
            items.append(cur.strip())
            cur = ""
        else:
            cur += ch
    items.append(cur.strip())
    if depth or any(not x for x in items):
        raise BenchError(f"{option}: {text!r}: expected a comma-separated list of planner specs "
                         "(NAME or NAME[key=value,...])")
    return items


def choose_baseline(labels: list[str], baseline: str | None) -> str:
    """The paired comparisons' reference: the given spec (normalised; it must be in the sweep), else
    fcdapf when it is in the sweep, else the first planner."""
    if baseline is None:
        return "fcdapf" if "fcdapf" in labels else labels[0]
    (label,) = planner_labels([baseline], "--baseline")
    if label not in labels:
        raise BenchError(f"--baseline: {baseline}: not one of the sweep's planners ({', '.join(labels)})")
    return label


def _is_file(ref: str) -> bool:
    return ref.endswith(".toml") or "/" in ref or "\\" in ref or Path(ref).is_file()


# --------------------------------------------------------------------------------------- one episode

def _one_line(e: BaseException) -> str:
    return " ".join(f"{type(e).__name__}: {e}".split())[:500]


def error_record(job: Job, message: str, config=None, scenario=None) -> dict:
    """A record with every SPEC §4 key for an episode that never got going (world build, worker death)."""
    optimal = None
    if scenario is not None:
        with contextlib.suppress(Exception):
            from quadplan.airframe import QUAD_RADIUS
            from quadplan.optimal import optimal_length

            optimal = optimal_length(scenario, QUAD_RADIUS)
    return {
        "scenario": job.scenario, "planner": job.planner, "seed": job.seed, "status": "error",
        "planner_params": _params_of(job.planner), "condition": "oracle", "conditions": {},
        "time_to_goal": None, "sim_time": 0.0, "path_length": 0.0, "optimal_length": optimal,
        "min_clearance": None, "min_clearance_static": None, "min_clearance_dynamic": None,
        "collisions": 0, "first_collision": None, "planner_tick_mean_ms": None, "planner_tick_p95_ms": None,
        "planner_ticks": 0, "control_effort": 0.0, "wall_time": 0.0, "real_time_factor": None,
        "error": message, "message": None, "final_position": None, "goal_distance": None,
        "config": asdict(config) if config is not None else None,
    }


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
    from quadplan.scenario import load_scenario
    from quadplan.sim import EpisodeConfig, run_episode

    config = config or EpisodeConfig()
    scenario = None
    try:
        scenario = _SCENARIO_CACHE.get(job.scenario)
        if scenario is None:
            scenario = _SCENARIO_CACHE[job.scenario] = load_scenario(job.scenario)
        observer = observer_factory(job, scenario) if observer_factory is not None else None
        episode = run_episode(scenario, job.planner, seed=job.seed, config=config, observer=observer)
        extra = None
        done = getattr(observer, "episode_done", None)
        if done is not None:
            extra = done(episode)
        record = dict(episode.record)
        record["scenario"] = job.scenario  # the key, whatever the loader calls its source
        record["planner"] = job.planner
        return {"record": record, "trajectory": trajectory_of(episode.telemetry), "observer": extra}
    except Exception as e:
        return {"record": error_record(job, _one_line(e), config, scenario), "trajectory": None,
                "observer": None}


# ------------------------------------------------------------------------------------- durable store

def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("._") or "x"


NAME_MAX = 120  # characters of a file name before its hash and suffix (file systems allow 255 bytes)


def trajectory_name(key: tuple[str, str, int]) -> str:
    """A file name unique to the key: readable, with a short hash when characters had to be replaced
    or the name cut to NAME_MAX."""
    scenario, planner, seed = key
    base = f"{_slug(scenario)}__{_slug(planner)}__{seed}"
    if _slug(scenario) != scenario or _slug(planner) != planner or len(base) > NAME_MAX:
        base = base[:NAME_MAX] + "__" + hashlib.sha1(json.dumps(list(key)).encode()).hexdigest()[:8]
    return base + ".npz"


def scenario_file_name(ref: str) -> str:
    name = _slug(ref)
    if name != ref or len(name) > NAME_MAX:
        name = name[:NAME_MAX] + "__" + hashlib.sha1(ref.encode()).hexdigest()[:8]
    return name + ".toml"


def _finite(o):
    """JSON without NaN/inf: non-finite floats become null, numpy values plain Python."""
    if isinstance(o, dict):
        return {k: _finite(v) for k, v in o.items()}
    if isinstance(o, list | tuple):
        return [_finite(v) for v in o]
    if hasattr(o, "tolist"):
        return _finite(o.tolist())
    if isinstance(o, float) and not math.isfinite(o):
        return None
    return o


def atomic_write(path: Path, data: bytes) -> None:
    """Write via a temp file in the same directory and `os.replace`: readers see old or new, never half."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def read_episodes(out: Path, repair: bool = False) -> dict[tuple[str, str, int], dict]:
    """The complete lines of `episodes.jsonl` by key (a later duplicate wins, which never happens with
    this writer). A torn last line is skipped, and with `repair` cut off so that appending is safe."""
    path = Path(out) / EPISODES
    if not path.exists():
        return {}
    data = path.read_bytes()
    done: dict[tuple[str, str, int], dict] = {}
    good_end = 0
    pos = 0
    while pos < len(data):
        nl = data.find(b"\n", pos)
        if nl < 0:  # no newline: a write that was cut short
            break
        line = data[pos:nl]
        pos = nl + 1
        if not line.strip():
            good_end = pos
            continue
        try:
            rec = json.loads(line)
            problem = record_problem(rec)
        except ValueError:
            rec, problem = None, "not JSON"
        if problem is not None:
            if rec is None and pos >= len(data):  # the last line, newline and all, but garbled: torn
                break
            lineno = data[:pos].count(b"\n")
            raise BenchError(f"{path}: line {lineno}: not an episode record ({problem}); "
                             "the file was edited or is corrupt") from None
        done[(rec["scenario"], rec["planner"], rec["seed"])] = rec
        good_end = pos
    if repair and good_end < len(data):
        with open(path, "r+b") as f:
            f.truncate(good_end)
            f.flush()
            os.fsync(f.fileno())
    return done


_NUMBER = (int, float)
_SCHEMA = {"scenario": str, "planner": str, "seed": int, "family": str, "status": str, "sim_time": _NUMBER,
           "path_length": _NUMBER, "collisions": int, "control_effort": _NUMBER}
_OPTIONAL_NUMBERS = ("time_to_goal", "optimal_length", "min_clearance", "min_clearance_static",
                     "min_clearance_dynamic", "planner_tick_mean_ms", "planner_tick_p95_ms", "wall_time",
                     "real_time_factor")
_ADDED_LATER = ("planner_params", "condition", "conditions")   # absent from logs written before them


def record_problem(rec) -> str | None:
    """What makes a line of episodes.jsonl not an episode record (None when it is one): every SPEC §4
    key present with its type, `status` one of the statuses."""
    from quadplan.metrics import RECORD_KEYS
    from quadplan.sim import STATUSES

    if not isinstance(rec, dict):
        return "not an object"
    missing = [k for k in (*RECORD_KEYS, "family") if k not in rec and k not in _ADDED_LATER]
    if missing:
        return f"missing {', '.join(missing)}"
    for key, kind in _SCHEMA.items():
        if isinstance(rec[key], bool) or not isinstance(rec[key], kind):
            return f"{key} is {type(rec[key]).__name__}"
    for key in _OPTIONAL_NUMBERS:
        if rec[key] is not None and (isinstance(rec[key], bool) or not isinstance(rec[key], _NUMBER)):
            return f"{key} is {type(rec[key]).__name__}"
    if rec["status"] not in STATUSES:
        return f"status {rec['status']!r}"
    if rec["first_collision"] is not None and not isinstance(rec["first_collision"], dict):
        return "first_collision is not an object"
    return None


class EpisodeLog:
    """The only writer of a sweep directory's episodes: trajectory file first, then the JSON line."""

    def __init__(self, out: Path):
        self.out = Path(out)
        (self.out / TRAJECTORIES).mkdir(parents=True, exist_ok=True)
        self._f = open(self.out / EPISODES, "ab")  # noqa: SIM115 - open for the whole sweep

    def append(self, job: Job, family: str, result: dict) -> dict:
        line = dict(result["record"])
        line["family"] = family
        line["trajectory"] = None
        traj = result.get("trajectory")
        if traj is not None and len(traj.get("t", [])):
            import numpy as np

            name = trajectory_name(job.key)
            arrays = {k: np.asarray(v, dtype=np.float32) for k, v in traj.items()}
            tmp = self.out / TRAJECTORIES / f".{name}.tmp.npz"
            with open(tmp, "wb") as f:
                np.savez_compressed(f, **arrays)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, self.out / TRAJECTORIES / name)
            line["trajectory"] = f"{TRAJECTORIES}/{name}"
        if result.get("observer") is not None:
            line["observer"] = result["observer"]
        text = json.dumps(_finite(line), allow_nan=False, separators=(",", ":")) + "\n"
        self._f.write(text.encode())
        self._f.flush()
        os.fsync(self._f.fileno())
        return line

    def close(self) -> None:
        self._f.close()


def has_results(out: Path) -> bool:
    out = Path(out)
    return (out / EPISODES).exists() or (out / RUN_JSON).exists()


def check_out_dir(out: Path, resume: bool) -> None:
    """Refuse to write a new sweep over old results (and a --out that is not a directory)."""
    out = Path(out)
    if any(len(part.encode()) > 255 for part in out.absolute().parts):
        raise BenchError(f"--out: {out}: a path component is longer than 255 bytes")
    if out.exists() and not out.is_dir():
        raise BenchError(f"--out: {out}: exists and is not a directory")
    # Where it would be created: the nearest existing ancestor must be a writable directory.
    parent = out.absolute()
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir() or not os.access(parent, os.W_OK | os.X_OK):
        raise BenchError(f"--out: {out}: cannot be created or written ({parent} is not a writable directory)")
    if has_results(out) and not resume:
        raise BenchError(f"--out: {out}: already holds a sweep ({EPISODES}); add --resume to continue it, "
                         "or choose another --out")
    if resume and (out / EPISODES).exists():
        read_episodes(out)  # a corrupt file (not just a torn last line) is reported before anything runs


# ------------------------------------------------------------------------------------------ workers

def _worker_main(conn, observer_factory, plugins) -> None:
    """A worker process: run jobs from the pipe until told to stop or the parent goes away."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    os.environ.setdefault("MUJOCO_GL", "disable")
    from quadplan.plugins import load_plugins

    plugin_error = None
    try:
        load_plugins(plugins)
    except BaseException as e:  # every job then reports it, rather than a silent dead pool
        plugin_error = f"importing planner plug-ins {list(plugins)}: {_one_line(e)}"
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
                plugin_error_now = f"{_one_line(e)} raised outside the episode loop"
                result = {"record": error_record(job, plugin_error_now, config), "trajectory": None,
                          "observer": None}
        else:
            result = {"record": error_record(job, plugin_error, config), "trajectory": None, "observer": None}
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


class WorkerPool:
    """N spawned processes, one job each at a time; a dead worker's job becomes an error record."""

    def __init__(self, n: int, observer_factory: ObserverFactory | None = None, plugins: Iterable[str] = (),
                 episode_timeout: float | None = None):
        self.ctx = multiprocessing.get_context("spawn")
        self.observer_factory = observer_factory
        self.plugins = tuple(plugins)
        self.episode_timeout = episode_timeout
        self.workers = [_Worker(self.ctx, observer_factory, self.plugins) for _ in range(n)]

    def run(self, jobs: Iterable[Job], config) -> Iterator[tuple[Job, dict]]:
        # Jobs grouped by scenario, in order: a worker keeps to one scenario while it has jobs, so each
        # process compiles a world once (see world.build_world) instead of every worker compiling all.
        pending: dict[str, deque] = {}
        for job in jobs:
            pending.setdefault(job.scenario, deque()).append(job)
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
                    message = (f"planner exceeded the wall-clock limit of {self.episode_timeout:g} s" if hung
                               else f"worker process died ({_exit_text(w.proc)}) during the episode")
                    result = {"record": error_record(job, message, config), "trajectory": None, "observer": None}
                    w.conn.close()
                    w = self.workers[i] = _Worker(self.ctx, self.observer_factory, self.plugins)
                w.job = None
                self._feed(w, pending, config)   # before the caller's durable write: the worker never idles
                yield job, result

    def _feed(self, w: _Worker, pending: dict, config) -> None:
        if pending:
            key = w.last_scenario if w.last_scenario in pending else next(iter(pending))
            group = pending[key]
            w.job = group.popleft()
            if not group:
                del pending[key]
            w.last_scenario = key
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

    def terminate(self) -> None:
        """Stop now (Ctrl-C): the episodes in flight are lost and will rerun on resume."""
        for w in self.workers:
            if w.proc.is_alive():
                w.proc.terminate()
        for w in self.workers:
            w.proc.join(2)
            if w.proc.is_alive():
                w.proc.kill()
                w.proc.join()


# --------------------------------------------------------------------------------------------- sweep

@dataclass
class SweepResult:
    out: Path
    total: int                      # jobs in the sweep
    skipped: int                    # already complete on resume
    ran: int = 0                    # finished in this run
    interrupted: bool = False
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


def _run_info(sweep: Sweep, workers: int, command: str | None, resume: bool, plugins: list[dict]) -> dict:
    import platform

    return {
        "command": command,
        "resume": resume,
        "planners": sweep.planners, "baseline": sweep.baseline, "plugins": plugins,
        "scenarios": sweep.scenarios, "seeds": sweep.seeds, "full": sweep.full,
        "episodes": len(sweep.jobs), "workers": workers, "episode_timeout_s": sweep.episode_timeout,
        "episode_config": asdict(sweep.config),
        "versions": versions(), "git": git_commit(),
        "machine": {"platform": platform.platform(), "python": platform.python_version(),
                    "processor": platform.processor() or platform.machine(), "cpu_count": os.cpu_count()},
        "start": _now(), "end": None, "duration_s": None, "finished": None, "interrupted": None,
        "previous_sessions": [],
    }


def run_sweep(sweep: Sweep, out: str | Path, workers: int | None = None, resume: bool = False,
              progress: str = "bar", observer_factory: ObserverFactory | None = None,
              command: str | None = None, plugins: Iterable[str] = ()) -> SweepResult:
    """Run the sweep's missing episodes into `out`; returns when done or interrupted (Ctrl-C).

    progress: "bar" (tqdm on stderr), "log" (one plain line per finished episode on stderr) or "none".
    `command` is recorded in run.json. `plugins`: modules or files every worker imports first (planners
    registered outside quadplan), on top of the sweep's own. Episodes always run in spawned worker
    processes (also with one worker), so that a planner that crashes, exits or hangs costs only its own
    episode. Call `check_out_dir` first; this writes whatever it is given.
    """
    from quadplan.plugins import fingerprint, plugins_for, same_plugin

    out = Path(out)
    workers = (os.cpu_count() or 1) if workers is None else workers
    if workers < 1:
        raise BenchError(f"--workers: {workers}: need at least 1")
    t0 = time.perf_counter()
    if not resume and (out / EPISODES).exists():
        raise BenchError(f"--out: {out}: already holds a sweep; resume it or choose another directory")
    plugins = list(dict.fromkeys((*sweep.plugins, *plugins)))
    plugins += [p for p in plugins_for(sweep.planners) if not any(same_plugin(p, q) for q in plugins)]
    prints = fingerprint(plugins)
    with DirectoryLock(out):
        return _run_locked(sweep, out, workers, resume, progress, observer_factory, command, plugins, prints, t0)


def _run_locked(sweep, out, workers, resume, progress, observer_factory, command, plugins, prints, t0):
    if resume:
        _check_same_plugins(out, prints)
    done = read_episodes(out) if resume else {}
    # Resuming under another EpisodeConfig (changed defaults) would mix two experiments in one table.
    config, wanted = _finite(asdict(sweep.config)), {j.key for j in sweep.jobs}
    for key, rec in done.items():
        if key in wanted and rec.get("config") is not None and rec["config"] != config:
            raise BenchError(f"--resume: {out}: {key[0]} / {key[1]} / seed {key[2]} was run with another "
                             f"episode configuration ({rec['config']}); start a new --out")
    out.mkdir(parents=True, exist_ok=True)
    if resume:
        read_episodes(out, repair=True)  # cut off a torn last line before appending

    info = _run_info(sweep, workers, command, resume, prints)
    old = out / RUN_JSON
    if resume and old.exists():
        with contextlib.suppress(ValueError, OSError):
            prev = json.loads(old.read_text())
            info["previous_sessions"] = prev.pop("previous_sessions", []) + [prev]
    atomic_write(old, (json.dumps(info, indent=2) + "\n").encode())
    _write_scenarios(out, sweep)

    todo = [j for j in sweep.jobs if j.key not in done]
    result = SweepResult(out=out, total=len(sweep.jobs), skipped=len(sweep.jobs) - len(todo))
    counts = Counter(done[j.key]["status"] for j in sweep.jobs if j.key in done)
    result.counts = counts
    n_workers = max(1, min(workers, len(todo)))

    bar = None
    if progress == "bar":
        from tqdm import tqdm

        bar = tqdm(total=len(sweep.jobs), initial=result.skipped, unit="ep", file=sys.stderr,
                   dynamic_ncols=True, desc="bench", smoothing=0.05)
        bar.set_postfix_str(_postfix(counts))
    log = EpisodeLog(out)
    pool = None
    stop = contextlib.ExitStack()
    try:
        stop.enter_context(_sigterm_as_interrupt())
        pool = WorkerPool(n_workers, observer_factory, plugins, sweep.episode_timeout) if todo else None
        stream = pool.run(todo, sweep.config) if todo else iter(())
        for job, res in stream:
            line = log.append(job, sweep.families.get(job.scenario, job.scenario), res)
            result.ran += 1
            counts[line["status"]] += 1
            if bar is not None:
                bar.set_postfix_str(_postfix(counts), refresh=False)
                bar.update(1)
            elif progress == "log":
                n = result.skipped + result.ran
                extra = f"  {line['error']}" if line.get("error") else ""
                print(f"[{n}/{result.total}] {job.scenario} {job.planner} seed={job.seed}: {line['status']}"
                      f" ({line['sim_time']:.1f} s sim, {line['wall_time']:.2f} s wall){extra}",
                      file=sys.stderr, flush=True)
    except KeyboardInterrupt:
        result.interrupted = True
        if pool is not None:
            pool.terminate()
            pool = None
    finally:
        stop.close()
        if pool is not None:
            pool.close()
        log.close()
        if bar is not None:
            bar.close()
    result.duration = time.perf_counter() - t0
    info.update(end=_now(), duration_s=round(result.duration, 3), interrupted=result.interrupted,
                finished=result.skipped + result.ran, episodes_run=result.ran, episodes_resumed=result.skipped,
                status_counts=dict(counts))
    atomic_write(old, (json.dumps(info, indent=2) + "\n").encode())
    return result


class DirectoryLock:
    """One sweep at a time per results directory: an advisory `flock` on DIR/.lock, which the kernel
    releases when the process exits, however it exits. The holder's pid is in the file."""

    def __init__(self, out: Path):
        self.path = Path(out) / LOCK

    def __enter__(self):
        import fcntl

        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(self.fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            holder = os.pread(self.fd, 64, 0).decode(errors="replace").strip() or "unknown"
            os.close(self.fd)
            raise BenchError(f"--out: {self.path.parent}: in use by another sweep (pid {holder}); wait for it "
                             "to finish or choose another --out") from None
        os.ftruncate(self.fd, 0)
        os.pwrite(self.fd, f"{os.getpid()}\n".encode(), 0)
        return self

    def __exit__(self, *exc):
        import fcntl

        os.ftruncate(self.fd, 0)
        fcntl.flock(self.fd, fcntl.LOCK_UN)
        os.close(self.fd)


def _check_same_plugins(out: Path, prints: list[dict]) -> None:
    """A resumed sweep must run the plug-in code the finished episodes ran (by sha256 of the source)."""
    try:
        before = {p["plugin"]: p.get("sha256") for p in json.loads((out / RUN_JSON).read_text()).get("plugins", [])}
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return
    for p in prints:
        if p["plugin"] in before and before[p["plugin"]] != p["sha256"]:
            raise BenchError(f"--resume: {out}: plug-in {p['plugin']} changed since the sweep began "
                             f"(sha256 {str(before[p['plugin']])[:12]}... -> {str(p['sha256'])[:12]}...); "
                             "start a new --out")


def _write_scenarios(out: Path, sweep: Sweep) -> None:
    """The exact worlds of the sweep as TOML: the results stay plottable and re-runnable on their own."""
    from quadplan.scenario import scenario_to_toml

    d = out / SCENARIOS
    d.mkdir(exist_ok=True)
    index = {}
    for ref, scenario in sweep.worlds.items():
        name = scenario_file_name(ref)
        index[ref] = name
        path = d / name
        if not path.exists():
            with contextlib.suppress(Exception):  # a figure without obstacles is better than no sweep
                atomic_write(path, scenario_to_toml(scenario).encode())
    old = d / "index.json"
    if old.exists():
        with contextlib.suppress(ValueError, OSError):
            index = {**json.loads(old.read_text()), **index}
    atomic_write(old, (json.dumps(index, indent=1, sort_keys=True) + "\n").encode())


# ------------------------------------------------------------------------------------------ command

def resume_command(args) -> str:
    """The command that continues this sweep: the same options plus --resume."""
    import shlex

    parts = ["quadplan", "bench"]
    for ref in getattr(args, "plugin", None) or ():
        parts += ["--plugin", ref]
    for opt in ("planners", "baseline", "scenarios", "seeds", "workers", "episode_timeout"):
        value = getattr(args, opt, None)
        if value is not None:
            parts += [f"--{opt.replace('_', '-')}", format(value, "g") if isinstance(value, float) else str(value)]
    parts += ["--out", str(args.out)]
    if getattr(args, "record", "none") != "none":
        parts += ["--record", args.record]
    parts += [f"--{flag}" for flag in ("full", "quiet") if getattr(args, flag, False)]
    return shlex.join(parts + ["--resume"])


def cli(args, observer_factory: ObserverFactory | None = None) -> int:
    """`quadplan bench`: validate, sweep, report. Bad input raises BenchError before anything is written.

    `observer_factory` is handed to the workers (see ObserverFactory): the place for recordings.
    """
    import shlex

    if args.workers is not None and args.workers < 1:
        raise BenchError(f"--workers: {args.workers}: need at least 1")
    timeout = DEFAULT_EPISODE_TIMEOUT if args.episode_timeout is None else args.episode_timeout
    sweep = plan_sweep(args.planners, args.scenarios, args.seeds, full=args.full, baseline=args.baseline,
                       plugins=tuple(args.plugin or ()), episode_timeout=timeout)
    out = Path(args.out)
    check_out_dir(out, args.resume)
    command = resume_command(args)
    typed = shlex.join(["quadplan", *args.argv]) if getattr(args, "argv", None) is not None else command
    result = run_sweep(sweep, out, workers=args.workers, resume=args.resume,
                       progress="log" if args.quiet else "bar", command=typed, observer_factory=observer_factory)
    done = result.skipped + result.ran
    if result.interrupted:
        print(f"interrupted: {done} of {result.total} episodes are kept in {out / EPISODES}; "
              f"continue with:\n  {command}", file=sys.stderr)
        return 130
    from quadplan import report

    report.generate(out, baseline=sweep.baseline)
    print(f"{result.total} episodes ({result.ran} run now, {result.skipped} from before) in "
          f"{result.duration:.0f} s: {_postfix(result.counts) or 'none'}")
    print(f"results in {out}/: summary.md, episodes.csv, episodes.parquet, plots/, run.json")
    return 0

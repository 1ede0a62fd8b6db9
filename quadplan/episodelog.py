"""The durable episode log of a sweep directory: `episodes.jsonl` and what sits beside it.

A finished episode is one JSON line in `episodes.jsonl` (the SPEC §4 record plus `family` and
`trajectory`), appended, flushed and fsync'ed by the driver, the only writer: that line is the commit
point. Its trajectory (position at ~10 Hz and the movers' tracks) goes first into `trajectories/*.npz`
(temp file + `os.replace`), so a line never points at a missing or half-written file; a kill between
the two leaves an orphan `.npz` that the rerun overwrites. On resume a torn last line (a kill in the
middle of a write) is cut off and its episode runs again; every complete line is kept, so no finished
episode is lost and none is duplicated. Every line is checked against the record schema when it is
read (on resume and by the report), and a bad one is named by its line number.

One sweep at a time writes a directory: `DirectoryLock` holds an advisory lock on `DIR/.lock`.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import re
from pathlib import Path

from quadplan.suite import BenchError, Job

EPISODES = "episodes.jsonl"
TRAJECTORIES = "trajectories"
SCENARIOS = "scenarios"
RUN_JSON = "run.json"
LOCK = ".lock"


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("._") or "x"


NAME_MAX = 120  # characters of a file name before its hash and suffix (file systems allow 255 bytes)


def trajectory_name(key: tuple) -> str:
    """A file name unique to the key (scenario, planner, seed[, condition]): readable, with a short
    hash when characters had to be replaced or the name cut to NAME_MAX. `oracle` episodes keep the
    names they had before conditions existed."""
    scenario, planner, seed = key[:3]
    condition = key[3] if len(key) > 3 else "oracle"
    base = f"{_slug(scenario)}__{_slug(planner)}__{seed}"
    hashed = list(key[:3])
    if condition != "oracle":
        base += f"__{_slug(condition)}"
        hashed.append(condition)
    if _slug(scenario) != scenario or _slug(planner) != planner or _slug(condition) != condition \
            or len(base) > NAME_MAX:
        base = base[:NAME_MAX] + "__" + hashlib.sha1(json.dumps(hashed).encode()).hexdigest()[:8]
    return base + ".npz"


def scenario_file_name(ref: str) -> str:
    name = _slug(ref)
    if name != ref or len(name) > NAME_MAX:
        name = name[:NAME_MAX] + "__" + hashlib.sha1(ref.encode()).hexdigest()[:8]
    return name + ".toml"


def finite(o):
    """JSON without NaN/inf: non-finite floats become null, numpy values plain Python."""
    if isinstance(o, dict):
        return {k: finite(v) for k, v in o.items()}
    if isinstance(o, list | tuple):
        return [finite(v) for v in o]
    if hasattr(o, "tolist"):
        return finite(o.tolist())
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
        done[record_key(rec)] = rec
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


def record_key(rec: dict) -> tuple[str, str, int, str]:
    """An episode's identity; a line written before conditions existed is an `oracle` episode."""
    return (rec["scenario"], rec["planner"], rec["seed"], rec.get("condition") or "oracle")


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
        text = json.dumps(finite(line), allow_nan=False, separators=(",", ":")) + "\n"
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

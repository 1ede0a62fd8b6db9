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
import io
import json
import math
import os
from pathlib import Path

from quadplan.common import safeio
from quadplan.common.text import fold, slug
from quadplan.flight.schema import TRAJECTORY_DIR, record_problem
from quadplan.sweeps.suite import BenchError, Job

EPISODES = "episodes.jsonl"
TRAJECTORIES = TRAJECTORY_DIR
SCENARIOS = "scenarios"
RUN_JSON = "run.json"
LOCK = ".lock"

# Bounds on what is read from a results directory (README, "Limits"): nothing is read without one.
MAX_LOG_BYTES = 4 * 2**30        # episodes.jsonl: a line is ~1.5 kB, so about 2.5 million episodes
MAX_LINE_BYTES = 2**20           # one line of it
MAX_RUN_JSON_BYTES = 64 * 2**20  # run.json (it grows by one session per resume)
MAX_JSON_DEPTH = 32              # nesting of a line (the record itself is 3 deep)


NAME_MAX = 120  # characters of a file name before its hash and suffix (file systems allow 255 bytes)


def episode_stem(key: tuple) -> str:
    """A file name (without suffix) unique to the key (scenario, planner, seed[, condition]): readable,
    with a short hash when characters had to be replaced or the name cut to NAME_MAX. `oracle` episodes
    keep the names they had before conditions existed. Trajectories and recordings are named by it."""
    scenario, planner, seed = key[:3]
    condition = key[3] if len(key) > 3 else "oracle"
    base = f"{slug(scenario)}__{slug(planner)}__{seed}"
    hashed = list(key[:3])
    if condition != "oracle":
        base += f"__{slug(condition)}"
        hashed.append(condition)
    if slug(scenario) != scenario or slug(planner) != planner or slug(condition) != condition \
            or len(base) > NAME_MAX:
        base = base[:NAME_MAX] + "__" + hashlib.sha1(json.dumps(hashed).encode()).hexdigest()[:8]
    return base


def trajectory_name(key: tuple) -> str:
    return episode_stem(key) + ".npz"


def scenario_file_name(ref: str) -> str:
    name = slug(ref)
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
    """Write via an exclusive temp file in the same directory and `os.replace` (safeio.write_atomic):
    readers see old or new, never half, and a symlink in the file's place is replaced, not followed."""
    safeio.write_atomic(path, data)


def _strict_float(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):   # 1e999 parses as inf
        raise ValueError(f"non-finite number {text[:20]}")
    return value


def _no_constant(name: str):
    raise ValueError(f"{name} is not a number")


def _depth(o, limit: int) -> int:
    """Nesting depth of a parsed JSON value, stopping past `limit`."""
    stack, deepest = [(o, 1)], 0
    while stack:
        v, d = stack.pop()
        deepest = max(deepest, d)
        if deepest > limit:
            break
        if isinstance(v, dict):
            stack.extend((x, d + 1) for x in v.values())
        elif isinstance(v, list):
            stack.extend((x, d + 1) for x in v)
    return deepest


def parse_line(line: bytes):
    """One line of episodes.jsonl as a record, or (None, problem). Strict JSON: no NaN or Infinity,
    no number that overflows, bounded nesting."""
    if len(line) > MAX_LINE_BYTES:
        return None, f"longer than {MAX_LINE_BYTES} bytes"
    try:
        rec = json.loads(line, parse_float=_strict_float, parse_constant=_no_constant)
    except RecursionError:
        return None, "nested too deeply"
    except ValueError as e:
        return None, f"not JSON ({fold(e, 80)})"
    if _depth(rec, MAX_JSON_DEPTH) > MAX_JSON_DEPTH:
        return None, "nested too deeply"
    return rec, record_problem(rec)


def read_episodes(out: Path, repair: bool = False) -> dict[tuple[str, str, int, str], dict]:
    """The lines of `episodes.jsonl` by key, each checked against the record schema. A torn last line
    (no newline, or garbled at the very end) is skipped, and with `repair` cut off so that appending is
    safe; any other bad line, or a second line with a key already seen, raises BenchError naming it.
    The file must be a regular file of at most MAX_LOG_BYTES."""
    path = Path(out) / EPISODES
    if not os.path.lexists(path):
        return {}
    done: dict[tuple[str, str, int, str], dict] = {}
    first_line: dict[tuple, int] = {}
    good_end = pos = lineno = 0
    try:
        f = safeio.open_for_reading(path, MAX_LOG_BYTES, "episode log")
    except safeio.UnsafeFile as e:
        raise BenchError(str(e)) from None
    with f:
        size = os.fstat(f.fileno()).st_size
        while True:
            line = f.readline(MAX_LINE_BYTES + 2)
            if not line:
                break
            lineno += 1
            pos += len(line)
            if not line.endswith(b"\n"):
                if len(line) > MAX_LINE_BYTES:
                    raise BenchError(f"{path}: line {lineno}: longer than {MAX_LINE_BYTES} bytes; "
                                     "the file was edited or is corrupt")
                break  # no newline: a write that was cut short
            if not line.strip():
                good_end = pos
                continue
            rec, problem = parse_line(line[:-1])
            if problem is not None:
                if rec is None and pos >= size:  # the last line, newline and all, but garbled: torn
                    break
                raise BenchError(f"{path}: line {lineno}: not an episode record ({problem}); "
                                 "the file was edited or is corrupt")
            key = record_key(rec)
            if key in done:
                raise BenchError(f"{path}: line {lineno}: a second record of {key[0]} / {key[1]} / seed {key[2]} / "
                                 f"{key[3]} (first on line {first_line[key]}); the file was edited or is corrupt")
            done[key], first_line[key] = rec, lineno
            good_end = pos
    if repair and good_end < pos:
        fd = safeio.open_regular(path, os.O_RDWR)
        try:
            os.ftruncate(fd, good_end)
            os.fsync(fd)
        finally:
            os.close(fd)
    return done


def read_run_json(out: Path) -> dict | None:
    """run.json of a results directory (None when there is none), checked to be what the sweep wrote:
    a JSON object whose `plugins`, `inputs` and `previous_sessions` have their types."""
    path = Path(out) / RUN_JSON
    if not os.path.lexists(path):
        return None
    try:
        info = json.loads(safeio.read_bounded(path, MAX_RUN_JSON_BYTES, "run description"),
                          parse_float=_strict_float, parse_constant=_no_constant)
    except safeio.UnsafeFile as e:
        raise BenchError(str(e)) from None
    except (ValueError, RecursionError) as e:
        raise BenchError(f"{path}: not JSON ({fold(e, 80)}); the file was edited or is "
                         "corrupt") from None
    problem = None
    if not isinstance(info, dict):
        problem = f"a {type(info).__name__}, not an object"
    elif not isinstance(info.get("plugins", []), list) or not all(
            isinstance(p, dict) and isinstance(p.get("plugin"), str) and isinstance(p.get("sha256"), str | None)
            for p in info.get("plugins", [])):
        problem = "plugins is not a list of {plugin, sha256}"
    elif not isinstance(info.get("inputs", {}), dict) or not all(
            isinstance(k, str) and isinstance(v, dict) and isinstance(v.get("sha256"), str)
            for k, v in info.get("inputs", {}).items()):
        problem = "inputs is not a table of {sha256, ...} by scenario"
    elif not isinstance(info.get("previous_sessions", []), list):
        problem = "previous_sessions is not a list"
    if problem is not None:
        raise BenchError(f"{path}: not a run description ({problem}); the file was edited or is corrupt")
    return info


def record_key(rec: dict) -> tuple[str, str, int, str]:
    """An episode's identity; a line written before conditions existed is an `oracle` episode."""
    return (rec["scenario"], rec["planner"], rec["seed"], rec.get("condition") or "oracle")


class EpisodeLog:
    """The only writer of a sweep directory's episodes: trajectory file first, then the JSON line."""

    def __init__(self, out: Path):
        self.out = Path(out)
        safeio.make_dir(self.out / TRAJECTORIES)
        fd = safeio.open_regular(self.out / EPISODES, os.O_WRONLY | os.O_APPEND | os.O_CREAT)
        self._f = os.fdopen(fd, "ab")

    def append(self, job: Job, family: str, result: dict) -> dict:
        line = dict(result["record"])
        line["family"] = family
        line["trajectory"] = None
        traj = result.get("trajectory")
        if traj is not None and len(traj.get("t", [])):
            import numpy as np

            name = trajectory_name(job.key)
            buf = io.BytesIO()
            np.savez_compressed(buf, **{k: np.asarray(v, dtype=np.float32) for k, v in traj.items()})
            safeio.write_atomic(self.out / TRAJECTORIES / name, buf.getvalue())
            line["trajectory"] = f"{TRAJECTORIES}/{name}"
        if result.get("observer") is not None:
            line["observer"] = result["observer"]
        line = finite(line)
        problem = record_problem(line)
        if problem is not None:  # never write a line that the log's own check would refuse on resume
            from quadplan.sweeps.executor import error_record

            line = {**finite(error_record(job, f"the episode's record is invalid: {problem}")), "family": family,
                    "trajectory": line["trajectory"]}
        text = json.dumps(line, allow_nan=False, separators=(",", ":")) + "\n"
        self._f.write(text.encode())
        self._f.flush()
        os.fsync(self._f.fileno())
        return line

    def close(self) -> None:
        self._f.close()


def has_results(out: Path) -> bool:
    out = Path(out)
    return os.path.lexists(out / EPISODES) or os.path.lexists(out / RUN_JSON)


PATH_MAX = 4000  # bytes of an absolute --out path (Linux allows 4096, and the files inside add to it)


def check_out_dir(out: Path, resume: bool) -> None:
    """Refuse to write a new sweep over old results, and a --out that cannot hold one (not a directory,
    a path the OS cannot take, a place where no file can be created); on resume, read the old log and
    run.json first, so that a corrupt one is reported before anything runs."""
    if not str(out).strip():
        raise BenchError("--out: empty path; give a directory (default ./results)")
    out = Path(out)
    absolute = str(out.absolute())
    if "\0" in absolute:
        raise BenchError("--out: the path contains a NUL byte")
    if any(len(part.encode()) > 255 for part in out.absolute().parts):
        raise BenchError(f"--out: {absolute[:80]}...: a path component is longer than 255 bytes")
    if len(absolute.encode()) > PATH_MAX:
        raise BenchError(f"--out: {absolute[:80]}...: the path is longer than {PATH_MAX} bytes")
    if out.exists() and not out.is_dir():
        raise BenchError(f"--out: {out}: exists and is not a directory")
    # Where it would be created: the nearest existing ancestor must accept a new entry (a probe file is
    # made and removed: os.access says yes to root even on /proc).
    parent = out.absolute()
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise BenchError(f"--out: {out}: cannot be created ({parent} is not a directory)")
    try:
        safeio.check_writable_dir(parent, "--out")
    except safeio.UnsafeFile as e:
        raise BenchError(str(e)) from None
    for name in (EPISODES, LOCK):   # written in place (appended, locked): a link or special file is refused
        path = out / name
        if os.path.lexists(path) and not safeio.is_regular(path):
            what = "a symlink" if path.is_symlink() else safeio.describe_mode(os.lstat(path).st_mode)
            raise BenchError(f"--out: {path}: is {what}; quadplan writes only regular files it made")
    if has_results(out) and not resume:
        raise BenchError(f"--out: {out}: already holds a sweep ({EPISODES}); add --resume to continue it, "
                         "or choose another --out")
    if resume:
        read_run_json(out)
        read_episodes(out)  # a corrupt file (not just a torn last line) is reported before anything runs


class DirectoryLock:
    """One sweep at a time per results directory: an advisory `flock` on DIR/.lock, which the kernel
    releases when the process exits, however it exits. The holder's pid is in the file."""

    def __init__(self, out: Path):
        self.path = Path(out) / LOCK

    def __enter__(self):
        import fcntl

        self.path.parent.mkdir(parents=True, exist_ok=True)   # --out itself may be a link the user made
        try:
            self.fd = safeio.open_regular(self.path, os.O_RDWR | os.O_CREAT)
        except safeio.UnsafeFile as e:
            raise BenchError(f"--out: {e}") from None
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

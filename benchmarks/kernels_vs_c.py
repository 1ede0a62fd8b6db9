"""The local planners' and the sensor's kernels (numba) against the hand-written C they replace, side by side.

    python benchmarks/kernels_vs_c.py --before /path/to/tree/with/_fastplan [--repeat 5] [--quick]
                                      [--json out.json]

`--before` is a checkout whose planners use quadplan/_fastplan.c (built in place); this checkout's use the
kernels. One worker process per tree flies the same episodes (fcdapf, fcd-online, apf, vo on the paper
worlds and a few families, under `oracle` and `noisy`), the two back to back episode by episode so that
drift of the shared machine hits both alike, each once to warm up and then `--repeat` times; an episode's
figures are its best over the repeats: wall time, the planner's mean tick (the record's
planner_tick_mean_ms) and, under `noisy`, the sensor's mean capture (Sensor.capture timed in the worker).
Reported as ratios now / before per planner x world, and their geometric means per planner.

Then the start-up cost of a fresh worker process (import, one short episode of each planner): before, now
with an empty numba cache (NUMBA_CACHE_DIR a new directory: every kernel compiled), and now warm (the same
directory again).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PLANNERS = ("fcdapf", "fcd-online", "apf", "vo")
WORLDS = ("paper-static", "paper-dynamic", "head-on", "swarm:1", "crossing:1", "sparse:1", "trap:1")
CONDITIONS = ("oracle", "noisy")


def worker() -> None:
    """Serve episodes: read (world, planner, seed, condition) as JSON lines on stdin, fly each, write its wall
    time, tick mean and capture mean as a JSON line."""
    os.environ.setdefault("MUJOCO_GL", "disable")
    import quadplan.sensing as sensing
    from quadplan.scenario import load_scenario
    from quadplan.sim import run_episode

    spent = [0.0, 0]
    capture = sensing.Sensor.capture

    def timed(self, truth):
        t0 = time.perf_counter()
        out = capture(self, truth)
        spent[0] += time.perf_counter() - t0
        spent[1] += 1
        return out

    sensing.Sensor.capture = timed
    scenarios: dict = {}
    for line in sys.stdin:
        world, planner, seed, condition = json.loads(line)
        if world not in scenarios:
            scenarios[world] = load_scenario(world)
        spent[:] = [0.0, 0]
        rec = run_episode(scenarios[world], planner, seed=seed, condition=condition).record
        print(json.dumps({"wall": rec["wall_time"], "tick_ms": rec["planner_tick_mean_ms"],
                          "capture_us": spent[0] / spent[1] * 1e6 if spent[1] else None}), flush=True)


def start_up() -> float:
    """Seconds from a fresh process's start to the end of one short episode of each planner."""
    t0 = time.perf_counter()
    os.environ.setdefault("MUJOCO_GL", "disable")
    from quadplan.scenario import load_scenario
    from quadplan.sim import EpisodeConfig, run_episode

    sc = load_scenario("paper-dynamic")
    for p in PLANNERS:
        run_episode(sc, p, seed=0, config=EpisodeConfig(), condition="noisy")
    return time.perf_counter() - t0


def _run(tree: Path, code: str, env: dict | None = None) -> object:
    env = {**os.environ, "PYTHONPATH": str(tree), **(env or {})}
    start = time.perf_counter()
    out = subprocess.run([sys.executable, "-c", code], cwd=tree, env=env, check=True, capture_output=True,
                         text=True).stdout
    return json.loads(out.strip().splitlines()[-1]), time.perf_counter() - start


def _spawn_worker(tree: Path) -> subprocess.Popen:
    code = f"import sys; sys.path.insert(0, {str(ROOT / 'benchmarks')!r}); import kernels_vs_c as k; k.worker()"
    return subprocess.Popen([sys.executable, "-c", code], cwd=tree, env={**os.environ, "PYTHONPATH": str(tree)},
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)


def _fly(worker: subprocess.Popen, episode) -> dict:
    worker.stdin.write(json.dumps(episode) + "\n")
    worker.stdin.flush()
    return json.loads(worker.stdout.readline())


def _gmean(xs):
    xs = [x for x in xs if x and x > 0]
    return math.exp(sum(map(math.log, xs)) / len(xs)) if xs else None


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--before", required=True, type=Path)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--quick", action="store_true", help="two worlds, one seed")
    ap.add_argument("--json")
    args = ap.parse_args(argv)
    worlds = WORLDS[:2] + WORLDS[3:4] if args.quick else WORLDS
    episodes = [(w, p, 1, c) for w in worlds for p in PLANNERS for c in CONDITIONS]
    trees = {"before": args.before.resolve(), "now": ROOT}
    workers = {name: _spawn_worker(tree) for name, tree in trees.items()}
    best: dict[str, dict] = {"before": {}, "now": {}}
    try:
        for r in range(args.repeat + 1):
            for episode in episodes:
                key = "/".join(map(str, episode))
                # The two trees fly the episode back to back, alternating which goes first.
                for name in (("before", "now") if r % 2 else ("now", "before")):
                    v = _fly(workers[name], episode)
                    if r == 0:                      # warm-up: worlds built, kernels loaded
                        continue
                    old = best[name].setdefault(key, v)
                    for k, x in v.items():
                        if x is not None and x < old[k]:
                            old[k] = x
    finally:
        for w in workers.values():
            w.stdin.close()
            w.wait()

    rows, summary = [], {}
    print(f"{'episode':45s} {'wall':>7s} {'tick':>7s} {'capture':>8s}   (now / before)")
    for key in best["before"]:
        b, n = best["before"][key], best["now"][key]
        ratio = {k: (n[k] / b[k] if b[k] and n[k] is not None else None) for k in b}
        rows.append({"episode": key, "before": b, "now": n, "ratio": ratio})
        cap = f"{ratio['capture_us']:8.3f}" if ratio["capture_us"] else f"{'':8s}"
        print(f"{key:45s} {ratio['wall']:7.3f} {ratio['tick_ms']:7.3f} {cap}")
    for p in PLANNERS:
        for c in CONDITIONS:
            sel = [r["ratio"] for r in rows if r["episode"].split("/")[1] == p and r["episode"].endswith(c)]
            summary[f"{p}/{c}"] = {k: _gmean([s[k] for s in sel]) for k in ("wall", "tick_ms", "capture_us")}
    print("\ngeometric means, now / before:")
    for k, v in summary.items():
        print(f"  {k:20s} " + "  ".join(f"{m} {x:.3f}" for m, x in v.items() if x))

    startup_code = (f"import sys, json; sys.path.insert(0, {str(ROOT / 'benchmarks')!r}); import kernels_vs_c as k; "
                    "print(json.dumps(k.start_up()))")
    with tempfile.TemporaryDirectory() as cache:
        start = {"before": _run(trees["before"], startup_code),
                 "now_cold": _run(ROOT, startup_code, {"NUMBA_CACHE_DIR": cache}),
                 "now_warm": _run(ROOT, startup_code, {"NUMBA_CACHE_DIR": cache})}
    print("\nstart-up (process start to one noisy paper-dynamic episode of each planner; in-process s, whole "
          "process s):")
    for k, (inner, whole) in start.items():
        print(f"  {k:9s} {inner:6.2f} {whole:6.2f}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"episodes": rows, "summary": summary, "start_up": start}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())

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

Then the inner loops alone, in one process (`in_process`): the kernels against the C extension of `--before`
loaded from that tree, on the inputs of real ticks (fcdapf's patch and its reads, vo_select, the sensor's
noisy view), interleaved, best of 5: less exposed to the machine's load than whole episodes.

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
    try:
        import quadplan.flight.sensing as sensing
        from quadplan.flight.sim import run_episode
        from quadplan.worlds.scenario import load_scenario
    except ImportError:                     # a tree from before the layers' folders (the C's last)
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


def _tick_of(world: str, planner: str, condition: str, at: float = 3.0):
    """The planner's view at sim time `at` of a seed-1 episode, and the episode's run (for its sensor)."""
    from quadplan.flight.sim import run_episode
    from quadplan.planners import make_planner
    from quadplan.worlds.scenario import load_scenario

    seen = {}

    class Observer:
        def on_start(self, world, planner):
            pass

        def on_tick(self, t, obs, setpoint, debug):
            if "obs" not in seen and t >= at:
                seen["obs"] = obs

        def on_event(self, *args):
            pass

    run_episode(load_scenario(world), make_planner(planner), seed=1, observer=Observer(), condition=condition)
    return seen["obs"]


def _race_world(c_ext, world: str, race) -> None:
    """in_process's races on one world: fcdapf's patch and its reads, vo_select, the noisy view."""
    import numpy as np

    from quadplan.flight.conditions import parse_condition
    from quadplan.flight.sensing import Sensor
    from quadplan.flight.sim import EpisodeRun
    from quadplan.kernels import local
    from quadplan.planners import make_planner, packing
    from quadplan.planners.fcd import _Patch
    from quadplan.worlds.scenario import load_scenario

    # fcdapf: the patch of one decision and its reads (the neighbours of the cell and of two rollout cells)
    obs = _tick_of(world, "fcdapf", "oracle")
    p = make_planner("fcdapf")
    p.reset(obs)
    p.plan(obs)
    p.plan(obs)
    cmap, padded, r = p._map, p._padded, p._radius
    here = p._grid.cell_of(obs.xy)
    reads = [(r, r), (r + 1, r + 1), (r + 2, r + 1)]

    def c_patch():
        lazy = c_ext.cell_values(padded.part, padded.centres, padded.inside, here[0] + padded.pad - r,
                                 here[1] + padded.pad - r, 2 * r + 1, cmap.moving, float(cmap.gains.k_rd),
                                 cmap.distance == "centre", float(cmap.quad_radius), float(cmap.clip),
                                 float(cmap.lookahead), (), float(cmap.gains.k_rs), packing._FOOTPRINTS,
                                 packing.footprint)
        for a, b in reads:
            lazy.neighbours(a, b)
            lazy.value(a, b)

    def k_patch():
        patch = _Patch(cmap, here, r, p._static_part, padded)
        for a, b in reads:
            cell = (here[0] + a - r, here[1] + b - r)
            patch.neighbours(cell)
            patch[cell]                                  # noqa: B018 - the read is what is timed

    race(f"fcdapf patch {world} ({len(cmap.moving)} movers)", c_patch, k_patch)

    # vo: the clearance of every candidate and the choice
    obs = _tick_of(world, "vo", "oracle")
    p = make_planner("vo")
    p.reset(obs)
    p.plan(obs)
    args = {}
    select = local.vo_select

    def spy(*a):
        args["a"] = a
        return select(*a)

    local.vo_select = spy
    p.plan(obs)
    local.vo_select = select
    x, y, cand, terms, clearance, px, py, has_previous, qx, qy, smoothing = args["a"]
    c_terms = [(*t[:4], bool(t[4]), *t[5:11], int(t[11]), t[12], t[13], t[14], int(t[15])) for t in terms.tolist()]
    previous = (qx, qy) if has_previous else None
    race(f"vo_select {world} ({len(terms)} terms)",
         lambda: c_ext.vo_select((x, y), cand, clearance, c_terms, (px, py), previous, smoothing),
         lambda: select(*args["a"]))

    # the sensor's noisy view
    run = EpisodeRun(load_scenario(world), "fcdapf", 1, condition="noisy")
    truth = run.start()
    sensor = Sensor(parse_condition("noisy"), run.world, run._sensor._geoms, run.config.planner_rate, 1)
    n = len(truth.obstacles)
    z, visible = sensor._normals.row(6 + 4 * n), [True] * n
    sensor._noisy_view(truth, visible, z)
    sp, sv = sensor._static
    race(f"noisy view {world} ({n} obstacles)",
         lambda: c_ext.sense_noisy(truth, visible, z, len(sp), sp, sv, np.empty((2, 3)), np.empty((2 * n, 2))),
         lambda: sensor._noisy_view(truth, visible, z))


def in_process(before: Path, calls: int = 20000) -> dict:
    """The inner loops alone, in one process: this tree's kernels against `before`'s quadplan/_fastplan (its
    extension module loaded from that tree), on the inputs of real ticks, interleaved; best of 5 (us/call)."""
    import glob
    import importlib.machinery
    import importlib.util
    import timeit

    path = glob.glob(str(before / "quadplan" / "_fastplan*.so"))[0]
    loader = importlib.machinery.ExtensionFileLoader("_fastplan", path)
    c_ext = importlib.util.module_from_spec(importlib.util.spec_from_file_location("_fastplan", path, loader=loader))
    loader.exec_module(c_ext)
    out = {}

    def race(name, c_call, kernel_call):
        c_best = k_best = math.inf
        for _ in range(5):
            c_best = min(c_best, timeit.timeit(c_call, number=calls) / calls * 1e6)
            k_best = min(k_best, timeit.timeit(kernel_call, number=calls) / calls * 1e6)
        out[name] = {"c_us": c_best, "kernel_us": k_best, "ratio": k_best / c_best}

    for world in ("paper-dynamic", "swarm:1"):
        _race_world(c_ext, world, race)
    return out


def start_up() -> float:
    """Seconds from a fresh process's start to the end of one short episode of each planner."""
    t0 = time.perf_counter()
    os.environ.setdefault("MUJOCO_GL", "disable")
    from quadplan.flight.sim import EpisodeConfig, run_episode
    from quadplan.worlds.scenario import load_scenario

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

    code = (f"import sys, json; sys.path.insert(0, {str(ROOT / 'benchmarks')!r}); import kernels_vs_c as k; "
            f"print(json.dumps(k.in_process(k.Path({str(trees['before'])!r}))))")
    inner = _run(ROOT, code)[0]
    print("\nin one process, this tree's kernels against the C of --before, best of 5 (us per call):")
    for k, v in inner.items():
        print(f"  {k:42s} C {v['c_us']:7.2f}  kernel {v['kernel_us']:7.2f}  ratio {v['ratio']:.2f}")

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
            json.dump({"episodes": rows, "summary": summary, "in_process": inner, "start_up": start}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())

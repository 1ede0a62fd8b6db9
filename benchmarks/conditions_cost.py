"""What conditions cost per episode, measured side by side in one run (issue 15's speed targets).

    python benchmarks/conditions_cost.py [--repeat 5] [--before COMMIT] [--quick] [--json out.json]

Two comparisons, each a ratio of wall times measured in the same run (the machines are shared and noisy:
absolute numbers drift, ratios much less):

1. `oracle` now against `oracle` before conditions existed in the episode: a copy of this checkout's
   package in a temporary directory with the files the plumbing changed (`CHANGED`: the episode loop,
   the world, the grid planners' shell) as they were at COMMIT (default: the parent of the commit that
   brought conditions in), flown by a worker process importing it. Everything else (planners being
   worked on, the compiled extensions) is the same in both trees, and so are the episodes and their
   trajectories (pinned records): the ratio is the cost of the plumbing on the oracle path. Target <= 1.05.
2. `range-3`, `noisy` and `occluded` against `oracle` now, on the same episodes. A condition changes what
   a planner does (other paths, other outcomes, an earlier collision), so the figure compared is wall time
   per simulated second of the episode, summed over the episodes; the same figure is given for a planner
   that ignores obstacles (`straight`), whose flight the sensor does not change, so that there the ratio
   is the sensor's own cost. Targets: range and noisy <= 1.1, occluded <= 1.3.

Each worker flies every episode once to warm up (worlds compiled, caches filled), then `--repeat` rounds,
each round every episode under every condition back to back; an episode's time is its fastest round.
Workers alternate (before, now, before, now, ...) so that drift of the machine hits both alike.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
EPISODES = [("paper-static", "fcdapf", 0), ("paper-dynamic", "fcdapf", 1), ("slalom", "astar", 1),
            ("wall-gap", "dstar-lite", 0), ("head-on", "vo", 2), ("u-trap", "apf", 1), ("sparse:1", "thetastar", 0),
            ("crossing:1", "dstar-lite", 0), ("swarm:1", "fcdapf", 0), ("corridor:1", "astar", 0)]
BLIND = [("paper-static", "straight", 0), ("slalom", "straight", 1), ("swarm:1", "straight", 0),
         ("sparse:1", "straight", 0)]
CONDITIONS = ("oracle", "range-3", "noisy", "occluded")
TARGETS = {"oracle_vs_before": 1.05, "range-3": 1.1, "noisy": 1.1, "occluded": 1.3}
INTRODUCED = "Conditions inside the episode"     # the subject of the commit that brought them


# --------------------------------------------------------------------------- the worker (either tree)

def worker(episodes: list, conditions: list[str], repeat: int) -> dict:
    """Fly each (scenario, planner, seed) under each condition: best wall time and sim time."""
    os.environ.setdefault("MUJOCO_GL", "disable")
    import inspect

    import quadplan
    from quadplan.flight.sim import run_episode
    from quadplan.worlds.scenario import load_scenario

    takes_condition = "condition" in inspect.signature(run_episode).parameters
    scenarios = {s: load_scenario(s) for s, _, _ in episodes}
    conditions = [c for c in conditions if c == "oracle" or takes_condition]
    out = {}
    # Rounds outermost, conditions innermost: the conditions of an episode are timed back to back, so
    # that the machine's drift (shared cores) hits them alike; the first round warms up.
    for k in range(repeat + 1):
        for s, p, seed in episodes:
            for cond in conditions:
                extra = {} if cond == "oracle" else {"condition": cond}
                t0 = time.perf_counter()
                rec = run_episode(scenarios[s], p, seed=seed, **extra).record
                wall = time.perf_counter() - t0
                key = f"{cond}|{s}|{p}|{seed}"
                if k == 0:
                    out[key] = {"wall": float("inf"), "sim": rec["sim_time"], "status": rec["status"]}
                else:
                    out[key]["wall"] = min(out[key]["wall"], wall)
    return {"quadplan": quadplan.__file__, "results": out}


# --------------------------------------------------------------------------- the driver

def before_commit() -> str:
    log = subprocess.run(["git", "log", "--format=%H %s", "-n", "200"], cwd=ROOT, capture_output=True, text=True,
                         check=True).stdout.splitlines()
    for line in log:
        sha, _, subject = line.partition(" ")
        if subject.startswith(INTRODUCED):
            return sha + "^"
    raise SystemExit("error: the commit that brought conditions into the episode is not in the last 200")


CHANGED = ("quadplan/flight/sim.py", "quadplan/worlds/world.py", "quadplan/planners/grid.py")
"""The files that bringing conditions into the episode changed on the oracle path."""


def extract(commit: str, into: Path) -> Path:
    """This checkout's package (sources and compiled extensions, whatever else is being worked on) with
    `CHANGED` as they were at `commit`: the two trees differ in exactly the condition plumbing."""
    shutil.copytree(ROOT / "quadplan", into / "quadplan", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copytree(ROOT / "assets", into / "assets")
    for path in CHANGED:
        old = subprocess.run(["git", "show", f"{commit}:{path}"], cwd=ROOT, capture_output=True, check=True).stdout
        (into / path).write_bytes(old)
    return into


def run_worker(pythonpath: Path | None, episodes, conditions, repeat) -> dict:
    env = dict(os.environ, MUJOCO_GL="disable")
    if pythonpath is not None:
        env["PYTHONPATH"] = str(pythonpath)
    payload = json.dumps({"episodes": episodes, "conditions": list(conditions), "repeat": repeat})
    p = subprocess.run([sys.executable, __file__, "--worker", payload], env=env, capture_output=True, text=True,
                       check=False)
    if p.returncode != 0:
        raise SystemExit(f"error: worker failed: {p.stderr.strip().splitlines()[-1] if p.stderr else p.returncode}")
    return json.loads(p.stdout)


def merge(runs: list[dict]) -> dict:
    """Per key, the fastest of the workers' times."""
    out = {}
    for r in runs:
        for k, v in r["results"].items():
            if k not in out or v["wall"] < out[k]["wall"]:
                out[k] = v
    return out


def per_sim_second(res: dict, cond: str, episodes) -> float:
    keys = [f"{cond}|{s}|{p}|{seed}" for s, p, seed in episodes]
    return sum(res[k]["wall"] for k in keys) / sum(res[k]["sim"] for k in keys)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=5, help="timed rounds per episode and worker (default 5)")
    ap.add_argument("--workers", type=int, default=2, help="worker processes per tree, alternating (default 2)")
    ap.add_argument("--before", help="the commit to compare oracle with (default: before conditions)")
    ap.add_argument("--quick", action="store_true", help="fewer episodes and rounds (a smoke test)")
    ap.add_argument("--json", help="write the figures here too")
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        job = json.loads(args.worker)
        print(json.dumps(worker([tuple(e) for e in job["episodes"]], job["conditions"], job["repeat"])))
        return 0
    episodes, blind, repeat = (EPISODES[:4], BLIND[:2], 2) if args.quick else (EPISODES, BLIND, args.repeat)
    commit = args.before or before_commit()
    with tempfile.TemporaryDirectory(prefix="quadplan-before-") as tmp:
        tree = extract(commit, Path(tmp))
        before_runs, now_runs = [], []
        for _ in range(args.workers):
            before_runs.append(run_worker(tree, episodes, ["oracle"], repeat))
            now_runs.append(run_worker(None, episodes + blind, CONDITIONS, repeat))
    assert all(r["quadplan"].startswith(str(Path(tmp))) for r in before_runs), "the before worker imported this tree"
    before, now = merge(before_runs), merge(now_runs)

    rows, figures = [], {}
    keys = [f"oracle|{s}|{p}|{seed}" for s, p, seed in episodes]
    ratio = sum(now[k]["wall"] for k in keys) / sum(before[k]["wall"] for k in keys)
    figures["oracle_vs_before"] = ratio
    rows.append(("oracle now / oracle before", "same episodes, total wall", ratio, TARGETS["oracle_vs_before"]))
    for k in keys:
        if now[k]["sim"] != before[k]["sim"] or now[k]["status"] != before[k]["status"]:
            raise SystemExit(f"error: {k}: the oracle episode changed ({before[k]} -> {now[k]})")
    base, base_blind = per_sim_second(now, "oracle", episodes), per_sim_second(now, "oracle", blind)
    for cond in CONDITIONS[1:]:
        r = per_sim_second(now, cond, episodes) / base
        rb = per_sim_second(now, cond, blind) / base_blind
        figures[cond] = r
        figures[f"{cond}_straight"] = rb
        rows.append((f"{cond} / oracle", "planners, wall per sim s", r, TARGETS[cond]))
        rows.append((f"{cond} / oracle", "straight (sensor only), wall per sim s", rb, TARGETS[cond]))

    print(f"conditions cost: {len(episodes)} episodes (+{len(blind)} straight), best of {repeat} rounds x "
          f"{args.workers} workers per tree; before = {commit}")
    print(f"{'ratio':<28} {'measured on':<40} {'value':>6} {'target':>7}  ok")
    ok_all = True
    for name, on, value, target in rows:
        ok = value <= target
        ok_all &= ok
        print(f"{name:<28} {on:<40} {value:6.3f} {'<= ' + format(target, 'g'):>7}  {'yes' if ok else 'NO'}")
    print("\nper episode (wall ms; oracle before | now | range-3 | noisy | occluded):")
    for s, p, seed in episodes + blind:
        cells = []
        k = f"oracle|{s}|{p}|{seed}"
        cells.append(f"{before[k]['wall'] * 1e3:7.1f}" if k in before else "      -")
        for cond in CONDITIONS:
            v = now[f"{cond}|{s}|{p}|{seed}"]
            cells.append(f"{v['wall'] * 1e3:7.1f} {v['status'][:4]}")
        print(f"  {s:>13} {p:<10} {seed}  " + "  ".join(cells))
    if args.json:
        Path(args.json).write_text(json.dumps({"figures": figures, "targets": TARGETS, "before": commit,
                                               "now": now, "oracle_before": before}, indent=1) + "\n")
    return 0 if ok_all else 1


if __name__ == "__main__":
    sys.exit(main())

"""Every 2-D planner x every default-suite world against the tree with the hand-written C (issue 21's measure).

    python benchmarks/suite_vs_c.py --before /path/to/tree/with/_fastgrid [--seeds 0-2] [--repeat 3]
                                    [--planners a,b] [--families f,g] [--fixed s,t] [--json out.json]

`--before` is a checkout of the code before the kernels (quadplan/_fastgrid.c, _fastplan.c and _fastctl.c,
built in place: `python setup.py build_ext --inplace`), or any other checkout to compare with (its compiled
segment copied or built in place); this checkout flies the kernels. Both fly in this one
process: `--before`'s package is copied to a temporary directory as `quadplan_before` (its imports of
itself renamed, its built extension modules and assets beside it), so that the two are timed episode by
episode in turn, alternating which goes first, under the same load: the machine is shared, and two
processes drift apart by more than the difference measured. The planners the two trees share fly the
paper's worlds and the default suite's 2-D families under `oracle`: each episode once to warm up, then
`--repeat` times, keeping its best wall time and best mean planner tick. Reported: now / before per planner
x family (geometric mean over the family's seeds), per planner, and the ratio of the sums; and whether the
two trees flew the same flights (status, time to goal and path length equal).
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import re
import shutil
import sys
import tempfile
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "disable")
sys.path.insert(0, str(Path(__file__).resolve().parent))
from kernels_vs_c import _gmean  # noqa: E402

PLANNERS = ("straight", "fcd", "fcd-online", "fcdapf", "apf", "astar", "thetastar", "dstar-lite", "vo")
FIXED = ("paper-static", "paper-dynamic")
FAMILIES = ("sparse", "dense", "crossing", "trap", "corridor", "swarm")
SAME = ("status", "time_to_goal", "path_length")


def _seeds(text: str) -> list[int]:
    a, _, b = text.partition("-")
    return list(range(int(a), int(b or a) + 1))


def renamed_copy(tree: Path, into: Path, name: str = "quadplan_before") -> None:
    """`tree`'s quadplan package copied into `into` as `name`, its imports of itself renamed, with its built
    extension modules (whose init functions are named by the module's last part) and its assets."""
    shutil.copytree(tree / "quadplan", into / name, ignore=shutil.ignore_patterns("__pycache__"))
    for py in (into / name).rglob("*.py"):
        py.write_text(re.sub(r"\bquadplan\b", name, py.read_text()))
    shutil.copytree(tree / "assets", into / "assets")


def _episode_runners(name: str):
    """(load_scenario, run_episode) of package `name`, in the layered tree's modules or the flat one's."""
    try:
        sim, scenario = (importlib.import_module(f"{name}.{m}") for m in ("flight.sim", "worlds.scenario"))
    except ImportError:
        sim, scenario = (importlib.import_module(f"{name}.{m}") for m in ("sim", "scenario"))
    return scenario.load_scenario, sim.run_episode


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--before", required=True, type=Path)
    ap.add_argument("--seeds", default="0-2", help="seeds of each family (a or a-b)")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--planners", default=",".join(PLANNERS))
    ap.add_argument("--families", default=",".join(FAMILIES),
                    help="generated families (e.g. the 3-D ones, against a tree that has them)")
    ap.add_argument("--fixed", default=",".join(FIXED), help="fixed scenarios ('' for none)")
    ap.add_argument("--json")
    args = ap.parse_args(argv)
    planners = args.planners.split(",")
    fixed, families = [w for w in args.fixed.split(",") if w], [f for f in args.families.split(",") if f]
    worlds = [(w, 0) for w in fixed] + [(f"{f}:{s}", s) for f in families for s in _seeds(args.seeds)]
    episodes = [(w, p, seed) for w, seed in worlds for p in planners]
    best: dict[str, dict] = {"before": {}, "now": {}}
    total = len(episodes) * (args.repeat + 1)
    with tempfile.TemporaryDirectory() as tmp:
        renamed_copy(args.before.resolve(), Path(tmp))
        sys.path.insert(0, tmp)
        sides = {"before": _episode_runners("quadplan_before"), "now": _episode_runners("quadplan")}
        scenarios = {(name, w): load(w) for name, (load, _) in sides.items() for w, _ in worlds}
        for r in range(args.repeat + 1):
            for i, (world, planner, seed) in enumerate(episodes):
                key = f"{world}/{planner}"
                for name in (("before", "now") if (r + i) % 2 else ("now", "before")):
                    rec = sides[name][1](scenarios[name, world], planner, seed=seed).record
                    if r == 0:                      # warm-up: worlds built, kernels loaded
                        continue
                    v = {"wall": rec["wall_time"], "tick_ms": rec["planner_tick_mean_ms"],
                         **{k: rec[k] for k in SAME}}
                    old = best[name].setdefault(key, v)
                    for k in ("wall", "tick_ms"):
                        old[k] = min(old[k], v[k])
                print(f"\r{r * len(episodes) + i + 1}/{total} episodes per tree", end="", file=sys.stderr)
        print(file=sys.stderr)

    rows = []
    for key, b in best["before"].items():
        n = best["now"][key]
        world, planner = key.split("/")
        rows.append({"planner": planner, "family": world.split(":")[0], "world": world, "before": b, "now": n,
                     "wall": n["wall"] / b["wall"], "tick": n["tick_ms"] / b["tick_ms"],
                     "same": all(b[k] == n[k] for k in SAME)})
    families = fixed + families
    print("wall time now / before (geometric mean over seeds); tick in brackets")
    print(f"{'':12s}" + "".join(f"{f:>16s}" for f in families) + f"{'all':>16s}")
    summary = {}
    for p in planners:
        cells = []
        for f in families + ["all"]:
            sel = [r for r in rows if r["planner"] == p and (f == "all" or r["family"] == f)]
            wall, tick = _gmean([r["wall"] for r in sel]), _gmean([r["tick"] for r in sel])
            summary[f"{p}/{f}"] = {"wall": wall, "tick": tick}
            cells.append(f"{wall:7.3f} ({tick:5.2f})")
        print(f"{p:12s}" + "".join(f"{c:>16s}" for c in cells))
    sums = {k: sum(r["now"][m] for r in rows) / sum(r["before"][m] for r in rows)
            for k, m in (("wall", "wall"), ("tick", "tick_ms"))}
    worst = max(rows, key=lambda r: r["wall"])
    print(f"\nsum of best wall times now / before {sums['wall']:.3f}; worst episode {worst['world']}/"
          f"{worst['planner']} {worst['wall']:.3f} ({worst['before']['wall'] * 1e3:.0f} ms before)")
    differ = [f"{r['world']}/{r['planner']}" for r in rows if not r["same"]]
    print(f"same flights ({', '.join(SAME)}): {len(rows) - len(differ)} of {len(rows)}"
          + (f"; differ: {', '.join(differ)}" if differ else ""))
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"rows": rows, "summary": summary, "sums": sums}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())

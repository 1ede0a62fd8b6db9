"""Every 2-D planner x every default-suite world against the tree with the hand-written C (issue 21's measure).

    python benchmarks/suite_vs_c.py --before /path/to/tree/with/_fastgrid [--seeds 0-2] [--repeat 3]
                                    [--planners a,b] [--json out.json]

`--before` is a checkout of the code before the kernels (quadplan/_fastgrid.c, _fastplan.c and _fastctl.c,
built in place: `python setup.py build_ext --inplace`); this checkout flies the kernels. One worker process
per tree (kernels_vs_c.worker) flies the planners the two trees share on the paper's worlds and the default
suite's 2-D families under `oracle`, the two trees back to back episode by episode, alternating which goes
first, so that drift of the shared machine hits both alike: each episode once to warm up, then `--repeat`
times, keeping its best wall time and best mean planner tick. Reported: now / before per planner x family
(geometric mean over the family's seeds), per planner, and the ratio of the sums; and whether the two trees
flew the same flights (status, time to goal and path length equal).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from kernels_vs_c import ROOT, _fly, _gmean, _spawn_worker  # noqa: E402

PLANNERS = ("straight", "fcd", "fcd-online", "fcdapf", "apf", "astar", "thetastar", "dstar-lite", "vo")
FIXED = ("paper-static", "paper-dynamic")
FAMILIES = ("sparse", "dense", "crossing", "trap", "corridor", "swarm")
SAME = ("status", "time_to_goal", "path_length")


def _seeds(text: str) -> list[int]:
    a, _, b = text.partition("-")
    return list(range(int(a), int(b or a) + 1))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--before", required=True, type=Path)
    ap.add_argument("--seeds", default="0-2", help="seeds of each family (a or a-b)")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--planners", default=",".join(PLANNERS))
    ap.add_argument("--json")
    args = ap.parse_args(argv)
    planners = args.planners.split(",")
    worlds = [(w, 0) for w in FIXED] + [(f"{f}:{s}", s) for f in FAMILIES for s in _seeds(args.seeds)]
    episodes = [(w, p, seed, "oracle") for w, seed in worlds for p in planners]
    workers = {"before": _spawn_worker(args.before.resolve()), "now": _spawn_worker(ROOT)}
    best: dict[str, dict] = {"before": {}, "now": {}}
    total = len(episodes) * (args.repeat + 1)
    try:
        for r in range(args.repeat + 1):
            for i, episode in enumerate(episodes):
                key = "/".join(map(str, episode[:2]))
                for name in (("before", "now") if (r + i) % 2 else ("now", "before")):
                    v = _fly(workers[name], episode)
                    if r == 0:                      # warm-up: worlds built, kernels loaded
                        continue
                    old = best[name].setdefault(key, dict(v))
                    for k in ("wall", "tick_ms"):
                        old[k] = min(old[k], v[k])
                print(f"\r{r * len(episodes) + i + 1}/{total} episodes per tree", end="", file=sys.stderr)
        print(file=sys.stderr)
    finally:
        for w in workers.values():
            w.stdin.close()
            w.wait()

    rows = []
    for key, b in best["before"].items():
        n = best["now"][key]
        world, planner = key.split("/")
        rows.append({"planner": planner, "family": world.split(":")[0], "world": world, "before": b, "now": n,
                     "wall": n["wall"] / b["wall"], "tick": n["tick_ms"] / b["tick_ms"],
                     "same": all(b[k] == n[k] for k in SAME)})
    families = list(FIXED) + list(FAMILIES)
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

"""Wall-time cost of a rerun recording: the same episode with and without `quadplan.outputs.record.Recorder`.

One process; a recorded warm-up episode first (its extra cost, the first `finish()` in a process imports
and sets up rerun; it is reported apart), then `--repeats` alternating pairs: unrecorded `run_episode`, and
recorded `run_episode` + `Recorder.finish` (writing the .rrd). The recording cost is the ratio of
the fastest runs (the least disturbed by other load on the machine; the ratio of the medians is
printed too); the target is at most 1.3.

    python benchmarks/recording_cost.py [--scenario paper-dynamic] [--planner fcdapf] [--repeats 7]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "disable")

from quadplan.flight.sim import run_episode  # noqa: E402
from quadplan.outputs.record import Recorder  # noqa: E402
from quadplan.planners import make_planner, planner_names  # noqa: E402
from quadplan.worlds.scenario import load_scenario  # noqa: E402


def timed(scenario, planner_name: str, seed: int, path: Path | None) -> tuple[float, float, dict]:
    """(total wall s, of which finish() s, record) for one episode, recorded if `path` is given."""
    planner = make_planner(planner_name)
    t0 = time.perf_counter()
    recorder = Recorder(scenario, planner.name, seed) if path else None
    episode = run_episode(scenario, planner, seed=seed, observer=recorder)
    t1 = time.perf_counter()
    if recorder is not None:
        recorder.finish(episode, path)
    t2 = time.perf_counter()
    return t2 - t0, t2 - t1, episode.record


def main(argv=None) -> int:
    names = planner_names()
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default="paper-dynamic")
    p.add_argument("--planner", default="fcdapf" if "fcdapf" in names else "straight")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--repeats", type=int, default=9)
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    args = p.parse_args(argv)

    scenario = load_scenario(args.scenario)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "episode.rrd"
        _, warm_finish, _ = timed(scenario, args.planner, args.seed, path)
        plain, recorded, finish = [], [], []
        for _ in range(args.repeats):
            w, _, rec_plain = timed(scenario, args.planner, args.seed, None)
            plain.append(w)
            w, f, rec_recorded = timed(scenario, args.planner, args.seed, path)
            recorded.append(w)
            finish.append(f)
        size = path.stat().st_size

    ratio = min(recorded) / min(plain)
    ratio_median = statistics.median(recorded) / statistics.median(plain)
    result = {
        "scenario": args.scenario, "planner": args.planner, "seed": args.seed, "repeats": args.repeats,
        "status": rec_plain["status"], "sim_time": rec_plain["sim_time"],
        "unrecorded_min_s": min(plain), "recorded_min_s": min(recorded),
        "unrecorded_median_s": statistics.median(plain), "recorded_median_s": statistics.median(recorded),
        "finish_median_s": statistics.median(finish), "ratio": ratio, "ratio_median": ratio_median,
        "first_finish_s": warm_finish, "rrd_bytes": size,
    }
    if args.json:
        json.dump(result, sys.stdout)
        print()
    else:
        print(f"{args.scenario} / {args.planner} / seed {args.seed}: {rec_plain['status']} after "
              f"{rec_plain['sim_time']:.2f} s sim, {args.repeats} pairs")
        print(f"  unrecorded   {min(plain) * 1e3:8.1f} ms fastest, {statistics.median(plain) * 1e3:8.1f} ms median")
        print(f"  recorded     {min(recorded) * 1e3:8.1f} ms fastest, "
              f"{statistics.median(recorded) * 1e3:8.1f} ms median"
              f"  (finish() {result['finish_median_s'] * 1e3:.1f} ms median, file {size / 1e3:.0f} kB)")
        print(f"  first finish() in the process (imports rerun): {warm_finish * 1e3:.0f} ms")
        print(f"  ratio        {ratio:8.3f}  fastest/fastest ({ratio_median:.3f} median/median; target <= 1.3)")
    return 0 if ratio <= 1.3 else 1


if __name__ == "__main__":
    sys.exit(main())

"""Wall time of the report step (`python -m quadplan.report DIR`) of one source tree against another.

The same results directory (copied once per run, so each starts from the same files), alternating
between the trees `--repeats` times; prints every time and the ratio of the fastest runs (the least
disturbed by other load on the machine) and of the medians.

    python benchmarks/report_speed.py RESULTS --before /work/base [--after .] [--repeats 3]
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def timed(tree: Path, results: Path) -> float:
    with tempfile.TemporaryDirectory() as tmp:
        copy = Path(tmp) / "res"
        shutil.copytree(results, copy, ignore=shutil.ignore_patterns("plots"))
        env = dict(os.environ, PYTHONPATH=str(tree), MUJOCO_GL="disable")
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "quadplan.report", str(copy)], cwd=tree, env=env, check=True,
                       stdout=subprocess.DEVNULL)
        return time.perf_counter() - t0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("results", type=Path)
    p.add_argument("--before", type=Path, required=True)
    p.add_argument("--after", type=Path, default=Path(__file__).resolve().parent.parent)
    p.add_argument("--repeats", type=int, default=3)
    a = p.parse_args(argv)
    times: dict[str, list[float]] = {"before": [], "after": []}
    for _ in range(a.repeats):
        for name, tree in (("before", a.before), ("after", a.after)):
            times[name].append(timed(tree.resolve(), a.results))
            print(f"{name}: {times[name][-1]:.2f} s", flush=True)
    b, f = times["before"], times["after"]
    print(f"fastest: before {min(b):.2f} s, after {min(f):.2f} s, after/before {min(f) / min(b):.2f}")
    print(f"median:  before {statistics.median(b):.2f} s, after {statistics.median(f):.2f} s, "
          f"after/before {statistics.median(f) / statistics.median(b):.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

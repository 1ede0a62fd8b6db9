"""The `quadplan` command line (SPEC §3).

Exit status: 0 when the command did its job (whatever the episode's outcome), 2 for bad input with
one line `error: <where>: <what>` on stderr and nothing written, 1 for an internal failure.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import sys

from quadplan.outputs.viewer import VIEWER_BIND, viewer_command  # noqa: F401 - also as quadplan.cli.*

os.environ.setdefault("MUJOCO_GL", "disable")


class UsageError(Exception):
    """Bad input: reported as one line, exit status 2."""


def _ascii_int(text: str) -> int:
    """An integer option: ASCII digits only (int() would also read '١٢' as 12), at most 30 of them."""
    if not re.fullmatch(r"[+-]?[0-9]{1,30}", text.strip()):
        raise argparse.ArgumentTypeError(f"invalid integer: {text[:40]!r}")
    return int(text)


def _finite_float(text: str) -> float:
    """A number option: a plain decimal literal (no inf, nan, or digits of other scripts)."""
    if not re.fullmatch(r"[+-]?([0-9]+(\.[0-9]*)?|\.[0-9]+)([eE][+-]?[0-9]{1,3})?", text.strip()):
        raise argparse.ArgumentTypeError(f"invalid number: {text[:40]!r}")
    value = float(text)
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"not a finite number: {text[:40]!r}")
    return value


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line instead of argparse's usage dump
        raise UsageError(f"{self.prog}: {message}")


def _planner_params(pairs: list[str]) -> dict:
    """`--set KEY=VALUE` pairs as text; the planner's declaration types and checks them."""
    params = {}
    for p in pairs or []:
        key, sep, value = p.partition("=")
        key = key.strip().replace("-", "_")
        if not sep or not re.fullmatch(r"[A-Za-z_]\w*", key) or not value.strip():
            raise UsageError(f"--set: expected KEY=VALUE, got {p!r}")
        if key in params:
            raise UsageError(f"--set: {key} given twice")
        params[key] = value.strip()
    return params


def _make_planner(spec: str, params: dict):
    from quadplan.planners import SpecError, make_planner

    try:
        return make_planner(spec, **params)
    except KeyError as e:
        raise UsageError(f"--planner: {e.args[0]}") from None
    except SpecError as e:
        raise UsageError(f"--planner: {e}") from None
    except Exception as e:  # the planner's own checks of a combination
        raise UsageError(f"--planner: {spec}: {' '.join(str(e).split())}") from None


def _condition(spec):
    from quadplan.flight.conditions import parse_condition
    from quadplan.planners import SpecError

    try:
        return parse_condition(spec)
    except SpecError as e:
        raise UsageError(f"--condition: {e}") from None


def cmd_conditions(args) -> int:
    from quadplan.flight.conditions import describe

    print("\n".join(describe()))
    return 0


def _load_plugins(refs) -> None:
    from quadplan.sweeps.plugins import PluginError, check_plugins

    try:
        check_plugins(refs or ())
    except PluginError as e:
        raise UsageError(str(e)) from None


def _load(ref: str):
    from quadplan.worlds.scenario import ScenarioError, load_scenario

    try:
        return load_scenario(ref)
    except ScenarioError as e:
        raise UsageError(str(e)) from None


PHYSICS_DT = 0.002  # s: the planner ticks on whole physics steps (sim.py)


def _check_planner_rate(rate: float) -> None:
    """A rate the loop can honour: 1 tick per k physics steps of 2 ms (500 Hz, 250, ..., 20, ..., 0.5)."""
    if not (math.isfinite(rate) and 0.5 <= rate <= 1.0 / PHYSICS_DT):
        raise UsageError(f"--planner-rate: {rate:g}: must be in [0.5, {1.0 / PHYSICS_DT:g}] Hz")
    k = max(1, round(1.0 / (rate * PHYSICS_DT)))
    if abs(1.0 / (k * PHYSICS_DT) - rate) > 1e-9 * rate:
        near = sorted({1.0 / (j * PHYSICS_DT) for j in (k - 1, k, k + 1) if j >= 1})
        raise UsageError(f"--planner-rate: {rate:g}: the planner ticks every whole number of 2 ms physics steps, "
                         f"so it would fly at {1.0 / (k * PHYSICS_DT):g} Hz; give one of "
                         f"{', '.join(f'{r:g}' for r in near)}")


def _check_rerun_target(path: str) -> None:
    """--rerun FILE.rrd: a regular file or none yet, in a directory that accepts a new file (proved by a
    probe before the episode flies, so a bad target never costs the episode)."""
    from quadplan.common import safeio

    if not path.endswith(".rrd"):
        raise UsageError(f"--rerun: {path}: expected a .rrd file name")
    if os.path.lexists(path) and not safeio.is_regular(path) and not os.path.islink(path):
        raise UsageError(f"--rerun: {path}: exists and is not a regular file")
    try:
        safeio.check_writable_dir(os.path.dirname(os.path.abspath(path)), "--rerun")
    except safeio.UnsafeFile as e:
        raise UsageError(str(e)) from None


def cmd_run(args) -> int:
    from quadplan.flight.conditions import KEYS
    from quadplan.flight.sim import EpisodeConfig, run_episode
    from quadplan.worlds.scenario import MAX_SEED, is_path

    _load_plugins(args.plugin)
    scenario = _load(args.scenario)
    if not 0 <= args.seed < MAX_SEED:
        raise UsageError(f"--seed: {args.seed}: seeds are integers with 0 <= seed < {MAX_SEED}")
    params = _planner_params(args.set)
    planner = _make_planner(args.planner, params)
    if args.rerun:
        _check_rerun_target(args.rerun)
    _check_planner_rate(args.planner_rate)
    gust_key = next(k for k in KEYS if k.name == "wind.gust")
    gust = EpisodeConfig.gust_std if args.gust is None else args.gust
    if not (math.isfinite(gust) and gust_key.minimum <= gust <= gust_key.maximum):
        raise UsageError(f"--gust: {gust:g}: must be in [{gust_key.minimum:g}, {gust_key.maximum:g}] N")
    condition = _condition(args.condition)
    if args.gust is not None and "wind.gust" in condition.changes and gust != condition["wind.gust"]:
        # The condition's gust would win silently: say so rather than fly another episode than asked for.
        raise UsageError(f"--gust {gust:g}: the condition {condition.label!r} sets wind.gust="
                         f"{condition['wind.gust']:g}; give one of them (e.g. --condition "
                         f"{condition.label},wind.gust={gust:g})")
    config = EpisodeConfig(planner_rate=args.planner_rate, gust_std=gust)
    recorder = None
    if args.rerun:
        from quadplan.outputs.record import Recorder

        recorder = Recorder(scenario, planner.label, args.seed)
    extra = {} if condition.is_oracle else {"condition": condition}
    episode = run_episode(scenario, planner, seed=args.seed, config=config, observer=recorder, **extra)
    if recorder is not None:
        from quadplan.common import safeio

        try:
            with safeio.replacing(args.rerun) as tmp:   # a link at the target is replaced, never followed
                recorder.finish(episode, tmp)
        except (OSError, safeio.UnsafeFile) as e:
            raise UsageError(f"--rerun: {args.rerun}: cannot write the recording: "
                             f"{safeio.os_error_text(e) if isinstance(e, OSError) else e}") from None
    rec = dict(episode.record)
    if is_path(args.scenario):   # which file flew (its content: scenario_sha256)
        rec["scenario_file"] = os.path.abspath(args.scenario)
    if args.json:
        json.dump(rec, sys.stdout, allow_nan=False, default=_json_default)
        sys.stdout.write("\n")
    else:
        print(format_summary(rec))
        if args.rerun:
            print(f"recording: {args.rerun}  (open it with: quadplan view {args.rerun})")
    return 0


def _json_default(o):
    if hasattr(o, "tolist"):
        return o.tolist()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def format_summary(rec: dict) -> str:
    """A few readable lines about one episode."""

    def num(v, unit="", fmt=".2f"):
        return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:{fmt}}{unit}"

    cond = rec.get("condition") or "oracle"
    cond = "" if cond == "oracle" else f"  condition={cond}"
    lines = [f"{rec['scenario']}  planner={rec['planner']}  seed={rec['seed']}{cond}  ->  {rec['status'].upper()}"]
    if rec["status"] == "success":
        lines.append(f"  time to goal   {num(rec['time_to_goal'], ' s')}")
    else:
        why = rec.get("error") or rec.get("message")
        if why:
            lines.append(f"  reason         {why}")
    if rec["first_collision"]:
        fc = rec["first_collision"]
        lines.append(f"  first contact  {fc['obstacle']} at ({fc['position'][0]:.2f}, {fc['position'][1]:.2f})"
                     f", t = {fc['time']:.2f} s")
    lines.append(f"  path           {num(rec['path_length'], ' m')} flown, optimal {num(rec['optimal_length'], ' m')}")
    if rec.get("path_length_3d") is not None:
        lines.append(f"  flight         {num(rec['path_length_3d'], ' m')} in 3-D, altitude "
                     f"{num(rec['altitude_min'])}-{num(rec['altitude_max'], ' m')}, max speed "
                     f"{num(rec['max_speed'], ' m/s')}, "
                     f"jerk integral {num(rec['jerk_integral'], ' m2/s5', '.1f')}")
    lines.append(f"  clearance      min {num(rec['min_clearance'], ' m')} "
                 f"(static {num(rec['min_clearance_static'], ' m')}, moving {num(rec['min_clearance_dynamic'], ' m')})")
    lines.append(f"  sim            {num(rec['sim_time'], ' s')} in {num(rec['wall_time'], ' s')} wall "
                 f"({num(rec['real_time_factor'], 'x', '.1f')} real time), planner tick "
                 f"{num(rec['planner_tick_mean_ms'], ' ms', '.3f')} mean / "
                 f"{num(rec['planner_tick_p95_ms'], ' ms', '.3f')} p95")
    return "\n".join(lines)


def cmd_scenarios(args) -> int:
    from quadplan.worlds.scenario import builtin_descriptions, family_descriptions

    if args.name:
        print("\n".join(_family_lines(args.name)))
        return 0
    for name, desc in builtin_descriptions().items():
        print(f"{name:<16} {desc}")
    for name, desc in family_descriptions().items():
        print(f"{name + ':SEED':<16} {desc}")
    return 0


def _family_lines(name: str) -> list[str]:
    """`quadplan scenarios FAMILY`: its parameters in the table `quadplan planners NAME` prints."""
    from types import SimpleNamespace

    from quadplan.planners.params import describe
    from quadplan.worlds.families import REGISTRY

    fam = REGISTRY.get(name)
    if fam is None:
        raise UsageError(f"scenarios: unknown family {name!r} (known: {', '.join(REGISTRY)})")
    lines = describe(SimpleNamespace(name=name, description=fam.summary, params=fam.declared))
    if not fam.declared:   # a 2-D family: fixed ranges, listed in its one line
        return lines + [f"fixed: {fam.describe()}", "", f"use as a scenario reference: {name}:SEED"]
    example = f"{name}[{fam.declared[0].name}=...]:SEED"
    return lines[:-1] + [f"use as a scenario reference, e.g. '{example}' (or {name}:SEED for the defaults)"]


def cmd_planners(args) -> int:
    from quadplan.planners import ENTRY_POINT_ERRORS, REGISTRY, planner_class, planner_names
    from quadplan.planners.params import describe

    _load_plugins(args.plugin)
    if args.name:
        try:
            cls = planner_class(args.name)
        except KeyError as e:
            raise UsageError(f"planners: {e.args[0]}") from None
        print("\n".join(describe(cls)))
        return 0
    for name in planner_names():
        print(f"{name:<12} {REGISTRY[name].description}")
    for name, why in ENTRY_POINT_ERRORS.items():
        print(f"warning: installed planner {name!r} does not load: {why}", file=sys.stderr)
    return 0


def cmd_view(args) -> int:
    path = args.file
    if not path.endswith(".rrd"):
        raise UsageError(f"view: {path}: expected a .rrd file")
    if not os.path.isfile(path):
        raise UsageError(f"view: {path}: no such file")
    import subprocess

    from quadplan.outputs.viewer import rerun_executable

    try:
        exe = rerun_executable()
    except FileNotFoundError as e:
        print(f"error: view: {e}", file=sys.stderr)
        return 1
    # The viewer's own server listens on every interface unless told otherwise: keep it on this machine.
    web = f"rerun --bind {VIEWER_BIND} --web-viewer {path}"
    print(f"opening {path} in the rerun viewer (without a display: {web})", flush=True)
    if subprocess.call(viewer_command(exe, path)) != 0:
        print(f"error: view: the rerun viewer failed; try: {web}", file=sys.stderr)
        return 1
    return 0


def cmd_report(args) -> int:
    from quadplan.outputs import report

    argv = [args.out] + (["--no-plots"] if args.no_plots else []) \
        + (["--all-trajectories"] if args.all_trajectories else []) + (["--baseline", args.baseline] if args.baseline
                                                                        else [])
    return report.main(argv)


def cmd_bench(args) -> int:
    from quadplan.sweeps.bench import BenchError, cli

    factory = None
    if args.record != "none":
        from quadplan.outputs.record import SweepRecordings

        factory = SweepRecordings(args.out, args.record)
    try:
        return cli(args, observer_factory=factory)
    except BenchError as e:
        raise UsageError(str(e)) from None


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="quadplan", description="MuJoCo benchmark suite for quadrotor path planning: the FCD and "
                "FCDAPF planners of 'Quadrotor Path Planning Based On Modified Fuzzy Cell Decomposition "
                "Algorithm' and baselines, flown by a cascaded controller through four rotor actuators.",
                epilog="Scenarios are given as a built-in name (see `quadplan scenarios`), a path to a .toml "
                "file, or FAMILY:SEED for a generated world (e.g. crossing:17).")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    r = sub.add_parser("run", help="fly one episode and print its record",
                       description="Fly one episode in MuJoCo and print a summary, or the episode record "
                       "as one JSON object with --json.")
    r.add_argument("scenario", metavar="SCENARIO", help="built-in name, path to a .toml file, or FAMILY:SEED")
    r.add_argument("--planner", required=True, metavar="SPEC", help="planner name or NAME[key=value,...] "
                   "(see `quadplan planners` and `quadplan planners NAME`)")
    r.add_argument("--seed", type=_ascii_int, default=0, help="episode seed: drives the gust disturbance (default 0)")
    r.add_argument("--rerun", metavar="FILE.rrd", help="also write a rerun recording of the episode")
    r.add_argument("--json", action="store_true", help="print exactly one JSON object (the episode record)")
    r.add_argument("--planner-rate", type=_finite_float, default=20.0, metavar="HZ", help="planner rate (default 20)")
    r.add_argument("--gust", type=_finite_float, metavar="N",
                   help="std of the gust force per horizontal axis in newtons (default 0.05; 0 = calm)")
    r.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="planner parameter, repeatable; shorthand for --planner 'NAME[KEY=VALUE,...]' "
                   "(e.g. --set cell=0.05 --set rules=mamdani)")
    r.add_argument("--condition", metavar="SPEC", help="sensing and disturbances: a preset or key=value,... "
                   "(see `quadplan conditions`; default oracle)")
    _plugin_option(r)
    r.set_defaults(func=cmd_run)

    s = sub.add_parser("scenarios", help="list built-in scenarios and generated families",
                       description="List the built-in scenarios and the generated families, one per line with "
                       "a short description. A scenario reference is resolved in this order: a path when it "
                       "ends in .toml or contains a '/' (./NAME for any other file), else FAMILY:SEED, else a "
                       "built-in name. With a family's name: its parameters (name, type, default, range, "
                       "meaning), set as FAMILY[key=value,...]:SEED.")
    s.add_argument("name", nargs="?", metavar="FAMILY", help="a family: print its parameters")
    s.set_defaults(func=cmd_scenarios)
    c = sub.add_parser("conditions", help="list condition presets and keys (sensing, noise, wind, rotor)",
                       description="Condition presets and keys, with units, defaults and ranges. A condition is "
                       "given to run and bench as --condition PRESET or --condition 'key=value,...'.")
    c.set_defaults(func=cmd_conditions)
    pl = sub.add_parser("planners", help="list planners, or one planner's parameters",
                        description="List the planners (built-in, installed plug-ins and --plugin ones), or "
                        "with NAME that planner's parameters: name, type, default, range and meaning.")
    pl.add_argument("name", nargs="?", metavar="NAME", help="a planner name: print its parameters")
    _plugin_option(pl)
    pl.set_defaults(func=cmd_planners)
    v = sub.add_parser("view", help="open a recording (quadplan run --rerun FILE.rrd) in the rerun viewer",
                       description="Open a .rrd recording in the rerun viewer (its server bound to "
                       "127.0.0.1). Without a display, serve it to a browser instead: rerun --bind 127.0.0.1 "
                       "--web-viewer FILE.rrd")
    v.add_argument("file", metavar="FILE.rrd", help="a recording written by quadplan run --rerun")
    v.set_defaults(func=cmd_view)

    from quadplan.sweeps.bench import HELP_DESCRIPTION, HELP_EPILOG

    b = sub.add_parser("bench", help="sweep planners x scenarios x seeds on worker processes into a results "
                       "directory", description=HELP_DESCRIPTION, epilog=HELP_EPILOG,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    b.add_argument("--planners", metavar="A,B,..", help="comma-separated planner specs, NAME or "
                   "NAME[key=value,...] (e.g. fcdapf,'fcdapf[rules=mamdani]',astar; default: all of "
                   "`quadplan planners`)")
    b.add_argument("--condition", action="append", metavar="SPEC", help="a condition (preset or key=value,...; "
                   "see `quadplan conditions`), repeatable: each one is a value of the sweep's condition axis "
                   "(default oracle)")
    b.add_argument("--baseline", metavar="SPEC", help="the planner the paired comparisons in summary.md are "
                   "made against (default: fcdapf when it is in the sweep, else the first planner)")
    _plugin_option(b)
    b.add_argument("--executor", choices=("local", "ray"), default="local", help="where episodes run: local "
                   "worker processes (default), or Ray (pip install 'quadplan[ray]'): a local Ray instance "
                   "with --workers CPUs that only this machine can reach (its ports on 127.0.0.1, Ray's token "
                   "authentication, no dashboard; stopped with the sweep, within seconds even if quadplan is "
                   "killed), or the cluster at --ray-address")
    b.add_argument("--ray-address", metavar="ADDR", help="join a running Ray cluster: auto or HOST:PORT "
                   "(its head started with `ray start --head`)")
    b.add_argument("--episode-timeout", type=_finite_float, metavar="S", help="wall-clock limit per episode in "
                   "seconds; past it the worker is killed and the episode recorded as an error (default 300)")
    b.add_argument("--scenarios", metavar="S1,S2,..", help="comma-separated scenario references: built-in "
                   "names, .toml paths, FAMILY (seeded by --seeds), FAMILY:SEED or FAMILY:A-B (default: "
                   "paper-static, paper-dynamic and every family; --full: every built-in and family)")
    b.add_argument("--seeds", metavar="A-B", help="seeds: a range A-B (inclusive), N, or a comma-separated "
                   "mix such as 0-4,10 (default 0-19; 0-119 with --full)")
    b.add_argument("--workers", type=_ascii_int, metavar="N", help="worker processes (default: one per core, "
                   "os.cpu_count()); each episode runs in a spawned worker process, also with 1, so that a "
                   "planner that crashes or hangs costs only its episode")
    b.add_argument("--out", default="results", metavar="DIR", help="results directory (default ./results); "
                   "one that already holds a sweep needs --resume")
    b.add_argument("--resume", action="store_true", help="continue the sweep in --out: skip every episode "
                   "already in episodes.jsonl (by scenario, planner, seed, condition) and run the rest; refused "
                   "when a scenario file or plug-in changed since the sweep began")
    b.add_argument("--quiet", action="store_true", help="no progress bar: one plain line per finished "
                   "episode on stderr (for logs)")
    b.add_argument("--record", choices=("none", "failures", "all"), default="none",
                   help="write rerun recordings into DIR/recordings/: of every episode that did not succeed "
                   "(failures) or of all of them (all); default none")
    b.add_argument("--full", action="store_true", help="the larger default suite for papers: every built-in "
                   "scenario and every family at seeds 0-119")
    b.set_defaults(func=cmd_bench)

    rp = sub.add_parser("report", help="rewrite a results directory's tables, summary and figures",
                        description="Rewrite episodes.csv/.parquet, summary.md and plots/ of a `quadplan bench` "
                        "directory from its episodes.jsonl (the same as python -m quadplan.outputs.report DIR).")
    rp.add_argument("out", metavar="DIR", help="the results directory (quadplan bench --out)")
    rp.add_argument("--baseline", metavar="SPEC", help="the planner the paired comparisons are made against "
                    "(default: the sweep's --baseline, else fcdapf when it ran, else the first planner)")
    rp.add_argument("--no-plots", action="store_true", help="tables and summary only")
    rp.add_argument("--all-trajectories", action="store_true", help="a trajectory figure for every generated "
                    "world too (default: the first 3 of each family and every fixed scenario)")
    rp.set_defaults(func=cmd_report)
    return p


def _plugin_option(parser) -> None:
    parser.add_argument("--plugin", action="append", metavar="MODULE_OR_FILE.py",
                        help="import planner plug-ins first: a module name or a path to a .py file that "
                        "registers Planner subclasses (repeatable; installed entry points need none)")


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    argv = sys.argv[1:] if argv is None else list(argv)
    try:
        args = parser.parse_args(argv)
        args.argv = argv
        if not getattr(args, "func", None):
            parser.print_help()
            return 2
        return args.func(args)
    except UsageError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0

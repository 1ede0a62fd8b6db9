"""A user's planner in the benchmark: plug-in files and installed entry points, bad plug-ins, planners
that misbehave (raise, exit, interrupt, segfault, hang), planner specs and variants, the baseline.

Plug-ins run in real spawned workers and, for entry points, in a subprocess whose path holds a real
distribution's metadata (`*.dist-info/entry_points.txt`), not a patched registry."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from quadplan.cli import main
from quadplan.planners import REGISTRY, SpecError, make_planner, parse_planner
from quadplan.planners.params import Param, format_value
from tests.helpers import one_line_error, rows, stable

MINE = '''
import math
from quadplan.planners import Planner, Setpoint, register
from quadplan.planners.params import Param


@register
class Mine(Planner):
    """Straight at the goal, at a declared speed."""

    name = "mine"
    description = "test plug-in: straight at the goal"
    params = (Param("speed", float, 1.0, "cruise speed, m/s", 0.0, 3.0, exclusive_minimum=True),)

    def plan(self, obs):
        dx, dy = obs.goal - obs.xy
        return Setpoint.heading(math.atan2(dy, dx), self.speed)
'''

# One planner per way a plug-in can misbehave inside an episode.
MISBEHAVING = '''
import ctypes, os, sys, time
from quadplan.planners import Planner, register


def _planner(name, action):
    cls = type(name, (Planner,), {"name": name, "description": name, "plan": lambda self, obs: action()})
    return register(cls)


def _interrupt():
    raise KeyboardInterrupt


_planner("bad-raise", lambda: 1 / 0)
_planner("bad-exit", lambda: sys.exit(3))
_planner("bad-interrupt", _interrupt)
_planner("bad-segfault", lambda: ctypes.string_at(0))
_planner("bad-hang", lambda: time.sleep(3600))
'''


@pytest.fixture
def plugin(tmp_path):
    path = tmp_path / "my_planner.py"
    path.write_text(MINE)
    yield str(path)
    REGISTRY.pop("mine", None)


# ------------------------------------------------------------------------------------------- plug-ins

def test_plugin_file_runs_on_one_and_two_workers_with_the_same_records(world, plugin, tmp_path):
    runs = []
    for n in (1, 2):
        out = tmp_path / f"w{n}"
        assert main(["bench", "--plugin", plugin, "--planners", "mine,mine[speed=1.5],straight", "--baseline",
                     "mine", "--scenarios", world, "--seeds", "0-1", "--workers", str(n), "--out", str(out),
                     "--quiet"]) == 0
        runs.append(sorted(rows(out), key=lambda r: (r["planner"], r["seed"])))
    assert [stable(r) for r in runs[0]] == [stable(r) for r in runs[1]]
    assert {r["planner"] for r in runs[0]} == {"mine", "mine[speed=1.5]", "straight"}
    assert all(r["status"] == "success" for r in runs[0])
    fast = next(r for r in runs[0] if r["planner"] == "mine[speed=1.5]")
    slow = next(r for r in runs[0] if r["planner"] == "mine" and r["seed"] == fast["seed"])
    assert fast["planner_params"] == {"speed": 1.5} and slow["planner_params"] == {}
    assert fast["time_to_goal"] < slow["time_to_goal"]       # the parameter reached the worker's planner
    run = json.loads((tmp_path / "w2" / "run.json").read_text())
    (entry,) = run["plugins"]
    assert entry["path"] == str(Path(plugin).resolve()) and len(entry["sha256"]) == 64
    assert run["baseline"] == "mine"
    summary = (tmp_path / "w2" / "summary.md").read_text()
    assert "## Paired comparison with mine" in summary and "mine[speed=1.5]" in summary


def test_resume_refuses_changed_plugin_code(world, plugin, tmp_path, capsys):
    out = tmp_path / "res"
    args = ["bench", "--plugin", plugin, "--planners", "mine", "--scenarios", world, "--seeds", "0",
            "--workers", "1", "--out", str(out), "--quiet"]
    assert main(args) == 0
    Path(plugin).write_text(MINE.replace("test plug-in", "changed plug-in"))
    capsys.readouterr()
    assert main([*args[:-1], "--seeds", "0-1", "--resume"]) == 2
    assert "plug-in" in one_line_error(capsys) and len(rows(out)) == 1


@pytest.mark.parametrize("source, what", [
    ("import no_such_module_here\n", "does not import: ModuleNotFoundError: No module named 'no_such_module_here'"),
    ("x = 1\n", "registers no planner"),
    ("from quadplan.planners import Planner, register\n"
     "@register\nclass A(Planner):\n    name = 'astar'\n    def plan(self, obs): pass\n",
     "planner name 'astar' is taken by a built-in planner"),
    ("from quadplan.planners import Planner, register\n"
     "@register\nclass B(Planner):\n    name = 'test-unbuildable'\n"
     "    def __init__(self):\n        raise RuntimeError('needs a model file')\n    def plan(self, obs): pass\n",
     "cannot be constructed with its defaults: RuntimeError: needs a model file"),
    ("raise ValueError('first line\\nsecond line')\n", "does not import: ValueError: first line"),
])
def test_bad_plugins_are_one_line_before_anything_runs(source, what, world, tmp_path, capsys):
    path = tmp_path / "bad_plugin.py"
    path.write_text(source)
    out = tmp_path / "res"
    try:
        for cmd in (["bench", "--plugin", str(path), "--scenarios", world, "--out", str(out)],
                    ["run", world, "--planner", "straight", "--plugin", str(path)],
                    ["planners", "--plugin", str(path)]):
            assert main(cmd) == 2
            assert what in one_line_error(capsys)
        assert not out.exists()
    finally:
        REGISTRY.pop("test-unbuildable", None)


def test_missing_plugin_file_is_one_line(tmp_path, capsys):
    assert main(["planners", "--plugin", str(tmp_path / "nope.py")]) == 2
    assert "no such file" in one_line_error(capsys)


def test_entry_point_of_an_installed_distribution_is_found_everywhere(tmp_path, world):
    """A real distribution on the path of a fresh interpreter: its metadata's entry point makes the
    planner known to `planners`, `run`, and `bench` in its spawned workers."""
    site = tmp_path / "site"
    (site / "myplug").mkdir(parents=True)
    (site / "myplug" / "__init__.py").write_text(MINE.replace("@register\n", "").replace('"mine"', '""'))
    info = site / "myplug-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: myplug\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("[quadplan.planners]\nmine = myplug:Mine\n")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(site), os.environ.get("PYTHONPATH", "")]),
               MUJOCO_GL="disable")

    def quadplan(*args):
        return subprocess.run([sys.executable, "-m", "quadplan", *args], capture_output=True, text=True, env=env,
                              timeout=300)

    listed = quadplan("planners")
    assert listed.returncode == 0 and any(line.startswith("mine ") for line in listed.stdout.splitlines())
    described = quadplan("planners", "mine")
    assert described.returncode == 0 and "cruise speed" in described.stdout
    one = quadplan("run", world, "--planner", "mine[speed=2]", "--json")
    assert one.returncode == 0, one.stderr
    rec = json.loads(one.stdout)
    assert rec["planner"] == "mine[speed=2]" and rec["status"] == "success"
    out = tmp_path / "res"
    swept = quadplan("bench", "--planners", "mine", "--scenarios", world, "--seeds", "0-1", "--workers", "2",
                     "--out", str(out), "--quiet")
    assert swept.returncode == 0, swept.stderr
    assert [r["status"] for r in rows(out)] == ["success", "success"]


# -------------------------------------------------------------------------------- misbehaving planners

@pytest.mark.parametrize("workers", [1, 2])
def test_misbehaving_planners_cost_only_their_episodes(world, tmp_path, workers):
    path = tmp_path / "misbehaving.py"
    path.write_text(MISBEHAVING)
    out = tmp_path / "res"
    names = ["bad-raise", "bad-exit", "bad-interrupt", "bad-segfault", "bad-hang", "straight"]
    try:
        assert main(["bench", "--plugin", str(path), "--planners", ",".join(names), "--scenarios", world,
                     "--seeds", "0", "--workers", str(workers), "--episode-timeout", "4", "--out", str(out),
                     "--quiet"]) == 0
    finally:
        for n in names[:-1]:
            REGISTRY.pop(n, None)
    by = {r["planner"]: r for r in rows(out)}
    assert sorted(by) == sorted(names)
    assert by["straight"]["status"] == "success"
    errors = {n: by[n]["error"] for n in names[:-1]}
    assert all(by[n]["status"] == "error" for n in names[:-1]), errors
    assert errors["bad-raise"].startswith("ZeroDivisionError")
    assert "SystemExit" in errors["bad-exit"]
    assert "KeyboardInterrupt" in errors["bad-interrupt"]
    assert errors["bad-segfault"] == "worker process died (killed by SIGSEGV) during the episode"
    assert errors["bad-hang"] == "planner exceeded the wall-clock limit of 4 s"
    assert len(pd.read_csv(out / "episodes.csv")) == len(names)


# ---------------------------------------------------------------------------------- specs and variants

def test_spec_labels_are_normalised():
    assert parse_planner("fcdapf").label == "fcdapf"
    assert parse_planner("fcdapf[rules=mamdani,k_rd=3]").label == "fcdapf[k_rd=3,rules=mamdani]"
    assert parse_planner("fcdapf[ k_rd = 3.0 , rules=paper ]").label == "fcdapf[k_rd=3]"   # default dropped
    assert parse_planner("fcdapf[cell=0.1,speed=1]").label == "fcdapf"
    assert parse_planner("astar", margin="0.25").kwargs == {"margin": 0.25}
    assert parse_planner("vo[n_headings=16]").kwargs == {"n_headings": 16}
    p = make_planner("fcdapf[rules=mamdani,k_rd=3]")
    assert (p.label, p.spec_params, p.rules, p.gains.k_rd) == ("fcdapf[k_rd=3,rules=mamdani]",
                                                               {"k_rd": 3.0, "rules": "mamdani"}, "mamdani", 3.0)
    assert [format_value(v) for v in (3.0, 0.05, 1e-06, True, 7)] == ["3", "0.05", "1e-06", "true", "7"]


@pytest.mark.parametrize("spec, message", [
    ("fcdapf[k_rd=abc]", "fcdapf[k_rd=abc]: k_rd must be a number"),
    ("fcdapf[k_rd=inf]", "k_rd must be finite"),
    ("fcdapf[k_rd=NaN]", "k_rd must be finite"),
    ("fcdapf[k_rd=true]", "k_rd must be a number"),
    ("fcdapf[k_rd=-1]", "k_rd must be in [0, 1000000], got -1"),
    ("fcdapf[speed=0]", "speed must be in (0, 5], got 0"),
    ("fcdapf[ahead=2.5]", "ahead must be an integer"),
    ("fcdapf[rules=fuzzy]", "rules must be one of paper, mamdani, got 'fuzzy'"),
    ("fcdapf[nope=1]", "nope is not a parameter of fcdapf"),
    ("fcdapf[k_rd=1,k_rd=2]", "k_rd given twice"),
    ("fcdapf[k_rd]", "expected key=value"),
    ("fcdapf[k_rd=1", "expected NAME or NAME[key=value,...]"),
])
def test_bad_specs_are_refused_with_the_reason(spec, message):
    with pytest.raises(SpecError, match=None) as e:
        parse_planner(spec)
    assert message in str(e.value)


def test_bad_variant_on_the_command_line_is_one_line_and_writes_nothing(tmp_path, capsys, world):
    out = tmp_path / "res"
    assert main(["bench", "--planners", "fcdapf,fcdapf[k_rd=abc]", "--scenarios", world, "--out", str(out)]) == 2
    assert one_line_error(capsys) == "error: --planners: fcdapf[k_rd=abc]: k_rd must be a number\n"
    assert main(["bench", "--planners", "fcd[confine=3]", "--scenarios", world, "--out", str(out)]) == 2
    assert "churn > 2 confine" in one_line_error(capsys)        # the planner's own combined check
    assert main(["bench", "--planners", "straight", "--baseline", "astar", "--scenarios", world,
                 "--out", str(out)]) == 2
    assert "--baseline: astar: not one of the sweep's planners" in one_line_error(capsys)
    assert main(["run", world, "--planner", "straight", "--set", "speed=fast"]) == 2
    assert "speed must be a number" in one_line_error(capsys)
    assert main(["run", world, "--planner", "straight[speed=1]", "--set", "speed=2"]) == 2
    assert "speed given twice" in one_line_error(capsys)
    assert not out.exists()


def test_set_is_a_shorthand_for_the_spec(world, capsys):
    assert main(["run", world, "--planner", "fcdapf", "--set", "rules=mamdani", "--set", "k_rd=3", "--json"]) == 0
    a = json.loads(capsys.readouterr().out)
    assert main(["run", world, "--planner", "fcdapf[k_rd=3,rules=mamdani]", "--json"]) == 0
    b = json.loads(capsys.readouterr().out)
    assert a["planner"] == b["planner"] == "fcdapf[k_rd=3,rules=mamdani]"
    assert a["planner_params"] == b["planner_params"] == {"k_rd": 3.0, "rules": "mamdani"}
    assert stable(a) == stable(b)


def test_planners_name_prints_the_declaration(capsys):
    assert main(["planners", "fcdapf"]) == 0
    text = capsys.readouterr().out
    for name in ("k_a", "k_rs", "k_rd", "rules", "cell"):
        assert any(line.startswith(name + " ") for line in text.splitlines()), name
    assert "paper | mamdani" in text
    assert main(["planners", "nope"]) == 2
    assert "unknown planner 'nope'" in one_line_error(capsys)


def test_every_builtin_declares_exactly_its_constructor_parameters():
    """The declaration is the constructor's keyword list, defaults included (so validation, labels and
    `planners NAME` cannot drift from what the class takes)."""
    import inspect

    from quadplan.planners import planner_names

    for name in planner_names():
        cls = REGISTRY[name]
        if not cls.__module__.startswith("quadplan.planners."):
            continue
        declared = {p.name: p.default for p in cls.params}
        taken = {}
        for klass in cls.__mro__:
            if "__init__" not in vars(klass):
                continue
            own = [p for p in inspect.signature(klass.__init__).parameters.values()
                   if p.kind is p.KEYWORD_ONLY or (p.kind is p.POSITIONAL_OR_KEYWORD and p.name != "self")]
            if not own:     # a constructor without parameters (ppo's) passes none on to its parents'
                break
            for p in own:
                taken.setdefault(p.name, p.default)
        assert declared == taken, name
        assert all(isinstance(p, Param) and p.help for p in cls.params)
        make_planner(name)   # the defaults construct


def test_variant_labels_in_csv_summary_and_trajectory_figure(world, tmp_path):
    out = tmp_path / "res"
    assert main(["bench", "--planners", "straight,straight[speed=1.4]", "--baseline", "straight[speed=1.4]",
                 "--scenarios", world, "--seeds", "0-2", "--workers", "2", "--out", str(out), "--quiet"]) == 0
    df = pd.read_csv(out / "episodes.csv")
    assert set(df.planner) == {"straight", "straight[speed=1.4]"}
    assert df[df.planner == "straight[speed=1.4]"].planner_params_speed.eq(1.4).all()
    summary = (out / "summary.md").read_text()
    assert "## Paired comparison with straight[speed=1.4]" in summary
    assert (out / "plots" / "trajectory_tiny.png").stat().st_size > 0
    # Re-rendered against the other planner.
    from quadplan.outputs import report

    assert report.main([str(out), "--baseline", "straight", "--no-plots"]) == 0
    assert "## Paired comparison with straight\n" in (out / "summary.md").read_text()
    assert report.main([str(out), "--baseline", "astar", "--no-plots"]) == 2

"""Sweep planning and validation: planners × scenarios × seeds expanded into jobs before anything runs.

`plan_sweep` validates everything (plug-ins, planner specs, scenario references and files, seeds, the
baseline) and expands the suite into `Job`s; bad input raises `BenchError` ("<where>: <what>") and
nothing is written.

Seeds. `--seeds` expands a family named without a seed (`crossing` → `crossing:0` … ) and a
`FAMILY:A-B` range; each of those generated worlds runs once, with the family seed as its episode seed
(so `seed` in a row is the world's seed). Every other scenario (a built-in, a .toml file, a single
`FAMILY:S`) runs once per `--seeds` value, the seed driving the episode's gust disturbance.
"""

from __future__ import annotations

import math
import re
import sys
from dataclasses import dataclass, field

from quadplan.common.text import one_line  # noqa: F401 - also quadplan.sweeps.suite.one_line
from quadplan.worlds.scenario import MAX_SEED, is_path

DEFAULT_SEEDS = "0-19"    # N = 20 per (planner, family): a 20/20 success says "above 84 %", 5/5 only "above 57 %"
FULL_SEEDS = "0-119"
PAPER_SCENARIOS = ("paper-static", "paper-dynamic")
DEFAULT_EPISODE_TIMEOUT = 300.0   # s of wall time: the slowest built-in on the largest default world
#                                   takes ~10 s, a world at the scenario limits a few minutes
MAX_EPISODE_TIMEOUT = 86400.0     # s: a day; more is a typo, and the wait for it would never end
MAX_SEEDS = 1_000_000             # seeds in one --seeds
MAX_WORLDS = 200_000              # distinct worlds in one sweep (each is generated and checked first)
MAX_EPISODES = 2_000_000          # episodes in one sweep (the log of 2 million is ~3 GB)


class BenchError(ValueError):
    """Bad sweep input; `str(e)` is `"<where>: <what>"`."""


@dataclass(frozen=True, order=True)
class Job:
    """One episode of a sweep; (scenario, planner, seed, condition) is its key everywhere."""

    scenario: str   # a scenario reference: built-in name, FAMILY:SEED or .toml path
    planner: str    # a planner label (normalised spec)
    seed: int
    condition: str = "oracle"   # a condition label (normalised spec, quadplan.flight.conditions)
    # The validated world itself, loaded once by the driver: workers fly this copy (the one saved in the
    # results directory), never the path again, so a file edited mid-sweep changes nothing.
    world: object = field(default=None, compare=False, repr=False)

    @property
    def key(self) -> tuple[str, str, int, str]:
        return (self.scenario, self.planner, self.seed, self.condition)


@dataclass
class Sweep:
    """A validated sweep: what the user asked for and the jobs it expands to."""

    planners: list[str]
    scenarios: list[str]                  # the references as given
    seeds: list[int]
    jobs: list[Job]
    families: dict[str, str]              # expanded reference -> family (or scenario name)
    worlds: dict                          # expanded reference -> Scenario (validated in the parent)
    config: object                        # EpisodeConfig
    full: bool = False
    baseline: str | None = None           # the planner label paired comparisons are made against
    plugins: tuple[str, ...] = ()         # --plugin modules and files every worker imports
    conditions: tuple[str, ...] = ("oracle",)   # condition labels, a sweep axis
    episode_timeout: float = 300.0        # s of wall time per episode before the worker is killed


def parse_seeds(text: str) -> list[int]:
    """`A-B` (inclusive), `N`, or a comma-separated mix (`0-4,10`) -> sorted unique seeds."""
    seeds: set[int] = set()
    for part in str(text).split(","):
        part = part.strip()
        m = re.fullmatch(r"([0-9]{1,30})(?:-([0-9]{1,30}))?", part)   # ASCII digits: int() also reads '١٢'
        if not m:
            raise BenchError(f"--seeds: {str(text)[:60]!r}: expected A-B, N or a comma-separated list of them "
                             "(non-negative integers)")
        a = int(m[1])
        b = int(m[2]) if m[2] is not None else a
        if a > b:
            raise BenchError(f"--seeds: {part!r}: empty range (need A <= B)")
        if b >= MAX_SEED:
            raise BenchError(f"--seeds: {part!r}: seeds go up to {MAX_SEED - 1}")
        if b - a >= MAX_SEEDS:
            raise BenchError(f"--seeds: {part!r}: more than {MAX_SEEDS} seeds")
        seeds.update(range(a, b + 1))
    return sorted(seeds)


def family_names() -> list[str]:
    """The generated families, or none while quadplan.worlds.families is missing (the suite then skips them)."""
    try:
        from quadplan.worlds.families import REGISTRY
    except ImportError:
        return []
    return list(REGISTRY)        # every family, 2-D and 3-D


def default_scenarios(full: bool = False) -> list[str]:
    """The default suite's scenarios: both paper experiments and every family (seeded by --seeds);
    `full` adds every other built-in."""
    from quadplan.worlds.scenario import builtin_names

    builtins = list(PAPER_SCENARIOS)
    if full:
        builtins += [n for n in builtin_names() if n not in PAPER_SCENARIOS]
    return builtins + family_names()


def _split_list(text: str, option: str) -> list[str]:
    """Comma-separated items; commas inside brackets belong to their item (`forest[spacing=3,radius=0.2]:1`)."""
    from quadplan.planners.params import SpecError, split_list

    try:
        items = split_list(text)
    except SpecError:
        raise BenchError(f"{option}: {text!r}: expected a comma-separated list without empty items") from None
    return list(dict.fromkeys(items))  # de-duplicated, order kept


def plan_sweep(planners: str | list[str] | None = None, scenarios: str | list[str] | None = None,
               seeds: str | list[int] | None = None, full: bool = False, config=None,
               baseline: str | None = None, plugins=(), episode_timeout: float = DEFAULT_EPISODE_TIMEOUT,
               conditions: str | list[str] | None = None) -> Sweep:
    """Validate the options and expand them into jobs; nothing runs and nothing is written.

    None means the default: every registered planner, `default_scenarios(full)`, seeds 0-19 (0-119 with
    `full`). Planners are specs (`NAME` or `NAME[key=value,...]`), each validated against its declared
    parameters and constructed once; jobs carry their normalised labels. `plugins` (modules or .py
    files) are imported and checked first. `baseline` (a spec; default `fcdapf` when it is in the
    sweep, else the first planner) is what the summary's paired comparisons are made against.
    `conditions` (specs, each a sweep axis value; default `oracle`) become their labels. Every
    scenario is loaded (files read, families generated) so that a bad one fails here.
    """
    from quadplan.flight.sim import EpisodeConfig
    from quadplan.sweeps.plugins import PluginError, check_plugins
    from quadplan.worlds.scenario import ScenarioError, expand_scenario_refs, load_scenario

    try:
        check_plugins(plugins)
    except PluginError as e:
        raise BenchError(str(e)) from None
    planner_list = planner_labels(planners)
    condition_list = condition_labels(conditions)
    baseline = choose_baseline(planner_list, baseline)
    if not (isinstance(episode_timeout, int | float) and math.isfinite(episode_timeout)
            and 0 < episode_timeout <= MAX_EPISODE_TIMEOUT):
        raise BenchError(f"--episode-timeout: {episode_timeout!r}: must be a number of seconds in "
                         f"(0, {MAX_EPISODE_TIMEOUT:g}]")

    if seeds is None:
        seed_list = parse_seeds(FULL_SEEDS if full else DEFAULT_SEEDS)
    elif isinstance(seeds, str):
        seed_list = parse_seeds(seeds)
    else:
        seed_list = sorted(set(seeds))
        if any(isinstance(s, bool) or not isinstance(s, int) or s < 0 for s in seed_list):
            raise BenchError(f"--seeds: {seeds!r}: seeds are non-negative integers")
    if not seed_list:
        raise BenchError("--seeds: no seed")

    if scenarios is None:
        refs = default_scenarios(full)
    else:
        refs = _split_list(scenarios, "--scenarios") if isinstance(scenarios, str) else list(scenarios)
    from quadplan.worlds.families import REGISTRY  # every family, 2-D and 3-D, with or without [parameters]

    expanded: list[tuple[str, list[str], bool]] = []     # (reference, its worlds, generated?)
    for ref in refs:
        try:
            rs = [r for r, _ in expand_scenario_refs([ref], seed_list)]
        except ScenarioError as e:
            raise BenchError(str(e)) from None
        bare = not is_path(ref) and ":" not in ref and ref.partition("[")[0] in REGISTRY
        expanded.append((ref, rs, bare or (":" in ref and "-" in ref.partition(":")[2] and not is_path(ref))))
    # Bounded before any world is built: a typo such as --seeds 0-1000000 on a family is refused at once.
    n_worlds = len({r for _, rs, _ in expanded for r in rs})
    n_episodes = sum(len(rs) * (1 if gen else len(seed_list)) for _, rs, gen in expanded) \
        * len(planner_list) * len(condition_list)
    if n_worlds > MAX_WORLDS:
        raise BenchError(f"--scenarios: {n_worlds} worlds in one sweep (at most {MAX_WORLDS}); split it into "
                         "several sweeps")
    if n_episodes > MAX_EPISODES:
        raise BenchError(f"--scenarios: {n_episodes} episodes in one sweep (at most {MAX_EPISODES}); split it "
                         "into several sweeps")

    worlds: dict = {}
    fams: dict[str, str] = {}
    pairs: list[tuple[str, int]] = []        # (expanded reference, episode seed)
    bar = _progress(n_worlds, "preparing worlds")
    for _ref, rs, generated in expanded:
        for r in rs:
            if r not in worlds:
                try:
                    worlds[r] = load_scenario(r)
                except ScenarioError as e:
                    raise BenchError(str(e)) from None
                except Exception as e:  # a generator bug is still the input's problem to report
                    raise BenchError(f"{r}: cannot build the scenario: {one_line(e)}") from None
                fams[r] = r.partition(":")[0] if ":" in r and not is_path(r) else worlds[r].name
                if bar is not None:
                    bar.update(1)
            if generated:
                pairs.append((r, int(r.rpartition(":")[2])))
            else:
                pairs.extend((r, s) for s in seed_list)
    if bar is not None:
        bar.close()

    jobs = list(dict.fromkeys(Job(r, p, s, c, worlds[r])
                              for c in condition_list for r, s in pairs for p in planner_list))
    return Sweep(planners=list(planner_list), scenarios=refs, seeds=seed_list, jobs=jobs, families=fams,
                 worlds=worlds, config=config or EpisodeConfig(), full=full, baseline=baseline,
                 plugins=tuple(plugins), episode_timeout=float(episode_timeout), conditions=tuple(condition_list))


def condition_labels(conditions: str | list[str] | None, option: str = "--condition") -> list[str]:
    """Condition specs -> their labels (de-duplicated, order kept); None: oracle alone."""
    from quadplan.flight.conditions import parse_condition
    from quadplan.planners.params import SpecError

    specs = ["oracle"] if conditions is None else [conditions] if isinstance(conditions, str) else list(conditions)
    labels = []
    for spec in specs:
        try:
            labels.append(parse_condition(spec).label)
        except SpecError as e:
            raise BenchError(f"{option}: {e}") from None
    if not labels:
        raise BenchError(f"{option}: no condition")
    return list(dict.fromkeys(labels))


def planner_labels(planners: str | list[str] | None, option: str = "--planners") -> list[str]:
    """Planner specs -> their normalised labels (de-duplicated, order kept), each constructed once so
    that a bad spec or combination fails here. None: every registered planner with its defaults."""
    from quadplan.planners import SpecError, make_planner, planner_names

    if planners is None:
        specs = planner_names()
    else:
        specs = split_planner_specs(planners, option) if isinstance(planners, str) else list(planners)
    labels = []
    for spec in specs:
        try:
            labels.append(make_planner(spec).label)
        except KeyError as e:
            raise BenchError(f"{option}: {e.args[0]}") from None
        except SpecError as e:
            raise BenchError(f"{option}: {e}") from None
        except Exception as e:  # the planner's own checks of a combination, or a plug-in's constructor
            raise BenchError(f"{option}: {spec}: {one_line(e)}") from None
    if not labels:
        raise BenchError(f"{option}: no planner to run")
    return list(dict.fromkeys(labels))


def split_planner_specs(text: str, option: str = "--planners") -> list[str]:
    """`a,b[k=1,m=2],c` -> ["a", "b[k=1,m=2]", "c"]: commas inside brackets belong to the spec."""
    from quadplan.planners.params import SpecError, split_list

    try:
        return split_list(text)
    except SpecError as e:
        raise BenchError(f"{option}: {text!r}: {e}; expected planner specs (NAME or NAME[key=value,...]) "
                         "separated by commas") from None


def choose_baseline(labels: list[str], baseline: str | None) -> str:
    """The paired comparisons' reference: the given spec (normalised; it must be in the sweep), else
    fcdapf when it is in the sweep, else the first planner."""
    if baseline is None:
        return "fcdapf" if "fcdapf" in labels else labels[0]
    (label,) = planner_labels([baseline], "--baseline")
    if label not in labels:
        raise BenchError(f"--baseline: {baseline}: not one of the sweep's planners ({', '.join(labels)})")
    return label


def _progress(total: int, what: str):
    """A progress bar on stderr for a long preparation (thousands of worlds), else None."""
    if total < 2000:
        return None
    from tqdm import tqdm

    return tqdm(total=total, unit="world", file=sys.stderr, desc=what, mininterval=1.0)

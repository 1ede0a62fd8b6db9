"""Planner registry: the built-in planners, installed plug-ins (entry points), and planner specs.

Built-in modules register their classes with `@register` when they are imported. Installed
distributions add planners through the entry-point group `quadplan.planners` (`NAME = "module:Class"`);
they are loaded with the built-ins, in every process. Plug-ins that are not installed are imported
with `quadplan.sweeps.plugins.load_plugins` (`--plugin`), which also uses `register`.
"""

from __future__ import annotations

from quadplan.planners.base import Observation, ObstacleState, Planner, PlannerStuck, Setpoint
from quadplan.planners.params import Param, PlannerSpec, SpecError, resolve, split_spec

REGISTRY: dict[str, type[Planner]] = {}
ENTRY_POINT_GROUP = "quadplan.planners"
BUILTINS: frozenset[str] = frozenset()
ENTRY_POINT_ERRORS: dict[str, str] = {}
"""Installed entry points that failed to load: name -> one-line reason (reported when asked for)."""

_loaded = False


def register(cls: type[Planner]) -> type[Planner]:
    """Class decorator: make a planner available under `cls.name`."""
    if not isinstance(cls, type) or not issubclass(cls, Planner):
        raise TypeError(f"{cls!r} is not a quadplan.planners.Planner subclass")
    if not cls.name:
        raise ValueError(f"planner class {cls.__name__} has no name")
    if cls.name in REGISTRY and REGISTRY[cls.name] is not cls:
        owner = REGISTRY[cls.name].__module__
        owner = "a built-in planner" if owner.startswith("quadplan.planners.") else f"{owner}"
        raise ValueError(f"planner name {cls.name!r} is taken by {owner}")
    REGISTRY[cls.name] = cls
    return cls


def parse_planner(spec: str, **params) -> PlannerSpec:
    """Validate a planner spec (`NAME` or `NAME[key=value,...]`, plus `params` on top) against the
    planner's declared parameters; `SpecError` says what is wrong, `KeyError` for an unknown name."""
    name, given = split_spec(spec)
    cls = planner_class(name)
    clash = set(given) & set(params)
    if clash:
        raise SpecError(f"{spec}: {', '.join(sorted(clash))} given twice")
    try:
        return resolve(name, cls.params, {**given, **params})
    except SpecError as e:
        raise SpecError(f"{spec}: {e}") from None


def make_planner(spec: str, **params) -> Planner:
    """A fresh planner from a spec (a registered name or `NAME[key=value,...]`) and keyword parameters.

    KeyError lists the known names; SpecError (a ValueError) reports a bad parameter; the planner's
    own checks of combinations raise ValueError."""
    parsed = parse_planner(spec, **params)
    planner = REGISTRY[parsed.name](**parsed.kwargs)
    planner.label, planner.spec_params = parsed.label, parsed.kwargs
    return planner


def planner_class(name: str) -> type[Planner]:
    _load_all()
    if name in REGISTRY:
        return REGISTRY[name]
    if name in ENTRY_POINT_ERRORS:
        raise KeyError(f"planner {name!r} is installed but does not load: {ENTRY_POINT_ERRORS[name]}")
    raise KeyError(f"unknown planner {name!r} (known: {', '.join(planner_names())})")


def planner_names() -> list[str]:
    _load_all()
    return list(REGISTRY)


def _load_all() -> None:
    # Imported lazily so that a module can import the registry without a cycle.
    global _loaded, BUILTINS
    if _loaded:
        return
    _loaded = True
    from quadplan.planners import (  # noqa: F401
        apf,
        apf3d,
        astar,
        astar3d,
        dstar_lite,
        dstar_lite3d,
        fcd,
        minsnap,
        mppi,
        ppo,
        straight,
        thetastar,
        thetastar3d,
        vo,
        vo3d,
    )

    BUILTINS = frozenset(n for n, c in REGISTRY.items() if c.__module__.startswith("quadplan.planners."))
    _load_entry_points()


def _load_entry_points() -> None:
    from importlib.metadata import entry_points

    for ep in entry_points(group=ENTRY_POINT_GROUP):
        try:
            cls = ep.load()
            if not (isinstance(cls, type) and issubclass(cls, Planner)):
                raise TypeError(f"{ep.value} is not a quadplan.planners.Planner subclass")
            if cls.name != ep.name:
                if cls.name:
                    raise ValueError(f"{ep.value} is named {cls.name!r}, the entry point {ep.name!r}")
                cls.name = ep.name
            register(cls)
        except Exception as e:  # one broken distribution must not take the others down
            ENTRY_POINT_ERRORS[ep.name] = " ".join(f"{type(e).__name__}: {e}".split())[:300]


__all__ = ["Observation", "ObstacleState", "Planner", "PlannerStuck", "Setpoint", "Param", "PlannerSpec",
           "SpecError", "REGISTRY", "register", "make_planner", "parse_planner", "planner_class", "planner_names"]

"""Planner registry: every planner module registers its classes here by name."""

from __future__ import annotations

from quadplan.planners.base import Observation, ObstacleState, Planner, PlannerStuck, Setpoint

REGISTRY: dict[str, type[Planner]] = {}


def register(cls: type[Planner]) -> type[Planner]:
    """Class decorator: make a planner available under `cls.name`."""
    if not cls.name or cls.name in REGISTRY:
        raise ValueError(f"planner name {cls.name!r} is empty or taken")
    REGISTRY[cls.name] = cls
    return cls


def make_planner(name: str, **params) -> Planner:
    """A fresh planner instance by registered name; KeyError lists the known names."""
    _load_all()
    try:
        cls = REGISTRY[name]
    except KeyError:
        raise KeyError(f"unknown planner {name!r} (known: {', '.join(planner_names())})") from None
    return cls(**params)


def planner_names() -> list[str]:
    _load_all()
    return list(REGISTRY)


def _load_all() -> None:
    # Imported lazily so that a module can import the registry without a cycle.
    from quadplan.planners import apf, astar, dstar_lite, fcd, straight, thetastar, vo  # noqa: F401


__all__ = ["Observation", "ObstacleState", "Planner", "PlannerStuck", "Setpoint", "REGISTRY", "register",
           "make_planner", "planner_names"]

"""Planners that misbehave on purpose, for tests/test_bench.py.

A module of its own (not a test file) so that spawned sweep workers can import it as a plug-in.
"""

from __future__ import annotations

import os

from quadplan.planners import REGISTRY, register
from quadplan.planners.base import Planner


class Exploding(Planner):
    name = "test-explode"
    description = "raises in plan (a planner bug)"

    def plan(self, obs):
        raise RuntimeError("boom at the first tick\nsecond line")


class Crashing(Planner):
    name = "test-crash"
    description = "kills its process in plan (a segfault, the OOM killer)"

    def plan(self, obs):
        os._exit(3)


TEST_PLANNERS = (Exploding, Crashing)


def install() -> None:
    for cls in TEST_PLANNERS:
        if cls.name not in REGISTRY:
            register(cls)


def uninstall() -> None:
    """Keep the registry clean for other tests in the same process (they may list every planner)."""
    for cls in TEST_PLANNERS:
        REGISTRY.pop(cls.name, None)


install()  # on import: what a spawned worker does with a plug-in module

"""`ppo`: the learned baseline, a PPO policy (an MLP) trained in `quadplan.env` on the generated
families and flown in numpy from the shipped file `ppo.npz` (`MLPPolicy`'s format).

How it was trained, with the exact command, seed, steps and wall time, its training curve and where it
stands against the classical planners with intervals: docs/learned-baseline.md, written by
benchmarks/train_ppo.py, which also writes this file. It sees what every planner sees (the k = 8
nearest obstacles of the observation) and commands a velocity; it has no map and no memory.
"""

from __future__ import annotations

import functools
from importlib import resources

from quadplan.planners import register
from quadplan.planners.policy import MLPPolicy, PolicyPlanner

POLICY_FILE = "ppo.npz"


@functools.lru_cache(maxsize=1)
def shipped_policy() -> MLPPolicy:
    """The shipped network, read once per process."""
    with resources.as_file(resources.files("quadplan.planners") / POLICY_FILE) as path:
        return MLPPolicy.load(path)


@register
class PPO(PolicyPlanner):
    name = "ppo"
    description = "learned baseline: a PPO policy (MLP) trained on sparse, dense and crossing, run in numpy"
    params = ()

    def __init__(self):
        policy = shipped_policy()
        super().__init__(policy, k=policy.k, action=policy.action, v_max=policy.v_max)

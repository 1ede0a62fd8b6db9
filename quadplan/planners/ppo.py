"""`ppo`: the learned baseline, a policy trained on the generated families (sparse, dense, crossing) by
benchmarks/train_ppo.py (imitation of `vo`, then PPO, the best on validation worlds kept) and shipped
beside this module as `ppo.npz`.

It flies the network in numpy (`MLPPolicy`, no deep-learning library at run time) through the
encoding every trained policy sees (`quadplan.planners.policy.encode`): the goal offset, the ego
velocity, the 8 nearest obstacles and the guide (the velocity along `vo`'s Theta* route round the
static obstacles, `policy.Guide`), in the goal frame; its action is a horizontal velocity up to 2 m/s.
How it was trained and where it stands against the classical planners: docs/learned-baseline.md."""

from __future__ import annotations

import functools
from pathlib import Path

from quadplan.planners import register
from quadplan.planners.policy import MLPPolicy, PolicyPlanner

POLICY_FILE = Path(__file__).with_name("ppo.npz")


@functools.cache
def shipped_policy() -> MLPPolicy:
    """The shipped network, read once per process (it keeps no state between calls)."""
    return MLPPolicy.load(POLICY_FILE)


@register
class Ppo(PolicyPlanner):
    name = "ppo"
    description = ("the learned baseline: an MLP on a global route's guide and the nearest obstacles, trained by "
                   "imitation of vo and PPO on the generated families")
    params = ()

    def __init__(self):
        policy = shipped_policy()
        super().__init__(policy, **policy.options)

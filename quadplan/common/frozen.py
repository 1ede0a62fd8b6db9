"""Frozen dataclasses made without their __init__, for the values made every tick from values already checked.

A frozen dataclass's generated __init__ sets each field through object.__setattr__ (and runs __post_init__):
for the obstacles and tracks that perception and sensing make each tick that was a quarter of their cost.
`make` puts the fields into a new instance's dict at once, `evolve` copies an instance with some changed; no
__post_init__ runs, so every field must be given as the class's __init__ would leave it
(tests/test_perception.py and tests/test_tracking.py hold the two equal).
"""

from __future__ import annotations


def make(cls, **fields):
    """An instance of the frozen dataclass `cls` with exactly these fields."""
    new = object.__new__(cls)
    new.__dict__.update(fields)
    return new


def evolve(obj, **changes):
    """A copy of the frozen dataclass instance `obj` with `changes` (as dataclasses.replace, without __init__)."""
    new = object.__new__(type(obj))
    d = new.__dict__
    d.update(obj.__dict__)
    d.update(changes)
    return new

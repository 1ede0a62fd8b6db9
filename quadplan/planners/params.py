"""Planner parameters and planner specs.

Every planner declares its parameters once, as `params` (a tuple of `Param`) on its class: name, type,
default, range or choices, and a one-line meaning. That declaration is what validates a planner spec,
what `quadplan planners NAME` prints, and what makes a variant's label.

A planner spec is a name or `NAME[key=value,...]`, e.g. `fcdapf[rules=mamdani,k_rd=3]`. Its label is
the spec normalised: keys sorted, values at their defaults dropped, numbers written the shortest way
(`fcdapf[k_rd=3,rules=mamdani]`); a spec with only defaults is just the name. The label is the
planner's identity in records, tables, plots and file names.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

_SPEC = re.compile(r"([A-Za-z0-9_.-]+)(?:\[(.*)\])?", re.S)
_KEY = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


class SpecError(ValueError):
    """A planner spec that cannot be run; `str(e)` names the spec and what is wrong."""


@dataclass(frozen=True)
class Param:
    """One planner parameter. `default=None` means "chosen by the planner" (said in `help`)."""

    name: str
    type: type                       # float, int, str or bool
    default: object
    help: str
    minimum: float | None = None     # numbers: inclusive bounds ...
    maximum: float | None = None
    exclusive_minimum: bool = False  # ... or an exclusive lower bound (> minimum)
    choices: tuple | None = None     # strings: the allowed values

    def range_text(self) -> str:
        if self.choices:
            return " | ".join(map(str, self.choices))
        if self.type is bool:
            return "true | false"
        if self.type not in (int, float):
            return "any"
        lo = "-inf" if self.minimum is None else format_value(self.minimum)
        hi = "inf" if self.maximum is None else format_value(self.maximum)
        return f"{'(' if self.exclusive_minimum or self.minimum is None else '['}{lo}, {hi}" \
               f"{')' if self.maximum is None else ']'}"

    def parse(self, text) -> object:
        """A value from spec text (or from Python, already typed); `SpecError` says what is wrong.
        `auto`, the word `describe` shows for a default of None, gives None (the planner chooses)."""
        if self.default is None and isinstance(text, str) and text.strip().lower() == "auto" \
                and "auto" not in (self.choices or ()):
            return None
        if self.type is bool:
            value = _parse_bool(text)
            if value is None:
                raise SpecError(f"{self.name} must be true or false")
            return value
        if self.type in (int, float):
            value = _parse_number(text, self.type)
            if value is None and str(text).strip().lower().lstrip("+-") in ("inf", "infinity", "nan"):
                raise SpecError(f"{self.name} must be finite")
            if value is None:
                raise SpecError(f"{self.name} must be {'an integer' if self.type is int else 'a number'}")
            if not math.isfinite(value):
                raise SpecError(f"{self.name} must be finite")
            lo, hi = self.minimum, self.maximum
            if lo is not None and (value <= lo if self.exclusive_minimum else value < lo) or \
                    hi is not None and value > hi:
                raise SpecError(f"{self.name} must be in {self.range_text()}, got {format_value(value)}")
            return value
        value = str(text) if not isinstance(text, bool | int | float) else None
        if value is None:
            raise SpecError(f"{self.name} must be a string")
        if self.choices and value not in self.choices:
            raise SpecError(f"{self.name} must be one of {', '.join(self.choices)}, got {value!r}")
        return value


def _parse_bool(text):
    if isinstance(text, bool):
        return text
    return {"true": True, "false": False}.get(str(text).strip().lower())


def _parse_number(text, kind):
    if isinstance(text, bool):
        return None
    if isinstance(text, int | float):
        value = text
    else:
        s = str(text).strip()
        # Only plain decimal literals: no "inf", "nan", "1_000", hex.
        if not re.fullmatch(r"[+-]?(\d+(\.\d*)?|\.\d+)([eE][+-]?\d+)?", s):
            return None
        value = float(s) if kind is float or not re.fullmatch(r"[+-]?\d+", s) else int(s)
    if kind is int:
        if isinstance(value, float):
            if not (math.isfinite(value) and value == int(value)):
                return None
            value = int(value)
        return value
    return float(value)


def format_value(v) -> str:
    """A value as it is written in a label: shortest round-trip numbers (3, 0.05, 1e-06), true/false."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        text = repr(v)
        return text[:-2] if text.endswith(".0") else text
    return str(v)


@dataclass(frozen=True)
class PlannerSpec:
    """A parsed, validated planner spec."""

    name: str
    params: tuple[tuple[str, object], ...] = ()   # non-default values, sorted by key

    @property
    def label(self) -> str:
        if not self.params:
            return self.name
        return f"{self.name}[{','.join(f'{k}={format_value(v)}' for k, v in self.params)}]"

    @property
    def kwargs(self) -> dict:
        return dict(self.params)


def split_list(text: str) -> list[str]:
    """`a,b[k=1,m=2],c` -> ["a", "b[k=1,m=2]", "c"]: commas inside brackets belong to their item.
    SpecError for unbalanced or nested brackets and empty items."""
    items, depth, cur = [], 0, ""
    for ch in str(text):
        depth += (ch == "[") - (ch == "]")
        if not 0 <= depth <= 1:
            raise SpecError("unbalanced brackets")
        if ch == "," and depth == 0:
            items.append(cur.strip())
            cur = ""
        else:
            cur += ch
    items.append(cur.strip())
    if depth:
        raise SpecError("unbalanced brackets")
    if any(not x for x in items):
        raise SpecError("an empty item")
    return items


def split_spec(text: str) -> tuple[str, dict[str, str]]:
    """`NAME[k=v,...]` -> (NAME, {k: v}) as text, without knowing the planner."""
    text = str(text).strip()
    m = _SPEC.fullmatch(text)
    if not m:
        raise SpecError(f"{text!r}: expected NAME or NAME[key=value,...]")
    name, body = m[1], m[2]
    pairs: dict[str, str] = {}
    if body is not None and body.strip():
        for item in body.split(","):
            key, sep, value = item.partition("=")
            key = key.strip().replace("-", "_")
            if not sep or not _KEY.fullmatch(key) or not value.strip():
                raise SpecError(f"{text}: expected key=value, got {item.strip()!r}")
            if key in pairs:
                raise SpecError(f"{text}: {key} given twice")
            pairs[key] = value.strip()
    return name, pairs


def resolve(name: str, declared: tuple[Param, ...], given: dict) -> PlannerSpec:
    """Validate `given` (text or typed values) against the declaration; defaults are dropped."""
    by_name = {p.name: p for p in declared}
    out = {}
    for key in sorted(given):
        p = by_name.get(key)
        if p is None:
            known = ", ".join(sorted(by_name)) or "none"
            raise SpecError(f"{key} is not a parameter of {name} (parameters: {known})")
        value = p.parse(given[key])
        if value is None:                              # `auto`: the default, so it is dropped
            continue
        if p.default is None or value != p.default:   # parse() gave it the declared type
            out[key] = value
    return PlannerSpec(name, tuple(out.items()))


def describe(cls) -> list[str]:
    """The lines `quadplan planners NAME` prints: the description, then one line per parameter."""
    lines = [f"{cls.name}: {cls.description}", ""]
    declared = getattr(cls, "params", ())
    if not declared:
        return lines + ["no parameters"]
    rows = [(p.name, p.type.__name__, "auto" if p.default is None else format_value(p.default),
             p.range_text(), p.help) for p in declared]
    head = ("name", "type", "default", "range", "meaning")
    widths = [max(len(r[i]) for r in [head, *rows]) for i in range(4)]
    for r in [head, *rows]:
        lines.append("  ".join(c.ljust(w) for c, w in zip(r[:4], widths, strict=True)) + "  " + r[4])
    example = f"{cls.name}[{declared[min(1, len(declared) - 1)].name}=...]"
    return lines + ["", f"use as a planner spec, e.g. --planners '{example}'"]

"""Fuzzy heading inference of FCD / FCDAPF: eight neighbour values in, one heading out.

Reference: "Quadrotor Path Planning Based On Modified Fuzzy Cell Decomposition Algorithm", §3.2,
Fig. 4 (design), Fig. 5 (input and output sets), Fig. 6 (rule base).

Inputs u1..u8 are the values of the eight neighbour cells in directions 0°, 45°, …, 315° (0° = +x,
counter-clockwise). Each input has three terms over [0, 300] (Fig. 5), a Ruspini partition (the three
memberships sum to 1 everywhere), breakpoints chosen here since the figure gives none:

    small  = trapmf(0, 0, 30, 120)
    medium = trapmf(30, 120, 180, 270)
    large  = trapmf(180, 270, 300, 300)

The output has eight terms, the headings 0°, 45°, …, 315°.

Two rule modes.

`paper` — Fig. 6 exactly: the first direction k (in the order 0°, 45°, …) with u_k strictly below every
LATER input wins, else 315°. The chain looks lopsided (u2's rule ignores u1, and so on), but it is
argmin with ties going to the later direction: let L be the last index holding the minimum; every rule
k < L needs u_k < u_L, which fails because u_L is the minimum, and rule L holds because every later
input is strictly larger. So a unique minimum wins whatever its position; tied minima fall through to
the last of them (0° and 315° tied → 315°; all eight equal → 315°). The rules are crisp comparisons:
the Fig. 5 memberships never enter them, so "fuzzy" here is a name, not an inference.

`mamdani` — a genuine Mamdani system (AND = min, NOT = 1 − μ, aggregation = max). Absolute memberships
over [0, 300] cannot tell 5.1 from 5.2: near the goal every neighbour is "small" and no rule could
choose. So the inputs are first normalised across the neighbourhood, x_k = 300 (u_k − min u)/(max u −
min u) (all equal → all 0), and the rules read the normalised values. One rule per heading:

    R_k: IF x_k is small AND x_{k±90°}, x_{k±135°}, x_{k+180°} are all NOT small THEN heading is h_k

"Go where the neighbourhood is low, unless another low direction lies 90° or more away." Neighbours
within 45° blend (a goal at 22.5° in the open gives about 25° instead of the paper's 45° staircase);
low directions 90°+ apart (a saddle, a ridge between two valleys) inhibit each other, because a blend
of them would point between the valleys, possibly at the obstacle that separates them. The minimum has
x = 0 (small = 1), so every term at 90° or more from it is inhibited: all fired terms lie within ±45° of
the argmin and the resultant never cancels.

Defuzzification is circular: heading = atan2 of Σ_k a_k (cos h_k, sin h_k), a_k the aggregated
activation of term h_k. (skfuzzy's centroid treats 0° and 315° as the two ends of a line: peaks there
come out as 157.5°.) If no rule fires (all low directions inhibit each other, or all inputs equal) the
fallback is the paper's rule, argmin with ties to the later direction.

Two implementations of each mode:
- the fast path, `HeadingInference` (plain Python floats; numpy costs more than it saves on eight
  numbers; in Mamdani mode only the three terms that can fire are evaluated), used by the planners,
  with `mamdani_activations` the readable evaluation of all eight rules;
- the reference, built on `skfuzzy.control` (`reference_system`, `ReferenceHeading`), 1–20 ms a
  call, and a vectorised transcription over arrays (`reference_headings`) for testing many inputs.
"""

from __future__ import annotations

import math
import warnings
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from skfuzzy import control

# skfuzzy (and networkx under skfuzzy.control) is imported only by the references below: it costs
# ~0.4 s per process, which every bench worker and CLI run would pay for a fast path that never uses it.

CLIP = 300.0
HEADINGS_DEG = tuple(45 * k for k in range(8))
HEADINGS = tuple(math.radians(d) for d in HEADINGS_DEG)
"""Output terms, rad: the directions of the inputs u1..u8."""

RULE_MODES = ("paper", "mamdani")

UNIVERSE = np.linspace(0.0, CLIP, 301)
"""Input universe, 1 step per unit; every breakpoint is on it, so interpolation is exact."""

BREAKPOINTS = {
    "small": (0.0, 0.0, 30.0, 120.0),
    "medium": (30.0, 120.0, 180.0, 270.0),
    "large": (180.0, 270.0, 300.0, 300.0),
}
"""trapmf breakpoints (a, b, c, d) of the Fig. 5 input terms over [0, 300]."""

INHIBITING_STEPS = (2, 3, 4, 5, 6)
"""Mamdani rule R_k is inhibited by the directions k + s·45° for these s: 90°, 135°, 180°, 225°, 270°."""

_SMALL_FLAT, _SMALL_ZERO = BREAKPOINTS["small"][2], BREAKPOINTS["small"][3]
_INHIBITORS = tuple(tuple((k + s) % 8 for s in INHIBITING_STEPS) for k in range(8))
_COS = tuple(math.cos(h) for h in HEADINGS)
_SIN = tuple(math.sin(h) for h in HEADINGS)


def membership_functions() -> dict[str, np.ndarray]:
    """The Fig. 5 input terms sampled on `UNIVERSE`, made with `skfuzzy.membership`."""
    import skfuzzy

    return {name: skfuzzy.membership.trapmf(UNIVERSE, abcd) for name, abcd in BREAKPOINTS.items()}


# ------------------------------------------------------------------------------------------------
# Fast path
# ------------------------------------------------------------------------------------------------

def paper_rule(u) -> int:
    """Fig. 6 as the index (0..7) of the chosen heading: argmin, ties to the later direction."""
    u = list(u)
    return 7 - u[::-1].index(min(u))


def normalise(u) -> list[float]:
    """Inputs mapped onto [0, 300] across the neighbourhood: min → 0, max → 300 (all equal → 0)."""
    lo, hi = min(u), max(u)
    span = hi - lo
    if not span > 0:
        return [0.0] * len(u)
    scale = CLIP / span
    return [(v - lo) * scale for v in u]


def small_memberships(u) -> list[float]:
    """μ_small of each normalised input, x_k = 300 (u_k − min)/(max − min) (all equal → 0 → 1)."""
    lo = min(u)
    span = max(u) - lo
    if not span > 0:
        return [1.0] * len(u)
    # trapmf(0, 0, 30, 120) at x_k, with the breakpoints scaled back to raw units instead of scaling
    # eight inputs: 1 up to `flat` above the minimum, 0 from `zero` on, linear in between.
    flat, zero = span * (_SMALL_FLAT / CLIP), span * (_SMALL_ZERO / CLIP)
    width = zero - flat
    return [1.0 if d <= flat else 0.0 if d >= zero else (zero - d) / width for d in [v - lo for v in u]]


def mamdani_activations(u) -> list[float]:
    """Aggregated activation of each heading term h_0..h_7 for inputs u (raw, not normalised):
    R_k = min(μ_small(x_k), 1 − μ_small(x_j) for the five j at 90° or more from k)."""
    small = small_memberships(u)
    not_small = [1.0 - s for s in small]
    return [min(small[k], not_small[a], not_small[b], not_small[c], not_small[d], not_small[e])
            for k, (a, b, c, d, e) in enumerate(_INHIBITORS)]


def circular_defuzz(activations) -> float | None:
    """atan2 of the activation-weighted unit vectors of the heading terms, in [0, 2π); None if no
    term fired or the resultant vanishes."""
    if max(activations) <= 0:
        return None
    cx = sum([a * c for a, c in zip(activations, _COS, strict=True)])
    cy = sum([a * s for a, s in zip(activations, _SIN, strict=True)])
    if math.hypot(cx, cy) < 1e-12:
        return None
    return math.atan2(cy, cx) % (2 * math.pi)


def _mamdani_heading(u: list[float]) -> float | None:
    """The Mamdani heading in as few operations as possible (None: no rule fired).

    Only h_{m−1}, h_m, h_{m+1} can fire, m an argmin: the minimum has μ_small = 1, so it inhibits every
    term 90° or more away from it. The other five activations are exactly 0 and are not computed.
    """
    lo = min(u)
    span = max(u) - lo
    if not span > 0:
        return None                                 # all equal: every rule is inhibited
    m = u.index(lo)
    flat, zero = span * (_SMALL_FLAT / CLIP), span * (_SMALL_ZERO / CLIP)
    width = zero - flat
    small = [1.0 if d <= flat else 0.0 if d >= zero else (zero - d) / width for d in [v - lo for v in u]]
    cx = cy = 0.0
    for k in ((m - 1) % 8, m, (m + 1) % 8):
        a, b, c, d, e = _INHIBITORS[k]
        act = min(small[k], 1.0 - small[a], 1.0 - small[b], 1.0 - small[c], 1.0 - small[d], 1.0 - small[e])
        cx += act * _COS[k]
        cy += act * _SIN[k]
    if cx == 0.0 and cy == 0.0:
        return None                                 # the three fired terms span ≤ 90°: no cancellation
    return math.atan2(cy, cx) % (2 * math.pi)


class HeadingInference:
    """The fast heading inference used by the planners: `infer(u) -> heading` (rad, [0, 2π))."""

    def __init__(self, rules: str = "paper"):
        if rules not in RULE_MODES:
            raise ValueError(f"rules must be one of {RULE_MODES}, got {rules!r}")
        self.rules = rules

    def infer(self, u) -> float:
        u = u if isinstance(u, list) else list(u)
        if self.rules == "paper":
            return HEADINGS[paper_rule(u)]
        heading = _mamdani_heading(u)
        return HEADINGS[paper_rule(u)] if heading is None else heading

    __call__ = infer

    def direction(self, u) -> int:
        """Index (0..7) of the neighbour the heading points at (nearest of the eight directions)."""
        if self.rules == "paper":
            return paper_rule(u)
        return round(self.infer(u) / (math.pi / 4)) % 8

    def decide(self, u: list[float]) -> tuple[float, int]:
        """(infer(u), direction(u)) from one inference."""
        if self.rules == "paper":
            k = paper_rule(u)
            return HEADINGS[k], k
        heading = self.infer(u)
        return heading, round(heading / (math.pi / 4)) % 8


# ------------------------------------------------------------------------------------------------
# Reference on skfuzzy, independent of the fast path
# ------------------------------------------------------------------------------------------------

def _cyclic_triangle(universe_deg: np.ndarray, peak_deg: float, half_width: float = 45.0) -> np.ndarray:
    """A triangular heading term on the circle (the 0° term also covers 315°..360°)."""
    gap = np.abs((universe_deg - peak_deg + 180.0) % 360.0 - 180.0)
    return np.clip(1.0 - gap / half_width, 0.0, 1.0)


def _paper_conditions(u) -> list[bool]:
    """The seven conditions of Fig. 6, transcribed: u_k < u_j for every later j."""
    return [all(u[k] < u[j] for j in range(k + 1, 8)) for k in range(7)]


def reference_system(rules: str = "paper") -> control.ControlSystem:
    """The rule base as a `skfuzzy.control.ControlSystem` with one output `heading` (degrees, eight
    cyclic triangular terms `h0`, `h45`, …, `h315`).

    paper: antecedents `c1`..`c7` are the crisp truths of Fig. 6's conditions (0 or 1, terms `true` /
    `false`) and the rules are its else-if chain: rule k fires when c_k is true and c_1..c_{k-1} false.
    mamdani: antecedents `u1`..`u8` take normalised inputs over [0, 300] with the Fig. 5 terms.
    """
    import skfuzzy
    from skfuzzy import control

    heading = control.Consequent(np.arange(0.0, 360.0, 1.0), "heading")
    for deg in HEADINGS_DEG:
        heading[f"h{deg}"] = _cyclic_triangle(heading.universe, deg)
    if rules == "paper":
        c = [control.Antecedent(np.array([0.0, 1.0]), f"c{k + 1}") for k in range(7)]
        for var in c:
            var["true"] = np.array([0.0, 1.0])
            var["false"] = np.array([1.0, 0.0])
        rule_list = []
        for k, deg in enumerate(HEADINGS_DEG):
            earlier_false = [c[i]["false"] for i in range(k)]
            terms = earlier_false + ([c[k]["true"]] if k < 7 else [])   # 315° is the final else
            antecedent = terms[0]
            for term in terms[1:]:
                antecedent = antecedent & term
            rule_list.append(control.Rule(antecedent, heading[f"h{deg}"], label=f"fig6-{deg}"))
        return control.ControlSystem(rule_list)
    if rules == "mamdani":
        u = [control.Antecedent(UNIVERSE, f"u{k + 1}") for k in range(8)]
        for var in u:
            for name, abcd in BREAKPOINTS.items():
                var[name] = skfuzzy.membership.trapmf(var.universe, abcd)
        rule_list = []
        for k, deg in enumerate(HEADINGS_DEG):
            antecedent = u[k]["small"]
            for s in INHIBITING_STEPS:
                antecedent = antecedent & ~u[(k + s) % 8]["small"]
            rule_list.append(control.Rule(antecedent, heading[f"h{deg}"], label=f"toward-{deg}"))
        return control.ControlSystem(rule_list)
    raise ValueError(f"rules must be one of {RULE_MODES}, got {rules!r}")


class ReferenceHeading:
    """Heading through `skfuzzy.control.ControlSystemSimulation` (slow: 1–20 ms a call, system and machine dependent).

    skfuzzy's own defuzzified `heading` is ignored (its centroid is wrong on a circle, and an unfired
    output silently disappears from `sim.output`); the activation of every heading term is read from
    the simulation instead and defuzzified on the circle here.
    """

    def __init__(self, rules: str = "paper"):
        from skfuzzy import control

        self.rules = rules
        self.system = reference_system(rules)
        # Never flush: skfuzzy clears the stored activations on every flush_after_run-th compute.
        self.sim = control.ControlSystemSimulation(self.system, flush_after_run=2**62)
        self._heading = next(c for c in self.system.consequents if c.label == "heading")

    def activations(self, u) -> np.ndarray:
        """Activation of h0..h315 after one skfuzzy compute."""
        u = [float(v) for v in u]
        if self.rules == "paper":
            inputs = {f"c{k + 1}": float(ok) for k, ok in enumerate(_paper_conditions(u))}
        else:
            lo, hi = min(u), max(u)
            x = (np.asarray(u) - lo) * (CLIP / (hi - lo)) if hi > lo else np.zeros(8)
            inputs = {f"u{k + 1}": float(v) for k, v in enumerate(x)}
        self.sim.inputs(inputs)
        with warnings.catch_warnings():
            # skfuzzy calls np.fmax(a, b, out) positionally; numpy 2.4 deprecates that.
            warnings.filterwarnings("ignore", "Passing more than 2 positional arguments",
                                    DeprecationWarning)
            self.sim.compute()
        return np.array([self._heading[f"h{deg}"].membership_value[self.sim] for deg in HEADINGS_DEG],
                        dtype=float)

    def heading(self, u) -> float:
        """Heading, rad in [0, 2π)."""
        a = self.activations(u)
        if self.rules == "paper":
            return math.radians(HEADINGS_DEG[int(np.argmax(a))])
        return _circular_resultant(a[None, :], np.asarray(u, dtype=float)[None, :])[0]


def _circular_resultant(a: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Circular defuzzification of activations (n, 8), with the Fig. 6 fallback where nothing fired."""
    angles = np.radians(HEADINGS_DEG)
    cx, cy = a @ np.cos(angles), a @ np.sin(angles)
    heading = np.mod(np.arctan2(cy, cx), 2 * np.pi)
    fallback = angles[_fig6_vectorised(u)]
    dead = (a.max(axis=1) <= 0) | (np.hypot(cx, cy) < 1e-12)
    return np.where(dead, fallback, heading)


def _fig6_vectorised(u: np.ndarray) -> np.ndarray:
    """Fig. 6 transcribed over rows of u (n, 8): the first true condition of the else-if chain."""
    conditions = [np.all(u[:, k:k + 1] < u[:, k + 1:], axis=1) for k in range(7)]
    return np.select(conditions, list(range(7)), default=7)


def reference_headings(u, rules: str = "paper") -> np.ndarray:
    """Vectorised reference over many inputs (n, 8) → headings (n,), rad: Fig. 6 transcribed, or the
    Mamdani rules evaluated with `skfuzzy.interp_membership` on the sampled Fig. 5 terms (AND = fmin,
    NOT = 1 − μ) and defuzzified on the circle."""
    u = np.asarray(u, dtype=float)
    if rules == "paper":
        return np.radians(HEADINGS_DEG)[_fig6_vectorised(u)]
    if rules != "mamdani":
        raise ValueError(f"rules must be one of {RULE_MODES}, got {rules!r}")
    lo, hi = u.min(axis=1, keepdims=True), u.max(axis=1, keepdims=True)
    span = hi - lo
    x = np.where(span > 0, (u - lo) * (CLIP / np.where(span > 0, span, 1.0)), 0.0)
    import skfuzzy

    small = skfuzzy.interp_membership(UNIVERSE, membership_functions()["small"], x)
    activations = np.empty_like(small)
    for k in range(8):
        a = small[:, k]
        for s in INHIBITING_STEPS:
            a = np.fmin(a, 1.0 - small[:, (k + s) % 8])
        activations[:, k] = a
    return _circular_resultant(activations, u)

"""The report's figures (plots/*.png), from the records and the trajectory files alone: success rates,
times to goal, degradation curves across conditions, and every planner's tracks per world.
"""

from __future__ import annotations

import contextlib
import io
import math
import os
from pathlib import Path

import numpy as np

os.environ.setdefault("MUJOCO_GL", "disable")
from quadplan.outputs.report.statistics import natural_key
from quadplan.outputs.report.tables import (
    ORACLE,
    _families,
    _ordered_planners,
    aggregate,
    cell_stats,
    changes_text,
    condition_of,
    condition_table,
    degradation_cells,
    difficulty_keys,
    format_condition_value,
    generated_families,
)

# ----------------------------------------------------------------------------------------- figures

def _colours(planners: list[str]) -> dict[str, tuple]:
    import matplotlib

    cmap = matplotlib.colormaps["tab10" if len(planners) <= 10 else "tab20"]
    return {p: cmap(i % cmap.N) for i, p in enumerate(planners)}


def _grid(n: int, ncols_max: int = 4):
    ncols = min(ncols_max, max(1, n))
    return ncols, math.ceil(n / ncols)


def plot_label(planner: str, width: int = 22) -> str:
    """A planner label for a figure: a variant `NAME[k=v,...]` broken after its name and between its
    parameters when it is long, so that tick labels and legends stay readable."""
    name, bracket, params = planner.partition("[")
    if not bracket or len(planner) <= width:
        return planner
    lines, line = [name], "["
    for i, item in enumerate(params.removesuffix("]").split(",")):
        piece = item + ("," if i < params.count(",") else "]")
        if len(line) + len(piece) > width and line != "[":
            lines.append(line)
            line = " "
        line += piece
    lines.append(line)
    return "\n".join(lines)


def _family_panels(plt, records, stats=None, **subplots):
    """The shared layout of the per-family figures: one panel per family (and one for the generated
    families pooled, when there are several), one row per planner; with several conditions, one row of
    panels per condition (a family in the same column throughout). Returns the statistics, planners,
    [(ax, (condition, family))] of the panels with data, the colours, the figure and every axis.
    `stats`: `aggregate(records)`, if already made."""
    stats = aggregate(records) if stats is None else stats
    planners = _ordered_planners(r["planner"] for r in records)
    conds = list(condition_table(records))
    fams = _families(records)
    gen_fams = [f for f in fams if f in generated_families()]
    if len(gen_fams) >= 2:
        fams = [*fams, "generated"]
    if len(conds) > 1:
        ncols, nrows = len(fams), len(conds)
    else:
        ncols, nrows = _grid(len(fams))
    lines = max((plot_label(p).count("\n") + 1 for p in planners), default=1)
    fig, axes = plt.subplots(nrows, ncols, figsize=(3.4 * ncols + 1.2 + 0.4 * (lines > 1),
                                                    (0.32 + 0.2 * (lines - 1)) * len(planners) * nrows + 1.4 * nrows),
                             squeeze=False, **subplots)
    cells = [(c, f) for c in conds for f in fams]
    panels = [(ax, cf) for ax, cf in zip(axes.flat, cells, strict=False)
              if any((cf[0], cf[1], p) in stats for p in planners)]
    used = {id(ax) for ax, _ in panels}
    for ax in axes.flat:
        ax.set_visible(id(ax) in used)
    return stats, planners, panels, _colours(planners), fig, axes, len(conds) > 1


def _panel_title(fam: str, cond: str | None = None) -> str:
    title = "generated families, pooled" if fam == "generated" else fam
    return title if cond is None else f"{title}\n{cond}"


def plot_success(records, path: Path, stats: dict | None = None) -> None:
    """Small multiples, one panel per family: success rate per planner with its 95 % interval (none
    where the cell has fewer than MIN_N units)."""
    import matplotlib.pyplot as plt

    stats, planners, panels, colours, fig, axes, multi = _family_panels(plt, records, stats, sharex=True)
    for ax, (cond, fam) in panels:
        ys, rates, errs, cols, labels = [], [], [[], []], [], []
        for i, p in enumerate(planners):
            s = stats.get((cond, fam, p))
            if s is None:
                continue
            rate = s["success"] / s["n"]
            lo, hi = s["success_ci"]
            ys.append(i)
            rates.append(100 * rate)
            ok_ci = math.isfinite(lo)
            errs[0].append(100 * max(0.0, rate - lo) if ok_ci else 0.0)  # rounding: a hair past the rate
            errs[1].append(100 * max(0.0, hi - rate) if ok_ci else 0.0)
            cols.append(colours[p])
            labels.append(f"{s['success']}/{s['n']}" + ("" if ok_ci else " (no CI)"))
        ax.barh(ys, rates, color=cols, height=0.7, xerr=errs, error_kw={"ecolor": "black", "capsize": 2, "lw": 1})
        for y, lab in zip(ys, labels, strict=True):
            ax.text(103, y, lab, va="center", fontsize=7)
        ax.set_yticks(range(len(planners)), [plot_label(p) for p in planners], fontsize=8)
        ax.set_ylim(len(planners) - 0.5, -0.5)
        ax.set_xlim(0, 125)
        ax.set_xticks([0, 25, 50, 75, 100])
        ax.grid(axis="x", alpha=0.3)
        ax.set_title(_panel_title(fam, cond if multi else None), fontsize=10)
    for col in axes.T:  # the lowest panel of each column carries the shared axis's ticks and label
        shown = [ax for ax in col if ax.get_visible()]
        if shown:
            shown[-1].tick_params(labelbottom=True)
            shown[-1].set_xlabel("success rate [%]")
    per = " and condition" if multi else ""
    fig.suptitle(f"Success rate per planner and scenario family{per}\n(bars: 95 % interval as in summary.md; k/N at "
                 "right)", fontsize=10)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)


BOX_MIN_N = 5
"""A time-to-goal cell gets a box plot from this many values on; below, its points are drawn."""


def plot_times(records, path: Path, stats: dict | None = None) -> None:
    """Time to goal over successful episodes, one panel per family: a box plot where a cell has at least
    BOX_MIN_N values, the values themselves as points otherwise."""
    import matplotlib.pyplot as plt

    stats, planners, panels, colours, fig, axes, multi = _family_panels(plt, records, stats)
    for ax, (cond, fam) in panels:
        data, pos, cols = [], [], []
        for i, p in enumerate(planners):
            s = stats.get((cond, fam, p))
            if s is None or not s["times"]:
                if s is not None:
                    ax.text(0.02, i, "no success", va="center", fontsize=7, color="grey",
                            transform=ax.get_yaxis_transform())
                continue
            d = s["times"]
            if len(d) >= BOX_MIN_N:
                data.append(d)
                pos.append(i)
                cols.append(colours[p])
            else:
                ax.plot(d, [i] * len(d), ls="none", marker="o", ms=5, mfc=colours[p], mec="black", mew=0.6,
                        zorder=3)
            ax.text(1.0, i, f" n={len(d)}", va="center", fontsize=7, transform=ax.get_yaxis_transform())
        if data:
            bp = ax.boxplot(data, positions=pos, orientation="horizontal", widths=0.6, patch_artist=True,
                            flierprops={"markersize": 3}, medianprops={"color": "black", "lw": 1.5})
            for patch, c in zip(bp["boxes"], cols, strict=True):
                patch.set_facecolor(c)
                patch.set_alpha(0.7)
        ax.set_yticks(range(len(planners)), [plot_label(p) for p in planners], fontsize=8)
        ax.set_ylim(len(planners) - 0.5, -0.5)
        ax.grid(axis="x", alpha=0.3)
        ax.set_title(_panel_title(fam, cond if multi else None), fontsize=10)
        ax.set_xlabel("time to goal [s], take-off included")
    fig.suptitle(f"Time to goal of the successful episodes\n(box: quartiles, whiskers 1.5 IQR, where n ≥ "
                 f"{BOX_MIN_N}; the points otherwise)", fontsize=10)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)


def _key_unit(key: str) -> str:
    """`m` for sensing.range, from the key's declared help (`m: ...`); '' when it declares none."""
    try:
        from quadplan.flight.conditions import KEYS

        help_text = next(p.help for p in KEYS if p.name == key)
    except Exception:
        return ""
    head, sep, _ = help_text.partition(":")
    head = head.rpartition("]")[2].strip()  # "[x, y] m/s" -> "m/s"
    return head if sep and len(head) <= 12 else ""


def _degradation_x(points: list) -> tuple[dict, dict, set]:
    """x position and tick text of each point's label, and the labels drawn apart: numbers on a linear
    axis, a non-finite value (the unlimited range) at the right end, a span beyond the largest finite
    one; anything else (true/false, wind vectors) at 0, 1, 2, ... in order."""
    values = [v for v, _ in points]
    numeric = all(isinstance(v, int | float) and not isinstance(v, bool) for v in values)
    finite = [float(v) for v in values if numeric and math.isfinite(v)]
    x_of, text_of, apart = {}, {}, set()
    if numeric and finite:
        lo, hi = min(finite), max(finite)
        span = (hi - lo) or max(abs(hi), 1.0)
        for v, label in points:
            if math.isfinite(v):
                x_of[label] = float(v)
            else:
                x_of[label] = hi + 0.4 * span if v > 0 else lo - 0.4 * span
                apart.add(label)
    else:
        for i, (_, label) in enumerate(points):
            x_of[label] = float(i)
    for v, label in points:
        text = format_condition_value(v)
        text_of[label] = f"{text}\n{label}" if len(label) <= 16 else text
    return x_of, text_of, apart


def plot_degradation(records: list[dict], group: dict, path: Path, colours: dict) -> None:
    """Success rate (band: its 95 % interval) and median time to goal (bars: 95 % interval) against a
    condition key's value, one line per planner. A non-finite default (sensing.range = ∞, `oracle`) is a
    hollow marker at the right end, joined by a dotted segment: it is not on the axis's scale."""
    import matplotlib.pyplot as plt

    data = degradation_cells(records, group)
    points = group["points"]
    x_of, text_of, apart = _degradation_x(points)
    values = [v for v, _ in points]
    categorical = not all(isinstance(v, int | float) and not isinstance(v, bool) for v in values)
    planners = [p for p in _ordered_planners(p for p, _ in data["cells"])]
    xs_all = sorted(x_of.values())
    width = (xs_all[-1] - xs_all[0]) or 1.0
    fig, (ax_s, ax_t) = plt.subplots(1, 2, figsize=(11.5, 4.6))
    for i, p in enumerate(planners):
        dodge = 0.012 * width * (i - (len(planners) - 1) / 2)
        pts = [(x_of[c], c, data["cells"][(p, c)]) for _, c in points if (p, c) in data["cells"]]
        ns = sorted({s["n"] for _, _, s in pts})
        n_text = f"N = {ns[0]}" if len(ns) == 1 else f"N = {ns[0]}–{ns[-1]}"
        colour = colours.get(p, "black")
        for ax, which in ((ax_s, "success"), (ax_t, "time")):
            rows = []
            for x, c, s in pts:
                if which == "success":
                    y = 100 * s["success"] / s["n"]
                    lo, hi = (100 * v for v in s["success_ci"])
                else:
                    y, nt = s["time"]
                    if not nt:
                        continue
                    lo, hi = s["time_ci"]
                rows.append((x + dodge, c, y, lo, hi))
            if not rows:
                continue
            main = [r for r in rows if r[1] not in apart]
            side = [r for r in rows if r[1] in apart]
            label = f"{plot_label(p, 30)} ({n_text} per point)" if which == "success" else None
            if main:
                mx, _, my, mlo, mhi = (np.array(v, dtype=object) for v in zip(*main, strict=True))
                mx, my = mx.astype(float), my.astype(float)
                mlo, mhi = mlo.astype(float), mhi.astype(float)
                # Categories (true/false, wind vectors) are joined faintly: there is nothing in between.
                ax.plot(mx, my, "--o" if categorical else "-o", color=colour, ms=5, lw=0.9 if categorical else 1.6,
                        label=label, zorder=3)
                label = None
                if which == "success":
                    ax.fill_between(mx, mlo, mhi, color=colour, alpha=0.13, lw=0, zorder=1)
                else:
                    ok = np.isfinite(mlo)
                    ax.errorbar(mx[ok], my[ok], yerr=[my[ok] - mlo[ok], mhi[ok] - my[ok]], fmt="none",
                                ecolor=colour, capsize=3, lw=1, zorder=2)
            for x, _, y, lo, hi in side:
                if main:
                    near = min(main, key=lambda r: abs(r[0] - x))
                    ax.plot([near[0], x], [near[2], y], ls=":", color=colour, lw=1.2, zorder=2)
                ax.plot([x], [y], marker="o", mfc="white", mec=colour, mew=1.8, ms=7, ls="none", label=label,
                        zorder=4)
                label = None
                if math.isfinite(lo):
                    ax.errorbar([x], [y], yerr=[[max(0.0, y - lo)], [max(0.0, hi - y)]], fmt="none", ecolor=colour,
                                capsize=3, lw=1, zorder=2)
    unit = _key_unit(group["key"])
    for ax in (ax_s, ax_t):
        ax.set_xticks([x_of[c] for _, c in points], [text_of[c] for _, c in points], fontsize=8)
        ax.set_xlabel(f"{group['key']}" + (f" [{unit}]" if unit else ""))
        ax.grid(alpha=0.3)
        if apart:
            edge = min(x_of[c] for c in apart)
            finite_x = [x for c, x in x_of.items() if c not in apart]
            if finite_x:
                ax.axvline((edge + max(finite_x)) / 2, color="grey", lw=0.8, ls=(0, (2, 3)), zorder=0)
    ax_s.set_ylim(-3, 103)
    ax_s.set_ylabel("success rate [%]")
    ax_s.set_title("success rate (band / bars: 95 % interval)", fontsize=10)
    ax_t.set_ylabel("time to goal [s], median of the successes")
    ax_t.set_title("median time to goal (bars: 95 % bootstrap interval)", fontsize=10)
    base = changes_text(group["base"]) if group["base"] else "oracle"
    fig.suptitle(f"Degradation along {group['key']} (other keys as in {base}); pooled over {data['pool']}"
                 + ("\nhollow marker, right of the dotted line: the unlimited default, off the axis's scale"
                    if apart else ""), fontsize=10)
    handles, labels = ax_s.get_legend_handles_labels()
    ncol = 1 if len(planners) > 6 or any("\n" in lab for lab in labels) and len(planners) > 3 else min(3, len(planners))
    fig.legend(handles, labels, loc="lower center", ncol=max(ncol, 1), fontsize=8, frameon=False,
               bbox_to_anchor=(0.5, 0.0))
    rows = math.ceil(len(planners) / max(ncol, 1))
    lines_per = max((lab.count("\n") + 1 for lab in labels), default=1)
    bottom = min(0.5, 0.03 + 0.045 * rows * lines_per)
    fig.tight_layout(rect=(0, bottom, 1, 1))
    save_figure(fig, path, dpi=110)
    plt.close(fig)


DIFFICULTY_BINS = 5
"""The success-against-difficulty figure splits the worlds into at most this many bins of one figure."""


def difficulty_bins(values: dict[str, float], most: int = DIFFICULTY_BINS) -> list[list[str]]:
    """Worlds (name -> a difficulty figure) in bins of ascending value: one per distinct value when there
    are at most `most`, else `most` bins of as equal a count as the ties allow (equal values share a bin)."""
    worlds = sorted(values, key=lambda w: (values[w], natural_key(w)))
    distinct = sorted(set(values.values()))
    if len(distinct) <= most:
        return [[w for w in worlds if values[w] == v] for v in distinct]
    bins: list[list[str]] = []
    for i, w in enumerate(worlds):
        start = len(bins) < most and i >= len(worlds) * len(bins) / most
        if not bins or (start and values[w] != values[bins[-1][-1]]):
            bins.append([])
        bins[-1].append(w)
    return bins


def difficulty_points(recs: list[dict], key: str) -> tuple[dict, int, int]:
    """The curve of one difficulty figure: {planner: [(x, success %, low %, high %)]} with x each bin's
    median value (`difficulty_bins` over the worlds' values), the worlds and the bins."""
    values = {}
    for r in recs:
        v = (r.get("difficulty") or {}).get(key)
        if isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v):
            values.setdefault(r["scenario"], float(v))
    bins = difficulty_bins(values)
    curves = {}
    for p in _ordered_planners(r["planner"] for r in recs):
        pts = []
        for b in bins:
            members = set(b)
            cell = [r for r in recs if r["planner"] == p and r["scenario"] in members]
            if cell:
                s = cell_stats(cell)
                x = float(np.median([values[w] for w in b]))
                pts.append((x, 100 * s["success"] / s["n"], *(100 * v for v in s["success_ci"])))
        if pts:
            curves[p] = pts
    return curves, len(values), len(bins)


def plot_difficulty(records: list[dict], path: Path, colours: dict) -> None:
    """Success rate (band: its 95 % interval, as in the tables) against each difficulty figure the records
    carry (`difficulty_keys`), one panel per figure: the worlds binned by the figure's value
    (`difficulty_bins`), each point at its bin's median value. Under the first condition of the sweep
    (`oracle` when it ran)."""
    import matplotlib.pyplot as plt

    cond = next(iter(condition_table(records)), ORACLE)
    recs = [r for r in records if condition_of(r) == cond]
    keys = difficulty_keys(recs)
    ncols, nrows = _grid(len(keys), 3)
    fig, axes = plt.subplots(nrows, ncols, figsize=(4.6 * ncols, 3.8 * nrows + 0.8), squeeze=False)
    for ax in axes.flat[len(keys):]:
        ax.set_visible(False)
    for ax, key in zip(axes.flat, keys, strict=False):
        curves, n_worlds, n_bins = difficulty_points(recs, key)
        for p, pts in curves.items():
            x, y, lo, hi = (np.array(v, dtype=float) for v in zip(*pts, strict=True))
            ax.plot(x, y, "-o", color=colours.get(p, "black"), ms=5, lw=1.5, label=plot_label(p, 30), zorder=3)
            ok = np.isfinite(lo)
            ax.fill_between(x[ok], lo[ok], hi[ok], color=colours.get(p, "black"), alpha=0.13, lw=0, zorder=1)
        ax.set_ylim(-3, 103)
        ax.set_xlabel(f"difficulty: {key} (bin median; {n_worlds} worlds in {n_bins} bins)", fontsize=8)
        ax.set_ylabel("success rate [%]")
        ax.grid(alpha=0.3)
    handles, labels = axes.flat[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=min(4, max(1, len(labels))), fontsize=8, frameon=False)
    fig.suptitle(f"Success rate against the worlds' difficulty figures (condition {cond}; band: 95 % interval)",
                 fontsize=10)
    fig.tight_layout(rect=(0, 0.08, 1, 1))
    save_figure(fig, path, dpi=110)
    plt.close(fig)


def load_world(out: Path, ref: str):
    """The scenario a sweep ran: its saved TOML first (the results are self-contained), else the reference."""
    from quadplan.sweeps.episodelog import SCENARIOS, scenario_file_name
    from quadplan.worlds.scenario import load_scenario, load_scenario_file

    saved = Path(out) / SCENARIOS / scenario_file_name(ref)
    with contextlib.suppress(Exception):
        if saved.exists():
            return load_scenario_file(saved, source=ref)
    with contextlib.suppress(Exception):
        return load_scenario(ref)
    return None


def _footprint_patch(ax, o, position=None, inflate: float = 0.0, **kw):
    """An obstacle's footprint in data coordinates; a box grown by `inflate` gets rounded corners."""
    from matplotlib.patches import Circle, FancyBboxPatch, Rectangle
    from matplotlib.transforms import Affine2D

    x, y = position if position is not None else o.position
    if o.shape in ("cylinder", "sphere"):
        return Circle((x, y), o.radius + inflate, **kw)
    w, h = o.size
    if inflate > 0:
        patch = FancyBboxPatch((x - w / 2, y - h / 2), w, h, boxstyle=f"round,pad={inflate}", **kw)
    else:
        patch = Rectangle((x - w / 2, y - h / 2), w, h, **kw)
    patch.set_transform(Affine2D().rotate_around(x, y, o.yaw) + ax.transData)
    return patch


def plot_trajectories(out: Path, ref: str, recs: list[dict], path: Path, colours: dict,
                      condition: str | None = None) -> None:
    """Every planner's tracks in one scenario (under one condition: `generate` gives each condition its
    own figure) over the static footprints grown by the quad's radius; `condition` goes into the title.
    A 3-D world's figure has a side view beside the top view (`trajectory_figure`)."""
    import matplotlib.pyplot as plt

    fig = trajectory_figure(out, ref, recs, colours, condition)
    save_figure(fig, path, dpi=100, bbox_inches="tight")
    plt.close(fig)


def trajectory_figure(out: Path, ref: str, recs: list[dict], colours: dict, condition: str | None = None):
    """The figure of `plot_trajectories`: the top view (x-y), and for a 3-D world the side view beside it
    (altitude against the distance along the start-goal line, `_side_view`)."""
    import matplotlib.pyplot as plt

    scenario = load_world(out, ref)
    side = None
    if scenario is not None and scenario.dims == 3:
        fig, (ax, side) = plt.subplots(1, 2, figsize=(16.0, 6.6), width_ratios=[1.0, 1.2])
    else:
        fig, ax = plt.subplots(figsize=(8.6, 6.6))
    flown = []
    if scenario is not None:
        sx, sy = scenario.arena
        from quadplan.flight.airframe import QUAD_RADIUS

        # Where the quad's centre cannot go: each footprint grown by the quad's radius (the world's
        # configuration space, the same for every planner; no planner is rebuilt here).
        for o in scenario.static_obstacles:
            ax.add_patch(_footprint_patch(ax, o, inflate=QUAD_RADIUS, facecolor="#dddddd", edgecolor="none",
                                          zorder=0))
        ax.text(0.01, 0.01, "light grey: footprints grown by the quad's radius (where its centre cannot go)"
                + (";\nhatched: in the air (the quad may pass under)" if side is not None else ""),
                transform=ax.transAxes, fontsize=7, color="grey")
        for o in scenario.static_obstacles:
            if side is not None and o.center_z - o.half_height > 1e-9:    # in the air: over the floor's shade
                ax.add_patch(_footprint_patch(ax, o, facecolor="#aaaaaa", edgecolor="black", lw=0.8, hatch="///",
                                              zorder=2))
                continue
            ax.add_patch(_footprint_patch(ax, o, facecolor="#555555", edgecolor="black", lw=0.8, zorder=2))
        for o in scenario.moving_obstacles:
            ax.add_patch(_footprint_patch(ax, o, facecolor="none", edgecolor="black", ls="--", lw=1.0, zorder=2))
            ax.annotate(f"{o.name} (t = 0)", (o.position[0], o.position[1] + _extent(o) + 0.1), fontsize=7,
                        ha="center", va="bottom", zorder=6)
        ax.plot(*scenario.start, marker="^", color="green", ms=10, ls="none", label="start", zorder=6)
        ax.plot(*scenario.goal, marker="*", color="gold", mec="black", ms=15, ls="none", label="goal", zorder=6)
        from matplotlib.patches import Circle

        ax.add_patch(Circle(scenario.goal, scenario.goal_tolerance, fill=False, ec="black", lw=0.6, ls=":",
                            zorder=6))
        ax.set_xlim(-0.2, sx + 0.2)
        ax.set_ylim(-0.2, sy + 0.2)
        ax.plot([0, sx, sx, 0, 0], [0, 0, sy, sy, 0], color="black", lw=0.8, zorder=1)
    longest_movers = None
    ended = set()
    by_planner: dict[str, list] = {}
    for r in recs:
        by_planner.setdefault(r["planner"], []).append(r)
    for p in _ordered_planners(by_planner):
        group = by_planner[p]
        ok = sum(r["status"] == "success" for r in group)
        first = True
        for r in group:
            traj = _load_trajectory(out, r)
            end = None
            if traj is not None and len(traj["pos"]):
                label = f"{plot_label(p, 30)} ({ok}/{len(group)} ok)" if first else None
                ax.plot(traj["pos"][:, 0], traj["pos"][:, 1], color=colours[p], lw=1.3, alpha=0.85, label=label,
                        zorder=4)
                flown.append((p, r, traj))
                first = False
                end = traj["pos"][-1, :2]
                mv = traj.get("movers")
                if mv is not None and mv.ndim == 3 and mv.shape[1] and (
                        longest_movers is None or len(mv) > len(longest_movers)):
                    longest_movers = mv
            elif r.get("final_position"):
                end = r["final_position"][:2]
            if r["status"] in _END_MARKERS and end is not None and all(v is not None for v in end):
                ax.plot(*end, marker=_END_MARKERS[r["status"]], mfc="white", mec=colours[p], mew=2.0, ms=9,
                        ls="none", zorder=5)
                ended.add(r["status"])
            fc = r.get("first_collision")
            if fc and fc.get("position"):
                ax.plot(*fc["position"][:2], marker="x", color=colours[p], mew=2.5, ms=10, ls="none", zorder=5)
    tracks = mover_tracks(scenario) if scenario is not None else []
    if tracks:
        for k, xy in enumerate(tracks):
            ax.plot(xy[:, 0], xy[:, 1], color="black", ls=(0, (5, 4)), lw=1.0,
                    label="moving obstacle path (one period)" if k == 0 else None, zorder=3)
    elif longest_movers is not None:  # no scenario to read the motions from: the recorded tracks, faint
        for k in range(longest_movers.shape[1]):
            ax.plot(longest_movers[:, k, 0], longest_movers[:, k, 1], color="black", ls="--", lw=0.8, alpha=0.35,
                    label="moving obstacle track" if k == 0 else None, zorder=3)
    ax.plot([], [], marker="x", color="black", ls="none", mew=2, label="first contact")
    for status in (s for s in _END_MARKERS if s in ended):
        ax.plot([], [], marker=_END_MARKERS[status], mfc="white", mec="black", mew=1.5, ls="none",
                label=f"end of a {status} track")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    seeds = sorted({int(r["seed"]) for r in recs})
    seed_text = f"seed {seeds[0]}" if len(seeds) == 1 else f"{len(seeds)} seeds"
    label = Path(ref).name if ref.endswith(".toml") else ref
    conds = sorted({condition_of(r) for r in recs}, key=natural_key)
    cond_text = f", condition {condition or ', '.join(conds)}" if condition or conds != [ORACLE] else ""
    ax.set_title(f"{label}: tracks of every planner ({seed_text}{cond_text})", fontsize=11)
    if side is None:
        ax.legend(loc="upper left", bbox_to_anchor=(1.22 if scenario is not None else 1.02, 1.0), fontsize=8,
                  frameon=False)
        return fig
    ax.set_title(f"{label}: top view ({seed_text}{cond_text})", fontsize=11)
    t_end = max((float(r.get("sim_time") or 0.0) for r in recs), default=0.0) or scenario.time_limit
    _side_view(side, scenario, flown, colours, t_end)
    handles, labels = ax.get_legend_handles_labels()
    more = [(h, lab) for h, lab in zip(*side.get_legend_handles_labels(), strict=True) if lab not in labels]
    side.legend(handles + [h for h, _ in more], labels + [lab for _, lab in more], loc="upper left",
                bbox_to_anchor=(1.02, 1.0), fontsize=8, frameon=False)
    fig.tight_layout()
    return fig


def _side_view(ax, scenario, flown: list, colours: dict, t_end: float) -> None:
    """Altitude against the distance along the start-goal line: the static obstacles as they cut that
    line's vertical plane, each moving one's path over [0, t_end], the floor and the arena's top (solid: a
    ceiling), and every track of `flown` [(planner, record, trajectory)]."""
    from matplotlib.patches import Circle, Rectangle

    from quadplan.outputs.report.section import cut, route

    line = route(scenario)
    sx, sy = scenario.arena
    ends = line.along(np.array([[0.0, 0.0], [sx, 0.0], [sx, sy], [0.0, sy]]))
    for o in scenario.static_obstacles:
        c = cut(o, line)
        if c is None:
            continue
        if c.kind == "rect":
            s0, s1, z0, z1 = c.values
            ax.add_patch(Rectangle((s0, z0), s1 - s0, z1 - z0, facecolor="#555555", edgecolor="black", lw=0.8,
                                   zorder=2))
        else:
            s, z, r = c.values
            ax.add_patch(Circle((s, z), r, facecolor="#555555", edgecolor="black", lw=0.8, zorder=2))
    times = np.linspace(0.0, t_end, 400)
    for k, o in enumerate(scenario.moving_obstacles):
        xyz = o.position3_at(times)
        ax.plot(line.along(xyz), xyz[:, 2], color="black", ls=(0, (5, 4)), lw=1.0, zorder=3,
                label="moving obstacle centre, side view" if k == 0 else None)
    top = scenario.arena_height
    ax.axhline(0.0, color="black", lw=1.2, zorder=1)
    if top is not None:
        ax.axhline(top, color="black", lw=2.2 if scenario.ceiling else 0.8, ls="-" if scenario.ceiling else ":",
                   zorder=1, label="ceiling" if scenario.ceiling else "arena top")
    highest = top if top is not None else scenario.altitude
    for p, r, traj in flown:
        pos = traj["pos"]
        s, z = line.along(pos), pos[:, 2]
        ax.plot(s, z, color=colours[p], lw=1.3, alpha=0.85, zorder=4)
        highest = max(highest, float(z.max()))
        fc = r.get("first_collision")
        if fc and fc.get("time") is not None and len(traj.get("t", [])):
            i = int(np.argmin(np.abs(np.asarray(traj["t"], dtype=float) - fc["time"])))
            ax.plot(s[i], z[i], marker="x", color=colours[p], mew=2.5, ms=10, ls="none", zorder=5)
    gz = scenario.goal3[2]
    ax.plot(0.0, scenario.start_altitude, marker="^", color="green", ms=10, ls="none", zorder=6)
    ax.plot(line.length, gz, marker="*", color="gold", mec="black", ms=15, ls="none", zorder=6)
    if scenario.goal_z is not None:
        ax.add_patch(Circle((line.length, gz), scenario.goal_tolerance, fill=False, ec="black", lw=0.6, ls=":",
                            zorder=6))
    ax.set_xlim(float(ends.min()) - 0.2, float(ends.max()) + 0.2)
    ax.set_ylim(-0.2, highest + 0.3)
    ax.set_aspect("equal")
    ax.set_xlabel("distance along the start–goal line [m]")
    ax.set_ylabel("altitude [m]")
    ax.set_title("side view: the obstacles as they cut the vertical plane through start and goal", fontsize=10)


_END_MARKERS = {"stuck": "s", "timeout": "D"}
"""Where a track that neither reached the goal nor collided ended."""


def mover_tracks(scenario) -> list[np.ndarray]:
    """One period of each moving obstacle's centre path, (M, 2) each: the waypoint polyline (closed for
    `loop`; a `pingpong` retraces it) or the circle, so that a repeating motion is drawn once."""
    from quadplan.worlds.motion import landing_time, waypoint_path

    tracks = []
    for o in scenario.moving_obstacles:
        m = o.motion
        with contextlib.suppress(Exception):
            if m.kind == "ballistic":    # from the throw to where it lands, then at rest
                land = landing_time(m, o.origin, o.half_height)
                tracks.append(o.position3_at(np.linspace(m.start_time, m.start_time + land, 60))[:, :2])
            elif m.kind == "circle":
                c = np.asarray(m.center, dtype=float)
                rad = math.hypot(o.position[0] - c[0], o.position[1] - c[1])
                a = np.linspace(0.0, 2 * math.pi, 181)
                tracks.append(np.column_stack([c[0] + rad * np.cos(a), c[1] + rad * np.sin(a)]))
            else:
                pts = np.asarray(waypoint_path(m, o.position), dtype=float)
                # A closing leg that retraces an earlier one (a loop through one point) would lay two
                # dash patterns over each other and look solid: leave it out.
                while len(pts) > 2 and any(np.allclose(pts[-1], pts[i]) and np.allclose(pts[-2], pts[i + 1])
                                           for i in range(len(pts) - 2)):
                    pts = pts[:-1]
                tracks.append(pts)
    return tracks


def _extent(o) -> float:
    return o.radius if o.shape in ("cylinder", "sphere") else 0.5 * math.hypot(*o.size)


def save_figure(fig, path: Path, **kwargs) -> None:
    """A PNG written through safeio (a symlink planted at `path` is replaced, not written through)."""
    from quadplan.common import safeio

    buf = io.BytesIO()
    fig.savefig(buf, format="png", **kwargs)
    safeio.write_atomic(path, buf.getvalue())


def _load_trajectory(out: Path, rec: dict):
    name = rec.get("trajectory")
    if not name:
        return None
    from quadplan.common import safeio

    try:  # a regular file of bounded size (the log's check keeps `name` inside trajectories/)
        with np.load(io.BytesIO(safeio.read_bounded(Path(out) / name, MAX_TRAJECTORY_BYTES, "trajectory")),
                     allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except (OSError, ValueError):
        return None


MAX_TRAJECTORY_BYTES = 256 * 2**20   # a 600 s episode among 20 movers at 10 Hz is ~2 MB

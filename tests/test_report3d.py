"""The report of 3-D worlds: a bench of a 3-D file gets the side view beside the top view, the 3-D columns
and the section "Flight in 3-D"; where obstacles cut the side view's plane (against a fine sampling of
their footprints); success against difficulty, drawn only when the records carry difficulty figures."""

import json
import math

import numpy as np
import pandas as pd
import pytest

from quadplan.cli import main
from quadplan.outputs import report
from quadplan.outputs.report.figures import difficulty_bins, difficulty_points, trajectory_figure
from quadplan.outputs.report.section import cut, route
from quadplan.worlds.model import Obstacle

WORLD = """
name = "beam-ball"
time_limit = 20.0
[arena]
size = [8.0, 6.0, 4.0]
ceiling = true
[start]
position = [1.0, 3.0, 1.5]
[goal]
position = [7.0, 3.0, 1.5]
[[obstacles]]
name = "beam"
shape = "box"
position = [3.0, 3.0, 2.6]
size = [0.3, 6.0, 0.3]
[[obstacles]]
name = "wall"
shape = "box"
position = [5.0, 0.8]
size = [0.2, 1.6]
height = 4.0
[[obstacles]]
name = "ball"
shape = "sphere"
position = [5.5, 1.0, 1.0]
radius = 0.2
[obstacles.motion]
kind = "ballistic"
velocity = [0.0, 1.0, 3.0]
start_time = 1.0
"""


@pytest.fixture(scope="module")
def bench(tmp_path_factory):
    d = tmp_path_factory.mktemp("bench3d")
    world = d / "beam-ball.toml"
    world.write_text(WORLD)
    out = d / "out"
    assert main(["bench", "--planners", "straight,fcdapf", "--scenarios", str(world), "--seeds", "0",
                 "--workers", "1", "--out", str(out), "--quiet"]) == 0
    records = report.load_records(out)
    return out, str(world), records


def test_bench_of_a_3d_file_has_the_3d_columns(bench):
    out, _, records = bench
    df = pd.read_csv(out / "episodes.csv")
    assert len(df) == len(records) == 2
    for key in ("path_length_3d", "jerk_integral", "max_speed", "altitude_min", "altitude_max"):
        assert df[key].to_numpy() == pytest.approx([r[key] for r in records]), key
    # The flight includes the climb: its 3-D length exceeds the horizontal one by about the climb.
    for r in records:
        assert r["path_length_3d"] > r["path_length"] + 1.0


def test_summary_has_the_3d_section_with_the_records_values(bench):
    out, _, records = bench
    text = (out / "summary.md").read_text()
    section = text.split("## Flight in 3-D", 1)[1].split("\n## ", 1)[0]
    rows = {line.split(" | ")[1]: line for line in section.splitlines() if line.startswith("| beam-ball |")}
    assert set(rows) == {"straight", "fcdapf"}
    for r in records:
        row = rows[r["planner"]]
        assert f"| {r['path_length_3d']:.2f} |" in row and f"| {r['max_speed']:.2f} |" in row
        assert f"{r['altitude_min']:.2f}–{r['altitude_max']:.2f}" in row
        assert f"| {r['jerk_integral']:.1f} |" in row
    assert "side view" in text


def test_a_2d_sweep_has_no_3d_section():
    recs = [dict(r, path_length_3d=13.0, max_speed=1.1, altitude_min=1.0, altitude_max=1.1)
            for r in _records(["crossing:0", "crossing:1"], {})]
    assert "Flight in 3-D" not in report.summary_markdown(recs)
    assert "Flight in 3-D" in report.summary_markdown(recs, three_d={"crossing"})


def test_the_trajectory_figure_has_a_side_view_of_the_flight(bench):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.image import imread
    from matplotlib.patches import Rectangle

    out, ref, records = bench
    png = out / "plots" / "trajectory_beam-ball.png"
    h, w = imread(png).shape[:2]
    assert w > 2 * h                                         # the two views side by side
    colours = {r["planner"]: c for r, c in zip(records, ("C0", "C1"), strict=True)}
    fig = trajectory_figure(out, ref, records, colours)
    try:
        top, side = fig.axes
        assert side.get_ylabel() == "altitude [m]"
        for r in records:
            with np.load(out / r["trajectory"]) as z:
                pos = z["pos"]
            s = pos[:, 0] - 1.0                               # the route runs along +x from x = 1
            track = [ln for ln in side.get_lines() if ln.get_color() == colours[r["planner"]]]
            assert any(len(ln.get_xdata()) == len(pos) and np.allclose(ln.get_xdata(), s)
                       and np.allclose(ln.get_ydata(), pos[:, 2]) for ln in track), r["planner"]
        # The beam cuts the plane: 0.3 m wide at s = 2, from 2.45 to 2.75 m; the wall (y 0..1.6) does not.
        rects = [(p.get_x(), p.get_width(), p.get_y(), p.get_height()) for p in side.patches
                 if isinstance(p, Rectangle)]
        assert rects == [pytest.approx((1.85, 0.3, 2.45, 0.3))]
        # The thrown ball's path in the side view rises to its apex, 1 + 3² / (2 g).
        ball = [ln for ln in side.get_lines() if ln.get_label() == "moving obstacle centre, side view"]
        assert len(ball) == 1 and max(ball[0].get_ydata()) == pytest.approx(1.0 + 9 / (2 * 9.81), abs=0.01)
        assert side.get_ylim()[1] >= 4.0                     # up to the ceiling
    finally:
        plt.close(fig)


def _fine_interval(o, line, n=400001):
    """Where the line (at any distance along it) is inside the footprint, from a fine sampling."""
    s = np.linspace(-12.0, 12.0, n)
    xy = line.origin + s[:, None] * line.direction
    inside = s[o.distance(xy) < 0.0]
    return (inside.min(), inside.max()) if len(inside) else None


@pytest.mark.parametrize("o", [
    Obstacle("c", "cylinder", (3.0, 2.4), radius=0.8, height=2.0, z=2.0),
    Obstacle("b", "box", (4.0, 3.5), size=(1.0, 2.0), yaw=math.radians(35.0), height=1.0, z=1.5),
    Obstacle("r", "box", (2.0, 1.0), size=(0.4, 0.6), yaw=math.radians(-60.0), height=3.0),
    Obstacle("far", "box", (2.0, 6.0), size=(0.4, 0.6), yaw=0.3, height=3.0),
])
def test_cut_of_cylinders_and_boxes_is_the_chord_of_the_footprint(o):
    from types import SimpleNamespace as NS

    line = route(NS(start=(0.5, 1.0), goal=(6.0, 4.0)))
    fine = _fine_interval(o, line)
    c = cut(o, line)
    if fine is None:
        assert c is None
        return
    s0, s1, z0, z1 = c.values
    assert c.kind == "rect"
    assert (s0, s1) == pytest.approx(fine, abs=1e-4)
    assert (z0, z1) == pytest.approx((o.center_z - o.half_height, o.center_z + o.half_height))


def test_cut_of_a_sphere_is_its_circle_in_the_plane():
    from types import SimpleNamespace as NS

    line = route(NS(start=(0.0, 0.0), goal=(4.0, 3.0)))     # direction (0.8, 0.6)
    # A centre 0.3 m left of the line, 2.5 m along it.
    centre = 2.5 * np.array([0.8, 0.6]) + 0.3 * np.array([-0.6, 0.8])
    o = Obstacle("s", "sphere", tuple(centre), radius=0.5, height=1.0, z=2.0)
    c = cut(o, line)
    assert c.kind == "circle" and c.values == pytest.approx((2.5, 2.0, 0.4))   # sqrt(0.5² - 0.3²)
    assert cut(Obstacle("s", "sphere", tuple(centre), radius=0.29, height=0.58, z=2.0), line) is None


def _records(worlds, difficulty, planners=("fcdapf", "straight"), ok=lambda p, i: True):
    recs = []
    for i, w in enumerate(worlds):
        for p in planners:
            status = "success" if ok(p, i) else "collision"
            recs.append({"scenario": w, "planner": p, "seed": 0, "status": status, "family": w.partition(":")[0],
                         "time_to_goal": 10.0 if status == "success" else None, "sim_time": 10.0,
                         "path_length": 12.0, "optimal_length": 10.0, "min_clearance": 0.3,
                         "collisions": int(status != "success"), "first_collision": None,
                         "planner_tick_p95_ms": 0.1, "control_effort": 50.0, "condition": "oracle",
                         "difficulty": difficulty.get(w)})
    return recs


def test_difficulty_bins_and_curve():
    values = {f"forest:{i}": float(i) for i in range(10)}
    bins = difficulty_bins(values)
    assert bins == [[f"forest:{i}", f"forest:{i + 1}"] for i in range(0, 10, 2)]
    # Ties share a bin; few distinct values: one bin each.
    assert difficulty_bins({"a": 1.0, "b": 1.0, "c": 2.0}) == [["a", "b"], ["c"]]
    assert all(len(b) >= 1 for b in difficulty_bins({f"w{i}": float(i // 3) for i in range(30)}))
    diff = {w: {"density": v, "ratio": 1.0 + v / 100} for w, v in values.items()}
    recs = _records(list(values), diff, ok=lambda p, i: p == "fcdapf" or i < 5)
    curves, n_worlds, n_bins = difficulty_points(recs, "density")
    assert (n_worlds, n_bins) == (10, 5)
    assert [x for x, *_ in curves["straight"]] == pytest.approx([0.5, 2.5, 4.5, 6.5, 8.5])
    assert [y for _, y, *_ in curves["straight"]] == pytest.approx([100, 100, 50, 0, 0])
    assert [y for _, y, *_ in curves["fcdapf"]] == pytest.approx([100] * 5)
    assert report.difficulty_keys(recs) == ["density", "ratio"]
    assert report.difficulty_keys(_records(list(values), {})) == []


def test_difficulty_figure_only_when_the_records_carry_difficulty(bench, tmp_path):
    """The bench's records carry their world's difficulty figures: the difficulty_* columns hold them and
    the figure is drawn. The same sweep with the figures stripped (None, as in logs written before they
    existed) draws none."""
    import shutil

    out, _, _ = bench
    lines = [json.loads(line) for line in (out / "episodes.jsonl").read_text().splitlines()]
    recs = [line.get("record", line) for line in lines]
    assert all(r["difficulty"] for r in recs)
    assert (out / "plots" / "success_vs_difficulty.png").exists()
    df = pd.read_csv(out / "episodes.csv")
    assert df["difficulty_density"].tolist() == pytest.approx([r["difficulty"]["density"] for r in recs])
    assert "success_vs_difficulty.png" in (out / "summary.md").read_text()
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    for line in lines:
        line.get("record", line)["difficulty"] = None
    (copy / "episodes.jsonl").write_text("".join(json.dumps(line) + "\n" for line in lines))
    shutil.rmtree(copy / "plots")
    report.generate(copy, workers=1)
    assert not (copy / "plots" / "success_vs_difficulty.png").exists()
    assert "success_vs_difficulty.png" not in (copy / "summary.md").read_text()

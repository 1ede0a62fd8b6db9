"""Scenario -> MuJoCo world: bodies, shapes, poses and prescribed motion."""

import math

import mujoco
import numpy as np
import pytest

from quadplan.flight.sim import observe
from quadplan.worlds.scenario import load_scenario, parse_scenario
from quadplan.worlds.world import GROUND_CLEARANCE, build_world


def scenario(obstacles, **top):
    data = {"name": "w", "arena": {"size": [10.0, 8.0]}, "start": {"position": [1.0, 1.0], "heading": 90.0},
            "goal": {"position": [9.0, 7.0]}, "obstacles": obstacles, **top}
    return parse_scenario(data, "test")


def test_quad_starts_on_the_floor_at_the_start_pose():
    w = build_world(scenario([]))
    d = w.data
    np.testing.assert_allclose(d.qpos[w.qpos_adr:w.qpos_adr + 3], [1.0, 1.0, GROUND_CLEARANCE])
    xmat = d.xmat[w.quad_body].reshape(3, 3)
    assert math.degrees(math.atan2(xmat[1, 0], xmat[0, 0])) == pytest.approx(90.0)
    # Resting: the collision cylinder's bottom is above the floor, and it settles without warnings.
    for _ in range(200):
        mujoco.mj_step(w.model, d)
    assert abs(d.qpos[w.qpos_adr + 2] - 0.04) < 0.01
    assert not d.warning.number.any()


def test_obstacle_shapes_sizes_and_yaw():
    w = build_world(scenario([
        {"name": "c", "shape": "cylinder", "position": [3.0, 3.0], "radius": 0.4, "height": 2.0},
        {"name": "b", "shape": "box", "position": [6.0, 4.0], "size": [2.0, 0.5], "yaw": 30.0},
    ]))
    m, d = w.model, w.data
    c, b = (h.geom_id for h in w.obstacles)
    assert m.geom_type[c] == mujoco.mjtGeom.mjGEOM_CYLINDER
    np.testing.assert_allclose(m.geom_size[c][:2], [0.4, 1.0])
    np.testing.assert_allclose(d.geom_xpos[c], [3.0, 3.0, 1.0])          # stands on the floor
    assert m.geom_type[b] == mujoco.mjtGeom.mjGEOM_BOX
    np.testing.assert_allclose(m.geom_size[b], [1.0, 0.25, 1.5])
    xmat = d.geom_xmat[b].reshape(3, 3)
    assert math.degrees(math.atan2(xmat[1, 0], xmat[0, 0])) == pytest.approx(30.0)
    # The observation reads shape, size and yaw back from the compiled model.
    obs = observe(w, 0.3, np.zeros((0, 2)), ())
    assert obs.obstacles == ()  # static states are passed in by the loop; moving ones are read
    # A box corner point: signed distance 0 on the footprint seen by the planner.
    from quadplan.flight.sim import _obstacle_state
    st = _obstacle_state(w, w.obstacles[1], np.array([6.0, 4.0]), np.zeros(2))
    corner = np.array([6.0, 4.0]) + np.array([[math.cos(math.radians(30)), -math.sin(math.radians(30))],
                                             [math.sin(math.radians(30)), math.cos(math.radians(30))]]) @ [1.0, 0.25]
    assert st.shape == "box" and st.yaw == pytest.approx(math.radians(30))
    assert abs(st.distance(corner)) < 1e-9


def test_moving_obstacles_follow_their_motion_in_mujoco():
    s = scenario([
        {"name": "wp", "shape": "cylinder", "position": [2.0, 6.0], "radius": 0.3,
         "motion": {"kind": "waypoints", "points": [[8.0, 6.0], [8.0, 2.0]], "speed": 1.5, "mode": "pingpong"}},
        {"name": "circ", "shape": "box", "position": [6.0, 4.0], "size": [0.4, 0.4],
         "motion": {"kind": "circle", "center": [5.0, 4.0], "speed": -0.8, "start_time": 1.0}},
    ], time_limit=30.0)
    w = build_world(s)
    m, d = w.model, w.data
    for t in [0.0, 0.7, 1.0, 3.3, 4.0, 7.9, 12.5, 21.0]:
        w.move_obstacles(t)
        mujoco.mj_forward(m, d)
        for h in w.obstacles:
            np.testing.assert_allclose(d.geom_xpos[h.geom_id][:2], h.spec.position_at(t), atol=1e-12)
    # Mocap bodies are kinematic: they do not fall and are not pushed.
    w.move_obstacles(5.0)
    for _ in range(50):
        mujoco.mj_step(m, d)
    for h in w.obstacles:
        np.testing.assert_allclose(d.geom_xpos[h.geom_id][:2], h.spec.position_at(5.0), atol=1e-12)
        assert d.geom_xpos[h.geom_id][2] == pytest.approx(h.spec.height / 2)


def test_builtin_paper_worlds_compile():
    for name in ["paper-static", "paper-dynamic"]:
        s = load_scenario(name)
        w = build_world(s)
        assert len(w.obstacles) == len(s.obstacles)
        assert w.quad_radius == pytest.approx(0.27)

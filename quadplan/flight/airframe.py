"""Where the airframe lives and the few numbers other modules need from it.

The MJCF in assets/ is the single source of truth: the constants here are read from the compiled
model, never typed again."""

from __future__ import annotations

import functools
from importlib import resources
from pathlib import Path

import mujoco


def asset_path(name: str = "quadrotor.xml") -> Path:
    """Path of a file in assets/ (source checkout or installed package)."""
    here = Path(__file__).resolve().parents[2] / "assets" / name
    if here.exists():
        return here
    return Path(str(resources.files("quadplan") / "assets" / name))


@functools.cache
def airframe_model() -> mujoco.MjModel:
    """The quadrotor alone, compiled (cached; treat as read-only)."""
    return mujoco.MjModel.from_xml_path(str(asset_path()))


def _collision_radius() -> float:
    m = airframe_model()
    gid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "collision")
    return float(m.geom_size[gid, 0])


QUAD_RADIUS: float = _collision_radius()
"""m: horizontal radius of the quad's collision cylinder (arm + rotor)."""

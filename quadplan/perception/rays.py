"""Ray sensors on the quad's body frame: a depth camera's and a LiDAR's ray patterns, and their cast.

Patterns are unit vectors in the body frame of `World.quad_body` (MuJoCo's: x forward, y left, z up):

- `depth_directions`: a pinhole camera looking along +x, its pixels evenly spaced on the image plane
  (tan-spaced in angle) with the corner pixels' rays exactly at ±hfov/2 and ±vfov/2, row-major from the
  top-left pixel (row 0 the top, column 0 the left, +y), the whole camera pitched down by `pitch` > 0.
- `lidar_directions`: `channels` rings evenly spaced in elevation over ±vfov/2 (ring 0 the top), each
  with `azimuth_samples` rays over 360° starting forward and turning left (counter-clockwise from above);
  channel-major, so both patterns reshape to an image (rows, columns) top row first.

`RayCaster.scan` rotates the pattern by the body's attitude (one matmul) and casts every ray in ONE
`mujoco.mj_multiRay` call from the body's position, with the body excluded (the airframe is one body:
its visual and collision geoms all belong to it), static geoms included and every geom group. The
model's kinematics are MuJoCo's last ones (`data.xpos`, `data.xmat`, `data.geom_xpos`): a scan reads
them and never changes the physics' state.

Sensor models, per return within range, drawn from the caster's `rng` with a fixed number of draws per
scan (N standard normals, then N uniforms, for N rays, whatever hit and whichever model is on, so that
turning one model on never reshuffles another's draws):
  range noise    d + noise · d · z, z ~ N(0, 1) (std proportional to the range, `noise` per metre);
  dropout        a return is lost (distance inf, no hit) with probability `dropout`;
  quantisation   the distance rounded to a multiple of `quantum` (0: off);
then clipped to [0, range]. A ray with no return (nothing within range, or dropped) has distance inf.

Defaults (`DEPTH`, `LIDAR`; the `depth.*` and `lidar.*` condition keys of SPEC §8 take them): the depth
camera is a common RGB-D unit's depth stream at low resolution, 64 × 48 pixels, 87° × 58° field of
view, range 8 m, 20 Hz, noise 0.01 (1 cm per metre), dropout 0.01; the LiDAR a 16-channel unit, 16
channels over a 30° vertical field of view, 360 azimuth samples (1°), range 15 m, 10 Hz, noise 0.003,
no dropout. A 64 × 48 scan is 3,072 rays: mj_multiRay takes about 0.2 µs a ray on `forest` (0.1 on
`crossing`, fewer geoms), and the scan's own work (the turn, the noise draws, the Scan) about 0.1 ms more,
most of it the fixed draws (0.06 ms for 3,072 normals and uniforms; the sensor models are one kernel pass,
quadplan/kernels/rays.py) (benchmarks/perception_cost.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import MappingProxyType

import mujoco
import numpy as np

from quadplan.kernels import rays as _k

DEPTH = MappingProxyType(dict(width=64, height=48, hfov=87.0, vfov=58.0, pitch=0.0, range=8.0, rate=20.0,
                              noise=0.01, dropout=0.01))
"""The depth camera's defaults (angles in degrees, range m, rate Hz, noise std per metre of range)."""
LIDAR = MappingProxyType(dict(channels=16, vfov=30.0, azimuth_samples=360, range=15.0, rate=10.0,
                              noise=0.003, dropout=0.0))
"""The 16-channel LiDAR's defaults (same units)."""


def _count(value, what: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"{what} must be a positive integer, got {value!r}")
    return int(value)


def _angle(value, what: str, upper: float) -> float:
    value = float(value)
    if not 0.0 < value < upper:
        raise ValueError(f"{what} must be in (0, {upper:g}) degrees, got {value!r}")
    return value


def _spread(n: int, half: float) -> np.ndarray:
    """n values evenly from +half down to -half, both ends included (one value: 0)."""
    return np.linspace(half, -half, n) if n > 1 else np.zeros(1)


def depth_directions(width: int, height: int, hfov_deg: float, vfov_deg: float, pitch_deg: float) -> np.ndarray:
    """(width*height, 3) unit rays of a pinhole camera along +x pitched down by `pitch_deg`, row-major
    from the top-left pixel; the corner rays lie at ±hfov/2 and ±vfov/2."""
    width, height = _count(width, "depth width"), _count(height, "depth height")
    hfov = math.radians(_angle(hfov_deg, "depth hfov", 180.0))
    vfov = math.radians(_angle(vfov_deg, "depth vfov", 180.0))
    pitch = math.radians(float(pitch_deg))
    if not abs(pitch) <= math.pi / 2:
        raise ValueError(f"depth pitch must be within ±90 degrees, got {pitch_deg!r}")
    # The image plane at x = 1: column j at y = u_j, row i at z = v_i (left and up positive).
    v, u = np.meshgrid(_spread(height, math.tan(vfov / 2)), _spread(width, math.tan(hfov / 2)), indexing="ij")
    rays = np.stack([np.ones(u.size), u.ravel(), v.ravel()], axis=1)
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    c, s = math.cos(pitch), math.sin(pitch)
    down = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])   # about +y: forward tips to -z
    return rays @ down.T


def lidar_directions(channels: int, vfov_deg: float, azimuth_samples: int) -> np.ndarray:
    """(channels*azimuth_samples, 3) unit rays: rings at elevations evenly over ±vfov/2 (ring 0 the top),
    each over 360° of azimuth from forward, counter-clockwise."""
    channels = _count(channels, "lidar channels")
    samples = _count(azimuth_samples, "lidar azimuth_samples")
    vfov = math.radians(_angle(vfov_deg, "lidar vfov", 180.0 + 1e-9))
    elevation = _spread(channels, vfov / 2)[:, None]
    azimuth = (2 * math.pi / samples * np.arange(samples))[None, :]
    ring = np.cos(elevation)
    return np.stack([(ring * np.cos(azimuth)).ravel(), (ring * np.sin(azimuth)).ravel(),
                     np.broadcast_to(np.sin(elevation), (channels, samples)).ravel()], axis=1)


@dataclass(frozen=True)
class Scan:
    """One cast: where from, the rays in the world frame, and what each returned."""

    origin: np.ndarray        # (3,) m, the body's position
    rotation: np.ndarray      # (3, 3), body to world (the body's attitude)
    directions: np.ndarray    # (N, 3) unit rays, world frame
    distances: np.ndarray     # (N,) m, float64: inf where no return within range, or dropped
    hit: np.ndarray           # (N,) bool: a return
    geoms: np.ndarray         # (N,) int32: the geom returned, -1 for none

    @property
    def points(self) -> np.ndarray:
        """(M, 3) the returns in the world frame."""
        return self.origin + self.distances[self.hit, None] * self.directions[self.hit]

    def ends(self, range: float) -> np.ndarray:
        """(N, 3) per ray its return, or the point at `range` along it (free space up to there)."""
        out = np.empty((len(self.hit), 3))
        _k.ends(self.origin, self.directions, self.distances, self.hit, float(range), out)
        return out


class RayCaster:
    """Casts a fixed pattern of `directions` (body frame) from `body` against the model's geoms."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, body: int, directions, range: float, *,
                 noise: float = 0.0, dropout: float = 0.0, quantum: float = 0.0, rng: np.random.Generator):
        directions = np.array(directions, dtype=np.float64)
        if directions.ndim != 2 or directions.shape[1] != 3 or len(directions) == 0:
            raise ValueError(f"directions must be (N, 3) with N >= 1, got shape {directions.shape}")
        norms = np.linalg.norm(directions, axis=1, keepdims=True)
        if not (np.all(np.isfinite(norms)) and np.all(norms > 0)):
            raise ValueError("directions must be finite and non-zero")
        if not 0.0 < float(range) < math.inf:
            raise ValueError(f"ray range must be positive and finite, got {range!r}")
        if not (0.0 <= float(noise) < math.inf and 0.0 <= float(dropout) <= 1.0 and 0.0 <= float(quantum) < math.inf):
            raise ValueError(f"ray noise >= 0, dropout in [0, 1], quantum >= 0; got {noise!r}, {dropout!r}, "
                             f"{quantum!r}")
        if not 0 <= body < model.nbody:
            raise ValueError(f"body {body} is not a body of the model ({model.nbody} bodies)")
        if _children_have_geoms(model, body):   # mj_multiRay leaves out one body: it would see itself
            raise ValueError(f"body {body} has child bodies with geoms: mj_multiRay excludes one body only")
        if not isinstance(rng, np.random.Generator):
            raise TypeError("rng must be a numpy.random.Generator")
        self.model, self.data, self.body = model, data, int(body)
        self.directions = directions / norms          # body frame
        self.range = float(range)
        self.noise, self.dropout, self.quantum = float(noise), float(dropout), float(quantum)
        self.rng = rng

    @property
    def rays(self) -> int:
        return len(self.directions)

    def scan(self) -> Scan:
        """Cast every ray once from the body's pose now (MuJoCo's last kinematics)."""
        m, d, n = self.model, self.data, self.rays
        origin = d.xpos[self.body].copy()
        rotation = d.xmat[self.body].reshape(3, 3).copy()
        world = self.directions @ np.ascontiguousarray(rotation.T)   # a strided operand costs 5x
        geoms = np.empty(n, dtype=np.int32)
        dist = np.empty(n, dtype=np.float64)
        mujoco.mj_multiRay(m, d, origin, world.reshape(-1), None, 1, self.body, geoms, dist, None, n, self.range)
        z = self.rng.standard_normal(n)               # fixed draws: noise then dropout, for every ray
        u = self.rng.random(n)
        # No hit is -1; the cutoff culls geoms by their bounds, so a hit beyond range can still come back.
        hit = np.empty(n, dtype=bool)
        _k.returns(geoms, dist, z, u, self.range, self.noise, self.dropout, self.quantum, hit)
        return Scan(origin, rotation, world, dist, hit, geoms)


def _children_have_geoms(model: mujoco.MjModel, body: int) -> bool:
    """Whether a body below `body` in the tree carries geoms."""
    below = {body}
    for b in range(body + 1, model.nbody):        # MuJoCo numbers a parent before its children
        if int(model.body_parentid[b]) in below:
            below.add(b)
            if model.body_geomnum[b]:
                return True
    return False

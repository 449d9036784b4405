r"""COMET-III leg geometry, read from the MJCF (the single source), and the cylinder maps.

Pure Python/numpy: the MJCF is parsed with ElementTree, MuJoCo is not needed.

Kinematics of one leg (body frame: x forward, y left, z up). With the leg's
heading :math:`\psi = \psi_0 + q_1` and, in the leg plane, :math:`\rho`
outward and z up from the hip (shoulder-yaw) point:

* thigh joint at :math:`\rho = l_1, z = 0`;
* knee at :math:`\rho_k = l_1 + l_2\cos q_2`, :math:`z_k = l_2 \sin q_2`;
* shank inclination from the downward vertical, positive inward,
  :math:`\phi = \beta + q_3 - q_2`;
* foot tip at :math:`\rho_f = \rho_k - l_3\sin\phi`, :math:`z_f = z_k - l_3\cos\phi`.

**Cylinder length map.** A cylinder spans a pivot A fixed to the parent link
and a pivot B on the child link, which rotates by q about the joint axis n.
With :math:`a_n, b_n` the axial and :math:`a_\perp, b_\perp` the in-plane
components (relative to the joint),

.. math:: L(q)^2 = c_0 - k\cos(q - \delta), \quad
          c_0 = |A|^2 + |B|^2 - 2 a_n b_n, \quad k = 2|a_\perp||b_\perp|,

where :math:`\delta` is the angle from :math:`b_\perp` to :math:`a_\perp`
about n. The inverse is :math:`q = \delta + \sigma \arccos((c_0 - L^2)/k)`,
with the branch :math:`\sigma = \pm 1` fixed by the joint range (the map is
monotonic over the range; :func:`leg_geometry` checks this).
"""
from __future__ import annotations

import functools
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from comet_sim.base.constants import JOINT_TYPES, LEGS  # noqa: F401 - re-exported

MODEL_PATH = Path(__file__).resolve().parents[1] / "models" / "comet3" / "comet3.xml"


@dataclass(frozen=True)
class CylinderMap:
    """Exact joint angle <-> cylinder length map of one joint type (see module doc)."""
    c0: float
    k: float
    delta: float
    sigma: float
    lower: float
    upper: float

    def length(self, q):
        """Cylinder length [m] at joint angle q [rad]."""
        return np.sqrt(self.c0 - self.k * np.cos(np.asarray(q, dtype=float) - self.delta))

    def angle(self, L):
        """Joint angle [rad] at cylinder length L [m] (exact inverse of :meth:`length`)."""
        c = (self.c0 - np.asarray(L, dtype=float) ** 2) / self.k
        return self.delta + self.sigma * np.arccos(np.clip(c, -1.0, 1.0))

    def moment_arm(self, q):
        """dL/dq [m/rad]: the cylinder's moment arm about the joint."""
        q = np.asarray(q, dtype=float)
        return self.k * np.sin(q - self.delta) / (2 * self.length(q))

    @property
    def stroke(self) -> tuple[float, float]:
        """Cylinder lengths (min, max) over the joint range."""
        a, b = float(self.length(self.lower)), float(self.length(self.upper))
        return (min(a, b), max(a, b))


@dataclass(frozen=True)
class LegGeometry:
    """Leg geometry of COMET-III; arrays are indexed by ``LEGS`` and ``JOINT_TYPES``."""
    hip: np.ndarray          # (6, 3) shoulder-yaw axis point in the chassis frame [m]
    yaw0: np.ndarray         # (6,) neutral outward heading at q1 = 0 [rad]
    l1: float
    l2: float
    l3: float
    shank_offset: float      # beta [rad]
    lower: np.ndarray        # (3,) joint lower limits [rad]
    upper: np.ndarray        # (3,) joint upper limits [rad]
    foot_radius: float
    stand_q: np.ndarray      # (6, 3) standing pose [rad]
    stand_height: float      # chassis-origin height above flat ground when standing [m]
    thigh_cyl: CylinderMap
    shank_cyl: CylinderMap


def leg_index(leg: str) -> int:
    """Index of a leg name in ``LEGS``; ValueError for an unknown name."""
    try:
        return LEGS.index(leg)
    except ValueError:
        raise ValueError(f"unknown leg {leg!r}; allowed: {', '.join(LEGS)}") from None


def _vec(s: str | None, n: int = 3) -> np.ndarray:
    return np.zeros(n) if s is None else np.array([float(x) for x in s.split()])


def _rot(euler_deg: np.ndarray) -> np.ndarray:
    """Rotation of a single-axis MJCF euler (degrees)."""
    nz = np.flatnonzero(euler_deg)
    if len(nz) > 1:
        raise ValueError("geometry parser supports single-axis euler only")
    R = np.eye(3)
    if len(nz):
        ax, a = int(nz[0]), math.radians(euler_deg[nz[0]])
        c, s = math.cos(a), math.sin(a)
        i, j = [(1, 2), (2, 0), (0, 1)][ax]
        R[i, i], R[i, j], R[j, i], R[j, j] = c, -s, s, c
    return R


def _cylinder_map(A: np.ndarray, B: np.ndarray, n: np.ndarray, lower: float, upper: float) -> CylinderMap:
    n = n / np.linalg.norm(n)
    an, bn = A @ n, B @ n
    ap, bp = A - an * n, B - bn * n
    c0 = A @ A + B @ B - 2 * an * bn
    k = 2 * np.linalg.norm(ap) * np.linalg.norm(bp)
    delta = math.atan2(ap @ np.cross(n, bp), ap @ bp)
    mid = 0.5 * (lower + upper)
    sigma = 1.0 if math.sin(mid - delta) >= 0 else -1.0
    cm = CylinderMap(float(c0), float(k), float(delta), sigma, lower, upper)
    # the map must be monotonic over the range: sin(q - delta) keeps its sign
    qs = np.linspace(lower, upper, 101)
    if not np.all(np.sign(np.sin(qs - delta)) == sigma):
        raise ValueError("cylinder length is not monotonic over the joint range")
    return cm


@functools.lru_cache(maxsize=4)
def leg_geometry(path: str | Path | None = None) -> LegGeometry:
    """Parse the leg geometry from ``models/comet3/comet3.xml`` (cached)."""
    root = ET.parse(Path(path) if path else MODEL_PATH).getroot()
    classes = {d.get("class"): d for d in root.iter("default") if d.get("class")}
    ranges, axes = {}, {}
    for jt in JOINT_TYPES:
        j = classes[jt].find("joint")
        ranges[jt] = np.deg2rad(_vec(j.get("range"), 2))
        axes[jt] = _vec(j.get("axis"))
    bodies = {b.get("name"): b for b in root.iter("body")}
    sites = {s.get("name"): s for s in root.iter("site")}
    hip = np.array([_vec(bodies[f"{leg}_hip"].get("pos")) for leg in LEGS])
    yaw0 = np.deg2rad([_vec(bodies[f"{leg}_hip"].get("euler"))[2] for leg in LEGS])
    leg = LEGS[0]
    thigh, shank = bodies[f"{leg}_thigh"], bodies[f"{leg}_shank"]
    thigh_pos, shank_pos = _vec(thigh.get("pos")), _vec(shank.get("pos"))
    R_shank = _rot(_vec(shank.get("euler")))
    foot = _vec(sites[f"{leg}_foot"].get("pos"))
    foot_geom = [g for g in shank.iter("geom") if g.get("name") == f"{leg}_foot"][0]
    lower = np.array([ranges[jt][0] for jt in JOINT_TYPES])
    upper = np.array([ranges[jt][1] for jt in JOINT_TYPES])
    thigh_cyl = _cylinder_map(_vec(sites[f"{leg}_thigh_cyl_base"].get("pos")) - thigh_pos,
                              _vec(sites[f"{leg}_thigh_cyl_rod"].get("pos")), axes["thigh"],
                              lower[1], upper[1])
    shank_cyl = _cylinder_map(_vec(sites[f"{leg}_shank_cyl_base"].get("pos")) - shank_pos,
                              R_shank @ _vec(sites[f"{leg}_shank_cyl_rod"].get("pos")),
                              R_shank @ axes["shank"], lower[2], upper[2])
    key = [k for k in root.iter("key") if k.get("name") == "stand"][0]
    qpos = _vec(key.get("qpos"), None)
    stand_q = qpos[7:].reshape(6, 3).copy()
    l1, l2, l3, beta = float(thigh_pos[0]), float(shank_pos[0]), float(-foot[2]), \
        math.radians(_vec(shank.get("euler"))[1])
    foot_r = float(foot_geom.get("size").split()[0])
    q2, q3 = stand_q[0, 1], stand_q[0, 2]
    stand_height = -(l2 * math.sin(q2) - l3 * math.cos(beta + q3 - q2)) + foot_r
    return LegGeometry(
        hip=hip, yaw0=yaw0, l1=l1, l2=l2, l3=l3, shank_offset=beta, lower=lower, upper=upper,
        foot_radius=foot_r, stand_q=stand_q, stand_height=stand_height,
        thigh_cyl=thigh_cyl, shank_cyl=shank_cyl,
    )


def _per_joint(a, shoulder, thigh, shank) -> np.ndarray:
    """Apply one function per joint type to (..., 6, 3) or (..., 18) values, keeping the shape."""
    a = np.asarray(a, dtype=float)
    v = a.reshape(*a.shape[:-1], -1, 3) if a.shape[-1] == 18 else a
    return np.stack([shoulder(v[..., 0]), thigh(v[..., 1]), shank(v[..., 2])], axis=-1).reshape(a.shape)


def joint_to_sensor(q, geom: LegGeometry | None = None) -> np.ndarray:
    """Joint angles (..., 6, 3) or (..., 18) -> sensor units of the same shape.

    Shoulder: angle [rad] (rotary pot); thigh and shank: cylinder length [m]
    (linear pots).
    """
    g = geom or leg_geometry()
    return _per_joint(q, lambda x: x, g.thigh_cyl.length, g.shank_cyl.length)


def sensor_to_joint(y, geom: LegGeometry | None = None) -> np.ndarray:
    """Exact inverse of :func:`joint_to_sensor`."""
    g = geom or leg_geometry()
    return _per_joint(y, lambda x: x, g.thigh_cyl.angle, g.shank_cyl.angle)


def moment_arms(q, geom: LegGeometry | None = None) -> np.ndarray:
    """d(sensor)/dq of shape like q: 1 for shoulders, the cylinder moment arms [m/rad] otherwise."""
    g = geom or leg_geometry()
    return _per_joint(q, np.ones_like, g.thigh_cyl.moment_arm, g.shank_cyl.moment_arm)

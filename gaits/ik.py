"""Analytic forward and inverse kinematics of one COMET-III leg, in the chassis frame.

Pure numpy; the geometry (hip points, headings, link lengths, shank offset,
joint limits) comes from :func:`comet_sim.gaits.geometry.leg_geometry`, which parses it
from the MJCF model, so the kinematics here and the simulated robot cannot
drift apart.

Frames and symbols
------------------
Chassis frame: x forward, y left, z up. Leg ``i`` has its shoulder-yaw axis
(parallel to chassis z) through the hip point ``h_i`` and a neutral outward
heading ``yaw0_i`` (from +x toward +y). Joints ``q = (q1, q2, q3)`` are
shoulder yaw, thigh pitch, shank pitch [rad]. Links ``l1`` (horizontal
shoulder link), ``l2`` (thigh), ``l3`` (shank); ``beta`` is the fixed shank
offset.

Forward kinematics (leg plane: ``rho`` outward along ``psi``, ``z`` up, origin
at the hip point)::

    psi   = yaw0 + q1
    rho_k = l1 + l2 cos q2,        z_k = l2 sin q2          (knee)
    phi   = beta + q3 - q2                                   (shank from the downward vertical, + inward)
    rho_f = rho_k - l3 sin phi,    z_f = z_k - l3 cos phi   (foot tip)
    p     = h + (rho_f cos psi, rho_f sin psi, z_f)

Inverse kinematics (closed form). With ``d = p - h``::

    q1    = atan2(d_y, d_x) - yaw0                     (wrapped to (-pi, pi])
    rho_f = hypot(d_x, d_y),  u = rho_f - l1,  w = d_z   (foot relative to the thigh joint)
    r^2   = u^2 + w^2 = l2^2 + l3^2 - 2 l2 l3 sin(gamma),   gamma = q2 + phi = beta + q3
    gamma = asin((l2^2 + l3^2 - r^2) / (2 l2 l3))          (principal branch)
    q3    = gamma - beta
    (u, w) = Rot(q2) (a, b),   a = l2 - l3 sin gamma,  b = -l3 cos gamma
    q2    = atan2(w, u) - atan2(b, a)

Branches: the shoulder branch with the foot outboard (``rho_f > 0``) and the
principal ``asin`` branch (``gamma`` in (-90, 90) deg, so ``phi = gamma - q2``
stays in (-90, 90) deg and the knee lies above the thigh-to-foot line, as in
the standing pose). Within the joint limits these are the only solutions:
the other shoulder branch needs ``|q1| > 100`` deg and the other knee branch
``q3 > 62`` deg.

A target out of reach, on the shoulder axis, or needing a joint outside its
limits raises :class:`IKError`; nothing is ever clamped.
"""
from __future__ import annotations

import numpy as np

from comet_sim.gaits import geometry as _geometry

__all__ = ["IKError", "leg_fk", "leg_ik", "legs_fk", "legs_ik", "joint_limit_violation"]

#: Slack [rad] allowed on the joint limits for round-off only (targets computed
#: by FK at a limit must come back); far below anything physical.
LIMIT_TOL = 1e-9


class IKError(ValueError):
    """A foot target is out of reach or needs a joint beyond its limits.

    Attributes: ``leg`` (name), ``target`` (the offending point, chassis frame,
    m), ``limit`` (text naming the limit broken), ``index`` (index of the first
    offending sample in the input batch, or ``()`` for a single point),
    ``count`` (how many samples of the batch fail).
    """

    def __init__(self, leg: str, target, limit: str, index=(), count: int = 1):
        self.leg = leg
        self.target = np.asarray(target, float)
        self.limit = limit
        self.index = index
        self.count = count
        t = ", ".join(f"{v:.4f}" for v in self.target)
        where = f" (sample {index}; {count} sample(s) fail)" if index != () else ""
        super().__init__(f"leg {leg}: foot target ({t}) m{where}: {limit}")


def _geom(geom):
    return _geometry.leg_geometry() if geom is None else geom


def _leg(leg: str) -> int:
    return _geometry.leg_index(leg)


def _fk(hip, yaw0, q, g):
    q = np.asarray(q, float)
    q1, q2, q3 = q[..., 0], q[..., 1], q[..., 2]
    psi = yaw0 + q1
    phi = g.shank_offset + q3 - q2
    rho = g.l1 + g.l2 * np.cos(q2) - g.l3 * np.sin(phi)
    z = g.l2 * np.sin(q2) - g.l3 * np.cos(phi)
    return hip + np.stack([rho * np.cos(psi), rho * np.sin(psi), z], axis=-1)


def leg_fk(leg: str, q, geom=None) -> np.ndarray:
    """Foot-tip position [m] in the chassis frame of leg ``leg`` for joints ``q``.

    ``q`` has shape (..., 3) [rad] (shoulder, thigh, shank); the result has the
    same shape. See the module docstring for the equations. No limit check.
    """
    g = _geom(geom)
    i = _leg(leg)
    return _fk(g.hip[i], g.yaw0[i], q, g)


def legs_fk(q6, geom=None) -> np.ndarray:
    """FK of all six legs: ``q6`` (..., 6, 3) [rad] -> foot tips (..., 6, 3) [m], legs in ``LEGS`` order."""
    g = _geom(geom)
    q6 = np.asarray(q6, float)
    if q6.shape[-2:] != (6, 3):
        raise ValueError(f"expected joint angles of shape (..., 6, 3), got {q6.shape}")
    return _fk(g.hip, np.broadcast_to(g.yaw0, q6.shape[:-1]), q6, g)


def _wrap(a):
    return np.arctan2(np.sin(a), np.cos(a))


def _ik_raw(hip, yaw0, p, g):
    """Closed-form IK without checks; returns q (..., 3), the knee sine argument and rho_f."""
    d = np.asarray(p, float) - hip
    rho = np.hypot(d[..., 0], d[..., 1])
    q1 = _wrap(np.arctan2(d[..., 1], d[..., 0]) - yaw0)
    u = rho - g.l1
    w = d[..., 2]
    s = (g.l2 ** 2 + g.l3 ** 2 - (u * u + w * w)) / (2.0 * g.l2 * g.l3)
    gamma = np.arcsin(np.clip(s, -1.0, 1.0))  # clip only feeds asin; |s| > 1 is reported below
    q3 = gamma - g.shank_offset
    a = g.l2 - g.l3 * np.sin(gamma)
    b = -g.l3 * np.cos(gamma)
    q2 = _wrap(np.arctan2(w, u) - np.arctan2(b, a))
    return np.stack([q1, q2, q3], axis=-1), s, rho


def joint_limit_violation(q, geom=None, tol: float = LIMIT_TOL):
    """Boolean mask (..., 3) of joints outside [lower - tol, upper + tol]."""
    g = _geom(geom)
    q = np.asarray(q, float)
    return (q < g.lower - tol) | (q > g.upper + tol)


def _check(leg_names, p, q, s, rho, g, tol):
    """Raise IKError for the first failing sample; leg_names broadcast against p[..., 0]."""
    reach = np.abs(s) > 1.0 + 1e-12
    axis = rho < 1e-9
    lim = joint_limit_violation(q, g, tol)
    bad = reach | axis | lim.any(axis=-1)
    if not bad.any():
        return
    idx = tuple(int(i) for i in np.argwhere(bad)[0])
    names = np.broadcast_to(np.asarray(leg_names, dtype=object), bad.shape)
    leg = names[idx]
    target = p[idx]
    if axis[idx]:
        limit = "target lies on the shoulder-yaw axis (singular, rho = 0)"
    elif reach[idx]:
        r = float(np.sqrt(g.l2 ** 2 + g.l3 ** 2 - 2 * g.l2 * g.l3 * s[idx]))
        limit = (f"out of reach: distance {r:.4f} m from the thigh joint is outside "
                 f"[{abs(g.l3 - g.l2):.4f}, {g.l2 + g.l3:.4f}] m")
    else:
        j = int(np.argmax(lim[idx]))
        name = _geometry.JOINT_TYPES[j]
        v = np.degrees(q[idx][j])
        limit = (f"needs {name} = {v:.3f} deg, outside the joint limits "
                 f"[{np.degrees(g.lower[j]):.3f}, {np.degrees(g.upper[j]):.3f}] deg")
    raise IKError(leg, target, limit, index=idx if p.ndim > 1 else (), count=int(bad.sum()))


def leg_ik(leg: str, p, geom=None, tol: float = LIMIT_TOL) -> np.ndarray:
    """Joint angles (..., 3) [rad] placing the foot tip of ``leg`` at ``p`` (..., 3) [m], chassis frame.

    Closed form, see the module docstring. Raises :class:`IKError` (naming the
    leg, the target and the limit broken) if any sample is out of reach or
    needs a joint outside ``[lower, upper]`` (``tol`` rad of round-off slack).
    """
    g = _geom(geom)
    i = _leg(leg)
    p = np.asarray(p, float)
    if p.shape[-1:] != (3,):
        raise ValueError(f"expected foot targets of shape (..., 3), got {p.shape}")
    q, s, rho = _ik_raw(g.hip[i], g.yaw0[i], p, g)
    _check(leg, p, q, s, rho, g, tol)
    return q


def legs_ik(p6, geom=None, tol: float = LIMIT_TOL) -> np.ndarray:
    """IK of all six legs: foot targets ``p6`` (..., 6, 3) [m] -> joints (..., 6, 3) [rad].

    Raises :class:`IKError` for the first failing (sample, leg), with
    ``index`` the full index into ``p6[..., 0]``.
    """
    g = _geom(geom)
    p6 = np.asarray(p6, float)
    if p6.shape[-2:] != (6, 3):
        raise ValueError(f"expected foot targets of shape (..., 6, 3), got {p6.shape}")
    q, s, rho = _ik_raw(g.hip, np.broadcast_to(g.yaw0, p6.shape[:-1]), p6, g)
    _check(np.asarray(_geometry.LEGS, dtype=object), p6, q, s, rho, g, tol)
    return q

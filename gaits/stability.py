"""Static stability: support polygon, centre-of-mass projection, signed static margin.

Pure numpy. Points are projected along gravity onto the ground plane. With a
level chassis (the gait's assumption) that is simply dropping z in the chassis
frame; for a tilted body pass ``R`` (chassis -> world rotation) and the
projection is taken along world -z.

Signed static stability margin ``m`` of a point ``c`` with respect to the
convex support polygon ``P`` of the stance feet:

* ``c`` inside ``P``: ``m = min_edges dist(c, edge line) > 0`` (distance to
  the nearest edge, the classical static stability margin);
* ``c`` outside or on ``P``: ``m = -dist(c, P) <= 0``.

With fewer than 3 stance feet (or all collinear) the "polygon" is a segment or
a point and ``m = -dist(c, hull) <= 0``; with none ``m = -inf``.
"""
from __future__ import annotations

import numpy as np

__all__ = ["project", "com_projection", "support_polygon", "polygon_margin",
           "static_margin", "static_margins"]


def project(points, R=None) -> np.ndarray:
    """Ground-plane projection (..., 2) of points (..., 3) given in the chassis frame.

    ``R`` (3, 3) or (..., 3, 3) rotates chassis vectors into a gravity-aligned
    frame (world). Without it the chassis is taken as level.
    """
    p = np.asarray(points, float)
    if R is not None:
        p = np.einsum("...ij,...j->...i", np.asarray(R, float), p)
    return p[..., :2]


def com_projection(com=(0.0, 0.0, 0.0), R=None) -> np.ndarray:
    """Projection (..., 2) of the centre of mass (chassis frame, (..., 3) or (..., 2)) on the ground."""
    c = np.asarray(com, float)
    if c.shape[-1] == 2:
        return c
    return project(c, R)


def support_polygon(xy, contact=None) -> np.ndarray:
    """Convex hull (M, 2) of the stance feet, counter-clockwise, no repeated vertex.

    ``xy`` (N, 2) (or (N, 3): z is dropped) foot positions, ``contact`` (N,)
    bool (default: all down). Andrew's monotone chain, robust to collinear and
    coincident points (then M < 3).
    """
    pts = np.asarray(xy, float)[:, :2]
    if contact is not None:
        pts = pts[np.asarray(contact, bool)]
    if len(pts) == 0:
        return pts.reshape(0, 2)
    pts = np.unique(pts, axis=0)  # sorted by x then y
    if len(pts) < 3:
        return pts

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower, upper = [], []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    for p in pts[::-1]:
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return np.array(lower[:-1] + upper[:-1])


def _seg_dist(c, a, b):
    ab = b - a
    L2 = np.einsum("...i,...i->...", ab, ab)
    t = np.where(L2 > 0, np.einsum("...i,...i->...", c - a, ab) / np.where(L2 > 0, L2, 1), 0.0)
    t = np.clip(t, 0.0, 1.0)
    d = c - (a + t[..., None] * ab)
    return np.hypot(d[..., 0], d[..., 1])


def polygon_margin(poly, c) -> float:
    """Signed margin of point ``c`` (2,) w.r.t. the convex CCW polygon ``poly`` (M, 2)."""
    poly = np.asarray(poly, float)
    c = np.asarray(c, float)
    M = len(poly)
    if M == 0:
        return -np.inf
    if M == 1:
        return -float(np.hypot(*(c - poly[0])))
    a, b = poly, np.roll(poly, -1, axis=0)
    if M == 2:
        return -float(_seg_dist(c, a[0], a[1]))
    e = b - a
    L = np.hypot(e[:, 0], e[:, 1])
    signed = (e[:, 0] * (c[1] - a[:, 1]) - e[:, 1] * (c[0] - a[:, 0])) / L  # > 0 left of edge = inside
    if np.all(signed > 0):
        return float(signed.min())
    return -float(_seg_dist(c, a, b).min())


def static_margin(feet, contact=None, com=(0.0, 0.0, 0.0), R=None) -> float:
    """Signed static stability margin [m] for one instant.

    ``feet`` (6, 3) chassis-frame foot positions, ``contact`` (6,) bool stance
    flags, ``com`` chassis-frame centre of mass, ``R`` optional chassis->world
    rotation. Positive inside the support polygon.
    """
    feet = np.asarray(feet, float)
    contact = np.ones(len(feet), bool) if contact is None else np.asarray(contact, bool)
    return float(static_margins(feet[None], contact[None], com, R)[0])


def static_margins(feet, contact, com=(0.0, 0.0, 0.0), R=None) -> np.ndarray:
    """Margins (K,) for a run: ``feet`` (K, 6, 3), ``contact`` (K, 6), ``com`` (3,) or (K, 3), ``R`` None/(3,3)/(K,3,3).

    Fully vectorised over samples (see :func:`_margins_vec`); agrees with
    :func:`polygon_margin` of :func:`support_polygon`.
    """
    feet = np.asarray(feet, float)
    contact = np.asarray(contact, bool)
    K = feet.shape[0]
    com = np.asarray(com, float)
    if com.shape[-1] == 2:
        xy = project(feet, None if R is None else np.broadcast_to(R, (K, 3, 3))[:, None])
        c = np.broadcast_to(com, (K, 2))
    elif R is None:
        xy, c = feet[..., :2], np.broadcast_to(com[..., :2], (K, 2))
    else:
        Rk = np.broadcast_to(np.asarray(R, float), (K, 3, 3))
        xy = np.einsum("kij,knj->kni", Rk, feet)[..., :2]
        c = np.einsum("kij,kj->ki", Rk, np.broadcast_to(com, (K, 3)))[:, :2]
    return _margins_vec(xy, contact, c)


def _margins_vec(xy, contact, c, eps: float = 1e-12) -> np.ndarray:
    """Vectorised signed margins: xy (K, N, 2), contact (K, N), c (K, 2).

    An ordered pair (i, j) of stance feet is a counter-clockwise hull edge
    when no other stance foot lies strictly to its right. The point is inside
    iff it lies strictly left of every hull edge; then the margin is the
    smallest edge-line distance, otherwise minus the smallest distance to an
    edge segment (or to the single foot).
    """
    K, N = contact.shape
    a = xy[:, :, None, :]            # (K, N, 1, 2) edge start i
    b = xy[:, None, :, :]            # (K, 1, N, 2) edge end j
    e = b - a                        # (K, N, N, 2)
    L = np.hypot(e[..., 0], e[..., 1])
    pair = contact[:, :, None] & contact[:, None, :] & (L > eps)
    rel = xy[:, None, None, :, :] - a[:, :, :, None, :]            # (K, N, N, N, 2) point k rel. to i
    cr = e[..., None, 0] * rel[..., 1] - e[..., None, 1] * rel[..., 0]  # (K, N, N, N)
    right = (cr < -eps * np.maximum(L[..., None], 1.0)) & contact[:, None, None, :]
    edge = pair & ~right.any(axis=-1)
    Ls = np.where(L > eps, L, 1.0)
    rc = c[:, None, None, :] - a
    signed = (e[..., 0] * rc[..., 1] - e[..., 1] * rc[..., 0]) / Ls
    t = np.clip((rc[..., 0] * e[..., 0] + rc[..., 1] * e[..., 1]) / Ls ** 2, 0.0, 1.0)
    dseg = np.hypot(rc[..., 0] - t * e[..., 0], rc[..., 1] - t * e[..., 1])
    has_edge = edge.any(axis=(1, 2))
    inside = has_edge & np.all(np.where(edge, signed > 0, True), axis=(1, 2))
    m_in = np.min(np.where(edge, signed, np.inf), axis=(1, 2))
    m_out = np.min(np.where(edge, dseg, np.inf), axis=(1, 2))
    dpt = np.min(np.where(contact, np.hypot(*(xy - c[:, None, :]).transpose(2, 0, 1)), np.inf), axis=1)
    return np.where(inside, m_in, -np.minimum(m_out, dpt))

"""Body posture on uneven ground: the stance feet's plane, attitude corrections, the up-slope shift.

Pure numpy. Frames: the chassis frame (x forward, y left, z up); small
rotations ``roll`` (about x, left side up positive) and ``pitch`` (about y,
nose down positive, as the ZYX Euler angles of the IMU).

* :func:`fit_plane` fits ``z = a + b x + c y`` through the stance feet;
  :func:`plane_attitude` is the roll and pitch of a body lying parallel to it.
* :func:`rigid_offsets`: moving the body up by ``dh`` and rotating it by
  ``(droll, dpitch)`` with the feet fixed on the ground moves each foot, seen
  from the chassis, by ``dz_i = -dh - droll y_i + dpitch x_i`` (first order),
  so one correction applied to every stance foot keeps them consistent.
* :func:`gravity_shift`: with the body tilted, the centre of mass (height
  ``h`` above the feet's plane) projects along gravity ``h g_xy / -g_z`` away
  from its level position, down-slope; shifting the feet by the same vector in
  the chassis frame (the body moves up-slope) restores the static margin,
  which :func:`comet_sim.gaits.stability.static_margins` computes with
  gravity projected onto the support polygon when given ``R``.
"""
from __future__ import annotations

import numpy as np

__all__ = ["fit_plane", "plane_attitude", "rigid_offsets", "gravity_in_body", "gravity_shift", "rotation_rp"]


def fit_plane(p, mask=None) -> np.ndarray:
    """Least-squares plane ``z = a + b x + c y`` (returns (a, b, c)) through points p (N, 3).

    ``mask`` (N,) selects the points (default all); with fewer than 3 selected
    (or collinear ones) the least-norm solution is returned (e.g. a level plane
    through their mean height)."""
    p = np.asarray(p, float)
    m = np.ones(len(p), bool) if mask is None else np.asarray(mask, bool)
    q = p[m]
    if len(q) == 0:
        return np.zeros(3)
    A = np.column_stack([np.ones(len(q)), q[:, 0] - q[:, 0].mean(), q[:, 1] - q[:, 1].mean()])
    sol = np.linalg.lstsq(A, q[:, 2], rcond=None)[0]
    a = sol[0] - sol[1] * q[:, 0].mean() - sol[2] * q[:, 1].mean()
    return np.array([a, sol[1], sol[2]])


def plane_attitude(b: float, c: float) -> tuple[float, float]:
    """(roll, pitch) [rad] of a body lying on the plane z = a + b x + c y (chassis-frame slopes)."""
    pitch = -float(np.arctan(b))
    roll = float(np.arctan(c * np.cos(pitch)))
    return roll, pitch


def rigid_offsets(xy, dh: float, droll: float, dpitch: float) -> np.ndarray:
    """Chassis-frame foot height changes (N,) when the body rises by dh and rotates by (droll, dpitch)."""
    xy = np.asarray(xy, float)
    return -dh - droll * xy[..., 1] + dpitch * xy[..., 0]


def rotation_rp(roll: float, pitch: float) -> np.ndarray:
    """Chassis -> level-frame rotation (3, 3) of roll and pitch (ZYX, no yaw)."""
    cr, sr, cp, sp = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch)
    return np.array([[cp, sp * sr, sp * cr], [0.0, cr, -sr], [-sp, cp * sr, cp * cr]])


def gravity_in_body(roll: float, pitch: float) -> np.ndarray:
    """Unit gravity direction (3,) in the chassis frame."""
    return rotation_rp(roll, pitch).T @ np.array([0.0, 0.0, -1.0])


def gravity_shift(roll: float, pitch: float, height: float) -> np.ndarray:
    """Chassis-frame displacement (2,) of the CoM's gravity projection on the feet's plane,
    for a CoM ``height`` [m] above it: the feet shift by it to keep the static margin."""
    g = gravity_in_body(roll, pitch)
    return height * g[:2] / max(-g[2], 1e-6)

"""Heading hold: a yaw loop from the IMU that trims the gait's yaw rate so a straight walk stays straight.

Pure numpy. The yaw error ``e = wrap(psi - psi_ref)`` (IMU yaw against the
gait's planned heading) drives a PI law with a rate limit::

    omega_c = -clip(kp e + ki int e dt, -omega_max, omega_max)

and the integral stops growing while the output is saturated (anti-windup).
``omega_c`` [rad/s] is added to the gait's yaw rate by the walk task. With
``kp = ki = 0`` (or the hold switched off) the walk is the paper's open-loop one.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["rpy_from_quat", "yaw_from_quat", "wrap_angle", "HeadingHold"]


def rpy_from_quat(q) -> tuple[float, float, float]:
    r"""Roll, pitch, yaw [rad], the ZYX Euler angles of a unit wxyz quaternion q (4,).

    .. math:: \phi = \operatorname{atan2}(2(wx + yz), 1 - 2(x^2 + y^2)), \quad
              \theta = \arcsin(2(wy - zx)), \quad
              \psi = \operatorname{atan2}(2(wz + xy), 1 - 2(y^2 + z^2))

    (the arcsine's argument clipped to [-1, 1]). Scalar ``math`` on purpose: every user of
    the body's angles (the plant, the batch's logs, the posture and heading loops) gets the
    same doubles, which numpy's vectorised arctan2 does not guarantee.
    """
    w, x, y, z = (float(v) for v in q)
    return (math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y)),
            math.asin(min(1.0, max(-1.0, 2 * (w * y - z * x)))),
            math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))


def yaw_from_quat(q) -> float:
    """Yaw [rad] (ZYX Euler) of a wxyz quaternion (:func:`rpy_from_quat`)."""
    return rpy_from_quat(q)[2]


def wrap_angle(a: float) -> float:
    """Angle wrapped to (-pi, pi]."""
    return math.atan2(math.sin(a), math.cos(a))


@dataclass
class HeadingHold:
    """PI yaw loop with anti-windup; gains in 1/s and 1/s^2, ``omega_max`` [rad/s]."""
    kp: float = 0.15
    ki: float = 0.005
    omega_max: float = 0.02
    integral: float = 0.0

    def reset(self) -> None:
        self.integral = 0.0

    def step(self, yaw_error: float, dt: float) -> float:
        """Yaw-rate correction [rad/s] for a yaw error [rad] held over dt [s]."""
        e = wrap_angle(yaw_error)
        raw = self.kp * e + self.ki * (self.integral + e * dt)
        if abs(raw) < self.omega_max or np.sign(e) != np.sign(raw):
            self.integral += e * dt
        return -float(np.clip(self.kp * e + self.ki * self.integral, -self.omega_max, self.omega_max))

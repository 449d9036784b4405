"""Why a walk stops early: the checks after each control period, with their causes.

In this order, the first that holds ends the scenario (time in the cause, s):

* ``diverged``: a non-finite sensor reading or valve command (checked before
  the period), a non-finite state or a MuJoCo warning (after it);
* ``fell``: body roll or pitch beyond ``fall_angle_deg``, the body more than
  ``fall_drop_m`` below its standing height, or the chassis on the ground
  (on shaped terrain, roll, pitch and height relative to the ground plane
  under the robot);
* the scenario task's own ``get_termination`` (:mod:`comet_sim.sim.tasks`);
* ``interrupted``: SIGINT, SIGTERM or SIGHUP (:mod:`comet_sim.base.signals`),
  checked once per period.
"""
from __future__ import annotations

import math

import numpy as np

from comet_sim.base.constants import JOINT_NAMES


def sensor_cause(y: np.ndarray, tk: float) -> str | None:
    """``diverged`` cause for non-finite readings y (18,) at tick time tk [s], else None."""
    if not np.all(np.isfinite(y)):
        return f"non-finite sensor reading at t={tk:.2f} s"
    return None


def command_cause(u: np.ndarray, tk: float) -> str | None:
    """``diverged`` cause for a non-finite valve command u (18,) (e.g. absurd gains), else None."""
    if not math.isfinite(float(np.sum(u))):
        j = int(np.flatnonzero(~np.isfinite(u))[0])
        return f"non-finite valve command of {JOINT_NAMES[j]} at t={tk:.2f} s"
    return None


def needs_exact_check(qpos, qvel, rpy, z, fall, z0, drop_limit) -> np.ndarray:
    """(M,) bool: the scenarios of a batch whose :meth:`Termination.after_period` may stop them,
    from their staged state: a non-finite qpos/qvel sum, roll or pitch beyond ``fall`` [rad],
    or a sag ``z0 - z`` beyond ``drop_limit`` [m] (the same comparisons on the same doubles, so
    an unflagged scenario passes those checks; warnings and chassis contact are tested apart)."""
    s = qpos.sum(axis=1) + qvel.sum(axis=1)
    fell = (np.abs(rpy[:, :2]) > fall[:, None]).any(axis=1)
    return ~np.isfinite(s) | fell | (z0 - z > drop_limit)


def chassis_may_touch(z, rz, half, top) -> np.ndarray:
    """(M,) bool: the scenarios whose chassis box may touch the ground, from its centre height
    ``z`` (M,) [m], the z row ``rz`` (M, 3) of its world rotation, its half sizes ``half`` (M, 3)
    [m] and the bound ``top`` (M,) [m] of :meth:`~comet_sim.plants.comet3.Comet3.chassis_ground_bound`:
    the lowest corner ``z - sum_j |rz_j| half_j`` at or below ``top`` + 0.1 mm. A False is
    certain (no contact); a True asks the contact list."""
    return z - (np.abs(rz) * half).sum(axis=1) <= top + 1e-4


class Termination:
    """The after-period checks of one scenario (see the module doc).

    ``rpy`` [rad] is the body roll, pitch, yaw after the last period (the loop logs it on
    the next tick); ``z0`` [m] the standing chassis height.
    """

    def __init__(self, cfg, robot):
        self.cfg = cfg
        self.fall = math.radians(cfg.fall_angle_deg)
        self.z0 = robot.chassis_pos()[2]
        self.rpy = robot.roll_pitch_yaw()
        # on shaped terrain (slopes, stairs...) the attitude and sag limits are taken relative
        # to the ground plane under the robot (comet_sim.plants.terrain.Terrain.ground_pose)
        ground = getattr(robot, "terrain", None)
        self.ground = ground if ground is not None and ground.adaptive else None
        if self.ground is not None:
            x, y, _ = robot.chassis_pos()
            self.h0 = self.ground.ground_pose(x, y, self.rpy[2])[2]

    def after_period(self, robot) -> tuple[str, str] | None:
        """(status, cause) if the scenario must stop after this period, else None."""
        cause = robot.diverged()
        if cause:
            return "diverged", f"{cause} at t={robot.time:.2f} s"
        rpy = self.rpy = robot.roll_pitch_yaw()
        roll, pitch = rpy[0], rpy[1]
        if self.ground is not None:
            x, y, _ = robot.d.xpos[robot.chassis_id]
            g_roll, g_pitch, g_h = self.ground.ground_pose(x, y, rpy[2])
            roll, pitch = roll - g_roll, pitch - g_pitch
        fall, cfg = self.fall, self.cfg
        if abs(roll) > fall or abs(pitch) > fall:
            return "fell", (f"body {'roll' if abs(roll) > abs(pitch) else 'pitch'} "
                            f"{math.degrees(max(abs(roll), abs(pitch))):.1f} deg beyond "
                            f"{cfg.fall_angle_deg:g} deg at t={robot.time:.2f} s")
        drop = self.z0 - robot.d.xpos[robot.chassis_id, 2]
        if self.ground is not None:
            drop += g_h - self.h0
        if drop > cfg.fall_drop_m:
            return "fell", (f"body sagged {drop:.2f} m below its standing height "
                            f"(limit {cfg.fall_drop_m:g} m) at t={robot.time:.2f} s")
        if robot.chassis_touches_ground():
            return "fell", f"chassis touched the ground at t={robot.time:.2f} s"
        return None


def interrupted_cause(name: str, t: float) -> str:
    """The ``interrupted`` cause for signal ``name`` at simulated time t [s]."""
    return f"interrupted by {name} at t={t:.2f} s"

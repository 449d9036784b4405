"""The per-tick logs of one scenario: preallocated arrays, one row written per control tick.

:class:`Recorder` holds what :class:`~comet_sim.sim.walk.WalkResult` returns
(joint angles rad, sensor readings in sensor units, valve commands in
[-1, 1], body pose m / rad / quaternion wxyz, feet m, foot forces N, actuator
velocities m/s or rad/s, the full qpos, the adapted table's norm and, for a
fuzzy controller with 18 x 49 tables, the strongest rule per joint and the
windowed mean rule firing). At the default 60 s walk it is about 2 MB.
"""
from __future__ import annotations

import math

import numpy as np

FUZZY_WINDOWS = 400     # at most this many rule-firing samples per run (mean over each window of ticks)


def theta_norm(ctrl) -> float:
    """max over joints of |theta_j| (0 for controllers without a theta table)."""
    th = getattr(ctrl, "theta", None)
    return math.sqrt(float(np.einsum("ij,ij->i", th, th).max())) if th is not None else 0.0


def fuzzy_state(ctrl):
    """(theta, xi) of a fuzzy controller with 18 x 49 tables, or None (pid, mbc, ...)."""
    th, xi = getattr(ctrl, "theta", None), getattr(ctrl, "xi", None)
    if th is None or xi is None or np.shape(th) != (18, 49) or np.shape(xi) != (18, 49):
        return None
    return th, xi


def per_type(x: np.ndarray) -> np.ndarray:
    """(18, r) -> (3, r): the mean over the six legs of each joint type."""
    return x.reshape(6, 3, -1).mean(axis=0)          # joints are leg-major: L1_shoulder, L1_thigh, ...


class Recorder:
    """Row k of every log, written by :meth:`log` before the period k is simulated."""

    def __init__(self, K: int, nq: int, ctrl, t: np.ndarray):
        arr = lambda *s: np.zeros((K,) + s)
        self.q_ref, self.q, self.y_ref, self.y, self.u, self.u_hyd = (arr(18) for _ in range(6))
        self.rpy, self.xyz, self.quat = arr(3), arr(3), arr(4)
        self.com, self.feet, self.foot_force = arr(3), arr(6, 3), arr(6)
        self.qpos, self.theta_norm = arr(nq), arr()
        self.act_vel = arr(18)
        self.has_xi = np.shape(getattr(ctrl, "xi", None)) == (18, 49)
        self.rule_top, self.rule_top_xi = (np.zeros((K, 18), np.int16), arr(18)) if self.has_xi else (None, None)
        self.t = t
        self.n = 0
        fz = fuzzy_state(ctrl)
        self.fuzzy = fz is not None
        if self.fuzzy:
            self.fz_stride = max(1, -(-K // FUZZY_WINDOWS))
            self.fz_theta0 = np.array(fz[0], dtype=float)
            self.fz_acc, self.fz_cnt, self.fz_rows, self.fz_t = np.zeros((3, 49)), 0, [], []

    def log(self, k: int, robot, ctrl, q_ref, r0, y, u, u_hyd, rpy, foot_force) -> None:
        """Log tick k: the state before its period, the readings, references and commands."""
        d, cid = robot.d, robot.chassis_id
        self.q_ref[k], self.q[k], self.y_ref[k], self.y[k] = q_ref, robot.joint_angles(), r0, y
        self.u[k], self.u_hyd[k] = u, u_hyd
        self.rpy[k] = rpy
        self.xyz[k], self.quat[k] = d.xpos[cid], d.xquat[cid]
        self.feet[k] = robot.foot_positions()
        self.foot_force[k] = foot_force
        self.com[k] = d.subtree_com[cid]
        self.act_vel[k] = d.actuator_velocity[robot.act_id]
        if self.has_xi:
            xi = np.asarray(ctrl.xi)
            self.rule_top[k], self.rule_top_xi[k] = xi.argmax(axis=1), xi.max(axis=1)
        self.qpos[k] = d.qpos
        self.theta_norm[k] = theta_norm(ctrl)
        self.n = k + 1
        if self.fuzzy:
            self.fz_acc += per_type(np.asarray(ctrl.xi, dtype=float))
            self.fz_cnt += 1
            if self.fz_cnt == self.fz_stride:
                self.fz_rows.append(self.fz_acc / self.fz_cnt)
                self.fz_t.append(self.t[k + 1 - self.fz_cnt])
                self.fz_acc, self.fz_cnt = np.zeros((3, 49)), 0

    def fuzzy_views(self, ctrl) -> dict:
        """The WalkResult fields of the fuzzy views (empty for other controllers)."""
        if not self.fuzzy:
            return {}
        n = self.n
        if self.fz_cnt:
            self.fz_rows.append(self.fz_acc / self.fz_cnt)
            self.fz_t.append(self.t[n - self.fz_cnt])
        return dict(fuzzy_theta_start=self.fz_theta0, fuzzy_theta_end=np.array(ctrl.theta, dtype=float),
                    fuzzy_xi=np.array(self.fz_rows).reshape(-1, 3, 49), fuzzy_xi_t=np.array(self.fz_t, dtype=float),
                    fuzzy_stride=self.fz_stride)

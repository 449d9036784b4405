"""The per-tick logs of a batch of scenarios: preallocated arrays, one assignment per log per tick.

:class:`BatchRecorder` holds, for N scenarios in lock step, what each
:class:`~comet_sim.sim.walk.WalkResult` returns: joint angles rad, sensor
readings in sensor units, valve commands in [-1, 1], body pose m / rad /
quaternion wxyz, feet m, foot forces N, actuator velocities m/s or rad/s, the
full qpos, the adapted table's norm and, for a fuzzy controller with 18 x 49
tables, the strongest rule per joint and the windowed mean rule firing.

The MuJoCo state of every scenario is copied once per tick into one row of a
staging array (:class:`~comet_sim.sim.batch.StateGather`, ``stage_width``
columns); the recorder stores the staging rows of all scenarios with one
assignment (``state[:, k] = stage``) and the loop's (N, 18) arrays likewise, so
its cost per tick does not grow with per-scenario Python. :meth:`result_fields`
cuts scenario i's arrays to its n ticks as views (the logs are scenario-major, so
nothing is copied at the end: a result keeps its batch's logs alive). The references
of a scenario whose task is the plain precomputed walk are not logged per tick:
they are read-only views of its reference arrays. At the default 60 s walk the
logs are about 1.6 MB per scenario.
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


def per_type_batch(x: np.ndarray, m: int) -> np.ndarray:
    """(m * 18, r) -> (m, 3, r): :func:`per_type` of each of m scenarios' 18 rows (the same numbers)."""
    return x.reshape(m, 6, 3, -1).mean(axis=1)


class BatchRecorder:
    """Row k of every log of N scenarios, written by the loop before period k is simulated.

    ``Ks``: ticks per scenario; ``layout``: the staging columns (name -> slice, from
    :class:`~comet_sim.sim.batch.StateGather`); ``ctrls``: the scenarios' controllers (after
    construction, before reset); ``times``: each scenario's (K,) tick times; ``log_refs``:
    per scenario, True where its references must be logged per tick (a task other than the
    precomputed walk).
    """

    def __init__(self, Ks, layout: dict, width: int, ctrls, times, log_refs):
        N, K = len(Ks), max(Ks) if len(Ks) else 0
        self.N, self.K, self.Ks = N, K, list(Ks)
        self.layout = layout
        # scenario-major (N, K, ...): scenario i's logs are the views [i, :n], nothing copied at the end
        self.state = np.zeros((N, K, width))            # the staging rows: q, pose, feet, forces, qpos ...
        self.y, self.u, self.u_hyd = (np.zeros((N, K, 18)) for _ in range(3))
        self.rpy = np.zeros((N, K, 3))
        self.theta_norm = np.zeros((N, K))
        self.any_refs = any(log_refs)
        self.q_ref = np.zeros((N, K, 18)) if self.any_refs else None
        self.y_ref = np.zeros((N, K, 18)) if self.any_refs else None
        self.has_xi = [np.shape(getattr(c, "xi", None)) == (18, 49) for c in ctrls]
        any_xi = any(self.has_xi)
        self.rule_top = np.zeros((N, K, 18), np.int16) if any_xi else None
        self.rule_top_xi = np.zeros((N, K, 18)) if any_xi else None
        self.t = list(times)
        self.n = np.zeros(N, dtype=np.intp)
        fz = [fuzzy_state(c) for c in ctrls]
        self.fuzzy = [f is not None for f in fz]
        self.fz_stride = np.array([max(1, -(-k // FUZZY_WINDOWS)) for k in Ks], dtype=np.intp)
        self.fz_theta0 = [None if f is None else np.array(f[0], dtype=float) for f in fz]
        self.is_fuzzy = np.array(self.fuzzy, dtype=bool)
        self.fz_acc = np.zeros((N, 3, 49)) if any(self.fuzzy) else None
        self.fz_tick = np.zeros((N, 3, 49)) if any(self.fuzzy) else None     # this tick's per-type firing
        self.fz_cnt = np.zeros(N, dtype=np.intp)
        n_win = int(max((-(-k // int(st)) for k, st in zip(Ks, self.fz_stride)), default=0)) + 1
        any_fz = any(self.fuzzy)
        self.fz_rows = np.zeros((N, n_win, 3, 49)) if any_fz else None    # the windows' mean firing
        self.fz_t = np.zeros((N, n_win)) if any_fz else None              # their start times [s]
        self.fz_w = np.zeros(N, dtype=np.intp)                            # windows closed so far
        self.tt = np.zeros((K, N))                                        # tick times
        for i, t in enumerate(self.t):
            self.tt[:Ks[i], i] = t[:Ks[i]]

    def log(self, k: int, stage, Y, U, UH, RPY) -> None:
        """The tick's state rows and (N, 18) arrays of all scenarios (rows of stopped ones are unused)."""
        self.state[:, k] = stage
        self.y[:, k], self.u[:, k], self.u_hyd[:, k], self.rpy[:, k] = Y, U, UH, RPY

    def log_refs(self, k: int, i: int, q_ref, r0) -> None:
        """Scenario i's references of tick k (tasks other than the precomputed walk)."""
        self.q_ref[i, k], self.y_ref[i, k] = q_ref, r0

    def log_controller(self, k: int, idx, ctrl, m: int) -> None:
        """The controller logs of tick k of scenarios ``idx`` (m of them, in the order of the joint
        blocks of ``ctrl``: one stacked controller, or one scenario's own)."""
        th = getattr(ctrl, "theta", None)
        if th is not None:
            self.theta_norm[idx, k] = np.sqrt(np.einsum("ij,ij->i", th, th).reshape(m, -1).max(axis=1))
        if not self.has_xi[idx[0]]:
            return
        xi = np.asarray(ctrl.xi)
        self.rule_top[idx, k] = xi.argmax(axis=1).reshape(m, 18)
        self.rule_top_xi[idx, k] = xi.max(axis=1).reshape(m, 18)
        if self.fuzzy[idx[0]]:
            self.fz_tick[idx] = per_type_batch(np.asarray(xi, dtype=float), m)

    def accumulate_fuzzy(self, k: int, idx) -> None:
        """Add tick k's rule firing of the scenarios ``idx`` that logged it to their windows."""
        if self.fz_acc is None:
            return
        idx = idx[self.is_fuzzy[idx]]
        if not len(idx):
            return
        acc, cnt = self.fz_acc, self.fz_cnt
        acc[idx] += self.fz_tick[idx]
        cnt[idx] += 1
        full = idx[cnt[idx] == self.fz_stride[idx]]
        if len(full):
            w = self.fz_w[full]
            self.fz_rows[full, w] = acc[full] / cnt[full][:, None, None]
            self.fz_t[full, w] = self.tt[k + 1 - cnt[full], full]
            acc[full] = 0.0
            cnt[full] = 0
            self.fz_w[full] += 1

    def result_fields(self, i: int, ref_views=None, nq: int | None = None) -> dict:
        """Scenario i's WalkResult arrays, cut to its n ticks: views of the batch's logs (the
        per-tick fields of the staged state are column slices, rows of stride ``width``).
        ``ref_views``: (q_ref, y_ref) arrays of its precomputed references, or None (logged);
        ``nq``: its qpos size where the staging rows are wider (scenarios of different models)."""
        n = int(self.n[i])
        L, st = self.layout, self.state[i, :n]
        col = lambda name, shape=None: st[:, L[name]].reshape((n,) + (shape or (st[:, L[name]].shape[1],)))
        if ref_views is None:
            q_ref, y_ref = self.q_ref[i, :n], self.y_ref[i, :n]
        else:
            q_ref, y_ref = (v[:n] for v in ref_views)
        cut = lambda a: None if a is None else a[i, :n]
        return dict(t=self.t[i][:n], q_ref=q_ref, q=col("q"), y_ref=y_ref, y=cut(self.y), u=cut(self.u),
                    u_hyd=cut(self.u_hyd), rpy=cut(self.rpy), xyz=col("xyz"), quat=col("quat"),
                    act_vel=col("act_vel"), feet=col("feet", (6, 3)), foot_force=col("foot_force"),
                    com=col("com"), qpos=col("qpos") if nq is None else col("qpos")[:, :nq], theta_norm=cut(self.theta_norm),
                    rule_top=cut(self.rule_top) if self.has_xi[i] else None,
                    rule_top_xi=cut(self.rule_top_xi) if self.has_xi[i] else None)

    def fuzzy_views(self, i: int, ctrl) -> dict:
        """Scenario i's WalkResult fields of the fuzzy views (empty for other controllers)."""
        if not self.fuzzy[i]:
            return {}
        n, cnt, w = int(self.n[i]), int(self.fz_cnt[i]), int(self.fz_w[i])
        if cnt:
            self.fz_rows[i, w] = self.fz_acc[i] / cnt
            self.fz_t[i, w] = self.t[i][n - cnt]
            w += 1
        return dict(fuzzy_theta_start=self.fz_theta0[i], fuzzy_theta_end=np.array(ctrl.theta, dtype=float),
                    fuzzy_xi=self.fz_rows[i, :w], fuzzy_xi_t=self.fz_t[i, :w],
                    fuzzy_stride=int(self.fz_stride[i]))

"""The metrics of a walking run (``metrics.json``), computed from its :class:`~comet_sim.sim.walk.WalkResult`.

Angles in degrees, lengths in m (cylinder tracking in mm, named ``_mm``), speeds
in m/s, times in s. Tracking RMS is taken after the first gait cycle; the
second-half, per-minute and drift views show whether tracking degrades.
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from comet_sim.base.constants import CONTROL_PERIOD, JOINT_NAMES, JOINT_TYPE_INDEX, JOINT_TYPES

if TYPE_CHECKING:
    from comet_sim.sim.walk import WalkResult

__all__ = ["compute_metrics", "window_rms"]


def _rms_peak(x: np.ndarray) -> dict:
    if x.size == 0:
        return {"rms": None, "peak": None}
    return {"rms": float(np.sqrt(np.mean(x ** 2))), "peak": float(np.max(np.abs(x)))}


def window_rms(res: WalkResult, t0: float, t1: float) -> dict:
    """Joint-angle tracking RMS [deg] per joint type over ``t0 <= t < t1`` (None: no sample)."""
    m = (res.t >= t0 - 1e-9) & (res.t < t1 - 1e-9)
    err = np.rad2deg(res.q[m] - res.q_ref[m])
    return {name: (float(np.sqrt(np.mean(err[:, JOINT_TYPE_INDEX == i] ** 2))) if err.size else None)
            for i, name in enumerate(JOINT_TYPES)}


def _by_minute(res: WalkResult) -> dict:
    """Tracking RMS [deg] per joint type in each complete minute of simulated time."""
    n = int(math.floor((res.t[-1] + CONTROL_PERIOD + 1e-9) / 60.0)) if res.n else 0
    rows = [window_rms(res, 60.0 * i, 60.0 * (i + 1)) for i in range(n)]
    return {name: [r[name] for r in rows] for name in JOINT_TYPES}


def _drift_ratio(res: WalkResult) -> dict | None:
    """Last minute's tracking RMS over the second minute's, per joint type (runs of >= 3 minutes;
    the first minute holds the start), None otherwise: > 1 means tracking degraded."""
    per = _by_minute(res)
    if len(per["shoulder"]) < 3:
        return None
    return {name: (v[-1] / v[1] if v[1] else None) for name, v in per.items()}


def compute_metrics(res: WalkResult) -> dict:
    """metrics.json content of a run (wall-clock values only under the ``wall`` key)."""
    cfg = res.cfg
    spec = cfg.controller_spec()
    t = res.t
    sim_time = float(t[-1] + CONTROL_PERIOD) if res.n else 0.0
    win = t >= res.gait_start + res.gait_period           # after the first gait cycle
    if not np.any(win):
        win = np.ones_like(t, bool)
    err = np.rad2deg(res.q - res.q_ref)[win]
    erry = (res.y - res.y_ref)[win] * 1000.0
    jt = {name: JOINT_TYPE_INDEX == i for i, name in enumerate(JOINT_TYPES)}
    rms = lambda e: float(np.sqrt(np.mean(e ** 2))) if e.size else None
    heading = -1.0 if cfg.direction == "backward" else 1.0
    yaw0 = res.rpy[0, 2] if res.n else 0.0
    d = res.xyz - res.xyz[0] if res.n else np.zeros((1, 3))
    c, s = math.cos(yaw0), math.sin(yaw0)
    along = heading * (d[:, 0] * c + d[:, 1] * s)
    lateral = -d[:, 0] * s + d[:, 1] * c
    speed_win = t >= res.gait_start + 6.0 + res.gait_period   # after the start ramp and one cycle
    if np.sum(speed_win) > 2:
        i0 = np.argmax(speed_win)
        mean_speed = float((along[-1] - along[i0]) / (t[-1] - t[i0]))
    else:
        mean_speed = None
    rpy_deg = np.rad2deg(res.rpy[win]) if res.n else np.zeros((0, 3))
    return {
        "controller": cfg.controller,
        "controller_name": spec.name,
        "family": spec.family,
        "controller_lookahead": int(spec.level) if spec.level.isdigit() else spec.level,   # 0, 1, ... or "d"
        "status": res.status,
        "fell": res.status == "fell",
        "diverged": res.status == "diverged",
        "interrupted": res.status == "interrupted",
        "cause": res.cause,
        "sim_time_s": sim_time,
        "distance_m": float(along[-1]) if res.n else 0.0,
        "mean_speed_mps": mean_speed,
        "commanded_speed_mps": cfg.speed,
        "lateral_drift_m": float(lateral[-1]) if res.n else 0.0,
        "yaw_drift_deg": float(np.rad2deg(res.rpy[-1, 2] - yaw0)) if res.n else 0.0,
        "roll_deg": _rms_peak(rpy_deg[:, 0]),
        "pitch_deg": _rms_peak(rpy_deg[:, 1]),
        "min_margin_m": float(np.min(res.margin)) if res.n else None,
        "tracking_rms_deg": {k: rms(err[:, m]) for k, m in jt.items()},
        "tracking_rms_mm": {k: rms(erry[:, jt[k]]) for k in ("thigh", "shank")},
        "joints": {name: {"rms_deg": rms(err[:, i]),
                          "peak_deg": float(np.max(np.abs(err[:, i]))) if err.size else None}
                   for i, name in enumerate(JOINT_NAMES)},
        "theta_norm_max": float(np.max(res.theta_norm)) if res.n else 0.0,
        "tracking_rms_deg_second_half": window_rms(res, 0.5 * cfg.duration, math.inf),
        "tracking_rms_deg_by_minute": _by_minute(res),
        "drift_ratio": _drift_ratio(res),
        "gait_period_s": float(res.gait_period),
        "gait_start_s": float(res.gait_start),
        "faults": res.fault_times,
        "scenario": cfg.to_dict(),
        "wall": {"wall_time_s": res.wall_time_s,
                 "realtime_factor": sim_time / res.wall_time_s if res.wall_time_s > 0 else None},
    }

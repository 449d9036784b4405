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
from comet_sim.base.config import ConfigError, field_units

if TYPE_CHECKING:
    from comet_sim.sim.walk import WalkResult

__all__ = ["compute_metrics", "terrain_metrics", "lateral_drift_split", "window_rms"]


def _after_first_cycle(res: WalkResult) -> np.ndarray:
    """The ticks the tracking and attitude metrics use: after the first gait cycle
    (every tick for a run shorter than that)."""
    win = res.t >= res.gait_start + res.gait_period
    return win if np.any(win) else np.ones_like(res.t, bool)


def _rms_peak(x: np.ndarray, end: float | None = None) -> dict:
    """RMS and peak of |x| over the ticks; ``end``, the value that stopped a run, counts in the peak."""
    if x.size == 0:
        return {"rms": None, "peak": None}
    peak = float(np.max(np.abs(x)))
    return {"rms": float(np.sqrt(np.mean(x ** 2))), "peak": peak if end is None else max(peak, abs(float(end)))}


def with_end(res: WalkResult) -> tuple[np.ndarray, np.ndarray, float]:
    """(xyz (m, 3), rpy (m, 3), t_last [s]): the body's ticks, and for a run stopped after a period
    (``res.end``: it fell, was interrupted) the state that stopped it appended, so that its travel,
    drifts and peaks are those of the state that its cause names."""
    if res.end is None or not res.n:
        return res.xyz, res.rpy, (float(res.t[-1]) if res.n else 0.0)
    return (np.vstack([res.xyz, res.end["xyz"]]), np.vstack([res.rpy, res.end["rpy"]]), float(res.end["t"]))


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


def _total_mass(payload_kg: float) -> float:
    """Robot mass [kg] from the MJCF's inertials, plus the payload."""
    import xml.etree.ElementTree as ET
    from comet_sim import models
    root = ET.parse(str(models.path("comet3/comet3.xml"))).getroot()
    return float(sum(float(i.get("mass")) for i in root.iter("inertial"))) + float(payload_kg)


def _stats(x) -> dict:
    x = np.abs(np.asarray(x, float))
    if x.size == 0:
        return {"median": None, "p90": None, "max": None, "n": 0}
    return {"median": float(np.median(x)), "p90": float(np.quantile(x, 0.9)), "max": float(x.max()),
            "n": int(x.size)}


def lateral_drift_split(xyz, feet, loaded, yaw0: float) -> dict:
    r"""The body's sideways travel [m] split by where it comes from.

    Across the start heading :math:`\psi_0` (unit vector :math:`n = (-\sin\psi_0, \cos\psi_0)`),
    each tick's body displacement :math:`\Delta b_k = n \cdot \Delta x_k` is, where some feet
    are loaded on both ticks (set :math:`L_k`),

    .. math:: \Delta b_k = \underbrace{\tfrac{1}{|L_k|} \textstyle\sum_{i \in L_k} n \cdot \Delta p_{i,k}}_{\text{slide}}
              + \underbrace{\Big(\Delta b_k - \tfrac{1}{|L_k|} \textstyle\sum_{i \in L_k} n \cdot \Delta p_{i,k}\Big)}_{\text{stepping}}

    with :math:`p_i` the foot positions: the loaded feet's mean sideways slide, and the body's
    motion against those feet (what leg odometry from the joint sensors sees). Ticks with no foot
    loaded on both go to ``unloaded``. The three sum to the lateral drift.

    xyz: (n, 3) body positions [m]; feet: (n, 6, 3) [m]; loaded: (n, 6) bool; yaw0 [rad].
    """
    nl = np.array([-math.sin(yaw0), math.cos(yaw0)])
    b = np.asarray(xyz)[:, :2] @ nl
    f = np.asarray(feet)[..., :2] @ nl
    both = loaded[1:] & loaded[:-1]
    w = both.sum(axis=1)
    has = w > 0
    db = np.diff(b)
    slide = np.where(has, np.where(both, np.diff(f, axis=0), 0.0).sum(axis=1) / np.maximum(w, 1), 0.0)
    return {"slide": float(slide.sum()), "stepping": float((db - slide)[has].sum()),
            "unloaded": float(db[~has].sum())}


def supply_pressure_mpa(res: WalkResult) -> np.ndarray:
    """The supply pressure [MPa] at each tick: the scenario's, then each ``pressure_drop``
    fault's value from the tick it was applied at."""
    p = np.full(res.n, float(res.cfg.supply_pressure))
    for f in sorted(res.fault_times, key=lambda f: f["t"]):
        if f["kind"] == "pressure_drop":
            p[res.t[:res.n] >= f["t"] - 1e-9] = float(f["value"])
    return p


def terrain_metrics(res: WalkResult) -> dict:
    """The terrain and energy metrics of a run (keys added beside the tracking metrics).

    * ``progress_m``: travel along the course: the displacement from the start to the end
      position projected on the commanded displacement's direction (the start heading on a
      straight walk, the planned chord on a turning one), up or down; ``progress_ratio``: over
      the commanded travel (the length of the gait's planned body displacement over the same
      time); ``height_gained_m``;
    * ``attitude_error_deg``: body roll and pitch (IMU) against the commanded attitude (the
      ground plane under the robot when the body follows the feet's plane, else level),
      RMS and peak after the first gait cycle;
    * ``foot_slip_m``: horizontal travel of the feet while loaded (touch force > 50 N on two
      consecutive ticks), summed over the legs, and its largest per-leg value;
    * ``lateral_drift_split_m``: the lateral drift split into the loaded feet's own sideways
      slide and the body's stepping against them (:func:`lateral_drift_split`);
    * ``hydraulic_power_w``: supply pressure (after any ``pressure_drop`` fault) x total flow (each cylinder's working area,
      cap side extending and rod side retracting, times its speed, and the shoulder motors'
      displacement times their rate), mean and peak; ``hydraulic_energy_j``;
      ``cost_of_transport``: energy / (mass x g x progress);
    * ``touchdown_height_error_m``: each landing's foothold height (the sensed foot) against
      the true ground under the foot; ``touchdown_prediction_error_m``: the swing's predicted
      touch-down height against it (blind: the stance feet's plane; map: the map);
    * ``gait_hold_s``: time the gait held while a leg searched for ground; ``legs_without_ground``;
    * ``speed_hold_extra_mps``: the speed hold's extra stroke speed (mean, peak) [m/s] and
      ``travel_lag_end_m``: the commanded travel less the leg odometry's, at the end [m].
    """
    cfg = res.cfg
    n = res.n
    out: dict = {}
    if n == 0:
        return out
    t = res.t
    yaw0 = res.rpy[0, 2]
    xyz_e, rpy_e, t_last = with_end(res)
    d = xyz_e - res.xyz[0]
    from comet_sim.gaits.gait import GaitPlan
    plan = GaitPlan(cfg.gait_config(), duration=t_last + CONTROL_PERIOD, start_time=res.gait_start)
    px, py = (float(v) for v in plan.body_pose(t_last)[:2])
    cmd = math.hypot(px, py)
    # the commanded displacement's direction (the start heading on a straight walk; a turning
    # walk's chord), so that the travel and the command are measured along the same line
    ux, uy = (px / cmd, py / cmd) if cmd > 1e-6 else (-1.0 if cfg.direction == "backward" else 1.0, 0.0)
    c0, s0 = math.cos(yaw0), math.sin(yaw0)
    along = d[:, 0] * (ux * c0 - uy * s0) + d[:, 1] * (ux * s0 + uy * c0)
    prog = float(math.copysign(math.hypot(along[-1], d[-1, 2]), along[-1]))     # along the course's chord
    out["progress_m"] = prog
    out["commanded_progress_m"] = cmd
    out["progress_ratio"] = float(prog / cmd) if cmd > 1e-9 else None
    out["height_gained_m"] = float(d[-1, 2])
    sim_min = (float(t[-1]) + CONTROL_PERIOD) / 60.0
    out["yaw_drift_deg_per_min"] = float(np.rad2deg(rpy_e[-1, 2] - yaw0) / sim_min)
    win = _after_first_cycle(res)
    log = res.task_log or {}
    if "attitude" in log:
        err = np.rad2deg(np.asarray(log["attitude"]) - np.asarray(log["attitude_cmd"]))[win]
    else:
        err = np.rad2deg(res.rpy[:, :2])[win]
    both = np.sqrt(np.sum(err ** 2, axis=1))
    out["attitude_error_deg"] = {"roll_rms": float(np.sqrt(np.mean(err[:, 0] ** 2))),
                                 "pitch_rms": float(np.sqrt(np.mean(err[:, 1] ** 2))),
                                 "rms": float(np.sqrt(np.mean(both ** 2))), "peak": float(both.max())}
    loaded = res.foot_force > 50.0
    step = np.hypot(*(np.diff(res.feet[..., :2], axis=0)).transpose(2, 0, 1))        # (n-1, 6)
    slip = np.where(loaded[1:] & loaded[:-1], step, 0.0).sum(axis=0)
    out["foot_slip_m"] = {"total": float(slip.sum()), "max_leg": float(slip.max())}
    out["lateral_drift_split_m"] = lateral_drift_split(res.xyz, res.feet, loaded, yaw0)
    hyd = cfg.plant_config().hydraulics
    from comet_sim.base.constants import JOINT_TYPE_INDEX as JTI
    cap = np.array([hyd.joint(JOINT_TYPES[j]).cap_area for j in JTI])
    rod = np.array([hyd.joint(JOINT_TYPES[j]).rod_area for j in JTI])
    if res.act_vel is not None:
        v = res.act_vel
        flow = np.sum(np.where(v >= 0, cap, rod) * np.abs(v), axis=1)                  # m^3/s
        power = supply_pressure_mpa(res) * 1e6 * flow                                       # W
        energy = float(np.sum(power) * CONTROL_PERIOD)
        mass = _total_mass(cfg.payload)
        out["hydraulic_power_w"] = {"mean": float(power.mean()), "peak": float(power.max())}
        out["hydraulic_energy_j"] = energy
        out["cost_of_transport"] = float(energy / (mass * 9.81 * along[-1])) if along[-1] > 0.05 else None
    lands = log.get("landings", [])
    out["touchdown_height_error_m"] = _stats([l["error"] for l in lands if "error" in l])
    out["touchdown_prediction_error_m"] = _stats([l["prediction_error"] for l in lands if "prediction_error" in l])
    if "holding" in log:
        out["gait_hold_s"] = float(np.sum(log["holding"]) * CONTROL_PERIOD)
        out["legs_without_ground"] = [JOINT_NAMES[3 * i][:2] for i in sorted(log.get("lost", {}))]
        out["foothold_mode"] = log.get("foothold")
        out["posture_mode"] = log.get("posture")
        out["heading_hold"] = bool(log.get("heading_hold"))
        out["speed_hold"] = bool(log.get("speed_hold"))
        if log.get("speed_hold"):
            out["speed_hold_extra_mps"] = {"mean": float(np.mean(log["speed_extra"])),
                                           "peak": float(np.max(log["speed_extra"]))}
            out["travel_lag_end_m"] = float(log["travel_lag"][-1])
    return out


#: the unit of each fault kind's value
FAULT_VALUE_UNITS = {"pressure_drop": "MPa", "valve_stuck": "valve command, [-1, 1]", "sensor_dropout": None}


def _fault_entry(f: dict) -> dict:
    """A fault that acted, as metrics.json names it: ``t_s`` [s], kind, joint, value and its unit."""
    return {"t_s": f["t"], "kind": f["kind"], "joint": f["joint"], "value": f["value"],
            "value_unit": FAULT_VALUE_UNITS.get(f["kind"])}


def _end_state(res: WalkResult) -> dict:
    """``end_state`` of a run stopped after a period: the body at the time its cause names (the
    time series' last row is the state before the last period); {} for the others."""
    if res.end is None:
        return {}
    r, p, y = (float(v) for v in np.rad2deg(res.end["rpy"]))
    x0, y0, z0 = (float(v) for v in res.end["xyz"])
    return {"end_state": {"t_s": float(res.end["t"]), "roll_deg": r, "pitch_deg": p, "yaw_deg": y,
                          "x_m": x0, "y_m": y0, "z_m": z0}}


def _controller_that_ran(res) -> dict:
    """``controller``, ``controller_name``, ``family`` and ``controller_lookahead`` of the controller
    that ran: the scenario's, or the one passed to the run (``res.controller_name``): a built-in's
    by its name, a user's own as ``family`` "custom" with its horizon as the look-ahead."""
    from comet_sim.controllers.registry import resolve_controller
    name = res.controller_name
    if name is None:
        spec = res.cfg.controller_spec()
        name = res.cfg.controller
    else:
        try:
            spec = resolve_controller(name)
        except ConfigError:
            return {"controller": name, "controller_name": name, "family": "custom",
                    "controller_lookahead": int(res.controller_horizon)}
    return {"controller": name, "controller_name": spec.name, "family": spec.family,
            "controller_lookahead": int(spec.level) if spec.level.isdigit() else spec.level}   # 0, 1, ... or "d"


def compute_metrics(res: WalkResult) -> dict:
    """metrics.json content of a run, a JSON-ready dict; each key names its unit.

    The outcome (``status``: ok, fell, diverged or interrupted; ``cause``; ``sim_time_s``), the
    walk (``distance_m``, ``progress_m`` against ``commanded_progress_m`` and their
    ``progress_ratio``, ``lateral_drift_m``, ``yaw_drift_deg`` and ``yaw_drift_deg_per_min``,
    ``height_gained_m``, ``min_margin_m``), the body (``roll_deg`` and ``pitch_deg``: rms and peak;
    ``attitude_error_deg`` against the commanded attitude), tracking (``tracking_rms_deg`` per
    joint type after the first gait cycle, ``tracking_rms_mm`` of the cylinders, per joint under
    ``joints``, the second half and each minute, ``drift_ratio``: last minute over the second),
    the feet (``foot_slip_m``, ``touchdown_height_error_m``), the hydraulics
    (``hydraulic_power_w``, ``hydraulic_energy_j``, ``cost_of_transport``), the controller and
    the scenario; for a run stopped after a period (it fell, was interrupted) ``end_state``, the
    body at the time its cause names, which the travel, drifts and peaks include. Wall-clock values
    only under the ``wall`` key, so the rest is the same for
    the same configuration and seed.
    """
    cfg = res.cfg
    ran = _controller_that_ran(res)
    t = res.t
    sim_time = float(t[-1] + CONTROL_PERIOD) if res.n else 0.0
    win = _after_first_cycle(res)
    err = np.rad2deg(res.q - res.q_ref)[win]
    erry = (res.y - res.y_ref)[win] * 1000.0
    jt = {name: JOINT_TYPE_INDEX == i for i, name in enumerate(JOINT_TYPES)}
    rms = lambda e: float(np.sqrt(np.mean(e ** 2))) if e.size else None
    heading = -1.0 if cfg.direction == "backward" else 1.0
    yaw0 = res.rpy[0, 2] if res.n else 0.0
    xyz_e, rpy_e, t_last = with_end(res)
    d = xyz_e - res.xyz[0] if res.n else np.zeros((1, 3))
    c, s = math.cos(yaw0), math.sin(yaw0)
    along = heading * (d[:, 0] * c + d[:, 1] * s)
    lateral = -d[:, 0] * s + d[:, 1] * c
    speed_win = t >= res.gait_start + 6.0 + res.gait_period   # after the start ramp and one cycle
    if np.sum(speed_win) > 2:
        i0 = np.argmax(speed_win)
        mean_speed = float((along[-1] - along[i0]) / (t_last - t[i0]))
    else:
        mean_speed = None
    rpy_deg = np.rad2deg(res.rpy[win]) if res.n else np.zeros((0, 3))
    end_deg = np.rad2deg(res.end["rpy"]) if res.end is not None else (None, None, None)
    return {
        **ran,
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
        "yaw_drift_deg": float(np.rad2deg(rpy_e[-1, 2] - yaw0)) if res.n else 0.0,
        "roll_deg": _rms_peak(rpy_deg[:, 0], end_deg[0]),
        "pitch_deg": _rms_peak(rpy_deg[:, 1], end_deg[1]),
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
        "faults": [_fault_entry(f) for f in res.fault_times],
        **terrain_metrics(res),
        **_end_state(res),
        "scenario": cfg.to_dict(),
        # the unit of each scenario key that has one (its field's help: supply_pressure in MPa, as
        # the configuration takes it), since the keys are the configuration's own names
        "scenario_units": {k: u for k, u in field_units(type(cfg)).items()},
        "wall": {"wall_time_s": res.wall_time_s,
                 "realtime_factor": sim_time / res.wall_time_s if res.wall_time_s > 0 else None},
    }

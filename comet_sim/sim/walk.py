"""The closed walking loop at the 0.06 s control period, and its metrics.

Each control tick k:

1. gait references r(k), r(k+1), ..., r(k+D) (precomputed by
   :class:`comet_sim.gaits.reference.ReferencePipeline`);
2. sensor readings: rotary pots, linear pots, IMU (optional noise);
3. the per-joint controller ``u = ctrl.step(y, r)``;
4. the valve commands, held for the period (zero-order hold), dead zone
   applied by :meth:`Comet3.write_valves`;
5. one ``mj_step(m, d, nstep)`` over the period.

There is no Python per physics step. The run's metrics are
:func:`comet_sim.sim.metrics.compute_metrics`. After each period the run stops at the
first sign of trouble, with its time and cause: a non-finite state or a
MuJoCo warning (``diverged``), body roll or pitch beyond
``fall_angle_deg``, the body sagging more than ``fall_drop_m`` below its
standing height, or the chassis touching the ground (``fell``). A SIGINT
(Ctrl-C), SIGTERM or SIGHUP finishes the current period and stops with
``interrupted`` (:mod:`comet_sim.base.signals`).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from comet_sim.controllers.registry import make_controller
from comet_sim.gaits.reference import ReferencePipeline
from comet_sim.gaits.stability import static_margins

from comet_sim.base.progress import Progress
from comet_sim.base.constants import JOINT_NAMES
from comet_sim.plants.comet3 import Comet3
from comet_sim.sim.scenario import WalkConfig
from comet_sim.base.signals import Guard

START_TIME = 1.0        # s standing before the gait starts
CONTACT_N = 50.0        # N, touch force that counts as a foot on the ground
FUZZY_WINDOWS = 400     # at most this many rule-firing samples per run (mean over each window of ticks)


@dataclass
class WalkResult:
    """Per-tick arrays of one run (n ticks actually simulated) and its outcome."""
    cfg: WalkConfig
    t: np.ndarray
    q_ref: np.ndarray
    q: np.ndarray
    y_ref: np.ndarray
    y: np.ndarray
    u: np.ndarray
    u_hyd: np.ndarray
    rpy: np.ndarray
    xyz: np.ndarray
    quat: np.ndarray
    margin: np.ndarray
    contact: np.ndarray
    feet: np.ndarray
    foot_force: np.ndarray
    qpos: np.ndarray            # (n, nq) full MuJoCo state positions: body poses are derived from it
    theta_norm: np.ndarray
    gait_period: float
    gait_start: float
    status: str = "ok"          # ok | fell | diverged | interrupted
    # per-tick arrays for the recording (optional; None where not logged):
    act_vel: np.ndarray | None = None       # (n, 18) actuator velocity [m/s cylinders, rad/s shoulder motors]
    rule_top: np.ndarray | None = None      # (n, 18) int, the strongest-firing rule per joint (ctrl.xi)
    rule_top_xi: np.ndarray | None = None   # (n, 18) its firing strength
    cause: str | None = None
    wall_time_s: float = 0.0
    fault_times: list = field(default_factory=list)
    # fuzzy-controller views (None unless the controller has theta (18, 49) and xi (18, 49), e.g. RAFC):
    fuzzy_theta_start: np.ndarray | None = None     # (18, 49) theta after reset
    fuzzy_theta_end: np.ndarray | None = None       # (18, 49) theta after the last tick
    fuzzy_xi: np.ndarray | None = None              # (m, 3, 49) mean rule firing per joint type and window
    fuzzy_xi_t: np.ndarray | None = None            # (m,) start time [s] of each window
    fuzzy_stride: int = 0                           # ticks per window

    @property
    def n(self) -> int:
        return len(self.t)


#: The loop's signal guard (comet_sim.base.signals): SIGINT, SIGTERM or SIGHUP set ``hit``,
#: checked once per control period.
_Interrupt = Guard


def _theta_norm(ctrl) -> float:
    th = getattr(ctrl, "theta", None)
    return math.sqrt(float(np.einsum("ij,ij->i", th, th).max())) if th is not None else 0.0


def _fuzzy_state(ctrl):
    """(theta, xi) of a fuzzy controller with 18 x 49 tables, or None (pid, mbc, ...)."""
    th, xi = getattr(ctrl, "theta", None), getattr(ctrl, "xi", None)
    if th is None or xi is None or np.shape(th) != (18, 49) or np.shape(xi) != (18, 49):
        return None
    return th, xi


def _per_type(x: np.ndarray) -> np.ndarray:
    """(18, r) -> (3, r): the mean over the six legs of each joint type."""
    return x.reshape(6, 3, -1).mean(axis=0)          # joints are leg-major: L1_shoulder, L1_thigh, ...


def run_walk(cfg: WalkConfig, *, quiet: bool = True, robot: Comet3 | None = None,
             sensor_hook=None, controller=None, on_tick=None) -> WalkResult:
    """Simulate one walking scenario; returns the per-tick arrays and the outcome.

    ``sensor_hook(k, y) -> y`` may alter the readings (tests inject faults/NaN with it).
    ``on_tick(k, t, robot, ctrl)`` is called after each simulated period (k the tick,
    t [s] the simulated time after it), for observers such as live viewers, video
    recorders or probes of the controller state; it must not change the robot or
    the controller.
    ``robot`` and ``controller`` default to the scenario's; passing them lets a
    caller inspect their state after the run (e.g. the adapted theta).
    """
    wall0 = time.perf_counter()
    robot = robot or Comet3(cfg.plant_config())
    ctrl = controller or make_controller(cfg.controller, ts=robot.control_period,
                                         params=cfg.controller_params or None, lookahead=cfg.lookahead)
    gait = cfg.gait_config()
    pipe = ReferencePipeline(gait, ts=robot.control_period, horizon=max(ctrl.horizon, 1),
                             duration=cfg.duration, start_time=START_TIME)
    K = pipe.K - 1                       # ticks; the state after the last tick is at t = duration
    arr = lambda *s: np.zeros((K,) + s)
    q_ref, q, y_ref, y_log, u_log, uh_log = (arr(18) for _ in range(6))
    rpy, xyz, quat = arr(3), arr(3), arr(4)
    com, feet, ff = arr(3), arr(6, 3), arr(6)
    qpos_log, thn = arr(robot.m.nq), arr()
    act_vel = arr(18)
    has_xi = np.shape(getattr(ctrl, "xi", None)) == (18, 49)
    rule_top, rule_top_xi = (np.zeros((K, 18), np.int16), arr(18)) if has_xi else (None, None)
    t = pipe.t[:K].copy()
    s = robot.sensors()
    ctrl.reset(s["y"])
    y_hold = s["y"].copy()
    faults = sorted(cfg.faults, key=lambda f: f.time)
    stuck = np.full(18, np.nan)
    dropout = np.zeros(18, bool)
    fault_times = []
    status, cause = "ok", None
    fall = math.radians(cfg.fall_angle_deg)
    z0 = robot.chassis_pos()[2]
    rpy_now = robot.roll_pitch_yaw()
    bar = Progress(K, f"walk {cfg.controller}", enabled=not quiet)
    fz = _fuzzy_state(ctrl)
    if fz is not None:
        fz_stride = max(1, -(-K // FUZZY_WINDOWS))
        fz_theta0 = np.array(fz[0], dtype=float)
        fz_acc, fz_cnt, fz_rows, fz_t = np.zeros((3, 49)), 0, [], []
    n = 0
    with _Interrupt() as intr:
        for k in range(K):
            tk = t[k]
            while faults and faults[0].time <= tk + 1e-9:
                f = faults.pop(0)
                fault_times.append({"t": float(tk), "kind": f.kind, "joint": f.joint, "value": f.value})
                idx = np.arange(18) if f.joint == "all" else np.array([JOINT_NAMES.index(f.joint)])
                if f.kind == "valve_stuck":
                    stuck[idx] = f.value
                elif f.kind == "sensor_dropout":
                    dropout[idx] = True
                else:
                    robot.set_supply_pressure(f.value)
            s = robot.sensors()
            y = np.where(dropout, y_hold, s["y"])
            if sensor_hook is not None:
                y = sensor_hook(k, y)
            y_hold = y
            r = pipe.sensor[k:k + ctrl.horizon + 1]
            if not np.all(np.isfinite(y)):
                status, cause = "diverged", f"non-finite sensor reading at t={tk:.2f} s"
                break
            u = ctrl.step(y, r)
            u = np.where(np.isnan(stuck), u, stuck)
            if not math.isfinite(float(np.sum(u))):     # e.g. absurd gains: a divergence, not a crash
                j = int(np.flatnonzero(~np.isfinite(u))[0])
                status, cause = "diverged", f"non-finite valve command of {JOINT_NAMES[j]} at t={tk:.2f} s"
                break
            robot.write_valves(u)
            # log the tick's state (before the period is simulated)
            q_ref[k], q[k], y_ref[k], y_log[k] = pipe.joint[k], robot.joint_angles(), r[0], y
            u_log[k], uh_log[k] = u, getattr(ctrl, "u_hyd", np.zeros(18))
            rpy[k] = rpy_now
            xyz[k], quat[k] = robot.d.xpos[robot.chassis_id], robot.d.xquat[robot.chassis_id]
            feet[k] = robot.foot_positions()
            ff[k] = s["foot_force"]
            com[k] = robot.d.subtree_com[robot.chassis_id]
            act_vel[k] = robot.d.actuator_velocity[robot.act_id]
            if has_xi:
                xi = np.asarray(ctrl.xi)
                rule_top[k], rule_top_xi[k] = xi.argmax(axis=1), xi.max(axis=1)
            qpos_log[k] = robot.d.qpos
            thn[k] = _theta_norm(ctrl)
            n = k + 1
            if fz is not None:
                fz_acc += _per_type(np.asarray(ctrl.xi, dtype=float))
                fz_cnt += 1
                if fz_cnt == fz_stride:
                    fz_rows.append(fz_acc / fz_cnt)
                    fz_t.append(t[k + 1 - fz_cnt])
                    fz_acc, fz_cnt = np.zeros((3, 49)), 0
            robot.step_period()
            if on_tick is not None:
                on_tick(k, robot.time, robot, ctrl)
            cause = robot.diverged()
            if cause:
                status = "diverged"
                cause = f"{cause} at t={robot.time:.2f} s"
                break
            rpy_now = robot.roll_pitch_yaw()
            roll, pitch = rpy_now[0], rpy_now[1]
            if abs(roll) > fall or abs(pitch) > fall:
                status = "fell"
                cause = (f"body {'roll' if abs(roll) > abs(pitch) else 'pitch'} "
                         f"{math.degrees(max(abs(roll), abs(pitch))):.1f} deg beyond "
                         f"{cfg.fall_angle_deg:g} deg at t={robot.time:.2f} s")
                break
            drop = z0 - robot.d.xpos[robot.chassis_id, 2]
            if drop > cfg.fall_drop_m:
                status, cause = "fell", (f"body sagged {drop:.2f} m below its standing height "
                                         f"(limit {cfg.fall_drop_m:g} m) at t={robot.time:.2f} s")
                break
            if robot.chassis_touches_ground():
                status, cause = "fell", f"chassis touched the ground at t={robot.time:.2f} s"
                break
            if intr.hit:
                status, cause = "interrupted", f"interrupted by {intr.name} at t={robot.time:.2f} s"
                break
            if k % 25 == 0:
                bar.update(k + 1, f"t={tk:5.1f}s")
    bar.update(n, f"t={n * robot.control_period:5.1f}s")      # the last count: 100 % when the run finished
    bar.close()
    fuzzy = {}
    if fz is not None:
        if fz_cnt:
            fz_rows.append(fz_acc / fz_cnt)
            fz_t.append(t[n - fz_cnt])
        fuzzy = dict(fuzzy_theta_start=fz_theta0, fuzzy_theta_end=np.array(ctrl.theta, dtype=float),
                     fuzzy_xi=np.array(fz_rows).reshape(-1, 3, 49), fuzzy_xi_t=np.array(fz_t, dtype=float),
                     fuzzy_stride=fz_stride)
    cut = lambda a: a[:n]
    contact = pipe.contact[:n]
    margin = np.concatenate([static_margins(feet[i:min(i + 1000, n)], contact[i:i + 1000],
                                            com[i:min(i + 1000, n)])
                             for i in range(0, n, 1000)]) if n else np.zeros(0)   # chunks bound memory
    return WalkResult(cfg=cfg, t=cut(t), q_ref=cut(q_ref), q=cut(q), y_ref=cut(y_ref), y=cut(y_log),
                      u=cut(u_log), u_hyd=cut(uh_log), rpy=cut(rpy), xyz=cut(xyz), quat=cut(quat),
                      act_vel=cut(act_vel), rule_top=None if rule_top is None else cut(rule_top),
                      rule_top_xi=None if rule_top_xi is None else cut(rule_top_xi),
                      margin=margin, contact=contact, feet=cut(feet), foot_force=cut(ff), qpos=cut(qpos_log),
                      theta_norm=cut(thn), gait_period=gait.period,
                      gait_start=START_TIME, status=status, cause=cause,
                      wall_time_s=time.perf_counter() - wall0, fault_times=fault_times, **fuzzy)


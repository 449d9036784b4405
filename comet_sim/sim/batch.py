"""The closed walking loop for N scenarios in lock step, in one process (N = 1 is a single run).

:func:`run_walk_batch` is the only implementation of the loop;
:func:`comet_sim.sim.walk.run_walk` is its batch of one. Each control tick k
(period 0.06 s), for every scenario still running:

1. faults due (:class:`~comet_sim.sim.faults.FaultSchedule`), sensor readings,
   dropout holds and ``sensor_hook``; the task's ``before_step`` and its
   reference window (:mod:`comet_sim.sim.tasks`);
2. the controllers, one ``step`` per *group*: scenarios whose controllers have
   the same class, look-ahead and switches run as one controller over N x 18
   joints (:func:`comet_sim.controllers.base.stack_controllers`);
3. stuck valves, the non-finite-command check, the dead zone over (N, 18),
   the valve openings written into each scenario's ``MjData``;
4. the logs (:class:`~comet_sim.sim.recorder.Recorder`);
5. the physics of the period, ``mj_step(m, d, nstep)`` per scenario, in a pool
   of ``threads`` native threads (MuJoCo releases the GIL inside ``mj_step``);
6. ``on_tick``, the task's ``after_step``, the termination checks
   (:mod:`comet_sim.sim.termination`) and the task's ``get_termination``.

A scenario that stops (fell, diverged, ended by its task or interrupted)
leaves the batch at once; the others go on unchanged. Every number of a
scenario is the same as when it runs alone: the controllers compute each
joint independently, the dead zone and the fault overrides are element-wise,
and each scenario's physics runs on its own ``MjData``.
"""
from __future__ import annotations

import os
import time
from concurrent.futures import ThreadPoolExecutor

import mujoco
import numpy as np

from comet_sim import hydraulics
from comet_sim.base.config import ConfigError
from comet_sim.base.progress import Progress
from comet_sim.base.signals import Guard
from comet_sim.controllers.base import StackedView, StepResult, stack_controllers, stack_key, unstack_controllers
from comet_sim.controllers.registry import make_controller
from comet_sim.gaits.stability import static_margins
from comet_sim.plants.comet3 import Comet3
from comet_sim.sim.faults import FaultSchedule
from comet_sim.sim.recorder import Recorder
from comet_sim.sim.tasks import make_task
from comet_sim.sim.termination import Termination, command_cause, interrupted_cause, sensor_cause

#: the largest batch :func:`run_walk_batch` accepts (about 3 MB of logs and MuJoCo data per
#: 60 s scenario: 256 scenarios stay under 1 GB)
MAX_BATCH = 256


def check_batch(n: int, threads: int = 1) -> None:
    """ConfigError unless 1 <= n <= MAX_BATCH and 1 <= threads <= n."""
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or not 1 <= n <= MAX_BATCH:
        raise ConfigError("batch", f"{n!r} is outside the allowed range [1, {MAX_BATCH}]")
    if isinstance(threads, bool) or not isinstance(threads, (int, np.integer)) or not 1 <= threads <= n:
        raise ConfigError("threads", f"{threads!r} is outside the allowed range [1, {n}] "
                                     "(at most one thread per scenario of the batch)")


def as_step_result(out) -> StepResult:
    """A controller's ``step`` value as a StepResult; a bare array is taken as ``u``
    (its feedback part, no delay compensation)."""
    if isinstance(out, tuple):
        return out
    u = np.asarray(out, dtype=float)
    return StepResult(u, u, np.zeros_like(u))


class _Lane:
    """One scenario's objects and state in the batch."""
    __slots__ = ("i", "cfg", "robot", "ctrl", "view", "task", "faults", "rec", "term", "hook", "on_tick",
                 "status", "cause", "y_hold", "ff", "active", "K")


def _stackable(ctrl) -> bool:
    return hasattr(ctrl, "n") and isinstance(getattr(ctrl, "n"), int) and hasattr(ctrl, "__dict__")


def _groups(lanes: list) -> list[tuple[object, list]]:
    """(stacked controller, its lanes) for the running lanes, grouped by stack_key."""
    by_key: dict = {}
    out = []
    for ln in lanes:
        key = stack_key(ln.ctrl) if _stackable(ln.ctrl) else ("single", id(ln))
        by_key.setdefault(key, []).append(ln)
    for members in by_key.values():
        stacked = stack_controllers([ln.ctrl for ln in members]) if len(members) > 1 else members[0].ctrl
        for j, ln in enumerate(members):
            ln.view = ln.ctrl if stacked is ln.ctrl else StackedView(stacked, j, ln.ctrl.n, own=ln.ctrl)
        out.append((stacked, members))
    return out


def _step_chunk(pairs) -> None:
    for m, d, n in pairs:
        mujoco.mj_step(m, d, n)


def _per_lane(x, n):
    return x if isinstance(x, (list, tuple)) else [x] * n


def run_walk_batch(configs, *, threads: int = 1, quiet: bool = True, robots=None, controllers=None,
                   tasks=None, sensor_hooks=None, on_tick=None) -> list:
    """Simulate the walking scenarios ``configs`` in lock step; one WalkResult each, in order.

    ``threads``: native threads stepping the physics (1 <= threads <= len(configs)).
    ``robots``, ``controllers``: per-scenario lists (None entries: the scenario's own), so a
    caller can inspect their state afterwards (the adapted theta is written back).
    ``tasks``: per-scenario :class:`~comet_sim.sim.tasks.Task` list, or a callable
    ``(cfg, robot, ctrl) -> Task`` (default :func:`~comet_sim.sim.tasks.make_task`).
    ``sensor_hooks``: per-scenario ``hook(k, y) -> y`` (or one for all) that may alter the
    readings. ``on_tick(k, t, robot, ctrl)``: one callable or a per-scenario list, called
    after each simulated period (t [s] after it); observers only, they must not change the
    robot or the controller (in a batch, ``ctrl`` is a read-only view of the scenario's
    joints of its group's controller).
    """
    from comet_sim.sim.walk import WalkResult
    configs = list(configs)
    N = len(configs)
    check_batch(N, threads)
    wall0 = time.perf_counter()
    robots = _per_lane(robots, N) if robots is not None else [None] * N
    controllers = _per_lane(controllers, N) if controllers is not None else [None] * N
    hooks = _per_lane(sensor_hooks, N) if sensor_hooks is not None else [None] * N
    ticks = _per_lane(on_tick, N) if on_tick is not None else [None] * N
    lanes: list[_Lane] = []
    stuck = np.full((N, 18), np.nan)
    dropout = np.zeros((N, 18), bool)
    for i, cfg in enumerate(configs):
        ln = _Lane()
        ln.i, ln.cfg = i, cfg
        ln.robot = robots[i] or Comet3(cfg.plant_config())
        ln.ctrl = controllers[i] or make_controller(cfg.controller, ts=ln.robot.control_period,
                                                    params=cfg.controller_params or None,
                                                    lookahead=cfg.lookahead)
        if tasks is None:
            ln.task = make_task(cfg, ln.robot, ln.ctrl)
        elif callable(tasks):
            ln.task = tasks(cfg, ln.robot, ln.ctrl)
        else:
            ln.task = tasks[i]
        ln.K = int(ln.task.n_ticks)
        ln.rec = Recorder(ln.K, ln.robot.m.nq, ln.ctrl, ln.task.times())
        s = ln.robot.sensors()
        ln.ctrl.reset(s["y"])
        ln.y_hold = s["y"].copy()
        ln.faults = FaultSchedule(cfg.faults, stuck[i], dropout[i])
        ln.status, ln.cause = "ok", None
        ln.term = Termination(cfg, ln.robot)
        ln.hook, ln.on_tick = hooks[i], ticks[i]
        ln.active = ln.K > 0
        lanes.append(ln)
    dz = np.array([ln.robot.dead_zone for ln in lanes])[:, None]
    Kmax = max(ln.K for ln in lanes)
    label = f"walk {configs[0].controller}" if N == 1 else f"walk batch of {N}"
    bar = Progress(Kmax, label, enabled=not quiet)
    pool = ThreadPoolExecutor(threads) if threads > 1 else None
    Y = np.zeros((N, 18))
    U = np.zeros((N, 18))
    UH = np.zeros((N, 18))
    running = [ln for ln in lanes if ln.active]
    groups = _groups(running)
    try:
        with Guard() as intr:
            for k in range(Kmax):
                if not running:
                    break
                changed = False
                # 1. faults, sensors, references
                refs, ys = {}, {}
                for ln in running:
                    if k >= ln.K:
                        ln.active, changed = False, True
                        continue
                    tk = ln.rec.t[k]
                    robot = ln.robot
                    ln.faults.apply(tk, robot)
                    s = robot.sensors()
                    y = np.where(ln.faults.dropout, ln.y_hold, s["y"])
                    if ln.hook is not None:
                        y = ln.hook(k, y)
                    ln.y_hold = y
                    ln.ff = s["foot_force"]
                    ln.task.before_step(k, tk, robot, s)
                    r = ln.task.reference(k, tk, robot, s)
                    cause = sensor_cause(y, tk)
                    if cause:
                        ln.status, ln.cause, ln.active, changed = "diverged", cause, False, True
                        continue
                    Y[ln.i] = y
                    refs[ln.i] = r
                    ys[ln.i] = y
                if changed:
                    running, groups = _regroup(groups, running)
                    changed = False
                # 2. controllers, one step per group
                for stacked, members in groups:
                    if len(members) == 1:
                        ln = members[0]
                        res = as_step_result(stacked.step(ys[ln.i], refs[ln.i]))
                        U[ln.i], UH[ln.i] = res.u, res.u_hyd
                    else:
                        idx = [ln.i for ln in members]
                        res = as_step_result(stacked.step(Y[idx].reshape(-1),
                                                          np.concatenate([refs[i] for i in idx], axis=1)))
                        U[idx] = np.reshape(res.u, (len(idx), 18))
                        UH[idx] = np.reshape(res.u_hyd, (len(idx), 18))
                # 3. stuck valves, command check, dead zone, valves
                Uo = np.where(np.isnan(stuck), U, stuck)
                V = hydraulics.dead_zone(Uo, dz)
                stepping = []
                for ln in running:
                    i = ln.i
                    u = Uo[i]
                    cause = command_cause(u, ln.rec.t[k])
                    if cause:
                        ln.status, ln.cause, ln.active, changed = "diverged", cause, False, True
                        continue
                    robot = ln.robot
                    robot.d.ctrl[robot.act_id] = V[i]
                    # 4. the tick's logs (the state before the period is simulated)
                    ln.rec.log(k, robot, ln.view, ln.task.joint_reference(k), refs[i][0], Y[i], u, UH[i],
                               ln.term.rpy, ln.ff)
                    stepping.append(ln)
                # 5. physics of the period
                if pool is None or len(stepping) < 2:
                    for ln in stepping:
                        mujoco.mj_step(ln.robot.m, ln.robot.d, ln.robot.nstep)
                else:
                    nt = min(threads, len(stepping))
                    chunks = [[(ln.robot.m, ln.robot.d, ln.robot.nstep) for ln in stepping[j::nt]]
                              for j in range(nt)]
                    _run_chunks(pool, chunks)
                # 6. observers, task hooks, termination
                for ln in stepping:
                    robot = ln.robot
                    if ln.on_tick is not None:
                        ln.on_tick(k, robot.time, robot, ln.view)
                    ln.task.after_step(k, robot.time, robot)
                    stop = ln.term.after_period(robot) or ln.task.get_termination(k, robot.time, robot)
                    if stop is None and intr.hit:
                        stop = ("interrupted", interrupted_cause(intr.name, robot.time))
                    if stop is not None:
                        ln.status, ln.cause = stop
                        ln.active, changed = False, True
                if changed:
                    running, groups = _regroup(groups, running)
                if k % 25 == 0:
                    bar.update(k + 1, f"t={lanes[0].rec.t[k]:5.1f}s" if N == 1 else f"{len(running)} running")
    finally:
        if pool is not None:
            pool.shutdown(wait=True)
        for stacked, members in groups:
            unstack_controllers(stacked, [ln.ctrl for ln in members])
    n_last = max(ln.rec.n for ln in lanes)
    bar.update(n_last, f"t={n_last * lanes[0].robot.control_period:5.1f}s")   # 100 % when the runs finished
    bar.close()
    wall = time.perf_counter() - wall0
    out = []
    for ln in lanes:
        rec, n = ln.rec, ln.rec.n
        cut = lambda a: a[:n]
        contact = ln.task.contact_plan(n)
        margin = np.concatenate([static_margins(rec.feet[i:min(i + 1000, n)], contact[i:i + 1000],
                                                rec.com[i:min(i + 1000, n)])
                                 for i in range(0, n, 1000)]) if n else np.zeros(0)   # chunks bound memory
        out.append(WalkResult(
            cfg=ln.cfg, t=cut(rec.t), q_ref=cut(rec.q_ref), q=cut(rec.q), y_ref=cut(rec.y_ref), y=cut(rec.y),
            u=cut(rec.u), u_hyd=cut(rec.u_hyd), rpy=cut(rec.rpy), xyz=cut(rec.xyz), quat=cut(rec.quat),
            act_vel=cut(rec.act_vel), rule_top=None if rec.rule_top is None else cut(rec.rule_top),
            rule_top_xi=None if rec.rule_top_xi is None else cut(rec.rule_top_xi),
            margin=margin, contact=contact, feet=cut(rec.feet), foot_force=cut(rec.foot_force),
            qpos=cut(rec.qpos), theta_norm=cut(rec.theta_norm), gait_period=ln.task.gait_period,
            gait_start=ln.task.gait_start, status=ln.status, cause=ln.cause,
            wall_time_s=wall, fault_times=ln.faults.times, task_log=ln.task.result_log(n),
            **rec.fuzzy_views(ln.ctrl)))
    return out


def _run_chunks(pool, chunks) -> None:
    """Step chunk 0 in this thread and the others in the pool; wait for all."""
    futs = [pool.submit(_step_chunk, c) for c in chunks[1:]]
    _step_chunk(chunks[0])
    for f in futs:
        f.result()


def _regroup(groups, running):
    """Write every group's controller state back and regroup the lanes still running."""
    for stacked, members in groups:
        unstack_controllers(stacked, [ln.ctrl for ln in members])
    running = [ln for ln in running if ln.active]
    return running, _groups(running)

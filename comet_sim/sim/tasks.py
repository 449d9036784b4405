"""Per-scenario task hooks of the closed loop: where references come from, and extra checks.

A *task* is what a scenario asks of the robot, separate from the loop that
runs it (the dm_control split of physics and task). The closed loop
(:func:`comet_sim.sim.batch.run_walk_batch`) calls, for every scenario and
control tick k at tick time t [s]:

1. ``before_step(k, t, robot, sensors)`` after the faults and the sensor
   readings (``sensors`` is :meth:`Comet3.sensors`'s dict: ``y`` (18,) pots in
   sensor units, ``quat`` wxyz, ``gyro`` rad/s, ``acc`` m/s^2, ``foot_force``
   (6,) N), before the controller; it may update the task's state (an
   online reference, a heading estimate...);
2. ``reference(k, t, robot, sensors)``: the reference window r(k) .. r(k+H)
   (H+1, 18) in sensor units given to the controller, H = the controller's
   horizon; and ``joint_reference(k)``: the joint-angle reference q_ref(k)
   (18,) [rad] that the run logs;
3. after the period is simulated: ``after_step(k, t, robot)`` (t the time
   after the period), then the loop's own checks
   (:mod:`comet_sim.sim.termination`), then ``get_termination(k, t, robot)``:
   None to go on, or ``(status, cause)`` to stop this scenario
   (status ``"fell"``, ``"diverged"`` or ``"ok"`` for a finished task);
4. at the end, ``contact_plan(n)``: the planned stance (n, 6) bool of the
   ticks run, for the static stability margins.

:class:`WalkTask` is the default: the references of a precomputed
:class:`~comet_sim.gaits.reference.ReferencePipeline` (gait, inverse
kinematics, sensor map), no extra checks. :func:`make_task` builds a
scenario's task; pass ``tasks=`` to the loop (a list, or a callable with
:func:`make_task`'s signature) to use another one.
"""
from __future__ import annotations

from collections import OrderedDict

import numpy as np

from comet_sim.base.constants import CONTROL_PERIOD
from comet_sim.gaits.reference import ReferencePipeline

START_TIME = 1.0        # s standing before the gait starts


class Task:
    """The hook interface with do-nothing defaults. A subclass sets ``n_ticks`` (and ``horizon``,
    the look-ahead of the references it gives: ``reference`` returns ``horizon + 1`` rows) and
    overrides :meth:`reference`, :meth:`joint_reference` and :meth:`contact_plan`; or it
    subclasses :class:`WalkTask`, which has them all. :meth:`get_termination` returns None or
    ``(status, cause)`` with status "ok", "fell", "diverged" or "interrupted"."""

    #: the gait period [s] and start [s] the run reports
    gait_period: float = 0.0
    gait_start: float = START_TIME
    #: K, the number of control ticks of the run (the state after the last is at the duration)
    n_ticks: int = 0
    #: H, the look-ahead of the references [ticks]: :meth:`reference` returns H + 1 rows
    horizon: int = 0

    def times(self) -> np.ndarray:
        """Tick times t(0) .. t(K-1) [s] (K = ``n_ticks``): k control periods, by default."""
        return np.arange(int(self.n_ticks)) * CONTROL_PERIOD

    def before_step(self, k: int, t: float, robot, sensors: dict) -> None:
        """Called each tick after the sensor readings, before the controller."""

    def reference(self, k: int, t: float, robot, sensors: dict) -> np.ndarray:
        """r(k) .. r(k+H) (H+1, 18), sensor units."""
        raise NotImplementedError

    def joint_reference(self, k: int) -> np.ndarray:
        """q_ref(k) (18,) [rad], logged with the tick."""
        raise NotImplementedError

    def after_step(self, k: int, t: float, robot) -> None:
        """Called after each simulated period (t [s] after it)."""

    def get_termination(self, k: int, t: float, robot) -> tuple[str, str] | None:
        """(status, cause) to stop this scenario after the period, or None."""
        return None

    def contact_plan(self, n: int) -> np.ndarray:
        """Planned stance (n, 6) bool of the first n ticks."""
        raise NotImplementedError

    def result_log(self, n: int) -> dict | None:
        """The task's own logs of the first n ticks, kept in ``WalkResult.task_log`` (None: none)."""
        return None


_PIPES: OrderedDict = OrderedDict()
_MAX_PIPES = 8


def shared_pipeline(cfg, ts: float, horizon: int):
    """(GaitConfig, ReferencePipeline) of scenario ``cfg``'s gait for period ``ts`` [s] and look-ahead
    ``horizon``: one per process for equal gait keys, duration and look-ahead (the last
    ``_MAX_PIPES`` kept), its arrays read-only (tasks that share it must copy before changing)."""
    from comet_sim.sim.scenario import GAIT_FIELDS
    key = repr((tuple((n, getattr(cfg, n)) for n in GAIT_FIELDS), float(ts), int(horizon), float(cfg.duration),
                START_TIME))
    hit = _PIPES.get(key)
    if hit is not None:
        _PIPES.move_to_end(key)
        return hit
    gait = cfg.gait_config()
    pipe = ReferencePipeline(gait, ts=ts, horizon=horizon, duration=cfg.duration, start_time=START_TIME)
    for a in (pipe.t, pipe.feet, pipe.contact, pipe.q, pipe.y, pipe.joint, pipe.sensor, pipe.margin):
        a.flags.writeable = False
    _PIPES[key] = (gait, pipe)
    while len(_PIPES) > _MAX_PIPES:
        _PIPES.popitem(last=False)
    return gait, pipe


class WalkTask(Task):
    """The default task: the gait's precomputed references, no extra checks. A plain WalkTask
    (not a subclass) shares its read-only pipeline with every scenario of the same gait,
    duration and look-ahead (:func:`shared_pipeline`); subclasses get their own."""

    def __init__(self, cfg, robot, ctrl):
        self.horizon = int(ctrl.horizon)
        if type(self) is WalkTask:
            self.gait, self.pipe = shared_pipeline(cfg, robot.control_period, max(self.horizon, 1))
        else:
            self.gait = cfg.gait_config()
            self.pipe = ReferencePipeline(self.gait, ts=robot.control_period, horizon=max(self.horizon, 1),
                                          duration=cfg.duration, start_time=START_TIME)
        self.gait_period = self.gait.period
        self.gait_start = START_TIME
        self.n_ticks = self.pipe.K - 1

    def times(self) -> np.ndarray:
        return self.pipe.t[:self.n_ticks].copy()

    def reference(self, k, t, robot, sensors):
        return self.pipe.sensor[k:k + self.horizon + 1]

    def joint_reference(self, k):
        return self.pipe.joint[k]

    def contact_plan(self, n):
        return self.pipe.contact[:n]


def overrides(task, name: str) -> bool:
    """True where ``task`` replaces :class:`Task`'s do-nothing hook ``name``, in its class or on the
    instance itself (the loop calls only hooks that do something)."""
    return name in vars(task) or getattr(type(task), name) is not getattr(Task, name)


def precomputed_references(task):
    """(sensor (K+H, 18), joint (K+H, 18)) arrays where ``task``'s references are the plain
    :class:`WalkTask` slices of its pipeline (the loop then takes them for a whole group at once
    and does not log them per tick), else None (the loop calls the hooks)."""
    cls = type(task)
    if getattr(task, "pipe", None) is None or cls.reference is not WalkTask.reference \
            or cls.joint_reference is not WalkTask.joint_reference or overrides(task, "before_step") \
            or "reference" in vars(task) or "joint_reference" in vars(task):
        return None
    return task.pipe.sensor, task.pipe.joint


def make_task(cfg, robot, ctrl) -> Task:
    """The task of scenario ``cfg`` for its robot and controller: :class:`WalkTask`, or the
    terrain task (:class:`comet_sim.sim.terrain_task.TerrainTask`) when the scenario asks for
    footholds, posture control or heading hold."""
    from comet_sim.sim import terrain_task
    if terrain_task.needs_terrain_task(cfg):
        return terrain_task.TerrainTask(cfg, robot, ctrl)
    return WalkTask(cfg, robot, ctrl)

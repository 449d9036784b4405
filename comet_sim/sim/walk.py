"""The closed walking loop at the 0.06 s control period, and its metrics.

:func:`run_walk` is the batch of one of :func:`comet_sim.sim.batch.run_walk_batch`
(one loop implementation; a scenario gives the same numbers alone and in a
batch). Each control tick k:

1. gait references r(k), r(k+1), ..., r(k+D) (the scenario's task,
   :mod:`comet_sim.sim.tasks`: by default precomputed by
   :class:`comet_sim.gaits.reference.ReferencePipeline`);
2. sensor readings: rotary pots, linear pots, IMU (optional noise), faults
   (:mod:`comet_sim.sim.faults`);
3. the per-joint controller ``u, u_fb, u_hyd = ctrl.step(y, r)``;
4. the valve commands, held for the period (zero-order hold), dead zone
   applied;
5. the physics of the period, :func:`comet_sim.plants.comet3.step_period` (``mj_step`` over
   its 30 steps, the sensors evaluated on the last).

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

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from comet_sim.base.config import ConfigError
from comet_sim.base.progress import Progress  # noqa: F401  (re-exported; the loop's bar is batch.Progress)
from comet_sim.base.signals import Guard
from comet_sim.plants.comet3 import Comet3
from comet_sim.sim.recorder import FUZZY_WINDOWS  # noqa: F401  (re-exported)
from comet_sim.sim.scenario import WalkConfig
from comet_sim.sim.tasks import START_TIME  # noqa: F401  (re-exported)

CONTACT_N = 50.0        # N, touch force that counts as a foot on the ground


@dataclass
class WalkResult:
    """Per-tick arrays of one run (n ticks actually simulated, one per control period) and its outcome.

    Joint arrays are (n, 18), legs L1, L2, L3, R1, R2, R3 with shoulder, thigh, shank each
    (:data:`comet_sim.base.constants.JOINT_NAMES`); a sensor unit is rad for a shoulder pot and m
    for a cylinder's linear pot. :func:`compute_metrics` turns a result into metrics.json.
    """
    cfg: WalkConfig
    t: np.ndarray               # (n,) time of each tick [s]
    q_ref: np.ndarray           # (n, 18) joint angle references [rad]
    q: np.ndarray               # (n, 18) joint angles [rad]
    y_ref: np.ndarray           # (n, 18) sensor references [sensor unit]
    y: np.ndarray               # (n, 18) sensor readings the controller saw [sensor unit]
    u: np.ndarray               # (n, 18) valve commands, in [-1, 1] (before the dead zone)
    u_hyd: np.ndarray           # (n, 18) the delay-compensation part of u (eq. 15; zero where none)
    rpy: np.ndarray             # (n, 3) body roll, pitch, yaw [rad]
    xyz: np.ndarray             # (n, 3) body position [m]
    quat: np.ndarray            # (n, 4) body orientation, w x y z
    margin: np.ndarray          # (n,) static stability margin [m]
    contact: np.ndarray         # (n, 6) bool, each foot touching the ground
    feet: np.ndarray            # (n, 6, 3) foot positions in the world [m]
    foot_force: np.ndarray      # (n, 6) foot normal contact force [N]
    qpos: np.ndarray            # (n, nq) full MuJoCo state positions: body poses are derived from it
    theta_norm: np.ndarray      # (n,) the largest |theta| of the 18 joints of a fuzzy controller (0 for others)
    gait_period: float          # cycle time T [s]
    gait_start: float           # when the gait starts walking [s]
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
    # the scenario task's own per-tick logs (Task.result_log; None for the plain walk), e.g. the
    # terrain task's footholds, attitude reference and gait holds (comet_sim.sim.terrain_task)
    task_log: dict | None = None
    # a run stopped after a period (fell, interrupted, a task's termination): the state that stopped
    # it, after that period, which no tick row holds (row k is the state before period k):
    # {"t": [s], "xyz": (3,) [m], "rpy": (3,) [rad]}; None for a run that ran its ticks or diverged
    end: dict | None = None
    # a controller passed in that is not the scenario's own (a user's class, or another built-in):
    # its ``name`` and ``horizon`` (the look-ahead it was given); None where the scenario's ran
    controller_name: str | None = None
    controller_horizon: int | None = None

    @property
    def n(self) -> int:
        return len(self.t)


#: The loop's signal guard (comet_sim.base.signals): SIGINT, SIGTERM or SIGHUP set ``hit``,
#: checked once per control period.
_Interrupt = Guard


def run_walk(cfg: WalkConfig | Mapping[str, Any], *, quiet: bool = True, robot: Comet3 | None = None,
             sensor_hook=None, controller=None, on_tick=None, task=None) -> WalkResult:
    """Simulate one walking scenario; returns the per-tick arrays and the outcome.

    ``cfg``: a :class:`~comet_sim.sim.scenario.WalkConfig`, or a mapping of its keys (validated
    by :func:`~comet_sim.sim.scenario.walk_config`).

    ``sensor_hook(k, y) -> y`` may alter the readings (tests inject faults/NaN with it).
    ``on_tick(k, t, robot, ctrl)`` is called after each simulated period (k the tick,
    t [s] the simulated time after it), for observers such as live viewers, video
    recorders or probes of the controller state; it must not change the robot or
    the controller.
    ``robot`` and ``controller`` default to the scenario's; passing them lets a
    caller inspect their state after the run (e.g. the adapted theta).
    ``task`` replaces the scenario's default references and checks: a
    :class:`comet_sim.sim.tasks.Task` made for this robot and controller, or a callable
    ``task(cfg, robot, controller) -> Task`` (a :class:`~comet_sim.sim.tasks.WalkTask`
    subclass, say) that the run calls with the ones it makes. Its hooks
    (``before_step``, ``reference``, ``after_step``, ``get_termination``) are called each tick.
    """
    from comet_sim.sim.batch import as_walk_config, run_walk_batch
    from comet_sim.sim.tasks import Task
    cfg = as_walk_config(cfg)
    if task is not None and not isinstance(task, Task) and not callable(task):
        raise ConfigError("task", f"{type(task).__name__} is neither a Task nor a callable "
                                  "task(cfg, robot, controller) -> Task")
    tasks = None if task is None else (task if not isinstance(task, Task) else [task])
    return run_walk_batch([cfg], threads=1, quiet=quiet, robots=[robot], controllers=[controller],
                          tasks=tasks, sensor_hooks=[sensor_hook], on_tick=[on_tick])[0]


def perturbed_readings(i: int, eps: float = 1e-9, tick: int = 3):
    """The ``sensor_hook`` of run i of an ensemble of one scenario: at tick ``tick`` the first
    shoulder pot reads ``i * eps`` [rad] high (run 0 is unperturbed). A walk is chaotic, so such
    runs are other trajectories of the same behaviour; ``scripts/physics_variants.py`` and
    ``scripts/terrain_targets.py`` judge metrics on them."""
    def hook(k, y):
        if k != tick or not i:
            return y
        y = np.array(y, copy=True)
        y[0] += eps * i
        return y
    return hook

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
4. the logs (:class:`~comet_sim.sim.recorder.BatchRecorder`);
5. the physics of the period, :func:`comet_sim.plants.comet3.step_period` per
   scenario (each has its own ``MjModel`` copy), in a pool of ``threads`` native
   threads (MuJoCo releases the GIL inside ``mj_step``);
6. ``on_tick``, the task's ``after_step``, the termination checks
   (:mod:`comet_sim.sim.termination`) and the task's ``get_termination``.

The per-tick work is vectorised over the batch: after each period every
scenario's state (joint angles, pose, feet, forces, qpos, qvel, pot readings)
is copied with one ``take`` into a row of an (N, w) staging array
(:class:`StateGather`); the sensor readings, the logs (one assignment per tick
for all scenarios), the dropout holds, the non-finite checks and the fall and
sag limits are array operations over that staging array. What stays per
scenario is a few calls each tick (the copy, the valve write, the body angles,
the warning and chassis-contact tests); a task's hooks are called only where
the task overrides them (the plain walk's references are slices of its
precomputed arrays, taken for the whole group at once), and a scenario with
sensor noise draws its readings through :meth:`Comet3.sensors`.

Scenarios with the same controller settings get copies of one constructed
controller, and plain walks with the same gait share one precomputed reference
pipeline (:func:`comet_sim.sim.tasks.make_task`); BLAS runs single-threaded
inside the loop, so its worker threads never compete with the physics threads.

A scenario that stops (fell, diverged, ended by its task or interrupted)
leaves the batch at once; the others go on unchanged. Every number of a
scenario is the same as when it runs alone: the controllers compute each
joint independently, the dead zone and the fault overrides are element-wise,
each scenario's physics runs on its own ``MjData``, and the staging copies and
checks read the same doubles the per-scenario calls read.
"""
from __future__ import annotations

import copy
import ctypes
import pickle
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager

import numpy as np

from comet_sim import hydraulics
from comet_sim.base.config import ConfigError, as_config
from comet_sim.base.progress import Progress
from comet_sim.base.signals import Guard
from comet_sim.controllers.base import StackedView, StepResult, stack_controllers, stack_key, unstack_controllers
from comet_sim.controllers.heading import rpy_from_quat
from comet_sim.controllers.registry import check_controller, make_controller, resolve_controller
from comet_sim.gaits.stability import static_margins
from comet_sim.plants.comet3 import Comet3, step_period
from comet_sim.sim.faults import FaultSchedule
from comet_sim.sim.recorder import BatchRecorder
from comet_sim.sim.tasks import Task, make_task, overrides, precomputed_references
from comet_sim.sim.termination import (Termination, chassis_may_touch, command_cause, interrupted_cause,
                                       needs_exact_check, sensor_cause)

#: the largest batch :func:`run_walk_batch` accepts (about 3 MB of logs and MuJoCo data per
#: 60 s scenario: 256 scenarios stay under 1 GB)
MAX_BATCH = 256
#: Most scenarios in one batch on the MuJoCo Warp backend (its worlds; each scenario still keeps
#: a host MjData and its logs, about 3 MB for a 60 s walk).
MAX_BATCH_WARP = 8192


def check_batch(n: int, threads: int = 1, backend: str = "cpu") -> None:
    """ConfigError unless 1 <= n <= MAX_BATCH (MAX_BATCH_WARP on a warp backend) and 1 <= threads <= n,
    both integers."""
    cap = MAX_BATCH if backend == "cpu" else MAX_BATCH_WARP
    for name, v, hi, why in (("batch", n, cap, ""), ("threads", threads, n if _is_int(n) else cap,
                                                     " (at most one thread per scenario of the batch)")):
        if not _is_int(v):
            raise ConfigError(name, f"expected an integer, got {v!r}; allowed range [1, {hi}]{why}")
        if not 1 <= v <= hi:
            raise ConfigError(name, f"{v!r} is outside the allowed range [1, {hi}]{why}")


def _is_int(v) -> bool:
    return isinstance(v, (int, np.integer)) and not isinstance(v, bool)


def as_step_result(out) -> StepResult:
    """A controller's ``step`` value as a StepResult; a bare array is taken as ``u``
    (its feedback part, no delay compensation)."""
    if isinstance(out, tuple):
        return out
    u = np.asarray(out, dtype=float)
    return StepResult(u, u, np.zeros_like(u))


# ----------------------------------------------------------------------------- BLAS threads

def _blas_thread_setters() -> list:
    """(get, set) pairs of the OpenBLAS libraries loaded in this process (numpy's, scipy's)."""
    out, seen = [], set()
    try:
        with open("/proc/self/maps") as f:
            paths = {line.split()[-1] for line in f if "openblas" in line.lower() and "/" in line}
    except OSError:
        return out
    for p in sorted(paths):
        if p in seen:
            continue
        seen.add(p)
        try:
            lib = ctypes.CDLL(p)
        except OSError:
            continue
        for get, set_ in (("scipy_openblas_get_num_threads64_", "scipy_openblas_set_num_threads64_"),
                          ("scipy_openblas_get_num_threads", "scipy_openblas_set_num_threads"),
                          ("openblas_get_num_threads64_", "openblas_set_num_threads64_"),
                          ("openblas_get_num_threads", "openblas_set_num_threads")):
            g, s = getattr(lib, get, None), getattr(lib, set_, None)
            if g is not None and s is not None:
                g.restype, s.argtypes = ctypes.c_int, [ctypes.c_int]
                out.append((g, s))
                break
    return out


@contextmanager
def single_threaded_blas():
    """Run the block with OpenBLAS on one thread (restored after). The loop's matrices are tiny:
    BLAS worker threads only add hand-off latency and spin on the cores the physics needs."""
    pairs = _blas_thread_setters()
    before = [g() for g, _ in pairs]
    for _, s in pairs:
        s(1)
    try:
        yield
    finally:
        for (_, s), n in zip(pairs, before):
            s(n)


# ----------------------------------------------------------------------------- state staging

class StateGather:
    """Copies one scenario's MuJoCo state into a staging row with a single ``np.take``.

    The arrays read (qpos, qvel, xpos, xquat, site_xpos, subtree_com, actuator_velocity,
    sensordata) all live in the one contiguous buffer of an ``MjData``; a flat read-only
    view over that buffer and the element offsets of every quantity make the copy one call.
    Columns (:attr:`layout`): the logged part ``q`` (18) rad, ``xyz`` (3) m, ``quat`` (4)
    wxyz, ``feet`` (18) m, ``foot_force`` (6) N, ``com`` (3) m, ``act_vel`` (18), ``qpos``
    (nq); then the checked part ``y`` (18) raw pot readings, ``qvel`` (nv), ``chassis_z`` (1)
    m and ``chassis_rz`` (3), the chassis box's height and the z row of its rotation.
    """

    def __init__(self, robot, nq_max: int | None = None, nv_max: int | None = None):
        d, m = robot.d, robot.m
        cid = robot.chassis_id
        nq, nv = m.nq, m.nv
        nq_max, nv_max = nq_max or nq, nv_max or nv
        ar3 = np.arange(3)
        pad = lambda idx, n: np.concatenate([idx, np.full(n - len(idx), idx[-1])]) if n > len(idx) else idx
        parts = [("q", d.qpos, robot.qadr), ("xyz", d.xpos, cid * 3 + ar3), ("quat", d.xquat, cid * 4 + np.arange(4)),
                 ("feet", d.site_xpos, (robot.foot_site[:, None] * 3 + ar3).ravel()),
                 ("foot_force", d.sensordata, robot._touch_adr), ("com", d.subtree_com, cid * 3 + ar3),
                 ("act_vel", d.actuator_velocity, robot.act_id), ("qpos", d.qpos, pad(np.arange(nq), nq_max)),
                 ("y", d.sensordata, robot._pot_adr), ("qvel", d.qvel, pad(np.arange(nv), nv_max)),
                 ("chassis_z", d.geom_xpos, [robot.chassis_geom * 3 + 2]),
                 ("chassis_rz", d.geom_xmat, robot.chassis_geom * 9 + np.arange(6, 9))]
        arrays = [a for _, a, _ in parts]
        for a in arrays:
            if a.dtype != np.float64 or not a.flags.c_contiguous:
                raise TypeError("MjData arrays must be contiguous float64")
        addr = [a.ctypes.data for a in arrays]
        base = min(addr)
        first = arrays[addr.index(base)]
        span = max(ad + a.nbytes for ad, a in zip(addr, arrays)) - base
        if any((ad - base) % 8 for ad in addr) or span > m.nbuffer:
            raise ValueError("MjData arrays outside one buffer")
        self.view = np.lib.stride_tricks.as_strided(first, shape=(span // 8,), strides=(8,), writeable=False)
        idx, self.layout, c = [], {}, 0
        for (name, a, sub), ad in zip(parts, addr):
            sub = np.asarray(sub, dtype=np.intp).ravel()
            idx.append((ad - base) // 8 + sub)
            self.layout[name] = slice(c, c + len(sub))
            c += len(sub)
        self.index = np.concatenate(idx)
        self.width = c
        self.log_width = self.layout["qpos"].stop
        self.nq, self.nv = nq, nv

    def into(self, row: np.ndarray) -> None:
        self.view.take(self.index, out=row)


# ----------------------------------------------------------------------------- controllers

_PROTOTYPES: dict = {}
_MAX_PROTOTYPES = 16


def new_controller(cfg, ts: float):
    """Scenario ``cfg``'s controller: a copy of one built with the same name, period, parameters
    and look-ahead earlier in this process (the same numbers; building one solves Riccati
    equations and validates the parameters), else a new one."""
    try:
        key = (cfg.controller, float(ts), cfg.lookahead, pickle.dumps(cfg.controller_params or None))
    except Exception:       # parameters that do not pickle: build it
        key = None
    proto = _PROTOTYPES.get(key) if key is not None else None
    if proto is None:
        proto = make_controller(cfg.controller, ts=ts, params=cfg.controller_params or None, lookahead=cfg.lookahead)
        if key is None:
            return proto
        if len(_PROTOTYPES) >= _MAX_PROTOTYPES:
            _PROTOTYPES.pop(next(iter(_PROTOTYPES)))
        _PROTOTYPES[key] = proto
    return copy.deepcopy(proto)


class _Lane:
    """One scenario's objects and state in the batch."""
    __slots__ = ("i", "cfg", "robot", "ctrl", "view", "task", "faults", "term", "hook", "on_tick",
                 "status", "cause", "active", "K", "gather", "refs", "exact_sensors", "hooks", "after",
                 "get_term", "exact_term", "special", "warn", "ctrl_out", "act", "nstep", "m", "d", "plain",
                 "end", "ran")


def _other_controller(ctrl, cfg) -> tuple[str, int] | None:
    """(name, horizon) of a controller passed in that is not the scenario's own (checked by
    :func:`~comet_sim.controllers.registry.check_controller`); None where it is the scenario's
    (its name resolves to the scenario's ``family@level``)."""
    check_controller(ctrl)
    try:
        same = resolve_controller(ctrl.name).name == cfg.controller_spec().name
    except ConfigError:             # a name of the user's own
        same = False
    return None if same else (ctrl.name, int(ctrl.horizon))


def _stackable(ctrl) -> bool:
    return hasattr(ctrl, "n") and isinstance(getattr(ctrl, "n"), int) and hasattr(ctrl, "__dict__")


class _Group:
    """Running lanes whose controllers step as one: the stacked controller, the lanes' indices,
    and (where every lane's references are precomputed) their sensor reference arrays."""
    __slots__ = ("ctrl", "lanes", "idx", "all", "fast", "sensor", "h1")

    def __init__(self, ctrl, lanes, n_lanes):
        self.ctrl, self.lanes = ctrl, lanes
        self.idx = np.array([ln.i for ln in lanes], dtype=np.intp)
        self.all = len(lanes) == n_lanes and bool(np.all(self.idx == np.arange(n_lanes)))
        self.fast = all(ln.refs is not None for ln in lanes)
        self.sensor = [ln.refs[0] for ln in lanes] if self.fast else None
        self.h1 = int(lanes[0].task.horizon) + 1


def _groups(lanes: list, n_lanes: int) -> list:
    """The groups of the running lanes, by stack_key."""
    by_key: dict = {}
    for ln in lanes:
        key = stack_key(ln.ctrl) if _stackable(ln.ctrl) else ("single", id(ln))
        by_key.setdefault(key, []).append(ln)
    out = []
    for members in by_key.values():
        stacked = stack_controllers([ln.ctrl for ln in members]) if len(members) > 1 else members[0].ctrl
        for j, ln in enumerate(members):
            ln.view = ln.ctrl if stacked is ln.ctrl else StackedView(stacked, j, ln.ctrl.n, own=ln.ctrl)
        out.append(_Group(stacked, members, n_lanes))
    return out


def _step_chunk(pairs) -> None:
    for m, d, n in pairs:
        step_period(m, d, n)


def _per_lane(x, n):
    return x if isinstance(x, (list, tuple)) else [x] * n


def as_walk_configs(configs) -> list:
    """The scenarios of a batch as a list of :class:`~comet_sim.sim.scenario.WalkConfig`: each item
    a WalkConfig, or a mapping (a TOML tree or flat keys) validated by
    :func:`~comet_sim.sim.scenario.walk_config` (ConfigError naming the key); TypeError for one
    scenario passed bare, or an item of another type."""
    from collections.abc import Mapping

    from comet_sim.sim.scenario import WalkConfig
    if isinstance(configs, (WalkConfig, Mapping)):
        raise TypeError("run_walk_batch takes a list of scenarios, got one: pass [cfg] (or use run_walk(cfg))")
    out = []
    for i, c in enumerate(configs):
        try:
            out.append(as_walk_config(c))
        except TypeError as e:
            raise TypeError(f"scenario {i}: {e}") from None
    return out


def as_walk_config(cfg):
    """One scenario: a :class:`~comet_sim.sim.scenario.WalkConfig`, or one built from a mapping of
    its keys by :func:`~comet_sim.sim.scenario.walk_config` (:func:`~comet_sim.base.config.as_config`)."""
    from comet_sim.sim.scenario import WalkConfig, walk_config
    return as_config(WalkConfig, cfg, walk_config)


def run_walk_batch(configs, *, threads: int = 1, quiet: bool = True, robots=None, controllers=None,
                   tasks=None, sensor_hooks=None, on_tick=None, backend: str = "cpu") -> list:
    """Simulate the walking scenarios ``configs`` in lock step; one WalkResult each, in order.

    ``configs``: a list of :class:`~comet_sim.sim.scenario.WalkConfig`, or of mappings of their
    keys (:func:`as_walk_configs`).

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
    ``backend``: ``"cpu"`` (MuJoCo C, bit-identical to a single run), ``"warp"`` (MuJoCo Warp on a
    CUDA device) or ``"warp-cpu"`` (MuJoCo Warp on Warp's CPU device), see
    :mod:`comet_sim.sim.warp_backend`.
    """
    from comet_sim.sim.warp_backend import check_backend
    configs = as_walk_configs(configs)
    check_backend(backend, configs)
    check_batch(len(configs), threads, backend)
    with single_threaded_blas():
        return _run(configs, threads, quiet, robots, controllers, tasks, sensor_hooks, on_tick, backend)


def _run(configs, threads, quiet, robots, controllers, tasks, sensor_hooks, on_tick, backend="cpu") -> list:
    from comet_sim.sim.walk import WalkResult
    N = len(configs)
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
        ln.robot = robots[i] if robots[i] is not None else Comet3(cfg.plant_config())
        ln.ran = None if controllers[i] is None else _other_controller(controllers[i], cfg)
        ln.ctrl = controllers[i] if controllers[i] is not None else new_controller(cfg, ln.robot.control_period)
        if tasks is None:
            ln.task = make_task(cfg, ln.robot, ln.ctrl)
        elif callable(tasks):
            ln.task = tasks(cfg, ln.robot, ln.ctrl)
        else:
            ln.task = tasks[i]
        ln.K = int(ln.task.n_ticks)
        h = getattr(ln.task, "horizon", None)
        if h is not None and int(h) != int(ln.ctrl.horizon):
            raise ConfigError("task", f"{type(ln.task).__name__}.horizon is {h!r}, but the controller "
                                      f"{ln.ctrl.name} takes r(k..k+{int(ln.ctrl.horizon)}): set the task's "
                                      f"horizon to the controller's ({int(ln.ctrl.horizon)})")
        lanes.append(ln)
    nq_max = max(ln.robot.m.nq for ln in lanes)
    nv_max = max(ln.robot.m.nv for ln in lanes)
    for ln in lanes:
        ln.gather = StateGather(ln.robot, nq_max, nv_max)
    W = lanes[0].gather.width
    L = lanes[0].gather.layout
    rec = BatchRecorder([ln.K for ln in lanes], L, lanes[0].gather.log_width, [ln.ctrl for ln in lanes],
                        [ln.task.times() for ln in lanes],
                        [precomputed_references(ln.task) is None for ln in lanes])
    S = np.zeros((N, W))                 # the staging rows: each scenario's state after its last period
    Y = np.zeros((N, 18))                # readings given to the controllers (after dropout holds and hooks)
    Yhold = np.zeros((N, 18))
    RPY = np.zeros((N, 3))               # body angles after the last period (logged with the next tick)
    Z0, FALL, DROP = np.zeros(N), np.zeros(N), np.zeros(N)
    HALF, TOP = np.zeros((N, 3)), np.zeros(N)    # the chassis box and the ground's top (chassis_may_touch)
    next_fault = np.full(N, np.inf)
    TT = np.full((max(ln.K for ln in lanes) + 1, N), np.inf)      # tick times (inf past a scenario's end)
    for ln in lanes:
        TT[:ln.K, ln.i] = rec.t[ln.i][:ln.K]
    for ln in lanes:
        i, robot, task = ln.i, ln.robot, ln.task
        s = robot.sensors()
        ln.ctrl.reset(s["y"])
        Yhold[i] = s["y"]
        ln.faults = FaultSchedule(ln.cfg.faults, stuck[i], dropout[i])
        next_fault[i] = ln.faults.pending[0].time if ln.faults.pending else np.inf
        ln.status, ln.cause, ln.end = "ok", None, None
        ln.term = Termination(ln.cfg, robot)
        RPY[i] = ln.term.rpy
        Z0[i], FALL[i], DROP[i] = ln.term.z0, ln.term.fall, ln.cfg.fall_drop_m
        ln.hook, ln.on_tick = hooks[i], ticks[i]
        ln.active = ln.K > 0
        ln.refs = precomputed_references(task)
        ln.hooks = ln.refs is None or overrides(task, "before_step")
        ln.exact_sensors = ln.hooks or robot._noise is not None or robot._quant is not None \
            or robot.cfg.sensors.gyro_noise_rad_s > 0
        ln.after, ln.get_term = overrides(task, "after_step"), overrides(task, "get_termination")
        ln.exact_term = ln.term.ground is not None
        ln.special = ln.exact_sensors or ln.hook is not None
        ln.warn = robot._warning_number
        ln.ctrl_out, ln.act = robot.d.ctrl, robot.act_id
        ln.m, ln.d, ln.nstep = robot.m, robot.d, robot.nstep
        ln.plain = ln.on_tick is None and not ln.after and not ln.exact_term
        HALF[i], TOP[i] = robot.chassis_ground_bound()
        ln.gather.into(S[i])
    dz = np.array([ln.robot.dead_zone for ln in lanes])[:, None]
    Y_COL, QPOS, QVEL, Z_COL = L["y"], L["qpos"], L["qvel"], L["xyz"].start + 2
    QUAT, CZ, CRZ = L["quat"], L["chassis_z"].start, L["chassis_rz"]
    LOGW = lanes[0].gather.log_width
    Kmax = max(ln.K for ln in lanes)
    label = f"walk {configs[0].controller}" if N == 1 else f"walk batch of {N}"
    bar = Progress(Kmax, label, enabled=not quiet)
    pool = ThreadPoolExecutor(threads) if threads > 1 and backend == "cpu" else None
    device = None
    if backend != "cpu":
        from comet_sim.sim.warp_backend import WarpPhysics
        device = WarpPhysics([ln.m for ln in lanes], [ln.d for ln in lanes],
                             device="cpu" if backend == "warp-cpu" else "cuda")
    U = np.zeros((N, 18))
    UH = np.zeros((N, 18))
    running = [ln for ln in lanes if ln.active]
    run_idx, k_end, any_get_term = _running_state(running)
    groups = _groups(running, N)
    try:
        with Guard() as intr:
            for k in range(Kmax):
                if not running:
                    break
                changed = False
                if k >= k_end:
                    for ln in running:
                        if k >= ln.K:
                            ln.active, changed = False, True
                if changed:
                    running, groups = _regroup(groups, running, N)
                    run_idx, k_end, any_get_term = _running_state(running)
                    changed = False
                    if not running:
                        break
                # 1. faults, sensors, references
                due = np.flatnonzero(next_fault <= TT[k] + 1e-9)
                for i in due.tolist():
                    ln = lanes[i]
                    if ln.active:
                        ln.faults.apply(rec.t[i][k], ln.robot)
                        next_fault[i] = ln.faults.pending[0].time if ln.faults.pending else np.inf
                Y[:] = np.where(dropout, Yhold, S[:, Y_COL])
                refs = {}
                for ln in running:
                    if not ln.special:
                        continue
                    i, robot, tk = ln.i, ln.robot, rec.t[ln.i][k]
                    if ln.exact_sensors:
                        if ln.hooks or ln.after or ln.on_tick is not None:
                            ln.gather.into(S[i])          # a hook may have touched the state
                        s = robot.sensors()
                        y = np.where(ln.faults.dropout, Yhold[i], s["y"])
                    else:
                        y = Y[i]
                    if ln.hook is not None:
                        y = ln.hook(k, y)
                    Y[i] = y
                    if ln.hooks:
                        ln.task.before_step(k, tk, robot, s)
                        refs[i] = ln.task.reference(k, tk, robot, s)
                Yhold[:] = Y
                bad = ~np.isfinite(Y[run_idx]).all(axis=1)
                if bad.any():
                    for i in run_idx[bad].tolist():
                        ln = lanes[i]
                        ln.status, ln.cause = "diverged", sensor_cause(Y[i], rec.t[i][k])
                        ln.active = False
                    running, groups = _regroup(groups, running, N)
                    run_idx, k_end, any_get_term = _running_state(running)
                    if not running:
                        break
                # 2. controllers, one step per group
                for g in groups:
                    m = len(g.lanes)
                    if g.fast:
                        r = g.sensor[0][k:k + g.h1] if m == 1 else np.concatenate([a[k:k + g.h1] for a in g.sensor],
                                                                                 axis=1)
                    elif m == 1:
                        r = refs[g.lanes[0].i]
                    else:       # a task's own references beside precomputed ones (e.g. a slope and a flat walk)
                        r = np.concatenate([refs[ln.i] if ln.refs is None else ln.refs[0][k:k + g.h1]
                                            for ln in g.lanes], axis=1)
                    if m == 1:
                        i = g.lanes[0].i
                        res = as_step_result(g.ctrl.step(Y[i], r))
                        U[i], UH[i] = res.u, res.u_hyd
                    else:
                        res = as_step_result(g.ctrl.step(Y.reshape(-1) if g.all else Y[g.idx].reshape(-1), r))
                        if g.all:
                            U[:] = np.reshape(res.u, (m, 18))
                            UH[:] = np.reshape(res.u_hyd, (m, 18))
                        else:
                            U[g.idx] = np.reshape(res.u, (m, 18))
                            UH[g.idx] = np.reshape(res.u_hyd, (m, 18))
                # 3. stuck valves, command check, dead zone, valves
                Uo = np.where(np.isnan(stuck), U, stuck)
                V = hydraulics.dead_zone(Uo, dz)
                bad = ~np.isfinite(Uo.sum(axis=1))
                # 4. the tick's state logs (the state before the period is simulated), command check, valves
                rec.log(k, S[:, :LOGW], Y, Uo, UH, RPY)
                any_bad = bool(bad[run_idx].any())
                stepping = []
                for ln in running:
                    i = ln.i
                    if any_bad and bad[i]:
                        cause = command_cause(Uo[i], rec.t[i][k])
                        if cause:
                            ln.status, ln.cause, ln.active, changed = "diverged", cause, False, True
                            continue
                    ln.ctrl_out[ln.act] = V[i]
                    if ln.refs is None:          # a task's own code: before the physics, whatever it reads
                        rec.log_refs(k, i, ln.task.joint_reference(k), refs[i][0])
                    stepping.append(ln)
                idx = run_idx if len(stepping) == len(running) else np.array([ln.i for ln in stepping], dtype=np.intp)

                def tick_logs(k=k, idx=idx, groups=groups):
                    """The tick's controller logs, which the physics neither reads nor writes."""
                    for g in groups:
                        rec.log_controller(k, g.idx, g.ctrl, len(g.lanes))
                    if len(idx):
                        rec.n[idx] = k + 1
                        rec.accumulate_fuzzy(k, idx)
                # 5. physics of the period, with the logs written meanwhile
                if device is not None:
                    tick_logs()
                    device.step(stepping, stepping[0].nstep if stepping else 0)
                else:
                    run_period(pool, [(ln.m, ln.d, ln.nstep) for ln in stepping], threads, meanwhile=tick_logs)
                # 6. observers, task hooks, termination
                flag, plain = [], []
                for ln in stepping:
                    i = ln.i
                    ln.gather.into(S[i])
                    if ln.plain:                 # no hooks: angles and chassis screened for all at once below
                        plain.append(i)
                        if ln.warn.any():
                            flag.append(ln)
                        continue
                    robot = ln.robot
                    if ln.on_tick is not None:
                        ln.on_tick(k, robot.time, robot, ln.view)
                    if ln.after:
                        ln.task.after_step(k, robot.time, robot)
                    if ln.exact_term:
                        flag.append(ln)
                        continue
                    RPY[i] = robot.roll_pitch_yaw()
                    if ln.warn.any() or robot.chassis_touches_ground():
                        flag.append(ln)
                if plain:
                    RPY[plain] = [rpy_from_quat(q) for q in S[plain, QUAT].tolist()]
                    near = chassis_may_touch(S[plain, CZ], S[plain, CRZ], HALF[plain], TOP[plain])
                    if near.any():
                        for i in np.asarray(plain)[near].tolist():
                            if lanes[i].robot.chassis_touches_ground():
                                flag.append(lanes[i])
                flagged = {ln.i for ln in flag}
                if stepping:
                    screen = needs_exact_check(S[idx, QPOS], S[idx, QVEL], RPY[idx], S[idx, Z_COL],
                                               FALL[idx], Z0[idx], DROP[idx])
                    if screen.any():
                        flagged |= set(idx[screen].tolist())
                for ln in (stepping if flagged or any_get_term or intr.hit else ()):
                    robot, stop = ln.robot, None
                    if ln.i in flagged:
                        stop = ln.term.after_period(robot)
                        RPY[ln.i] = ln.term.rpy
                    if stop is None and ln.get_term:
                        stop = task_stop(ln.task, ln.task.get_termination(k, robot.time, robot))
                    if stop is None and intr.hit:
                        stop = ("interrupted", interrupted_cause(intr.name, robot.time))
                    if stop is not None:
                        ln.status, ln.cause = stop
                        ln.active, changed = False, True
                        # the state that stopped it, after the period (the logs hold the state before)
                        ln.end = {"t": float(rec.t[ln.i][k]) + ln.robot.control_period,
                                  "xyz": S[ln.i, L["xyz"]].copy(), "rpy": RPY[ln.i].copy()}
                if changed:
                    running, groups = _regroup(groups, running, N)
                    run_idx, k_end, any_get_term = _running_state(running)
                if k % 25 == 0:
                    bar.update(k + 1, f"t={rec.t[0][k]:5.1f}s" if N == 1 else f"{len(running)} running")
    finally:
        if pool is not None:
            pool.shutdown(wait=True)
        for g in groups:
            unstack_controllers(g.ctrl, [ln.ctrl for ln in g.lanes])
    n_last = int(rec.n.max())
    bar.update(n_last, f"t={n_last * lanes[0].robot.control_period:5.1f}s")   # 100 % when the runs finished
    bar.close()
    wall = time.perf_counter() - wall0
    out = []
    for ln in lanes:
        n = int(rec.n[ln.i])
        f = rec.result_fields(ln.i, None if ln.refs is None else (ln.refs[1], ln.refs[0]),
                              None if ln.gather.nq == nq_max else ln.gather.nq)
        com = f.pop("com")
        contact = ln.task.contact_plan(n)
        margin = np.concatenate([static_margins(f["feet"][i:min(i + 1000, n)], contact[i:i + 1000],
                                                com[i:min(i + 1000, n)])
                                 for i in range(0, n, 1000)]) if n else np.zeros(0)   # chunks bound memory
        out.append(WalkResult(cfg=ln.cfg, margin=margin, contact=contact, gait_period=ln.task.gait_period,
                              gait_start=ln.task.gait_start, status=ln.status, cause=ln.cause, end=ln.end,
                              wall_time_s=wall, fault_times=ln.faults.times, task_log=ln.task.result_log(n),
                              controller_name=None if ln.ran is None else ln.ran[0],
                              controller_horizon=None if ln.ran is None else ln.ran[1],
                              **f, **rec.fuzzy_views(ln.i, ln.ctrl)))
    return out


#: the statuses a task's get_termination may end a scenario with (a run's statuses, RunStatus)
TASK_STATUSES = ("ok", "fell", "diverged", "interrupted")


def task_stop(task, stop):
    """What ``task.get_termination`` returned, checked: None (go on) or ``(status, cause)`` with a
    status of :data:`TASK_STATUSES` and a text cause; ConfigError (field ``task``) otherwise."""
    if stop is None:
        return None
    ok = isinstance(stop, (tuple, list)) and len(stop) == 2 and stop[0] in TASK_STATUSES \
        and isinstance(stop[1], str)
    if not ok:
        raise ConfigError("task", f"{type(task).__name__}.get_termination returned {stop!r}: expected None "
                                  f"to go on, or (status, cause) with status {', '.join(TASK_STATUSES)} and "
                                  "the cause as text")
    return stop[0], stop[1]


def _running_state(running):
    """(indices, first end tick, any task with its own termination) of the running lanes."""
    return (np.array([ln.i for ln in running], dtype=np.intp), min((ln.K for ln in running), default=0),
            any(ln.get_term for ln in running))


def run_period(pool, items, workers: int, meanwhile=None) -> None:
    """Step every ``(m, d, nstep)`` of ``items`` by one control period, in this thread and
    ``workers - 1`` threads of ``pool``; each thread takes the next scenario as it frees up
    (one shared iterator: its ``next`` is atomic under the GIL), so a slow scenario or a
    thread the machine descheduled does not leave the other idle. Each scenario's physics is
    its own, so the results do not depend on which thread ran it. Without a pool, or with one
    worker or one scenario, everything runs in this thread.

    ``meanwhile()``, if given, runs in this thread before it joins the stepping, once a pool
    thread has started (that thread needs the GIL only until its first ``mj_step``, which
    releases it): Python work that neither reads nor writes the scenarios' physics overlaps
    it. Without a pool it runs first."""
    if pool is None or workers < 2 or len(items) < 2:
        if meanwhile is not None:
            meanwhile()
        _step_chunk(items)
        return
    it = iter(items)
    started = threading.Event() if meanwhile is not None else None    # only where something waits on it

    def work():
        if started is not None:
            started.set()
        for m, d, n in it:
            step_period(m, d, n)
    futs = [pool.submit(work) for _ in range(min(workers, len(items)) - 1)]
    try:
        if started is not None:
            started.wait()
            meanwhile()
        work()
    finally:
        for f in futs:
            f.result()


def _regroup(groups, running, n_lanes):
    """Write every group's controller state back and regroup the lanes still running."""
    for g in groups:
        unstack_controllers(g.ctrl, [ln.ctrl for ln in g.lanes])
    running = [ln for ln in running if ln.active]
    return running, _groups(running, n_lanes)

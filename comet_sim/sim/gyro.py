r"""The MEMS gyroscope loop: the eq.-2 plant in MuJoCo under the adaptive fuzzy controller.

Fei, Juan & Li (2011), section 4; equations, parameters and the readings
chosen are in ``docs/papers.md#gyroscope-paper``. The plant (reference,
initial state, parameter variation, disturbances) is
:mod:`comet_sim.plants.gyro`; the controller is
:mod:`comet_sim.controllers.mems_afc`. A scenario is a :class:`GyroConfig`;
:func:`simulate` runs it and :func:`compute_metrics` scores it. Nothing here
writes a file (that is :mod:`comet_sim.output.gyro`).

Numerics
--------
MuJoCo's RK4 integrator, timestep ``h`` (default 2.5e-4: 3745 steps per
0.936-time-unit period of x_m, 25 steps per period of the fastest
disturbance, 1000 rad per unit). The binding limit is the tanh compensator:
its gain kd * p22 = 150 * 25 = 3750 on e_dot makes the sampled loop unstable
near h = 2 / 3750 = 5.3e-4 (at h = 1e-3 the input total variation jumps a
hundredfold), and 2.5e-4 is half that limit. Measured on fuzzy-sc-tanh, f1,
variation 0, 15 time units, window [5, 15]: h = 5e-4 / 2.5e-4 / 1.25e-4 give
rms_error x 0.004938 / 0.004953 / 0.004960 and y 0.003496 / 0.003486 /
0.003484, i.e. halving the default changes it by 0.15 % and 0.06 %;
tests/test_mems_targets.py asserts < 2 % on the CLI-default scenario.

The controller is evaluated at every physics step and held over it (the
paper's controller is continuous-time). The Coriolis force
2 Omega_z [y_dot, -x_dot] has no passive MuJoCo element (it is
skew-symmetric), so it is written to ``qfrc_applied`` before each step,
evaluated at the step's mid-point velocity estimate ``v + h/2 a`` (a from
eq. 2 at the step start), and the disturbance at the step's mid-point time
``t + h/2``; both make these held forces second-order accurate. The open-loop
plant then matches ``solve_ivp`` of eq. 2 (rtol 1e-10) over 10 time units to
4e-8 in x and 8e-8 in y (holding the step-start velocity instead: 6e-5 and
9e-5, first order); tests/test_mems.py asserts 1e-4.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from collections.abc import Mapping
from typing import Any, Callable

import mujoco
import numpy as np

from comet_sim.controllers.mems_afc import FUZZY_INPUTS, VARIANTS, AFCParams, MemsAFC, params_dict

import comet_sim.base.signals as signals
from comet_sim.base.config import ConfigError, as_config, field_range, from_dict, to_dict, validate_fields
from comet_sim.base.status import RunStatus
from comet_sim.plants.gyro import (A1, A2, DISTURBANCES, NOMINAL, Q0, QD0, W1, W2, PlantParams,
                                   apply_params, disturbance, load_model, reference, vary_params)

__all__ = ["GyroConfig", "config_from_mapping", "GyroResult", "simulate", "compute_metrics",
           "DIVERGED_LIMIT", "MJ_MAXVAL"]


@dataclass
class GyroConfig:
    """One gyroscope run (CLI options and TOML keys share these names)."""

    controller: str = field(default="fuzzy-sc-tanh", metadata=field_range(choices=VARIANTS))
    disturbance: str = field(default="f1", metadata=field_range(choices=tuple(DISTURBANCES)))
    variation: float = field(default=0.1, metadata=field_range(0.0, 0.5))
    duration: float = field(default=30.0, metadata=field_range(0.0, 1.0e5, lo_open=True))
    seed: int = field(default=0, metadata=field_range(0, 2**63 - 1))
    timestep: float = field(default=2.5e-4, metadata=field_range(0.0, 1e-2, lo_open=True))
    t0: float = field(default=5.0, metadata=field_range(0.0, None))
    fuzzy_input: str = field(default="q_qdot", metadata=field_range(choices=FUZZY_INPUTS))
    gamma: float = field(default=600.0, metadata=field_range(0.0, None))
    kd: float = field(default=150.0, metadata=field_range(0.0, None))
    csv_stride: int = field(default=5, metadata=field_range(1, None))

    #: ``__post_init__`` validates (from_dict does not repeat it), so a config built in Python
    #: is refused with the same ConfigError as one read from TOML or the command line.
    VALIDATES_ON_INIT = True

    def __post_init__(self):
        validate_fields(self)
        self.validate()

    def validate(self) -> None:
        if not self.t0 < self.duration:
            raise ConfigError("t0", f"window start {self.t0:g} must be below duration {self.duration:g}")
        n = self.duration / self.timestep
        if n > 5e7:
            raise ConfigError("timestep", f"duration/timestep = {n:.3g} steps is too many (max 5e7)")


def config_from_mapping(data: dict) -> GyroConfig:
    """Validated :class:`GyroConfig` from a mapping (TOML table or CLI options)."""
    return from_dict(GyroConfig, data)


@dataclass
class GyroResult:
    """Arrays of one run (one row per physics step, state before the step) and metrics."""

    config: GyroConfig
    params: PlantParams
    arrays: dict
    metrics: dict
    theta: np.ndarray
    status: RunStatus = RunStatus.OK
    #: what left its bounds when the run diverged (the metrics' ``cause`` adds the time)
    divergence: str | None = None

    @property
    def interrupted(self) -> bool:
        return self.status is RunStatus.INTERRUPTED

    @property
    def diverged(self) -> bool:
        return self.status is RunStatus.DIVERGED

    @property
    def exit_code(self) -> int:
        return self.status.exit_code


#: |x| or |y| at or beyond this (or NaN) at a step's start: the run diverged.
DIVERGED_LIMIT = 1e3
#: MuJoCo's mjMAXVAL: a control, velocity or acceleration at or beyond it (or NaN) is refused by
#: ``mj_step`` (it warns on stderr, then ignores the control or resets the data). The loop checks
#: them against it before each step, so such a run ends as diverged with nothing handed to MuJoCo,
#: and checks MuJoCo's warning counters after each step for anything that still got through.
MJ_MAXVAL = 1e10
_BAD_WARNINGS = (mujoco.mjtWarning.mjWARN_BADQPOS, mujoco.mjtWarning.mjWARN_BADQVEL,
                 mujoco.mjtWarning.mjWARN_BADQACC, mujoco.mjtWarning.mjWARN_BADCTRL)


def _mujoco_warning(data) -> str | None:
    """MuJoCo's text of the first bad-value warning ``data`` counts, if any."""
    for w in _BAD_WARNINGS:
        stat = data.warning[int(w)]
        if stat.number:
            return "MuJoCo: " + mujoco.mju_warningText(int(w), int(stat.lastinfo)).rstrip(". ")
    return None


def simulate(cfg: GyroConfig | Mapping[str, Any], *, stop: Callable[[], bool] | None = None,
             params: PlantParams | None = None, record_theta_every: int = 0,
             coriolis_midpoint: bool = True) -> GyroResult:
    """Run one scenario; no files are written.

    ``stop`` is polled after every step (a :func:`comet_sim.base.signals.guard`).
    ``params`` overrides the plant (otherwise NOMINAL varied by cfg.variation/seed).
    ``record_theta_every`` > 0 keeps Theta every that many steps in
    ``arrays['theta']``. ``coriolis_midpoint=False`` holds the Coriolis force at
    the step-start velocity (only for the numerics study). ``cfg`` may also be a mapping of
    its keys (validated as :func:`config_from_mapping` validates it).

    The run diverges (``status`` DIVERGED, the arrays end before the step it happened at) the
    step |x| or |y| reaches :data:`DIVERGED_LIMIT`, or the velocity, the control input or the
    acceleration of eq. 2 reaches :data:`MJ_MAXVAL` (or any is NaN), or MuJoCo still counts a
    bad-value warning after a step; ``divergence`` says which, the metrics' ``cause`` when.
    """
    cfg = as_config(GyroConfig, cfg)
    p = params if params is not None else vary_params(NOMINAL, cfg.variation, cfg.seed)
    h = cfg.timestep
    model = load_model()
    apply_params(model, p, h)
    data = mujoco.MjData(model)
    data.qpos[:] = Q0
    data.qvel[:] = QD0
    mujoco.mj_forward(model, data)
    ctrl = MemsAFC(cfg.controller, AFCParams(gamma=cfg.gamma, kd=cfg.kd, fuzzy_input=cfg.fuzzy_input))
    dist = disturbance(cfg.disturbance)
    n = int(round(cfg.duration / h))
    t = np.arange(n) * h
    qm_all, qmd_all = reference(t)
    # one row per step: x, y, xd, yd, ux, uy, s_x, s_y, uc_x, uc_y (state before the step)
    rec = np.empty((n, 10))
    thetas = []
    wz2 = 2.0 * p.omega_z
    interrupted = diverged = False
    divergence = None
    k_end = n
    bad_counts = [data.warning[int(w)] for w in _BAD_WARNINGS]    # live views of MuJoCo's counters
    qpos, qvel, ctrl_in, qfrc = data.qpos, data.qvel, data.ctrl, data.qfrc_applied
    ax, wx, ay, wy = dist.ax, dist.wx, dist.ay, dist.wy
    dxx, dxy, dyy, wx2, wxy, wy2 = p.dxx, p.dxy, p.dyy, p.wx2, p.wxy, p.wy2
    step = ctrl.step
    mj_step = mujoco.mj_step
    sin, cos = math.sin, math.cos
    half_h = 0.5 * h
    for k in range(n):
        x, y = qpos.tolist()
        vx, vy = qvel.tolist()
        # each check also catches NaN; a diverged run keeps the rows before step k
        if not (abs(x) < DIVERGED_LIMIT and abs(y) < DIVERGED_LIMIT):
            diverged, k_end = True, k
            break
        if not (abs(vx) < MJ_MAXVAL and abs(vy) < MJ_MAXVAL):
            diverged, k_end = True, k
            divergence = f"velocity ({vx:.6g}, {vy:.6g}) not finite or beyond {MJ_MAXVAL:g}"
            break
        uk = step(qpos.copy(), qvel.copy(), qm_all[k], qmd_all[k], h)
        ux, uy = uk.tolist()
        if not (abs(ux) < MJ_MAXVAL and abs(uy) < MJ_MAXVAL):
            diverged, k_end = True, k
            divergence = f"control input u ({ux:.6g}, {uy:.6g}) not finite or beyond {MJ_MAXVAL:g}"
            break
        tm = k * h + half_h
        fx, fy = ax * sin(wx * tm), ay * cos(wy * tm)
        # eq. 2 at the step start (MuJoCo's qacc up to the Coriolis term's velocity)
        axx = ux + fx + wz2 * vy - dxx * vx - dxy * vy - wx2 * x - wxy * y
        ayy = uy + fy - wz2 * vx - dxy * vx - dyy * vy - wxy * x - wy2 * y
        if not (abs(axx) < MJ_MAXVAL and abs(ayy) < MJ_MAXVAL):
            diverged, k_end = True, k
            divergence = f"acceleration ({axx:.6g}, {ayy:.6g}) not finite or beyond {MJ_MAXVAL:g}"
            break
        if coriolis_midpoint:  # velocity at mid-step from eq. 2 at the step start
            vmx, vmy = vx + half_h * axx, vy + half_h * ayy
        else:
            vmx, vmy = vx, vy
        ctrl_in[0] = ux
        ctrl_in[1] = uy
        qfrc[0] = fx + wz2 * vmy
        qfrc[1] = fy - wz2 * vmx
        mj_step(model, data)
        if bad_counts[0].number or bad_counts[1].number or bad_counts[2].number or bad_counts[3].number:
            diverged, k_end = True, k         # MuJoCo refused the step (and may have reset the data)
            divergence = _mujoco_warning(data)
            break
        last = ctrl.last
        sx, sy = last["s"].tolist()
        cx, cy = last["u_c"].tolist()
        rec[k] = (x, y, vx, vy, ux, uy, sx, sy, cx, cy)
        if record_theta_every and k % record_theta_every == 0:
            thetas.append(ctrl.theta.copy())
        if stop is not None and stop():
            interrupted, k_end = True, k + 1
            break
    r = rec[:k_end]
    sl = slice(0, k_end)
    arrays = dict(t=t[sl], q=r[:, 0:2], qd=r[:, 2:4], qm=qm_all[sl], qmd=qmd_all[sl], u=r[:, 4:6],
                  s=r[:, 6:8], u_c=r[:, 8:10], q_final=data.qpos.copy(), qd_final=data.qvel.copy())
    arrays["u_d"] = arrays["u"] - arrays["u_c"]
    if record_theta_every:
        arrays["theta"] = np.array(thetas)
    if divergence is not None and divergence.startswith("MuJoCo"):   # the state after a refused step is unknown
        arrays["q_final"] = np.full(2, np.nan)
        arrays["qd_final"] = np.full(2, np.nan)
    res = GyroResult(cfg, p, arrays, {}, ctrl.theta.copy(), RunStatus.of(diverged=diverged, interrupted=interrupted),
                     divergence)
    res.metrics = compute_metrics(res)
    return res


def _rms(a) -> float:
    a = np.asarray(a, dtype=float)
    return float(np.sqrt(np.mean(a * a))) if a.size else float("nan")


def _xy(v) -> dict:
    return {"x": float(v[0]), "y": float(v[1])}


def _cause(res: GyroResult, t_end: float) -> str | None:
    if res.diverged:
        if res.divergence:
            return f"{res.divergence} at t={t_end:g}"
        return f"|x| or |y| reached {DIVERGED_LIMIT:g} (or NaN) at t={t_end:g}"
    if res.interrupted:
        return f"interrupted by {signals.name(signals.received() or signals.signal.SIGINT)} at t={t_end:g}"
    return None


def compute_metrics(res: GyroResult) -> dict:
    """Metrics over the window [t0, duration] (peak input over the whole run).

    rms_error: RMS of e = q_m - q; peak_input: max |u|; input_total_variation:
    sum |u[k+1] - u[k]| over the window (the chattering measure); sliding_rms:
    RMS of s = e^T P bc per axis; theta_max_abs: max |Theta| at the end.
    """
    cfg, a = res.config, res.arrays
    t = a["t"]
    w = t >= cfg.t0 - 1e-12
    e = a["qm"] - a["q"]
    u = a["u"]
    uw = u[w]
    tv = np.abs(np.diff(uw, axis=0)).sum(axis=0) if len(uw) > 1 else np.zeros(2)
    dist = disturbance(cfg.disturbance)
    return {
        "rms_error": _xy([_rms(e[w, 0]), _rms(e[w, 1])]),
        "max_abs_error_window": _xy(np.abs(e[w]).max(axis=0) if w.any() else [math.nan] * 2),
        "window": [float(cfg.t0), float(cfg.duration)],
        "peak_input": _xy(np.abs(u).max(axis=0) if len(u) else [math.nan] * 2),
        "input_total_variation": _xy(tv),
        "sliding_rms": _xy([_rms(a["s"][w, 0]), _rms(a["s"][w, 1])]),
        "theta_max_abs": float(np.abs(res.theta).max()),
        "interrupted": bool(res.interrupted),
        "diverged": bool(res.diverged),
        "steps": int(len(t)),
        "t_end": float(t[-1] + cfg.timestep) if len(t) else 0.0,
        "cause": _cause(res, float(t[-1] + cfg.timestep) if len(t) else 0.0),
        "units": "non-dimensional, as eq. 2: time (t_end, window) in 1/w0, errors in q0, inputs in q0 w0^2",
        "scenario": {
            "config": to_dict(cfg),
            "plant": dataclasses.asdict(res.params),
            "disturbance": dataclasses.asdict(dist),
            "controller_params": params_dict(AFCParams(gamma=cfg.gamma, kd=cfg.kd, fuzzy_input=cfg.fuzzy_input)),
            "reference": {"x_m": f"{A1:g} sin({W1:g} t)", "y_m": f"{A2:g} sin({W2:g} t)"},
            "initial_state": [*Q0, *QD0],
            "integrator": "mujoco RK4; control held per step; Coriolis at mid-step velocity",
        },
    }

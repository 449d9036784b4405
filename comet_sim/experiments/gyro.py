r"""MEMS gyroscope runtime: the eq.-2 plant in MuJoCo under the adaptive fuzzy controller.

Fei, Juan & Li (2011), section 4; equations, parameters and the readings
chosen are in ``docs/papers.md#gyroscope-paper``. The plant is
``models/mems_gyro.xml`` (its comments derive the tendon coupling); the
controller is :mod:`comet_sim.controllers.mems_afc`.

Scenario
--------
* reference  x_m = sin(6.71 t),  y_m = 1.2 sin(5.11 t);
* initial state [x, y, x_dot, y_dot] = [1, 0, 0, 0];
* parameter variation: each of wx^2, wy^2, dxx, dyy (spring and damping) and
  wxy, dxy (coupling) is multiplied by an independent factor
  ``1 + variation * U(-1, 1)`` drawn from ``numpy.random.default_rng(seed)``
  in that order (:func:`vary_params`); variation 0 is the nominal plant;
* disturbance f(t) added to the right-hand side of eq. 2 (a generalised force
  beside u), one of :data:`DISTURBANCES`.

Disturbance readings (the extraction lost parts of the arguments)
------------------------------------------------------------------
``none``      f = 0.
``f1``        f = [10 sin(pi t / 4), 10 cos(pi t / 5)]: the text shows
              "10 sin( ), 10 cos(t )" with a stray "4" and "5"; the lost
              glyphs are read as pi and fraction bars
              (``docs/papers.md#gyroscope-readings``).
``f2``        f = [10 sin(500 t), 10 cos(1000 t)] (legible in the text).
``f2-large``  f = [100 sin(500 t), 100 cos(1000 t)] (the robustness case;
              amplitude 100 legible, arguments read as for f2).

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

Outputs (:func:`write_outputs`)
-------------------------------
``timeseries.csv`` (t,x,y,xd,yd,xm,ym,ux,uy,s_x,s_y; every ``csv_stride``-th
step), ``metrics.json`` (byte-deterministic except the ``wall`` key),
``run.rrd`` (rerun) and ``report.html``.
"""
from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import mujoco
import numpy as np

from comet_sim import models
from comet_sim.controllers.mems_afc import FUZZY_INPUTS, VARIANTS, AFCParams, MemsAFC, params_dict

import comet_sim.base.signals as signals
from comet_sim.base.config import ConfigError, field_range, from_dict, to_dict
from comet_sim.output.outdir import atomic_target, ensure_dir, remove_stale, write_text_atomic

__all__ = [
    "GyroConfig", "PlantParams", "DisturbanceSpec", "DISTURBANCES", "NOMINAL",
    "W1", "W2", "A1", "A2", "reference", "vary_params", "disturbance",
    "load_model", "apply_params", "eq2_rhs", "simulate", "GyroResult",
    "compute_metrics", "write_outputs", "run", "sigint_guard", "config_from_mapping",
]

MODEL_FILE = "mems_gyro.xml"

#: Reference x_m = A1 sin(W1 t), y_m = A2 sin(W2 t).
A1, W1 = 1.0, 6.71
A2, W2 = 1.2, 5.11
#: Initial state [x, y, x_dot, y_dot].
Q0 = (1.0, 0.0)
QD0 = (0.0, 0.0)


@dataclass(frozen=True)
class PlantParams:
    """Non-dimensional plant constants of eq. 2."""

    wx2: float = 355.3
    wy2: float = 532.9
    wxy: float = 70.99
    dxx: float = 0.01
    dyy: float = 0.01
    dxy: float = 0.002
    omega_z: float = 0.1

    def K(self) -> np.ndarray:
        return np.array([[self.wx2, self.wxy], [self.wxy, self.wy2]])

    def D(self) -> np.ndarray:
        return np.array([[self.dxx, self.dxy], [self.dxy, self.dyy]])


NOMINAL = PlantParams()
#: The order in which :func:`vary_params` draws the factors.
VARIED_FIELDS = ("wx2", "wy2", "dxx", "dyy", "wxy", "dxy")


@dataclass(frozen=True)
class DisturbanceSpec:
    """f(t) = [ax sin(wx t), ay cos(wy t)] (the form of both f1 and f2)."""

    ax: float
    wx: float
    ay: float
    wy: float
    reading: str = ""

    def __call__(self, t: float) -> np.ndarray:
        return np.array([self.ax * math.sin(self.wx * t), self.ay * math.cos(self.wy * t)])


#: Named disturbances; the readings chosen for the lost arguments are in the module docstring.
DISTURBANCES: dict[str, DisturbanceSpec] = {
    "none": DisturbanceSpec(0.0, 0.0, 0.0, 0.0, "f = 0"),
    "f1": DisturbanceSpec(10.0, math.pi / 4, 10.0, math.pi / 5,
                          "[10 sin(pi t/4), 10 cos(pi t/5)]; lost arguments read as pi t/4, pi t/5"),
    "f2": DisturbanceSpec(10.0, 500.0, 10.0, 1000.0, "[10 sin(500 t), 10 cos(1000 t)]"),
    "f2-large": DisturbanceSpec(100.0, 500.0, 100.0, 1000.0,
                                "[100 sin(500 t), 100 cos(1000 t)]; arguments read as for f2"),
}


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

    def validate(self) -> None:
        if not self.t0 < self.duration:
            raise ConfigError("t0", f"window start {self.t0:g} must be below duration {self.duration:g}")
        n = self.duration / self.timestep
        if n > 5e7:
            raise ConfigError("timestep", f"duration/timestep = {n:.3g} steps is too many (max 5e7)")


def config_from_mapping(data: dict) -> GyroConfig:
    """Validated :class:`GyroConfig` from a mapping (TOML table or CLI options)."""
    return from_dict(GyroConfig, data)


def reference(t):
    """q_m, q_m_dot at time(s) t: x_m = sin(6.71 t), y_m = 1.2 sin(5.11 t)."""
    t = np.asarray(t, dtype=float)
    qm = np.stack([A1 * np.sin(W1 * t), A2 * np.sin(W2 * t)], axis=-1)
    qmd = np.stack([A1 * W1 * np.cos(W1 * t), A2 * W2 * np.cos(W2 * t)], axis=-1)
    return qm, qmd


def vary_params(base: PlantParams, fraction: float, seed: int) -> PlantParams:
    """Each varied term times ``1 + fraction * U(-1, 1)``, drawn in :data:`VARIED_FIELDS` order."""
    if fraction == 0.0:
        return base
    rng = np.random.default_rng(seed)
    f = 1.0 + fraction * rng.uniform(-1.0, 1.0, size=len(VARIED_FIELDS))
    return dataclasses.replace(base, **{k: getattr(base, k) * float(x) for k, x in zip(VARIED_FIELDS, f)})


def disturbance(name: str) -> DisturbanceSpec:
    try:
        return DISTURBANCES[name]
    except KeyError:
        raise ConfigError("disturbance", f"unknown value {name!r}; allowed: {', '.join(DISTURBANCES)}") from None


def load_model() -> mujoco.MjModel:
    """The plant ``models/mems_gyro.xml``."""
    return mujoco.MjModel.from_xml_path(str(models.path(MODEL_FILE)))


def apply_params(model: mujoco.MjModel, p: PlantParams, timestep: float | None = None) -> None:
    """Write eq.-2 constants into the model: joints carry the diagonal minus |coupling|,
    tendon ``couple_plus`` (x+y) a positive coupling, ``couple_minus`` (x-y) a negative one
    (derivation in the XML comments)."""
    jx = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "x")
    jy = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "y")
    tp = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_TENDON, "couple_plus")
    tm = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_TENDON, "couple_minus")
    model.jnt_stiffness[jx] = p.wx2 - abs(p.wxy)
    model.jnt_stiffness[jy] = p.wy2 - abs(p.wxy)
    model.dof_damping[model.jnt_dofadr[jx]] = p.dxx - abs(p.dxy)
    model.dof_damping[model.jnt_dofadr[jy]] = p.dyy - abs(p.dxy)
    model.tendon_stiffness[tp] = max(p.wxy, 0.0)
    model.tendon_stiffness[tm] = max(-p.wxy, 0.0)
    model.tendon_damping[tp] = max(p.dxy, 0.0)
    model.tendon_damping[tm] = max(-p.dxy, 0.0)
    if timestep is not None:
        model.opt.timestep = timestep


def model_omega_z(model: mujoco.MjModel) -> float:
    """Omega_z recorded in the model's custom numeric ``Omega_z``."""
    i = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_NUMERIC, "Omega_z")
    return float(model.numeric_data[model.numeric_adr[i]])


def eq2_rhs(p: PlantParams, q, qd, u) -> np.ndarray:
    """q_dd of eq. 2: u - (D + 2 Omega) q_dot - Kb q, Omega = [[0, -Wz], [Wz, 0]]."""
    q = np.asarray(q, dtype=float)
    qd = np.asarray(qd, dtype=float)
    cor = 2.0 * p.omega_z * np.array([qd[1], -qd[0]])
    return np.asarray(u, dtype=float) + cor - p.D() @ qd - p.K() @ q


@dataclass
class GyroResult:
    """Arrays of one run (one row per physics step, state before the step) and metrics."""

    config: GyroConfig
    params: PlantParams
    arrays: dict
    metrics: dict
    theta: np.ndarray
    interrupted: bool = False
    diverged: bool = False

    @property
    def exit_code(self) -> int:
        if self.interrupted:
            return 130
        return 1 if self.diverged else 0


@contextlib.contextmanager
def sigint_guard():
    """While active, SIGINT, SIGTERM or SIGHUP only raise a flag; the loop finishes its step and stops.

    Yields a callable returning True once a signal arrived (the shared
    :class:`comet_sim.base.signals.Guard`). Outside the main thread (signals cannot
    be caught there) the flag never fires.
    """
    with signals.guard() as g:
        yield g


DIVERGED_LIMIT = 1e3


def simulate(cfg: GyroConfig, *, stop: Callable[[], bool] | None = None,
             params: PlantParams | None = None, record_theta_every: int = 0,
             coriolis_midpoint: bool = True) -> GyroResult:
    """Run one scenario; no files are written.

    ``stop`` is polled after every step (see :func:`sigint_guard`). ``params``
    overrides the plant (otherwise NOMINAL varied by cfg.variation/seed).
    ``record_theta_every`` > 0 keeps Theta every that many steps in
    ``arrays['theta']``. ``coriolis_midpoint=False`` holds the Coriolis force at
    the step-start velocity (only for the numerics study).
    """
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
    k_end = n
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
        if not (abs(x) < DIVERGED_LIMIT and abs(y) < DIVERGED_LIMIT):  # also catches NaN
            diverged, k_end = True, k
            break
        uk = step(qpos.copy(), qvel.copy(), qm_all[k], qmd_all[k], h)
        ux, uy = uk.tolist()
        tm = k * h + half_h
        fx, fy = ax * sin(wx * tm), ay * cos(wy * tm)
        if coriolis_midpoint:  # velocity at mid-step from eq. 2 at the step start
            axx = ux + fx + wz2 * vy - dxx * vx - dxy * vy - wx2 * x - wxy * y
            ayy = uy + fy - wz2 * vx - dxy * vx - dyy * vy - wxy * x - wy2 * y
            vmx, vmy = vx + half_h * axx, vy + half_h * ayy
        else:
            vmx, vmy = vx, vy
        ctrl_in[0] = ux
        ctrl_in[1] = uy
        qfrc[0] = fx + wz2 * vmy
        qfrc[1] = fy - wz2 * vmx
        mj_step(model, data)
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
    res = GyroResult(cfg, p, arrays, {}, ctrl.theta.copy(), interrupted, diverged)
    res.metrics = compute_metrics(res)
    return res


def _rms(a) -> float:
    a = np.asarray(a, dtype=float)
    return float(np.sqrt(np.mean(a * a))) if a.size else float("nan")


def _xy(v) -> dict:
    return {"x": float(v[0]), "y": float(v[1])}


def _cause(res: GyroResult, t_end: float) -> str | None:
    if res.diverged:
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


# ----------------------------------------------------------------------------- outputs

CSV_COLUMNS = ("t", "x", "y", "xd", "yd", "xm", "ym", "ux", "uy", "s_x", "s_y")


def timeseries_table(res: GyroResult, stride: int | None = None) -> np.ndarray:
    a = res.arrays
    st = stride or res.config.csv_stride
    tab = np.column_stack([a["t"], a["q"], a["qd"], a["qm"], a["u"], a["s"]])
    return tab[::st]


def write_csv(res: GyroResult, path: Path) -> None:
    tab = timeseries_table(res)
    with atomic_target(path) as tmp:
        np.savetxt(tmp, tab, delimiter=",", header=",".join(CSV_COLUMNS), comments="", fmt="%.10g")


def _json_safe(v):
    """Non-finite floats (a diverged run's empty window) -> None, so metrics.json is strict JSON."""
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {k: _json_safe(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_json_safe(x) for x in v]
    return v


def write_metrics(metrics: dict, path: Path, wall: dict | None = None) -> None:
    out = dict(metrics)
    if wall is not None:
        out["wall"] = wall
    write_text_atomic(path, json.dumps(_json_safe(out), indent=2, sort_keys=True, allow_nan=False) + "\n")


def write_rrd(res: GyroResult, path: Path) -> None:
    """run.rrd: proof-mass path beside the reference in the x-y plane, plus time series (atomically)."""
    with atomic_target(path) as tmp:
        _write_rrd(res, tmp)


def _write_rrd(res: GyroResult, path: Path) -> None:
    import rerun as rr

    a = res.arrays
    st = res.config.csv_stride
    t = a["t"][::st]
    q, qm, u, s = a["q"][::st], a["qm"][::st], a["u"][::st], a["s"][::st]
    e = qm - q
    rec = rr.RecordingStream("comet-sim-gyro", recording_id=f"gyro-{res.config.controller}-"
                             f"{res.config.disturbance}-{res.config.seed}")
    rec.save(str(path))
    try:
        rec.log("plane/reference_path", rr.LineStrips2D([qm], colors=[[120, 120, 255]]), static=True)
        rec.log("plane/proof_mass_path", rr.LineStrips2D([q], colors=[[255, 140, 0]]), static=True)
        times = [rr.TimeColumn("t", duration=t)]
        rec.send_columns("plane/proof_mass", times, rr.Points2D.columns(positions=q))
        rec.send_columns("plane/reference", times, rr.Points2D.columns(positions=qm))
        for name, col in (("x", q[:, 0]), ("y", q[:, 1]), ("x_m", qm[:, 0]), ("y_m", qm[:, 1]),
                          ("e_x", e[:, 0]), ("e_y", e[:, 1]), ("u_x", u[:, 0]), ("u_y", u[:, 1]),
                          ("s_x", s[:, 0]), ("s_y", s[:, 1])):
            group = {"x": "position", "y": "position", "x_m": "position", "y_m": "position",
                     "e_x": "error", "e_y": "error", "u_x": "input", "u_y": "input",
                     "s_x": "sliding", "s_y": "sliding"}[name]
            rec.send_columns(f"timeseries/{group}/{name}", times, rr.Scalars.columns(scalars=col))
    finally:
        rec.flush()
        rec.disconnect()


def _figures(res: GyroResult) -> list[tuple[str, object]]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    a = res.arrays
    st = max(1, res.config.csv_stride)
    t, q, qm, u, s = a["t"][::st], a["q"][::st], a["qm"][::st], a["u"][::st], a["s"][::st]
    e = qm - q
    lab = f"{res.config.controller}, {res.config.disturbance}"
    figs = []
    fig, ax = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    for i, n in enumerate("xy"):
        ax[i].plot(t, qm[:, i], "b--", lw=1, label=f"{n}_m (reference)")
        ax[i].plot(t, q[:, i], "r", lw=0.8, label=n)
        ax[i].set_ylabel(n); ax[i].legend(loc="upper right", fontsize=8)
    ax[1].set_xlabel("t"); fig.suptitle(f"Tracking trajectories ({lab}) - cf. Figs. 4, 6")
    figs.append(("Trajectories x, y against the reference (Figs. 4, 6)", fig))
    fig, ax = plt.subplots(figsize=(5, 5))
    ax.plot(qm[:, 0], qm[:, 1], "b--", lw=0.8, label="reference")
    ax.plot(q[:, 0], q[:, 1], "r", lw=0.5, label="proof mass")
    ax.set_xlabel("x"); ax.set_ylabel("y"); ax.set_aspect("equal"); ax.legend(fontsize=8)
    ax.set_title("Proof-mass path in the x-y plane")
    figs.append(("Proof-mass path in the x-y plane", fig))
    fig, ax = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    for i, n in enumerate("xy"):
        ax[i].plot(t, e[:, i], "k", lw=0.8); ax[i].set_ylabel(f"e_{n}")
        ax[i].axvline(res.config.t0, color="g", ls=":", lw=1)
    ax[1].set_xlabel("t"); fig.suptitle(f"Tracking errors ({lab}) - cf. Figs. 5, 7, 10, 11")
    figs.append(("Tracking errors e = q_m - q (Figs. 5, 7, 10, 11); dotted: window start t0", fig))
    w = t >= res.config.t0
    if w.any():
        fig, ax = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
        for i, n in enumerate("xy"):
            ax[i].plot(t[w], e[w, i], "k", lw=0.6); ax[i].set_ylabel(f"e_{n}")
        ax[1].set_xlabel("t"); fig.suptitle(f"Tracking errors in the metrics window ({lab})")
        figs.append(("Tracking errors in the metrics window [t0, duration] (zoom)", fig))
    fig, ax = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    for i, n in enumerate("xy"):
        ax[i].plot(t, u[:, i], "m", lw=0.6); ax[i].set_ylabel(f"u_{n}")
    ax[1].set_xlabel("t"); fig.suptitle(f"Control inputs ({lab}) - cf. Fig. 8")
    figs.append(("Control inputs (Fig. 8)", fig))
    fig, ax = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    for i, n in enumerate("xy"):
        ax[i].plot(t, s[:, i], "c", lw=0.6); ax[i].set_ylabel(f"s_{n}")
    ax[1].set_xlabel("t"); fig.suptitle(f"Sliding variable s = e^T P b_c ({lab}) - cf. Fig. 9")
    figs.append(("Sliding variable s = e^T P b_c (Fig. 9)", fig))
    return figs


def write_report(res: GyroResult, path: Path) -> None:
    import matplotlib.pyplot as plt

    from comet_sim.output.htmlreport import fig_to_img_tag, metrics_table, write_page

    sections = []
    m = {k: v for k, v in res.metrics.items() if k != "scenario"}
    sections.append(("Metrics", metrics_table(m)))
    sections.append(("Scenario", metrics_table(res.metrics["scenario"])))
    for title, fig in _figures(res):
        sections.append((title, fig_to_img_tag(fig)))
        plt.close(fig)
    write_page(path, f"MEMS gyroscope: {res.config.controller} under {res.config.disturbance}", sections)


def write_outputs(res: GyroResult, out: Path, *, rrd: bool = True, report: bool = True,
                  wall: dict | None = None) -> None:
    """Write timeseries.csv, run.rrd (unless ``rrd`` is false), report.html and metrics.json, last.

    Each file atomically, with signals deferred; files of a previous run in ``out`` that this one
    does not rewrite (run.rrd with ``rrd=False``, say) are removed.
    """
    out = ensure_dir(out)
    with signals.deferred():
        write_csv(res, out / "timeseries.csv")
        written = ["timeseries.csv", "metrics.json"]
        if rrd:
            write_rrd(res, out / "run.rrd")
            written.append("run.rrd")
        if report:
            write_report(res, out / "report.html")
            written.append("report.html")
        write_metrics(res.metrics, out / "metrics.json", wall)
        remove_stale(out, written)


def run(cfg: GyroConfig, out: Path | None, *, rrd: bool = True, report: bool = True,
        handle_sigint: bool = True) -> GyroResult:
    """Simulate and (if ``out``) write every output; Ctrl-C (or SIGTERM/SIGHUP) stops after the current step."""
    started = time.time()
    t_wall = time.perf_counter()
    guard = sigint_guard() if handle_sigint else contextlib.nullcontext(None)
    with guard as stop:
        res = simulate(cfg, stop=stop)
        sim_s = time.perf_counter() - t_wall
        if out is not None:
            wall = {"started_unix": started, "simulate_s": sim_s}
            write_outputs(res, out, rrd=rrd, report=report, wall=wall)
            wall["total_s"] = time.perf_counter() - t_wall
            write_metrics(res.metrics, Path(out) / "metrics.json", wall)
    return res

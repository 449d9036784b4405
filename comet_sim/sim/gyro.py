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
rms_error_nd x 0.004938 / 0.004953 / 0.004960 and y 0.003496 / 0.003486 /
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

import copy
import dataclasses
import math
from dataclasses import dataclass, field
from collections.abc import Mapping
from typing import Any, Callable

import numpy as np

from comet_sim.controllers.mems_afc import FUZZY_INPUTS, VARIANTS, AFCParams, MemsAFC, params_dict

import comet_sim.base.signals as signals
from comet_sim.base.config import (ConfigError, as_config, check_range, check_type, field_units, describe_range, field_range, from_dict,
                                   to_dict, validate_fields)
from comet_sim.base.constants import SEED_MAX
from comet_sim.base.status import RunStatus
from comet_sim.plants.gyro import (A1, A2, DISTURBANCES, NOMINAL, Q0, QD0, W1, W2, PlantParams,
                                   apply_params, disturbance, load_model, reference, vary_params)

__all__ = ["GyroConfig", "config_from_mapping", "GyroResult", "simulate", "compute_metrics",
           "DIVERGED_LIMIT", "MJ_MAXVAL", "METRIC_UNITS", "MAX_STEPS", "first_window_step", "duration_range",
           "t0_range"]


#: Most physics steps (duration / timestep) one run may take.
MAX_STEPS = 50_000_000
#: The ranges of the step and of the run [nd]: a duration at least one step, at most 1e5 time units.
TIMESTEP_MIN, TIMESTEP_MAX = 1e-6, 1e-2
DURATION_MIN, DURATION_MAX = TIMESTEP_MIN, 1e5
#: The latest metrics window start [nd]: a whole number below the latest one that the longest run
#: allows (1e5 - 0.002: its window's one step at the step 0.002 that keeps it to MAX_STEPS).
T0_MAX = 99999.0
#: How much earlier than t0 a step still counts as in the metrics window [nd] (float round-off of k h).
WINDOW_SLACK = 1e-12

_MAX_STEPS_TEXT = f"{MAX_STEPS:.0e}".replace("e+0", "e")        # "5e7"


@dataclass
class GyroConfig:
    """One gyroscope run (CLI options and TOML keys share these names).

    Times are non-dimensional, as eq. 2 (time units 1/w0, written [nd]). Beside each field's own
    range, a run is at least one step and at most :data:`MAX_STEPS` steps, and the metrics window
    [t0, duration] holds at least one step: ``duration`` lies in :func:`duration_range` of
    ``timestep`` and ``t0``. A refusal names the field with the range it has given the others.
    """

    controller: str = field(default="fuzzy-sc-tanh", metadata=field_range(
        choices=VARIANTS, help="controller variant: the fuzzy system alone (fuzzy), with the sgn or the tanh "
                               "supervisory compensator (fuzzy-sc, fuzzy-sc-tanh), or u = 0 (open-loop)"))
    disturbance: str = field(default="f1", metadata=field_range(
        choices=tuple(DISTURBANCES), help="disturbance f(t) added to eq. 2 (f2-large: f2 at amplitude 100)"))
    variation: float = field(default=0.1, metadata=field_range(
        0.0, 0.5, help="parameter variation: each spring, damping and coupling term of eq. 2 times "
                       "1 + variation U(-1, 1), drawn from the seed (0: the nominal plant)"))
    duration: float = field(default=30.0, metadata=field_range(
        DURATION_MIN, DURATION_MAX,
        help=f"simulated time [nd] (time units 1/w0 of eq. 2; rounded to whole steps); at least one step past t0 (the metrics "
             f"window holds a step), at most {_MAX_STEPS_TEXT} steps"))
    seed: int = field(default=0, metadata=field_range(0, SEED_MAX, help="seed of the parameter variation"))
    timestep: float = field(default=2.5e-4, metadata=field_range(
        TIMESTEP_MIN, TIMESTEP_MAX, help="physics and control step [nd]"))
    t0: float = field(default=5.0, metadata=field_range(
        0.0, T0_MAX, help="start of the metrics window [nd], which ends at duration; at least one step "
                      "before duration"))
    fuzzy_input: str = field(default="q_qdot", metadata=field_range(
        choices=FUZZY_INPUTS, help="inputs of the fuzzy system: e_edot (e, e_dot per axis), xy (x, y, both axes) or "
                                  "q_qdot (q, q_dot / 7 per axis)"))
    gamma: float = field(default=600.0, metadata=field_range(
        0.0, None, help="adaptation gain gamma of eq. 23 [nd]"))
    kd: float = field(default=150.0, metadata=field_range(
        0.0, None, help="gain kd of the supervisory compensator, eq. 12 (u_d = kd sgn(s), or kd tanh(s)) [nd]"))
    csv_stride: int = field(default=5, metadata=field_range(
        1, None, help="steps per row of timeseries.csv (and per point of run.rrd and of the figures)"))

    #: ``__post_init__`` validates (from_dict does not repeat it), so a config built in Python
    #: is refused with the same ConfigError as one read from TOML or the command line.
    VALIDATES_ON_INIT = True

    def __post_init__(self):
        self.validate()

    def validate(self) -> None:
        """Every field's range; duration and t0 with the range they have given the other fields."""
        own = copy.copy(self)               # each field but duration and t0 on its own (None: not checked)
        for name in ("duration", "t0"):
            check_type(GyroConfig, name, getattr(self, name))    # their type here, their range below
            setattr(own, name, None)
        validate_fields(own)
        _check_window(self)


def first_window_step(t0: float, timestep: float) -> int:
    """Index of the first step in the metrics window: the least k >= 0 with k timestep >= t0
    (less :data:`WINDOW_SLACK`), the steps that :func:`compute_metrics` scores."""
    h, start = float(timestep), float(t0) - WINDOW_SLACK
    k = max(0, math.ceil(start / h))
    while k > 0 and (k - 1) * h >= start:
        k -= 1
    while k * h < start:
        k += 1
    return k


def duration_range(timestep: float, t0: float) -> tuple[float, float]:
    """The allowed durations (both ends allowed) of a run with this step and metrics window start:
    from one step past the window's first step to :data:`MAX_STEPS` steps or :data:`DURATION_MAX`.
    Empty (low above high) where t0 lies beyond what a run of this step can reach."""
    h = float(timestep)
    return (first_window_step(t0, h) + 1) * h, min(DURATION_MAX, MAX_STEPS * h)


def t0_range(duration: float, timestep: float) -> tuple[float, float] | None:
    """The allowed metrics window starts (both ends allowed) of a run of this duration and step:
    [0, the start of its last step] (at most :data:`T0_MAX`); None where no t0 would do (the
    duration outside :func:`duration_range` of t0 = 0)."""
    d, h = float(duration), float(timestep)
    lo, hi = duration_range(h, 0.0)
    if not lo <= d <= hi:
        return None
    k = int(d / h) - 1                          # the last step k with (k + 1) h <= d
    while (k + 2) * h <= d:
        k += 1
    while k > 0 and (k + 1) * h > d:
        k -= 1
    return 0.0, min(T0_MAX, k * h)


def _num(x: float) -> str:
    """A number as the messages write it: ``:g``, or as many digits as it takes to be exact."""
    for p in range(6, 18):
        s = f"{x:.{p}g}"
        if float(s) == x:
            return s
    return repr(x)


def _end(x: float, ok: Callable[[float], bool]) -> str:
    """Range end ``x`` as text that reads back as an allowed value (``ok``): the fewest digits
    within a part in 1e12 of ``x`` (29.99975 for 29.999750000000002), else ``x`` exactly."""
    for p in range(6, 18):
        s = f"{x:.{p}g}"
        v = float(s)
        if abs(v - x) <= 1e-12 * abs(x) and ok(v):
            return s
    return _num(x)


def _span(lo: float, hi: float, ok: Callable[[float], bool]) -> str:
    return f"[{_end(lo, ok)}, {_end(hi, ok)}]"


def _check_window(cfg: GyroConfig) -> None:
    """Refuse a duration or t0 outside the range it has given the other fields (ConfigError)."""
    h = float(cfg.timestep)                     # already checked against its own range
    vals = {}
    for name, lo, hi in (("duration", DURATION_MIN, DURATION_MAX), ("t0", 0.0, T0_MAX)):
        v = getattr(cfg, name)
        try:
            vals[name] = float(v)
        except (TypeError, ValueError):
            raise ConfigError(name, f"expected a number, got {v!r}") from None
        if not math.isfinite(vals[name]):
            check_range(name, v, lo, hi)        # raises, naming the field's whole range
    d, t0 = vals["duration"], vals["t0"]
    defaults = {f.name: f.default for f in dataclasses.fields(GyroConfig)}
    changed = {k for k in ("duration", "t0", "timestep") if getattr(cfg, k) != defaults[k]}

    def given(name: str, v: float) -> str:
        return f"{name} = {_num(v)}" + ("" if name in changed else " (default)")

    def d_ok(v: float) -> bool:
        lo, hi = duration_range(h, t0)
        return lo <= v <= hi

    def t0_ok(dur: float) -> Callable[[float], bool]:
        return lambda v: 0.0 <= v <= T0_MAX and duration_range(h, v)[0] <= dur

    window = "the metrics window [t0, duration] must hold at least one step"
    steps = f"a run is at most {_MAX_STEPS_TEXT} steps (duration / timestep)"
    if not 0.0 <= t0 <= T0_MAX:
        rng = t0_range(d, h)
        if rng is None:                         # the duration is out of reach as well: t0's own range
            raise ConfigError("t0", f"{cfg.t0!r} is outside the allowed range {describe_range(0.0, T0_MAX)}")
        raise ConfigError("t0", f"{cfg.t0!r} is outside the allowed range {_span(*rng, t0_ok(d))} with "
                                f"{given('duration', d)} and {given('timestep', h)}"
                                + (f": {window}" if t0 > 0 else ""))
    lo, hi = duration_range(h, t0)
    if lo <= d <= hi:
        return
    rng = t0_range(d, h)                        # None: no t0 would do for this duration
    if rng is not None and (lo > hi or ("t0" in changed and "duration" not in changed)):
        # t0 is what is out of range (no duration reaches it, or the user changed t0 alone)
        hint = f"; or duration in {_span(lo, hi, d_ok)} for this t0" if lo <= hi else ""
        raise ConfigError("t0", f"{cfg.t0!r} is outside the allowed range {_span(*rng, t0_ok(d))} with "
                                f"{given('duration', d)} and {given('timestep', h)}: {window}{hint}")
    if lo > hi:          # neither this duration nor any other reaches t0 in this many steps
        top = t0_range(hi, h)
        assert top is not None                  # the longest run of this step takes t0 = 0
        raise ConfigError("t0", f"{cfg.t0!r} is outside the allowed range {_span(*top, t0_ok(hi))} with "
                                f"{given('timestep', h)} and the longest duration it allows, {_num(hi)} "
                                f"({_MAX_STEPS_TEXT} steps): {window}; or a larger timestep")
    why = window if d < lo else (steps if hi < DURATION_MAX else f"a run is at most {_num(DURATION_MAX)} time units")
    hint = ""
    if d < lo and rng is not None:
        hint = f"; or t0 in {_span(*rng, t0_ok(d))} for this duration"
    elif lo < d <= DURATION_MAX and t0 + 2 * TIMESTEP_MAX <= d:     # every timestep from h_lo up keeps the window
        h_lo = d / MAX_STEPS                    # the least step that takes d in MAX_STEPS steps
        while MAX_STEPS * math.nextafter(h_lo, 0.0) >= d:
            h_lo = math.nextafter(h_lo, 0.0)
        while MAX_STEPS * h_lo < d:
            h_lo = math.nextafter(h_lo, math.inf)
        if h_lo <= TIMESTEP_MAX:
            hint = (f"; or timestep in "
                    f"{_span(max(h_lo, TIMESTEP_MIN), TIMESTEP_MAX, lambda v: d <= MAX_STEPS * v)} "
                    f"for this duration")
    raise ConfigError("duration", f"{cfg.duration!r} is outside the allowed range {_span(lo, hi, d_ok)} with "
                                  f"{given('t0', t0)} and {given('timestep', h)}: {why}{hint}")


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


def _bad_warnings() -> tuple:
    """MuJoCo's bad-value warnings (MuJoCo is imported here: the configuration, and so the command
    line's options and help, need no MuJoCo)."""
    import mujoco
    return (mujoco.mjtWarning.mjWARN_BADQPOS, mujoco.mjtWarning.mjWARN_BADQVEL,
            mujoco.mjtWarning.mjWARN_BADQACC, mujoco.mjtWarning.mjWARN_BADCTRL)


def _mujoco_warning(data) -> str | None:
    """MuJoCo's text of the first bad-value warning ``data`` counts, if any."""
    import mujoco
    for w in _bad_warnings():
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

    The loop runs under ``np.errstate``: a huge but valid gain (``gamma`` or ``kd`` up to 1.8e308)
    overflows the controller to inf or NaN without a NumPy warning, and the checks above end the
    run as diverged at that step.
    """
    config = as_config(GyroConfig, cfg)
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        return _simulate(config, stop, params, record_theta_every, coriolis_midpoint)


def _simulate(cfg: GyroConfig, stop, params, record_theta_every: int, coriolis_midpoint: bool) -> GyroResult:
    import mujoco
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
    bad_counts = [data.warning[int(w)] for w in _bad_warnings()]    # live views of MuJoCo's counters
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


#: The unit of each key of a gyroscope run's metrics.json (its "units_by_key"). Every quantity of the
#: model is non-dimensional ([nd]), as eq. 2: time in 1/w0, displacement (e = q_m - q) in q0, force
#: per unit mass (u, Theta's output) in q0 w0^2 (docs/papers.md); each such key ends with ``_nd``
#: (a file of before these names is read by :func:`comet_sim.base.renames.gyro_metrics`). The
#: "units" string of metrics.json says the same in one line.
METRIC_UNITS = {
    "rms_error_nd": "nd (q0)",
    "max_abs_error_window_nd": "nd (q0)",
    "window_nd": "nd (1/w0)",
    "window_steps": "steps",
    "peak_input_nd": "nd (q0 w0^2)",
    "input_total_variation_nd": "nd (q0 w0^2)",
    "sliding_rms_nd": "nd (s = e^T P b_c)",
    "theta_max_abs_nd": "nd (q0 w0^2, as u)",
    "steps": "steps",
    "t_end_nd": "nd (1/w0)",
    "wall": "s (wall clock)",
    "scenario": "the configuration's keys: each one's unit in scenario_units",
    "scenario_units": "the unit of each configuration key that has one",
}


def compute_metrics(res: GyroResult) -> dict:
    """Metrics over the window [t0, t_end] (peak input over the whole run).

    The window ends where the run ended, ``t_end_nd`` (steps x timestep: ``duration`` rounded to
    whole steps for a complete run, where it stopped for a diverged or interrupted one); a run
    stopped before t0 scored no step (``window_nd`` null, every
    windowed metric null). rms_error_nd: RMS of e = q_m - q; peak_input_nd: max |u|;
    input_total_variation_nd: sum |u[k+1] - u[k]| over the window (the chattering measure);
    sliding_rms_nd: RMS of s = e^T P bc per axis; theta_max_abs_nd: max |Theta| at the end (units:
    :data:`METRIC_UNITS`). Computed under ``np.errstate`` (a diverged run's Theta may be inf:
    no NumPy warning).
    """
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        return _metrics(res)


def _metrics(res: GyroResult) -> dict:
    cfg, a = res.config, res.arrays
    t = a["t"]
    w = t >= cfg.t0 - WINDOW_SLACK          # the steps from first_window_step on
    e = a["qm"] - a["q"]
    u = a["u"]
    uw = u[w]
    n_w = int(w.sum())
    nan2 = [math.nan] * 2
    tv = np.abs(np.diff(uw, axis=0)).sum(axis=0) if n_w > 1 else (np.zeros(2) if n_w else nan2)
    t_end = float(len(t) * cfg.timestep)     # the time after the last step simulated (steps x timestep)
    # the window scored: to where the run ended (duration rounded to whole steps when it is complete)
    window = [float(cfg.t0), t_end] if n_w else None
    dist = disturbance(cfg.disturbance)
    return {
        "rms_error_nd": _xy([_rms(e[w, 0]), _rms(e[w, 1])]),
        "max_abs_error_window_nd": _xy(np.abs(e[w]).max(axis=0) if n_w else nan2),
        "window_nd": window,
        "window_steps": n_w,
        "peak_input_nd": _xy(np.abs(u).max(axis=0) if len(u) else nan2),
        "input_total_variation_nd": _xy(tv),
        "sliding_rms_nd": _xy([_rms(a["s"][w, 0]), _rms(a["s"][w, 1])]),
        "theta_max_abs_nd": float(np.abs(res.theta).max()),
        "interrupted": bool(res.interrupted),
        "diverged": bool(res.diverged),
        "steps": int(len(t)),
        "t_end_nd": t_end,
        "cause": _cause(res, t_end),
        "units": "non-dimensional, as eq. 2: time (t_end_nd, window_nd) in 1/w0, errors in q0, inputs in q0 w0^2",
        "units_by_key": dict(METRIC_UNITS),
        # the unit of each configuration key that has one (its field's help: [nd] as eq. 2, or steps)
        "scenario_units": field_units(GyroConfig),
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

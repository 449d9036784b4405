r"""A synthetic, MuJoCo-free stand-in for the 18 hydraulic joints of COMET-III.

Used by the controller tests and by ``scripts/tune.py`` until the real MuJoCo
plant is plugged in through the same ``evaluate(controller) -> dict`` callable.

Per joint (all joints independent, vectorised over any number of joints)::

    u in [-1, 1] --> valve dead zone --> transport delay T --> first-order lag tau
                 --> velocity source  y_dot = v_max * q * sqrt(1 - load * sign(q))

* **dead zone** (width ``dz``, default 0.1 of the command range): ``|u| < dz``
  opens nothing; outside it the opening is rescaled ``sign(u)(|u| - dz)/(1 - dz)``.
* **transport delay** of the oil flow: shoulder 0.3 s, thigh and shank 0.2 s
  (the T of the paper's eq. 17).
* **first-order flow lag** ``tau``.
* **velocity source** with load droop: the flow through a valve orifice goes as
  ``sqrt(supply - load pressure)``, so a joint moving against its gravity load
  (``load > 0`` for positive q) is slower than one moving with it.

Consistency with eq. 17 (Barai & Nonami 2007): under a proportional position
loop ``u = K_p (r - y)`` and ignoring the dead zone and the droop, the loop
without delay is ``K / (s (tau s + 1) + K)`` with ``K = K_p v_max / (1 - dz)``.
Matching it to ``wn^2 / (s^2 + 2 zeta wn s + wn^2)`` gives

    tau = 1 / (2 zeta wn),      K = wn / (2 zeta),

and the transport delay T supplies eq. 17's Pade factor ``(1 - sT/2)/(1 + sT/2)``.
Because the delay here sits inside the loop (eq. 17 writes it in series), the
loop gain is scaled by ``IN_LOOP_FACTOR = 0.8``, fitted once by least squares of
the step response (dead zone off, no load): the P-loop step response then matches
eq. 17 to an RMS of 0.4 % (shoulder), 0.8 % (thigh), 0.6 % (shank) of the step.
:func:`eq17_p_gain` returns that K_p per joint type.

The integration runs ``n_sub`` substeps per control period (command held,
zero-order hold); the delay is a ring buffer at substep resolution.

Also here: a gait-like periodic reference (:class:`GaitReference`), the closed
loop (:func:`run_closed_loop`) and the tracking metric (:func:`tracking_rms`),
so that tests and the tuner measure exactly the same thing.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np
from comet_sim.base.constants import CONTROL_PERIOD
from comet_sim.base.constants import EQ17 as _EQ17

__all__ = [
    "JOINT_TYPE", "TYPE_NAMES", "EQ17", "PlantParams", "SyntheticPlant",
    "eq17_p_gain", "GaitReference", "run_closed_loop", "tracking_rms",
    "evaluate_synthetic",
]

#: Joint order L1 L2 L3 R1 R2 R3 x (shoulder, thigh, shank): index = 3*leg + type.
JOINT_TYPE = np.tile([0, 1, 2], 6)
TYPE_NAMES = ("shoulder", "thigh", "shank")

#: Eq. 17 joint models: (zeta, wn [rad/s], T [s]) per joint type (the one table, base.constants.EQ17).
EQ17 = _EQ17


def _per_type(v) -> np.ndarray:
    a = np.asarray(v, dtype=float)
    if a.ndim == 0:
        a = np.full(3, float(a))
    if a.shape != (3,):
        raise ValueError(f"expected a scalar or 3 values (shoulder, thigh, shank), got shape {a.shape}")
    return a


@dataclass
class PlantParams:
    """Per-joint-type plant constants (shoulder, thigh, shank).

    Units: shoulder sensor is the joint angle [rad], thigh and shank sensors are
    cylinder lengths [m]; ``v_max`` is in sensor units per second.
    """
    v_max: tuple = (0.3, 0.1, 0.1)
    delay: tuple = (EQ17["shoulder"][2], EQ17["thigh"][2], EQ17["shank"][2])
    tau: tuple = tuple(1.0 / (2.0 * z * w) for z, w, _ in EQ17.values())
    load: tuple = (0.0, 0.25, 0.15)       # load pressure / supply pressure, signed
    deadzone: float = 0.1
    noise_std: tuple = (0.0, 0.0, 0.0)    # sensor noise [sensor units]


#: Loop-gain correction for the delay being inside the P loop (see module docstring).
IN_LOOP_FACTOR = 0.8


def eq17_p_gain(params: PlantParams | None = None) -> np.ndarray:
    """Per-type proportional gain K_p with which the plant's P loop matches eq. 17.

    ``K_p = IN_LOOP_FACTOR (wn / (2 zeta)) (1 - dz) / v_max`` (see the module docstring).
    """
    p = params or PlantParams()
    k_loop = IN_LOOP_FACTOR * np.array([w / (2.0 * z) for z, w, _ in EQ17.values()])
    return k_loop * (1.0 - p.deadzone) / _per_type(p.v_max)


class SyntheticPlant:
    """The 18 (or any number of) independent synthetic hydraulic joints."""

    def __init__(self, ts: float = CONTROL_PERIOD, params: PlantParams | None = None,
                 joint_type: np.ndarray = JOINT_TYPE, n_sub: int = 6, seed: int = 0):
        self.ts = float(ts)
        self.p = params or PlantParams()
        self.jt = np.asarray(joint_type, dtype=np.intp)
        self.n = self.jt.size
        self.n_sub = int(n_sub)
        self.dt = self.ts / self.n_sub
        pick = lambda v: _per_type(v)[self.jt]  # noqa: E731
        self.v_max = pick(self.p.v_max)
        self.load = pick(self.p.load)
        self.noise = pick(self.p.noise_std)
        self.lag_a = np.exp(-self.dt / pick(self.p.tau))
        self.delay_steps = np.maximum(np.rint(pick(self.p.delay) / self.dt).astype(np.intp), 0)
        self.n_buf = int(self.delay_steps.max()) + 1
        self.rng = np.random.default_rng(seed)
        self._cols = np.arange(self.n)
        self.reset(np.zeros(self.n))

    def reset(self, y0) -> np.ndarray:
        self.y = np.array(y0, dtype=float).reshape(self.n)
        self.q = np.zeros(self.n)
        self.buf = np.zeros((self.n_buf, self.n))
        self.w = 0
        return self.measure()

    def valve_opening(self, u) -> np.ndarray:
        """Dead zone: |u| < dz opens nothing; outside, opening = sign(u)(|u|-dz)/(1-dz)."""
        u = np.clip(np.asarray(u, dtype=float), -1.0, 1.0)
        dz = self.p.deadzone
        return np.sign(u) * np.maximum(np.abs(u) - dz, 0.0) / (1.0 - dz)

    def measure(self) -> np.ndarray:
        if np.any(self.noise > 0):
            return self.y + self.noise * self.rng.standard_normal(self.n)
        return self.y.copy()

    def step(self, u) -> np.ndarray:
        """Hold command u for one control period; return the sensor reading after it."""
        o = self.valve_opening(u)
        for _ in range(self.n_sub):
            self.w = (self.w + 1) % self.n_buf
            self.buf[self.w] = o
            od = self.buf[(self.w - self.delay_steps) % self.n_buf, self._cols]
            self.q = self.lag_a * self.q + (1.0 - self.lag_a) * od
            droop = np.sqrt(np.clip(1.0 - self.load * np.sign(self.q), 0.0, None))
            self.y = self.y + self.dt * self.v_max * self.q * droop
        return self.measure()


@dataclass
class GaitReference:
    """Smooth periodic gait-like joint references, tetrapod phasing.

    Each joint follows ``centre + amp * f_type(2 pi t / period + phase_leg)`` with
    a two-harmonic waveform per joint type (unit peak), legs phased in three
    tetrapod pairs (L1, R2), (L2, R3), (L3, R1) a third of a cycle apart.
    Amplitudes: shoulder 0.15 rad, thigh 0.02 m, shank 0.015 m of cylinder
    (about +-9 deg of joint); period 5.4 s.
    """
    period: float = 5.4
    amp: tuple = (0.15, 0.02, 0.015)
    centre: tuple = (0.0, 0.45, 0.50)
    leg_phase: tuple = (0.0, 1 / 3, 2 / 3, 2 / 3, 0.0, 1 / 3)

    def __call__(self, t) -> np.ndarray:
        """References at times t (shape (N,)) -> (N, 18)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))[:, None]
        leg = np.repeat(np.arange(6), 3)
        ph = 2 * np.pi * (t / self.period + np.asarray(self.leg_phase)[leg][None, :])
        f0 = (np.sin(ph) + 0.2 * np.sin(2 * ph)) / 1.1
        f1 = (np.cos(ph) + 0.3 * np.cos(2 * ph)) / 1.3
        f2 = (np.cos(ph) - 0.2 * np.sin(2 * ph)) / 1.12
        f = np.where(JOINT_TYPE == 0, f0, np.where(JOINT_TYPE == 1, f1, f2))
        return _per_type(self.centre)[JOINT_TYPE] + _per_type(self.amp)[JOINT_TYPE] * f


def tracking_rms(r: np.ndarray, y: np.ndarray, joint_type=JOINT_TYPE, skip: int = 0) -> dict:
    """The tracking metric: per joint type, the RMS of r(k) - y(k) pooled over its joints.

    ``r`` and ``y`` have shape (N, n_joints); the first ``skip`` ticks are left out.
    Returns ``{"shoulder": rms [rad], "thigh": rms [m], "shank": rms [m]}``.
    """
    e = np.asarray(r)[skip:] - np.asarray(y)[skip:]
    jt = np.asarray(joint_type)
    return {name: float(np.sqrt(np.mean(e[:, jt == i] ** 2))) for i, name in enumerate(TYPE_NAMES)
            if np.any(jt == i)}


def run_closed_loop(controller, duration: float = 60.0, ts: float = CONTROL_PERIOD, plant=None,
                    reference=None, record: bool = True) -> dict:
    """Run ``controller`` on ``plant`` (default :class:`SyntheticPlant`) tracking ``reference``.

    Tick k: measure y(k), u(k) = controller.step(y(k), r(k..k+D)), apply u(k) for one
    period. The plant starts at r(0). Returns arrays ``t, r, y, u`` (N, 18) and, if
    the controller has them, ``u_hyd``, ``u_fb``; with ``record=False`` only r and y.
    """
    plant = plant or SyntheticPlant(ts)
    reference = reference or GaitReference()
    n = int(round(duration / ts))
    d = int(getattr(controller, "horizon", 0))
    r_all = reference(np.arange(n + d + 1) * ts)
    y = plant.reset(r_all[0])
    controller.reset(y)
    ys = np.empty((n, r_all.shape[1]))
    us = np.empty_like(ys) if record else None
    uh = np.empty_like(ys) if record else None
    for k in range(n):
        ys[k] = y
        u, _, u_hyd = controller.step(y, r_all[k:k + d + 1])
        if record:
            us[k] = u
            uh[k] = u_hyd
        y = plant.step(u)
    out = {"t": np.arange(n) * ts, "r": r_all[:n], "y": ys}
    if record:
        out["u"], out["u_hyd"] = us, uh
    return out


def evaluate_synthetic(controller, duration: float = 20 * 5.4, warmup: float = 5.4,
                       ts: float = CONTROL_PERIOD, plant_params: PlantParams | None = None,
                       reference: GaitReference | None = None) -> dict:
    """``evaluate(controller) -> {joint type: tracking RMS}`` on the synthetic plant.

    Runs ``warmup + duration`` seconds and scores the last ``duration`` seconds
    with :func:`tracking_rms` (the first gait cycle is left out). The scored
    window is long (20 cycles, 108 s) on purpose: with a short one (3 cycles)
    the tuner picked adaptation gains whose theta slowly reshapes over ~2 min
    into a limit cycle that the short window never saw.
    """
    out = run_closed_loop(controller, duration + warmup, ts, SyntheticPlant(ts, plant_params),
                          reference, record=False)
    return tracking_rms(out["r"], out["y"], skip=int(round(warmup / ts)))

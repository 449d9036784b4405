r"""Discrete PID baseline, vectorised over the 18 joints, gains per joint type.

Per joint, with e = r(k) - y(k) (positive command raises the sensor reading)::

    P(k) = kp e(k)
    D(k) = tf/(tf + Ts) D(k-1) + kd/(tf + Ts) (e(k) - e(k-1))     # kd s / (tf s + 1), backward Euler
    v(k) = P(k) + I(k) + D(k)
    u(k) = clip(v(k), -1, 1)
    I(k+1) = I(k) + ki Ts e(k) + (Ts / tt) (u(k) - v(k))           # back-calculation anti-windup

``antiwindup="conditional"`` instead freezes the integrator while the command
is saturated and the error pushes further into saturation. The derivative acts
on the error (the references are smooth gait trajectories, so there is no set
point kick) and is zero on the first tick after :meth:`PID.reset`. No preview:
the PID is the paper's pure-feedback comparison (horizon 0).
"""
from __future__ import annotations

import numpy as np

from comet_sim.config import ConfigError

from .rafc import JOINT_TYPE, _expand, check_finite_inputs

__all__ = ["PID"]


class PID:
    """Vectorised discrete PID; ``params`` is a :class:`controllers.registry.PIDParams`."""

    horizon = 0

    def __init__(self, params, ts: float = 0.06, name: str = "pid", joint_type=JOINT_TYPE):
        self.name = name
        self.ts = float(ts)
        if not self.ts > 0:
            raise ConfigError("ts", f"{ts!r} is outside the allowed range > 0")
        jt = np.asarray(joint_type, dtype=np.intp)
        self.n = jt.size
        self.kp = _expand(params.kp, "kp", jt)
        self.ki = _expand(params.ki, "ki", jt)
        self.kd = _expand(params.kd, "kd", jt)
        self.tf = _expand(params.tf, "tf", jt)
        self.tt = _expand(params.tt, "tt", jt)
        for nm, v in (("kp", self.kp), ("ki", self.ki), ("kd", self.kd)):
            if not np.all(v >= 0):
                raise ConfigError(nm, f"{v.tolist()} is outside the allowed range >= 0")
        for nm, v in (("tf", self.tf), ("tt", self.tt)):
            if not np.all(v > 0):
                raise ConfigError(nm, f"{v.tolist()} is outside the allowed range > 0")
        if params.antiwindup not in ("backcalc", "conditional"):
            raise ConfigError("antiwindup", f"unknown value {params.antiwindup!r}; allowed: backcalc, conditional")
        self.antiwindup = params.antiwindup
        self.params = params
        self.reset(np.zeros(self.n))

    def reset(self, y0) -> None:
        y0 = np.asarray(y0, dtype=float)
        if y0.shape != (self.n,) or not np.isfinite(y0).all():
            raise ValueError(f"y0: expected {self.n} finite values, got {y0!r}")
        self.i_state = np.zeros(self.n)
        self.d_state = np.zeros(self.n)
        self._e_prev = None
        self.e = np.zeros(self.n)
        self.edot = np.zeros(self.n)
        self.u_fb = np.zeros(self.n)
        self.u_hyd = np.zeros(self.n)
        self.u = np.zeros(self.n)

    def step(self, y, r) -> np.ndarray:
        y, r = check_finite_inputs(y, r, self.n, self.horizon)
        e = r[0] - y
        de = np.zeros(self.n) if self._e_prev is None else e - self._e_prev
        self._e_prev = e
        a = self.tf / (self.tf + self.ts)
        self.d_state = a * self.d_state + self.kd / (self.tf + self.ts) * de
        v = self.kp * e + self.i_state + self.d_state
        u = np.clip(v, -1.0, 1.0)
        if self.antiwindup == "backcalc":
            self.i_state = self.i_state + self.ki * self.ts * e + (self.ts / self.tt) * (u - v)
        else:
            push = (v != u) & (np.sign(e) == np.sign(v))
            self.i_state = np.where(push, self.i_state, self.i_state + self.ki * self.ts * e)
        self.e, self.edot, self.u_fb, self.u = e, de / self.ts, u, u
        return u

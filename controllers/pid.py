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
point kick) and is zero on the first tick after :meth:`PID.reset`.

Look-ahead p (the benchmark's information axis): the PID gets exactly the term
the RAFC gets, the paper's eq. 15 delay compensation added to the command
before the saturation::

    u_hyd(k) = eta [r(k+p) - y(k)]        (comet_sim.controllers.rafc.delay_compensation)
    v(k)     = P(k) + I(k) + D(k) + u_hyd(k)

With ``eta = 0`` (the field default) and p = 0 it is the classic PID, the
paper's pure-feedback comparison.
"""
from __future__ import annotations

import numpy as np

from comet_sim.base.config import ConfigError

from .base import StepResult
from .rafc import JOINT_TYPE, _expand, check_finite_inputs, delay_compensation
from comet_sim.base.constants import CONTROL_PERIOD

__all__ = ["PID"]


class PID:
    """Vectorised discrete PID; ``params`` is a :class:`comet_sim.controllers.registry.PIDParams`.

    :meth:`step` returns a :class:`~comet_sim.controllers.base.StepResult`
    (``u``, ``u_fb = u - u_hyd``, ``u_hyd`` the look-ahead term)."""

    def __init__(self, params, ts: float = CONTROL_PERIOD, name: str = "pid", joint_type=JOINT_TYPE,
                 lookahead=0):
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
        self.eta = _expand(getattr(params, "eta", 0.0), "eta", jt)
        d = np.asarray(lookahead, dtype=np.intp)
        d = np.full(3, int(d)) if d.ndim == 0 else d
        if d.shape != (3,) or np.any(d < 0):
            raise ConfigError("lookahead", f"{lookahead!r}: allowed integers >= 0")
        self.d = d[jt]
        self.horizon = int(self.d.max())
        self._cols = np.arange(self.n)
        for nm, v in (("kp", self.kp), ("ki", self.ki), ("kd", self.kd), ("eta", self.eta)):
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
        u_hyd = delay_compensation(r[self.d, self._cols], y, self.eta)
        v = self.kp * e + self.i_state + self.d_state + u_hyd
        u = np.clip(v, -1.0, 1.0)
        if self.antiwindup == "backcalc":
            self.i_state = self.i_state + self.ki * self.ts * e + (self.ts / self.tt) * (u - v)
        else:
            push = (v != u) & (np.sign(e) == np.sign(v))
            self.i_state = np.where(push, self.i_state, self.i_state + self.ki * self.ts * e)
        self.e, self.edot, self.u_fb, self.u_hyd, self.u = e, de / self.ts, u - u_hyd, u_hyd, u
        return StepResult(u, self.u_fb, u_hyd)

r"""Model-based reference controller (``mbc``): the tracking floor of the benchmark.

It inverts the *nominal* valve chain of every joint and closes a Smith-predictor
loop around its delay. It uses only the nominal parameters it is configured
with (:class:`comet_sim.controllers.registry.MBCParams`, by default the calibrated
defaults of :mod:`comet_sim.hydraulics`) and the sensor readings, never the
simulator's state, so a plant that differs (pressure, load, dead zone, delay
and lag of the held-out scenarios) is a real mismatch for it too.

Nominal plant, per joint (sensor units: rad for the shoulder motor, cylinder
metres for thigh and shank; :math:`u` the normalised valve command)

.. math::

    u_v = \mathrm{dz}(u), \qquad
    \tau \dot x = u_v(t - T_d) - x, \qquad
    \dot y = v_{max}\, x

(dead zone, transport delay :math:`T_d`, first-order spool lag :math:`\tau`,
velocity source of no-load speed :math:`v_{max}`).

Per tick k (period :math:`T_s`), with the reference known up to :math:`r(k+p)`
(the look-ahead p) and extrapolated beyond it by a polynomial of order
``extrapolation`` (default 3, a cubic) through its last known samples
(:func:`extend_reference`; the controller remembers r(k-1), r(k-2), r(k-3)):

1. **Velocity feed-forward through the inverse chain.** The command held over
   :math:`[t_k, t_k + T_s)` moves the joint over :math:`[t_k + T_d, t_k + T_d + T_s)`.
   Inverting the lag and the velocity source over that window (the mean of the
   continuous inverse :math:`(\dot r + \tau \ddot r)/v_{max}`):

   .. math::

      u_{ff}(k) = \frac{1}{v_{max}}\left[\frac{r(s + T_s) - r(s)}{T_s}
                  + \tau\,\frac{\dot r(s + T_s) - \dot r(s)}{T_s}\right],
      \qquad s = t_k + T_d

   (r at fractional times by linear interpolation of the samples, :math:`\dot r`
   by central differences).

2. **Smith predictor.** A delay-free nominal model (lag and velocity source,
   exact for a command held over the period) is driven by the commanded
   :math:`u_v`; its output :math:`z` gives the prediction of the joint one
   delay ahead,

   .. math:: \hat y(k) = y(k) + z(t_k) - z(t_k - T_d)

   (:math:`z(t_k - T_d)` interpolated from the stored model outputs), and the
   predicted error :math:`e_p(k) = r(t_k + T_d) - \hat y(k)`.

3. **PI feedback on the predicted error**, loop bandwidth ``kp`` [1/s] and
   integral rate ``ki`` [1/s^2]:

   .. math:: u_v(k) = u_{ff}(k) + \frac{k_p e_p(k) + I(k)}{v_{max}}, \qquad
             I(k+1) = I(k) + k_i T_s e_p(k)

4. **Saturation and anti-windup**: :math:`u_v` is clipped to [-1, 1]; the
   integrator is frozen while the command is saturated and the error pushes
   it further (conditional integration). The model of step 2 sees the clipped
   command, so the prediction stays true in saturation.

5. **Inverse dead zone** with the nominal width :math:`d_z`:
   :math:`u = \mathrm{sgn}(u_v)(d_z + (1 - d_z)|u_v|)`. Below
   ``dz_blend`` the inverse is blended linearly to zero,
   :math:`u = u_v (d_z + (1 - d_z) \epsilon)/\epsilon` for :math:`|u_v| < \epsilon`,
   so that a command near zero does not chatter across the gap.

Diagnostics after :meth:`MBC.step` (the closed loop logs them): ``u_hyd``
is the feed-forward part :math:`u_{ff}` (the explicit dead-zone-inverse and
delay compensation), ``u_fb`` the feedback part, both in valve units before
the dead-zone inverse; ``e`` = r(k) - y(k), ``e_pred`` = :math:`e_p`.
"""
from __future__ import annotations

import math

import numpy as np

from comet_sim.base.config import ConfigError
from comet_sim.base.constants import CONTROL_PERIOD

from .base import StepResult
from .rafc import JOINT_TYPE, _expand, check_finite_inputs

__all__ = ["MBC", "extend_reference", "feedforward", "inverse_dead_zone", "lead_steps"]


def lead_steps(delay_s, ts: float) -> np.ndarray:
    """Look-ahead p (steps) at which the feed-forward needs no extrapolation:
    ``ceil(T_d / Ts) + 2`` (r up to t_k + T_d + Ts plus one sample for the central difference)."""
    return np.ceil(np.asarray(delay_s, dtype=float) / ts - 1e-9).astype(int) + 2


def extend_reference(past: np.ndarray, window: np.ndarray, n_ext: int, order: int = 1) -> np.ndarray:
    """Reference samples ``r(k-m) .. r(k+p+n_ext)`` as an array (m + p + 1 + n_ext, n).

    ``past`` holds r(k-m) .. r(k-1) (m, n) (the controller remembers them),
    ``window`` r(k) .. r(k+p) (p+1, n) (what the controller is given); samples
    beyond r(k+p) continue the polynomial of degree ``order`` (0 hold, 1 linear,
    2 quadratic, 3 cubic) through the last ``order + 1`` known samples (Newton's
    backward differences), so it is exact for a reference of that degree.
    ``past`` holds at least ``order`` rows.
    """
    known = np.concatenate([past, window], axis=0)
    if n_ext <= 0:
        return known
    h = np.arange(1, n_ext + 1)[:, None]
    step = known[-1] - known[-2]
    ext = known[-1] + h * step
    if order >= 2:
        ext = ext + 0.5 * h * (h + 1) * (known[-1] - 2 * known[-2] + known[-3])
    if order >= 3:
        ext = ext + (h * (h + 1) * (h + 2) / 6.0) * (known[-1] - 3 * known[-2] + 3 * known[-3] - known[-4])
    if order <= 0:
        ext = np.repeat(known[-1:], n_ext, axis=0)
    return np.concatenate([known, ext], axis=0)


def _interp(samples: np.ndarray, pos: np.ndarray) -> np.ndarray:
    """Linear interpolation of ``samples`` (W, n) at fractional row ``pos`` (n,)."""
    i0 = np.floor(pos).astype(np.intp)
    f = pos - i0
    cols = np.arange(samples.shape[1])
    return (1.0 - f) * samples[i0, cols] + f * samples[i0 + 1, cols]


def feedforward(samples: np.ndarray, origin: int, delay_s, lag_s, v_max, ts: float) -> np.ndarray:
    r"""Step 1: :math:`u_{ff} = [\Delta r + \tau \Delta \dot r] / (T_s v_{max})` at :math:`s = t_k + T_d`.

    ``samples`` (W, n) hold r on the period grid, row ``origin`` being r(k).
    """
    s = origin + np.asarray(delay_s) / ts                    # fractional row of t_k + T_d
    r0, r1 = _interp(samples, s), _interp(samples, s + 1.0)
    rd0 = (_interp(samples, s + 0.5) - _interp(samples, s - 0.5)) / ts
    rd1 = (_interp(samples, s + 1.5) - _interp(samples, s + 0.5)) / ts
    return ((r1 - r0) / ts + np.asarray(lag_s) * (rd1 - rd0) / ts) / np.asarray(v_max)


def inverse_dead_zone(u_v, width, blend: float = 0.02) -> np.ndarray:
    r"""Step 5: :math:`\mathrm{sgn}(u_v)(d_z + (1 - d_z)|u_v|)`, linear to 0 below ``blend``."""
    u_v = np.minimum(np.maximum(np.asarray(u_v, dtype=float), -1.0), 1.0)
    width = np.asarray(width, dtype=float)
    a = np.abs(u_v)
    out = np.sign(u_v) * (width + (1.0 - width) * a)
    if blend > 0:
        lin = u_v * (width + (1.0 - width) * blend) / blend
        out = np.where(a < blend, lin, out)
    return out


class MBC:
    """Model-based controller for all joints; see the module docstring for the tick.

    ``params`` is a :class:`comet_sim.controllers.registry.MBCParams` (per joint type).
    ``lookahead`` p (steps): the reference rows r(k) .. r(k+p) given to
    :meth:`step`; beyond them the reference is extrapolated. :meth:`step` returns a
    :class:`~comet_sim.controllers.base.StepResult` (``u``, ``u_fb`` the PI part,
    ``u_hyd`` the feed-forward, both before the dead-zone inverse).
    """

    #: arrays of shape (rows, n): the joint axis is 1 (stacking, comet_sim.controllers.base)
    JOINT_AXIS_1 = ("zh", "_w_ff", "_w_tg", "_past")

    def __init__(self, params, ts: float = CONTROL_PERIOD, name: str = "mbc", lookahead=None,
                 joint_type=JOINT_TYPE):
        self.name = name
        self.ts = float(ts)
        if not self.ts > 0:
            raise ConfigError("ts", f"{ts!r} is outside the allowed range > 0")
        jt = np.asarray(joint_type, dtype=np.intp)
        self.n = jt.size
        self.params = params
        self.kp = _expand(params.kp, "kp", jt)
        self.ki = _expand(params.ki, "ki", jt)
        self.v_max = _expand(params.v_max, "v_max", jt)
        self.delay = _expand(params.delay_s, "delay_s", jt)
        self.lag = _expand(params.lag_s, "lag_s", jt)
        self.dz = float(params.dead_zone)
        self.blend = float(params.dz_blend)
        self.order = int(getattr(params, 'extrapolation', 1))
        d = np.asarray(params.tuned_preview if lookahead is None else lookahead, dtype=np.intp)
        d = np.full(3, int(d)) if d.ndim == 0 else d
        if d.shape != (3,) or np.any(d < 0):
            raise ConfigError("lookahead", f"{lookahead!r}: allowed integers >= 0")
        self.p = d[jt]
        self.horizon = int(self.p.max())
        self.need = int(lead_steps(self.delay, self.ts).max())
        self.a = np.exp(-self.ts / self.lag)                  # exact lag over one period
        # z history: z(k - j) for j = 0..nh-1, enough to interpolate z(t_k - T_d)
        self.nh = int(math.ceil(float(self.delay.max()) / self.ts)) + 2
        self._cols = np.arange(self.n)
        pos = self.delay / self.ts                             # rows back into zh: z(t_k - T_d)
        self._zi = np.floor(pos).astype(np.intp)
        self._zf = pos - self._zi
        self._tau1a = self.lag * (1.0 - self.a)
        self._w_ff, self._w_tg = self._reference_weights()
        #: the ticks of reference ahead that the controller reads, per joint: its window's rows
        #: with a non-zero weight (at most p, and at most lead_steps: r(t_k + T_d + Ts) and the
        #: sample beyond it for the central difference, interpolated between whole ticks)
        used = (self._w_ff != 0) | (self._w_tg != 0)
        self.lookahead_used = np.array([int(np.flatnonzero(used[3:, j]).max(initial=0))
                                        for j in range(self.n)], dtype=int)
        self.reset(np.zeros(self.n))

    def reset(self, y0) -> None:
        y0 = np.asarray(y0, dtype=float)
        if y0.shape != (self.n,) or not np.isfinite(y0).all():
            raise ValueError(f"y0: expected {self.n} finite values, got {y0!r}")
        self.x = np.zeros(self.n)                 # model spool state
        self.z = np.zeros(self.n)                 # delay-free model output
        self.zh = np.zeros((self.nh, self.n))     # zh[j] = z(k - j)
        self.i_state = np.zeros(self.n)
        self._past = None
        self.e = np.zeros(self.n)
        self.edot = np.zeros(self.n)
        self.e_pred = np.zeros(self.n)
        self.u_fb = np.zeros(self.n)
        self.u_hyd = np.zeros(self.n)
        self.u = np.zeros(self.n)

    def _samples(self, known: np.ndarray) -> np.ndarray:
        """r(k-3) .. r(k+need+1) per joint from the known rows r(k-3) .. r(k+H), each joint
        extended beyond its own look-ahead p (:func:`extend_reference`)."""
        total = self.need + 1
        out = np.empty((total + 5, self.n))
        for p in np.unique(self.p):
            m = self.p == p
            ext = extend_reference(known[:3, m], known[3:4 + p, m], total - p + 1, self.order)
            out[:, m] = ext[:total + 5]
        return out

    def _reference_weights(self) -> tuple[np.ndarray, np.ndarray]:
        """Steps 1 and 2's use of the reference as fixed linear maps.

        The extrapolation, the interpolation and the feed-forward are linear in
        the known rows r(k-3) .. r(k+H), with weights that depend only on the
        nominal delay, lag and v_max: they are computed once here by feeding
        unit rows through :meth:`_samples`, :func:`feedforward` and the
        interpolation, and a tick is then two weighted sums.
        """
        nk = 4 + self.horizon
        w_ff, w_tg = np.zeros((nk, self.n)), np.zeros((nk, self.n))
        for i in range(nk):
            unit = np.zeros((nk, self.n))
            unit[i] = 1.0
            smp = self._samples(unit)
            w_ff[i] = feedforward(smp, 3, self.delay, self.lag, self.v_max, self.ts)
            w_tg[i] = _interp(smp, 3 + self.delay / self.ts)
        return w_ff, w_tg

    def step(self, y, r) -> np.ndarray:
        y, r = check_finite_inputs(y, r, self.n, self.horizon)
        if self._past is None:
            self._past = np.repeat(r[:1], 3, axis=0)
        known = np.concatenate([self._past, r])               # r(k-3) .. r(k+H)
        self._past = known[1:4]
        u_ff = np.einsum("ij,ij->j", known, self._w_ff)        # step 1
        r_tg = np.einsum("ij,ij->j", known, self._w_tg)        # r(t_k + T_d)
        # step 2, Smith predictor: y one delay ahead
        zh = self.zh
        z_del = (1.0 - self._zf) * zh[self._zi, self._cols] + self._zf * zh[self._zi + 1, self._cols]
        e_p = r_tg - (y + self.z - z_del)
        # step 3-4: PI on the predicted error, saturation, conditional integration
        fb = (self.kp * e_p + self.i_state) / self.v_max
        v = u_ff + fb
        u_v = np.minimum(np.maximum(v, -1.0), 1.0)
        push = (v != u_v) & (np.sign(e_p) == np.sign(v))
        self.i_state = np.where(push, self.i_state, self.i_state + self.ki * self.ts * e_p)
        # advance the delay-free model over the period with the held command
        self.z = self.z + self.v_max * (u_v * self.ts + (self.x - u_v) * self._tau1a)
        self.x = self.a * self.x + (1.0 - self.a) * u_v
        zh[1:] = zh[:-1]
        zh[0] = self.z
        u = inverse_dead_zone(u_v, self.dz, self.blend)        # step 5
        e = r[0] - y
        self.edot = (e - self.e) / self.ts
        self.e, self.e_pred, self.u_hyd, self.u_fb, self.u = e, e_p, u_ff, fb, u
        return StepResult(u, fb, u_ff)

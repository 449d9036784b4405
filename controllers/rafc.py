r"""Robust adaptive fuzzy controller (RAFC) with hydraulic delay compensation.

Barai & Nonami, Robotica 25 (2007), section 3 (eqs. 9-16) and the pseudo code
of Fig. 9; see ``docs/papers.md#hexapod-paper``. One :class:`RAFC`
instance runs all 18 joints at once (numpy over (18,) and (18, 49)); its
parameters are given per joint type (shoulder, thigh, shank) and expanded to
the 18 joints with ``JOINT_TYPE = tile([0, 1, 2], 6)``.

Sign convention
---------------
The paper writes the tracking error ``e_p = y - y_m`` (eq. 2) and the
adaptation ``theta_dot = -gamma xi B^T P e_p``; its Fig. 9 pseudo code however
adds ``+gamma * e_bar * xi``, i.e. it works with the opposite sign. Here

    e = r - y          (= -e_p: positive when the joint is behind the reference)
    edot = (e(k) - e(k-1)) / Ts

so that, with a valve whose positive command increases the sensor reading, a
positive e calls for a positive command increment: the PI-like FAM table
(positive output for positive e and edot) drives y toward r. In this sign the
paper's eq. 13 reads ``theta_dot = +gamma xi B^T P e - gamma sigma_s theta``
(exactly Fig. 9's step 9), and eq. 15 is unchanged
(``u_hyd = eta [r(k+1) - y(k)]`` is positive when y is below the next reference).

Per tick (Fig. 9 order)
-----------------------
1. e, edot; normalised inputs ``x = (Se e, Sd edot)`` on [-1, 1] (edge sets saturate).
2. ``xi = triangular_basis(x)``, 7 sets per input, 49 rules, rule ``i*7 + j``.
3. ``e_bar = B^T P (Se e, Se edot)`` (eq. 13's filtered error, p21 e + p22 edot of
   Fig. 9 step 8, in normalised error units: one factor Se on e and edot so the
   companion form of A is kept; gamma is then per normalised unit per second).
4. adaptation, eq. 13-14, forward Euler at Ts (:func:`adapt_theta`).
5. ``del_u = out_scale * theta^T xi`` (eq. 9), ``u_fb(k) = u_fb(k-1) + del_u``
   (incremental, PI-like; Fig. 9 steps 11-12).
6. ``u_hyd = eta [r(k+d) - y(k)]`` (eq. 15, preview d; d = 1 is the paper).
7. ``u = clip(u_fb + u_hyd, -1, 1)`` (eq. 16), with anti-windup on u_fb.

Adaptation form: why the literal Fig. 9 law drifts, and the fix
---------------------------------------------------------------
``adaptation_form = "incremental"`` is Fig. 9 literally: the adapted table
theta is the *increment* table, ``u_fb(k) = u_fb(k-1) + os theta^T xi``. Near
the operating point (the inputs stay within +-0.1 of [-1, 1] on this plant)
the centre rules fire, and eq. 13 moves their singletons by
``Ts gamma xi e_bar``: a singleton that has moved gives a non-zero increment
at zero error, so ``u_fb`` ramps. In this form theta is an integral of the
filtered error and ``u_fb`` an integral of theta: adaptation adds a *double
integrator* to a loop that already has the plant's velocity-source integrator
and a 0.2-0.4 s delay, and the loop slowly slides into a limit cycle (the
shoulder RMS of a 60 s walk grows 1.9 -> 7.4 deg per 12 s window). The
sigma-modification does not stop it, because the drift needs only a small
change of |theta| (|theta| stays near M0's lower bound).

``adaptation_form = "positional"`` keeps the paper's structure and applies
eq. 13 where its Lyapunov argument applies, to a term that enters the
command directly, as eq. 9 writes ``u = theta^T xi``: the fixed Fig. 8 table
theta(0) stays the incremental PI, and the adapted part acts positionally,

    u_fb(k) = u_fb(k-1) + os theta(0)^T xi(k)        (the fixed PI-like table)
    u_ad(k) = os (theta(k) - theta(0))^T xi(k)        (adaptive, eq. 9 form)
    u(k)    = clip(u_fb(k) + u_ad(k) + u_hyd(k), -1, 1)

with theta adapted by eqs. 13-14 unchanged. The adaptive term is then a
bounded, state-dependent correction (sigma-modification bounds |theta|),
not a second integrator, and the 60 s walk stays at 1.5-1.9 deg per window.
``scripts/tune.py`` tunes ``rafc`` in this form; the literal form stays
selectable for reproducing the paper.

The positional form removes the limit cycle, but eq. 14 alone still lets the
adapted part wander: it bounds |theta| only by 2 M0, and on a 10-minute walk
|theta - theta(0)| grew to ~23 within three minutes while the shoulder RMS
went 1.7 -> 3.6 deg (measured with gains tuned on 120 s runs, which cannot
see it). The documented variant adds a **projection** of the adapted part
onto a ball, applied after each eq. 13 step (:func:`project_adapted`),

    theta <- theta(0) + (theta - theta(0)) min(1, b / |theta - theta(0)|)

with ``b = adaptation_bound`` per joint type (tuned). The projection keeps
eq. 13's direction inside the ball and only stops the outward drift on its
boundary, the standard projection modification of adaptive control; the
10-minute walk then ends within 1 % of its second minute. ``None`` (the
field default) leaves eq. 14 alone.

Input scale factors for these sensor units (derivation)
-------------------------------------------------------
The paper (section 5) chooses the scale factors so that the normalised inputs
span the swing of the signals, and its values (14.5/25/160 for e, 1/2/10 for
edot, output 0.25/0.475/0.14) are for its own, unstated, sensor units. Here the
sensors read rad (shoulder) and cylinder metres (thigh, shank), so they are
re-derived from the actuator, the delay and the linear region of the fuzzy
PI:

* **edot**: the error rate cannot swing much beyond the actuator speed, so
  ``Sd = 1 / v_max``: with the MuJoCo plant's valve speeds
  (:mod:`comet_sim.hydraulics`: 1.0 rad/s shoulder motor, 0.08 m/s cylinders)
  1.0 s/rad (shoulder) and 12.5 s/m (thigh, shank). (The synthetic plant of
  :mod:`comet_sim.controllers.synthetic_plant`, 0.3 rad/s and 0.1 m/s, gives 3.33 and 10;
  the paper's shank value is also 10.)
* **e**: near the origin the FAM table is linear, ``theta^T xi = 3 (x_e + x_d)``,
  so the incremental output sums to a PI law ``u_fb = Kp e + Ki int(e)`` with
  ``Kp = 3 os Sd / Ts`` and ``Ki = 3 os Se / Ts``: the integral corner is
  ``Ki/Kp = Se/Sd``. On this plant (a velocity source behind a 0.2-0.3 s delay)
  the loop crossover that leaves ~50 deg of phase margin is
  ``wc ~ 1.45 rad/s`` (shoulder), ``2.6`` (thigh), ``2.7`` (shank), and a PI
  corner at ``wc/4`` costs ~14 deg. Hence ``Se = (wc/4) Sd``: 0.3625 /rad
  (shoulder), 8.125 /m (thigh), 8.4375 /m (shank) on the MuJoCo plant
  (1.2, 6.5, 6.75 on the synthetic one).  (The paper's much larger
  Se/Sd of 12-16 /s is an integral-dominant law; on a velocity-source plant it
  oscillates, which is why the values are not taken over.)
* **output**: ``os = Kp Ts / (3 Sd)`` with Kp the loop gain giving that
  crossover, ``Kp = wc (1 - dz) / v_max`` split between the fuzzy part and
  the delay compensation (which is itself a proportional term ``eta e`` plus a
  reference feed-forward). The default gives the fuzzy part half of it:
  ``os = 0.5 wc (1 - dz) Ts / (3 Sd v_max) = 0.5 wc (1 - dz) Ts / 3``
  = 0.013 (shoulder), 0.0234 (thigh), 0.0243 (shank).

Those are the defaults of :class:`comet_sim.controllers.registry.RAFCParams`;
``scripts/tune.py`` then tunes eta, out_scale, gamma, sigma0 and the projection bound
adaptation_bound (and the preview d); M0 stays at its field default.
"""
from __future__ import annotations

import numpy as np
import scipy.linalg

from comet_sim.base.config import ConfigError, check_range
from comet_sim.base.constants import CONTROL_PERIOD

from .base import StepResult
from .fuzzy import triangular_basis

__all__ = [
    "JOINT_TYPE", "N_SETS", "N_RULES", "fam_table_pi", "companion", "check_hurwitz",
    "riccati_p", "riccati_residual", "sigma_s", "fuzzy_output", "adapt_theta", "project_adapted",
    "delay_compensation", "total_command", "RAFC",
]

JOINT_TYPE = np.tile([0, 1, 2], 6)
N_SETS = 7
N_RULES = N_SETS * N_SETS


def fam_table_pi(n_sets: int = N_SETS, out_lo: float = -3.0, out_hi: float = 3.0) -> np.ndarray:
    """The PI-like 7x7 FAM table of Fig. 8 as theta(0), rules in C order (i*7 + j).

    Row i is the e set (NB..PB), column j the edot set; the output singleton is
    ``clip((i - 3) + (j - 3), -3, 3)``: the usual diagonal table NB..PB with unit
    spacing on [-3, 3]. Returns shape (49,). Its norm is sqrt(232) = 15.23.
    """
    c = n_sets // 2
    i, j = np.meshgrid(np.arange(n_sets), np.arange(n_sets), indexing="ij")
    step = (out_hi - out_lo) / (n_sets - 1)
    return np.clip(((i - c) + (j - c)) * step, out_lo, out_hi).astype(float).ravel()


def companion(k) -> np.ndarray:
    """A of eq. 12: companion matrix of ``s^n + k1 s^(n-1) + ... + kn`` for k = (k1, ..., kn)."""
    k = np.asarray(k, dtype=float).ravel()
    n = k.size
    a = np.zeros((n, n))
    a[:-1, 1:] = np.eye(n - 1)
    a[-1, :] = -k[::-1]
    return a


def check_hurwitz(k, name: str = "k") -> np.ndarray:
    """Raise ConfigError unless ``s^n + k1 s^(n-1) + ... + kn`` is Hurwitz (eq. 2)."""
    k = np.asarray(k, dtype=float).ravel()
    if k.size < 1 or not np.all(np.isfinite(k)):
        raise ConfigError(name, f"{k.tolist()} must be finite gains (k1, ..., kn)")
    eig = np.linalg.eigvals(companion(k))
    if not np.all(eig.real < 0):
        raise ConfigError(name, f"{k.tolist()} is not Hurwitz (roots {np.round(eig, 4).tolist()}); "
                                "allowed: gains whose polynomial has all roots with negative real "
                                "part (for n = 2: k1 > 0 and k2 > 0)")
    return k


def riccati_p(k1: float, k2: float, r: float, rho: float, Q=None) -> np.ndarray:
    """Eq. 11: SPD P of ``P A + A^T P + Q - (2/r) P B B^T P + (1/rho^2) P B B^T P = 0``.

    A is the companion matrix [[0, 1], [-k2, -k1]] of eq. 12, B = [0, 1]^T, Q = I
    by default (the paper's choice). It is a standard CARE with
    ``R = r rho^2 / (2 rho^2 - r)`` (R^-1 = 2/r - 1/rho^2), solved with
    scipy.linalg.solve_continuous_are. Needs r > 0, rho > 0, 2 rho^2 > r, and
    k Hurwitz (k1 > 0, k2 > 0); anything else raises ConfigError.
    """
    r = check_range("r", r, 0.0, None, lo_open=True)
    rho = check_range("rho", rho, 0.0, None, lo_open=True)
    if not 2.0 * rho * rho > r:
        raise ConfigError("rho", f"2 rho^2 = {2 * rho * rho:g} must exceed r = {r:g} "
                                 f"(allowed: rho > sqrt(r/2) = {np.sqrt(r / 2):g})")
    a = companion(check_hurwitz([k1, k2], "k"))
    b = np.array([[0.0], [1.0]])
    q = np.eye(2) if Q is None else np.asarray(Q, dtype=float)
    if q.shape != (2, 2) or not np.allclose(q, q.T) or np.any(np.linalg.eigvalsh((q + q.T) / 2) < 0):
        raise ConfigError("Q", "must be a symmetric positive semi-definite 2x2 matrix")
    rr = np.array([[r * rho * rho / (2.0 * rho * rho - r)]])
    p = scipy.linalg.solve_continuous_are(a, b, q, rr)
    return 0.5 * (p + p.T)


def riccati_residual(p, k1: float, k2: float, r: float, rho: float, Q=None) -> np.ndarray:
    """Left-hand side of eq. 11 for a given P (zero for the solution)."""
    a = companion([k1, k2])
    b = np.array([[0.0], [1.0]])
    q = np.eye(2) if Q is None else np.asarray(Q, dtype=float)
    pbbp = p @ b @ b.T @ p
    return p @ a + a.T @ p + q - (2.0 / r) * pbbp + (1.0 / rho ** 2) * pbbp


def sigma_s(theta_norm, M0, sigma0) -> np.ndarray:
    """Eq. 14: continuous switching sigma-modification.

    ``0`` for |theta| < M0; ``sigma0 (|theta|/M0 - 1)`` for M0 <= |theta| <= 2 M0;
    ``sigma0`` above 2 M0. Continuous at M0 and 2 M0 (the standard form; the
    extracted text garbles the middle branch, docs/papers.md#hexapod-readings). Vectorised;
    M0 and sigma0 must be > 0 (ConfigError otherwise).
    """
    M0 = np.asarray(M0, dtype=float)
    sigma0 = np.asarray(sigma0, dtype=float)
    if not np.all(np.isfinite(M0) & (M0 > 0)):
        raise ConfigError("M0", f"{M0.tolist()} is outside the allowed range > 0")
    if not np.all(np.isfinite(sigma0) & (sigma0 > 0)):
        raise ConfigError("sigma0", f"{sigma0.tolist()} is outside the allowed range > 0")
    return _sigma_s_core(np.asarray(theta_norm, dtype=float), M0, sigma0)


def _sigma_s_core(theta_norm, M0, sigma0):
    return sigma0 * np.minimum(np.maximum(theta_norm / M0 - 1.0, 0.0), 1.0)


def fuzzy_output(theta: np.ndarray, xi: np.ndarray) -> np.ndarray:
    """Eq. 9 (and eq. 6): ``theta^T xi(x)`` per joint; theta, xi of shape (..., 49)."""
    return np.einsum("...l,...l->...", theta, xi)


def adapt_theta(theta, xi, e_bar, gamma, M0, sigma0, ts, check: bool = True) -> np.ndarray:
    """Eq. 13 with eq. 14, forward Euler at the control period Ts.

    ``theta(k+1) = theta(k) + Ts gamma (xi e_bar - sigma_s(|theta(k)|) theta(k))``,
    where ``e_bar = B^T P e`` in this module's sign (e = r - y), i.e. the paper's
    ``-gamma xi B^T P e_p - gamma sigma_s theta`` with e_p = y - y_m.
    theta, xi: (..., 49); e_bar, gamma, M0, sigma0: (...,). ``check=False`` skips
    the parameter checks (the controller validated them once at construction).
    """
    norm = np.sqrt(np.einsum("...l,...l->...", theta, theta))
    s = sigma_s(norm, M0, sigma0) if check else _sigma_s_core(norm, M0, sigma0)
    g = (ts * np.asarray(gamma))[..., None]
    return theta + g * (xi * np.asarray(e_bar)[..., None] - s[..., None] * theta)


def project_adapted(theta, theta0, bound) -> np.ndarray:
    r"""Projection of the adapted part onto a ball: :math:`|\theta - \theta(0)| \le` ``bound``.

    Applied after each eq. 13 step when ``adaptation_bound`` is set (the
    ``rafc`` variant that stays stable on long runs, see the module doc):
    :math:`\theta \leftarrow \theta(0) + (\theta - \theta(0)) \min(1, b/|\theta - \theta(0)|)`,
    per joint. theta, theta0: (..., 49); bound: a scalar or (...,).
    """
    d = theta - theta0
    n = np.sqrt(np.einsum("...l,...l->...", d, d))
    scale = np.minimum(1.0, np.asarray(bound) / np.maximum(n, 1e-300))
    return theta0 + d * scale[..., None]


def delay_compensation(r_ahead, y, eta) -> np.ndarray:
    """Eq. 15: ``u_hyd(k) = eta [r(k+d) - y(k)]`` (d = 1 is the paper's one-step-ahead)."""
    return np.asarray(eta) * (np.asarray(r_ahead) - np.asarray(y))


def total_command(u_fb, u_hyd) -> np.ndarray:
    """Eq. 16: ``u(k) = theta^T xi + u_hyd``, clipped to the valve range [-1, 1]."""
    return np.minimum(np.maximum(u_fb + u_hyd, -1.0), 1.0)


def _expand(v, name, jt):
    a = np.asarray(v, dtype=float)
    if a.ndim == 0:
        a = np.full(3, float(a))
    if a.shape != (3,):
        raise ConfigError(name, f"expected a scalar or 3 values (shoulder, thigh, shank), got {v!r}")
    return a[jt]


def check_finite_inputs(y: np.ndarray, r: np.ndarray, n: int, horizon: int) -> tuple[np.ndarray, np.ndarray]:
    """Shape-check y (n,) and r (horizon+1, n); NaN/inf raise ValueError naming the joint."""
    y = np.asarray(y, dtype=float)
    r = np.asarray(r, dtype=float)
    if y.shape != (n,):
        raise ValueError(f"y: expected shape ({n},), got {y.shape}")
    if r.ndim == 1 and horizon == 0 and r.shape == (n,):
        r = r[None, :]
    if r.shape != (horizon + 1, n):
        raise ValueError(f"r: expected shape ({horizon + 1}, {n}) = r(k..k+{horizon}), got {r.shape}")
    if not np.isfinite(y).all():
        j = int(np.flatnonzero(~np.isfinite(y))[0])
        raise ValueError(f"y[{j}] (joint {j}) = {y[j]}: e and edot of joint {j} would be NaN; "
                         "allowed: finite sensor values")
    if not np.isfinite(r).all():
        i, j = (int(v[0]) for v in np.nonzero(~np.isfinite(r)))
        raise ValueError(f"r[{i}, {j}] (joint {j}, reference k+{i}) = {r[i, j]}: e of joint {j} would "
                         "be NaN; allowed: finite references")
    return y, r


class RAFC:
    """Eqs. 9-16 for all joints; see the module docstring for the tick.

    ``params`` is a :class:`comet_sim.controllers.registry.RAFCParams` (per-type tuples).
    Switches: ``params.compensation`` (eq. 15 on/off), ``params.adaptation``
    (eq. 13 on/off), ``params.preview`` (d per joint type; 1 = the paper).

    :meth:`step` returns a :class:`~comet_sim.controllers.base.StepResult`: ``u``,
    ``u_fb`` (the fuzzy part, fixed table plus adapted part) and ``u_hyd`` (eq. 15).
    Diagnostics after :meth:`step`: ``e, edot, u_fb, u_hyd, u, theta (18, 49),
    xi (18, 49), e_bar``.
    """

    #: not used by the tick (B^T P is kept per joint in ``btp``): stacked controllers keep the first's
    STACK_IGNORE = ("P",)

    def __init__(self, params, ts: float = CONTROL_PERIOD, name: str = "rafc", joint_type=JOINT_TYPE):
        self.name = name
        self.ts = check_range("ts", ts, 0.0, None, lo_open=True)
        self.params = params
        jt = np.asarray(joint_type, dtype=np.intp)
        self.n = jt.size
        p = params
        self.se = _expand(p.e_scale, "e_scale", jt)
        self.sd = _expand(p.edot_scale, "edot_scale", jt)
        self.os = _expand(p.out_scale, "out_scale", jt)
        self.gamma = _expand(p.gamma, "gamma", jt)
        self.M0 = _expand(p.M0, "M0", jt)
        self.sigma0 = _expand(p.sigma0, "sigma0", jt)
        self.eta = _expand(p.eta, "eta", jt)
        for nm, v in (("e_scale", self.se), ("edot_scale", self.sd), ("out_scale", self.os),
                      ("gamma", self.gamma), ("M0", self.M0), ("sigma0", self.sigma0)):
            if not np.all(v > 0):
                raise ConfigError(nm, f"{v.tolist()} is outside the allowed range > 0")
        if not np.all(self.eta >= 0):
            raise ConfigError("eta", f"{self.eta.tolist()} is outside the allowed range >= 0")
        if np.any(self.gamma * self.sigma0 * self.ts >= 1.0):
            lim = 1.0 / (self.gamma * self.ts)          # per joint (gamma may differ per joint type)
            per_type = [f"{float(lim[j]):.4g}" for j in range(min(3, len(lim)))]
            raise ConfigError("sigma0", "gamma * sigma0 * ts must stay below 1 for the discretised "
                                        f"leakage to be stable; allowed: sigma0 < 1/(gamma ts) = "
                                        f"{per_type} (shoulder, thigh, shank)")
        d = np.asarray(p.preview, dtype=np.intp)
        d = np.full(3, int(d)) if d.ndim == 0 else d
        if d.shape != (3,) or np.any(d < 0):
            raise ConfigError("preview", f"{p.preview!r}: allowed integers >= 0 (0, 1 = paper, ...)")
        self.d = d[jt]
        self.horizon = int(self.d.max())
        self.compensation = bool(p.compensation)
        self.adaptation = bool(p.adaptation)
        self.positional = getattr(p, "adaptation_form", "incremental") == "positional"
        b = getattr(p, "adaptation_bound", None)
        self.bound = None if b is None else _expand(b, "adaptation_bound", jt)
        if self.bound is not None and not np.all(self.bound > 0):
            raise ConfigError("adaptation_bound", f"{self.bound.tolist()} is outside the allowed range > 0")
        # eq. 11 per joint type -> B^T P row (p21, p22)
        k1 = np.broadcast_to(np.asarray(p.k1, dtype=float), (3,))
        k2 = np.broadcast_to(np.asarray(p.k2, dtype=float), (3,))
        rw = np.broadcast_to(np.asarray(p.r_weight, dtype=float), (3,))
        rho = np.broadcast_to(np.asarray(p.rho, dtype=float), (3,))
        self.P = np.stack([riccati_p(k1[t], k2[t], rw[t], rho[t]) for t in range(3)])
        self.btp = self.P[:, 1, :][jt]                     # (n, 2): B^T P
        self.theta0 = np.tile(fam_table_pi(), (self.n, 1))
        if np.any(np.linalg.norm(self.theta0, axis=1) > self.M0):
            raise ConfigError("M0", f"{np.unique(self.M0).tolist()} must be >= |theta(0)| = "
                                    f"{np.linalg.norm(fam_table_pi()):.4g} (eq. 14 constraint)")
        self._cols = np.arange(self.n)
        self.reset(np.zeros(self.n))

    def reset(self, y0) -> None:
        """Start a run at sensor values y0: theta back to the FAM table, u_fb = 0."""
        y0 = np.asarray(y0, dtype=float)
        if y0.shape != (self.n,) or not np.isfinite(y0).all():
            raise ValueError(f"y0: expected {self.n} finite values, got {y0!r}")
        self.theta = self.theta0.copy()
        self.u_fb = np.zeros(self.n)
        self.u_hyd = np.zeros(self.n)
        self.u = np.zeros(self.n)
        self.e = np.zeros(self.n)
        self.edot = np.zeros(self.n)
        self.e_bar = np.zeros(self.n)
        self.xi = np.zeros((self.n, N_RULES))
        self._e_prev = None

    def step(self, y, r) -> np.ndarray:
        y, r = check_finite_inputs(y, r, self.n, self.horizon)
        e = r[0] - y                                           # e = r - y = -(paper's e)
        edot = np.zeros(self.n) if self._e_prev is None else (e - self._e_prev) / self.ts
        self._e_prev = e
        x = np.empty((self.n, 2))
        x[:, 0] = self.se * e                                  # normalised inputs
        x[:, 1] = self.sd * edot
        xi = triangular_basis(x, N_SETS, -1.0, 1.0)            # (n, 49)
        e_bar = self.se * (self.btp[:, 0] * e + self.btp[:, 1] * edot)   # B^T P e, normalised
        if self.adaptation:
            self.theta = adapt_theta(self.theta, xi, e_bar, self.gamma, self.M0, self.sigma0,
                                     self.ts, check=False)
            if self.bound is not None:
                self.theta = project_adapted(self.theta, self.theta0, self.bound)
        if self.positional:
            # the fixed Fig. 8 table stays the incremental PI; the adapted part
            # theta - theta(0) acts positionally, as eq. 9 writes u = theta^T xi
            del_u = self.os * fuzzy_output(self.theta0, xi)
            u_ad = self.os * fuzzy_output(self.theta - self.theta0, xi)
        else:
            del_u = self.os * fuzzy_output(self.theta, xi)
            u_ad = 0.0
        if self.compensation:
            u_hyd = delay_compensation(r[self.d, self._cols], y, self.eta)
        else:
            u_hyd = np.zeros(self.n)
        # incremental state with anti-windup: the increment is dropped while the
        # total command is saturated in the direction the increment pushes it
        cand = np.minimum(np.maximum(self.u_fb + del_u, -1.0), 1.0)
        tot = cand + u_ad + u_hyd
        wind = (np.abs(tot) > 1.0) & (np.sign(del_u) == np.sign(tot))
        self.u_fb = np.where(wind, self.u_fb, cand)
        self.u_ad = u_ad
        u = total_command(self.u_fb + u_ad, u_hyd)
        self.e, self.edot, self.e_bar, self.xi, self.u_hyd, self.u = e, edot, e_bar, xi, u_hyd, u
        return StepResult(u, self.u_fb + u_ad, u_hyd)

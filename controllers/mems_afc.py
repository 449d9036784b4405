r"""Direct adaptive fuzzy controller with a supervisory compensator for the MEMS gyroscope.

Fei, Juan & Li, "An adaptive fuzzy control approach for the robust tracking of
a MEMS gyroscope sensor", Int. J. Adv. Robotic Systems 8(5), 2011, eqs. 6-24
(equations, parameters and the readings chosen: ``docs/papers.md#gyroscope-paper``).

Per axis i in {x, y}:

* tracking error            e = q_m - q                        (eq. 10)
* error dynamics matrix     Lambda = [[0, 1], [-k2, -k1]],  bc = [0, 1]^T (eq. 16)
* Lyapunov matrix           Lambda^T P + P Lambda = -Q          (eq. 17)
* sliding variable          s = e^T P bc = e p12 + e_dot p22    (eqs. 12, 23)
* fuzzy control             u_c = Theta^T xi(x)                 (eqs. 6, 11)
* supervisory compensator   u_d = kd sgn(s)  (eq. 12)  or  kd tanh(s)
* total control             u = u_c + u_d                       (eq. 11)
* adaptive law              Theta_dot = gamma s xi(x)           (eq. 23)

with gamma = 600, Theta(0) = 0, Q = diag(50, 50), k1 = 2, k2 = 1, kd = 150.
For these numbers P = [[75, 25], [25, 25]], so s = 25 (e + e_dot).

The fuzzy system is the 36-rule product basis of the six Fig. 3 membership
functions (:func:`comet_sim.controllers.fuzzy.mems_fig3_set`), two inputs per rule.
Which two signals feed it is left open by the extracted text; it is the
``fuzzy_input`` option:

``"q_qdot"`` (default)
    each axis its own (q_i, q_dot_i / qdot_scale), qdot_scale = 7 by default
    (about the reference frequencies 6.71 and 5.11, so both inputs span about
    [-1.2, 1.2] of the [-3, 3] universe). This is the reading that reproduces
    the paper's reported behaviour: the fuzzy controller alone stays bounded
    with tracking errors peaking near 0.2-0.3 (Fig. 5: "around 0.2"), and the
    supervisory compensator drives them to almost zero (Figs. 6-7).
``"e_edot"``
    each axis its own (e_i, e_dot_i): the usual direct adaptive fuzzy design.
    Here the fuzzy controller alone already tracks to RMS 0.02-0.03 and the
    compensator barely improves on it (the ordering of the paper is not
    reproduced); with xi depending on e_dot the loop is also stiffer.
``"xy"``
    both axes share xi(x, y) of the two positions, as Fig. 3's axis label
    "x, y" suggests (one Theta column per axis). Without the compensator this
    reading diverges.

Measured (scripts/mems_targets.py; f1, +-10 % variation seed 0, 30 time
units, RMS error x / y over [5, 30]):

==========  =====================  ===============  ===============
inputs      fuzzy                  fuzzy-sc (sgn)   fuzzy-sc-tanh
==========  =====================  ===============  ===============
q_qdot      0.090 / 0.049 (max     0.0037 / 0.0026  0.0045 / 0.0031
            abs 0.27 / 0.16)
e_edot      0.020 / 0.031          0.016 / 0.027    0.016 / 0.027
xy          diverges               0.0031 / 0.0053  0.0033 / 0.0053
==========  =====================  ===============  ===============

Discretisation: the controller is continuous-time; it is evaluated at every
physics step h, and Theta is integrated with forward Euler,
Theta_{k+1} = Theta_k + h * Theta_dot_k (so at every sampled instant the
update obeys eq. 23 exactly).

Everything is vectorised over the two axes; there are no per-rule loops.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from comet_sim.controllers.fuzzy import mems_fig3_memberships, mems_fig3_set, product_basis

__all__ = [
    "VARIANTS", "FUZZY_INPUTS", "AFCParams", "MemsAFC",
    "error_dynamics_matrix", "lyapunov_p", "tracking_error", "sliding_variable",
    "fuzzy_inputs", "fuzzy_basis", "fuzzy_control", "supervisory_compensator",
    "control_force", "adaptive_law",
]

#: Controller variants: fuzzy alone, fuzzy + sgn compensator, fuzzy + tanh compensator, u = 0.
VARIANTS = ("fuzzy", "fuzzy-sc", "fuzzy-sc-tanh", "open-loop")
#: Readings of the fuzzy system's inputs (module docstring).
FUZZY_INPUTS = ("e_edot", "xy", "q_qdot")

_FIG3 = mems_fig3_set()
N_RULES = len(_FIG3) ** 2  # 36


@dataclass
class AFCParams:
    """Design constants of the adaptive fuzzy controller (paper values by default)."""

    gamma: float = 600.0
    kd: float = 150.0
    k1: float = 2.0
    k2: float = 1.0
    q_diag: tuple[float, float] = (50.0, 50.0)
    fuzzy_input: str = "q_qdot"
    qdot_scale: float = 7.0


def error_dynamics_matrix(k1: float, k2: float) -> np.ndarray:
    """Lambda = [[0, 1], [-k2, -k1]] of the error dynamics e_dot = Lambda e + bc(...) (eq. 16)."""
    return np.array([[0.0, 1.0], [-float(k2), -float(k1)]])


def lyapunov_p(k1: float = 2.0, k2: float = 1.0, q_diag=(50.0, 50.0)) -> np.ndarray:
    """P solving Lambda^T P + P Lambda = -Q, symmetric positive definite (eq. 17).

    ``scipy.linalg.solve_continuous_lyapunov(a, q)`` solves a X + X a^H = q,
    so it is called with a = Lambda^T and q = -Q.
    """
    from scipy.linalg import solve_continuous_lyapunov     # here: importing the CLI need not load scipy

    lam = error_dynamics_matrix(k1, k2)
    if np.any(np.linalg.eigvals(lam).real >= 0):
        raise ValueError(f"Lambda is not Hurwitz for k1={k1}, k2={k2}")
    p = solve_continuous_lyapunov(lam.T, -np.diag(np.asarray(q_diag, dtype=float)))
    return 0.5 * (p + p.T)


def tracking_error(q, qd, qm, qmd):
    """e = q_m - q and e_dot = q_m_dot - q_dot, per axis (eq. 10)."""
    return np.asarray(qm) - np.asarray(q), np.asarray(qmd) - np.asarray(qd)


def sliding_variable(e, ed, p: np.ndarray):
    """s = e^T P bc = e p12 + e_dot p22, per axis (eqs. 12 and 23; bc = [0, 1]^T)."""
    return e * p[0, 1] + ed * p[1, 1]


def fuzzy_inputs(mode: str, q, qd, e, ed, qdot_scale: float = 7.0) -> np.ndarray:
    """The two inputs of the fuzzy system per axis, shape (2 axes, 2 inputs) (eq. 6).

    See the module docstring for the readings ``e_edot``, ``xy`` and ``q_qdot``.
    """
    if mode == "e_edot":
        return np.stack([e, ed], axis=-1)
    if mode == "xy":
        q = np.asarray(q, dtype=float)
        return np.broadcast_to(q, (2, 2))
    if mode == "q_qdot":
        return np.stack([np.asarray(q, dtype=float), np.asarray(qd, dtype=float) / qdot_scale], axis=-1)
    raise ValueError(f"unknown fuzzy_input {mode!r}; allowed: {', '.join(FUZZY_INPUTS)}")


def fuzzy_basis(inputs) -> np.ndarray:
    """xi(x): the 36-rule Fig. 3 product basis, rows normalised to 1 (eq. 6).

    ``inputs`` has shape (..., 2); returns shape (..., 36). Same values as
    ``mems_fig3_set().basis(inputs)`` (the one-pass membership evaluation of
    :func:`comet_sim.controllers.fuzzy.mems_fig3_memberships` is used for speed).
    """
    return product_basis(mems_fig3_memberships(inputs))


def fuzzy_control(theta: np.ndarray, xi: np.ndarray) -> np.ndarray:
    """u_c = Theta^T xi(x), one output per axis (eqs. 6 and 11). theta, xi: (2, 36)."""
    return np.einsum("ij,ij->i", theta, xi)


def supervisory_compensator(s, kd: float, mode: str = "sgn") -> np.ndarray:
    """u_d = kd sgn(e^T P bc) (eq. 12), or the chattering-free kd tanh(e^T P bc)."""
    if mode == "sgn":
        return kd * np.sign(s)
    if mode == "tanh":
        return kd * np.tanh(s)
    if mode == "none":
        return np.zeros_like(np.asarray(s, dtype=float))
    raise ValueError(f"unknown compensator mode {mode!r}")


def control_force(u_c, u_d) -> np.ndarray:
    """u = u_c(x | Theta) + u_d(x) (eq. 11)."""
    return u_c + u_d


def adaptive_law(s, xi, gamma: float) -> np.ndarray:
    """Theta_dot = gamma e^T P bc xi(x) = gamma (e p12 + e_dot p22) xi(x) (eq. 23).

    ``s`` has shape (2,), ``xi`` (2, 36); returns (2, 36).
    """
    return (gamma * np.asarray(s))[:, None] * xi


_COMPENSATOR = {"fuzzy": "none", "fuzzy-sc": "sgn", "fuzzy-sc-tanh": "tanh", "open-loop": None}


class MemsAFC:
    """The controller with its state Theta, evaluated once per physics step.

    ``step(q, qd, qm, qmd, h)`` returns u (shape (2,)) from the current state
    and advances Theta by one forward-Euler step of length h. The last
    evaluation's signals are kept in ``last`` (e, ed, s, xi, u_c, u_d,
    theta_dot) for logging and for tests.
    """

    def __init__(self, variant: str = "fuzzy-sc-tanh", params: AFCParams | None = None):
        if variant not in VARIANTS:
            raise ValueError(f"unknown variant {variant!r}; allowed: {', '.join(VARIANTS)}")
        self.variant = variant
        self.params = params or AFCParams()
        if self.params.fuzzy_input not in FUZZY_INPUTS:
            raise ValueError(f"unknown fuzzy_input {self.params.fuzzy_input!r}")
        self.mode = _COMPENSATOR[variant]
        self.P = lyapunov_p(self.params.k1, self.params.k2, self.params.q_diag)
        self.reset()

    def reset(self) -> None:
        """Theta(0) = 0 (the paper's initial values)."""
        self.theta = np.zeros((2, N_RULES))
        self.last: dict = {}
        self._inputs = np.empty((2, 2))

    def step(self, q, qd, qm, qmd, h: float) -> np.ndarray:
        """Control force at the current instant; then Theta += h * Theta_dot.

        A huge gain (gamma or kd, which may be any finite value >= 0) overflows u or Theta to
        inf or NaN; NumPy warns of that unless the caller evaluates the step under
        ``np.errstate``, as :func:`comet_sim.sim.gyro.simulate` does (once around its loop, not
        here at every step), ending such a run as diverged.
        """
        p = self.params
        e, ed = tracking_error(q, qd, qm, qmd)
        s = sliding_variable(e, ed, self.P)
        if self.mode is None:  # open loop: u = 0, nothing adapts
            u = np.zeros(2)
            self.last = dict(e=e, ed=ed, s=s, u_c=u, u_d=u, xi=None, theta_dot=None)
            return u
        if p.fuzzy_input == "q_qdot":  # the default; filled in place (np.stack is slow)
            x_in = self._inputs
            x_in[:, 0] = q
            np.multiply(qd, 1.0 / p.qdot_scale, out=x_in[:, 1])
        elif p.fuzzy_input == "e_edot":
            x_in = self._inputs
            x_in[:, 0] = e
            x_in[:, 1] = ed
        else:
            x_in = fuzzy_inputs(p.fuzzy_input, q, qd, e, ed, p.qdot_scale)
        xi = fuzzy_basis(x_in)
        u_c = fuzzy_control(self.theta, xi)
        u_d = supervisory_compensator(s, p.kd, self.mode)
        u = control_force(u_c, u_d)
        theta_dot = adaptive_law(s, xi, p.gamma)
        self.theta += h * theta_dot      # forward Euler, in place
        self.last = dict(e=e, ed=ed, s=s, u_c=u_c, u_d=u_d, xi=xi, theta_dot=theta_dot)
        return u


def params_dict(p: AFCParams) -> dict:
    """AFCParams -> plain dict (for metrics)."""
    d = dataclasses.asdict(p)
    d["q_diag"] = list(d["q_diag"])
    return d

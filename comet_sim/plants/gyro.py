r"""The MEMS gyroscope plant: eq. 2 of Fei, Juan & Li (2011) as a MuJoCo model.

Equations, parameters and the readings chosen are in
``docs/papers.md#gyroscope-paper``; the model is ``models/mems_gyro/mems_gyro.xml``
(its README and comments derive the tendon coupling). In non-dimensional form

    q_dd + (D + 2 Omega) q_dot + Kb q = u + f(t),
    D = [[dxx, dxy], [dxy, dyy]],  Kb = [[wx^2, wxy], [wxy, wy^2]],
    Omega = [[0, -Omega_z], [Omega_z, 0]]

(:func:`eq2_rhs`), with u the control input and f(t) a disturbance.

Section 4 of the paper, the plant side of the scenario
------------------------------------------------------
* reference  x_m = sin(6.71 t),  y_m = 1.2 sin(5.11 t) (:func:`reference`);
* initial state [x, y, x_dot, y_dot] = [1, 0, 0, 0] (:data:`Q0`, :data:`QD0`);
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

The MuJoCo model carries the mass (the identity), the diagonal springs and
dampers on the joints and the coupling on two tendons (:func:`apply_params`);
the Coriolis term has no passive MuJoCo element and the loop
(:mod:`comet_sim.sim.gyro`) applies it as a generalised force.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from comet_sim import models
from comet_sim.base.config import ConfigError

if TYPE_CHECKING:       # MuJoCo is imported where a model is built: the CLI lists the disturbances without it
    import mujoco

__all__ = [
    "PlantParams", "DisturbanceSpec", "DISTURBANCES", "NOMINAL", "VARIED_FIELDS",
    "W1", "W2", "A1", "A2", "Q0", "QD0", "reference", "vary_params", "disturbance",
    "load_model", "apply_params", "model_omega_z", "eq2_rhs",
]

MODEL_FILE = "mems_gyro/mems_gyro.xml"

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
    """The plant ``models/mems_gyro/mems_gyro.xml``."""
    import mujoco
    return mujoco.MjModel.from_xml_path(str(models.path(MODEL_FILE)))


def apply_params(model: mujoco.MjModel, p: PlantParams, timestep: float | None = None) -> None:
    """Write eq.-2 constants into the model: joints carry the diagonal minus |coupling|,
    tendon ``couple_plus`` (x+y) a positive coupling, ``couple_minus`` (x-y) a negative one
    (derivation in the XML comments)."""
    import mujoco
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
    import mujoco
    i = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_NUMERIC, "Omega_z")
    return float(model.numeric_data[model.numeric_adr[i]])


def eq2_rhs(p: PlantParams, q, qd, u) -> np.ndarray:
    """q_dd of eq. 2: u - (D + 2 Omega) q_dot - Kb q, Omega = [[0, -Wz], [Wz, 0]]."""
    q = np.asarray(q, dtype=float)
    qd = np.asarray(qd, dtype=float)
    cor = 2.0 * p.omega_z * np.array([qd[1], -qd[0]])
    return np.asarray(u, dtype=float) + cor - p.D() @ qd - p.K() @ q

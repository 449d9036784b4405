r"""Hydraulic valve and actuator model of COMET-III's joints.

Each joint is driven through a proportional valve. The chain, in order, and
where each piece runs:

1. normalised valve command :math:`u \in [-1, 1]` (the controller's output);
2. **dead zone** of width :math:`d_z` (Python, once per control period,
   :func:`dead_zone`):  :math:`u_v = 0` for :math:`|u| \le d_z`, else
   :math:`u_v = \mathrm{sgn}(u)(|u| - d_z)/(1 - d_z)`;
3. **oil-flow transport delay** :math:`T_d` (MuJoCo actuator ``delay``);
4. **first-order flow lag** :math:`\tau \dot x_v = u_v(t - T_d) - x_v`
   (MuJoCo ``dyntype="filterexact"``, the actuator state ``act`` is the spool
   opening :math:`x_v`);
5. **linearised valve flow** :math:`Q = K_q x_v - K_c p_L` into a cylinder
   of area :math:`A` (or a motor of displacement :math:`D_m`), incompressible:
   :math:`A v = Q`. Solved for the load pressure, the actuator force is

   .. math:: F = A p_L = \frac{A K_q}{K_c} x_v - \frac{A^2}{K_c} v
             = \underbrace{\frac{A p_s}{x_{sat}}}_{\text{gain}} x_v
               - \underbrace{\frac{A p_s}{x_{sat} v_{max}}}_{\text{damping}} v

   with :math:`K_q = A v_{max}` (no-load speed :math:`v_{max}` at full
   opening) and :math:`K_c = K_q x_{sat}/p_s` (the blocked-port pressure
   reaches supply at opening :math:`x_{sat}`). MuJoCo's affine gain/bias:
   ``gainprm = gain``, ``biasprm = [0, 0, -damping]``; ``implicitfast``
   integrates the stiff damping implicitly.
6. **force cap** at supply pressure times the working area: extension
   :math:`p_s A_{cap}`, retraction :math:`p_s A_{rod}`, motor
   :math:`\pm p_s D_m` (MuJoCo asymmetric ``forcerange``).

The orifice flow gain scales with the square root of the pressure drop, so
:math:`v_{max}(p_s) = v_{max,0} \sqrt{p_s / p_{s,0}}`; ``x_sat`` is fixed.

Units: SI throughout (Pa, m, m^2, m^3/rad, s, N, N m). Pressures in
configuration are given in MPa (``*_mpa`` names).

**Calibration to the paper's eq. 17.** Under a proportional position loop
through the valve, :math:`u = K_p (r - y)` held for the control period
:math:`T_s = 0.06` s, with the dead zone pre-compensated, the joint is a
velocity source: :math:`y/r \approx K e^{-s T_d} \mathrm{ZOH}(s) /
(s(\tau s + 1) + \ldots)` with loop gain :math:`K = K_p v_{max}`. Matching
:math:`\omega_n^2/(s^2 + 2\zeta\omega_n s + \omega_n^2)` gives
:math:`\tau = 1/(2\zeta\omega_n)`; :math:`K` and :math:`T_d` are fitted by
:func:`calibrate` over 0.1-3 rad/s so that the loop, including the delay and
the zero-order hold, matches eq. 17 with its Pade delay :math:`T`. The fitted
values are the defaults below; ``tests/test_hydraulics.py`` re-runs the fit.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from comet_sim.base.config import ConfigError, check_range, field_range
from comet_sim.base.constants import CONTROL_PERIOD, JOINT_TYPES

DEFAULT_SUPPLY_PRESSURE_MPA = 14.0
DEFAULT_DEAD_ZONE = 0.10


@dataclass
class JointHydraulics:
    """Physical parameters of one joint type's valve and actuator.

    ``kind`` is "cylinder" (thigh, shank: ``bore_m``, ``rod_m``, speed in
    m/s) or "motor" (shoulder: ``displacement_m3_per_rad``, speed in rad/s).
    """
    kind: str = field(default="cylinder", metadata=field_range(choices=("cylinder", "motor")))
    bore_m: float = field(default=0.05, metadata=field_range(0.0, 0.5, lo_open=True))
    rod_m: float = field(default=0.028, metadata=field_range(0.0, 0.5, lo_open=True))
    displacement_m3_per_rad: float = field(default=1.5e-4, metadata=field_range(0.0, 1.0, lo_open=True))
    v_max: float = field(default=0.08, metadata=field_range(0.0, 100.0, lo_open=True))
    x_sat: float = field(default=0.05, metadata=field_range(0.0, 1.0, lo_open=True))
    delay_s: float = field(default=0.15, metadata=field_range(0.0, 5.0))
    lag_s: float = field(default=0.03, metadata=field_range(0.0, 5.0, lo_open=True))
    loop_gain: float = field(default=0.7, metadata=field_range(0.0, 100.0, lo_open=True))

    def validate(self):
        if self.kind == "cylinder" and not self.rod_m < self.bore_m:
            raise ConfigError("rod_m", f"rod diameter {self.rod_m} must be smaller than the bore {self.bore_m}")

    @property
    def cap_area(self) -> float:
        """Working area when extending [m^2] (or displacement [m^3/rad] of a motor)."""
        if self.kind == "motor":
            return self.displacement_m3_per_rad
        return math.pi * self.bore_m ** 2 / 4

    @property
    def rod_area(self) -> float:
        """Working area when retracting [m^2] (annulus), or the motor displacement."""
        if self.kind == "motor":
            return self.displacement_m3_per_rad
        return math.pi * (self.bore_m ** 2 - self.rod_m ** 2) / 4

    @property
    def kp(self) -> float:
        """Proportional gain of the identification loop, u per sensor unit (1/m or 1/rad)."""
        return self.loop_gain / self.v_max


# Defaults: tau = 1/(2 zeta wn); loop_gain and delay fitted by calibrate() (see module doc).
_DEFAULTS = {
    "shoulder": JointHydraulics(kind="motor", displacement_m3_per_rad=1.5e-4, v_max=1.0, x_sat=0.05,
                                lag_s=1 / (2 * 1.5 * 2.0), delay_s=0.21545, loop_gain=0.57102),
    "thigh": JointHydraulics(kind="cylinder", bore_m=0.05, rod_m=0.028, v_max=0.08, x_sat=0.05,
                             lag_s=1 / (2 * 2.928 * 4.477), delay_s=0.14922, loop_gain=0.66700),
    "shank": JointHydraulics(kind="cylinder", bore_m=0.05, rod_m=0.028, v_max=0.08, x_sat=0.05,
                             lag_s=1 / (2 * 3.028 * 5.507), delay_s=0.14753, loop_gain=0.77440),
}


def default_joint_params(joint_type: str) -> JointHydraulics:
    """A fresh copy of the calibrated default parameters of a joint type."""
    if joint_type not in _DEFAULTS:
        raise ConfigError("joint", f"unknown joint type {joint_type!r}; allowed: {', '.join(JOINT_TYPES)}")
    return dataclasses.replace(_DEFAULTS[joint_type])


@dataclass
class HydraulicsConfig:
    """Supply pressure, valve dead zone and the per-joint-type parameters."""
    supply_pressure_mpa: float = field(default=DEFAULT_SUPPLY_PRESSURE_MPA,
                                       metadata=field_range(0.0, 35.0, lo_open=True))
    dead_zone: float = field(default=DEFAULT_DEAD_ZONE, metadata=field_range(0.0, 1.0, hi_open=True))
    shoulder: JointHydraulics = field(default_factory=lambda: default_joint_params("shoulder"))
    thigh: JointHydraulics = field(default_factory=lambda: default_joint_params("thigh"))
    shank: JointHydraulics = field(default_factory=lambda: default_joint_params("shank"))

    def joint(self, joint_type: str) -> JointHydraulics:
        if joint_type not in JOINT_TYPES:
            raise ConfigError("joint", f"unknown joint type {joint_type!r}; allowed: {', '.join(JOINT_TYPES)}")
        return getattr(self, joint_type)


def actuator_parameters(p: JointHydraulics, supply_pressure_pa: float, timestep: float) -> dict:
    """MuJoCo actuator parameters of one joint at a supply pressure.

    Returns ``gain`` (N or N m per unit opening), ``damping`` (N s/m or
    N m s/rad), ``forcerange`` (lo, hi), ``tau`` (s), ``delay`` (s) and
    ``nsample`` (history length for the delay buffer at ``timestep``).
    """
    check_range("supply_pressure", supply_pressure_pa, 0.0, lo_open=True)
    ps0 = DEFAULT_SUPPLY_PRESSURE_MPA * 1e6
    v_max = p.v_max * math.sqrt(supply_pressure_pa / ps0)
    gain = p.cap_area * supply_pressure_pa / p.x_sat
    return {
        "gain": gain,
        "damping": gain / v_max,
        "forcerange": (-supply_pressure_pa * p.rod_area, supply_pressure_pa * p.cap_area),
        "tau": p.lag_s,
        "delay": p.delay_s,
        "nsample": int(math.ceil(p.delay_s / timestep)) + 2,
        "v_max": v_max,
    }


def dead_zone(u: np.ndarray, width: float) -> np.ndarray:
    r"""Valve dead zone (step 2): zero inside :math:`|u| \le d_z`, rescaled outside.

    :math:`u_v = \mathrm{sgn}(u)\,\max(|u| - d_z, 0)/(1 - d_z)`, so the full
    command still opens the valve fully. ``u`` is clipped to [-1, 1] first.
    """
    u = np.clip(np.asarray(u, dtype=float), -1.0, 1.0)
    return np.sign(u) * np.maximum(np.abs(u) - width, 0.0) / (1.0 - width)


def dead_zone_inverse(u: np.ndarray, width: float, eps: float = 1e-6) -> np.ndarray:
    r"""Pre-compensation of the dead zone: :math:`dz(dz^{-1}(u)) = u` for :math:`|u| > \epsilon`.

    :math:`u_c = \mathrm{sgn}(u)(d_z + (1 - d_z)|u|)` for :math:`|u| > \epsilon`,
    0 otherwise. Used by the identification and standing loops only; the
    controllers under comparison see the raw dead zone.
    """
    u = np.clip(np.asarray(u, dtype=float), -1.0, 1.0)
    return np.where(np.abs(u) > eps, np.sign(u) * (width + (1.0 - width) * np.abs(u)), 0.0)


def eq17_response(omega, zeta: float, wn: float, T: float) -> np.ndarray:
    r"""Frequency response of eq. 17: :math:`\frac{\omega_n^2}{s^2 + 2\zeta\omega_n s + \omega_n^2}
    \frac{1 - sT/2}{1 + sT/2}` at :math:`s = j\omega`."""
    s = 1j * np.asarray(omega, dtype=float)
    return wn ** 2 / (s ** 2 + 2 * zeta * wn * s + wn ** 2) * (1 - s * T / 2) / (1 + s * T / 2)


def p_loop_response(omega, loop_gain: float, tau: float, delay: float, ts: float = CONTROL_PERIOD):
    """Closed-loop response of the velocity-source joint under a sampled P loop.

    Loop :math:`L(s) = K\\,\\mathrm{ZOH}(s)\\,e^{-sT_d}/(s(\\tau s + 1))`,
    :math:`\\mathrm{ZOH}(s) = (1 - e^{-sT_s})/(sT_s)`, response :math:`L/(1+L)`.
    """
    s = 1j * np.asarray(omega, dtype=float)
    zoh = (1 - np.exp(-s * ts)) / (s * ts)
    L = loop_gain * zoh * np.exp(-s * delay) / (s * (tau * s + 1))
    return L / (1 + L)


def calibrate(zeta: float, wn: float, T: float, ts: float = CONTROL_PERIOD,
              omega=np.logspace(-1, np.log10(3.0), 40)) -> dict:
    """Fit loop gain K and delay T_d (with tau = 1/(2 zeta wn)) to eq. 17 over ``omega``.

    Least squares on magnitude [dB] and phase [deg / 7.5]. Returns
    ``{"lag_s", "loop_gain", "delay_s", "max_db", "max_deg"}``.
    """
    from scipy.optimize import least_squares
    tau = 1.0 / (2 * zeta * wn)
    g = eq17_response(omega, zeta, wn, T)

    def res(p):
        c = p_loop_response(omega, p[0], tau, p[1], ts) / g
        return np.r_[20 * np.log10(np.abs(c)), np.angle(c, deg=True) / 7.5]

    r = least_squares(res, [wn / (2 * zeta), max(T - ts / 2, 0.0)], bounds=([1e-3, 0.0], [10.0, 2.0]))
    c = p_loop_response(omega, r.x[0], tau, r.x[1], ts) / g
    return {"lag_s": tau, "loop_gain": float(r.x[0]), "delay_s": float(r.x[1]),
            "max_db": float(np.max(np.abs(20 * np.log10(np.abs(c))))),
            "max_deg": float(np.max(np.abs(np.angle(c, deg=True))))}

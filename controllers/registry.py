"""Common controller interface, parameter dataclasses and :func:`make_controller`.

The closed loop calls exactly :class:`Controller`. Parameters are plain
dataclasses, one value per joint type (shoulder, thigh, shank) or a scalar for
all three, loadable from a TOML table with :func:`params_from_table`
(``comet_sim.config.from_dict``: unknown keys, types and ranges checked; errors
are :class:`~comet_sim.config.ConfigError` naming the field and its range).

Variants (``make_controller(name)``):

* ``rafc``         the paper: compensation on, adaptation on, preview d = 1;
* ``rafc-preview`` as ``rafc`` with the tuned preview ``RAFCParams.tuned_preview``;
* ``rafc-nocomp``  eq. 15 off (adaptive fuzzy feedback only);
* ``fuzzy-fixed``  adaptation off (theta stays the FAM table), compensation on, d = 1;
* ``pid``          the tuned PID baseline.

The variant name sets the switches (``compensation``, ``adaptation``,
``preview``), whatever the params say.

DEFAULT VALUES: the tuned values in :data:`DEFAULT_PARAMS` are marked
``# DEFAULT (MuJoCo plant)``: ``scripts/tune.py --plant mujoco`` found them on
the real MuJoCo plant (default 30 s walk, the report's ``tracking_rms_deg``
metric; ``python scripts/tune.py --plant mujoco --rounds 5 --duration 30``
reproduces them). The dataclass field defaults are the *starting point* of the
tuning: the scale factors derived for this plant's valve speeds (see
``RAFCParams``) and hand-set adaptation constants / conservative PID gains
(some still marked ``DEFAULT (synthetic plant)``: they are only the start).
The synthetic-plant tests pass their own explicit parameters where they need
them (``python scripts/tune.py --plant synthetic`` tunes on that plant).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Mapping, Protocol, runtime_checkable

import numpy as np

from comet_sim.config import ConfigError, field_range, from_dict, to_dict, validate_fields

from .pid import PID
from .rafc import RAFC, check_hurwitz, fam_table_pi

__all__ = ["Controller", "RAFCParams", "PIDParams", "CONTROLLER_NAMES", "DEFAULT_PARAMS",
           "default_params", "make_controller", "params_from_table"]

Triple = tuple[float, float, float]
ITriple = tuple[int, int, int]


@runtime_checkable
class Controller(Protocol):
    """What the closed loop calls. ``r`` has ``horizon + 1`` rows: r(k..k+D).

    After :meth:`step`: ``u_fb`` (18,) feedback part, ``u_hyd`` (18,) delay
    compensation part (zeros for PID), ``e`` (18,) = r(k) - y(k), ``edot`` (18,).
    """
    name: str
    horizon: int

    def reset(self, y0: np.ndarray) -> None: ...

    def step(self, y: np.ndarray, r: np.ndarray) -> np.ndarray: ...


def _triple(v, typ=float):
    if isinstance(v, (list, tuple, np.ndarray)):
        return tuple(typ(x) for x in v)
    return (typ(v),) * 3


_POS = field_range(0.0, None, lo_open=True)
_NONNEG = field_range(0.0, None)


@dataclass
class RAFCParams:
    """RAFC parameters per joint type (shoulder, thigh, shank); scalars broadcast.

    Units: shoulder sensor rad, thigh/shank sensor cylinder metres; u is the
    valve command in [-1, 1].
    """
    # input / output scale factors: the derivation of controllers/rafc.py's docstring
    # (Sd = 1/v_max, Se = (wc/4) Sd, os = 0.5 wc (1 - dz) Ts / 3) re-done with this
    # plant's valve speeds, v_max = 1.0 rad/s (shoulder motor) and 0.08 m/s
    # (cylinders), comet_sim/hydraulics.py (the docstring's 0.3 rad/s and 0.1 m/s
    # are the synthetic plant's): Sd = 1.0 s/rad, 12.5 s/m; Se = 1.45/4 * 1.0,
    # 2.6/4 * 12.5, 2.7/4 * 12.5; os does not depend on v_max and is unchanged.
    e_scale: Triple | float = dataclasses.field(default=(0.3625, 8.125, 8.4375), metadata=_POS)   # DEFAULT (derived) [1/sensor unit]
    edot_scale: Triple | float = dataclasses.field(default=(1.0, 12.5, 12.5), metadata=_POS)      # DEFAULT (derived) [s/sensor unit]
    out_scale: Triple | float = dataclasses.field(default=(0.013, 0.0234, 0.0243), metadata=_POS)  # DEFAULT (derived) [u per singleton unit]
    # adaptation, eqs. 13-14
    gamma: Triple | float = dataclasses.field(default=(50.0, 400.0, 400.0), metadata=_POS)       # DEFAULT (synthetic plant)
    M0: Triple | float = dataclasses.field(default=(20.0, 20.0, 20.0), metadata=_POS)             # DEFAULT (synthetic plant)
    sigma0: Triple | float = dataclasses.field(default=(0.01, 0.01, 0.01), metadata=_POS)        # DEFAULT (synthetic plant)
    # eq. 11: desired error dynamics k = (k1, k2) from eq. 17 (2 zeta wn, wn^2), r, rho
    k1: Triple | float = (6.0, 26.217, 33.350)
    k2: Triple | float = (4.0, 20.044, 30.327)
    r_weight: Triple | float = dataclasses.field(default=1.0, metadata=_POS)
    rho: Triple | float = dataclasses.field(default=1.0, metadata=_POS)
    # delay compensation, eq. 15
    eta: Triple | float = dataclasses.field(default=(2.2, 11.7, 12.2), metadata=_NONNEG)         # DEFAULT (synthetic plant)
    preview: ITriple | int = (1, 1, 1)
    tuned_preview: ITriple | int = (5, 4, 4)                                                       # DEFAULT (synthetic plant)
    compensation: bool = True
    adaptation: bool = True

    def __post_init__(self):
        for f in ("e_scale", "edot_scale", "out_scale", "gamma", "M0", "sigma0", "k1", "k2",
                  "r_weight", "rho", "eta"):
            try:
                setattr(self, f, _triple(getattr(self, f)))
            except (TypeError, ValueError):
                raise ConfigError(f, f"expected a number or 3 numbers, got {getattr(self, f)!r}") from None
        for f in ("preview", "tuned_preview"):
            v = getattr(self, f)
            vals = v if isinstance(v, (list, tuple, np.ndarray)) else (v,)
            if any(isinstance(x, bool) or not float(x).is_integer() for x in vals):
                raise ConfigError(f, f"{v!r}: allowed integers >= 0")
            setattr(self, f, _triple(v, int))
        for f in ("e_scale", "edot_scale", "out_scale", "gamma", "M0", "sigma0", "k1", "k2",
                  "r_weight", "rho", "eta", "preview", "tuned_preview"):
            if len(getattr(self, f)) != 3:
                raise ConfigError(f, f"expected a scalar or 3 values (shoulder, thigh, shank), "
                                     f"got {getattr(self, f)!r}")
        validate_fields(self)
        self.validate()

    def validate(self) -> None:
        """Cross-field checks: 2 rho^2 > r, k Hurwitz, M0 >= |theta(0)|, d >= 0."""
        for t in range(3):
            r, rho = self.r_weight[t], self.rho[t]
            if not 2.0 * rho * rho > r:
                raise ConfigError(f"rho[{t}]", f"2 rho^2 = {2 * rho * rho:g} must exceed r_weight = {r:g}; "
                                               f"allowed: rho > sqrt(r_weight/2) = {np.sqrt(r / 2):g}")
            check_hurwitz([self.k1[t], self.k2[t]], f"k1, k2 [{t}]")
        n0 = float(np.linalg.norm(fam_table_pi()))
        for t, m in enumerate(self.M0):
            if m < n0:
                raise ConfigError(f"M0[{t}]", f"{m:g} is below |theta(0)| = {n0:.4g}; allowed: "
                                              f">= {n0:.4g} (eq. 14: |theta(0)| <= M0)")
        for f in ("preview", "tuned_preview"):
            if any(d < 0 for d in getattr(self, f)):
                raise ConfigError(f, f"{getattr(self, f)!r}: allowed integers >= 0")


@dataclass
class PIDParams:
    """PID gains per joint type (shoulder, thigh, shank); u per sensor unit."""
    kp: Triple | float = dataclasses.field(default=(4.0, 20.0, 20.0), metadata=_NONNEG)   # DEFAULT (synthetic plant)
    ki: Triple | float = dataclasses.field(default=(1.0, 5.0, 5.0), metadata=_NONNEG)     # DEFAULT (synthetic plant)
    kd: Triple | float = dataclasses.field(default=(0.0, 0.0, 0.0), metadata=_NONNEG)     # DEFAULT (synthetic plant)
    tf: Triple | float = dataclasses.field(default=(0.12, 0.12, 0.12), metadata=_POS)     # derivative filter [s]
    tt: Triple | float = dataclasses.field(default=(0.5, 0.5, 0.5), metadata=_POS)        # back-calculation time [s]
    antiwindup: str = dataclasses.field(default="backcalc",
                                        metadata=field_range(choices=("backcalc", "conditional")))

    def __post_init__(self):
        for f in ("kp", "ki", "kd", "tf", "tt"):
            try:
                setattr(self, f, _triple(getattr(self, f)))
            except (TypeError, ValueError):
                raise ConfigError(f, f"expected a number or 3 numbers, got {getattr(self, f)!r}") from None
            if len(getattr(self, f)) != 3:
                raise ConfigError(f, f"expected a scalar or 3 values, got {getattr(self, f)!r}")
        validate_fields(self)


CONTROLLER_NAMES = ("rafc", "rafc-preview", "rafc-nocomp", "fuzzy-fixed", "pid")

#: Default parameters per variant (each variant tuned on its own by scripts/tune.py).
#: DEFAULT (MuJoCo plant): found by ``python scripts/tune.py --plant mujoco --rounds 5
#: --duration 30`` (re-running it reproduces them): deterministic pattern search, 3^4
#: stencil per round, step x4, x4, x2, x2, x1.41, objective = ``tracking_rms_deg`` per
#: joint type of a 30 s default walk (``comet_sim.walk``; fall = 1000 deg), 2 worker
#: processes, 743 s wall in all. PID and RAFC had the identical budget of 406 runs
#: each (4 parameters, 80 stencil points + 1 joint re-score per round). Scores of one
#: joint run of each final set (30 s, deg shoulder/thigh/shank): pid 8.43/1.90/1.87,
#: rafc 7.62/1.61/2.06, rafc-preview 2.69/0.80/0.47, rafc-nocomp 8.16/4.17/3.77,
#: fuzzy-fixed 6.90/1.64/2.04.
_RAFC_TUNED = dict(  # DEFAULT (MuJoCo plant): scripts/tune.py --plant mujoco, 406 evaluations
    eta=(2.2, 66.1852, 48.8), gamma=(282.843, 4.41942, 4.41942),
    M0=(15.2468, 15.2468, 15.2468), sigma0=(0.053033, 0.01, 0.0141421))

DEFAULT_PARAMS: dict = {
    "rafc": RAFCParams(**_RAFC_TUNED),
    # DEFAULT (MuJoCo plant): eta and the preview d re-tuned around "rafc" (45 evaluations)
    "rafc-preview": RAFCParams(**dict(_RAFC_TUNED, eta=(2.2, 46.8, 34.5068)), tuned_preview=(11, 5, 7)),
    # DEFAULT (MuJoCo plant): gamma, M0, sigma0 re-tuned with eq. 15 off (136 evaluations)
    "rafc-nocomp": RAFCParams(**dict(_RAFC_TUNED, gamma=(25600.0, 0.390625, 100.0),
                                     M0=(243.949, 15.2468, 15.2468),
                                     sigma0=(0.000585937, 0.0141421, 0.00249999))),
    # DEFAULT (MuJoCo plant): eta re-tuned with adaptation off (16 evaluations)
    "fuzzy-fixed": RAFCParams(**dict(_RAFC_TUNED, eta=(4.4, 66.1852, 48.8))),
    # DEFAULT (MuJoCo plant): scripts/tune.py --plant mujoco, 406 evaluations
    "pid": PIDParams(kp=(4.0, 80.0, 80.0), ki=(0.5, 1.76777, 0.441942),
                     kd=(0.00905097, 0.0002, 0.000141421), tf=(0.0424264, 0.48, 0.0212132)),
}


def default_params(name: str) -> RAFCParams | PIDParams:
    """A copy of the default (tuned) parameters of variant ``name``."""
    if name not in CONTROLLER_NAMES:
        raise ConfigError("controller", f"unknown value {name!r}; allowed: {', '.join(CONTROLLER_NAMES)}")
    return dataclasses.replace(DEFAULT_PARAMS[name])


def params_from_table(name: str, table: Mapping | None) -> RAFCParams | PIDParams:
    """Parameters for controller ``name`` from a TOML table over its defaults (None: the defaults)."""
    base = default_params(name)
    if table is None:
        return base
    merged = dict(to_dict(base))
    merged.update(table)
    return from_dict(type(base), merged, prefix=name)


def make_controller(name: str, ts: float = 0.06, params=None):
    """Build controller ``name`` (one of :data:`CONTROLLER_NAMES`) for period ``ts``.

    ``params``: None (defaults), a :class:`RAFCParams`/:class:`PIDParams`, or a
    mapping (TOML table). Unknown names raise ConfigError.
    """
    if name not in CONTROLLER_NAMES:
        raise ConfigError("controller", f"unknown value {name!r}; allowed: {', '.join(CONTROLLER_NAMES)}")
    if params is None or isinstance(params, Mapping):
        params = params_from_table(name, params)
    if name == "pid":
        if not isinstance(params, PIDParams):
            raise ConfigError("pid", f"expected PIDParams, got {type(params).__name__}")
        return PID(params, ts, name)
    if not isinstance(params, RAFCParams):
        raise ConfigError(name, f"expected RAFCParams, got {type(params).__name__}")
    switches = {
        "rafc": dict(compensation=True, adaptation=True, preview=(1, 1, 1)),
        "rafc-preview": dict(compensation=True, adaptation=True, preview=params.tuned_preview),
        "rafc-nocomp": dict(compensation=False, adaptation=True, preview=(1, 1, 1)),
        "fuzzy-fixed": dict(compensation=True, adaptation=False, preview=(1, 1, 1)),
    }[name]
    return RAFC(dataclasses.replace(params, **switches), ts, name)

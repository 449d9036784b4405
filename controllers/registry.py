"""Common controller interface, parameter dataclasses, the variant registry and :func:`make_controller`.

The closed loop calls exactly :class:`Controller`. Parameters are plain
dataclasses, one value per joint type (shoulder, thigh, shank) or a scalar for
all three, loadable from a TOML table with :func:`params_from_table`
(``comet_sim.base.config.from_dict``: unknown keys, types and ranges checked; errors
are :class:`~comet_sim.base.config.ConfigError` naming the field and its range).

Controller names: family and look-ahead
---------------------------------------
A controller is a **family** at a **look-ahead** p, written ``family@p``:

* families (:data:`FAMILIES`): ``pid`` (discrete PID), ``fuzzy-fixed`` (the
  RAFC structure with adaptation off: theta stays the Fig. 8 table), ``rafc``
  (the paper's robust adaptive fuzzy controller), ``mbc`` (the model-based
  reference controller of :mod:`comet_sim.controllers.mbc`, the "floor");
* look-ahead p: how many samples of the reference ahead the controller is
  given, r(k) .. r(k+p). ``0`` (r(k) only), ``1`` (the paper's one step
  ahead), ``d`` (preview, d tuned per joint type), or any integer up to
  :data:`MAX_LOOKAHEAD` (the reference window the closed loop provides).

How each family uses the look-ahead: ``pid``, ``fuzzy-fixed`` and ``rafc``
get exactly the same term, the paper's eq. 15 delay compensation
``u_hyd = eta [r(k+p) - y(k)]`` added to the feedback (at p = 0 it is a
proportional term on r(k)); ``mbc`` uses the samples in its feed-forward and
Smith predictor and extrapolates the reference beyond r(k+p).

Names kept as aliases (:data:`ALIASES`): ``pid`` = ``pid@0`` (the classic),
``rafc`` = ``rafc@1`` (the paper), ``fuzzy-fixed`` = ``fuzzy-fixed@1``,
``rafc-preview`` = ``rafc@d``, ``mbc`` = ``mbc@d``, and ``rafc-nocomp``
(RAFC with eq. 15 off; it uses r(k) only, so its look-ahead is 0).

Parameters are stored per family and level (:data:`DEFAULT_PARAMS`, keys
``family@0``, ``family@1``, ``family@d``); an integer look-ahead other than
0 and 1 uses the ``@d`` set with its preview replaced by p.

DEFAULT VALUES: the tuned values in :data:`DEFAULT_PARAMS` come from the
tuning protocol of ``scripts/tune.py`` (see there and ``docs/benchmark.md``):
the same budget for every family and look-ahead, 240 s runs scored on their
second half, on a training set of scenarios disjoint from the held-out set.
The dataclass field defaults are the *starting point* of the tuning.
"""
from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass
from typing import Mapping, Protocol, runtime_checkable

import numpy as np

from comet_sim.base.config import ConfigError, field_range, from_dict, to_dict, validate_fields

from .base import StepResult
from .mbc import MBC
from .pid import PID
from .rafc import RAFC, check_hurwitz, fam_table_pi
from comet_sim.base.constants import CONTROL_PERIOD, JOINT_TYPE_INDEX

__all__ = ["Controller", "StepResult", "RAFCParams", "PIDParams", "MBCParams", "FAMILIES", "LOOKAHEAD_LEVELS",
           "MAX_LOOKAHEAD", "ALIASES", "CONTROLLER_NAMES", "ControllerSpec", "resolve_controller",
           "DEFAULT_PARAMS", "default_params", "make_controller", "params_from_table", "check_controller",
           "family_switches"]

Triple = tuple[float, float, float]
ITriple = tuple[int, int, int]


@runtime_checkable
class Controller(Protocol):
    """What the closed loop calls. ``r`` has ``horizon + 1`` rows: r(k..k+D).

    :meth:`step` returns a :class:`~comet_sim.controllers.base.StepResult`
    ``(u, u_fb, u_hyd)``: the valve command (18,) in [-1, 1], its feedback
    part and its delay-compensation part (zeros where a controller has none).
    After :meth:`step` the controller also keeps ``e`` (18,) = r(k) - y(k)
    and ``edot`` (18,).
    """
    name: str
    horizon: int

    def reset(self, y0: np.ndarray) -> None: ...

    def step(self, y: np.ndarray, r: np.ndarray) -> StepResult: ...


def check_controller(ctrl) -> None:
    """ConfigError (field ``controller``) unless ``ctrl`` has what the closed loop calls
    (:class:`Controller`): a text ``name``, an integer ``horizon`` in 0..MAX_LOOKAHEAD (its
    look-ahead: it is given r(k..k+horizon)), and callable ``reset`` and ``step``."""
    what = type(ctrl).__name__
    if isinstance(ctrl, str):
        raise ConfigError("controller", f"{ctrl!r} is a name: pass a controller object "
                                        f"(make_controller({ctrl!r})) or set the scenario's controller")
    missing = [a for a in ("reset", "step") if not callable(getattr(ctrl, a, None))]
    if missing:
        raise ConfigError("controller", f"a {what} has no {' or '.join(missing)} method; a controller has "
                                        "name, horizon, reset(y0) and step(y, r)")
    name = getattr(ctrl, "name", None)
    if not isinstance(name, str) or not name:
        raise ConfigError("controller", f"a {what}'s name must be non-empty text, got {name!r}")
    h = getattr(ctrl, "horizon", None)
    if isinstance(h, bool) or not isinstance(h, (int, np.integer)) or not 0 <= h <= MAX_LOOKAHEAD:
        raise ConfigError("controller", f"{name}: horizon {h!r}: allowed integers 0..{MAX_LOOKAHEAD} "
                                        "(the look-ahead of the reference it is given)")


def _triple(v, typ=float):
    if isinstance(v, (list, tuple, np.ndarray)):
        return tuple(typ(x) for x in v)
    return (typ(v),) * 3


def _triples(obj, names) -> None:
    """Each field of ``names`` as a 3-tuple of floats (a scalar broadcasts); ConfigError otherwise."""
    for f in names:
        try:
            setattr(obj, f, _triple(getattr(obj, f)))
        except (TypeError, ValueError):
            raise ConfigError(f, f"expected a number or 3 numbers, got {getattr(obj, f)!r}") from None
        if len(getattr(obj, f)) != 3:
            raise ConfigError(f, f"expected a scalar or 3 values, got {getattr(obj, f)!r}")


def _int_triple(obj, name: str, hi: int | None = None) -> None:
    """Field ``name`` as a 3-tuple of integers in [0, hi] (a scalar broadcasts); ConfigError otherwise."""
    v = getattr(obj, name)
    vals = v if isinstance(v, (list, tuple, np.ndarray)) else (v,)
    if any(isinstance(x, bool) or not float(x).is_integer() or x < 0 or (hi is not None and x > hi) for x in vals):
        raise ConfigError(name, f"{v!r}: allowed integers >= 0" if hi is None else
                                f"{v!r}: allowed integers 0..{hi} (the closed loop's reference window)")
    setattr(obj, name, _triple(v, int))
    if len(getattr(obj, name)) != 3:
        raise ConfigError(name, f"expected a scalar or 3 values, got {v!r}")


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
    adaptation_form: str = dataclasses.field(default="incremental",
                                             metadata=field_range(choices=("incremental", "positional")))
    # projection of the adapted part: |theta - theta(0)| <= adaptation_bound (None: eq. 14 alone)
    adaptation_bound: Triple | float | None = dataclasses.field(default=None,
                                                                metadata=field_range(0.0, 1e3, lo_open=True))

    def __post_init__(self):
        for f in ("e_scale", "edot_scale", "out_scale", "gamma", "M0", "sigma0", "k1", "k2",
                  "r_weight", "rho", "eta"):
            try:
                setattr(self, f, _triple(getattr(self, f)))
            except (TypeError, ValueError):
                raise ConfigError(f, f"expected a number or 3 numbers, got {getattr(self, f)!r}") from None
        if self.adaptation_bound is not None:
            try:
                self.adaptation_bound = _triple(self.adaptation_bound)
            except (TypeError, ValueError):
                raise ConfigError("adaptation_bound", f"expected a number or 3 numbers, got "
                                                      f"{self.adaptation_bound!r}") from None
            if len(self.adaptation_bound) != 3:
                raise ConfigError("adaptation_bound", f"expected a scalar or 3 values, got {self.adaptation_bound!r}")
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
            if any(d < 0 or d > MAX_LOOKAHEAD for d in getattr(self, f)):
                raise ConfigError(f, f"{getattr(self, f)!r}: allowed integers 0..{MAX_LOOKAHEAD} "
                                     "(the closed loop's reference window)")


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
    # the look-ahead term, the same as RAFC's eq. 15: u_hyd = eta [r(k+p) - y(k)]
    eta: Triple | float = dataclasses.field(default=(0.0, 0.0, 0.0), metadata=_NONNEG)    # [u per sensor unit]
    tuned_preview: ITriple | int = (5, 4, 4)                                                # d of the @d level

    def __post_init__(self):
        _int_triple(self, "tuned_preview", MAX_LOOKAHEAD)
        _triples(self, ("kp", "ki", "kd", "tf", "tt", "eta"))
        validate_fields(self)



def _nominal(attr: str) -> Triple:
    from comet_sim.hydraulics import default_joint_params
    return tuple(float(getattr(default_joint_params(t), attr)) for t in ("shoulder", "thigh", "shank"))


@dataclass
class MBCParams:
    """Model-based controller (:mod:`comet_sim.controllers.mbc`): gains and the *nominal* plant.

    The nominal valve chain defaults to the calibrated values of
    :mod:`comet_sim.hydraulics` at 14 MPa (what a designer knows from the data
    sheet and the identification); the simulated plant of a scenario may
    differ from it (pressure, load, dead zone, delay, lag).
    """
    kp: Triple | float = dataclasses.field(default=(3.0, 3.0, 3.0), metadata=_NONNEG)      # loop bandwidth [1/s]
    ki: Triple | float = dataclasses.field(default=(1.0, 1.0, 1.0), metadata=_NONNEG)      # integral rate [1/s^2]
    extrapolation: int = dataclasses.field(default=3, metadata=field_range(0, 3))         # order beyond r(k+p)
    v_max: Triple | float = dataclasses.field(default_factory=lambda: _nominal("v_max"), metadata=_POS)
    delay_s: Triple | float = dataclasses.field(default_factory=lambda: _nominal("delay_s"), metadata=_NONNEG)
    lag_s: Triple | float = dataclasses.field(default_factory=lambda: _nominal("lag_s"), metadata=_POS)
    dead_zone: float = dataclasses.field(default=0.10, metadata=field_range(0.0, 1.0, hi_open=True))
    dz_blend: float = dataclasses.field(default=0.02, metadata=field_range(0.0, 0.5))
    tuned_preview: ITriple | int = (6, 5, 5)                                               # d of the @d level

    def __post_init__(self):
        _triples(self, ("kp", "ki", "v_max", "delay_s", "lag_s"))
        _int_triple(self, "tuned_preview", MAX_LOOKAHEAD)
        validate_fields(self)


#: Controller families, the look-ahead levels, and the longest look-ahead the
#: closed loop's reference window provides (steps of the control period).
FAMILIES = ("pid", "fuzzy-fixed", "rafc", "mbc")
LOOKAHEAD_LEVELS = ("0", "1", "d")
MAX_LOOKAHEAD = 20

#: Legacy and short names -> (family, look-ahead level).
ALIASES = {
    "pid": ("pid", "0"),
    "rafc": ("rafc", "1"),
    "fuzzy-fixed": ("fuzzy-fixed", "1"),
    "rafc-preview": ("rafc", "d"),
    "mbc": ("mbc", "d"),
    "rafc-nocomp": ("rafc-nocomp", "0"),
}

#: Every accepted controller name: the aliases and every ``family@level``.
CONTROLLER_NAMES = tuple(ALIASES) + tuple(f"{f}@{p}" for f in FAMILIES for p in LOOKAHEAD_LEVELS)

_PARAM_TYPE = {"pid": PIDParams, "fuzzy-fixed": RAFCParams, "rafc": RAFCParams, "mbc": MBCParams,
               "rafc-nocomp": RAFCParams}


@dataclass(frozen=True)
class ControllerSpec:
    """A resolved controller: ``family``, ``level`` ("0", "1", "d" or an integer as text),
    ``key`` (its entry in :data:`DEFAULT_PARAMS`) and ``name`` (canonical ``family@level``)."""
    family: str
    level: str
    key: str

    @property
    def name(self) -> str:
        return self.family if self.family == "rafc-nocomp" else f"{self.family}@{self.level}"


def _allowed_text() -> str:
    return (f"allowed controllers: {', '.join(FAMILIES)} as family@p with p in 0, 1, d or an "
            f"integer 0..{MAX_LOOKAHEAD} (e.g. rafc@1, mbc@d), or the aliases {', '.join(ALIASES)}")


def resolve_controller(name: str, lookahead=None) -> ControllerSpec:
    """Resolve a controller name and an optional look-ahead into a :class:`ControllerSpec`.

    ``name`` is an alias (``rafc``) or ``family@p``; ``lookahead`` (None, an
    integer 0..MAX_LOOKAHEAD, or "d") overrides an alias's default level and
    must agree with an explicit ``@p``. Unknown names or look-aheads raise
    ConfigError listing the allowed ones.
    """
    if not isinstance(name, str):
        raise ConfigError("controller", f"{name!r} is not a name; {_allowed_text()}")
    if "@" in name:
        fam, lvl = name.split("@", 1)
        if fam not in FAMILIES:
            raise ConfigError("controller", f"unknown family {fam!r} in {name!r}; {_allowed_text()}")
    elif name in ALIASES:
        fam, lvl = ALIASES[name]
        if lookahead is not None:
            lvl = None
    else:
        raise ConfigError("controller", f"unknown value {name!r}; {_allowed_text()}")
    la = None if lookahead is None else _level(lookahead, "lookahead")
    if lvl is None:
        lvl = la
    else:
        lvl = _level(lvl, "controller")
        if la is not None and la != lvl:
            raise ConfigError("lookahead", f"{lookahead!r} contradicts the look-ahead of {name!r}; allowed: "
                                           f"no lookahead, or {lvl!r}, or an alias such as {fam!r} instead")
    if fam == "rafc-nocomp" and lvl != "0":
        raise ConfigError("lookahead", "rafc-nocomp uses r(k) only; allowed look-ahead: 0")
    key = f"{fam}@{lvl if lvl in LOOKAHEAD_LEVELS else 'd'}"
    return ControllerSpec(fam, lvl, key)


def _level(v, field_name: str) -> str:
    if isinstance(v, bool):
        raise ConfigError(field_name, f"{v!r}: allowed look-ahead 0, 1, d or an integer 0..{MAX_LOOKAHEAD}")
    if isinstance(v, str):
        if v == "d":
            return v
        try:
            v = int(v)
        except ValueError:
            raise ConfigError(field_name, f"unknown look-ahead {v!r}; allowed: 0, 1, d or an integer "
                                          f"0..{MAX_LOOKAHEAD}") from None
    if isinstance(v, float) and v.is_integer():
        v = int(v)
    if not isinstance(v, (int, np.integer)):
        raise ConfigError(field_name, f"{v!r}: allowed look-ahead 0, 1, d or an integer 0..{MAX_LOOKAHEAD}")
    if not 0 <= v <= MAX_LOOKAHEAD:
        why = "is longer than the reference window" if v > MAX_LOOKAHEAD else "is negative"
        raise ConfigError(field_name, f"look-ahead {v} {why}; allowed: 0, 1, d or an integer 0..{MAX_LOOKAHEAD}")
    return str(int(v))


# ---------------------------------------------------------------- defaults
# Written from the output of ``python scripts/tune.py`` (docs/benchmark.md): every
# family and level tuned with the same budget of 30 evaluations, each the mean
# second-half tracking RMS of 240 s runs over the training seeds [0, 101];
# the full record (scores, budget, wall time) is docs/benchmark_tuning.json. The
# values below reproduce when the protocol is re-run.
# the earlier (pre-benchmark) tuned RAFC, kept only as the base of rafc-nocomp
_RAFC_BASE = dict(eta=(2.2, 66.1852, 48.8), gamma=(282.843, 4.41942, 4.41942),
                  M0=(15.2468, 15.2468, 15.2468), sigma0=(0.053033, 0.01, 0.0141421))

DEFAULT_PARAMS: dict = {
    # train score [deg] 9.578 / 3.014 / 2.791
    'pid@0': PIDParams(kp=[1.305, 29.25, 30.375], ki=[0.473062, 0.29707, 0.320361], kd=[0.016, 0.001, 0.004], tf=[0.12, 0.12, 0.12], tt=[0.5, 0.5, 0.5], antiwindup='backcalc', eta=[2.2, 11.7, 12.2], tuned_preview=[5, 4, 4]),
    # train score [deg] 9.146 / 2.922 / 2.707
    'pid@1': PIDParams(kp=[1.305, 29.25, 30.375], ki=[0.473062, 1.18828, 0.320361], kd=[0.016, 0.016, 0.001], tf=[0.12, 0.12, 0.12], tt=[0.5, 0.5, 0.5], antiwindup='backcalc', eta=[2.2, 11.7, 12.2], tuned_preview=[5, 4, 4]),
    # train score [deg] 2.547 / 2.189 / 1.855
    'pid@d': PIDParams(kp=[0.0203906, 29.25, 30.375], ki=[0.0295664, 0.29707, 0.320361], kd=[0.064, 0.016, 0.016], tf=[0.12, 0.12, 0.12], tt=[0.5, 0.5, 0.5], antiwindup='backcalc', eta=[2.2, 11.7, 12.2], tuned_preview=[10, 9, 9]),
    # train score [deg] 9.483 / 1.994 / 2.559
    'fuzzy-fixed@0': RAFCParams(e_scale=[0.3625, 8.125, 2.10938], edot_scale=[1.0, 12.5, 12.5], out_scale=[0.0065, 0.0936, 0.006075], gamma=[50.0, 400.0, 400.0], M0=[20.0, 20.0, 20.0], sigma0=[0.01, 0.01, 0.01], k1=[6.0, 26.217, 33.35], k2=[4.0, 20.044, 30.327], r_weight=[1.0, 1.0, 1.0], rho=[1.0, 1.0, 1.0], eta=[2.2, 46.8, 48.8], preview=[1, 1, 1], tuned_preview=[5, 4, 4], compensation=True, adaptation=True, adaptation_form='incremental', adaptation_bound=None),
    # train score [deg] 8.760 / 2.226 / 2.189
    'fuzzy-fixed@1': RAFCParams(e_scale=[0.090625, 0.507812, 2.10938], edot_scale=[1.0, 12.5, 12.5], out_scale=[0.00325, 0.0234, 0.006075], gamma=[50.0, 400.0, 400.0], M0=[20.0, 20.0, 20.0], sigma0=[0.01, 0.01, 0.01], k1=[6.0, 26.217, 33.35], k2=[4.0, 20.044, 30.327], r_weight=[1.0, 1.0, 1.0], rho=[1.0, 1.0, 1.0], eta=[2.2, 46.8, 48.8], preview=[1, 1, 1], tuned_preview=[5, 4, 4], compensation=True, adaptation=True, adaptation_form='incremental', adaptation_bound=None),
    # train score [deg] 2.541 / 0.916 / 0.824
    'fuzzy-fixed@d': RAFCParams(e_scale=[1.45, 0.507812, 2.10938], edot_scale=[1.0, 12.5, 12.5], out_scale=[0.001625, 0.0468, 0.01215], gamma=[50.0, 400.0, 400.0], M0=[20.0, 20.0, 20.0], sigma0=[0.01, 0.01, 0.01], k1=[6.0, 26.217, 33.35], k2=[4.0, 20.044, 30.327], r_weight=[1.0, 1.0, 1.0], rho=[1.0, 1.0, 1.0], eta=[2.2, 46.8, 48.8], preview=[1, 1, 1], tuned_preview=[10, 5, 5], compensation=True, adaptation=True, adaptation_form='incremental', adaptation_bound=None),
    # train score [deg] 5.111 / 1.361 / 2.360
    'rafc@0': RAFCParams(e_scale=[0.3625, 8.125, 8.4375], edot_scale=[1.0, 12.5, 12.5], out_scale=[0.052, 0.0234, 0.006075], gamma=[50.0, 25600.0, 400.0], M0=[20.0, 20.0, 20.0], sigma0=[0.16, 0.000585937, 0.0375], k1=[6.0, 26.217, 33.35], k2=[4.0, 20.044, 30.327], r_weight=[1.0, 1.0, 1.0], rho=[1.0, 1.0, 1.0], eta=[2.2, 46.8, 48.8], preview=[1, 1, 1], tuned_preview=[5, 4, 4], compensation=True, adaptation=True, adaptation_form='positional', adaptation_bound=[32.0, 32.0, 32.0]),
    # train score [deg] 5.099 / 1.196 / 1.986
    'rafc@1': RAFCParams(e_scale=[0.3625, 8.125, 8.4375], edot_scale=[1.0, 12.5, 12.5], out_scale=[0.052, 0.0234, 0.006075], gamma=[50.0, 25600.0, 400.0], M0=[20.0, 20.0, 20.0], sigma0=[0.04, 0.000585937, 0.01], k1=[6.0, 26.217, 33.35], k2=[4.0, 20.044, 30.327], r_weight=[1.0, 1.0, 1.0], rho=[1.0, 1.0, 1.0], eta=[2.2, 46.8, 48.8], preview=[1, 1, 1], tuned_preview=[5, 4, 4], compensation=True, adaptation=True, adaptation_form='positional', adaptation_bound=[32.0, 32.0, 32.0]),
    # train score [deg] 2.034 / 0.634 / 0.559
    'rafc@d': RAFCParams(e_scale=[0.3625, 8.125, 8.4375], edot_scale=[1.0, 12.5, 12.5], out_scale=[0.013, 0.0234, 0.0243], gamma=[200.0, 1600.0, 400.0], M0=[20.0, 20.0, 20.0], sigma0=[0.0025, 0.0025, 0.0025], k1=[6.0, 26.217, 33.35], k2=[4.0, 20.044, 30.327], r_weight=[1.0, 1.0, 1.0], rho=[1.0, 1.0, 1.0], eta=[2.2, 46.8, 48.8], preview=[1, 1, 1], tuned_preview=[10, 5, 5], compensation=True, adaptation=True, adaptation_form='positional', adaptation_bound=[32.0, 32.0, 32.0]),
    # train score [deg] 0.641 / 0.363 / 0.374
    'mbc@0': MBCParams(kp=[30.0, 12.0, 3.0], ki=[0.03125, 1.0, 0.03125], extrapolation=3, v_max=[1.0, 0.08, 0.08], delay_s=[0.21545, 0.14922, 0.14753], lag_s=[0.16666666666666666, 0.03814273560920357, 0.029984655052930114], dead_zone=0.1, dz_blend=0.02, tuned_preview=[6, 5, 5]),
    # train score [deg] 0.490 / 0.258 / 0.250
    'mbc@1': MBCParams(kp=[24.0, 12.0, 3.0], ki=[0.125, 0.25, 0.125], extrapolation=3, v_max=[1.0, 0.08, 0.08], delay_s=[0.21545, 0.14922, 0.14753], lag_s=[0.16666666666666666, 0.03814273560920357, 0.029984655052930114], dead_zone=0.1, dz_blend=0.02, tuned_preview=[6, 5, 5]),
    # train score [deg] 0.391 / 0.200 / 0.170
    'mbc@d': MBCParams(kp=[30.0, 12.0, 12.0], ki=[0.25, 30.0, 0.25], extrapolation=3, v_max=[1.0, 0.08, 0.08], delay_s=[0.21545, 0.14922, 0.14753], lag_s=[0.16666666666666666, 0.03814273560920357, 0.029984655052930114], dead_zone=0.1, dz_blend=0.02, tuned_preview=[14, 9, 9]),
    # RAFC with eq. 15 off (not a leaderboard entry; kept from the earlier tuning)
    "rafc-nocomp@0": RAFCParams(**dict(_RAFC_BASE, gamma=(25600.0, 0.390625, 100.0),
                                       M0=(243.949, 15.2468, 15.2468),
                                       sigma0=(0.000585937, 0.0141421, 0.00249999))),
}

#: How the defaults above were found (scripts/tune.py's record of that run).
TUNING_RECORD: dict = {"budget": 30, "duration_s": 240.0, "train_seeds": [0, 101], "heldout_seeds": [201, 202, 203, 204, 205, 206], "score": "mean over the training scenarios of the second-half tracking RMS [deg] per joint type", "wall_s": 2239.4, "runs": 720}

def default_params(name: str, lookahead=None) -> RAFCParams | PIDParams | MBCParams:
    """A copy of the default (tuned) parameters of controller ``name`` (alias or ``family@p``),
    with the switches its family sets (fuzzy-fixed: ``adaptation = false``), as it runs."""
    spec = resolve_controller(name, lookahead)
    return dataclasses.replace(DEFAULT_PARAMS[spec.key], **_SWITCHES.get(spec.family, {}))


#: the switches each fuzzy family sets, whatever its parameters say
_SWITCHES = {
    "rafc": dict(compensation=True, adaptation=True),
    "fuzzy-fixed": dict(compensation=True, adaptation=False),
    "rafc-nocomp": dict(compensation=False, adaptation=True),
}
_SWITCH_FAMILY = {(s["compensation"], s["adaptation"]): fam for fam, s in _SWITCHES.items()}


def family_switches(family: str) -> dict:
    """The parameter switches a fuzzy family fixes (``fuzzy-fixed``: adaptation off), to apply over
    another family's parameters; empty for the others."""
    return dict(_SWITCHES.get(family, {}))


def params_from_table(name: str, table: Mapping | None, lookahead=None):
    """Parameters for controller ``name`` from a TOML table over its defaults (None: the defaults).

    A table may not contradict what the name fixes: a fuzzy family's ``adaptation`` and
    ``compensation`` switches, and the ``preview`` that the look-ahead sets (ConfigError
    naming the key and the controller that has the asked-for value)."""
    base = default_params(name, lookahead)
    if table is None:
        return base
    spec = resolve_controller(name, lookahead)
    fixed = _SWITCHES.get(spec.family, {})
    for key, val in fixed.items():
        # (a value that is no boolean is refused below as a wrong type, not as a contradiction)
        if key in table and isinstance(table[key], bool) and table[key] != val:
            want = dict(fixed, **{key: bool(table[key])})
            other = _SWITCH_FAMILY.get((want["compensation"], want["adaptation"]))
            hint = f"use the controller {other!r}" if other else "no controller family has it"
            raise ConfigError(f"{name}.{key}",
                              f"{table[key]!r} contradicts the controller {name!r}, which sets {key} = "
                              f"{str(val).lower()}; {hint}")
    if fixed and "preview" in table and list(np.broadcast_to(table["preview"], 3)) != list(base.preview):
        raise ConfigError(f"{name}.preview",
                          "is set by the look-ahead (lookahead / --lookahead, or family@p); "
                          "tuned_preview sets the @d level's")
    merged = dict(to_dict(base))
    merged.update(table)
    return from_dict(type(base), merged, prefix=name)


def make_controller(name: str, ts: float = CONTROL_PERIOD, params=None, lookahead=None):
    """Build controller ``name`` (alias or ``family@p``, see the module doc) for period ``ts``.

    ``params``: None (defaults), a parameter dataclass of the family, or a
    mapping (TOML table over the defaults). ``lookahead`` overrides an alias's
    level. The family sets the switches (adaptation, compensation) and the
    look-ahead sets the preview, whatever a parameter dataclass says (a mapping
    that contradicts them is refused: :func:`params_from_table`). Unknown names
    raise ConfigError.
    """
    spec = resolve_controller(name, lookahead)
    if params is None or isinstance(params, Mapping):
        params = params_from_table(name, params, lookahead)
    want = _PARAM_TYPE[spec.family]
    if not isinstance(params, want):
        raise ConfigError(name, f"expected {want.__name__}, got {type(params).__name__}")
    lvl = spec.level
    p = params.tuned_preview if lvl == "d" else (int(lvl),) * 3
    if spec.family == "pid":
        return PID(params, ts, _display_name(name, lookahead, spec), lookahead=p)
    if spec.family == "mbc":
        return MBC(params, ts, _display_name(name, lookahead, spec), lookahead=p)
    return RAFC(dataclasses.replace(params, preview=p, **_SWITCHES[spec.family]), ts,
                _display_name(name, lookahead, spec))


@functools.lru_cache(maxsize=64)
def lookahead_steps(name: str) -> tuple[int, int, int]:
    """The control ticks of reference a controller reads ahead, per joint type (shoulder, thigh,
    shank), with its default parameters: p at an integer level, the family's own tuned preview
    d at ``@d`` (which therefore differs between families). mbc reads its window only up to
    r(t_k + T_d + Ts) (:func:`comet_sim.controllers.mbc.lead_steps`): its ticks are the rows it
    weighs, at most p (6/4/4 at the nominal delays, whatever a longer window it is given)."""
    spec = resolve_controller(name)
    if spec.family == "mbc":
        used = make_controller(spec.name).lookahead_used
        return tuple(int(used[JOINT_TYPE_INDEX == t].max()) for t in range(3))  # type: ignore[return-value]
    if spec.level != "d":
        return (int(spec.level),) * 3
    return tuple(int(x) for x in _triple(DEFAULT_PARAMS[spec.key].tuned_preview, int))  # type: ignore[return-value]


def _display_name(name: str, lookahead, spec: ControllerSpec) -> str:
    """The name the controller reports: an alias as given, else the canonical family@p
    (an alias whose level a look-ahead overrides is no longer that alias)."""
    return name if name in ALIASES and lookahead is None else spec.name

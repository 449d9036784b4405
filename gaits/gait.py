"""Periodic gait generator: tetrapod (default), wave and tripod from one generator.

Pure numpy (no MuJoCo). A gait is an ordered sequence of *swing groups*;
group ``j`` of ``n`` has phase offset ``j/n`` of the cycle time ``T``, and every
leg swings for ``(1 - duty) T`` once per cycle, starting at ``(k + j/n) T``.

Body motion
-----------
The command is a chassis-frame forward speed ``vx`` (``+speed`` forward,
``-speed`` backward) and a yaw rate ``omega``, both multiplied by one ramp
``a(t)``: a quintic smoothstep ``0 -> 1`` over ``start_ramp`` from the start
and ``1 -> 0`` over ``stop_ramp`` from the stop time (C2: speed and
acceleration are continuous, so no reference has a step). With
``A(t) = int_0^t a``, the body pose in the start frame is the exact arc::

    theta = omega A,   x = vx A sin(theta)/theta,   y = vx A (1 - cos theta)/theta

The body stays level at the standing height.

Feet
----
* Stance: the foot is fixed on the ground, so in the chassis frame it moves
  at exactly ``-(vx, 0)`` (plus ``-omega x p`` when turning): a straight line
  at the commanded speed when not turning.
* Foot placement: a leg touching down at ``t_td`` is placed where the chassis
  will carry its standing ("neutral") foot point at mid-stance,
  ``t_td + duty T / 2``. In steady walking the stance foot therefore runs from
  ``neutral + stroke/2`` to ``neutral - stroke/2``, with
  ``stroke = |vx| duty T`` (and ``stride = |vx| T``, the body advance per cycle).
  The same rule gives the start (feet leave the standing pose while the body
  accelerates) and the stop (after the body has stopped every leg steps once
  more onto its neutral point, then stepping ends: the robot is back in the
  standing pose).
* Swing (ground frame, from lift-off point ``W0`` to touch-down point ``W1``,
  ``tau = (t - t_lo) / T_swing``)::

      horizontal: W0 + (W1 - W0) c(tau),  c(tau) = tau - sin(2 pi tau) / (2 pi)   (cycloid)
                  or c = trapezoid(tau) (``swing_profile = "trapezoid"``: trapezoidal
                  velocity with half-cosine ramps, peak 4/3 instead of 2)
      vertical:   h b(tau),               b(tau) = 64 tau^3 (1 - tau)^3

  ``b`` is the degree-6 Bezier curve with control heights (0,0,0,3.2h,0,0,0).
  Both have zero velocity *and* zero acceleration at lift-off and touch-down,
  so the foot leaves and meets the ground at rest relative to it, and in the
  chassis frame position, velocity and acceleration are continuous across
  every phase boundary. A swing whose touch-down point equals its lift-off
  point (standing still, after the stop) is skipped: the foot stays down.

Swing-pair choice for the tetrapod
----------------------------------
:func:`rank_sequences` walks every partition of the six legs into three pairs
in both cyclic orders (15 x 2 = 30 sequences), at the default speed, forward
and backward, and ranks them by the smallest static margin over a steady
cycle (ties: lateral balance, then mean margin). A test re-runs the search.
At the defaults, straight walking:

* pairs {L2,R2}, {L1,R3}, {L3,R1} (either order): min 0.572 m, mean 0.706 m.
  The middle pair swings while the four corner feet hold a wide rectangle;
  the corner legs swing in diagonal pairs, so the remaining support always
  contains a long diagonal through the centre of mass, and each side always
  keeps two feet down;
* {L1,L3}, {R1,R3}, {L2,R2}: the same margins but one side is left on a single
  foot (ranked below on balance);
* {L1,R1} or {L3,R3} as a pair: the CoM lies on or outside the support edge
  (margin down to -0.17 m): rejected.

The two orders of the winning pairs are mirror images and tie exactly when
walking straight; when turning they differ by 0.04 m (0.591 vs 0.552 m at
0.02 rad/s), so :data:`TETRAPOD_SEQUENCE` ``(L2,R2) -> (L3,R1) -> (L1,R3)`` is
used for straight walking and left turns and its mirror
:data:`TETRAPOD_SEQUENCE_RIGHT` for right turns (``yaw_rate < 0``).

Mirrored blocks (``mirror_every``)
----------------------------------
The winning order is not its own mirror image: each cycle the stance sets
fight the legs' tracking errors in a left-right asymmetric pattern, and the
loaded feet creep sideways. On a straight flat walk that crab is invisible to
the IMU and to leg odometry, so a yaw loop cannot remove it: with heading hold
on, 10 min of pid end 0.67 m to the side, fuzzy-fixed 0.47 m the other way,
and walking the mirror order flips the sign. ``mirror_every = M > 0`` fires
the mirror order in every other block of M cycles, so the crab of one block
cancels that of the next. The middle pair keeps its slot; the corner pairs
swap theirs, so at each switch one corner pair stands for a third of a cycle
and the other for a whole one. Each swing lands where the body will be at the
middle of its coming stance (with M = 0 that is ``beta T / 2`` after
touch-down), so every stance stays centred on the leg's neutral point; the
longer stance lowers the reachable speed at the default 6 s cycle (0.179
instead of 0.260 m/s; the command is 0.083), and the static margin stays at or above the plain
order's (0.588 vs 0.573 m at the defaults). The walk turns it on (M = 1) with
heading hold on a straight tetrapod walk; see :mod:`comet_sim.sim.scenario`.

Defaults and why
----------------
Hydraulic joints here have a closed-loop dominant pole near 0.8 rad/s and
0.2-0.3 s of delay, so motions must be slow and smooth:

* ``speed`` 0.0833 m/s (the paper's 300 m/h, rounded), ``duty`` 2/3 (tetrapod).
* ``cycle_time`` 6 s: stroke 0.333 m (stance 4 s), swing 2 s. The peak
  chassis-frame swing speed is ``|vx| (1 + duty) / (1 - duty)`` = 0.42 m/s
  whatever the cycle time, so a longer cycle does not lower joint rates but
  lengthens the stroke, which lowers the static margin and uses up
  workspace; a shorter one raises accelerations (they scale with 1/T) and
  the swing frequency ``2 pi / T_swing`` (3.1 rad/s at 6 s) further above the
  joint bandwidth. 6 s keeps the stroke at ~30 % of the reachable one and
  the margin above 0.5 m.
* ``step_height`` 0.10 m: enough clearance on the flat floors of the paper's
  tests, well inside the ~0.17 m the legs reach at the neutral point, and it
  keeps the thigh/shank excursion during swing small.
* ``start_ramp`` = ``stop_ramp`` = 6 s (one cycle): peak body acceleration
  1.875 v / 6 = 0.026 m/s^2.
"""
from __future__ import annotations

import dataclasses
import math
import types
from dataclasses import dataclass, field

import numpy as np

from comet_sim.base.config import ConfigError, field_range, validate_fields
from comet_sim.base.constants import CONTROL_PERIOD
from comet_sim.gaits import geometry as _geometry
from comet_sim.gaits.ik import IKError, legs_fk, legs_ik
from comet_sim.gaits.stability import static_margins

__all__ = ["GAIT_NAMES", "SEQUENCES", "TETRAPOD_SEQUENCE", "WAVE_SEQUENCE", "TRIPOD_SEQUENCE",
           "DEFAULT_DUTY", "DEFAULT_CYCLE_TIME", "GaitConfig", "GaitPlan",
           "TETRAPOD_SEQUENCE_RIGHT", "min_feet_down", "tetrapod_candidates", "rank_sequences",
           "mirror_sequence", "same_sequence", "smoothstep5",
           "cycloid", "trapezoid", "swing_progress", "SWING_PROFILES", "bump", "box_lift"]

GAIT_NAMES = ("tetrapod", "wave", "tripod")
#: Swing groups in firing order (group j lifts off at phase j/n).
TETRAPOD_SEQUENCE = (("L2", "R2"), ("L3", "R1"), ("L1", "R3"))
#: The mirror image, used for right turns (yaw_rate < 0), where it keeps the larger margin.
TETRAPOD_SEQUENCE_RIGHT = (("L2", "R2"), ("L1", "R3"), ("L3", "R1"))
WAVE_SEQUENCE = (("L3",), ("L2",), ("L1",), ("R3",), ("R2",), ("R1",))
TRIPOD_SEQUENCE = (("L1", "R2", "L3"), ("R1", "L2", "R3"))
SEQUENCES = {"tetrapod": TETRAPOD_SEQUENCE, "wave": WAVE_SEQUENCE, "tripod": TRIPOD_SEQUENCE}
DEFAULT_DUTY = {"tetrapod": 2.0 / 3.0, "wave": 5.0 / 6.0, "tripod": 0.5}
DEFAULT_CYCLE_TIME = 6.0
DEFAULT_SPEED = 0.0833  # m/s: the paper's 300 m/h (0.08333 m/s), rounded as every walk has used it

_SKIP_TOL = 1e-9  # m: a swing shorter than this (in the ground frame) is not taken


# --------------------------------------------------------------------------- profiles
def smoothstep5(u):
    """Quintic smoothstep 6u^5 - 15u^4 + 10u^3 on [0, 1], clamped outside (C2)."""
    u = np.clip(u, 0.0, 1.0)
    return u ** 3 * (10.0 + u * (-15.0 + 6.0 * u))


def _smoothstep5_int(u):
    """Integral of smoothstep5 from 0 to u (u in [0, 1]): u^6 - 3u^5 + 2.5u^4."""
    return u ** 4 * (2.5 + u * (-3.0 + u))


def cycloid(tau):
    """Cycloid progress c(tau) = tau - sin(2 pi tau)/(2 pi): c' = c'' = 0 at tau = 0, 1."""
    return tau - np.sin(2 * np.pi * tau) / (2 * np.pi)


def trapezoid(tau, ramp: float = 0.25):
    """Trapezoidal-velocity progress on [0, 1]: the speed rises over the first ``ramp`` of the
    swing, holds ``1 / (1 - ramp)`` and falls over the last ``ramp``; each ramp is a half
    cosine, so velocity and acceleration are zero at tau = 0 and 1 and continuous inside.
    Peak speed ``1 / (1 - ramp)`` (4/3 at 25 % ramps) against the cycloid's 2."""
    tau = np.clip(np.asarray(tau, float), 0.0, 1.0)
    v = 1.0 / (1.0 - ramp)

    def head(u):                        # progress over the first ramp, u in [0, ramp]
        return v * (u / 2 - ramp / (2 * np.pi) * np.sin(np.pi * u / ramp))

    mid = v * (ramp / 2 + (tau - ramp))
    return np.where(tau < ramp, head(np.minimum(tau, ramp)),
                    np.where(tau > 1 - ramp, 1.0 - head(np.minimum(1.0 - tau, ramp)), mid))


SWING_PROFILES = ("cycloid", "trapezoid")


def swing_progress(tau, profile: str = "cycloid", ramp: float = 0.25):
    """Horizontal swing progress of ``profile`` (:func:`cycloid` or :func:`trapezoid`)."""
    return cycloid(tau) if profile == "cycloid" else trapezoid(tau, ramp)


def box_lift(tau, ramp: float = 0.35):
    """Lift profile for uneven ground: up over the first ``ramp`` of the swing and down over the
    last (quintic smoothsteps: zero speed and acceleration at both ends), at full height between,
    so the foot clears a riser or an obstacle over most of its travel (:func:`bump` is at full
    height only at mid-swing)."""
    tau = np.asarray(tau, float)
    return smoothstep5(tau / ramp) * smoothstep5((1.0 - tau) / ramp) * ((tau > 0) & (tau < 1))


def bump(tau):
    """Lift profile b(tau) = 64 tau^3 (1-tau)^3, b(0.5) = 1, b' = b'' = 0 at tau = 0, 1."""
    return 64.0 * (tau * (1.0 - tau)) ** 3


# --------------------------------------------------------------------------- gait tables
def min_feet_down(sequence, duty: float) -> int:
    """Smallest number of feet on the ground over a cycle (exact, half-open swing intervals)."""
    n = len(sequence)
    sizes = [len(g) for g in sequence]
    sw = 1.0 - duty
    worst = 0
    for j in range(n):  # the swing count only rises at a lift-off instant
        t = j / n
        cnt = sum(sizes[i] for i in range(n) if ((t - i / n) % 1.0) < sw - 1e-12 or i == j)
        worst = max(worst, cnt)
    return sum(sizes) - worst


def _min_duty_for(sequence, feet: int = 3) -> float:
    n = len(sequence)
    sizes = [len(g) for g in sequence]
    best = 0
    for m in range(1, n + 1):
        mx = max(sum(sizes[(j + i) % n] for i in range(m)) for j in range(n))
        if 6 - mx >= feet:
            best = m
    return 1.0 - best / n


def tetrapod_candidates():
    """All 30 tetrapod swing sequences: 15 pairings of the six legs x 2 cyclic orders."""
    legs = list(_geometry.LEGS)

    def pairings(rest):
        if not rest:
            yield []
            return
        a = rest[0]
        for k in range(1, len(rest)):
            for tail in pairings(rest[1:k] + rest[k + 1:]):
                yield [(a, rest[k])] + tail

    out = []
    for p in pairings(legs):
        out.append((p[0], p[1], p[2]))
        out.append((p[0], p[2], p[1]))
    return out


# --------------------------------------------------------------------------- config
#: the shortest swing a gait may have, in control periods (5 x 0.06 s = 0.3 s): the duty factor's
#: upper end is 1 - MIN_SWING_TIME / cycle time
MIN_SWING_PERIODS = 5
MIN_SWING_TIME = MIN_SWING_PERIODS * CONTROL_PERIOD
#: the largest stride [m] the configuration takes (the legs reach 1.6-1.9 m, by gait and speed)
STRIDE_MAX = 2.0


@dataclass(frozen=True)
class GaitConfig:
    """Gait settings, validated at construction (and by ``comet_sim.base.config.from_dict``).

    ``cycle_time`` and ``stride`` are two ways of giving the same thing:
    ``stride = speed * cycle_time`` is the body advance per cycle; the stance
    ``stroke = duty_factor * stride`` is how far a stance foot travels relative
    to the body. Give at most one (both: they must agree); with neither, the
    cycle time is 6 s. ``duty_factor`` defaults by gait (tetrapod 2/3, wave 5/6,
    tripod 1/2). ``max_joint_rate`` [rad/s], if set, bounds the peak joint
    speed of the references (checked over a gait cycle, blamed on ``speed``).
    """
    gait: str = field(default="tetrapod", metadata=field_range(choices=GAIT_NAMES))
    speed: float = field(default=DEFAULT_SPEED, metadata=field_range(0.0, 1.0))
    direction: str = field(default="forward", metadata=field_range(choices=("forward", "backward")))
    cycle_time: float | None = field(default=None, metadata=field_range(1.0, 60.0))
    stride: float | None = field(default=None, metadata=field_range(0.0, STRIDE_MAX))
    step_height: float = field(default=0.10, metadata=field_range(0.0, 0.5, lo_open=True))
    duty_factor: float | None = field(default=None, metadata=field_range(0.5, 1.0, hi_open=True))
    yaw_rate: float = field(default=0.0, metadata=field_range(-0.5, 0.5))
    start_ramp: float = field(default=6.0, metadata=field_range(0.5, 120.0))
    stop_ramp: float = field(default=6.0, metadata=field_range(0.5, 120.0))
    com_xy: tuple[float, float] = (0.0, 0.0)
    max_joint_rate: float | None = field(default=None, metadata=field_range(0.0, None, lo_open=True))
    #: horizontal swing progress: cycloid, or trapezoid (trapezoidal velocity, half-cosine ramps)
    swing_profile: str = field(default="cycloid", metadata=field_range(choices=("cycloid", "trapezoid")))
    #: fraction of the swing spent in each ramp of the trapezoidal profile
    swing_ramp: float = field(default=0.25, metadata=field_range(0.05, 0.5))
    #: fire the mirror image of the swing sequence every other block of this many cycles
    #: (0: never); cancels the sideways crab of an asymmetric sequence (see the module doc)
    mirror_every: int = field(default=0, metadata=field_range(0, 20))

    #: ``__post_init__`` validates (from_dict does not repeat it).
    VALIDATES_ON_INIT = True

    def __post_init__(self):
        validate_fields(self)
        self.validate()

    # ---- resolved quantities
    @property
    def sequence(self):
        """Swing groups in firing order; the tetrapod uses its mirror image for right turns."""
        if self.gait == "tetrapod" and self.yaw_rate < 0:
            return TETRAPOD_SEQUENCE_RIGHT
        return SEQUENCES[self.gait]

    @property
    def duty(self) -> float:
        return DEFAULT_DUTY[self.gait] if self.duty_factor is None else self.duty_factor

    @property
    def period(self) -> float:
        """Cycle time T [s]."""
        if self.cycle_time is not None:
            return self.cycle_time
        if self.stride is not None and self.speed > 0:
            return self.stride / self.speed
        return DEFAULT_CYCLE_TIME

    @property
    def stride_length(self) -> float:
        """Body advance per cycle [m] = speed * T."""
        return self.speed * self.period

    @property
    def stroke(self) -> float:
        """Stance foot travel relative to the body [m] = duty * speed * T."""
        return self.duty * self.stride_length

    @property
    def vx(self) -> float:
        """Signed chassis-frame forward speed [m/s]."""
        return self.speed if self.direction == "forward" else -self.speed

    @property
    def omega(self) -> float:
        return self.yaw_rate

    # ---- validation
    def validate(self) -> None:
        """Raise ConfigError (naming the field and the allowed range) for an infeasible gait."""
        for k, v in zip(("com_xy[0]", "com_xy[1]"), self.com_xy):
            if not math.isfinite(v) or abs(v) > 1.0:
                raise ConfigError(k, f"{v!r} is outside the allowed range [-1, 1]")
        if self.stride is not None:
            if self.speed == 0 and self.stride > 0:
                raise ConfigError("stride", f"{self.stride:g} needs speed > 0 (stride = speed * cycle_time)")
            if self.cycle_time is not None and not math.isclose(
                    self.stride, self.speed * self.cycle_time, rel_tol=1e-9, abs_tol=1e-12):
                raise ConfigError("stride", f"{self.stride:g} m disagrees with speed * cycle_time = "
                                            f"{self.speed * self.cycle_time:g} m; give only one of stride, cycle_time")
            if not (1.0 <= self.period <= 60.0):
                lo, hi = _stride_range(self)
                raise ConfigError("stride", f"{self.stride:g} m at speed {self.speed:g} m/s gives a cycle time "
                                            f"{self.period:g} s outside [1, 60] s: allowed range [{lo:g}, {hi:g}] m")
        seq = self.sequence
        dmin = _min_duty_for(seq)
        n_down = min_feet_down(seq, self.duty)
        # the swing must last MIN_SWING_TIME: a shorter one cannot be tracked (nor checked: the
        # feasibility check samples the swing 20 times, so a duty near 1 would take memory without end)
        d_top = 1.0 - MIN_SWING_TIME / self.period
        dmax = math.floor(d_top * 1e4) / 1e4                  # printed to 4 digits, never above the true limit
        if n_down < 3:
            raise ConfigError("duty_factor",
                              f"{self.duty:g} leaves only {n_down} feet down in the {self.gait} gait; "
                              f"at least 3 are needed: allowed range [{dmin:.4g}, {dmax:g}]")
        if self.duty > d_top + 1e-12:
            if self.duty_factor is None and (self.cycle_time is not None or self.stride is not None):
                # the gait's own duty factor: the cycle time (or the stride that sets it) was given
                tmin = _ceil_sig(min_cycle_time(self.duty))
                if self.stride is not None and self.cycle_time is None:
                    lo, hi = _stride_range(self)
                    raise ConfigError("stride", f"{self.stride:g} m at speed {self.speed:g} m/s gives a cycle time "
                                                f"{self.period:g} s, whose swings ({self.period * (1 - self.duty):.5g} s) "
                                                f"are shorter than {MIN_SWING_TIME:g} s: allowed range [{lo:g}, {hi:g}] m")
                rng = _cycle_range(self, 60.0)
                tmax = _floor_sig(rng[1]) if rng else 60.0
                raise ConfigError("cycle_time", f"{self.cycle_time:g} s gives swings of "
                                                f"{self.period * (1 - self.duty):.5g} s in the {self.gait} gait "
                                                f"(duty factor {self.duty:.4g}), shorter than {MIN_SWING_TIME:g} s: "
                                                f"allowed range [{tmin:g}, {tmax:g}] s at speed {self.speed:g} m/s")
            raise ConfigError("duty_factor",
                              f"{self.duty:.10g} leaves a swing of {self.period * (1.0 - self.duty):.5g} s at cycle time "
                              f"{self.period:g} s, shorter than {MIN_SWING_TIME:g} s ({MIN_SWING_PERIODS} control "
                              f"periods): allowed range [{dmin:.4g}, {dmax:g}] for the {self.gait} gait")
        _check_feasible(self)


def _params(cfg, **over):
    """Plain namespace with the attributes GaitPlan reads (no validation)."""
    d = dict(sequence=cfg.sequence, duty=cfg.duty, period=cfg.period, vx=cfg.vx, omega=cfg.omega,
             step_height=cfg.step_height, start_ramp=cfg.start_ramp, stop_ramp=cfg.stop_ramp,
             com_xy=tuple(cfg.com_xy), swing_profile=cfg.swing_profile, swing_ramp=cfg.swing_ramp,
             mirror_every=cfg.mirror_every)
    d.update(over)
    return types.SimpleNamespace(**d)


def _check_plan(p, joint_rate: float | None = None):
    """IK over start, two steady cycles (with ``mirror_every`` M > 0: 2M + 1, so both switches
    of the sequence are walked) and the stop; returns None or (IKError | peak rate)."""
    T = p.period
    M = int(getattr(p, "mirror_every", 0) or 0)
    stop = p.start_ramp + (2 * M + 1 if M > 0 else 2) * T
    end = stop + p.stop_ramp + T
    plan = GaitPlan(p, stop_time=stop, duration=end)
    dt = min(0.03, T * (1 - p.duty) / 20)
    t = np.arange(0.0, end + dt, dt)
    try:
        q = legs_ik(plan.feet(t))
    except IKError as e:
        return e
    if joint_rate is not None:
        rate = np.abs(np.diff(q, axis=0)).max() / dt
        if rate > joint_rate:
            return rate
    return None


def min_cycle_time(duty: float) -> float:
    """The shortest cycle time [s] at duty factor ``duty``: 1 s, or longer where a swing would be
    shorter than :data:`MIN_SWING_TIME`."""
    return max(1.0, MIN_SWING_TIME / (1.0 - duty))


def _ceil_sig(x: float, digits: int = 4) -> float:
    """``x`` > 0 rounded up to ``digits`` significant digits: a printed lower end that is accepted."""
    if x <= 0 or not math.isfinite(x):
        return x
    scale = 10.0 ** (digits - 1 - math.floor(math.log10(x)))
    return math.ceil(x * scale * (1 - 1e-12)) / scale


def _cycle_range(cfg, top: float) -> tuple[float, float] | None:
    """(tmin, tmax) [s]: the cycle times at most ``top`` whose stance strokes the legs reach at the
    gait's speed, from the shortest (:func:`min_cycle_time`, printed rounded up, so accepted) to the
    longest (unrounded: the caller rounds it, or its stride, down); None where not even the
    shortest is in reach."""
    ok = lambda T: _check_plan(_params(cfg, step_height=0.0, omega=0.0, period=T)) is None
    tmin = _ceil_sig(min_cycle_time(cfg.duty))
    if tmin > top or not ok(tmin):
        return None
    return tmin, _bisect(ok, tmin, top)


def _stride_range(cfg) -> tuple[float, float] | None:
    """The strides [m] a gait reaches at its speed, as printed ends that are accepted: from the
    shortest cycle time (:func:`min_cycle_time`) to the longest stroke the legs reach, at most 60 s
    and :data:`STRIDE_MAX`; None where none is (not even the shortest cycle)."""
    v = cfg.speed
    rng = _cycle_range(cfg, min(60.0, STRIDE_MAX / v))
    return None if rng is None else (_ceil_sig(v * rng[0]), _floor_sig(v * rng[1]))


def _floor_sig(x: float, digits: int = 4) -> float:
    """``x`` >= 0 rounded down to ``digits`` significant digits: a printed upper end that is
    accepted (``:.4g`` can round above the limit)."""
    if x <= 0 or not math.isfinite(x):
        return x
    scale = 10.0 ** (digits - 1 - math.floor(math.log10(x)))
    return math.floor(x * scale * (1 + 1e-12)) / scale


def _bisect(ok, lo, hi, iters=30):
    """Largest x in [lo, hi] with ok(x), assuming ok(lo) and monotonicity."""
    if ok(hi):
        return hi
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return lo


#: Gaits (their fields' values) already found feasible in this process: the IK check is a pure
#: function of the fields, so a sweep's scenarios sharing a gait pay for it once.
_FEASIBLE: set = set()
#: the refused ones, with their error (field, reason): a scenario whose default falls back from
#: a gait (the mirrored blocks out of reach) builds that gait again at every gait_config() call
_INFEASIBLE: dict = {}


def _check_feasible(cfg) -> None:
    key = tuple((f.name, getattr(cfg, f.name)) for f in dataclasses.fields(cfg))
    if key in _FEASIBLE:
        return
    if key in _INFEASIBLE:                 # a gait tried and refused before: the same error
        raise ConfigError(*_INFEASIBLE[key])
    try:
        _check_feasible_uncached(cfg)
    except ConfigError as e:
        if len(_INFEASIBLE) > 4096:
            _INFEASIBLE.clear()
        _INFEASIBLE[key] = (e.field, e.reason)
        raise
    if len(_FEASIBLE) > 4096:
        _FEASIBLE.clear()
    _FEASIBLE.add(key)


def _check_feasible_uncached(cfg) -> None:
    base = _params(cfg)
    # 1) stance only: stroke (speed/stride) and turning
    flat = _params(cfg, step_height=0.0)
    err = _check_plan(flat)
    if err is not None:
        if cfg.speed > 0 and (cfg.yaw_rate == 0 or _check_plan(_params(cfg, step_height=0.0, omega=0.0)) is not None):
            sgn = 1.0 if cfg.vx >= 0 else -1.0
            mirrored = f" with mirror_every {cfg.mirror_every}" if cfg.mirror_every else ""
            if cfg.cycle_time is not None and cfg.stride is None:
                # the cycle time was given: it sets the stroke (duty x speed x cycle time), so it is
                # the key to change; its range keeps the swing at least MIN_SWING_TIME long
                rng = _cycle_range(cfg, cfg.cycle_time)
                if rng is not None:
                    tmin, tmax = rng[0], _floor_sig(rng[1])
                    raise ConfigError("cycle_time", f"{cfg.cycle_time:g} s makes the stroke {cfg.stroke:.4g} m at "
                                                    f"speed {cfg.speed:g} m/s{mirrored} unreachable ({err}); "
                                                    f"allowed range [{tmin:g}, {tmax:g}] s at that speed")
            if cfg.stride is not None and cfg.cycle_time is None and cfg.speed > 0:
                # the stride sets the cycle time (stride / speed): its range is the cycle times' at this speed
                rng = _stride_range(cfg)
                if rng is not None:
                    raise ConfigError("stride", f"{cfg.stride:g} m makes a foot unreachable ({err}); at speed "
                                                f"{cfg.speed:g} m/s the allowed range is [{rng[0]:g}, {rng[1]:g}] m")
            vmax = _floor_sig(_bisect(lambda v: _check_plan(_params(cfg, step_height=0.0, vx=sgn * v, omega=0.0))
                                      is None, 0.0, cfg.speed))
            if cfg.stride is not None and cfg.cycle_time is None:
                raise ConfigError("stride", f"{cfg.stride:g} m makes a foot unreachable ({err}); at speed "
                                            f"{cfg.speed:g} m/s the allowed range is [{cfg.speed:g}, {_floor_sig(vmax * cfg.period):g}] m "
                                            f"(cycle time at least 1 s)")
            raise ConfigError("speed", f"{cfg.speed:g} m/s cannot be reached at cycle_time {cfg.period:g} s"
                                       f"{mirrored} (stroke {cfg.stroke:.4g} m; {err}); allowed range "
                                       f"[0, {vmax:g}] m/s")
        sgn = 1.0 if cfg.omega >= 0 else -1.0
        wmax = _floor_sig(_bisect(lambda w: _check_plan(_params(cfg, step_height=0.0, omega=sgn * w)) is None,
                                  0.0, abs(cfg.omega)))
        raise ConfigError("yaw_rate", f"{cfg.yaw_rate:g} rad/s makes a foot unreachable ({err}); "
                                      f"allowed range [-{wmax:g}, {wmax:g}] rad/s here")
    # 2) with the swing lift
    err = _check_plan(base)
    if err is not None:
        hmax = _floor_sig(_bisect(lambda h: _check_plan(_params(cfg, step_height=h)) is None, 0.0, cfg.step_height))
        raise ConfigError("step_height", f"{cfg.step_height:g} m makes a foot unreachable ({err}); "
                                         f"allowed range (0, {hmax:g}] m")
    # 3) optional joint-rate bound
    if cfg.max_joint_rate is not None:
        rate = _check_plan(base, cfg.max_joint_rate)
        if rate is not None:
            sgn = 1.0 if cfg.vx >= 0 else -1.0
            vmax = _floor_sig(_bisect(lambda v: _check_plan(
                _params(cfg, vx=sgn * v, omega=cfg.omega * v / max(cfg.speed, 1e-12)), cfg.max_joint_rate) is None,
                0.0, cfg.speed))
            raise ConfigError("speed", f"{cfg.speed:g} m/s needs a joint rate of {float(rate):.3g} rad/s "
                                       f"> max_joint_rate {cfg.max_joint_rate:g}; allowed range [0, {vmax:g}] m/s")


# --------------------------------------------------------------------------- plan
class GaitPlan:
    """The gait over one run: body motion, foot targets and contact flags as functions of time.

    ``cfg``: a :class:`GaitConfig` (or any object with its resolved
    attributes). ``start_time``: when the robot leaves the standing pose;
    ``stop_time``: when the stop ramp begins (None: never stops);
    ``duration``: the last time the plan must cover. Evaluate at any array of
    times with :meth:`feet`, :meth:`contact`, :meth:`body_pose`.
    """

    def __init__(self, cfg, *, duration: float, start_time: float = 0.0,
                 stop_time: float | None = None, geometry=None):
        self.cfg = cfg
        g = _geometry.leg_geometry() if geometry is None else geometry
        self.geometry = g
        self.neutral = legs_fk(g.stand_q, g)  # (6, 3) standing foot points, chassis frame
        self.start_time = float(start_time)
        self.duration = float(duration)
        if stop_time is not None and stop_time < self.start_time + cfg.start_ramp:
            raise ValueError(f"stop_time {stop_time} must be >= start_time + start_ramp "
                             f"= {self.start_time + cfg.start_ramp}")
        self.stop_time = None if stop_time is None else float(stop_time)
        T, beta = cfg.period, cfg.duty
        self.T, self.beta, self.t_swing = T, beta, (1.0 - beta) * T
        offset = _offsets(cfg.sequence)
        self.offset = offset
        M = int(getattr(cfg, "mirror_every", 0) or 0)
        mirrored = _offsets(mirror_sequence(cfg.sequence)) if M > 0 else offset
        # schedule
        self._lo, self._td, self._W, self._active = [], [], [], []
        t_last = self.duration - self.start_time
        for i in range(6):
            ks = np.arange(0, max(0, int(math.ceil(t_last / T - min(offset[i], mirrored[i])))) + 2)
            off = np.where((ks // M) % 2 == 1, mirrored[i], offset[i]) if M > 0 else offset[i]
            lo_all = (ks + off) * T
            keep = lo_all <= t_last
            lo = lo_all[keep]
            td = lo + self.t_swing
            # the foot lands where the body will be at the middle of its coming stance
            mid = (td + lo_all[1:][keep[:-1]]) / 2.0 if M > 0 else td + beta * T / 2.0
            x, y, th = self._pose_rel(mid)
            nx, ny = self.neutral[i, 0], self.neutral[i, 1]
            tx = x + np.cos(th) * nx - np.sin(th) * ny
            ty = y + np.sin(th) * nx + np.cos(th) * ny
            W = [np.array([nx, ny])]
            active = np.zeros(len(lo), bool)
            for k in range(len(lo)):
                tgt = np.array([tx[k], ty[k]])
                if np.hypot(*(tgt - W[-1])) > _SKIP_TOL:
                    active[k] = True
                    W.append(tgt)
                else:
                    W.append(W[-1])
            self._lo.append(lo)
            self._td.append(td)
            self._W.append(np.array(W))
            self._active.append(active)

    # ---- body
    def ramp(self, t):
        """Speed scale a(t) in [0, 1] (C2)."""
        tr = np.asarray(t, float) - self.start_time
        a = smoothstep5(tr / self.cfg.start_ramp)
        if self.stop_time is not None:
            a = a - smoothstep5((np.asarray(t, float) - self.stop_time) / self.cfg.stop_ramp)
        return np.where(tr < 0, 0.0, a)

    def _A(self, tr):
        """Integral of a from the start, at times tr relative to start_time."""
        c = self.cfg
        tr = np.maximum(np.asarray(tr, float), 0.0)
        R1 = c.start_ramp
        A = np.where(tr < R1, R1 * _smoothstep5_int(np.minimum(tr, R1) / R1), R1 / 2 + (tr - R1))
        if self.stop_time is not None:
            R2 = c.stop_ramp
            s = np.clip(tr - (self.stop_time - self.start_time), 0.0, R2)
            A = A - np.where(s < R2, R2 * _smoothstep5_int(s / R2), R2 / 2) \
                - np.maximum(tr - (self.stop_time - self.start_time) - R2, 0.0)
        return A

    def _pose_rel(self, tr):
        A = self._A(tr)
        th = self.cfg.omega * A
        sinc = np.sinc(th / np.pi)                  # sin(th)/th
        cosc = np.sin(th / 2) * np.sinc(th / (2 * np.pi))  # (1 - cos th)/th
        return self.cfg.vx * A * sinc, self.cfg.vx * A * cosc, th

    def body_pose(self, t):
        """Body pose (x, y, yaw) in the start frame (the chassis frame at rest), arrays like t."""
        return self._pose_rel(np.asarray(t, float) - self.start_time)

    def body_velocity(self, t):
        """Chassis-frame commanded (vx, omega) at t."""
        a = self.ramp(t)
        return self.cfg.vx * a, self.cfg.omega * a

    # ---- feet
    def _eval(self, t):
        t = np.atleast_1d(np.asarray(t, float))
        tr = t - self.start_time
        x, y, th = self._pose_rel(tr)
        c, s = np.cos(th), np.sin(th)
        feet = np.empty(t.shape + (6, 3))
        contact = np.ones(t.shape + (6,), bool)
        h = self.cfg.step_height
        for i in range(6):
            lo, td, W, act = self._lo[i], self._td[i], self._W[i], self._active[i]
            j = np.searchsorted(lo, tr, side="right") - 1
            jj = np.clip(j, 0, max(len(lo) - 1, 0))
            if len(lo):
                swing = (j >= 0) & act[jj] & (tr < td[jj])
                tau = np.where(swing, (tr - lo[jj]) / self.t_swing, 0.0)
                w_after = W[np.where(j >= 0, j + 1, 0)]
                w0, w1 = W[jj], W[np.minimum(jj + 1, len(W) - 1)]
                cyc = swing_progress(tau, getattr(self.cfg, "swing_profile", "cycloid"),
                                     getattr(self.cfg, "swing_ramp", 0.25))[..., None]
                wxy = np.where(swing[..., None], w0 + (w1 - w0) * cyc, w_after)
                lift = np.where(swing, h * bump(tau), 0.0)
            else:
                swing = np.zeros(t.shape, bool)
                tau = np.zeros(t.shape)
                wxy = np.broadcast_to(W[0], t.shape + (2,))
                lift = np.zeros(t.shape)
            dx, dy = wxy[..., 0] - x, wxy[..., 1] - y
            feet[..., i, 0] = c * dx + s * dy
            feet[..., i, 1] = -s * dx + c * dy
            feet[..., i, 2] = self.neutral[i, 2] + lift
            # lift-off and touch-down instants count as down (the foot is on the ground there)
            contact[..., i] = ~(swing & (tau > 0.0))
        return feet, contact

    def swing_intervals(self, leg) -> np.ndarray:
        """(n, 2) absolute (lift-off, touch-down) times of the swings leg ``leg`` (name or index) takes."""
        i = _geometry.leg_index(leg) if isinstance(leg, str) else int(leg)
        a = self._active[i]
        return np.stack([self._lo[i][a], self._td[i][a]], axis=-1) + self.start_time

    def event_times(self) -> np.ndarray:
        """Sorted unique lift-off and touch-down times of all legs (the phase boundaries)."""
        return np.unique(np.concatenate([self.swing_intervals(i).ravel() for i in range(6)]))

    def feet(self, t) -> np.ndarray:
        """Foot targets (len(t), 6, 3) in the chassis frame [m]."""
        return self._eval(t)[0]

    def contact(self, t) -> np.ndarray:
        """Stance flags (len(t), 6): False strictly inside a swing (lift-off, touch-down instants: True)."""
        return self._eval(t)[1]

    def feet_and_contact(self, t):
        return self._eval(t)

    def margins(self, t, com=None) -> np.ndarray:
        """Signed static stability margin (len(t),) of the planned stance feet [m]."""
        f, c = self._eval(t)
        com = self.cfg.com_xy if com is None else com
        return static_margins(f, c, np.asarray(com, float)[:2])

    @property
    def end_time(self) -> float | None:
        """Time after which the robot stands still in the standing pose (None if it never stops)."""
        if self.stop_time is None:
            return None
        return self.stop_time + self.cfg.stop_ramp + self.T


def _offsets(sequence) -> np.ndarray:
    """Phase offset in [0, 1) of each leg's lift-off in a swing sequence (group j at j/n)."""
    offset = np.zeros(6)
    for j, grp in enumerate(sequence):
        for leg in grp:
            offset[_geometry.leg_index(leg)] = j / len(sequence)
    return offset


def mirror_sequence(seq):
    """Swap left and right legs in a swing sequence (the mirror-image gait)."""
    sw = {"L": "R", "R": "L"}
    return tuple(tuple(sorted(sw[l[0]] + l[1:] for l in g)) for g in seq)


def same_sequence(a, b) -> bool:
    """True if two swing sequences fire the same groups in the same cyclic order."""
    na = [frozenset(g) for g in a]
    nb = [frozenset(g) for g in b]
    return len(na) == len(nb) and any(na[k:] + na[:k] == nb for k in range(len(na)))


def _balanced(seq) -> bool:
    """Every swing group lifts as many left as right legs (each side keeps feet down evenly)."""
    return all(sum(l[0] == "L" for l in g) * 2 == len(g) for g in seq)


def rank_sequences(candidates=None, speed: float = DEFAULT_SPEED, cycle_time: float = DEFAULT_CYCLE_TIME,
                   duty: float = 2.0 / 3.0, step_height: float = 0.10, yaw_rate: float = 0.0,
                   samples: int = 120):
    """Rank swing sequences for the largest static margin over a steady cycle, forward and backward.

    Returns ``[(min_margin, balanced, mean_margin, sequence), ...]`` best
    first, sorted by the worst margin (to 0.1 mm), then by lateral balance
    (:func:`_balanced`: each pair one left and one right leg), then by the
    mean margin (to 0.1 mm); remaining ties keep the candidate order.
    Default candidates: :func:`tetrapod_candidates`.
    """
    cands = tetrapod_candidates() if candidates is None else list(candidates)
    out = []
    t0 = 3 * cycle_time  # past the start ramp: steady walking
    for seq in cands:
        ms = []
        for vx in (speed, -speed):
            p = types.SimpleNamespace(sequence=seq, duty=duty, period=cycle_time, vx=vx, omega=yaw_rate,
                                      step_height=step_height, start_ramp=cycle_time, stop_ramp=cycle_time,
                                      com_xy=(0.0, 0.0))
            plan = GaitPlan(p, duration=t0 + cycle_time + 1.0)
            ms.append(plan.margins(t0 + np.arange(samples) * cycle_time / samples))
        ms = np.concatenate(ms)
        out.append((float(ms.min()), _balanced(seq), float(ms.mean()), tuple(tuple(g) for g in seq)))
    order = sorted(range(len(out)), key=lambda k: (-round(out[k][0], 4), not out[k][1], -round(out[k][2], 4), k))
    return [out[k] for k in order]

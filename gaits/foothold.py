"""Terrain-adaptive footholds: the blind touchdown search, and footholds placed on a known map.

Pure numpy, vectorised over the six legs. A foot's height is kept as an
*offset* ``o`` [m]: its chassis-frame z minus the standing foot height, so
``o = 0`` everywhere is the flat-ground gait. Per control tick,
:meth:`FootholdTracker.update` advances each leg through its swing and stance:

* **swing** (the gait's swing phase ``0 < tau < 1``): from the lift-off offset
  ``o_lo`` to a touch-down target ``o_td`` along ``smoothstep5(tau)``, with
  the gait's lift on top. ``o_td`` is a prediction: in ``blind`` mode the
  plane of the stance feet evaluated under the swinging foot (the ground it
  stands on, extended); in ``map`` mode the height map at the planned
  touch-down point. In the second half of the swing a touch-sensor reading
  above ``contact_n`` fixes the foot's stance height at its measured height
  (the foot finishes its swing onto that height);
* **touch-down search**: a leg whose planned swing has ended without
  contact keeps moving down at ``search_speed`` until its touch sensor reads
  contact, then becomes a stance foot at the height it found (the measured
  offset). While any leg searches the gait *holds* (:attr:`holding`), so no
  other leg lifts off. A leg that reaches ``reach_down`` below its standing
  height without contact is reported (:attr:`lost`) and stays there;
* **stance**: the offset stays, moved only by the posture loop's rigid
  corrections (:func:`comet_sim.gaits.posture.rigid_offsets`).

Each landing is recorded as ``(leg, predicted o_td, landed offset)``; the
walk task adds the ground truth to get the touch-down height error.
"""
from __future__ import annotations

import numpy as np

from comet_sim.gaits.gait import smoothstep5

__all__ = ["FOOTHOLD_MODES", "FootholdTracker", "stance_plane_prediction"]

FOOTHOLD_MODES = ("blind", "map")


def stance_plane_prediction(xy, o, stance, at_xy) -> np.ndarray:
    """Offsets (M,) predicted at points at_xy (M, 2) by the least-squares plane through the stance
    feet (xy (6, 2), offsets o (6,), mask stance (6,)); the mean offset with fewer than 3 feet."""
    xy, o, stance = np.asarray(xy, float), np.asarray(o, float), np.asarray(stance, bool)
    at_xy = np.asarray(at_xy, float)
    if stance.sum() < 3:
        return np.full(len(at_xy), float(o[stance].mean()) if stance.any() else 0.0)
    P = xy[stance]
    c = P.mean(axis=0)
    A = np.column_stack([np.ones(len(P)), P - c])
    sol = np.linalg.lstsq(A, o[stance], rcond=None)[0]
    return sol[0] + (at_xy - c) @ sol[1:]


class FootholdTracker:
    """Per-leg foot height offsets of a walk over unknown or mapped ground (see the module doc)."""

    def __init__(self, mode: str = "blind", *, reach_down: float = 0.2, reach_up: float = 0.17,
                 search_speed: float = 0.15, contact_n: float = 50.0):
        if mode not in FOOTHOLD_MODES:
            raise ValueError(f"unknown foothold mode {mode!r}; allowed: {', '.join(FOOTHOLD_MODES)}")
        self.mode = mode
        self.reach_down, self.reach_up = float(reach_down), float(reach_up)
        self.search_speed, self.contact_n = float(search_speed), float(contact_n)
        self.o = np.zeros(6)            # current offset [m]
        self.o_lo = np.zeros(6)         # offset at the last lift-off
        self.o_td = np.zeros(6)         # touch-down target of the current swing
        self.landed = np.ones(6, bool)  # the foot holds ground (stance found)
        self.swinging = np.zeros(6, bool)
        self.lost = np.zeros(6, bool)   # no ground within reach
        self.o_pred = np.zeros(6)       # the latest touch-down prediction of every leg
        self.landings: list[tuple[int, float, float]] = []

    @property
    def searching(self) -> np.ndarray:
        """Legs past their planned swing still looking for ground."""
        return ~self.landed & ~self.swinging

    @property
    def holding(self) -> bool:
        """True while the gait must hold (a leg is searching for ground)."""
        return bool(self.searching.any())

    def rigid(self, dz) -> None:
        """Apply a rigid body correction dz (6,) [m] to every offset (stance, lift-off and targets)."""
        self.o = self.o + dz
        self.o_lo = self.o_lo + dz
        self.o_td = self.o_td + dz

    def update(self, swing, tau, touch, o_meas, o_pred, dt: float) -> None:
        """Advance one tick.

        ``swing`` (6,) bool: the gait has the leg in its swing phase now; ``tau`` (6,) its
        swing phase in [0, 1]; ``touch`` (6,) touch-sensor force [N]; ``o_meas`` (6,) the
        measured offsets (forward kinematics of the sensed joints); ``o_pred`` (6,) the
        touch-down prediction for swinging legs; ``dt`` [s] the control period.
        """
        swing, tau = np.asarray(swing, bool), np.asarray(tau, float)
        contact = np.asarray(touch, float) > self.contact_n
        lift = swing & ~self.swinging                         # lift-off this tick
        self.o_lo = np.where(lift, self.o, self.o_lo)
        self.landed = np.where(lift, False, self.landed)
        self.swinging = swing
        self.o_pred = np.asarray(o_pred, float).copy()
        self.o_td = np.where(swing, o_pred, self.o_td)
        land = ~self.landed & contact & ((swing & (tau > 0.5)) | ~swing)
        for i in np.flatnonzero(land):
            self.landings.append((int(i), float(self.o_td[i]), float(o_meas[i])))
        self.o = np.where(land, o_meas, self.o)
        self.landed = self.landed | land
        flying = swing & ~self.landed
        self.o = np.where(flying, self.o_lo + (self.o_td - self.o_lo) * smoothstep5(tau), self.o)
        search = ~swing & ~self.landed
        lowest = -self.reach_down
        self.o = np.where(search, np.maximum(self.o - self.search_speed * dt, lowest), self.o)
        gone = search & (self.o <= lowest + 1e-12)
        self.lost = self.lost | gone
        self.landed = self.landed | gone          # it holds there: reported, no longer searching

    def window(self, swing_rows, tau_rows, dt: float) -> np.ndarray:
        """Predicted offsets (H+1, 6) over a look-ahead window, row 0 the current tick.

        ``swing_rows``, ``tau_rows`` (H+1, 6): the gait's swing flags and phases over the
        window; ``dt`` [s] the control period. A swing that goes on ends at its target; one
        that starts inside the window goes from the current offset to the current
        prediction; a searching leg keeps descending."""
        swing_rows, tau_rows = np.asarray(swing_rows, bool), np.asarray(tau_rows, float)
        H = len(swing_rows)
        cur = self.swinging & ~self.landed                       # in the air now
        lo = np.where(self.swinging, self.o_lo, self.o)
        td = np.where(self.swinging, self.o_td, self.o_pred)
        out = np.broadcast_to(np.where(cur, self.o_td, self.o), (H, 6)).copy()
        fly = swing_rows & (cur | ~self.swinging)[None, :]
        out = np.where(fly, lo + (td - lo) * smoothstep5(tau_rows), out)
        steps = np.arange(H)[:, None] * dt
        out = np.where(self.searching[None, :] & ~swing_rows,
                       np.maximum(self.o - self.search_speed * steps, -self.reach_down), out)
        return out

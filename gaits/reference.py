"""Reference pipeline: gait time -> foot targets -> joint references -> sensor references.

Everything is precomputed over the whole run as arrays, so the closed loop
only indexes::

    t_k = start + k Ts,  k = 0 .. K-1 (+ D look-ahead samples past the end)
    feet[k]    (6, 3)  foot targets, chassis frame [m]       GaitPlan.feet
    q[k]       (6, 3)  joint references [rad]                 comet_sim.gaits.ik.legs_ik
    y[k]       (6, 3)  sensor references: shoulder angle [rad],
                       thigh and shank cylinder lengths [m]   comet_sim.gaits.geometry.joint_to_sensor
    contact[k] (6,)    planned stance flags
    margin[k]          static stability margin of the planned stance feet [m]

Flattened (K, 18) views are leg-major, joint-minor: ``L1_shoulder, L1_thigh,
L1_shank, L2_shoulder, ...`` (:data:`JOINT_NAMES`, the MJCF hinge names).

``at(k)`` returns the references for k, k+1, ..., k+D ((D+1, 18) views), as
the one-step-ahead hydraulic-delay compensation ``u_hyd(k) = eta (r(k+1) -
y(k))`` and longer look-ahead schemes need. The plan covers K + D samples, so
``at(k)`` is defined for every ``k < K``.
"""
from __future__ import annotations

import numpy as np

from comet_sim.base.constants import CONTROL_PERIOD, JOINT_NAMES
from comet_sim.gaits import geometry as _geometry
from comet_sim.gaits.gait import GaitConfig, GaitPlan
from comet_sim.gaits.ik import legs_ik

__all__ = ["TS", "JOINT_NAMES", "ReferencePipeline"]

TS = CONTROL_PERIOD  # s, the paper's control period


class ReferencePipeline:
    """Precomputed references of one run.

    Parameters
    ----------
    config : GaitConfig (default: the default tetrapod)
    ts : control period [s] (0.06)
    horizon : D >= 0, number of look-ahead steps available at each k
    duration : run length [s]; K = floor(duration / ts + 1e-9) + 1 samples.
        Default: until the robot is back in the standing pose (needs ``stop_time``).
    start_time : when the robot leaves the standing pose [s] (it stands before)
    stop_time : when the stop ramp begins [s]; None: walk to the end.
        The robot is standing again at ``stop_time + stop_ramp + cycle_time``.

    Attributes (arrays over k = 0 .. K+D-1): ``t``, ``feet`` (., 6, 3),
    ``q`` (., 6, 3), ``y`` (., 6, 3), ``joint`` (., 18), ``sensor`` (., 18),
    ``contact`` (., 6), ``margin`` (.); ``K``; ``plan`` (the GaitPlan).
    """

    def __init__(self, config: GaitConfig | None = None, ts: float = TS, horizon: int = 1, *,
                 duration: float | None = None, start_time: float = 0.0,
                 stop_time: float | None = None, geometry=None):
        self.config = GaitConfig() if config is None else config
        if not (ts > 0):
            raise ValueError(f"ts must be > 0, got {ts}")
        if int(horizon) != horizon or horizon < 0:
            raise ValueError(f"horizon must be an integer >= 0, got {horizon}")
        self.ts = float(ts)
        self.D = int(horizon)
        g = _geometry.leg_geometry() if geometry is None else geometry
        if duration is None:
            if stop_time is None:
                raise ValueError("give duration, or stop_time (the run then ends standing)")
            duration = stop_time + self.config.stop_ramp + self.config.period + 1.0
        self.duration = float(duration)
        self.K = int(np.floor(self.duration / self.ts + 1e-9)) + 1
        n = self.K + self.D
        self.t = np.arange(n) * self.ts
        self.plan = GaitPlan(self.config, duration=self.t[-1], start_time=start_time,
                             stop_time=stop_time, geometry=g)
        self.feet, self.contact = self.plan.feet_and_contact(self.t)
        self.q = legs_ik(self.feet, g)
        self.y = _geometry.joint_to_sensor(self.q, g)
        self.joint = self.q.reshape(n, 18)
        self.sensor = self.y.reshape(n, 18)
        self.margin = self.plan.margins(self.t)

    def at(self, k: int):
        """(sensor (D+1, 18), joint (D+1, 18)) references for steps k .. k+D (views)."""
        if not 0 <= k < self.K:
            raise IndexError(f"step {k} outside 0..{self.K - 1}")
        return self.sensor[k:k + self.D + 1], self.joint[k:k + self.D + 1]

    def contact_at(self, k: int) -> np.ndarray:
        """Stance flags (D+1, 6) for steps k .. k+D."""
        if not 0 <= k < self.K:
            raise IndexError(f"step {k} outside 0..{self.K - 1}")
        return self.contact[k:k + self.D + 1]

    def ahead(self, j: int = 1):
        """Sensor references shifted j steps ahead, (K, 18): row k is r(k + j), 0 <= j <= D."""
        if not 0 <= j <= self.D:
            raise ValueError(f"look-ahead {j} outside 0..{self.D}")
        return self.sensor[j:j + self.K]

"""The fault schedule of one scenario: valve stuck, sensor dropout, supply-pressure drop.

:class:`FaultSchedule` holds a scenario's :class:`~comet_sim.sim.scenario.Fault`
list in time order and, each control tick, applies the faults that are due
(time <= t + 1e-9 s). Its state is two rows of the loop's (N, 18) arrays:
``stuck`` (the stuck valve command in [-1, 1], NaN where the valve is
healthy) and ``dropout`` (True where a pot holds its last reading), so the
closed loop applies every scenario's faults with one array operation.
"""
from __future__ import annotations

import numpy as np

from comet_sim.base.constants import JOINT_NAMES


class FaultSchedule:
    """The pending faults of one scenario and their effect on its rows of the loop's arrays.

    ``stuck`` (18,) float and ``dropout`` (18,) bool are views the schedule writes into
    (default: its own arrays). ``times`` lists each applied fault as
    ``{"t": s, "kind", "joint", "value"}`` (the run's ``fault_times``).
    """

    def __init__(self, faults, stuck: np.ndarray | None = None, dropout: np.ndarray | None = None):
        self.pending = sorted(faults, key=lambda f: f.time)
        self.stuck = np.full(18, np.nan) if stuck is None else stuck
        self.dropout = np.zeros(18, bool) if dropout is None else dropout
        self.stuck[:] = np.nan
        self.dropout[:] = False
        self.times: list[dict] = []

    def apply(self, tk: float, robot) -> None:
        """Apply the faults due at tick time ``tk`` [s] (a pressure drop rewrites the robot's valves)."""
        faults = self.pending
        while faults and faults[0].time <= tk + 1e-9:
            f = faults.pop(0)
            self.times.append({"t": float(tk), "kind": f.kind, "joint": f.joint, "value": f.value})
            idx = np.arange(18) if f.joint == "all" else np.array([JOINT_NAMES.index(f.joint)])
            if f.kind == "valve_stuck":
                self.stuck[idx] = f.value
            elif f.kind == "sensor_dropout":
                self.dropout[idx] = True
            else:
                robot.set_supply_pressure(f.value)

"""The constants that every layer shares: joint names and types, the control period, eq. 17.

Joint order everywhere is :data:`JOINT_NAMES`: legs L1 L2 L3 R1 R2 R3, each with
its shoulder, thigh and shank (index ``3 * leg + type``).
"""
from __future__ import annotations

import numpy as np

#: The six legs, left front to right rear.
LEGS = ("L1", "L2", "L3", "R1", "R2", "R3")
#: The three joint types of a leg: the shoulder (rotary motor, angle in rad) and the
#: thigh and shank (hydraulic cylinders, lengths in m).
JOINT_TYPES = ("shoulder", "thigh", "shank")
#: The 18 joint names, leg-major: ``L1_shoulder, L1_thigh, L1_shank, L2_shoulder, ...``
JOINT_NAMES = tuple(f"{leg}_{jt}" for leg in LEGS for jt in JOINT_TYPES)
#: The type index (0 shoulder, 1 thigh, 2 shank) of each of the 18 joints.
JOINT_TYPE_INDEX = np.tile(np.arange(3), 6)
#: The controller's sample time T_s [s] (Barai & Nonami 2007: 60 ms).
CONTROL_PERIOD = 0.06
#: The largest seed [-] (numpy's generators take 0 .. 2**63 - 1): every seed field's range is [0, SEED_MAX].
SEED_MAX = 2**63 - 1
#: Eq. 17, the identified joint models of Barai & Nonami (2007):
#: G(s) = wn^2 exp(-T s) / (s^2 + 2 zeta wn s + wn^2), as (zeta, wn [rad/s], T [s]).
EQ17 = {"shoulder": (1.5, 2.0, 0.3), "thigh": (2.928, 4.477, 0.2), "shank": (3.028, 5.507, 0.2)}

__all__ = ["LEGS", "JOINT_TYPES", "JOINT_NAMES", "JOINT_TYPE_INDEX", "CONTROL_PERIOD", "SEED_MAX", "EQ17"]

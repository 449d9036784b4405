"""The plant's configuration: hydraulics, sensors, ground and payload (no MuJoCo needed).

:class:`PlantConfig` is everything about the simulated COMET-III that a scenario
may change; :class:`comet_sim.plants.comet3.Comet3` builds the MuJoCo model from it.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Mapping

from comet_sim.base.config import ConfigError, field_range, from_dict
from comet_sim.base.constants import CONTROL_PERIOD, JOINT_NAMES, JOINT_TYPES, LEGS, SEED_MAX
from comet_sim.hydraulics import HydraulicsConfig, default_joint_params
from comet_sim.plants.terrain import TERRAIN_KINDS

def steps_per_period(timestep: float, control_period: float = CONTROL_PERIOD) -> int:
    """Physics steps per control period; ConfigError unless ``timestep`` divides the period."""
    nstep = int(round(control_period / timestep))
    if nstep < 1 or abs(nstep * timestep - control_period) > 1e-9:
        raise ConfigError("timestep", f"{timestep:g} s must divide the control period "
                                      f"{control_period:g} s (e.g. 0.002, 0.0015, 0.001, 0.0005)")
    return nstep


def joint_index(name: str) -> int:
    """Index of a joint name (``"L2_thigh"``) in ``JOINT_NAMES``."""
    try:
        return JOINT_NAMES.index(name)
    except ValueError:
        raise ConfigError("joint", f"unknown joint {name!r}; allowed: <leg>_<type> with leg in "
                                   f"{' '.join(LEGS)} and type in {' '.join(JOINT_TYPES)}") from None


@dataclass
class SensorConfig:
    """Sensor noise (standard deviations) and quantisation steps; zero means off."""
    shoulder_noise_rad: float = field(default=0.0, metadata=field_range(0.0, 0.1))
    cylinder_noise_m: float = field(default=0.0, metadata=field_range(0.0, 0.01))
    shoulder_quant_rad: float = field(default=0.0, metadata=field_range(0.0, 0.1))
    cylinder_quant_m: float = field(default=0.0, metadata=field_range(0.0, 0.01))
    gyro_noise_rad_s: float = field(default=0.0, metadata=field_range(0.0, 1.0))


@dataclass
class PlantConfig:
    """Everything about the simulated plant that a scenario may change."""
    hydraulics: HydraulicsConfig = field(default_factory=HydraulicsConfig)
    sensors: SensorConfig = field(default_factory=SensorConfig)
    friction: float = field(default=0.8, metadata=field_range(0.05, 2.0))
    payload_kg: float = field(default=0.0, metadata=field_range(0.0, 600.0))
    #: at most 0.002 s: with longer steps the 1200 kg body chatters on its soft contacts
    #: (measured, rafc: roll/pitch peak 0.6-1.8 deg at 0.0015-0.002 s, 2.7 deg at 0.0025 s;
    #: the 20 deg slope walk falls at 0.003 s and the flat walk at 0.004 s)
    timestep: float = field(default=0.002, metadata=field_range(1e-5, 0.002))
    #: noslip solver iterations after the main solve (0: MuJoCo's soft friction, whose contacts creep
    #: under a steady tangential load: a robot standing still on a 20 deg incline creeps 0.29 m/min
    #: at friction 0.8; 5 removes that, 0.004 m/min, at about a third more time per step)
    noslip_iterations: int = field(default=0, metadata=field_range(0, 100))
    #: the constraint solver: "default" keeps the model's settings (dense Jacobian, MuJoCo's
    #: tolerance 1e-8); "fast" (comet3.FAST_SOLVER) stops the warm-started Newton solver at tolerance 1e-4 with
    #: the sparse Jacobian, about 1.2x the physics steps per second, every trajectory different
    #: (rafc's default walk's metrics within 2 % on 24-walk ensembles; pid's roll peak -21 %
    #: against the default, but the default is 24 % off a tolerance-1e-12 solve and fast 2.5 %:
    #: docs/performance.md, round 9)
    solver: str = field(default="default", metadata=field_range(choices=("default", "fast")))
    # ---- terrain (comet_sim.plants.terrain generates it; one range per key, here)
    terrain: str = field(default="flat", metadata=field_range(choices=TERRAIN_KINDS))
    terrain_amplitude: float = field(default=0.03, metadata=field_range(0.0, 0.2))
    #: half the side of the square arena and of its heightfield [m]; walks that would
    #: leave 12 m get a larger one (WalkConfig.plant_config)
    terrain_half_m: float = field(default=12.0, metadata=field_range(12.0, 200.0))
    #: horizontal scale of the fractal rough field [m] (None: the smooth benchmark field)
    terrain_scale: float | None = field(default=None, metadata=field_range(0.1, 20.0))
    #: up or down (slope, steps)
    terrain_direction: str = field(default="up", metadata=field_range(choices=("up", "down")))
    #: the feature lies behind the robot (-x), along a backward walk (set from the gait's
    #: direction by WalkConfig.plant_config; flat ground and the benchmark's field are symmetric)
    terrain_behind: bool = False
    #: flat run-in from the chassis centre to where the feature begins [m]
    terrain_run_in: float = field(default=2.0, metadata=field_range(0.0, 195.0))
    #: length of the feature along x [m] (ramp, flight of stairs, obstacle field); with the shortest
    #: run-in (1.9 m) it ends 195 m ahead, 5 m inside the largest arena
    terrain_length: float = field(default=10.0, metadata=field_range(0.5, 193.1))
    #: ramp inclination [deg]
    slope_deg: float = field(default=10.0, metadata=field_range(0.0, 45.0))
    #: horizontal length over which the ramp's inclination changes at its foot and top [m]
    slope_blend_m: float = field(default=4.0, metadata=field_range(0.0, 20.0))
    #: stair rise [m]
    step_rise: float = field(default=0.10, metadata=field_range(0.01, 0.3))
    #: stair run (tread depth) [m]
    step_run: float = field(default=1.0, metadata=field_range(0.3, 5.0))
    #: obstacle box height [m]
    obstacle_height: float = field(default=0.08, metadata=field_range(0.01, 0.3))
    #: obstacle box side [m]
    obstacle_size: float = field(default=0.3, metadata=field_range(0.05, 2.0))
    #: obstacles per square metre of the field
    obstacle_density: float = field(default=0.4, metadata=field_range(0.0, 5.0))
    #: seeds the terrain generator and the sensor noise (numpy takes no negative seed; the walk's
    #: ``seed`` takes this range)
    seed: int = field(default=0, metadata=field_range(0, SEED_MAX, help="seed of the terrain and the sensor noise"))


def plant_from_dict(data: Mapping[str, Any], prefix: str = "") -> PlantConfig:
    """:class:`PlantConfig` from a mapping of its own keys (the ``[plant]`` table of an older
    ``stand``/``identify`` file), validated like :func:`~comet_sim.base.config.from_dict`
    (ConfigError naming the dotted key, from ``prefix``).

    A per-joint table (``[plant.hydraulics.shoulder]``) overrides only the keys it names over that
    joint type's calibrated defaults (:func:`~comet_sim.hydraulics.default_joint_params`):
    ``from_dict`` alone would start it from :class:`~comet_sim.hydraulics.JointHydraulics`' generic
    cylinder, turning the shoulder's motor into a cylinder.
    """
    hyd = data.get("hydraulics") if isinstance(data, Mapping) else None
    if isinstance(hyd, Mapping):
        hyd = dict(hyd)
        for jt in JOINT_TYPES:
            given = hyd.get(jt)
            if isinstance(given, Mapping):          # anything else: from_dict names it (expected a table)
                hyd[jt] = {**dataclasses.asdict(default_joint_params(jt)), **given}
        data = {**data, "hydraulics": hyd}
    return from_dict(PlantConfig, data, prefix=prefix)

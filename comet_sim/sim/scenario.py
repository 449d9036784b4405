"""Walking scenarios: one validated dataclass, from TOML and/or CLI options.

The keys are the ``comet-sim walk`` options with underscores
(``supply_pressure``, ``terrain_amplitude``...). Units: SI, pressure in MPa,
speed in m/s, payload in kg, times in s. :func:`walk_config` merges a TOML
document's keys with command-line overrides and validates the result,
including the gait (an unreachable stride or speed is refused here, before
anything is simulated).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Mapping

from comet_sim.gaits.gait import GaitConfig

from comet_sim.base.config import ConfigError, field_range, from_dict, to_dict
from comet_sim.hydraulics import HydraulicsConfig, default_joint_params
from comet_sim.base.constants import CONTROL_PERIOD, JOINT_NAMES
from comet_sim.plants.config import PlantConfig, SensorConfig, steps_per_period

FAULT_KINDS = ("valve_stuck", "sensor_dropout", "pressure_drop")
#: Most physics steps (duration / timestep) a walk may take, as for the gyroscope.
MAX_PHYSICS_STEPS = 5e7


@dataclass
class Fault:
    """A fault injected at ``time`` [s].

    * ``valve_stuck``: valve of ``joint`` stuck at command ``value`` in [-1, 1];
    * ``sensor_dropout``: the pot of ``joint`` (or ``"all"``) holds its last value;
    * ``pressure_drop``: supply pressure drops to ``value`` MPa (every joint: ``joint`` stays ``"all"``).

    A fault acts from the first control tick at or after ``time``; one that
    would never act (``time`` beyond the run's last tick) or that names a field
    it would ignore (a ``joint`` on a pressure drop, a ``value`` on a sensor
    dropout) is refused (ConfigError naming the field). Faults at the same tick
    all act, in their order, and each is reported.
    """
    kind: str = field(default="pressure_drop", metadata=field_range(choices=FAULT_KINDS))
    time: float = field(default=0.0, metadata=field_range(0.0, None))
    joint: str = "all"
    value: float = 0.0

    def validate(self):
        if self.joint != "all" and self.joint not in JOINT_NAMES:
            raise ConfigError("joint", f"unknown joint {self.joint!r}; allowed: all or <leg>_<type>")
        if self.kind == "valve_stuck":
            if self.joint == "all":
                raise ConfigError("joint", "valve_stuck needs one joint name")
            if not -1.0 <= self.value <= 1.0:
                raise ConfigError("value", f"{self.value} is outside the allowed range [-1, 1]")
        if self.kind == "pressure_drop" and not 0.0 < self.value <= 35.0:
            raise ConfigError("value", f"{self.value} MPa is outside the allowed range (0, 35]")
        if self.kind == "pressure_drop" and self.joint != "all":      # a field the fault would ignore
            raise ConfigError("joint", f"{self.joint!r}: a pressure_drop acts on the supply of every joint; "
                                       f"leave joint out (or \"all\")")
        if self.kind == "sensor_dropout" and self.value != 0.0:
            raise ConfigError("value", f"{self.value:g}: a sensor_dropout holds the last reading and takes "
                                       f"no value; leave value out")


@dataclass
class WalkConfig:
    """One walking scenario (``comet-sim walk``)."""
    controller: str = "rafc"                 # alias or family@p (comet_sim.controllers.registry)
    lookahead: int | str | None = None        # 0..20 or "d"; None: the controller name's level
    duration: float = field(default=60.0, metadata=field_range(0.0, 7200.0, lo_open=True))
    speed: float = field(default=0.0833, metadata=field_range(0.0, 1.0))
    direction: str = field(default="forward", metadata=field_range(choices=("forward", "backward")))
    gait: str = field(default="tetrapod", metadata=field_range(choices=("tetrapod", "wave", "tripod")))
    yaw_rate: float = field(default=0.0, metadata=field_range(-0.2, 0.2))
    cycle_time: float | None = field(default=None, metadata=field_range(0.5, 60.0))
    stride: float | None = field(default=None, metadata=field_range(0.0, 2.0))
    step_height: float = field(default=0.10, metadata=field_range(0.0, 0.5))
    terrain: str = field(default="flat", metadata=field_range(choices=("flat", "rough")))
    terrain_amplitude: float = field(default=0.03, metadata=field_range(0.0, 0.2))
    friction: float = field(default=0.8, metadata=field_range(0.05, 2.0))
    payload: float = field(default=0.0, metadata=field_range(0.0, 600.0))
    supply_pressure: float = field(default=14.0, metadata=field_range(0.0, 35.0, lo_open=True))
    dead_zone: float = field(default=0.10, metadata=field_range(0.0, 1.0, hi_open=True))
    delay_scale: float = field(default=1.0, metadata=field_range(0.0, 5.0))
    lag_scale: float = field(default=1.0, metadata=field_range(0.1, 5.0))
    timestep: float = field(default=0.002, metadata=field_range(1e-5, 0.02))
    seed: int = 0
    sensor_noise: bool = False
    fall_angle_deg: float = field(default=20.0, metadata=field_range(1.0, 90.0))
    fall_drop_m: float = field(default=0.15, metadata=field_range(0.01, 1.0))
    faults: list[Fault] = field(default_factory=list)
    controller_params: dict = field(default_factory=dict)

    def validate(self):
        from comet_sim.controllers.registry import resolve_controller
        resolve_controller(self.controller, self.lookahead)   # unknown names/look-aheads: ConfigError
        for i, f in enumerate(self.faults):
            if isinstance(f, Mapping):
                self.faults[i] = from_dict(Fault, f, prefix=f"faults[{i}]")
        steps_per_period(self.timestep)     # checked here, before anything is simulated
        steps = self.duration / self.timestep
        if steps > MAX_PHYSICS_STEPS:
            raise ConfigError("timestep", f"duration/timestep = {steps:.3g} physics steps is too many "
                                          f"(max {MAX_PHYSICS_STEPS:.0e})")
        ticks = int(math.floor(self.duration / CONTROL_PERIOD + 1e-9))     # control ticks, t = k * period
        last = (ticks - 1) * CONTROL_PERIOD
        for i, f in enumerate(self.faults):      # a fault acts from the first tick at or after its time
            if ticks >= 1 and f.time > last + 1e-9:
                raise ConfigError(f"faults[{i}].time", f"{f.time:g} s never fires: the last control tick of "
                                                       f"this {self.duration:g} s run is at t = {last:g} s")
        if self.controller_params:      # checked here, before anything is simulated or written
            from comet_sim.controllers.registry import params_from_table
            try:
                params_from_table(self.controller, self.controller_params, self.lookahead)
            except ConfigError as e:
                sub = e.field.split(".", 1)[1] if e.field.startswith(f"{self.controller}.") else e.field
                raise ConfigError(f"controller_params.{sub}" if sub else "controller_params",
                                  str(e).split(": ", 1)[-1]) from None
        self.gait_config()  # reachability of stride, speed, step height

    def gait_config(self) -> GaitConfig:
        """The gait of this scenario (validated: unreachable strides raise ConfigError)."""
        kw: dict[str, Any] = {"gait": self.gait, "speed": self.speed, "direction": self.direction,
                              "step_height": self.step_height, "yaw_rate": self.yaw_rate}
        if self.cycle_time is not None:
            kw["cycle_time"] = self.cycle_time
        if self.stride is not None:
            kw["stride"] = self.stride
        return from_dict(GaitConfig, kw)

    def plant_config(self) -> PlantConfig:
        """The plant of this scenario."""
        joints = {}
        for jt in ("shoulder", "thigh", "shank"):
            p = default_joint_params(jt)
            joints[jt] = dataclasses.replace(p, delay_s=p.delay_s * self.delay_scale,
                                             lag_s=p.lag_s * self.lag_scale)
        hyd = HydraulicsConfig(supply_pressure_mpa=self.supply_pressure, dead_zone=self.dead_zone, **joints)
        sensors = SensorConfig(shoulder_noise_rad=2e-4, cylinder_noise_m=1e-4) if self.sensor_noise else SensorConfig()
        return PlantConfig(hydraulics=hyd, sensors=sensors, friction=self.friction, payload_kg=self.payload,
                           timestep=self.timestep, terrain=self.terrain,
                           terrain_amplitude=self.terrain_amplitude, terrain_half_m=self.terrain_half_m(),
                           seed=self.seed)

    def terrain_half_m(self) -> float:
        """Half-size of the rough heightfield [m]: 12 m, or enough for the walk to stay on it
        (1.5 x the commanded travel, for walks that outpace their command, plus 4 m for the body
        and legs), in whole metres."""
        need = 1.5 * self.speed * self.duration + 4.0
        return 12.0 if need <= 12.0 else float(min(math.ceil(need), 200.0))

    def controller_spec(self):
        """The resolved controller (:class:`comet_sim.controllers.registry.ControllerSpec`)."""
        from comet_sim.controllers.registry import resolve_controller
        return resolve_controller(self.controller, self.lookahead)

    def to_dict(self) -> dict:
        return to_dict(self)


def walk_config(data: Mapping[str, Any] | None = None, **overrides) -> WalkConfig:
    """Validated :class:`WalkConfig` from a mapping (e.g. TOML) plus overrides (None = not given)."""
    merged = dict(data or {})
    merged.update({k: v for k, v in overrides.items() if v is not None})
    return from_dict(WalkConfig, merged)

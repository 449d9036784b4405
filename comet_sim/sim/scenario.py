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

from comet_sim.base.config import (ConfigError, check_value, copy_field, field_range, from_dict, to_dict,
                                   relabel, tree_to_flat, validate_fields)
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
    * ``sensor_dropout``: the pot of ``joint`` (or ``"all"``) holds its last value (no ``value``);
    * ``pressure_drop``: supply pressure drops to ``value`` MPa (every joint: ``joint`` stays ``"all"``).

    ``value`` has no default: a stuck valve and a pressure drop need one.

    A fault acts from the first control tick at or after ``time``; one that
    would never act (``time`` beyond the run's last tick) or that names a field
    it would ignore (a ``joint`` on a pressure drop, a ``value`` on a sensor
    dropout) is refused (ConfigError naming the field). Faults at the same tick
    all act, in their order, and each is reported.
    """
    kind: str = field(default="pressure_drop", metadata=field_range(choices=FAULT_KINDS))
    time: float = field(default=0.0, metadata=field_range(0.0, None))
    joint: str = "all"
    value: float | None = field(default=None, metadata={
        "help": "a valve_stuck's valve command, a pressure_drop's supply pressure [MPa]; none for a sensor_dropout",
        "allowed": "[-1, 1] for valve_stuck, (0, 35] MPa for pressure_drop"})

    def validate(self):
        if self.kind in ("valve_stuck", "pressure_drop") and self.value is None:
            what = "the valve command it sticks at, in [-1, 1]" if self.kind == "valve_stuck" else \
                "the supply pressure after the drop [MPa], in (0, 35]"
            raise ConfigError("value", f"a {self.kind} needs a value: {what}")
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
        if self.kind == "sensor_dropout" and self.value is not None:
            raise ConfigError("value", f"{self.value:g}: a sensor_dropout holds the last reading and takes "
                                       f"no value; leave value out")


@dataclass
class WalkConfig:
    """One walking scenario (``comet-sim walk``): a tree of TOML tables with flat aliases.

    In TOML the fields sit in the tables ``[controller]``, ``[gait]``, ``[plant]``,
    ``[terrain]``, ``[termination]`` and ``[[faults]]`` (``duration`` and ``seed`` at the
    top): ``[gait] speed = 0.1``. Each field's flat name (``speed = 0.1``, the Python
    attribute and the ``--speed`` option) is an alias that keeps working. The gait's
    and the plant's fields take their ranges from :class:`~comet_sim.gaits.gait.GaitConfig`,
    :class:`~comet_sim.plants.config.PlantConfig` and
    :class:`~comet_sim.hydraulics.HydraulicsConfig`, so each range is declared once.
    Constructing a WalkConfig validates it (:class:`ConfigError` names the field).
    """
    # [controller]
    controller: str = field(default="rafc", metadata=field_range(
        table="controller", key="name",
        help="family@look-ahead (pid, fuzzy-fixed, rafc, mbc; @0, @1, @d or @N) or an alias: pid (= pid@0), "
             "rafc (= rafc@1, the paper), rafc-preview (= rafc@d), fuzzy-fixed (= fuzzy-fixed@1), "
             "mbc (= mbc@d), rafc-nocomp"))
    lookahead: int | str | None = field(default=None, metadata=field_range(
        table="controller",
        help="reference look-ahead p: 0, 1, d or an integer 0..20 (default: the controller name's level)"))
    controller_params: dict = field(default_factory=dict, metadata=field_range(
        table="controller", key="params",
        help="a table overriding the controller's parameters (see the controller tables)"))
    # top level
    duration: float = field(default=60.0, metadata=field_range(CONTROL_PERIOD, 7200.0,
                                                               help="simulated time [s], in whole 0.06 s "
                                                                    "control periods (rounded down; at least "
                                                                    "one)"))
    seed: int = copy_field(PlantConfig, "seed")
    # [gait]: the gait's own fields and ranges (GaitConfig)
    gait: str = copy_field(GaitConfig, "gait", table="gait", key="pattern", help="gait pattern")
    speed: float = copy_field(GaitConfig, "speed", table="gait",
                              help="walking speed [m/s] (0.0833: the paper's 300 m/h, rounded)")
    direction: str = copy_field(GaitConfig, "direction", table="gait", help="walking direction")
    yaw_rate: float = copy_field(GaitConfig, "yaw_rate", table="gait", help="turning rate [rad/s]")
    cycle_time: float | None = copy_field(GaitConfig, "cycle_time", table="gait",
                                          help="gait cycle time [s] (default: stride / speed where a stride is given, else 6)")
    stride: float | None = copy_field(GaitConfig, "stride", table="gait",
                                      help="body advance per gait cycle [m] (default: speed x cycle time; "
                                           "the legs reach at most 1.6-1.9 m, by gait and speed: an unreachable "
                                           "stride is refused with the range that is reached)")
    step_height: float = copy_field(GaitConfig, "step_height", table="gait", help="swing height [m]")
    duty_factor: float | None = copy_field(GaitConfig, "duty_factor", table="gait",
                                           help="fraction of the cycle a leg is in stance (default: the gait's)")
    start_ramp: float = copy_field(GaitConfig, "start_ramp", table="gait",
                                   help="time over which the speed ramps up from standing [s]")
    stop_ramp: float = copy_field(GaitConfig, "stop_ramp", table="gait",
                                  help="time over which the speed ramps down to standing [s]")
    max_joint_rate: float | None = copy_field(GaitConfig, "max_joint_rate", table="gait",
                                              help="refuse gaits whose peak joint rate exceeds this [rad/s]")
    # [plant]: the plant's own ranges (PlantConfig, HydraulicsConfig)
    friction: float = copy_field(PlantConfig, "friction", table="plant", help="foot-ground friction coefficient")
    payload: float = copy_field(PlantConfig, "payload_kg", table="plant", help="payload on the chassis [kg]")
    noslip_iterations: int = copy_field(PlantConfig, "noslip_iterations", table="plant",
                                        help="MuJoCo noslip iterations: 0 keeps the soft friction, whose feet "
                                             "creep under a steady sideways load (0.29 m/min standing on a "
                                             "20 deg incline); 5 stops the creep at about a third more time "
                                             "per step")
    solver: str = copy_field(PlantConfig, "solver", table="plant",
                             help="constraint solver: default (MuJoCo's tolerance 1e-8), or fast (sparse "
                                  "Jacobian, tolerance 1e-4: about 1.2x the physics steps per second; "
                                  "every trajectory differs, and pid's walk rolls less)")
    supply_pressure: float = copy_field(HydraulicsConfig, "supply_pressure_mpa", table="plant",
                                        help="hydraulic supply pressure [MPa]")
    dead_zone: float = copy_field(HydraulicsConfig, "dead_zone", table="plant",
                                  help="valve dead zone, fraction of the command")
    delay_scale: float = field(default=1.0, metadata=field_range(
        0.0, 5.0, table="plant", help="scale of every valve's transport delay (1 = nominal)"))
    lag_scale: float = field(default=1.0, metadata=field_range(
        0.1, 5.0, table="plant", help="scale of every valve's first-order lag (1 = nominal)"))
    timestep: float = copy_field(PlantConfig, "timestep", table="plant",
                                 help="physics timestep [s]; a whole number of steps per 0.06 s control period "
                                      "(longer steps than 0.002 s let the body chatter on its contacts)")
    sensor_noise: bool = field(default=False, metadata=field_range(
        table="plant", help="add the nominal sensor noise (pots 2e-4 rad, cylinders 1e-4 m)"))
    # [terrain]
    terrain: str = copy_field(PlantConfig, "terrain", table="terrain", key="kind", help="terrain type")
    terrain_amplitude: float = copy_field(PlantConfig, "terrain_amplitude", table="terrain", key="amplitude",
                                          help="rough terrain amplitude [m]")
    # ---- shaped terrain, footholds, posture (comet_sim.plants.terrain, comet_sim.sim.terrain_task);
    # the terrain's ranges are PlantConfig's
    terrain_scale: float | None = copy_field(
        PlantConfig, "terrain_scale", table="terrain", key="scale",
        help="horizontal scale of a fractal rough field [m] (default: the smooth benchmark field)")
    terrain_direction: str = copy_field(PlantConfig, "terrain_direction", table="terrain", key="direction",
                                        help="slope or stairs going up or down")
    terrain_run_in: float = copy_field(PlantConfig, "terrain_run_in", table="terrain", key="run_in",
                                       help="flat run-in from the start to where the feature begins [m]")
    terrain_length: float = copy_field(PlantConfig, "terrain_length", table="terrain", key="length",
                                       help="length of the feature along the walk [m] (ramp, stairs, obstacles)")
    slope_deg: float = copy_field(PlantConfig, "slope_deg", table="terrain",
                                  help="ramp angle [deg] (the joint ranges bound it: see the error's range)")
    slope_blend_m: float = copy_field(PlantConfig, "slope_blend_m", table="terrain",
                                      help="length over which the ramp's angle changes at its foot and top [m]")
    step_rise: float = copy_field(PlantConfig, "step_rise", table="terrain",
                                  help="stair rise [m] (at most step_height)")
    step_run: float = copy_field(PlantConfig, "step_run", table="terrain", help="stair run [m]")
    obstacle_height: float = copy_field(PlantConfig, "obstacle_height", table="terrain",
                                        help="obstacle box height [m] (at most step_height)")
    obstacle_size: float = copy_field(PlantConfig, "obstacle_size", table="terrain", help="obstacle box side [m]")
    obstacle_density: float = copy_field(PlantConfig, "obstacle_density", table="terrain",
                                         help="obstacles per square metre [1/m^2]")
    foothold: str = field(default="auto", metadata=field_range(
        choices=("auto", "none", "blind", "map"), table="terrain",
        help="footholds: blind (touch-down search), map (the terrain's height map), none (the gait's "
             "heights); auto: blind on shaped terrain, none on flat ground and the smooth benchmark field"))
    posture: str = field(default="auto", metadata=field_range(
        choices=("auto", "none", "plane", "level"), table="terrain",
        help="body posture: plane (on the stance feet's plane), level (level from the IMU), none; "
             "auto: plane on shaped terrain, none on flat ground and the smooth benchmark field"))
    heading_hold: str = field(default="auto", metadata=field_range(
        choices=("auto", "on", "off"), table="gait",
        help="yaw loop from the IMU that keeps a straight walk straight; off: the paper's open loop; "
             "auto: on on shaped terrain, off on flat ground and the smooth benchmark field"))
    speed_hold: str = field(default="auto", metadata=field_range(
        choices=("auto", "on", "off"), table="gait",
        help="travel loop from leg odometry: while the body's travel (the stance feet's motion seen by "
             "the joint sensors) lags the commanded travel, the stance strokes lengthen; it never slows "
             "the gait and stays off for a gait that turns in place; off: the planned strokes; auto: on on "
             "shaped terrain, off on flat ground and the smooth benchmark field"))
    speed_hold_kp: float = field(default=0.3, metadata=field_range(
        0.0, 2.0, table="gait", help="speed hold gain: extra stroke speed per metre of travel lag [1/s]"))
    speed_hold_max: float = field(default=0.03, metadata=field_range(
        0.0, 0.1, table="gait", help="largest extra stroke speed of the speed hold [m/s]"))
    heading_kp: float = field(default=0.15, metadata=field_range(
        0.0, 2.0, table="gait", help="heading hold proportional gain [1/s]"))
    heading_ki: float = field(default=0.005, metadata=field_range(
        0.0, 1.0, table="gait", help="heading hold integral gain [1/s^2]"))
    heading_max_rate: float = field(default=0.02, metadata=field_range(
        0.0, 0.2, table="gait", help="largest yaw-rate correction of the heading hold [rad/s]"))
    swing_profile: str = copy_field(GaitConfig, "swing_profile", table="gait",
                                    help="horizontal swing progress: cycloid, or trapezoid (trapezoidal "
                                         "speed with half-cosine ramps)")
    swing_ramp: float = copy_field(GaitConfig, "swing_ramp", table="gait",
                                   help="fraction of the swing in each ramp of the trapezoid profile")
    mirror_every: int | None = copy_field(
        GaitConfig, "mirror_every", default=None, table="gait",
        help="fire the mirror image of the swing sequence every other block of this many cycles "
             "(0: never), which cancels the sideways crab of the tetrapod's asymmetric order; "
             "default: 1 on a straight tetrapod walk with heading hold (0 where that gait is out of "
             "reach), else 0")
    # ---- end of the shaped-terrain block
    # [termination]
    fall_angle_deg: float = field(default=20.0, metadata=field_range(
        1.0, 90.0, table="termination", help="roll or pitch beyond which the run stops as fallen [deg]"))
    fall_drop_m: float = field(default=0.15, metadata=field_range(
        0.01, 1.0, table="termination",
        help="body sag below the standing height at which the run stops as fallen [m]"))
    # [[faults]]
    faults: list[Fault] = field(default_factory=list, metadata=field_range(
        help="faults injected during the run: an array of [[faults]] tables (kind, time, joint, value)"))

    #: ``__post_init__`` validates (from_dict does not repeat it).
    VALIDATES_ON_INIT = True

    def __post_init__(self):
        validate_fields(self)
        self.validate()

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
            from comet_sim.controllers.registry import make_controller
            try:        # the table over the defaults, and the controller's own checks on the result
                make_controller(self.controller, params=self.controller_params, lookahead=self.lookahead)
            except ConfigError as e:
                sub = e.field.split(".", 1)[1] if e.field.startswith(f"{self.controller}.") else e.field
                raise ConfigError(f"controller_params.{sub}" if sub else "controller_params",
                                  e.reason) from None
        gait = self.gait_config()  # reachability of stride, speed, step height
        from comet_sim.plants.terrain import check_terrain, gait_lifts
        # slope reach (with the gait's stance stroke), stair clearance, arena
        check_terrain(self._terrain_part(), self.step_height, stroke=gait.stroke,
                      lifts=gait_lifts(gait, plain_fallback=self.mirror_every is None))
        if self.foothold == "map":
            from comet_sim.plants.terrain import relief_missing
            flat = relief_missing(self._terrain_part())     # from the terrain that is built
            if flat:
                raise ConfigError("foothold", f"map needs a terrain to map: {flat}; allowed: auto, none, "
                                              "blind with a flat terrain, or map with terrain rough, slope, "
                                              "steps, obstacles or course that has relief")

    def gait_config(self) -> GaitConfig:
        """The gait of this scenario (validated: unreachable strides raise ConfigError)."""
        kw: dict[str, Any] = {name: getattr(self, name) for name in GAIT_FIELDS}
        kw = {k: v for k, v in kw.items() if v is not None}
        if self.mirror_every is None and self.heading_hold_on() and self.gait == "tetrapod" \
                and self.yaw_rate == 0:
            try:                    # the mirrored blocks by default where the hold keeps a line
                return from_dict(GaitConfig, {**kw, "mirror_every": 1})
            except ConfigError:     # out of reach with them: the plain gait (or its own error)
                pass
        return from_dict(GaitConfig, kw)

    def terrain_adaptive(self) -> bool:
        """True on the terrains the walk adapts to: everything but flat ground and the benchmark's
        smooth ``rough`` field (no ``terrain_scale``): :func:`comet_sim.plants.terrain.is_shaped`."""
        from comet_sim.plants.terrain import is_shaped
        return is_shaped(self.terrain, self.terrain_scale)

    def speed_hold_on(self) -> bool:
        """Whether the speed hold runs: ``on``, or ``auto`` on an adaptive terrain."""
        return self.speed_hold == "on" or (self.speed_hold == "auto" and self.terrain_adaptive())

    def heading_hold_on(self) -> bool:
        """Whether the heading hold runs: ``on``, or ``auto`` on an adaptive terrain."""
        return self.heading_hold == "on" or (self.heading_hold == "auto" and self.terrain_adaptive())

    def plant_config(self) -> PlantConfig:
        """The plant of this scenario."""
        joints = {}
        for jt in ("shoulder", "thigh", "shank"):
            p = default_joint_params(jt)
            joints[jt] = dataclasses.replace(p, delay_s=p.delay_s * self.delay_scale,
                                             lag_s=p.lag_s * self.lag_scale)
        hyd = HydraulicsConfig(supply_pressure_mpa=self.supply_pressure, dead_zone=self.dead_zone, **joints)
        sensors = SensorConfig(shoulder_noise_rad=2e-4, cylinder_noise_m=1e-4) if self.sensor_noise else SensorConfig()
        return dataclasses.replace(self._terrain_part(), hydraulics=hyd, sensors=sensors, friction=self.friction,
                                   payload_kg=self.payload, timestep=self.timestep,
                                   noslip_iterations=self.noslip_iterations, solver=self.solver)

    def _terrain_part(self) -> PlantConfig:
        """The terrain keys as a PlantConfig (what the terrain generator and its checks read); the
        feature lies along the walk (behind the robot for a backward walk)."""
        return PlantConfig(terrain=self.terrain, terrain_amplitude=self.terrain_amplitude,
                           terrain_half_m=self.terrain_half_m(), seed=self.seed,
                           terrain_behind=self.direction == "backward",
                           **{k: getattr(self, k) for k in TERRAIN_FIELDS})

    def terrain_half_m(self) -> float:
        """Half-size of the arena and its heightfield [m]: 12 m, or enough for the walk to stay on it
        (1.5 x the commanded travel, for walks that outpace their command, plus 4 m for the body
        and legs) and for the terrain's feature (its end plus 5 m), in whole metres, at most 200."""
        need = 1.5 * self.speed * self.duration + 4.0
        if self.terrain in ("slope", "steps", "obstacles", "course"):
            from comet_sim.plants.terrain import terrain_extent
            need = max(need, terrain_extent(self) + 5.0)
        return 12.0 if need <= 12.0 else float(min(math.ceil(need), 200.0))

    def controller_spec(self):
        """The resolved controller (:class:`comet_sim.controllers.registry.ControllerSpec`)."""
        from comet_sim.controllers.registry import resolve_controller
        return resolve_controller(self.controller, self.lookahead)

    def to_dict(self) -> dict:
        return to_dict(self)


#: The WalkConfig fields that are the gait's (GaitConfig's names), in the [gait] table.
GAIT_FIELDS = ("gait", "speed", "direction", "yaw_rate", "cycle_time", "stride", "step_height",
               "duty_factor", "start_ramp", "stop_ramp", "max_joint_rate", "swing_profile", "swing_ramp",
               "mirror_every")
#: The WalkConfig fields that are the terrain generator's (PlantConfig's names), beside terrain and amplitude.
TERRAIN_FIELDS = ("terrain_scale", "terrain_direction", "terrain_run_in", "terrain_length", "slope_deg",
                  "slope_blend_m", "step_rise", "step_run", "obstacle_height", "obstacle_size", "obstacle_density")


def walk_config(data: Mapping[str, Any] | None = None, **overrides) -> WalkConfig:
    """Validated :class:`WalkConfig` from a mapping (a TOML tree, or flat keys) plus flat
    overrides (None = not given; the command-line options)."""
    origin: dict[str, str] = {}
    merged = tree_to_flat(WalkConfig, data or {}, origin)
    given = {k: v for k, v in overrides.items() if v is not None}
    for k in [k for k in merged if k in given]:     # a value the file gives and an option replaces is still checked
        check_value(WalkConfig, k, merged[k], origin.get(k, k))
        if k == "controller":
            from comet_sim.controllers.registry import resolve_controller
            try:
                resolve_controller(merged[k])
            except ConfigError as e:
                raise ConfigError(origin.get(k, k), e.reason) from None
    merged.update(given)
    for k in given:
        origin.pop(k, None)                    # an option names itself
    try:
        return from_dict(WalkConfig, merged)
    except ConfigError as e:
        raise relabel(e, origin) from None


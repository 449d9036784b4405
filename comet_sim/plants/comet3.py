"""COMET-III runtime: load the model, named access, valves, sensors, one control period per call.

:class:`Comet3` wraps an ``mjModel``/``mjData`` pair of ``models/comet3/scene.xml``
with the scenario applied (supply pressure, dead zone, friction, payload,
terrain, timestep). Its control-rate API is all the closed loop needs:

* :meth:`Comet3.write_valves` - valve commands u (18,) in [-1, 1] with the
  dead zone applied, written once per control period (zero-order hold);
* :meth:`Comet3.step_period` - :func:`step_period`, two ``mujoco.mj_step`` calls
  over the whole control period (the sensors evaluated on its last step only);
  MuJoCo runs the delay, the lag, the flow law and the force cap natively, so no
  Python runs per physics step;
* :meth:`Comet3.sensors` - rotary pots (shoulder angle, rad), linear pots
  (cylinder lengths, m), IMU (orientation quaternion wxyz, angular rate,
  acceleration) and foot contact forces, with optional noise and
  quantisation (off by default).

Joint order everywhere is ``JOINT_NAMES``: L1 L2 L3 R1 R2 R3 x shoulder,
thigh, shank (index ``3 * leg + type``).
"""
from __future__ import annotations

import copy
import dataclasses
import math
from collections import OrderedDict
from collections.abc import Mapping
from typing import Any

import mujoco
import numpy as np

from comet_sim import models
from comet_sim.gaits.geometry import LegGeometry, leg_geometry, joint_to_sensor, sensor_to_joint

from comet_sim import hydraulics
from comet_sim.controllers.heading import rpy_from_quat
from comet_sim.base.config import as_config
from comet_sim.base.constants import CONTROL_PERIOD, JOINT_NAMES, JOINT_TYPE_INDEX, JOINT_TYPES, LEGS
from comet_sim.plants.config import PlantConfig, plant_from_dict, steps_per_period
from comet_sim.plants.terrain import Terrain, is_shaped, legacy_rough_heights, make_terrain

_SENSORS_OFF = int(mujoco.mjtDisableBit.mjDSBL_SENSOR)


def step_period(m: mujoco.MjModel, d: mujoco.MjData, nstep: int) -> None:
    """Advance ``nstep`` physics steps (one control period) with the sensors evaluated on the last only.

    The readings are taken once per period, at its end, so the sensor stage of the first
    ``nstep - 1`` steps is skipped (``mjDSBL_SENSOR`` set on ``m`` for them and restored).
    Sensors feed nothing back into the dynamics, so the state, ``sensordata`` and every
    other array are bit-identical to ``mj_step(m, d, nstep)``; the period is about 4 % cheaper.
    A model with a delayed sensor (its history is filled every step) is stepped plainly.
    """
    flags = m.opt.disableflags
    if nstep < 2 or flags & _SENSORS_OFF or (m.nsensor and m.sensor_delay.any()):
        mujoco.mj_step(m, d, nstep)
        return
    m.opt.disableflags = flags | _SENSORS_OFF
    try:
        mujoco.mj_step(m, d, nstep - 1)
    finally:
        m.opt.disableflags = flags
    mujoco.mj_step(m, d, 1)


def _add_terrain(spec, cfg: PlantConfig, terrain: Terrain) -> None:
    """Put the terrain into the scene: a heightfield replacing the floor plane, and/or static boxes."""
    floor = spec.geom("floor")
    if terrain.hfield is not None and terrain.legacy:
        a = cfg.terrain_amplitude            # the benchmark's field, exactly as it has always been built
        half = terrain.half
        n = len(terrain.hfield[0])
        h = legacy_rough_heights(n, a, cfg.seed)
        hf = spec.add_hfield(name="terrain", size=[half, half, 2 * a, 0.1], nrow=n, ncol=n)
        hf.userdata = list(((h + a) / (2 * a)).ravel())
        floor.type = mujoco.mjtGeom.mjGEOM_HFIELD
        floor.hfieldname = "terrain"
        floor.pos = [0, 0, -a]
    elif terrain.hfield is not None:
        xs, ys, z = terrain.hfield
        lo, span = float(z.min()), max(float(z.max() - z.min()), 1e-3)
        hf = spec.add_hfield(name="terrain", size=[float(xs[-1]), float(ys[-1]), span, 0.1],
                             nrow=len(ys), ncol=len(xs))
        hf.userdata = list(((z - lo) / span).ravel())
        floor.type = mujoco.mjtGeom.mjGEOM_HFIELD
        floor.hfieldname = "terrain"
        floor.pos = [0, 0, lo]
    if terrain.boxes:
        # The leg links do not touch the ground plane or heightfield (only feet and chassis do),
        # but they must not pass through steps and obstacles: links and boxes share the bit
        # LINK_BOX_BIT, which nothing else has, so only link-box contacts are added.
        for g in spec.geoms:
            if g.classname.name == "link":
                g.conaffinity = LINK_BOX_BIT
    for i, b in enumerate(terrain.boxes):
        embed = 0.05                                    # reaches below the floor: no gap at its foot
        spec.worldbody.add_geom(
            name=f"terrain_box_{i}", type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[(b.x1 - b.x0) / 2, (b.y1 - b.y0) / 2, (b.top + embed) / 2],
            pos=[(b.x0 + b.x1) / 2, (b.y0 + b.y1) / 2, (b.top - embed) / 2],
            contype=floor.contype | LINK_BOX_BIT, conaffinity=floor.conaffinity, friction=floor.friction,
            rgba=[0.45, 0.47, 0.52, 1])


#: The collision bit that only the leg links (conaffinity) and terrain boxes (contype) carry.
LINK_BOX_BIT = 4


#: (compiled model, its terrain) by structure (see :func:`_structure_key`), most recent last; each
#: caller gets its own copy of the model, so the runtime parameters it writes never reach another
#: scenario (the terrain is read-only and shared).
_MODELS: OrderedDict = OrderedDict()
_MODELS_KEPT = 8


#: (Jacobian, tolerance) that PlantConfig.solver = "fast" sets: the sparse Jacobian and tolerance
#: 1e-4 (docs/performance.md, round 5); "default" keeps what comet3.xml compiles to
FAST_SOLVER = (int(mujoco.mjtJacobian.mjJAC_SPARSE), 1e-4)


def _structure_key(cfg: PlantConfig) -> str:
    """What the compiled model depends on: everything in the plant configuration except what
    :class:`Comet3` writes into the compiled model afterwards (friction, supply pressure, dead
    zone, gains, damping, caps, lags, sensor noise, noslip iterations, solver), plus the valves' delays
    (their buffers)."""
    d = dataclasses.asdict(cfg)
    for k in ("hydraulics", "sensors", "friction", "noslip_iterations", "solver"):
        d.pop(k, None)
    d["delays"] = [cfg.hydraulics.joint(jt).delay_s for jt in JOINT_TYPES]
    if cfg.terrain == "flat":
        d.pop("seed", None)                      # the seed only shapes terrain
    if not is_shaped(cfg.terrain, cfg.terrain_scale):
        d.pop("terrain_behind", None)            # symmetric: never mirrored (make_terrain)
    return repr(sorted(d.items()))


def model_key(cfg: PlantConfig) -> str:
    """What the configured model (compiled, then written by :class:`Comet3`) depends on: its
    structure (:func:`_structure_key`) and the valves' and the feet's parameters. Scenarios with
    the same key run on models with the same arrays (sensor noise, noslip and the solver aside),
    as a device backend's worlds of one plant must."""
    return _structure_key(cfg) + repr((cfg.hydraulics, cfg.friction))


def build_model(cfg: PlantConfig, terrain: Terrain | None = None) -> mujoco.MjModel:
    """The compiled scene with the scenario's timestep, payload and terrain (``terrain``: the
    generated :class:`~comet_sim.plants.terrain.Terrain`, compiled as given; default: made from
    ``cfg``, deterministically).

    Models of the same structure are compiled once per process and copied (``copy.copy`` of an
    ``MjModel`` is a deep copy): the copy is identical to a fresh compile."""
    if terrain is not None:                      # a terrain of the caller's own: compiled as given
        return _compile(cfg, terrain)
    return _model_and_terrain(cfg)[0]


def _model_and_terrain(cfg: PlantConfig) -> tuple[mujoco.MjModel, Terrain]:
    """A copy of the cached model of ``cfg``'s structure (compiled on a miss) and its terrain."""
    key = _structure_key(cfg)
    hit = _MODELS.get(key)
    if hit is None:
        terrain = make_terrain(cfg)
        hit = _MODELS[key] = (_compile(cfg, terrain), terrain)
        while len(_MODELS) > _MODELS_KEPT:
            _MODELS.popitem(last=False)
    else:
        _MODELS.move_to_end(key)
    return copy.copy(hit[0]), hit[1]


def _compile(cfg: PlantConfig, terrain: Terrain) -> mujoco.MjModel:
    spec = mujoco.MjSpec.from_file(str(models.path("comet3/scene.xml")))
    spec.option.timestep = cfg.timestep
    if cfg.payload_kg > 0:
        body = spec.body("chassis").add_body(name="payload", pos=[0, 0, 0.24])
        body.add_geom(name="payload", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.6, 0.35, 0.08],
                      mass=cfg.payload_kg, contype=0, conaffinity=0, group=2, rgba=[0.3, 0.3, 0.3, 1])
    _add_terrain(spec, cfg, terrain)
    # delay buffers sized for this timestep; gains, damping, caps and friction
    # are written into the compiled model by Comet3.set_supply_pressure
    for a in spec.actuators:
        p = cfg.hydraulics.joint(a.name.split("_")[1])
        a.delay = p.delay_s
        a.nsample = int(np.ceil(p.delay_s / cfg.timestep)) + 2
    return spec.compile()


class Comet3:
    """The robot in its scene, stepped one control period at a time."""

    def __init__(self, cfg: PlantConfig | Mapping[str, Any] | None = None, control_period: float = CONTROL_PERIOD):
        self.cfg = PlantConfig() if cfg is None else as_config(PlantConfig, cfg, build=plant_from_dict)
        self.m, self.terrain = _model_and_terrain(self.cfg)
        self.d = mujoco.MjData(self.m)
        self.geom: LegGeometry = leg_geometry()
        self.control_period = control_period
        self.nstep = steps_per_period(float(self.m.opt.timestep), control_period)
        m = self.m
        jid = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n) for n in JOINT_NAMES]
        self.qadr = np.array([m.jnt_qposadr[j] for j in jid])
        self.dofadr = np.array([m.jnt_dofadr[j] for j in jid])
        self.act_id = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, n) for n in JOINT_NAMES])
        self.chassis_id = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "chassis")
        self.foot_site = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"{l}_foot") for l in LEGS])
        self.chassis_geom = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "chassis_box")
        self.floor_geom = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "floor")
        sadr = lambda name: m.sensor_adr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, name)]
        pots = [f"{n}_pot" for n in JOINT_NAMES]
        self._pot_adr = np.array([sadr(n) for n in pots])
        self._touch_adr = np.array([sadr(f"{l}_touch") for l in LEGS])
        self._quat_adr, self._gyro_adr, self._acc_adr = sadr("imu_quat"), sadr("imu_gyro"), sadr("imu_acc")
        self._warning_number = self.d.warning.number     # a view into mjData, cheap to poll
        self.rng = np.random.default_rng(self.cfg.seed)
        c = self.cfg.sensors
        noise = np.where(JOINT_TYPE_INDEX == 0, c.shoulder_noise_rad, c.cylinder_noise_m)
        quant = np.where(JOINT_TYPE_INDEX == 0, c.shoulder_quant_rad, c.cylinder_quant_m)
        self._noise = noise if np.any(noise > 0) else None
        self._quant = quant if np.any(quant > 0) else None
        self.supply_pressure_mpa = self.cfg.hydraulics.supply_pressure_mpa
        self.set_supply_pressure(self.supply_pressure_mpa)
        m.geom_friction[:, 0] = self.cfg.friction
        m.opt.noslip_iterations = int(self.cfg.noslip_iterations)
        if self.cfg.solver == "fast":
            m.opt.jacobian, m.opt.tolerance = FAST_SOLVER
        self.reset()

    # ------------------------------------------------------------ hydraulics
    def set_supply_pressure(self, mpa: float) -> None:
        """Rewrite gain, damping and force caps of all 18 actuators for a supply pressure [MPa]."""
        hyd = self.cfg.hydraulics
        for i, a in enumerate(self.act_id):
            jt = JOINT_TYPES[JOINT_TYPE_INDEX[i]]
            p = hydraulics.actuator_parameters(hyd.joint(jt), mpa * 1e6, self.m.opt.timestep)
            self.m.actuator_gainprm[a, 0] = p["gain"]
            self.m.actuator_biasprm[a, :3] = (0.0, 0.0, -p["damping"])
            self.m.actuator_forcerange[a] = p["forcerange"]
            self.m.actuator_forcelimited[a] = 1
            self.m.actuator_dynprm[a, 0] = p["tau"]
        self.supply_pressure_mpa = mpa

    @property
    def dead_zone(self) -> float:
        return self.cfg.hydraulics.dead_zone

    def write_valves(self, u: np.ndarray) -> np.ndarray:
        """Apply the dead zone to u (18,) and write the valve openings; returns them."""
        u = np.asarray(u, dtype=float)
        if u.shape != (18,) or not math.isfinite(float(u.sum())):
            raise ValueError(f"valve command must be 18 finite values, got {u!r}")
        v = hydraulics.dead_zone(u, self.dead_zone)
        self.d.ctrl[self.act_id] = v
        return v

    def step_period(self) -> None:
        """Advance one control period (:func:`step_period`)."""
        step_period(self.m, self.d, self.nstep)

    # ------------------------------------------------------------ state
    def reset(self, q: np.ndarray | None = None, height: float | None = None) -> None:
        """Standing keyframe, optionally with other joint angles (6,3) or (18,) and chassis height."""
        mujoco.mj_resetDataKeyframe(self.m, self.d, 0)
        if q is not None:
            self.d.qpos[self.qadr] = np.asarray(q, float).ravel()
        if height is not None:
            self.d.qpos[2] = height
        if self.terrain.legacy:
            self.d.qpos[2] += self.cfg.terrain_amplitude
        else:
            self.d.qpos[2] += self.terrain.start_height
        mujoco.mj_forward(self.m, self.d)

    @property
    def time(self) -> float:
        return float(self.d.time)

    def joint_angles(self) -> np.ndarray:
        """True joint angles (18,) [rad]."""
        return self.d.qpos[self.qadr].copy()

    def joint_velocities(self) -> np.ndarray:
        return self.d.qvel[self.dofadr].copy()

    def actuator_forces(self) -> np.ndarray:
        """Cylinder forces [N] / motor torques [N m] (18,)."""
        return self.d.actuator_force[self.act_id].copy()

    def sensors(self) -> dict:
        """Sensor readings: ``y`` (18,) pots in sensor units, ``quat``, ``gyro``, ``acc``, ``foot_force`` (6,)."""
        s, c = self.d.sensordata, self.cfg.sensors
        y = s[self._pot_adr]
        if self._noise is not None:
            y = y + self._noise * self.rng.standard_normal(18)
        if self._quant is not None:
            q = self._quant
            y = np.where(q > 0, np.round(y / np.where(q > 0, q, 1)) * q, y)
        gyro = s[self._gyro_adr:self._gyro_adr + 3].copy()
        if c.gyro_noise_rad_s > 0:
            gyro = gyro + c.gyro_noise_rad_s * self.rng.standard_normal(3)
        return {"y": y, "quat": s[self._quat_adr:self._quat_adr + 4].copy(), "gyro": gyro,
                "acc": s[self._acc_adr:self._acc_adr + 3].copy(), "foot_force": s[self._touch_adr].copy()}

    def to_sensor(self, q) -> np.ndarray:
        """Joint angles -> sensor units (exact map of :mod:`comet_sim.gaits.geometry`)."""
        return joint_to_sensor(q, self.geom)

    def to_joint(self, y) -> np.ndarray:
        """Sensor units -> joint angles."""
        return sensor_to_joint(y, self.geom)

    def chassis_pos(self) -> np.ndarray:
        return self.d.xpos[self.chassis_id].copy()

    def chassis_quat(self) -> np.ndarray:
        """Chassis orientation quaternion, wxyz (MuJoCo order)."""
        return self.d.xquat[self.chassis_id].copy()

    def roll_pitch_yaw(self) -> np.ndarray:
        """Body roll, pitch, yaw [rad] (ZYX Euler angles of the chassis)."""
        return np.array(rpy_from_quat(self.d.xquat[self.chassis_id].tolist()))

    def foot_positions(self, frame: str = "world") -> np.ndarray:
        """Foot-tip sites (6, 3), in the world or the chassis frame."""
        p = self.d.site_xpos[self.foot_site].copy()
        if frame == "chassis":
            R = self.d.xmat[self.chassis_id].reshape(3, 3)
            p = (p - self.d.xpos[self.chassis_id]) @ R
        return p

    def chassis_touches_ground(self) -> bool:
        """True if any contact pairs the chassis box with the floor."""
        # the chassis box collides with the floor only (contype/conaffinity), so any
        # contact that involves it is a ground contact
        return self.d.ncon > 0 and bool((self.d.contact.geom == self.chassis_geom).any())

    def chassis_ground_bound(self) -> tuple[np.ndarray, float]:
        """``(half, top)``: the chassis box's half sizes (3,) [m], and the highest point [m] of
        anything it can collide with (static geoms only), plus both geoms' contact margins.

        MuJoCo makes a contact only where two geoms come closer than their margin, so while
        the box's lowest corner, ``z - sum_j |R_zj| half_j`` (R its world rotation), stays above
        ``top``, :meth:`chassis_touches_ground` is False: the batch screens every scenario
        with that one vectorised test (:func:`comet_sim.sim.termination.chassis_may_touch`)
        and asks the contact list only where it fails. Bounds: a level plane its height, a
        level heightfield its top elevation, any other static geom its bounding sphere; a
        tilted plane, a moving geom or a chassis that is not a box give ``top = inf`` (always
        ask)."""
        m, d, c = self.m, self.d, self.chassis_geom
        half = np.array(m.geom_size[c], dtype=float)
        if m.geom_type[c] != mujoco.mjtGeom.mjGEOM_BOX:
            return half, math.inf
        top = -math.inf
        for g in range(m.ngeom):
            if g == c or not (m.geom_contype[c] & m.geom_conaffinity[g] or m.geom_contype[g] & m.geom_conaffinity[c]):
                continue
            b = m.geom_bodyid[g]
            if m.body_weldid[b] != 0 or m.body_mocapid[b] >= 0:    # not welded to the world, or mocap: it may move
                return half, math.inf
            if b == 0:                     # the world's own geoms: their pose is the model's
                level = np.allclose(np.abs(m.geom_quat[g]), [1, 0, 0, 0], rtol=0.0, atol=1e-12)
                z = float(m.geom_pos[g, 2])
            else:
                level = np.allclose(d.geom_xmat[g], [1, 0, 0, 0, 1, 0, 0, 0, 1], rtol=0.0, atol=1e-12)
                z = float(d.geom_xpos[g, 2])
            if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_PLANE:
                if not level:
                    return half, math.inf
                h = z
            elif m.geom_type[g] == mujoco.mjtGeom.mjGEOM_HFIELD and level:
                h = z + float(m.hfield_size[m.geom_dataid[g], 2])
            else:
                h = z + float(m.geom_rbound[g])
            top = max(top, h + float(m.geom_margin[g]) + float(m.geom_margin[c]))
        return half, top

    def foot_contact_forces(self) -> np.ndarray:
        """Contact force on each foot in the world frame (6, 3), from the contact solver."""
        out = np.zeros((6, 3))
        foot_geoms = {mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_GEOM, f"{l}_foot"): i
                      for i, l in enumerate(LEGS)}
        f6 = np.zeros(6)
        for k in range(self.d.ncon):
            c = self.d.contact[k]
            i = foot_geoms.get(c.geom1, foot_geoms.get(c.geom2))
            if i is None:
                continue
            mujoco.mj_contactForce(self.m, self.d, k, f6)
            f = c.frame.reshape(3, 3).T @ f6[:3]
            out[i] += f if c.geom2 in foot_geoms else -f
        return out

    def warnings(self) -> list[str]:
        """Names of MuJoCo warnings raised so far."""
        return [mujoco.mjtWarning(i).name for i, n in enumerate(self.d.warning.number) if n > 0]

    def diverged(self) -> str | None:
        """A cause string if the state is NaN/inf or MuJoCo raised a warning, else None."""
        if not math.isfinite(float(self.d.qpos.sum()) + float(self.d.qvel.sum())):
            return "non-finite state (NaN or inf in qpos/qvel)"
        if not self._warning_number.any():
            return None
        w = self.warnings()
        if w:
            return f"MuJoCo warning: {', '.join(w)}"
        return None

#!/usr/bin/env python3
"""Build the COMET-III MJCF (models/comet3/comet3.xml) and its visual meshes.

Run from the project root: ``python scripts/build_model.py``. The output is
committed; re-running reproduces it byte for byte.

What this script decides (everything else in the project reads the MJCF):

* **Kinematics** (Table I of Barai & Nonami 2007): shoulder 0.315 m, thigh
  0.615 m, shank 0.870 m; ranges shoulder -80..80, thigh -10..30.7, shank
  -15.9..30 deg. Joint conventions: shoulder yaws about chassis +z, thigh
  positive raises the knee, shank positive swings the foot inward. The shank
  is built with a fixed inward offset ``BETA`` so the standing pose sits
  inside the joint ranges.
* **Masses and inertias** come from the geometry: every body is a union of
  trimesh primitives with a material density and a documented solidity
  (the fraction of the outer volume that is material). Mass, centre of mass
  and full inertia are computed with trimesh and combined with the
  parallel-axis theorem. The chassis carries the engine, hydraulic pump and
  manifold, oil tank, fuel tank, electronics and frame.
* **Hydraulic actuation** parameters are computed by
  :mod:`comet_sim.hydraulics` from physical quantities (bore, rod, motor
  displacement, supply pressure, valve flow gain, delay and lag) and written
  into actuator defaults, so MuJoCo runs the valve chain natively.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh

ROOT = Path(__file__).resolve().parents[1]

from comet_sim import hydraulics  # noqa: E402

OUT = ROOT / "models" / "comet3"
ASSETS = OUT / "assets"

# ---------------------------------------------------------------- kinematics
L1, L2, L3 = 0.315, 0.615, 0.870
BETA_DEG = 28.0                      # fixed inward offset of the shank at q3 = 0
RANGES_DEG = {"shoulder": (-80.0, 80.0), "thigh": (-10.0, 30.7), "shank": (-15.9, 30.0)}
HIP_X = {"1": 1.55, "2": 0.0, "3": -1.55}
HIP_Y = 0.35
YAW0_DEG = {"L1": 65.0, "L2": 90.0, "L3": 115.0, "R1": -65.0, "R2": -90.0, "R3": -115.0}
STAND_Q_DEG = (0.0, 10.0, 5.0)
FOOT_R = 0.04
LEGS = ("L1", "L2", "L3", "R1", "R2", "R3")

# cylinder pivots, in the leg plane (rho outward, z up)
THIGH_CYL_BASE = (L1 - 0.12, 0.12)   # on the shoulder housing, relative to the hip axis
THIGH_CYL_ROD = 0.30                 # along the thigh from the thigh joint
SHANK_CYL_BASE = (L2 - 0.35, 0.10)   # on the thigh, relative to the thigh joint
SHANK_CYL_ROD = 0.18                 # on the shank lever, above the knee

# ---------------------------------------------------------------- materials
AL, STEEL, OIL, FUEL = 2700.0, 7850.0, 870.0, 840.0

# chassis components: name, size (x, y, z) [m], centre in chassis frame, density, solidity
CHASSIS_PARTS = [
    ("frame",       (4.00, 0.90, 0.44), (0.00, 0.00, -0.08), AL,    0.0973),
    ("engine",      (0.80, 0.60, 0.38), (-1.00, 0.00, -0.05), STEEL, 0.1050),
    ("pump",        (0.40, 0.40, 0.30), (-0.35, 0.00, -0.10), STEEL, 0.1060),
    ("manifold",    (0.90, 0.30, 0.12), (0.00, 0.00, 0.05), STEEL, 0.1180),
    ("oil_tank",    (0.80, 0.70, 0.30), (0.90, 0.00, -0.10), OIL,   0.7500),
    ("fuel_tank",   (0.40, 0.50, 0.20), (-1.70, 0.00, -0.12), FUEL,  0.8930),
    ("electronics", (0.50, 0.40, 0.15), (1.65, 0.00, 0.02), AL,    0.2000),
]


def box(size, centre, rotz=0.0):
    m = trimesh.creation.box(extents=size)
    T = trimesh.transformations.rotation_matrix(rotz, [0, 0, 1])
    T[:3, 3] = centre
    m.apply_transform(T)
    return m


def cylinder_between(p0, p1, r):
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    return trimesh.creation.cylinder(radius=r, segment=np.stack([p0, p1]), sections=20)


def mass_props(parts):
    """parts: list of (mesh, density, solidity) -> (mass, com, inertia 3x3 about com)."""
    mass, moment, inertias = 0.0, np.zeros(3), []
    for mesh, rho, solid in parts:
        mesh = mesh.copy()
        mesh.density = rho * solid
        mp = mesh.mass_properties
        inertias.append((mp.mass, np.asarray(mp.center_mass), np.asarray(mp.inertia)))
        mass += mp.mass
        moment += mp.mass * np.asarray(mp.center_mass)
    com = moment / mass
    inertia = np.zeros((3, 3))
    for m_i, c_i, I_i in inertias:
        d = c_i - com
        inertia += I_i + m_i * ((d @ d) * np.eye(3) - np.outer(d, d))
    return mass, com, inertia


def fmt(v, nd=6):
    return " ".join(f"{x:.{nd}g}" if abs(x) > 1e-12 else "0" for x in np.ravel(v))


def inertial_xml(parts, indent):
    m, c, I = mass_props(parts)
    full = (I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2])
    return f'{indent}<inertial pos="{fmt(c)}" mass="{m:.6g}" fullinertia="{fmt(full)}"/>', m


def leg_parts():
    """Meshes (in each body's own frame) and mass parts of one leg."""
    ax, az = THIGH_CYL_BASE
    # shoulder housing: hydraulic motor (vertical cylinder on the yaw axis) and bracket box
    motor = trimesh.creation.cylinder(radius=0.09, height=0.26, sections=24)
    housing = box((L1 + 0.05, 0.18, 0.16), (L1 / 2, 0, 0))
    bracket = box((0.12, 0.10, 0.16), (ax + 0.02, 0, 0.06))
    barrel_t = cylinder_between((ax, 0, az), (ax + 0.22 * 0.7, 0, az - 0.22 * 0.35), 0.045)
    shoulder = [(motor, STEEL, 0.55), (housing, AL, 0.30), (bracket, AL, 0.40), (barrel_t, STEEL, 0.30)]
    # thigh: box beam, rod of the thigh cylinder, barrel of the shank cylinder
    bx, bz = SHANK_CYL_BASE
    beam_t = box((L2 + 0.06, 0.12, 0.14), (L2 / 2, 0, 0))
    rod_t = cylinder_between((THIGH_CYL_ROD - 0.12, 0, 0.03), (THIGH_CYL_ROD, 0, 0), 0.016)
    barrel_s = cylinder_between((bx, 0, bz), (bx + 0.2, 0, bz + 0.03), 0.045)
    thigh = [(beam_t, AL, 0.35), (rod_t, STEEL, 1.0), (barrel_s, STEEL, 0.30)]
    # shank (own frame: -z along the shank): beam, lever above the knee, foot
    beam_s = box((0.10, 0.10, L3 - 0.05), (0, 0, -(L3 - 0.05) / 2))
    lever = box((0.08, 0.08, SHANK_CYL_ROD + 0.04), (0, 0, (SHANK_CYL_ROD + 0.04) / 2 - 0.02))
    foot = trimesh.creation.icosphere(subdivisions=2, radius=FOOT_R)
    foot.apply_translation((0, 0, -L3))
    shank = [(beam_s, AL, 0.30), (lever, STEEL, 0.35), (foot, STEEL, 0.8)]
    return {"shoulder": shoulder, "thigh": thigh, "shank": shank}


def chassis_parts():
    return [(box(s, c), rho, solid) for _, s, c, rho, solid in CHASSIS_PARTS]


def write_mesh(name, parts):
    mesh = trimesh.util.concatenate([p[0] for p in parts])
    path = ASSETS / f"{name}.stl"
    mesh.export(path, file_type="stl")
    return path.name


def actuator_defaults(indent):
    lines = []
    for jt in ("shoulder", "thigh", "shank"):
        p = hydraulics.default_joint_params(jt)
        a = hydraulics.actuator_parameters(p, hydraulics.DEFAULT_SUPPLY_PRESSURE_MPA * 1e6, timestep=TIMESTEP)
        lo, hi = a["forcerange"]
        lines.append(
            f'{indent}<default class="{jt}_valve">\n'
            f'{indent}  <general dyntype="filterexact" dynprm="{a["tau"]:.6g}" gaintype="fixed" '
            f'gainprm="{a["gain"]:.8g}" biastype="affine" biasprm="0 0 {-a["damping"]:.8g}" '
            f'delay="{a["delay"]:.6g}" nsample="{a["nsample"]}" ctrlrange="-1 1" '
            f'forcerange="{lo:.8g} {hi:.8g}"/>\n'
            f'{indent}</default>')
    return "\n".join(lines)


TIMESTEP = 0.002


def build():
    ASSETS.mkdir(parents=True, exist_ok=True)
    lp = leg_parts()
    meshes = {"chassis": write_mesh("chassis", chassis_parts())}
    for k, parts in lp.items():
        meshes[k] = write_mesh(k, parts)
    ch_inertial, ch_mass = inertial_xml(chassis_parts(), "      ")
    leg_inertials = {k: inertial_xml(parts, "") for k, parts in lp.items()}
    leg_mass = sum(v[1] for v in leg_inertials.values())

    beta = np.deg2rad(BETA_DEG)
    q2s, q3s = np.deg2rad(STAND_Q_DEG[1]), np.deg2rad(STAND_Q_DEG[2])
    phi = beta + q3s - q2s
    z_foot = L2 * np.sin(q2s) - L3 * np.cos(phi)
    stand_height = -z_foot + FOOT_R

    legs_xml = []
    for leg in LEGS:
        side = 1 if leg[0] == "L" else -1
        hip = (HIP_X[leg[1]], side * HIP_Y, 0.0)
        ax, az = THIGH_CYL_BASE
        bx, bz = SHANK_CYL_BASE
        i = "      "
        legs_xml.append(f"""{i}<body name="{leg}_hip" pos="{fmt(hip)}" euler="0 0 {YAW0_DEG[leg]:g}">
{i}  {leg_inertials['shoulder'][0]}
{i}  <joint name="{leg}_shoulder" class="shoulder"/>
{i}  <geom class="visual" mesh="shoulder"/>
{i}  <geom class="link" type="box" size="{(L1 + 0.05) / 2:g} 0.09 0.08" pos="{L1 / 2:g} 0 0"/>
{i}  <site name="{leg}_thigh_cyl_base" pos="{ax:g} 0 {az:g}" class="pivot"/>
{i}  <body name="{leg}_thigh" pos="{L1:g} 0 0">
{i}    {leg_inertials['thigh'][0]}
{i}    <joint name="{leg}_thigh" class="thigh"/>
{i}    <geom class="visual" mesh="thigh"/>
{i}    <geom class="link" type="capsule" fromto="0.05 0 0 {L2:g} 0 0" size="0.06"/>
{i}    <site name="{leg}_thigh_cyl_rod" pos="{THIGH_CYL_ROD:g} 0 0" class="pivot"/>
{i}    <site name="{leg}_shank_cyl_base" pos="{bx:g} 0 {bz:g}" class="pivot"/>
{i}    <body name="{leg}_shank" pos="{L2:g} 0 0" euler="0 {BETA_DEG:g} 0">
{i}      {leg_inertials['shank'][0]}
{i}      <joint name="{leg}_shank" class="shank"/>
{i}      <geom class="visual" mesh="shank"/>
{i}      <geom class="link" type="capsule" fromto="0 0 0 0 0 {-(L3 - 0.12):g}" size="0.035"/>
{i}      <geom name="{leg}_foot" class="foot" pos="0 0 {-L3:g}" size="{FOOT_R:g}"/>
{i}      <site name="{leg}_shank_cyl_rod" pos="0 0 {SHANK_CYL_ROD:g}" class="pivot"/>
{i}      <site name="{leg}_foot" pos="0 0 {-L3:g}" class="foot_site"/>
{i}      <site name="{leg}_touch" pos="0 0 {-L3:g}" class="touch_site"/>
{i}    </body>
{i}  </body>
{i}</body>""")

    tendons = "\n".join(
        f'    <spatial name="{leg}_{jt}_cyl" class="cylinder">\n'
        f'      <site site="{leg}_{jt}_cyl_base"/>\n      <site site="{leg}_{jt}_cyl_rod"/>\n    </spatial>'
        for leg in LEGS for jt in ("thigh", "shank"))
    acts = []
    for leg in LEGS:
        acts.append(f'    <general name="{leg}_shoulder" class="shoulder_valve" joint="{leg}_shoulder"/>')
        for jt in ("thigh", "shank"):
            acts.append(f'    <general name="{leg}_{jt}" class="{jt}_valve" tendon="{leg}_{jt}_cyl"/>')
    sensors = ["    <framequat name=\"imu_quat\" objtype=\"site\" objname=\"imu\"/>",
               "    <gyro name=\"imu_gyro\" site=\"imu\"/>",
               "    <accelerometer name=\"imu_acc\" site=\"imu\"/>"]
    for leg in LEGS:
        sensors.append(f'    <jointpos name="{leg}_shoulder_pot" joint="{leg}_shoulder"/>')
        for jt in ("thigh", "shank"):
            sensors.append(f'    <tendonpos name="{leg}_{jt}_pot" tendon="{leg}_{jt}_cyl"/>')
    for leg in LEGS:
        sensors.append(f'    <touch name="{leg}_touch" site="{leg}_touch"/>')
    stand_qpos = [0, 0, stand_height + 0.002, 1, 0, 0, 0] + list(np.deg2rad(STAND_Q_DEG)) * 6
    total = ch_mass + 6 * leg_mass

    xml = f"""<!-- COMET-III hydraulic hexapod (Barai & Nonami, Robotica 2007, Table I).
     GENERATED by scripts/build_model.py: edit the script, not this file.
     Total mass {total:.1f} kg: chassis {ch_mass:.1f} kg (frame, engine, pump, manifold, oil and fuel
     tanks, electronics), each leg {leg_mass:.1f} kg. Inertias computed from the geometry with trimesh.
     Joint conventions: shoulder yaw about chassis +z; thigh > 0 raises the knee; shank > 0 swings the
     foot inward. Shank built with a {BETA_DEG:g} deg inward offset. Thigh and shank are driven by
     double-acting cylinders modelled as spatial tendons between pivot sites (length = linear pot);
     the shoulder by a hydraulic motor on the joint. Valve chain (delay, filterexact lag, affine
     flow/pressure law, asymmetric force cap) lives in the *_valve actuator defaults; see
     comet_sim/hydraulics.py for the equations and units. Contacts: only the feet and the chassis box
     collide with the ground (the leg links, class "link", are shown with the collision geoms but
     generate no contacts: they never touch the ground while walking, and the step is cheaper). -->
<mujoco model="comet3">
  <compiler angle="degree" autolimits="true" meshdir="assets"/>
  <!-- island="disable": the robot is one kinematic tree, so the constraint islands are always
       one; skipping their discovery is bit-identical and 4 % cheaper -->
  <option timestep="{TIMESTEP:g}" integrator="implicitfast" cone="elliptic" impratio="2">
    <flag island="disable"/>
  </option>

  <default>
    <default class="comet3">
      <joint damping="20" armature="0.5" frictionloss="5"/>
      <site group="4" rgba="1 0.5 0 1"/>
      <default class="visual">
        <geom type="mesh" contype="0" conaffinity="0" group="2" material="body"/>
      </default>
      <default class="collision">
        <geom group="3" contype="2" conaffinity="1" friction="0.8 0.02 0.002" rgba="0.6 0.6 0.7 0.4"/>
        <default class="foot">
          <geom type="sphere" priority="1" friction="0.8 0.02 0.002" solref="0.01 1"/>
        </default>
        <default class="link">
          <geom contype="0" conaffinity="0"/>
        </default>
      </default>
      <default class="shoulder"><joint axis="0 0 1" range="{RANGES_DEG['shoulder'][0]:g} {RANGES_DEG['shoulder'][1]:g}"/></default>
      <default class="thigh"><joint axis="0 -1 0" range="{RANGES_DEG['thigh'][0]:g} {RANGES_DEG['thigh'][1]:g}"/></default>
      <default class="shank"><joint axis="0 1 0" range="{RANGES_DEG['shank'][0]:g} {RANGES_DEG['shank'][1]:g}"/></default>
      <default class="pivot"><site size="0.015"/></default>
      <default class="foot_site"><site size="0.01" rgba="1 0 0 1"/></default>
      <default class="touch_site"><site size="{FOOT_R + 0.01:g}" rgba="0 1 0 0.2"/></default>
      <default class="cylinder"><tendon width="0.03" rgba="0.75 0.75 0.8 1"/></default>
{actuator_defaults("      ")}
    </default>
  </default>

  <asset>
    <material name="body" rgba="0.85 0.65 0.15 1"/>
{chr(10).join(f'    <mesh name="{k}" file="{v}"/>' for k, v in meshes.items())}
  </asset>

  <worldbody>
    <body name="chassis" pos="0 0 {stand_height + 0.002:.6g}" childclass="comet3">
      <freejoint name="root"/>
{ch_inertial}
      <geom class="visual" mesh="chassis"/>
      <geom name="chassis_box" class="collision" type="box" size="2.0 0.45 0.22" pos="0 0 -0.08"/>
      <site name="imu" pos="0 0 0" size="0.02"/>
{chr(10).join(legs_xml)}
    </body>
  </worldbody>

  <tendon>
{tendons}
  </tendon>

  <actuator>
{chr(10).join(acts)}
  </actuator>

  <sensor>
{chr(10).join(sensors)}
  </sensor>

  <keyframe>
    <key name="stand" qpos="{fmt(stand_qpos, 9)}"/>
  </keyframe>
</mujoco>
"""
    (OUT / "comet3.xml").write_text(xml)
    scene = """<!-- COMET-III on flat ground. Menagerie layout: the scene includes the robot. -->
<mujoco model="comet3 scene">
  <include file="comet3.xml"/>
  <statistic center="0 0 0.5" extent="4"/>
  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <global azimuth="120" elevation="-20" offwidth="1280" offheight="720"/>
  </visual>
  <asset>
    <texture type="skybox" builtin="gradient" rgb1="0.3 0.5 0.7" rgb2="0 0 0" width="64" height="384"/>
    <texture type="2d" name="groundplane" builtin="checker" mark="edge" rgb1="0.2 0.3 0.4"
             rgb2="0.1 0.2 0.3" markrgb="0.8 0.8 0.8" width="300" height="300"/>
    <material name="groundplane" texture="groundplane" texuniform="true" texrepeat="5 5" reflectance="0.2"/>
  </asset>
  <worldbody>
    <light pos="0 0 5" dir="0 0 -1" directional="true"/>
    <geom name="floor" size="0 0 0.05" type="plane" material="groundplane" contype="1" conaffinity="2"
          friction="0.8 0.02 0.002"/>
  </worldbody>
</mujoco>
"""
    (OUT / "scene.xml").write_text(scene)
    print(f"wrote {OUT/'comet3.xml'}: total mass {total:.2f} kg (chassis {ch_mass:.2f}, leg {leg_mass:.2f}),"
          f" stand height {stand_height:.4f} m")


if __name__ == "__main__":
    import argparse
    argparse.ArgumentParser(description=(__doc__ or "").strip().splitlines()[0],
                            epilog="Writes models/comet3/comet3.xml, scene.xml and the STL meshes.").parse_args()
    build()

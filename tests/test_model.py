"""The COMET-III model: Table I facts, names, masses, length map, standing, timestep."""
import mujoco
import numpy as np
import pytest

from comet_sim import models
from comet_sim.base.constants import JOINT_NAMES
from comet_sim.plants.config import PlantConfig
from comet_sim.plants.comet3 import Comet3
from comet_sim.experiments.stand import run_stand
from comet_sim.base.constants import LEGS
from comet_sim.gaits.geometry import joint_to_sensor, leg_geometry, sensor_to_joint

TABLE_I_RANGES_DEG = {"shoulder": (-80, 80), "thigh": (-10, 30.7), "shank": (-15.9, 30)}


@pytest.fixture(scope="module")
def model():
    return mujoco.MjModel.from_xml_path(str(models.path("comet3/scene.xml")))


def test_compiles_without_warnings(capfd):
    m = mujoco.MjModel.from_xml_path(str(models.path("comet3/scene.xml")))
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    mujoco.mj_step(m, d, 500)
    out = capfd.readouterr()
    assert "warning" not in (out.out + out.err).lower()
    assert int(np.sum(d.warning.number)) == 0


def test_joints_actuators_and_ranges(model):
    hinges = [model.joint(i).name for i in range(model.njnt) if model.jnt_type[i] == mujoco.mjtJoint.mjJNT_HINGE]
    assert sorted(hinges) == sorted(JOINT_NAMES)
    assert model.nu == 18
    assert sorted(model.actuator(i).name for i in range(model.nu)) == sorted(JOINT_NAMES)
    for name in JOINT_NAMES:
        lo, hi = TABLE_I_RANGES_DEG[name.split("_")[1]]
        np.testing.assert_allclose(np.rad2deg(model.joint(name).range), [lo, hi], atol=1e-9)
    assert model.body("chassis").jntnum[0] == 1 and model.jnt_type[model.body("chassis").jntadr[0]] == 0
    for leg in LEGS:
        assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, f"{leg}_foot") >= 0


def test_mass_and_plausible_distribution(model):
    total = mujoco.mj_getTotalmass(model)
    assert abs(total - 1200) <= 12
    chassis = model.body("chassis").mass[0]
    assert 0.55 * total < chassis < 0.75 * total        # engine, tanks and hydraulics in the body
    for i in range(model.nbody):
        if model.body(i).mass[0] > 0:
            I = model.body(i).inertia
            assert np.all(I > 0) and I[0] + I[1] >= I[2] - 1e-9  # triangle inequality


def test_link_lengths_exact(model):
    d = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, d, 0)
    d.qpos[7:] = 0.0
    mujoco.mj_kinematics(model, d)
    for leg in LEGS:
        hip = d.xanchor[model.joint(f"{leg}_shoulder").id]
        thigh = d.xanchor[model.joint(f"{leg}_thigh").id]
        knee = d.xanchor[model.joint(f"{leg}_shank").id]
        foot = d.site_xpos[model.site(f"{leg}_foot").id]
        assert np.linalg.norm(thigh - hip) == pytest.approx(0.315, abs=1e-12)
        assert np.linalg.norm(knee - thigh) == pytest.approx(0.615, abs=1e-12)
        assert np.linalg.norm(foot - knee) == pytest.approx(0.870, abs=1e-12)


def _collision_aabb(m, d):
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for g in range(m.ngeom):
        if m.geom_group[g] != 3:
            continue
        c, h = m.geom_aabb[g, :3], m.geom_aabb[g, 3:]
        corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * h + c
        w = corners @ d.geom_xmat[g].reshape(3, 3).T + d.geom_xpos[g]
        lo, hi = np.minimum(lo, w.min(0)), np.maximum(hi, w.max(0))
    return lo, hi


def test_standing_envelope_within_10_percent_of_table_i():
    robot = Comet3()
    mujoco.mj_step(robot.m, robot.d, 500)
    lo, hi = _collision_aabb(robot.m, robot.d)
    size = hi - lo
    ground = 0.0
    height = hi[2] - ground
    for got, want in ((size[0], 4.154), (size[1], 2.550), (height, 0.870)):
        assert abs(got - want) / want < 0.10, (size, height)


def test_length_map_round_trip_and_agrees_with_mujoco():
    g = leg_geometry()
    robot = Comet3()
    rng = np.random.default_rng(1)
    q = rng.uniform(g.lower, g.upper, size=(300, 6, 3))
    # include the range ends exactly
    q[0], q[1] = g.lower, g.upper
    y = joint_to_sensor(q)
    assert np.max(np.abs(sensor_to_joint(y) - q)) < 1e-9
    m, d = robot.m, robot.d
    worst = 0.0
    for qs, ys in zip(q, y):
        d.qpos[robot.qadr] = qs.ravel()
        mujoco.mj_kinematics(m, d)
        mujoco.mj_tendon(m, d)
        worst = max(worst, float(np.max(np.abs(d.ten_length.reshape(6, 2) - ys[:, 1:]))))
    assert worst < 1e-6


def test_stands_30_s():
    m = run_stand(30.0)
    assert not m["fell"] and m["cause"] is None
    assert m["height_drift_m"] < 0.01
    assert m["min_joint_limit_margin_deg"] > 1.0
    assert not m["chassis_touched_ground"]


def test_halving_timestep_changes_standing_height_under_2_percent():
    a = run_stand(10.0, PlantConfig(timestep=0.002))
    b = run_stand(10.0, PlantConfig(timestep=0.001))
    assert abs(a["height_final_m"] - b["height_final_m"]) / b["height_final_m"] < 0.02


def test_sensors_noise_off_by_default_and_seeded_when_on():
    from comet_sim.plants.config import SensorConfig
    r = Comet3()
    y = r.sensors()["y"]
    np.testing.assert_allclose(y, joint_to_sensor(r.joint_angles()), atol=1e-12)
    cfg = PlantConfig(sensors=SensorConfig(cylinder_noise_m=1e-4, cylinder_quant_m=1e-4), seed=3)
    a, b = Comet3(cfg).sensors()["y"], Comet3(cfg).sensors()["y"]
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, y)
    from comet_sim.experiments.stand import HoldController
    hold, y_ref = HoldController(r), r.to_sensor(r.geom.stand_q.ravel())
    for _ in range(20):
        r.write_valves(hold.command(r.sensors()["y"], y_ref))
        r.step_period()
    s = r.sensors()
    assert s["quat"].shape == (4,) and s["gyro"].shape == (3,) and s["acc"].shape == (3,)
    assert s["acc"][2] == pytest.approx(9.81, abs=0.3)  # the IMU feels gravity when standing still


def _walk_replay(seconds=3.0):
    from comet_sim import hydraulics
    from comet_sim.sim.scenario import WalkConfig
    from comet_sim.sim.walk import run_walk
    cfg = WalkConfig(duration=seconds)
    res = run_walk(cfg)
    return cfg, hydraulics.dead_zone(res.u, cfg.dead_zone)


def test_step_period_is_bit_identical_to_plain_mj_step():
    """Sensors on the period's last step only: state, readings and forces equal mj_step(m, d, n)."""
    from comet_sim.plants.comet3 import step_period
    cfg, v = _walk_replay()
    a, b = Comet3(cfg.plant_config()), Comet3(cfg.plant_config())
    flags = a.m.opt.disableflags
    for k in range(len(v)):
        a.d.ctrl[a.act_id] = b.d.ctrl[b.act_id] = v[k]
        step_period(a.m, a.d, a.nstep)
        mujoco.mj_step(b.m, b.d, b.nstep)
        assert a.m.opt.disableflags == flags
        for f in ("qpos", "qvel", "act", "qacc", "sensordata", "cfrc_ext", "efc_force"):
            assert np.array_equal(getattr(a.d, f), getattr(b.d, f)), (k, f)
    assert a.d.time == b.d.time


def test_model_disables_island_discovery_without_changing_the_step():
    """One kinematic tree: islands off is the same arithmetic (bit-identical) as islands on."""
    cfg, v = _walk_replay(2.0)
    a, b = Comet3(cfg.plant_config()), Comet3(cfg.plant_config())
    assert a.m.opt.disableflags & int(mujoco.mjtDisableBit.mjDSBL_ISLAND)
    b.m.opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_ISLAND)
    for k in range(len(v)):
        a.d.ctrl[a.act_id] = b.d.ctrl[b.act_id] = v[k]
        mujoco.mj_step(a.m, a.d, a.nstep)
        mujoco.mj_step(b.m, b.d, b.nstep)
    assert np.array_equal(a.d.qpos, b.d.qpos) and np.array_equal(a.d.qvel, b.d.qvel)


def test_step_period_steps_every_sensor_of_a_delayed_sensor_model():
    """A sensor with a delay fills its history each step: such a model is stepped plainly."""
    from comet_sim.plants.comet3 import step_period
    xml = """<mujoco><worldbody><body><joint name="j" type="hinge"/><geom size="0.1" mass="1"/></body></worldbody>
    <sensor><jointpos joint="j" delay="0.01" nsample="8"/></sensor></mujoco>"""
    try:
        m = mujoco.MjModel.from_xml_string(xml)
    except ValueError:
        pytest.skip("this MuJoCo has no sensor delay")
    d1, d2 = mujoco.MjData(m), mujoco.MjData(m)
    d1.qvel[:] = d2.qvel[:] = 1.0
    step_period(m, d1, 20)
    mujoco.mj_step(m, d2, 20)
    assert np.array_equal(d1.sensordata, d2.sensordata) and np.array_equal(d1.qpos, d2.qpos)


def test_physics_variants_script_compares_ensembles(tmp_path):
    """scripts/physics_variants.py: a tiny ensemble run writes its verdicts; the shipped model
    against itself passes every metric (z = 0), an unknown variant exits 2."""
    import importlib.util
    import json
    from pathlib import Path
    path = Path(__file__).resolve().parents[1] / "scripts" / "physics_variants.py"
    spec = importlib.util.spec_from_file_location("_physics_variants", path)
    pv = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(pv)
    base = pv.ensemble("shipped", 3, 1.5, "pid")
    same = pv.compare(base, base)
    assert all(c["pass"] and c["rel_pct"] == 0.0 for c in same.values())
    shifted = [dict(r, distance_m=r["distance_m"] * 1.10) for r in base]
    c = pv.compare(base, shifted)["distance_m"]
    assert c["resolvable"] and not c["pass"] and abs(abs(c["rel_pct"]) - 10.0) < 1e-6
    out = tmp_path / "pv.json"
    assert pv.main(["--runs", "3", "--duration", "1.5", "--controller", "pid", "--variants", "tol1e-5",
                    "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert set(doc["variants"]["tol1e-5"]["metrics"]) == set(pv.METRICS)
    assert pv.main(["--variants", "nonsense"]) == 2
    # a variant sets m.opt fields or whole model arrays, on that robot only
    from comet_sim.sim.scenario import walk_config
    cfg = walk_config(duration=1.0)
    r = pv._robot(cfg, pv.VARIANTS["no_joint_friction"][0])
    assert np.all(r.m.dof_frictionloss == 0.0)
    r = pv._robot(cfg, pv.VARIANTS["sparse_tol1e-3"][0])
    assert r.m.opt.jacobian == 1 and r.m.opt.tolerance == 1e-3
    assert np.all(pv._robot(cfg, {}).m.dof_frictionloss[6:] == 5.0)


def test_noslip_iterations_stop_the_soft_contact_creep():
    """MuJoCo's soft friction lets loaded feet creep under a steady sideways load: a robot standing
    still with gravity tilted 20 deg (friction 0.8, tan 20 deg = 0.36) creeps downhill; the
    noslip iterations of ``noslip_iterations`` stop it (measured: -0.061 m against +0.011 m
    over the last 15 s of a 20 s stand)."""
    import math

    from comet_sim.sim.scenario import walk_config
    from comet_sim.sim.walk import run_walk
    drift = {}
    for ns in (0, 5):
        cfg = walk_config(dict(duration=20.0, speed=0.0, controller="pid", noslip_iterations=ns))
        robot = Comet3(cfg.plant_config())
        assert robot.m.opt.noslip_iterations == ns
        a = math.radians(20.0)
        robot.m.opt.gravity[:] = [-9.81 * math.sin(a), 0.0, -9.81 * math.cos(a)]     # uphill is +x
        res = run_walk(cfg, robot=robot)
        i = len(res.t) // 4
        drift[ns] = float(res.xyz[-1, 0] - res.xyz[i, 0])
    assert drift[0] < -0.04 and abs(drift[5]) < 0.02, drift


def test_fast_solver_option():
    """[plant] solver: "default" leaves the compiled solver settings (bit-identical runs), "fast" sets
    the sparse Jacobian and tolerance 1e-4 on that robot only; a walk with it runs and differs."""
    from comet_sim.sim.scenario import walk_config
    from comet_sim.sim.walk import run_walk
    compiled = Comet3(PlantConfig()).m.opt
    fast = Comet3(walk_config(dict(solver="fast")).plant_config())
    assert fast.m.opt.jacobian == mujoco.mjtJacobian.mjJAC_SPARSE and fast.m.opt.tolerance == 1e-4
    plain = Comet3(walk_config().plant_config())                 # the cached model is not touched
    assert plain.m.opt.jacobian == compiled.jacobian == mujoco.mjtJacobian.mjJAC_AUTO
    assert plain.m.opt.tolerance == compiled.tolerance == 1e-8
    a = run_walk(walk_config(dict(duration=3.0)))
    b = run_walk(walk_config(dict(duration=3.0, solver="default")))
    c = run_walk(walk_config(dict(duration=3.0, solver="fast")))
    assert np.array_equal(a.q, b.q) and c.status == "ok" and not np.array_equal(a.q, c.q)
    assert np.degrees(np.max(np.abs(a.q - c.q))) < 0.5

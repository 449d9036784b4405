"""The valve chain: dead zone, delay, lag, force cap; calibration; identification; bad input."""
import json

import mujoco
import numpy as np
import pytest

from comet_sim import hydraulics
from comet_sim.cli import main
from comet_sim.base.config import ConfigError, from_dict
from comet_sim.base.constants import EQ17
from comet_sim.hydraulics import HydraulicsConfig, JointHydraulics
from comet_sim.experiments.identify import identify
from comet_sim.base.constants import JOINT_NAMES
from comet_sim.plants.config import PlantConfig
from comet_sim.plants.comet3 import Comet3


def _floating(cfg=None):
    """Robot with gravity off, 1 m above the floor: joints carry no load, valve effects are isolated."""
    r = Comet3(cfg)
    r.m.opt.gravity[:] = 0
    r.reset(height=r.geom.stand_height + 1.0)
    return r


def test_command_inside_dead_zone_moves_nothing():
    r = _floating()
    q0 = r.joint_angles()
    for _ in range(50):
        r.write_valves(np.full(18, 0.99 * r.dead_zone) * np.tile([1, -1, 1], 6))
        r.step_period()
    assert np.max(np.abs(r.joint_angles() - q0)) < 1e-9
    r.write_valves(np.full(18, 2 * r.dead_zone))
    r.step_period()
    for _ in range(10):
        r.step_period()
    assert np.min(np.abs(r.joint_angles() - q0)) > 1e-4


@pytest.mark.parametrize("joint", ["L2_shoulder", "L2_thigh", "R3_shank"])
def test_step_shows_configured_delay_and_time_constant(joint):
    r = _floating()
    j = JOINT_NAMES.index(joint)
    jt = joint.split("_")[1]
    p = r.cfg.hydraulics.joint(jt)
    u = np.zeros(18)
    u[j] = 0.5
    r.write_valves(u)
    m, d = r.m, r.d
    dof = r.dofadr[j]
    t, v = [], []
    for _ in range(int(1.0 / m.opt.timestep)):
        mujoco.mj_step(m, d)
        t.append(d.time)
        v.append(d.qvel[dof] if jt == "shoulder" else d.actuator_velocity[r.act_id[j]])
    t, v = np.array(t), np.abs(np.array(v))
    v_final = v[-1]
    i_start = np.argmax(v > 0.01 * v_final)
    delay = t[i_start - 1]
    t63 = t[np.argmax(v > 0.632 * v_final)]
    assert delay == pytest.approx(p.delay_s, rel=0.10)
    assert t63 - delay == pytest.approx(p.lag_s, rel=0.10)


def _max_force_run(mpa):
    """Drive every joint of the floating robot into both of its limits, where the actuator stalls."""
    r = _floating(PlantConfig(hydraulics=HydraulicsConfig(supply_pressure_mpa=mpa)))
    fmax, fmin = np.zeros(18), np.zeros(18)
    for k in range(200):
        u = np.ones(18) * (1 if k < 100 else -1)
        r.write_valves(u)
        for _ in range(r.nstep):
            mujoco.mj_step(r.m, r.d)
            f = r.actuator_forces()
            fmax, fmin = np.maximum(fmax, f), np.minimum(fmin, f)
    return r, fmax, fmin


def test_force_never_exceeds_supply_pressure_times_area_and_scales_with_pressure():
    r, fmax, fmin = _max_force_run(14.0)
    hyd = r.cfg.hydraulics
    for i, name in enumerate(JOINT_NAMES):
        p = hyd.joint(name.split("_")[1])
        assert fmax[i] <= 14e6 * p.cap_area * (1 + 1e-12)
        assert fmin[i] >= -14e6 * p.rod_area * (1 + 1e-12)
    # the experiment really reaches the caps
    assert np.any(fmax >= 14e6 * hyd.thigh.cap_area * 0.999)
    _, fmax7, fmin7 = _max_force_run(7.0)
    # the maximum force each joint type reaches (at its cap) halves with the pressure
    for t in range(3):
        assert fmax7[t::3].max() == pytest.approx(0.5 * fmax[t::3].max(), rel=1e-6)
        assert fmin7[t::3].min() == pytest.approx(0.5 * fmin[t::3].min(), rel=1e-6)


@pytest.mark.parametrize("jt", ["shoulder", "thigh", "shank"])
def test_calibration_defaults_match_eq17_fit(jt):
    c = hydraulics.calibrate(*EQ17[jt])
    p = hydraulics.default_joint_params(jt)
    assert p.loop_gain == pytest.approx(c["loop_gain"], rel=1e-3)
    assert p.delay_s == pytest.approx(c["delay_s"], rel=1e-3)
    assert p.lag_s == pytest.approx(c["lag_s"], rel=1e-9)
    assert c["max_db"] < 1.0 and c["max_deg"] < 2.0


def test_mjcf_defaults_equal_computed_actuator_parameters():
    from comet_sim import models
    m = mujoco.MjModel.from_xml_path(str(models.path("comet3/scene.xml")))
    r = Comet3()  # rewrites from HydraulicsConfig defaults
    np.testing.assert_allclose(m.actuator_gainprm[:, 0], r.m.actuator_gainprm[:, 0], rtol=1e-6)
    np.testing.assert_allclose(m.actuator_biasprm[:, 2], r.m.actuator_biasprm[:, 2], rtol=1e-6)
    np.testing.assert_allclose(m.actuator_forcerange, r.m.actuator_forcerange, rtol=1e-6)
    np.testing.assert_allclose(m.actuator_delay, r.m.actuator_delay, rtol=1e-5)


@pytest.fixture(scope="module")
def identified():
    return {jt: identify(f"L2_{jt}") for jt in ("shoulder", "thigh", "shank")}


#: the simulated joints' measured worst mismatch against eq. 17 over 0.1-3 rad/s (0.63 / 0.10 / 0.09
#: dB, 1.5 deg each, at 3 rad/s; docs/papers.md), with a little room: the issue's bound is 2 dB, 15 deg
MEASURED_DB = {"shoulder": 0.70, "thigh": 0.15, "shank": 0.15}


@pytest.mark.parametrize("jt", ["shoulder", "thigh", "shank"])
def test_identify_matches_eq17(identified, jt):
    res = identified[jt]
    assert (res["omega"] >= 0.099).all() and (res["omega"] <= 3.0).all()
    target = hydraulics.eq17_response(res["omega"], *EQ17[jt])
    err_db = 20 * np.log10(np.abs(res["G"]) / np.abs(target))
    err_deg = np.angle(res["G"] / target, deg=True)
    assert np.max(np.abs(err_db)) < MEASURED_DB[jt] < 2.0
    assert np.max(np.abs(err_deg)) < 2.0 < 15.0


def test_halving_timestep_changes_identified_response_under_2_percent(identified):
    fine = identify("L2_thigh", PlantConfig(timestep=0.001))
    G1, G2 = identified["thigh"]["G"], fine["G"]
    assert np.max(np.abs(G1 - G2) / np.abs(G2)) < 0.02


def test_identify_cli_writes_frf_and_fit(tmp_path, identified):
    out = tmp_path / "id"
    assert main(["identify", "--joint", "shank", "--out", str(out)]) == 0
    header = (out / "frf.csv").read_text().splitlines()[0]
    assert header == "omega_rad_s,magnitude_db,phase_deg"
    fit = json.loads((out / "fit.json").read_text())
    assert {"zeta", "wn_rad_s", "T_s"} <= set(fit) and not {"wn", "T"} & set(fit)      # keys name their units
    assert set(fit["target"]) == {"zeta", "wn_rad_s", "T_s"}
    assert fit["units"] == {"T_s": "s", "wn_rad_s": "rad/s", "zeta": "1 (damping ratio)"}


@pytest.mark.parametrize("field,data", [
    ("supply_pressure_mpa", {"supply_pressure_mpa": 0.0}),
    ("dead_zone", {"dead_zone": 1.0}),
    ("dead_zone", {"dead_zone": -0.1}),
    ("thigh.delay_s", {"thigh": {"delay_s": -0.1}}),
    ("thigh.bore_m", {"thigh": {"bore_m": 0.0}}),
    ("shank.rod_m", {"shank": {"rod_m": 0.06}}),
])
def test_invalid_hydraulic_parameters_name_the_parameter(field, data):
    with pytest.raises(ConfigError) as e:
        from_dict(HydraulicsConfig, data)
    assert field in str(e.value)


def test_unknown_joint_is_refused():
    with pytest.raises(ConfigError, match="unknown joint"):
        from comet_sim.plants.config import joint_index
        joint_index("L7_knee")


@pytest.mark.parametrize("argv", [
    ["stand", "--supply-pressure", "-3"],
    ["stand", "--dead-zone", "1.5"],
    ["stand", "--duration", "nan"],
    ["identify", "--joint", "L9_thigh"],
])
def test_cli_bad_input_exits_2_and_writes_nothing(tmp_path, capsys, argv):
    out = tmp_path / "o"
    assert main(argv + ["--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("comet-sim: error:")
    assert not out.exists()

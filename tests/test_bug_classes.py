"""Bug classes that a plausible test suite lets through, each pinned by a value computed by hand.

1. the valve dead zone's output values (not only its zero region), in the function,
   in the plant and in the closed loop;
2. the supply-pressure scaling of valve speed (sqrt), gain and damping (linear and
   sqrt), in the parameters, in the model, after a pressure-drop fault, and as the
   measured no-load speed of a cylinder;
3. each fall path on its own (roll, pitch, body sag, chassis contact): the other
   limits are set to their maximum so that only one path can stop the run, and the
   run stops at the first period beyond the limit;
4. the metric maths (RMS, windows, per-minute, drift, speed, lateral and yaw drift)
   on a small synthetic WalkResult whose values are worked out in the comments;
5. RAFC's incremental output u_fb(k) = u_fb(k-1) + os theta^T xi and its adaptation
   step (eq. 13), and PID's discrete law, by hand.

Every run here is at most 3 s simulated; the whole file takes a few seconds.
"""
from __future__ import annotations

import math
import re

import mujoco
import numpy as np
import pytest

from comet_sim import hydraulics
from comet_sim.base.constants import CONTROL_PERIOD, JOINT_NAMES, JOINT_TYPE_INDEX, LEGS
from comet_sim.hydraulics import HydraulicsConfig
from comet_sim.plants.comet3 import Comet3
from comet_sim.plants.config import PlantConfig
from comet_sim.sim.metrics import compute_metrics, window_rms
from comet_sim.sim.scenario import walk_config
from comet_sim.sim.walk import WalkResult, run_walk

TS = CONTROL_PERIOD


# ============================================================================= 1. dead zone

@pytest.mark.parametrize("width,u,v", [
    # v = sign(u) (|u| - w) / (1 - w) outside |u| <= w, u clipped to [-1, 1] first
    (0.10, 0.55, 0.5), (0.10, -0.55, -0.5), (0.10, 0.37, 0.3), (0.10, -0.28, -0.2),
    (0.10, 1.0, 1.0), (0.10, -1.0, -1.0), (0.10, 2.5, 1.0), (0.10, -7.0, -1.0),
    (0.10, 0.10, 0.0), (0.10, -0.0999, 0.0), (0.10, 0.0, 0.0),
    (0.25, 0.625, 0.5), (0.25, -0.4, -0.2), (0.0, 0.3, 0.3), (0.5, 0.75, 0.5),
])
def test_dead_zone_output_values(width, u, v):
    assert float(hydraulics.dead_zone(np.array([u]), width)[0]) == pytest.approx(v, abs=1e-12)


def test_dead_zone_inverse_output_values():
    # u_c = sign(u) (w + (1 - w) |u|): w = 0.1, 0.5 -> 0.55, -0.2 -> -0.28; 0 stays 0
    got = hydraulics.dead_zone_inverse(np.array([0.5, -0.2, 0.0, 1.0]), 0.1)
    np.testing.assert_allclose(got, [0.55, -0.28, 0.0, 1.0], atol=1e-12)


def test_plant_writes_the_dead_zoned_opening():
    r = Comet3(PlantConfig(hydraulics=HydraulicsConfig(dead_zone=0.2)))
    u = np.linspace(-1.0, 1.0, 18)
    v = r.write_valves(u)
    want = np.where(np.abs(u) <= 0.2, 0.0, np.sign(u) * (np.abs(u) - 0.2) / 0.8)
    np.testing.assert_allclose(v, want, atol=1e-12)
    np.testing.assert_allclose(r.d.ctrl[r.act_id], want, atol=1e-12)


def test_closed_loop_applies_the_scenarios_dead_zone():
    """Each period the valves hold dz(u) of that tick's command, with the scenario's width (0.25)."""
    # standing, the commands stay small; two stuck valves (0.3 s) hold commands beyond the dead zone
    cfg = walk_config({"duration": 1.2, "controller": "pid", "dead_zone": 0.25,
                       "faults": [{"kind": "valve_stuck", "time": 0.3, "joint": "L1_thigh", "value": 0.6},
                                  {"kind": "valve_stuck", "time": 0.3, "joint": "R2_shank", "value": -0.7}]})
    seen = []
    res = run_walk(cfg, on_tick=lambda k, t, robot, ctrl: seen.append(robot.d.ctrl[robot.act_id].copy()))
    u = np.clip(res.u, -1.0, 1.0)
    want = np.where(np.abs(u) <= 0.25, 0.0, np.sign(u) * (np.abs(u) - 0.25) / 0.75)
    assert len(seen) == res.n == 20
    j = JOINT_NAMES.index("L1_thigh")
    assert np.array(seen)[-1, j] == pytest.approx((0.6 - 0.25) / 0.75, abs=1e-12)
    np.testing.assert_allclose(np.array(seen), want, atol=1e-12)


# ============================================================================= 2. supply pressure

def _hand_params(jt: str, mpa: float) -> dict:
    """gain = A ps / x_sat, v_max(ps) = v_max0 sqrt(ps / 14 MPa), damping = gain / v_max(ps)."""
    p = hydraulics.default_joint_params(jt)
    ps = mpa * 1e6
    if jt == "shoulder":
        cap = rod = 1.5e-4                                   # motor displacement [m^3/rad]
        v0 = 1.0
    else:
        cap, rod = math.pi * 0.05 ** 2 / 4, math.pi * (0.05 ** 2 - 0.028 ** 2) / 4
        v0 = 0.08
    gain = cap * ps / 0.05
    vmax = v0 * math.sqrt(mpa / 14.0)
    assert p.x_sat == 0.05 and p.v_max == v0
    return {"gain": gain, "v_max": vmax, "damping": gain / vmax, "forcerange": (-ps * rod, ps * cap)}


@pytest.mark.parametrize("jt", ["shoulder", "thigh", "shank"])
@pytest.mark.parametrize("mpa", [14.0, 3.5, 21.0])
def test_actuator_parameters_scale_with_supply_pressure(jt, mpa):
    got = hydraulics.actuator_parameters(hydraulics.default_joint_params(jt), mpa * 1e6, 0.002)
    want = _hand_params(jt, mpa)
    for k in ("gain", "v_max", "damping"):
        assert got[k] == pytest.approx(want[k], rel=1e-12), k
    assert got["forcerange"] == pytest.approx(want["forcerange"], rel=1e-12)


def _model_params(robot) -> list[tuple]:
    a = robot.act_id
    return [(robot.m.actuator_gainprm[a[i], 0], -robot.m.actuator_biasprm[a[i], 2],
             tuple(robot.m.actuator_forcerange[a[i]])) for i in range(18)]


def _want_model(mpa) -> list[tuple]:
    out = []
    for i in range(18):
        w = _hand_params(("shoulder", "thigh", "shank")[JOINT_TYPE_INDEX[i]], mpa)
        out.append((w["gain"], w["damping"], w["forcerange"]))
    return out


def _assert_model(robot, mpa):
    for got, want in zip(_model_params(robot), _want_model(mpa)):
        assert got[0] == pytest.approx(want[0], rel=1e-9) and got[1] == pytest.approx(want[1], rel=1e-9)
        assert got[2] == pytest.approx(want[2], rel=1e-9)


def test_model_and_pressure_drop_fault_rewrite_gain_damping_and_caps():
    _assert_model(Comet3(PlantConfig(hydraulics=HydraulicsConfig(supply_pressure_mpa=10.0))), 10.0)
    cfg = walk_config({"duration": 1.2, "controller": "pid",
                       "faults": [{"kind": "pressure_drop", "time": 0.6, "value": 3.5}]})
    robot = Comet3(cfg.plant_config())
    _assert_model(robot, 14.0)
    run_walk(cfg, robot=robot)
    _assert_model(robot, 3.5)


@pytest.mark.parametrize("mpa,u,speed", [
    (14.0, 1.0, 0.08),          # full opening: the no-load speed v_max0
    (3.5, 1.0, 0.04),           # a quarter of the pressure: sqrt(1/4) of the speed
    (14.0, 0.55, 0.04),         # dead zone 0.1: opening (0.55 - 0.1) / 0.9 = 0.5, half the speed
    (14.0, -0.55, -0.04),
])
def test_measured_no_load_cylinder_speed(mpa, u, speed):
    """Unloaded (gravity off, in the air) a cylinder settles at v = gain x / damping = x v_max(ps)."""
    r = Comet3(PlantConfig(hydraulics=HydraulicsConfig(supply_pressure_mpa=mpa)))
    r.m.opt.gravity[:] = 0
    r.reset(height=r.geom.stand_height + 1.0)
    j = JOINT_NAMES.index("L2_thigh")
    cmd = np.zeros(18)
    cmd[j] = u
    r.write_valves(cmd)
    v = []
    for _ in range(8):
        r.step_period()
        v.append(r.d.actuator_velocity[r.act_id[j]])
    # after the delay and ~10 lags (0.36-0.48 s) the speed is within 0.5 % of its end value (measured)
    assert np.mean(v[5:8]) == pytest.approx(speed, rel=0.01), v


# ============================================================================= 3. fall paths

def _run_pushed(force=(0, 0, 0), torque=(0, 0, 0), robot_edit=None, **keys):
    cfg = walk_config({"duration": 3.0, "controller": "pid", "speed": 0.0, **keys})
    robot = Comet3(cfg.plant_config())
    robot.d.xfrc_applied[robot.chassis_id, :3] = force      # held on the chassis for the whole run
    robot.d.xfrc_applied[robot.chassis_id, 3:] = torque
    if robot_edit is not None:
        robot_edit(robot)
    return cfg, robot, run_walk(cfg, robot=robot)


def _cause_number(cause: str, pattern: str) -> float:
    m = re.search(pattern, cause)
    assert m, cause
    return float(m.group(1))


@pytest.mark.parametrize("axis,torque", [("roll", (3e4, 0, 0)), ("roll", (-3e4, 0, 0)),
                                         ("pitch", (0, 3e4, 0)), ("pitch", (0, -3e4, 0))])
def test_roll_and_pitch_each_stop_the_run(axis, torque):
    """A held torque of 30 kN m tips the body; only the angle limit (20 deg) can stop it (sag limit 1 m)."""
    cfg, robot, res = _run_pushed(torque=torque, fall_drop_m=1.0)
    assert res.status == "fell" and res.cause.startswith(f"body {axis} "), res.cause
    angle = _cause_number(res.cause, rf"{axis} ([\d.]+) deg beyond 20 deg")     # printed to 0.1 deg
    col = 0 if axis == "roll" else 1
    final = abs(math.degrees(robot.roll_pitch_yaw()[col]))
    assert final > 20.0 and final == pytest.approx(angle, abs=0.05)
    # the run stopped at the first period beyond the limit: every logged tick was still within it
    assert np.max(np.abs(np.rad2deg(res.rpy[:, col]))) <= 20.0
    assert res.t[-1] + TS < 3.0


def _quat_zyx(yaw, pitch, roll):
    """(w, x, y, z) of R = Rz(yaw) Ry(pitch) Rx(roll)."""
    def mul(a, b):
        w1, x1, y1, z1 = a
        w2, x2, y2, z2 = b
        return (w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2)
    qz = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
    qy = (math.cos(pitch / 2), 0.0, math.sin(pitch / 2), 0.0)
    qx = (math.cos(roll / 2), math.sin(roll / 2), 0.0, 0.0)
    return mul(mul(qz, qy), qx)


@pytest.mark.parametrize("ypr", [(0.7, 0.3, -0.4), (-2.0, -0.5, 0.9), (0.0, 0.35, 0.0), (1.2, 0.0, 0.25)])
def test_body_angles_the_fall_checks_read(ypr):
    """roll, pitch, yaw of the chassis (ZYX) for a pose set with all three angles at once."""
    r = Comet3()
    r.d.qpos[3:7] = _quat_zyx(*ypr)          # the chassis is the free body
    mujoco.mj_forward(r.m, r.d)
    yaw, pitch, roll = ypr
    np.testing.assert_allclose(r.roll_pitch_yaw(), [roll, pitch, yaw], atol=1e-12)


def test_no_push_no_fall():
    _, _, res = _run_pushed(fall_drop_m=1.0)
    assert res.status == "ok" and res.n == 50


def test_body_sag_stops_the_run():
    """1.5 MPa cannot carry the robot; angles allowed to 90 deg, so only the sag (0.15 m) stops it."""
    cfg, robot, res = _run_pushed(supply_pressure=1.5, fall_angle_deg=90.0)
    assert res.status == "fell" and "sagged" in res.cause, res.cause
    sag = _cause_number(res.cause, r"sagged ([\d.]+) m")
    assert sag > 0.15
    z = res.xyz[:, 2]
    assert np.max(z[0] - z) <= 0.15                          # every logged tick still within the limit
    assert z[0] - robot.chassis_pos()[2] == pytest.approx(sag, abs=0.006)


def test_sag_limit_is_the_configured_one():
    _, _, res = _run_pushed(supply_pressure=1.5, fall_angle_deg=90.0, fall_drop_m=0.05)
    assert "limit 0.05 m" in res.cause and np.max(res.xyz[0, 2] - res.xyz[:, 2]) <= 0.05


def _lower_chassis(by: float):
    """Grow the chassis box downwards until its bottom is ``by`` m below the floor (a test rig)."""
    def edit(robot):
        g = robot.chassis_geom
        bottom = robot.chassis_pos()[2] + robot.m.geom_pos[g][2] - robot.m.geom_size[g][2]
        robot.m.geom_size[g][2] += bottom + by
        robot.m.geom_rbound[g] = float(np.linalg.norm(robot.m.geom_size[g]))
        robot.m.geom_aabb[g, 3:] = robot.m.geom_size[g]
        mujoco.mj_forward(robot.m, robot.d)
    return edit


def test_chassis_contact_stops_the_run():
    """With the angle and sag limits at their maximum only the chassis-floor contact can stop it."""
    _, robot, res = _run_pushed(robot_edit=_lower_chassis(0.02), fall_angle_deg=90.0, fall_drop_m=1.0)
    assert res.status == "fell" and res.cause == "chassis touched the ground at t=0.06 s", res.cause
    assert robot.chassis_touches_ground()
    _, robot, res = _run_pushed(robot_edit=_lower_chassis(-0.02), fall_angle_deg=90.0, fall_drop_m=1.0)
    assert res.status == "ok" and not robot.chassis_touches_ground()      # 2 cm clear: no contact


# ============================================================================= 4. metric maths

N_MIN = 1000                         # ticks per minute (60 s / 0.06 s)
N = 3 * N_MIN                        # a 3-minute run, 3000 ticks, t = 0 ... 179.94 s
GAIT_START, GAIT_PERIOD = 1.0, 2.0   # tracking window t >= 3.0 s (tick 50); speed window t >= 9 s (tick 150)
AMP = np.repeat([4.0, 1.0, 2.0], N_MIN)        # error amplitude [deg] per minute (shoulder; x2 thigh, x3 shank)
TYPE_SCALE = np.array([1.0, 2.0, 3.0])[JOINT_TYPE_INDEX]


def _synthetic(yaw0: float = 0.0) -> WalkResult:
    """Errors alternate +1 x AMP, -3 x AMP (mean square 5 AMP^2); before the window 100 deg (excluded)."""
    k = np.arange(N)
    t = k * TS
    s = np.where(k % 2 == 0, 1.0, -3.0)
    err_deg = (s * AMP)[:, None] * TYPE_SCALE[None, :]
    err_deg[:50] = 100.0
    q_ref = np.zeros((N, 18))
    q = np.deg2rad(err_deg)
    y_ref = np.zeros((N, 18))
    y = np.full((N, 18), 0.002)          # 2 mm in the window
    y[:50] = 1.0
    rpy = np.zeros((N, 3))
    rpy[:, 0] = np.deg2rad(np.where(k % 2 == 0, 1.0, -3.0))     # roll: RMS sqrt(5), peak 3 deg in the window
    rpy[:50, 0] = np.deg2rad(50.0)
    rpy[:, 1] = np.deg2rad(0.5)
    rpy[:, 2] = yaw0 + 1e-3 * t                                 # yaw drifts 1 mrad/s
    along = np.where(t >= 9.0 - 1e-9, 0.1 * (t - 9.0), 0.0)     # 0.1 m/s from t = 9 s
    side = 0.01 * t                                              # 1 cm/s to the left of the heading
    c, sn = math.cos(yaw0), math.sin(yaw0)
    xyz = np.zeros((N, 3))
    xyz[:, 0] = 3.0 + along * c - side * sn
    xyz[:, 1] = -1.0 + along * sn + side * c
    xyz[:, 2] = 0.73
    margin = np.full(N, 0.2)
    margin[1234] = 0.07
    theta = np.linspace(0.0, 15.0, N)
    cfg = walk_config({"duration": 180.0, "controller": "pid"})
    z = lambda *shape: np.zeros((N,) + shape)
    return WalkResult(cfg=cfg, t=t, q_ref=q_ref, q=q, y_ref=y_ref, y=y, u=z(18), u_hyd=z(18), rpy=rpy, xyz=xyz,
                      quat=z(4), margin=margin, contact=np.ones((N, 6), bool), feet=z(6, 3), foot_force=z(6),
                      qpos=z(7), theta_norm=theta, gait_period=GAIT_PERIOD, gait_start=GAIT_START)


@pytest.fixture(scope="module")
def metrics():
    return compute_metrics(_synthetic())


def test_tracking_rms_over_the_window_after_the_first_cycle(metrics):
    # window ticks 50..2999: 950 at AMP 4, 1000 at 1, 1000 at 2; mean square 5 AMP^2 (x type scale^2)
    ms = 5 * (950 * 16 + 1000 * 1 + 1000 * 4) / 2950
    for name, scale in (("shoulder", 1), ("thigh", 2), ("shank", 3)):
        assert metrics["tracking_rms_deg"][name] == pytest.approx(scale * math.sqrt(ms), rel=1e-12)
    assert metrics["joints"]["L1_shoulder"]["rms_deg"] == pytest.approx(math.sqrt(ms), rel=1e-12)
    assert metrics["joints"]["R3_shank"]["peak_deg"] == pytest.approx(3 * 3 * 4.0, rel=1e-12)   # 3 x AMP 4 x 3
    assert metrics["tracking_rms_mm"] == {"thigh": pytest.approx(2.0, rel=1e-12),
                                          "shank": pytest.approx(2.0, rel=1e-12)}


def test_by_minute_second_half_and_drift(metrics):
    # minute 0 holds the 50 excluded ticks at 100 deg (every type): (50 * 100^2 + 950 * 5 * 16 s^2) / 1000,
    # s the type scale: 576 (shoulder), 804 (thigh), 1184 (shank)
    by = metrics["tracking_rms_deg_by_minute"]
    assert by["shoulder"] == pytest.approx([24.0, math.sqrt(5), 2 * math.sqrt(5)], rel=1e-12)
    assert by["thigh"] == pytest.approx([math.sqrt(804), 2 * math.sqrt(5), 4 * math.sqrt(5)], rel=1e-12)
    assert by["shank"] == pytest.approx([math.sqrt(1184), 3 * math.sqrt(5), 6 * math.sqrt(5)], rel=1e-12)
    # the second half, t >= 90 s: 500 ticks at AMP 1 and 1000 at AMP 2 -> 5 (500 + 4000) / 1500 = 15
    assert metrics["tracking_rms_deg_second_half"]["shoulder"] == pytest.approx(math.sqrt(15), rel=1e-12)
    # drift: the last minute over the second (the first holds the start)
    assert metrics["drift_ratio"] == {k: pytest.approx(2.0, rel=1e-12) for k in ("shoulder", "thigh", "shank")}


def test_window_rms_is_half_open():
    res = _synthetic()
    assert window_rms(res, 60.0, 120.0)["shoulder"] == pytest.approx(math.sqrt(5), rel=1e-12)
    assert window_rms(res, 59.94, 60.0)["thigh"] == pytest.approx(2 * 3 * 4.0, rel=1e-12)   # tick 999 alone
    assert window_rms(res, 60.0, 60.06)["thigh"] == pytest.approx(2 * 1 * 1.0, rel=1e-12)   # tick 1000 alone
    assert window_rms(res, 200.0, 260.0)["shoulder"] is None


def test_two_minute_run_has_no_drift_ratio():
    res = _synthetic()
    keep = res.t < 120.0 - 1e-9
    for name in ("t", "q_ref", "q", "y_ref", "y", "u", "u_hyd", "rpy", "xyz", "quat", "margin", "contact",
                 "feet", "foot_force", "qpos", "theta_norm"):
        setattr(res, name, getattr(res, name)[keep])
    m = compute_metrics(res)
    assert m["drift_ratio"] is None and len(m["tracking_rms_deg_by_minute"]["shoulder"]) == 2


@pytest.mark.parametrize("yaw0", [0.0, math.pi / 2, -2.5])
def test_speed_distance_lateral_and_yaw_drift(yaw0):
    m = metrics_of = compute_metrics(_synthetic(yaw0))
    t_end = (N - 1) * TS
    assert metrics_of["sim_time_s"] == pytest.approx(N * TS, rel=1e-12)      # the state after the last tick
    assert m["mean_speed_mps"] == pytest.approx(0.1, rel=1e-9)                # from t = 9 s only
    assert m["distance_m"] == pytest.approx(0.1 * (t_end - 9.0), rel=1e-9)
    assert m["lateral_drift_m"] == pytest.approx(0.01 * t_end, rel=1e-9)
    assert m["yaw_drift_deg"] == pytest.approx(math.degrees(1e-3 * t_end), rel=1e-9)


def test_attitude_margin_and_theta_metrics(metrics):
    assert metrics["roll_deg"]["rms"] == pytest.approx(math.sqrt(5), rel=1e-12)
    assert metrics["roll_deg"]["peak"] == pytest.approx(3.0, rel=1e-12)
    assert metrics["pitch_deg"] == {"rms": pytest.approx(0.5, rel=1e-12), "peak": pytest.approx(0.5, rel=1e-12)}
    assert metrics["min_margin_m"] == pytest.approx(0.07)
    assert metrics["theta_norm_max"] == pytest.approx(15.0)


def test_backward_walk_speed_is_positive_along_its_heading():
    res = _synthetic()
    res.cfg = walk_config({"duration": 180.0, "controller": "pid", "direction": "backward"})
    res.xyz[:, 0] = 3.0 - (res.xyz[:, 0] - 3.0)            # moving towards -x
    m = compute_metrics(res)
    assert m["mean_speed_mps"] == pytest.approx(0.1, rel=1e-9) and m["distance_m"] > 17.0


# ============================================================================= 5. RAFC and PID by hand

def _rafc(**kw):
    from comet_sim.controllers.rafc import RAFC
    from comet_sim.controllers.registry import RAFCParams
    return RAFC(RAFCParams(**kw), ts=TS)


def _r(c, ref):
    return np.tile(ref, (c.horizon + 1, 1))


def test_rafc_incremental_output_by_hand():
    """Fixed table (no adaptation, no compensation): near the centre theta(0)^T xi = 3 (x_e + x_d)."""
    c = _rafc(adaptation=False, compensation=False)
    y = np.zeros(18)
    e0 = 0.2 / c.se                               # x_e = 0.2, x_d = 0 on the first tick
    c.reset(y)
    step = c.os * 3 * 0.2
    c.step(y, _r(c, e0))
    np.testing.assert_allclose(c.u_fb, step, rtol=1e-12)
    np.testing.assert_allclose(c.u, step, rtol=1e-12)
    c.step(y, _r(c, e0))                          # the same error: the same increment again
    np.testing.assert_allclose(c.u_fb, 2 * step, rtol=1e-12)
    d = 0.05 * TS / c.sd                          # raise the error: x_d = 0.05, x_e = 0.2 + se d
    c.step(y, _r(c, e0 + d))
    np.testing.assert_allclose(c.u_fb, 2 * step + c.os * 3 * (0.2 + c.se * d + 0.05), rtol=1e-12)
    c.step(y, _r(c, np.zeros(18)))                # back to zero error: x_e = 0, x_d < 0
    x_d = c.sd * (-(e0 + d)) / TS
    assert np.all(x_d < -1)                       # saturates at the edge set NB: the increment is 3 x -1
    np.testing.assert_allclose(c.u_fb, 2 * step + c.os * 3 * (0.2 + c.se * d + 0.05) - 3 * c.os, rtol=1e-12)


def test_rafc_memberships_and_first_adaptation_step_by_hand():
    from comet_sim.controllers.rafc import riccati_p
    c = _rafc(compensation=False)                 # incremental form, adaptation on
    y = np.zeros(18)
    e0 = 0.2 / c.se
    c.reset(y)
    th0 = c.theta.copy()
    c.step(y, _r(c, e0))
    # x_e = 0.2 lies between the sets at 0 (index 3) and 1/3 (index 4): memberships 0.4 and 0.6
    xi = np.zeros(49)
    xi[3 * 7 + 3], xi[4 * 7 + 3] = 0.4, 0.6
    np.testing.assert_allclose(c.xi, np.tile(xi, (18, 1)), atol=1e-12)
    # e_bar = Se (p21 e + p22 edot), edot = 0 on the first tick; P from eq. 11 per joint type
    p21 = np.array([riccati_p(k1, k2, r, rho)[1, 0] for k1, k2, r, rho in
                    zip(c.params.k1, c.params.k2, c.params.r_weight, c.params.rho)])[JOINT_TYPE_INDEX]
    e_bar = c.se * p21 * e0
    np.testing.assert_allclose(c.e_bar, e_bar, rtol=1e-12)
    # |theta(0)| = sqrt(232) < M0 = 20: no leakage; theta(1) = theta(0) + Ts gamma xi e_bar
    np.testing.assert_allclose(c.theta, th0 + TS * c.gamma[:, None] * xi[None, :] * e_bar[:, None], atol=1e-12)
    # Fig. 9 order: the output uses the adapted table: os (0.6 x 1 + Ts gamma e_bar (0.4^2 + 0.6^2))
    np.testing.assert_allclose(c.u_fb, c.os * (0.6 + TS * c.gamma * e_bar * 0.52), rtol=1e-12)


def test_rafc_delay_compensation_adds_eta_times_the_preview_error():
    c = _rafc(adaptation=False)                    # preview 1: u_hyd = eta (r(k+1) - y(k))
    y = np.zeros(18)
    c.reset(y)
    r = np.zeros((c.horizon + 1, 18))
    r[0] = 0.01
    r[1] = 0.03
    c.step(y, r)
    np.testing.assert_allclose(c.u_hyd, c.eta * 0.03, rtol=1e-12)
    np.testing.assert_allclose(c.u, np.clip(c.u_fb + c.eta * 0.03, -1, 1), rtol=1e-12)


def test_pid_discrete_law_by_hand():
    from comet_sim.controllers.pid import PID
    from comet_sim.controllers.registry import PIDParams
    kp, ki, kd, tf = 2.0, 3.0, 0.5, 0.12
    c = PID(PIDParams(kp=kp, ki=ki, kd=kd, tf=tf, tt=0.5), ts=TS)
    c.reset(np.zeros(18))
    y = np.zeros(18)
    e = [0.01, 0.03, 0.02]
    i_state, d_state, prev = 0.0, 0.0, None
    for ek in e:
        u = c.step(y, np.full((c.horizon + 1, 18), ek)).u
        de = 0.0 if prev is None else ek - prev
        prev = ek
        d_state = tf / (tf + TS) * d_state + kd / (tf + TS) * de     # filtered derivative
        want = kp * ek + i_state + d_state                            # integral of the past ticks
        i_state += ki * TS * ek                                       # unsaturated: no back-calculation
        np.testing.assert_allclose(u, want, rtol=1e-12)


@pytest.mark.parametrize("terrain", ["flat", "rough", "slope", "steps", "obstacles", "course"])
def test_chassis_screen_never_misses_a_ground_contact(terrain):
    """The batch asks the contact list only where the vectorised screen says the chassis box may
    touch: over every terrain and random chassis poses (positions along the course, heights from
    30 cm into the ground to 50 cm above, tilts to 60 deg), a contact the list has is never
    screened out, and on flat ground a box 1 cm clear is screened out."""
    from comet_sim.sim.termination import chassis_may_touch
    robot = Comet3(PlantConfig(terrain=terrain, seed=3))
    m, d = robot.m, robot.d
    half, top = robot.chassis_ground_bound()
    assert math.isfinite(top)
    rng = np.random.default_rng(7)
    g = robot.chassis_geom
    touching = screened_out = 0
    for _ in range(400):
        d.qpos[:2] = rng.uniform([-1.0, -1.5], [10.0, 1.5])
        d.qpos[2] = robot.m.geom_size[g][2] + rng.uniform(-0.3, 0.5)
        ax = rng.normal(size=3)
        ang = rng.uniform(0.0, math.radians(60.0))
        d.qpos[3:7] = np.r_[math.cos(ang / 2), math.sin(ang / 2) * ax / np.linalg.norm(ax)]
        mujoco.mj_forward(m, d)
        may = chassis_may_touch(d.geom_xpos[g, 2:3], d.geom_xmat[g][None, 6:9], half[None], np.array([top]))[0]
        if robot.chassis_touches_ground():
            touching += 1
            assert may, (terrain, d.qpos[:7].tolist())
        screened_out += not may
        if terrain == "flat":
            lowest = d.geom_xpos[g, 2] - np.abs(d.geom_xmat[g][6:9]) @ half
            assert may == (lowest <= top + 1e-4)
            if lowest > 0.01:
                assert not may
    assert touching > 20
    if terrain in ("flat", "rough"):         # the others' bound is their highest feature: few clear it
        assert screened_out > 20


def test_chassis_screen_bound_is_infinite_where_it_cannot_bound():
    """A chassis geom that is not a box, or a tilted floor plane, leaves the contact list to decide."""
    robot = Comet3(PlantConfig())
    robot.m.geom_type[robot.chassis_geom] = mujoco.mjtGeom.mjGEOM_SPHERE
    assert robot.chassis_ground_bound()[1] == math.inf
    robot = Comet3(PlantConfig())
    robot.m.geom_quat[robot.floor_geom] = [math.cos(0.05), math.sin(0.05), 0.0, 0.0]
    mujoco.mj_forward(robot.m, robot.d)
    assert robot.chassis_ground_bound()[1] == math.inf

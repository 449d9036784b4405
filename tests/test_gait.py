"""Gait generator: contact, stability, speed, smoothness, start/stop, turning, config errors."""
import numpy as np
import pytest

from comet_sim.base.config import ConfigError, from_dict, loads_toml
from comet_sim.gaits import geometry
from comet_sim.gaits.gait import (TETRAPOD_SEQUENCE, TETRAPOD_SEQUENCE_RIGHT, GaitConfig, GaitPlan,
                        bump, cycloid, min_feet_down, rank_sequences, same_sequence, smoothstep5)
from comet_sim.gaits.ik import legs_ik
from comet_sim.sim.scenario import walk_config

G = geometry.leg_geometry()
WALK = 12.0  # s at full speed between the start and the stop ramps


def run_plan(cfg, walk=WALK):
    stop = cfg.start_ramp + walk
    return GaitPlan(cfg, duration=stop + cfg.stop_ramp + cfg.period + 2.0, stop_time=stop)


def sample_times(plan, dt):
    """A grid plus every phase boundary and the instants just before/after it."""
    ev = plan.event_times()
    t = np.concatenate([np.arange(0.0, plan.duration, dt), ev, ev - 1e-9, ev + 1e-9])
    return np.unique(np.clip(t, 0.0, plan.duration))


def test_defaults():
    c = GaitConfig()
    assert c.gait == "tetrapod" and c.direction == "forward"
    assert c.speed == 0.0833 == walk_config().speed      # one default: the paper's 300 m/h, rounded
    assert c.duty == pytest.approx(2 / 3) and c.period == 6.0 and c.step_height == 0.10
    assert c.stroke == pytest.approx(c.speed * 4.0)
    assert same_sequence(c.sequence, TETRAPOD_SEQUENCE)
    assert sorted(l for g in c.sequence for l in g) == sorted(geometry.LEGS)


def test_swing_pairs_maximise_static_margin():
    """Exhaustive search over all 30 tetrapod sequences picks the default pairs."""
    ranked = rank_sequences()
    assert len(ranked) == 30
    best_margin = ranked[0][0]
    assert same_sequence(ranked[0][3], TETRAPOD_SEQUENCE) or same_sequence(ranked[0][3], TETRAPOD_SEQUENCE_RIGHT)
    assert best_margin > 0.5
    # straight walking: the two orders of the winning pairs tie exactly
    ours = [r for r in ranked if same_sequence(r[3], TETRAPOD_SEQUENCE)][0]
    assert ours[0] == pytest.approx(best_margin, abs=1e-9)
    # a pair at one end of the body (L1+R1) leaves the CoM on/outside the support edge
    assert ranked[-1][0] <= 0.0
    # turning breaks the tie: left turns -> TETRAPOD_SEQUENCE, right turns -> its mirror
    assert same_sequence(rank_sequences(yaw_rate=0.02)[0][3], TETRAPOD_SEQUENCE)
    assert same_sequence(rank_sequences(yaw_rate=-0.02)[0][3], TETRAPOD_SEQUENCE_RIGHT)
    assert same_sequence(GaitConfig(yaw_rate=-0.02).sequence, TETRAPOD_SEQUENCE_RIGHT)


@pytest.mark.parametrize("direction", ["forward", "backward"])
def test_tetrapod_four_feet_down_and_margin(direction):
    cfg = GaitConfig(direction=direction)
    plan = run_plan(cfg)
    t = sample_times(plan, 0.02)
    feet, contact = plan.feet_and_contact(t)
    assert contact.sum(axis=1).min() >= 4
    assert (contact.sum(axis=1) == 4).any()
    m = plan.margins(t)
    assert m.min() >= 0.25, m.min()
    legs_ik(feet)  # every target reachable


def test_tetrapod_margin_when_turning():
    for w in (0.03, -0.03):
        plan = run_plan(GaitConfig(yaw_rate=w))
        t = sample_times(plan, 0.05)
        assert plan.contact(t).sum(axis=1).min() >= 4
        assert plan.margins(t).min() >= 0.25


@pytest.mark.parametrize("gait,down", [("wave", 5), ("tripod", 3)])
def test_wave_and_tripod_from_same_generator(gait, down):
    cfg = GaitConfig(gait=gait)
    plan = run_plan(cfg)
    t = sample_times(plan, 0.02)
    feet, contact = plan.feet_and_contact(t)
    assert contact.sum(axis=1).min() == down
    assert plan.margins(t).min() > 0.0
    legs_ik(feet)
    assert min_feet_down(cfg.sequence, cfg.duty) == down


def _stance_velocity(cfg, plan, h):
    """Feet at t and t+h over the cruise, their finite-difference velocity, and the stance mask."""
    t = np.arange(cfg.start_ramp + 0.01, plan.stop_time - 0.01, 0.05)
    f0, c0 = plan.feet_and_contact(t)
    f1, c1 = plan.feet_and_contact(t + h)
    return f0, f1, (f1 - f0) / h, c0 & c1


@pytest.mark.parametrize("direction,speed", [("forward", 300 / 3600), ("backward", 300 / 3600),
                                             ("forward", 0.05), ("backward", 0.12)])
def test_stance_feet_move_backward_at_commanded_speed(direction, speed):
    cfg = GaitConfig(direction=direction, speed=speed)
    plan = run_plan(cfg, walk=3 * cfg.period)
    f0, f1, v, st = _stance_velocity(cfg, plan, 1e-3)
    assert st.sum() > 0.6 * st.size
    vx = speed if direction == "forward" else -speed
    # stance: the foot moves opposite to the body, along x only, at exactly the commanded speed
    assert np.abs(v[st][:, 0] + vx).max() < 1e-9
    assert np.abs(v[st][:, 1:]).max() < 1e-9
    # stance feet move backward relative to the body when walking forward, and vice versa
    assert np.all(np.sign(v[st][:, 0]) == -np.sign(vx))


def test_turning_stance_feet_rotate_about_chassis():
    w = 0.03
    cfg = GaitConfig(yaw_rate=w)
    plan = run_plan(cfg)
    f0, f1, v, st = _stance_velocity(cfg, plan, 1e-4)
    p = 0.5 * (f0 + f1)
    # body-frame velocity of a ground-fixed point: -(v_body + omega x p)
    expect = np.stack([-cfg.vx + w * p[..., 1], -w * p[..., 0], 0 * p[..., 0]], axis=-1)
    assert np.abs(v[st] - expect[st]).max() < 1e-6
    assert plan.body_pose(plan.stop_time)[2] == pytest.approx(w * (plan.stop_time - cfg.start_ramp / 2))


def test_swing_profiles_rest_at_both_ends():
    e = 1e-6
    for f in (cycloid, bump):
        for tau in (0.0, 1.0):
            d1 = (f(tau + e) - f(tau - e)) / (2 * e)
            d2 = (f(tau + e) - 2 * f(tau) + f(tau - e)) / e ** 2
            assert abs(d1) < 1e-9 and abs(d2) < 1e-4
    assert cycloid(1.0) == pytest.approx(1.0) and bump(0.5) == pytest.approx(1.0)
    assert smoothstep5(0.0) == 0.0 and smoothstep5(1.0) == 1.0


def _derivs(a, dt):
    v = np.diff(a, axis=0) / dt
    acc = np.diff(a, 2, axis=0) / dt ** 2
    return v, acc


@pytest.mark.parametrize("cfg", [GaitConfig(), GaitConfig(direction="backward"),
                                 GaitConfig(yaw_rate=0.02), GaitConfig(gait="tripod")],
                         ids=["tetrapod", "backward", "turning", "tripod"])
def test_references_smooth_through_boundaries_start_and_stop(cfg):
    """Joint and cylinder references: continuous, bounded velocity and acceleration.

    A step in position or velocity anywhere (phase boundary, start, stop) would
    make the finite-difference velocity or acceleration grow as the sampling
    is refined; here they converge.
    """
    plan = run_plan(cfg, walk=2 * cfg.period)
    peaks = {}
    for dt in (0.004, 0.002):
        t = np.arange(0.0, plan.duration, dt)
        q = legs_ik(plan.feet(t))
        y = geometry.joint_to_sensor(q)
        out = []
        for a in (q, y):
            v, acc = _derivs(a, dt)
            jerk_step = np.abs(np.diff(acc, axis=0)).max()  # acceleration is continuous too
            out.append((np.abs(v).max(axis=(0, 1)), np.abs(acc).max(axis=(0, 1)), jerk_step))
        peaks[dt] = out
    for k in range(2):
        v1, a1, j1 = peaks[0.004][k]
        v2, a2, j2 = peaks[0.002][k]
        assert np.all(np.abs(v2 - v1) <= 0.01 * v1 + 1e-6)
        assert np.all(np.abs(a2 - a1) <= 0.05 * a1 + 1e-4)
        assert j2 < 0.6 * j1 + 1e-6  # shrinks with dt: no acceleration step
    vq, aq, _ = peaks[0.002][0]
    if cfg.gait == "tetrapod":  # rad/s, rad/s^2 (turning adds the yaw to the shoulder swing)
        assert vq.max() < (0.8 if cfg.yaw_rate == 0 else 1.0) and aq.max() < (1.6 if cfg.yaw_rate == 0 else 2.0)
    vy, ay, _ = peaks[0.002][1]
    assert vy[1:].max() < 0.06 and ay[1:].max() < 0.2  # m/s, m/s^2 of the cylinders


def test_start_and_stop_in_the_standing_pose():
    cfg = GaitConfig()
    plan = run_plan(cfg)
    dt = 0.01
    t0 = np.array([0.0, dt, 2 * dt])
    q = legs_ik(plan.feet(t0))
    assert np.abs(q[0] - G.stand_q).max() < 1e-12
    assert np.abs(np.diff(q, axis=0)).max() / dt < 1e-3  # starts at rest
    te = plan.end_time + np.array([0.0, dt, 1.0])
    assert te[-1] <= plan.duration
    fe, ce = plan.feet_and_contact(te)
    assert ce.all()
    assert np.abs(legs_ik(fe) - G.stand_q).max() < 1e-9
    # the body has stopped: ramp back to zero
    assert plan.ramp(plan.stop_time + cfg.stop_ramp) == 0.0
    # standing still when not commanded to move: no steps at all
    still = GaitPlan(GaitConfig(speed=0.0), duration=20.0)
    assert still.contact(np.arange(0, 20, 0.1)).all()


def test_steady_gait_is_periodic():
    cfg = GaitConfig()
    plan = GaitPlan(cfg, duration=40.0)
    t = np.arange(12.0, 18.0, 0.1)
    assert np.abs(plan.feet(t + cfg.period) - plan.feet(t)).max() < 1e-9
    f = plan.feet(t)
    # stance x offsets span +-stroke/2 around the standing point
    dx = f[..., 0] - legs_ik_neutral()[..., 0]
    assert dx.max() == pytest.approx(cfg.stroke / 2, abs=0.02) and dx.min() == pytest.approx(-cfg.stroke / 2, abs=0.02)


def legs_ik_neutral():
    from comet_sim.gaits.ik import legs_fk
    return legs_fk(G.stand_q)


# ---------------------------------------------------------------- bad input
@pytest.mark.parametrize("data,field", [
    ({"gait": "crawl"}, "gait"),
    ({"direction": "sideways"}, "direction"),
    ({"duty_factor": 0.5}, "duty_factor"),                  # tetrapod: 2 feet down
    ({"gait": "tripod", "duty_factor": 0.45}, "duty_factor"),
    ({"gait": "wave", "duty_factor": 0.4}, "duty_factor"),
    ({"duty_factor": 1.0}, "duty_factor"),
    ({"stride": 2.0}, "stride"),                              # foot unreachable
    ({"stride": 0.3, "cycle_time": 6.0}, "stride"),           # inconsistent
    ({"speed": 0.4}, "speed"),                                # not reachable at 6 s cycle time
    ({"speed": 0.15, "cycle_time": 12.0}, "cycle_time"),   # the cycle time given sets the stroke
    ({"step_height": 0.3}, "step_height"),
    ({"step_height": 0.0}, "step_height"),
    ({"yaw_rate": 0.3}, "yaw_rate"),
    ({"speed": -0.1}, "speed"),
    ({"max_joint_rate": 0.5}, "speed"),
    ({"cycle_time": 0.2}, "cycle_time"),
    ({"bogus": 1}, "bogus"),
])
def test_bad_input_is_a_config_error_naming_the_field(data, field):
    with pytest.raises(ConfigError) as ei:
        from_dict(GaitConfig, data)
    assert ei.value.field == field
    if field not in ("gait", "direction", "bogus") and "disagrees" not in str(ei.value):
        assert "allowed range" in str(ei.value)


def test_config_from_toml_and_nested_prefix():
    cfg = from_dict(GaitConfig, loads_toml('gait = "wave"\nspeed = 0.05\ncycle_time = 8.0\n'))
    assert cfg.gait == "wave" and cfg.period == 8.0 and cfg.stroke == pytest.approx(0.05 * 8 * 5 / 6)
    cfg = from_dict(GaitConfig, {"stride": 0.4})
    assert cfg.period == pytest.approx(0.4 / cfg.speed)
    with pytest.raises(ConfigError) as ei:
        from_dict(GaitConfig, {"step_height": 0.4}, prefix="gait")
    assert ei.value.field == "gait.step_height"
    # the reported upper bound is itself accepted, slightly above is not
    with pytest.raises(ConfigError) as ei:
        GaitConfig(step_height=0.25)
    hmax = float(str(ei.value).rsplit(", ", 1)[1].split("]")[0])
    GaitConfig(step_height=hmax * 0.999)


def test_margin_with_the_models_centre_of_mass():
    """The MJCF's whole-robot CoM (standing) sits a little behind the chassis origin; still >= 0.25 m."""
    mujoco = pytest.importorskip("mujoco")
    from comet_sim.models import path
    m = mujoco.MjModel.from_xml_path(str(path("comet3/scene.xml")))
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key("stand").id)
    mujoco.mj_forward(m, d)
    b = m.body("chassis").id
    com = (d.subtree_com[b] - d.xpos[b]) @ d.xmat[b].reshape(3, 3)
    for direction in ("forward", "backward"):
        cfg = GaitConfig(direction=direction, com_xy=(float(com[0]), float(com[1])))
        plan = run_plan(cfg)
        assert plan.margins(sample_times(plan, 0.05)).min() >= 0.25


def test_gaits_package_does_not_import_mujoco():
    import subprocess
    import sys
    code = ("import sys, comet_sim.gaits.ik, comet_sim.gaits.gait, comet_sim.gaits.stability, comet_sim.gaits.reference; "
            "sys.exit(1 if 'mujoco' in sys.modules else 0)")
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0


# --------------------------------------------------------------------------- mirrored blocks
def test_mirror_every_alternates_the_sequence_and_keeps_the_stance_centred():
    plain = GaitPlan(GaitConfig(), duration=60.0, start_time=1.0)
    alt = GaitPlan(GaitConfig(mirror_every=1), duration=60.0, start_time=1.0)
    T = plain.T
    t = np.arange(8.0, 50.0, 0.03)
    assert np.allclose(plain.body_pose(t), alt.body_pose(t))          # the body does the same
    # the middle pair fires alike; the corner pairs swap their slots every other cycle
    for leg in ("L2", "R2"):
        assert np.allclose(plain.swing_intervals(leg), alt.swing_intervals(leg))
    lo_l1 = alt.swing_intervals("L1")[:, 0] - 1.0
    slots = np.round((lo_l1 / T) % 1.0 * 3).astype(int)
    assert list(slots[:4]) == [2, 1, 2, 1]
    assert np.allclose(alt.swing_intervals("L1"), alt.swing_intervals("R3"))    # pairs kept
    # every swing lands where the body will be at the middle of the coming stance: the stance
    # foot passes the leg's neutral point there, in the chassis frame
    for i in range(6):
        iv = alt.swing_intervals(i)
        for (lo, td), (lo_next, _) in zip(iv[2:-2], iv[3:-1]):
            mid = (td + lo_next) / 2.0
            assert np.allclose(alt.feet(mid)[0, i, :2], alt.neutral[i, :2], atol=1e-9)
    # four feet down at all times, and the static margin no smaller than the plain gait's
    assert alt.contact(t).sum(axis=-1).min() == 4
    assert alt.margins(t).min() >= plain.margins(t).min() - 1e-9


def test_mirror_every_zero_is_the_plain_schedule_and_its_reach_is_checked():
    a = GaitPlan(GaitConfig(), duration=40.0)
    b = GaitPlan(GaitConfig(mirror_every=0), duration=40.0)
    t = np.arange(0.0, 40.0, 0.06)
    assert np.array_equal(a.feet(t), b.feet(t))
    GaitConfig(speed=0.17)                           # reachable with the plain order...
    with pytest.raises(ConfigError) as e:            # ...but the longer stances of the mirrored blocks are not
        GaitConfig(speed=0.19, mirror_every=1)
    assert e.value.field == "speed"
    with pytest.raises(ConfigError) as again:        # refused again from the cache, the same error
        GaitConfig(speed=0.19, mirror_every=1)
    assert str(again.value) == str(e.value)
    with pytest.raises(ConfigError, match=r"mirror_every: 21 is outside the allowed range \[0, 20\]"):
        GaitConfig(mirror_every=21)

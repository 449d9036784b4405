"""Leg FK/IK: closed-form round trip (hypothesis), limits and errors, FK against MuJoCo."""
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from comet_sim.gaits import geometry
from comet_sim.gaits.ik import IKError, leg_fk, leg_ik, legs_fk, legs_ik

G = geometry.leg_geometry()


def _q_within_limits(u):
    return G.lower + (G.upper - G.lower) * np.asarray(u)


unit = st.floats(0.0, 1.0, allow_nan=False)


@settings(max_examples=300, deadline=None)
@given(leg=st.sampled_from(geometry.LEGS), u=st.tuples(unit, unit, unit))
def test_ik_round_trip_over_reachable_workspace(leg, u):
    # every point of the reachable workspace is FK of some q within the limits
    q = _q_within_limits(u)
    p = leg_fk(leg, q)
    q_ik = leg_ik(leg, p)
    assert np.abs(leg_fk(leg, q_ik) - p).max() < 1e-9
    assert np.abs(q_ik - q).max() < 1e-7  # unique solution within the limits


@settings(max_examples=100, deadline=None)
@given(leg=st.sampled_from(geometry.LEGS),
       d=st.tuples(st.floats(-0.6, 0.6), st.floats(-0.6, 0.6), st.floats(-0.3, 0.25)))
def test_fk_ik_on_cartesian_targets_near_stance(leg, d):
    """Cartesian targets around the standing foot: either reachable (round trip) or IKError."""
    i = geometry.leg_index(leg)
    p = legs_fk(G.stand_q)[i] + np.array(d)
    try:
        q = leg_ik(leg, p)
    except IKError as e:
        assert e.leg == leg and np.allclose(e.target, p)
        return
    assert np.all(q >= G.lower - 1e-9) and np.all(q <= G.upper + 1e-9)
    assert np.abs(leg_fk(leg, q) - p).max() < 1e-9


def test_vectorised_batch_matches_single():
    rng = np.random.default_rng(1)
    q = _q_within_limits(rng.random((50, 6, 3)))
    p = legs_fk(q)
    assert p.shape == (50, 6, 3)
    q2 = legs_ik(p)
    assert np.abs(legs_fk(q2) - p).max() < 1e-9
    for i, leg in enumerate(geometry.LEGS):
        assert np.allclose(leg_fk(leg, q[:, i]), p[:, i], atol=1e-15)
        assert np.allclose(leg_ik(leg, p[:, i]), q2[:, i], atol=1e-12)


def test_standing_pose_numbers():
    p = legs_fk(G.stand_q)
    d = p - G.hip
    assert np.allclose(np.hypot(d[:, 0], d[:, 1]), 0.581, atol=1e-3)
    assert np.allclose(d[:, 2], -0.694, atol=1e-3)
    assert np.allclose(G.stand_height, -d[0, 2] + G.foot_radius, atol=1e-12)
    assert np.abs(legs_ik(p) - G.stand_q).max() < 1e-12


def test_out_of_reach_raises_naming_leg_target_limit():
    p = np.array([4.0, 2.0, -0.5])
    with pytest.raises(IKError) as ei:
        leg_ik("L1", p)
    e = ei.value
    assert e.leg == "L1" and np.allclose(e.target, p)
    assert "out of reach" in e.limit and "L1" in str(e) and "4.0000" in str(e)


def test_joint_limit_is_never_clamped():
    # a target just beyond the thigh upper limit (foot lifted a bit too high)
    q = G.stand_q[1].copy()
    q[1] = G.upper[1] + 1e-6
    with pytest.raises(IKError) as ei:
        leg_ik("L2", leg_fk("L2", q))
    assert "thigh" in ei.value.limit and "30.700" in ei.value.limit
    q = G.stand_q[4].copy()
    q[0] = G.lower[0] - 1e-4
    with pytest.raises(IKError, match="shoulder"):
        leg_ik("R2", leg_fk("R2", q))
    q = G.stand_q[0].copy()
    q[2] = G.lower[2] - 1e-5
    with pytest.raises(IKError, match="shank"):
        leg_ik("L1", leg_fk("L1", q))
    # exactly at a limit is fine
    q = np.array([G.upper[0], G.lower[1], G.upper[2]])
    assert np.abs(leg_ik("R3", leg_fk("R3", q)) - q).max() < 1e-9


def test_batch_error_reports_first_bad_sample_and_leg():
    p = np.repeat(legs_fk(G.stand_q)[None], 5, axis=0)
    p[3, 4, 2] += 0.5  # R2 far too high at sample 3
    with pytest.raises(IKError) as ei:
        legs_ik(p)
    assert ei.value.leg == "R2" and ei.value.index == (3, 4) and ei.value.count == 1


def test_singular_and_bad_names():
    with pytest.raises(IKError, match="shoulder-yaw axis"):
        leg_ik("L2", G.hip[1] + [0, 0, -0.5])
    with pytest.raises(ValueError):
        leg_fk("L4", np.zeros(3))
    with pytest.raises(ValueError):
        legs_ik(np.zeros((6, 2)))


def test_fk_matches_mujoco_foot_site():
    mujoco = pytest.importorskip("mujoco")
    from comet_sim.models import path
    m = mujoco.MjModel.from_xml_path(str(path("comet3/scene.xml")))
    d = mujoco.MjData(m)
    chassis = m.body("chassis").id
    adr = np.array([[m.jnt_qposadr[m.joint(f"{leg}_{j}").id] for j in geometry.JOINT_TYPES]
                    for leg in geometry.LEGS])
    sites = [m.site(f"{leg}_foot").id for leg in geometry.LEGS]
    rng = np.random.default_rng(7)
    worst = 0.0
    for _ in range(100):
        q = _q_within_limits(rng.random((6, 3)))
        d.qpos[:] = m.qpos0
        # a random chassis pose too: the comparison is in the chassis frame
        d.qpos[0:3] = rng.normal(size=3)
        quat = rng.normal(size=4)
        d.qpos[3:7] = quat / np.linalg.norm(quat)
        d.qpos[adr] = q
        mujoco.mj_kinematics(m, d)
        R = d.xmat[chassis].reshape(3, 3)
        site = (d.site_xpos[sites] - d.xpos[chassis]) @ R  # R^T (x - o), row-wise
        worst = max(worst, np.abs(site - legs_fk(q)).max())
    assert worst < 1e-6, worst

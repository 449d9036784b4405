"""Reference pipeline: gait time -> feet -> joints -> cylinder lengths, precomputed at Ts."""
import numpy as np
import pytest

from comet_sim.gaits import geometry
from comet_sim.gaits.gait import GaitConfig
from comet_sim.gaits.ik import legs_fk
from comet_sim.gaits.reference import JOINT_NAMES, TS, ReferencePipeline

G = geometry.leg_geometry()


@pytest.fixture(scope="module")
def pipe():
    return ReferencePipeline(GaitConfig(), ts=TS, horizon=3, stop_time=24.0)


def test_shapes_and_layout(pipe):
    n = pipe.K + pipe.D
    assert pipe.ts == 0.06 and pipe.D == 3
    assert pipe.K == int(np.floor(pipe.duration / 0.06 + 1e-9)) + 1 and pipe.t[pipe.K - 1] <= pipe.duration
    assert pipe.sensor.shape == (n, 18) and pipe.joint.shape == (n, 18)
    assert pipe.q.shape == (n, 6, 3) and pipe.y.shape == (n, 6, 3) and pipe.feet.shape == (n, 6, 3)
    assert pipe.contact.shape == (n, 6) and pipe.contact.dtype == bool and pipe.margin.shape == (n,)
    assert JOINT_NAMES[:4] == ("L1_shoulder", "L1_thigh", "L1_shank", "L2_shoulder") and len(JOINT_NAMES) == 18
    assert np.shares_memory(pipe.joint, pipe.q)
    # the chain: feet = FK(q), sensor = joint_to_sensor(q) and back
    assert np.abs(legs_fk(pipe.q) - pipe.feet).max() < 1e-9
    assert np.array_equal(pipe.y, geometry.joint_to_sensor(pipe.q))
    assert np.abs(geometry.sensor_to_joint(pipe.y) - pipe.q).max() < 1e-9
    assert np.allclose(pipe.feet, pipe.plan.feet(pipe.t))


def test_lookahead_window(pipe):
    for k in (0, 100, pipe.K - 1):
        s, j = pipe.at(k)
        assert s.shape == (4, 18) and j.shape == (4, 18)
        assert np.array_equal(s, pipe.sensor[k:k + 4]) and np.array_equal(j, pipe.joint[k:k + 4])
        assert pipe.contact_at(k).shape == (4, 6)
    s0, _ = pipe.at(10)
    s1, _ = pipe.at(11)
    assert np.array_equal(s0[1:], s1[:-1])  # r(k+1) seen at k is r(k+1) seen at k+1
    assert np.array_equal(pipe.ahead(1)[10], pipe.sensor[11])
    with pytest.raises(IndexError):
        pipe.at(pipe.K)
    with pytest.raises(ValueError):
        pipe.ahead(4)


def test_sampled_references_smooth_and_bounded(pipe):
    """At the control period: no jumps, bounded rates, start and end at rest in the standing pose."""
    ts = pipe.ts
    for a, vmax, amax in ((pipe.q, 0.8, 1.6), (pipe.y[..., 1:], 0.06, 0.2)):
        v = np.diff(a, axis=0) / ts
        acc = np.diff(a, 2, axis=0) / ts ** 2
        assert np.abs(v).max() < vmax and np.abs(acc).max() < amax
    assert np.abs(pipe.q[0] - G.stand_q).max() < 1e-12
    assert np.abs(pipe.q[-1] - G.stand_q).max() < 1e-9
    assert np.abs(pipe.q[1] - pipe.q[0]).max() < 1e-3  # C2 start: the first lift is ~3e-4 rad
    assert np.abs(pipe.q[-1] - pipe.q[-2]).max() < 1e-12


def test_contact_and_margin_over_the_run(pipe):
    assert pipe.contact.sum(axis=1).min() >= 4
    assert pipe.margin.min() >= 0.25
    assert pipe.contact[0].all() and pipe.contact[-1].all()


def test_walk_without_stop_and_standing_lead_in():
    p = ReferencePipeline(GaitConfig(direction="backward"), horizon=1, duration=15.0, start_time=3.0)
    assert p.K == 251
    k0 = int(3.0 / p.ts)
    assert np.abs(p.q[:k0 + 1] - G.stand_q).max() < 1e-12  # standing until the start
    assert not np.allclose(p.q[-1], G.stand_q)
    with pytest.raises(ValueError):
        ReferencePipeline(GaitConfig(), horizon=1)  # neither duration nor stop_time
    with pytest.raises(ValueError):
        ReferencePipeline(GaitConfig(), horizon=-1, duration=5.0)

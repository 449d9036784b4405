"""comet_sim.controllers.pid: discrete PID with filtered derivative and anti-windup."""
import numpy as np
import pytest

from comet_sim.base.config import ConfigError
from comet_sim.controllers.pid import PID
from comet_sim.controllers.registry import PIDParams, make_controller
from comet_sim.controllers.synthetic_plant import SyntheticPlant

JT3 = np.array([0, 1, 2])


def _loop(pid, plant, ref, n):
    y = plant.reset(ref(0))
    pid.reset(y)
    ys, us = [], []
    for k in range(n):
        u = pid.step(y, ref(k)[None, :]).u
        ys.append(y); us.append(u)
        y = plant.step(u)
    return np.array(ys), np.array(us)


# The implementation is checked with the conservative starting gains of PIDParams()
# (loop gain ~1.3-2.2 /s, well inside the delay's stability limit). The gait-tuned
# defaults are aggressive: they rely on the valve dead zone and limit-cycle on big steps.
def test_tracks_a_step_on_the_synthetic_plant():
    pid = make_controller("pid", params=PIDParams())
    plant = SyntheticPlant()
    target = np.tile([0.1, 0.47, 0.52], 6)
    start = np.tile([0.0, 0.45, 0.50], 6)
    ys, _ = _loop(pid, plant, lambda k: start if k == 0 else target, 300)   # 18 s
    err = np.abs(target - ys[-30:])
    step = np.abs(target - start)
    assert np.all(err.max(axis=0) < 0.15 * step)   # the dead zone leaves a small residual


def test_tracks_a_sine_on_the_synthetic_plant():
    pid = make_controller("pid", params=PIDParams())
    plant = SyntheticPlant()
    amp = np.tile([0.1, 0.015, 0.015], 6)
    ref = lambda k: amp * np.sin(2 * np.pi * k * 0.06 / 20.0)   # noqa: E731
    ys, us = _loop(pid, plant, ref, 600)
    r = np.array([ref(k) for k in range(600)])
    rms = np.sqrt(np.mean((r - ys)[200:] ** 2, axis=0))
    assert np.all(rms < 0.35 * amp)
    assert np.all(np.isfinite(us)) and np.all(np.abs(us) <= 1)


@pytest.mark.parametrize("aw", ["backcalc", "conditional"])
def test_anti_windup_bounds_the_integrator(aw):
    pid = PID(PIDParams(kp=2.0, ki=5.0, kd=0.0, tt=0.3, antiwindup=aw), joint_type=JT3)
    pid.reset(np.zeros(3))
    r = np.ones((1, 3))
    for _ in range(1000):                 # the plant never moves: the command saturates
        u = pid.step(np.zeros(3), r).u
    assert np.all(u == 1.0)
    # without anti-windup I would be ki*Ts*1000 = 300; with it, it stays near 1 - kp e
    assert np.all(np.abs(pid.i_state) <= 1.0 + 1e-9)
    # and the command leaves saturation within a few ticks of the error reversing
    for k in range(10):
        u = pid.step(np.full(3, 1.2), r).u
    assert np.all(u < 1.0)


def test_derivative_filter_matches_the_discrete_law():
    ts, kd, tf = 0.06, 0.5, 0.12
    pid = PID(PIDParams(kp=0.0, ki=0.0, kd=kd, tf=tf), ts, joint_type=JT3)
    pid.reset(np.zeros(3))
    r = np.zeros((1, 3))
    assert np.all(pid.step(np.zeros(3), r).u == 0)          # no derivative on the first tick
    u = pid.step(np.full(3, -0.1), r).u                     # e steps by +0.1
    np.testing.assert_allclose(u, kd / (tf + ts) * 0.1)
    a = tf / (tf + ts)
    for k in range(5):                                    # then decays geometrically
        u_next = pid.step(np.full(3, -0.1), r).u
        np.testing.assert_allclose(u_next, a * u)
        u = u_next
    # a ramp in e: D converges to kd * slope
    pid.reset(np.zeros(3))
    for k in range(200):
        u = pid.step(np.full(3, -0.001 * k), r).u
    np.testing.assert_allclose(u, kd * 0.001 / ts, rtol=1e-6)


def test_gains_per_joint_type_and_interface():
    pid = make_controller("pid", params=PIDParams(kp=(1.0, 2.0, 3.0), ki=0.0, kd=0.0))
    pid.reset(np.zeros(18))
    u = pid.step(np.full(18, -0.1), np.zeros((1, 18))).u
    np.testing.assert_allclose(u, np.tile([0.1, 0.2, 0.3], 6))
    assert pid.horizon == 0 and np.all(pid.u_hyd == 0) and pid.u_fb.shape == (18,)


@pytest.mark.parametrize("kw,field", [(dict(kp=-1.0), "kp"), (dict(ki=(0, -1, 0)), "ki[1]"),
                                      (dict(tf=0.0), "tf"), (dict(tt=-1.0), "tt"),
                                      (dict(antiwindup="none"), "antiwindup")])
def test_bad_pid_params(kw, field):
    with pytest.raises(ConfigError) as ei:
        PIDParams(**kw)
    assert ei.value.field in (field, field + "[0]")   # scalars broadcast per type


def test_nan_raises():
    pid = make_controller("pid")
    y = np.zeros(18); y[4] = np.nan
    with pytest.raises(ValueError, match="joint 4"):
        pid.step(y, np.zeros((1, 18)))

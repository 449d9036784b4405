"""MEMS gyroscope: plant, numerics, controller equations, targets, CLI.

Kept fast: closed-loop runs are 10 time units with the metrics window
[5, 10] (the full 30-unit numbers come from scripts/mems_targets.py).
"""
from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import comet_sim.plants.gyro as plant
import comet_sim.sim.gyro as gsim
from comet_sim.controllers import mems_afc
from comet_sim.controllers.fuzzy import mems_fig3_memberships, mems_fig3_set

SHORT = dict(duration=10.0, t0=5.0)


# ----------------------------------------------------------------------------- the plant

def test_model_compiles_without_warnings_and_is_eq2():
    m = plant.load_model()
    d = mujoco.MjData(m)
    assert m.nq == 2 and m.nu == 2 and m.ntendon == 2
    assert plant.model_omega_z(m) == pytest.approx(plant.NOMINAL.omega_z)
    rng = np.random.default_rng(1)
    M = np.zeros((2, 2))
    for _ in range(5):
        q, qd = rng.normal(size=2), rng.normal(size=2)
        d.qpos[:], d.qvel[:] = q, qd
        mujoco.mj_forward(m, d)
        p = plant.NOMINAL
        np.testing.assert_allclose(d.qfrc_passive, -p.K() @ q - p.D() @ qd, rtol=1e-12, atol=1e-12)
        mujoco.mj_fullM(m, d, M)
        np.testing.assert_allclose(M, np.eye(2), atol=1e-15)
    for _ in range(100):
        mujoco.mj_step(m, d)
    assert all(int(w.number) == 0 for w in d.warning)
    d.ctrl[:] = [3.0, -4.0]
    mujoco.mj_forward(m, d)
    np.testing.assert_allclose(d.qfrc_actuator, [3.0, -4.0])


@pytest.mark.parametrize("wxy,dxy", [(70.99, 0.002), (-50.0, -0.003), (0.0, 0.0)])
def test_apply_params_tendon_coupling(wxy, dxy):
    m = plant.load_model()
    p = plant.PlantParams(wx2=300.0, wy2=500.0, wxy=wxy, dxx=0.02, dyy=0.03, dxy=dxy)
    plant.apply_params(m, p)
    d = mujoco.MjData(m)
    q, qd = np.array([0.3, -0.7]), np.array([1.1, 0.4])
    d.qpos[:], d.qvel[:] = q, qd
    mujoco.mj_forward(m, d)
    np.testing.assert_allclose(d.qfrc_passive, -p.K() @ q - p.D() @ qd, rtol=1e-12, atol=1e-12)


def test_open_loop_matches_solve_ivp():
    cfg = gsim.GyroConfig(controller="open-loop", disturbance="none", variation=0.0, **SHORT)
    r = gsim.simulate(cfg)
    p = plant.NOMINAL

    def f(t, z):
        return np.concatenate([z[2:], plant.eq2_rhs(p, z[:2], z[2:], (0.0, 0.0))])

    t = r.arrays["t"]
    sol = solve_ivp(f, (0.0, 10.0), [1.0, 0.0, 0.0, 0.0], method="DOP853", rtol=1e-10, atol=1e-12, t_eval=t)
    err = np.abs(sol.y[:2].T - r.arrays["q"]).max(axis=0)
    assert err.max() < 1e-4, err            # the bound; measured about 8e-8
    assert np.abs(r.arrays["u"]).max() == 0.0


def test_coriolis_sign_and_disturbance_readings():
    p = plant.NOMINAL
    a = plant.eq2_rhs(p, (0.0, 0.0), (0.0, 1.0), (0.0, 0.0))
    assert a[0] == pytest.approx(2 * 0.1 - 0.002)       # + 2 Omega_z y_dot - dxy y_dot
    f1 = plant.DISTURBANCES["f1"]
    assert f1(2.0)[0] == pytest.approx(10 * math.sin(math.pi * 2 / 4))
    assert f1(2.0)[1] == pytest.approx(10 * math.cos(math.pi * 2 / 5))
    assert plant.DISTURBANCES["f2-large"](0.001)[1] == pytest.approx(100 * math.cos(1.0))
    assert not np.any(plant.DISTURBANCES["none"](1.3))


def test_parameter_variation_seeded_and_bounded():
    a = plant.vary_params(plant.NOMINAL, 0.1, 7)
    assert a == plant.vary_params(plant.NOMINAL, 0.1, 7)
    assert a != plant.vary_params(plant.NOMINAL, 0.1, 8)
    assert plant.vary_params(plant.NOMINAL, 0.0, 7) == plant.NOMINAL
    for k in plant.VARIED_FIELDS:
        assert abs(getattr(a, k) / getattr(plant.NOMINAL, k) - 1) <= 0.1
    assert a.omega_z == plant.NOMINAL.omega_z


# ----------------------------------------------------------------------------- the controller

def test_lyapunov_p():
    P = mems_afc.lyapunov_p(2.0, 1.0, (50.0, 50.0))
    lam = mems_afc.error_dynamics_matrix(2.0, 1.0)
    np.testing.assert_allclose(lam.T @ P + P @ lam, -50 * np.eye(2), atol=1e-10)
    np.testing.assert_allclose(P, [[75, 25], [25, 25]], atol=1e-10)
    assert np.all(np.linalg.eigvalsh(P) > 0)


def test_fast_memberships_equal_shared_set():
    x = np.random.default_rng(0).uniform(-6, 6, size=(500, 2))
    np.testing.assert_array_equal(mems_fig3_memberships(x), mems_fig3_set()(x))
    xi = mems_afc.fuzzy_basis(x)
    np.testing.assert_allclose(xi, mems_fig3_set().basis(x), rtol=1e-15, atol=1e-17)
    assert xi.shape == (500, 36)
    np.testing.assert_allclose(xi.sum(axis=1), 1.0)


@pytest.mark.parametrize("variant,mode", [("fuzzy-sc-tanh", "tanh"), ("fuzzy-sc", "sgn"), ("fuzzy", "none")])
def test_adaptive_law_and_compensator_at_sampled_instants(variant, mode):
    """Drive the controller along a short closed-loop run and check eqs. 10-12, 23 at each instant."""
    cfg = gsim.GyroConfig(controller=variant, duration=0.5, t0=0.1)
    r = gsim.simulate(cfg)
    a = r.arrays
    ctrl = mems_afc.MemsAFC(variant, mems_afc.AFCParams())
    P = ctrl.P
    h = cfg.timestep
    idx = set(range(0, len(a["t"]), 97))
    for k in range(len(a["t"])):
        th0 = ctrl.theta.copy()
        u = ctrl.step(a["q"][k], a["qd"][k], a["qm"][k], a["qmd"][k], h)
        np.testing.assert_array_equal(u, a["u"][k])           # replay reproduces the run
        if k not in idx:
            continue
        L = ctrl.last
        e, ed = a["qm"][k] - a["q"][k], a["qmd"][k] - a["qd"][k]
        s = e * P[0, 1] + ed * P[1, 1]                          # e^T P bc
        np.testing.assert_allclose(L["s"], s, rtol=1e-12, atol=1e-12)
        x_in = np.stack([a["q"][k], a["qd"][k] / 7.0], axis=-1)  # default q_qdot inputs
        xi = mems_fig3_set().basis(x_in)
        np.testing.assert_allclose(L["xi"], xi, rtol=1e-12, atol=1e-15)
        # adaptive law: Theta_dot = gamma (e p12 + e_dot p22) xi
        np.testing.assert_allclose((ctrl.theta - th0) / h, 600.0 * s[:, None] * xi, rtol=1e-6, atol=1e-9)
        u_d = {"tanh": 150.0 * np.tanh(s), "sgn": 150.0 * np.sign(s), "none": np.zeros(2)}[mode]
        np.testing.assert_allclose(L["u_d"], u_d, rtol=1e-12)
        np.testing.assert_allclose(u, np.sum(th0 * xi, axis=1) + u_d, rtol=1e-10, atol=1e-9)

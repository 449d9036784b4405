"""RAFC (Barai & Nonami 2007, eqs. 9-16) on the synthetic plant."""
import dataclasses
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from comet_sim.base.config import ConfigError
from comet_sim.controllers.rafc import (RAFC, adapt_theta, delay_compensation, fam_table_pi, riccati_p,
                              riccati_residual, sigma_s)
from comet_sim.controllers.registry import (CONTROLLER_NAMES, Controller, RAFCParams, default_params,
                                  make_controller, params_from_table)
from comet_sim.controllers.synthetic_plant import GaitReference, SyntheticPlant, run_closed_loop

PAPER_K = [(6.0, 4.0), (26.217, 20.044), (33.350, 30.327)]


# --- eq. 11 -------------------------------------------------------------------------------
@pytest.mark.parametrize("k1,k2", PAPER_K + [(1.0, 1.0), (0.3, 50.0)])
@pytest.mark.parametrize("r,rho", [(1.0, 1.0), (0.1, 0.5), (1.9, 1.0), (0.5, 10.0)])
def test_riccati_p_solves_eq11_and_is_spd(k1, k2, r, rho):
    p = riccati_p(k1, k2, r, rho)
    assert np.max(np.abs(riccati_residual(p, k1, k2, r, rho))) < 1e-9
    np.testing.assert_array_equal(p, p.T)
    assert np.all(np.linalg.eigvalsh(p) > 0)


def test_riccati_p_custom_q():
    q = np.diag([4.0, 0.5])
    p = riccati_p(6.0, 4.0, 1.0, 1.0, Q=q)
    assert np.max(np.abs(riccati_residual(p, 6.0, 4.0, 1.0, 1.0, Q=q))) < 1e-9


@pytest.mark.parametrize("args,field", [
    ((6.0, 4.0, 2.0, 1.0), "rho"),      # 2 rho^2 == r
    ((6.0, 4.0, 3.0, 1.0), "rho"),      # 2 rho^2 <  r
    ((6.0, 4.0, 0.0, 1.0), "r"),
    ((6.0, 4.0, -1.0, 1.0), "r"),
    ((6.0, 4.0, 1.0, 0.0), "rho"),
    ((-1.0, 4.0, 1.0, 1.0), "k"),       # not Hurwitz
    ((6.0, 0.0, 1.0, 1.0), "k"),
    ((6.0, -4.0, 1.0, 1.0), "k"),
])
def test_riccati_p_refuses_bad_input(args, field):
    with pytest.raises(ConfigError) as ei:
        riccati_p(*args)
    assert ei.value.field == field
    assert "allowed" in str(ei.value) or "range" in str(ei.value)


# --- eq. 14 -------------------------------------------------------------------------------
def test_sigma_s_branches_and_continuity():
    M0, s0 = 20.0, 0.3
    t = np.linspace(0, 60, 600001)
    s = sigma_s(t, M0, s0)
    assert np.all(s[t < M0] == 0)
    assert np.all(s[t > 2 * M0] == s0)
    mid = (t >= M0) & (t <= 2 * M0)
    np.testing.assert_allclose(s[mid], s0 * (t[mid] / M0 - 1), atol=1e-15)
    assert np.max(np.abs(np.diff(s))) <= s0 / M0 * (t[1] - t[0]) * 1.0001   # Lipschitz: continuous
    assert sigma_s(M0, M0, s0) == 0 and sigma_s(2 * M0, M0, s0) == pytest.approx(s0)
    assert np.all(np.diff(s) >= 0)


@pytest.mark.parametrize("M0,s0,field", [(0.0, 1.0, "M0"), (-1.0, 1.0, "M0"), (1.0, 0.0, "sigma0"),
                                         (1.0, -0.1, "sigma0"), (np.nan, 1.0, "M0")])
def test_sigma_s_refuses_bad_constants(M0, s0, field):
    with pytest.raises(ConfigError) as ei:
        sigma_s(1.0, M0, s0)
    assert ei.value.field == field and "> 0" in str(ei.value)


def test_fam_table_is_pi_like():
    th = fam_table_pi().reshape(7, 7)
    i, j = np.meshgrid(range(7), range(7), indexing="ij")
    np.testing.assert_array_equal(th, np.clip(i + j - 6, -3, 3))
    assert np.linalg.norm(th) == pytest.approx(np.sqrt(232))
    assert th.min() == -3 and th.max() == 3


def test_adapt_theta_sign_and_leakage():
    th = fam_table_pi()[None, :]
    xi = np.zeros((1, 49)); xi[0, 24] = 1.0
    # positive filtered error (y behind r) raises the active singleton (Fig. 9 step 9)
    new = adapt_theta(th, xi, np.array([2.0]), np.array([10.0]), np.array([100.0]), np.array([1.0]), 0.06)
    assert new[0, 24] == pytest.approx(0.06 * 10 * 2.0)
    np.testing.assert_array_equal(np.delete(new, 24), np.delete(th, 24))
    # above 2 M0 and no error: pure leakage theta *= (1 - Ts gamma sigma0)
    big = 3 * th
    new = adapt_theta(big, xi, np.array([0.0]), np.array([10.0]), np.array([16.0]), np.array([0.5]), 0.06)
    np.testing.assert_allclose(new, big * (1 - 0.06 * 10 * 0.5))


# --- bad input -----------------------------------------------------------------------------
@pytest.mark.parametrize("kw,field,text", [
    (dict(gamma=0.0), "gamma", "> 0"), (dict(gamma=(1.0, -1.0, 1.0)), "gamma[1]", "> 0"),
    (dict(e_scale=0.0), "e_scale", "> 0"), (dict(edot_scale=(1.0, 1.0, -2.0)), "edot_scale[2]", "> 0"),
    (dict(out_scale=-1.0), "out_scale", "> 0"),
    (dict(M0=0.0), "M0", "> 0"), (dict(M0=10.0), "M0[0]", ">= 15.23"),
    (dict(sigma0=0.0), "sigma0", "> 0"), (dict(sigma0=-1.0), "sigma0", "> 0"),
    (dict(r_weight=2.0, rho=1.0), "rho[0]", "rho > sqrt(r_weight/2)"),
    (dict(k1=(-1.0, 26.0, 33.0)), "k1, k2 [0]", "not Hurwitz"),
    (dict(k2=0.0), "k1, k2 [0]", "not Hurwitz"),
    (dict(eta=-1.0), "eta", ">= 0"),
    (dict(preview=-1), "preview", "0..20"),
])
def test_bad_params_raise_naming_the_field(kw, field, text):
    with pytest.raises(ConfigError) as ei:
        RAFCParams(**kw)
    assert ei.value.field == field or ei.value.field == field + "[0]"   # scalars broadcast per type
    assert text in str(ei.value)


def test_bad_params_from_toml_table():
    with pytest.raises(ConfigError) as ei:
        params_from_table("rafc", {"gamma": [1.0, -2.0, 3.0]})
    assert ei.value.field == "rafc.gamma[1]" and "> 0" in str(ei.value)
    with pytest.raises(ConfigError) as ei:
        params_from_table("rafc", {"gama": 1.0})
    assert "unknown key" in str(ei.value)
    p = params_from_table("rafc-preview", {"gamma": 5.0, "tuned_preview": [2, 3, 4]})
    assert p.gamma == (5.0, 5.0, 5.0) and p.tuned_preview == (2, 3, 4)
    assert make_controller("rafc-preview", params={"tuned_preview": [2, 3, 4]}).horizon == 4


def test_params_table_may_not_contradict_the_family():
    """The family fixes adaptation/compensation and the look-ahead fixes preview: a table that
    asks otherwise is refused (it would be silently overridden), naming the key and the family."""
    for name, key, val, other in (("rafc", "adaptation", False, "fuzzy-fixed"),
                                  ("rafc", "compensation", False, "rafc-nocomp"),
                                  ("fuzzy-fixed", "adaptation", False, None)):
        if other is None:       # agreeing with the family (or the stored defaults) is fine
            params_from_table(name, {key: val})
            continue
        with pytest.raises(ConfigError) as ei:
            params_from_table(name, {key: val})
        assert ei.value.field == f"{name}.{key}" and repr(other) in str(ei.value)
    params_from_table("rafc", {"adaptation": True, "preview": [1, 1, 1]})
    with pytest.raises(ConfigError) as ei:
        params_from_table("rafc@d", {"preview": [3, 3, 3]})
    assert ei.value.field == "rafc@d.preview" and "tuned_preview" in str(ei.value)


def test_unknown_controller_name():
    with pytest.raises(ConfigError) as ei:
        make_controller("lqr")
    assert ei.value.field == "controller" and "rafc-preview" in str(ei.value)


def test_leakage_discretisation_must_be_stable():
    with pytest.raises(ConfigError) as ei:
        make_controller("rafc", params=dataclasses.replace(default_params("rafc"), gamma=100.0, sigma0=1.0))
    assert ei.value.field == "sigma0"


# --- run time ------------------------------------------------------------------------------
def _ready(name="rafc"):
    c = make_controller(name)
    r = GaitReference()(np.arange(c.horizon + 1) * 0.06)
    c.reset(r[0])
    return c, r


@pytest.mark.parametrize("joint", [0, 5, 17])
def test_nan_in_y_raises_naming_the_joint(joint):
    c, r = _ready()
    y = r[0].copy(); y[joint] = np.nan
    with pytest.raises(ValueError, match=rf"y\[{joint}\].*joint {joint}"):
        c.step(y, r)
    y[joint] = np.inf
    with pytest.raises(ValueError, match=rf"joint {joint}"):
        c.step(y, r)


def test_nan_in_r_raises_naming_the_joint():
    c, r = _ready("rafc-preview")
    r = r.copy(); r[-1, 7] = np.nan
    with pytest.raises(ValueError, match=r"joint 7"):
        c.step(r[0], r)


def test_wrong_shapes_raise():
    c, r = _ready()
    with pytest.raises(ValueError, match="r: expected shape"):
        c.step(r[0], r[:1])
    with pytest.raises(ValueError, match="y: expected shape"):
        c.step(r[0, :17], r)


@settings(max_examples=25, deadline=None)
@given(st.lists(st.floats(-1e3, 1e3, allow_nan=False), min_size=18 * 3, max_size=18 * 3))
def test_command_is_finite_and_in_range(vals):
    c, _ = _ready("rafc")
    v = np.array(vals).reshape(3, 18)
    u1 = c.step(v[0], v[1:3]).u
    u2 = c.step(v[1], v[0:2]).u
    for u in (u1, u2):
        assert u.shape == (18,) and np.all(np.isfinite(u)) and np.all(np.abs(u) <= 1.0)


def test_interface_and_variants():
    for name in CONTROLLER_NAMES:
        c, r = _ready(name)
        assert isinstance(c, Controller) and c.name == name
        u = c.step(r[0] - 0.01, r).u
        for a in ("u_fb", "u_hyd", "e", "edot"):
            assert getattr(c, a).shape == (18,)
        assert u.shape == (18,)
    c, r = _ready("rafc")
    assert c.horizon == 1 and c.compensation and c.adaptation
    c, r = _ready("rafc-nocomp")
    c.step(r[0] - 0.01, r)
    assert not c.compensation and np.all(c.u_hyd == 0)
    c, r = _ready("fuzzy-fixed")
    for _ in range(5):
        c.step(r[0] - 0.02, r)
    np.testing.assert_array_equal(c.theta, c.theta0)
    c, r = _ready("rafc-preview")
    assert c.horizon == max(default_params("rafc-preview").tuned_preview)


def test_incremental_output_and_sign():
    """u_fb(k) = u_fb(k-1) + out_scale theta^T xi, and y below r gives a positive command."""
    c = make_controller("fuzzy-fixed")
    r = np.full((2, 18), 0.5)
    c.reset(r[0])
    y = r[0] - 0.003
    u_prev = c.u_fb.copy()
    c.step(y, r)
    np.testing.assert_allclose(c.u_fb - u_prev, c.os * np.einsum("jl,jl->j", c.theta, c.xi))
    assert np.all(c.e > 0) and np.all(c.u_fb > 0) and np.all(c.u_hyd > 0)


def test_anti_windup_bounds_the_incremental_state():
    c = make_controller("rafc")
    r = np.full((2, 18), 1.0)
    c.reset(np.zeros(18))
    for _ in range(300):                      # huge, unreachable error
        u = c.step(np.zeros(18), r).u
    assert np.all(u == 1.0) and np.all(np.abs(c.u_fb) <= 1.0)
    for k in range(30):                       # error reverses: leaves saturation quickly
        u = c.step(np.full(18, 2.0), np.full((2, 18), 1.0)).u
    assert np.all(u < 1.0)


# --- a 10-minute closed-loop run on the synthetic plant -------------------------------------
#: rafc-preview as tuned on the synthetic plant (``scripts/tune.py --plant synthetic --rounds 4``,
#: with the scale factors derived for its valve speeds 0.3 rad/s and 0.1 m/s). The committed
#: defaults are tuned on the MuJoCo plant (their 10-minute run: scripts/walk_targets.py --only long).
SYNTHETIC_RAFC_PREVIEW = RAFCParams(
    e_scale=(1.2, 6.5, 6.75), edot_scale=(3.333, 10.0, 10.0), out_scale=(0.013, 0.0234, 0.0243),
    eta=(8.8, 46.8, 48.8), gamma=(12.5, 12.5, 100.0), M0=(15.2468, 30.4936, 15.2468),
    sigma0=(0.01, 0.005, 0.0003125), tuned_preview=(9, 6, 6))


def _long_synthetic_run(form: str) -> dict:
    c = make_controller("rafc-preview", params=dataclasses.replace(SYNTHETIC_RAFC_PREVIEW, adaptation_form=form))
    ts, n = 0.06, int(600 / 0.06)
    plant = SyntheticPlant(ts)
    r_all = GaitReference()(np.arange(n + c.horizon + 1) * ts)
    y = plant.reset(r_all[0])
    c.reset(y)
    norms, ys, uh, us = np.empty((n, 18)), np.empty((n, 18)), np.empty((n, 18)), np.empty((n, 18))
    for k in range(n):
        ys[k] = y
        us[k] = c.step(y, r_all[k:k + c.horizon + 1]).u
        uh[k] = c.u_hyd
        norms[k] = np.linalg.norm(c.theta, axis=1)
        y = plant.step(us[k])
    return dict(c=c, r=r_all, y=ys, u_hyd=uh, u=us, norms=norms, n=n)


@pytest.fixture(scope="module")
def long_run():
    """10 minutes with the positional adaptation form (the fix of controllers/rafc.py)."""
    return _long_synthetic_run("positional")


def _first_last(run):
    e = run["r"][:run["n"]] - run["y"]
    return np.sqrt(np.mean(e[90:2000] ** 2, axis=0)), np.sqrt(np.mean(e[-2000:] ** 2, axis=0))


def test_long_run_theta_bounded(long_run):
    c = long_run["c"]
    assert np.all(long_run["norms"] <= 2 * c.M0 * 1.05)
    assert np.all(np.isfinite(long_run["u"])) and np.all(np.abs(long_run["u"]) <= 1)


def test_long_run_adaptation_moves_theta(long_run):
    c = long_run["c"]
    moved = np.linalg.norm(c.theta - c.theta0, axis=1)
    assert np.all(moved > 0.05 * np.linalg.norm(c.theta0, axis=1))


def test_long_run_u_hyd_is_eq15_exactly(long_run):
    c, n = long_run["c"], long_run["n"]
    k = np.arange(n)[:, None]
    expect = c.eta * (long_run["r"][k + c.d[None, :], np.arange(18)[None, :]] - long_run["y"])
    np.testing.assert_array_equal(long_run["u_hyd"], expect)
    np.testing.assert_array_equal(long_run["u_hyd"], delay_compensation(
        long_run["r"][k + c.d[None, :], np.arange(18)[None, :]], long_run["y"], c.eta))


def test_long_run_error_stays_bounded(long_run):
    # against what holding the start position would give (r - r(0): RMS 0.34-0.74 of the reference's
    # peak-to-peak, which a bound of 0.6 x peak-to-peak let pass): measured at most 0.244 of it, and
    # at most 0.082 of the peak-to-peak, over the 18 joints
    r = long_run["r"][:long_run["n"]]
    rms = lambda a: np.sqrt(np.mean(a[1000:] ** 2, axis=0))
    e, hold = r - long_run["y"], r - r[0]
    assert np.all(rms(e) < 0.3 * rms(hold)), rms(e) / rms(hold)
    assert np.all(rms(e) < 0.1 * np.ptp(long_run["r"], axis=0))


def test_long_run_tracking_does_not_degrade(long_run):
    # positional form: the last 2 min / the first 2 min, measured at most 0.96 over the 18 joints
    first, last = _first_last(long_run)
    assert np.all(last <= 1.1 * first)


def test_literal_incremental_adaptation_limit_cycles():
    # The cause, kept measurable: Fig. 9's literal form (adapted increment table) makes
    # theta a second integrator; the same gains limit-cycle (measured last/first up to ~10).
    first, last = _first_last(_long_synthetic_run("incremental"))
    assert np.max(last / first) > 3.0


def test_controller_modules_do_not_import_mujoco():
    code = ("import sys; import comet_sim.controllers.rafc, comet_sim.controllers.pid, comet_sim.controllers.registry, "
            "comet_sim.controllers.synthetic_plant; print('mujoco' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_projection_bounds_the_adapted_part():
    from comet_sim.controllers.rafc import project_adapted
    rng = np.random.default_rng(1)
    th0 = np.tile(fam_table_pi(), (4, 1))
    th = th0 + rng.normal(0, 3, th0.shape)
    b = np.array([1.0, 5.0, 50.0, 0.5])
    out = project_adapted(th, th0, b)
    n_in, n_out = np.linalg.norm(th - th0, axis=1), np.linalg.norm(out - th0, axis=1)
    np.testing.assert_allclose(n_out, np.minimum(n_in, b))
    # the direction is kept
    cos = np.einsum("ij,ij->i", out - th0, th - th0) / (n_in * n_out)
    np.testing.assert_allclose(cos, 1.0)
    c = make_controller("rafc@1", params=dataclasses.replace(default_params("rafc@1"), adaptation_bound=0.5,
                                                              gamma=1e4, sigma0=1e-6))
    y = np.zeros(18)
    c.reset(y)
    for k in range(50):
        c.step(y, np.full((2, 18), 0.05 * (k % 7 - 3)))
    assert np.all(np.linalg.norm(c.theta - c.theta0, axis=1) <= 0.5 + 1e-9)

"""The fair controller benchmark: mbc, the look-ahead axis, scenario sets, leaderboard, tuner input."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from comet_sim.experiments.benchmark import (HELDOUT_SEEDS, TRAINING_SEEDS, check_disjoint, draw_scenario,
                                 scenario_set, window_rms)
from comet_sim.base.config import ConfigError
from comet_sim.hydraulics import dead_zone
from comet_sim.experiments.compare import aggregate_heldout, check_targets, leaderboard_rows, paper_claim
from comet_sim.controllers.mbc import MBC, extend_reference, feedforward, inverse_dead_zone, lead_steps
from comet_sim.controllers.registry import (ALIASES, MAX_LOOKAHEAD, MBCParams, PIDParams, default_params,
                                  make_controller, resolve_controller)

ROOT = Path(__file__).resolve().parents[1]
TS = 0.06


# --- mbc pieces --------------------------------------------------------------------------
def test_inverse_dead_zone_undoes_the_dead_zone_outside_the_blend():
    v = np.linspace(-1, 1, 401)
    for dz in (0.08, 0.1, 0.15):
        u = inverse_dead_zone(v, dz, blend=0.02)
        big = np.abs(v) >= 0.02
        np.testing.assert_allclose(dead_zone(u, dz)[big], v[big], atol=1e-12)
        # the published form sgn(v)(dz + (1 - dz)|v|)
        np.testing.assert_allclose(u[big], np.sign(v[big]) * (dz + (1 - dz) * np.abs(v[big])))
        small = ~big
        assert np.all(np.abs(u[small]) <= dz + (1 - dz) * 0.02 + 1e-12)
        assert np.all(np.sign(u[small]) == np.sign(v[small]))


@pytest.mark.parametrize("order", [1, 2, 3])
def test_extrapolation_is_exact_for_polynomials_of_its_order(order):
    k = np.arange(-3, 12, dtype=float)
    r = np.stack([k ** order * 0.01, 0.5 + k * 0.0 + 0.02 * k ** min(order, 1)], axis=1)
    past, window = r[:3], r[3:5]            # r(k-3..k-1) and r(k), r(k+1)
    ext = extend_reference(past, window, 8, order)
    np.testing.assert_allclose(ext, r[:ext.shape[0]], atol=1e-9)


def test_feedforward_inverts_a_ramp_and_the_lag():
    v_max, lag, delay = np.array([1.0, 0.08]), np.array([0.1, 0.03]), np.array([0.2, 0.15])
    k = np.arange(12)[:, None] * TS
    ramp = np.hstack([0.3 * k, 0.02 * k])       # constant rates 0.3 rad/s and 0.02 m/s
    np.testing.assert_allclose(feedforward(ramp, 2, delay, lag, v_max, TS), [0.3, 0.25], atol=1e-12)
    quad = 0.5 * 2.0 * k ** 2 * np.ones((1, 2))   # acceleration 2: the lag term adds tau * 2 / v_max
    s = 2 + delay / TS
    mid = (s + 0.5) * TS                          # absolute time of the window centre
    expect = (2.0 * mid + lag * 2.0) / v_max
    np.testing.assert_allclose(feedforward(quad, 2, delay, lag, v_max, TS), expect, rtol=0.02)


def _nominal_plant_run(c, r, p: MBCParams, n):
    """Simulate the nominal chain exactly (fine step) under the controller; returns the error."""
    sub = 30
    dt = TS / sub
    vm, tau, td = (np.array(p.v_max)[np.tile([0, 1, 2], 6)], np.array(p.lag_s)[np.tile([0, 1, 2], 6)],
                   np.array(p.delay_s)[np.tile([0, 1, 2], 6)])
    y, x = r[0].copy(), np.zeros(18)
    hist = []                                        # (time, dead-zoned command)
    c.reset(y)
    err = np.empty((n, 18))
    for k in range(n):
        err[k] = r[k] - y
        u = c.step(y, r[k:k + c.horizon + 1]).u
        hist.append(dead_zone(u, p.dead_zone))
        for j in range(sub):
            t = k * TS + j * dt
            idx = np.floor((t - td) / TS + 1e-9).astype(int)
            uv = np.where(idx >= 0, np.array(hist)[np.clip(idx, 0, k), np.arange(18)], 0.0)
            x = x + dt / tau * (uv - x)
            y = y + dt * vm * x
    return err


@pytest.mark.parametrize("p_look, bound", [(20, 0.02), (1, 0.25), (0, 0.3)])
def test_mbc_tracks_the_nominal_plant(p_look, bound):
    p = MBCParams(kp=3.0, ki=1.0)
    c = MBC(p, TS, lookahead=p_look)
    n = 400
    t = np.arange(n + 25) * TS
    amp = np.tile([0.3, 0.02, 0.02], 6)
    r = 0.1 + amp * np.sin(2 * np.pi * t[:, None] / 6.0)
    err = _nominal_plant_run(c, r, p, n)
    rel = np.sqrt(np.mean(err[100:] ** 2, axis=0)) / amp
    assert np.all(rel < bound), rel.max()


def test_mbc_improves_with_look_ahead_and_uses_only_its_window():
    p = MBCParams(kp=3.0, ki=1.0)
    t = np.arange(425) * TS
    amp = np.tile([0.3, 0.02, 0.02], 6)
    r = 0.1 + amp * np.sin(2 * np.pi * t[:, None] / 6.0)
    e = [np.sqrt(np.mean(_nominal_plant_run(MBC(p, TS, lookahead=q), r, p, 400)[100:] ** 2)) for q in (0, 1, 20)]
    assert e[2] < e[1] < e[0]
    c = MBC(p, TS, lookahead=1)
    assert c.horizon == 1
    with pytest.raises(ValueError):
        c.step(r[0], r[:3])                      # more rows than its look-ahead: refused


def test_lead_steps_cover_the_delay():
    np.testing.assert_array_equal(lead_steps([0.215, 0.149, 0.06], TS), [6, 5, 3])


# --- the look-ahead axis ---------------------------------------------------------------
def test_names_aliases_and_levels():
    assert resolve_controller("rafc").name == "rafc@1"
    assert resolve_controller("pid").name == "pid@0"
    assert resolve_controller("rafc-preview").name == "rafc@d"
    assert resolve_controller("mbc").name == "mbc@d"
    assert resolve_controller("rafc", "d").name == "rafc@d"
    assert resolve_controller("pid", 1).key == "pid@1"
    assert resolve_controller("mbc@7").key == "mbc@d"
    for alias in ALIASES:
        resolve_controller(alias)
    for bad, la, field in (("lqr", None, "controller"), ("rafc@x", None, "controller"),
                           ("pid", MAX_LOOKAHEAD + 1, "lookahead"), ("rafc@1", "0", "lookahead"),
                           ("rafc-nocomp", 1, "lookahead"), ("foo@1", None, "controller")):
        with pytest.raises(ConfigError) as ei:
            resolve_controller(bad, la)
        assert ei.value.field == field
    with pytest.raises(ConfigError) as ei:
        resolve_controller("lqr")
    assert "pid, fuzzy-fixed, rafc, mbc" in str(ei.value) and "rafc-preview" in str(ei.value)


@pytest.mark.parametrize("fam", ["pid", "fuzzy-fixed", "rafc", "mbc"])
@pytest.mark.parametrize("lvl", ["0", "1", "d"])
def test_every_family_at_every_level_sees_exactly_its_window(fam, lvl):
    c = make_controller(f"{fam}@{lvl}")
    p = default_params(f"{fam}@{lvl}")
    want = max(p.tuned_preview) if lvl == "d" else int(lvl)
    assert c.horizon == want
    y = np.zeros(18)
    c.reset(y)
    u = c.step(y, np.full((want + 1, 18), 0.01)).u
    assert u.shape == (18,) and np.all(np.abs(u) <= 1)


def test_pid_look_ahead_term_is_eq15():
    params = PIDParams(kp=0.0, ki=0.0, kd=0.0, eta=(2.0, 3.0, 4.0))
    c = make_controller("pid@1", params=params)
    y = np.linspace(0, 0.1, 18)
    r = np.vstack([np.full(18, 0.05), np.full(18, 0.08)])
    c.reset(y)
    u = c.step(y, r).u
    eta = np.tile([2.0, 3.0, 4.0], 6)
    np.testing.assert_allclose(c.u_hyd, eta * (r[1] - y))
    np.testing.assert_allclose(u, np.clip(eta * (r[1] - y), -1, 1))
    c0 = make_controller("pid@0", params=PIDParams(kp=(1.0, 2.0, 3.0)))    # eta 0: the classic PID
    c0.reset(y)
    c0.step(y, r[:1])
    assert np.all(c0.u_hyd == 0)


# --- scenario sets ---------------------------------------------------------------------
def test_drawn_scenarios_are_deterministic_in_range_and_disjoint():
    assert draw_scenario(201) == draw_scenario(201)
    assert draw_scenario(0) == {"seed": 0}
    for s in scenario_set(HELDOUT_SEEDS):
        assert 0 <= s["payload"] <= 300 and 10 <= s["supply_pressure"] <= 14
        assert 0.5 <= s["friction"] <= 0.8 and s["terrain"] in ("flat", "rough")
        assert 0.08 <= s["dead_zone"] <= 0.15 and 0.8 <= s["delay_scale"] <= 1.2 and 0.8 <= s["lag_scale"] <= 1.2
    check_disjoint(scenario_set(TRAINING_SEEDS), scenario_set(HELDOUT_SEEDS))
    with pytest.raises(ConfigError):
        check_disjoint(scenario_set([0, 101]), scenario_set([202, 101]))
    rough = next(draw_scenario(k) for k in HELDOUT_SEEDS if draw_scenario(k)["terrain"] == "rough")
    check_disjoint([rough], [dict(rough, seed=999)])        # another seed on rough ground: another terrain
    with pytest.raises(ConfigError, match="equals training scenario"):     # on flat ground the seed shapes nothing
        check_disjoint([draw_scenario(101)], [dict(draw_scenario(101), seed=999)])
    with pytest.raises(ConfigError):
        check_disjoint([{"seed": 5, "payload": 10.0}], [{"seed": 5, "payload": 10.0}])


def test_tuner_refuses_overlapping_or_short_protocols():
    for extra in (["--train-seeds", "0", "101", "--heldout-seeds", "101", "202"], ["--duration", "60"],
                  ["--train-seeds", "0", "0"]):
        p = subprocess.run([sys.executable, str(ROOT / "scripts" / "tune.py"), "--budget", "3", *extra],
                           capture_output=True, text=True, timeout=120)
        assert p.returncode == 2, p.stderr
        assert len(p.stderr.strip().splitlines()) == 1


# --- leaderboard maths on hand-made metrics ----------------------------------------------
def _m(name, rms, status="ok", speed=0.0833, rp=0.1):
    joints = {f"L{i}_{jt}": {"rms_deg": v, "peak_deg": 2 * v + i * 0.01}
              for i in range(1, 7) for jt, v in zip(("shoulder", "thigh", "shank"), rms)}
    return {"controller": name, "status": status, "tracking_rms_deg": dict(zip(("shoulder", "thigh", "shank"), rms)),
            "joints": joints, "roll_deg": {"peak": rp}, "pitch_deg": {"peak": rp / 2},
            "mean_speed_mps": speed, "commanded_speed_mps": 0.0833}


def test_leaderboard_rows_ratios_and_claim():
    ms = {"pid@1": _m("pid@1", (4.0, 1.0, 1.0)), "rafc@1": _m("rafc@1", (2.0, 1.5, 0.5)),
          "mbc@1": _m("mbc@1", (1.0, 0.5, 0.25))}
    rows = {r["controller"]: r for r in leaderboard_rows(ms)}
    assert rows["rafc@1"]["shoulder_ratio_to_mbc"] == pytest.approx(2.0)
    assert rows["pid@1"]["thigh_ratio_to_mbc"] == pytest.approx(2.0)
    assert rows["pid@1"]["shank_peak_deg"] == pytest.approx(2.06)
    claim = paper_claim(ms)["1"]
    assert claim["rafc_over_pid"] == pytest.approx({"shoulder": 0.5, "thigh": 1.5, "shank": 0.5})
    assert claim["rafc_better_on_every_type"] is False


def test_targets_marked_with_measured_values():
    ms = {"mbc@d": _m("mbc@d", (0.4, 0.19, 0.16), speed=0.0833 * 1.06, rp=0.3),
          "rafc@d": _m("rafc@d", (0.9, 0.5, 0.4))}
    t = {r["target"]: r for r in check_targets(ms, {"rafc@d": {"shoulder": 1.2, "thigh": 0.5, "shank": 0.4}})}
    assert t["mbc@d tracking RMS <= 0.5/0.2/0.15 deg"]["met"] is False          # shank 0.16
    assert "0.160" in t["mbc@d tracking RMS <= 0.5/0.2/0.15 deg"]["measured"]
    assert t["mbc@d roll and pitch peak <= 0.5 deg"]["met"] is True
    assert t["mbc@d speed within +-5% of the command"]["met"] is False
    assert t["rafc@d tracking RMS <= 1/1/1 deg"]["met"] is True
    assert t["rafc@d mean tracking RMS over the held-out set <= 1 deg on every type"]["met"] is False


def test_heldout_aggregation_mean_worst_and_falls():
    s = "tracking_rms_deg_second_half"          # the held-out score: the second half of each run
    rows = [{"controller": "pid@0", "status": "ok", f"{s}.shoulder": 1.0, f"{s}.thigh": 2.0, f"{s}.shank": 3.0,
             "tracking_rms_deg.shoulder": 50.0},
            {"controller": "pid@0", "status": "ok", f"{s}.shoulder": 3.0, f"{s}.thigh": 2.0, f"{s}.shank": 1.0},
            {"controller": "rafc@1", "status": "fell", f"{s}.shoulder": 9.0, f"{s}.thigh": 9.0, f"{s}.shank": 9.0}]
    a = aggregate_heldout(rows)
    assert a["mean"]["pid@0"] == {"shoulder": 2.0, "thigh": 2.0, "shank": 2.0}
    assert a["worst"]["pid@0"] == {"shoulder": 3.0, "thigh": 2.0, "shank": 3.0}
    assert a["not_ok"] == {"pid@0": 0, "rafc@1": 1} and a["mean"]["rafc@1"]["shoulder"] is None


def test_window_rms_by_hand():
    class R:
        t = np.arange(10) * 1.0
        q_ref = np.zeros((10, 18))
        q = np.zeros((10, 18))
    R.q[:, 0] = np.deg2rad(np.arange(10))      # shoulder of L1: error k deg
    w = window_rms(R, 6.0, 8.0)                 # k = 6, 7 on 1 of 6 shoulders
    assert w["shoulder"] == pytest.approx(np.sqrt((36 + 49) / 12))
    assert w["thigh"] == 0.0


# --- the CLI's bad input ------------------------------------------------------------------
@pytest.mark.parametrize("argv", [["walk", "--controller", "lqr"], ["walk", "--lookahead", "21"],
                                  ["walk", "--controller", "rafc@1", "--lookahead", "d"],
                                  ["compare", "--controllers", "pid@0,foo@1"],
                                  ["compare", "--controllers", "rafc@99"], ["compare", "--controllers", ","],
                                  ["compare", "--suite", "heldout", "--workers", "0"],
                                  ["compare", "--suite", "adaptation", "--level", "x"]])
def test_bad_controller_or_lookahead_exits_2_one_line(tmp_path, argv):
    out = tmp_path / "o"
    p = subprocess.run([sys.executable, "-m", "comet_sim.cli", *argv, "--duration", "1", "--out", str(out)],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2, p.stderr
    assert len(p.stderr.strip().splitlines()) == 1
    assert "allowed" in p.stderr
    assert not out.exists()


def test_compare_writes_leaderboard_grouped_and_linked(tmp_path):
    from comet_sim.cli import main
    out = tmp_path / "cmp"
    rc = main(["compare", "--duration", "6", "--seed", "3", "--no-rrd", "--quiet", "--out", str(out),
               "--controllers", "pid@0,mbc@0,rafc@1,pid@1,mbc@1"])
    assert rc == 0
    comp = json.loads((out / "comparison.json").read_text())
    names = [r["controller"] for r in comp["leaderboard"]]
    assert names == ["pid@0", "mbc@0", "rafc@1", "pid@1", "mbc@1"]
    assert {r["lookahead"] for r in comp["leaderboard"]} == {"0", "1"}
    for r in comp["leaderboard"]:
        assert (out / r["report"]).is_file()
        m = json.loads((out / r["controller"] / "metrics.json").read_text())
        assert m["scenario"]["seed"] == 3 and m["controller_name"] == r["controller"]
    assert "1" in comp["paper_claim"]
    page = (out / "comparison.html").read_text()
    import base64
    import re
    imgs = re.findall(r"data:image/png;base64,([A-Za-z0-9+/=]+)", page)
    assert imgs and all(base64.b64decode(b)[:8] == b"\x89PNG\r\n\x1a\n" for b in imgs)
    assert "Look-ahead p = 0" in page and "Look-ahead p = 1" in page and "href='pid@0/report.html'" in page
    assert any(t["target"].startswith("mbc@1") for t in comp["targets"])
    (out / "comparison.html").unlink()                   # `report DIR` re-renders a comparison
    assert main(["report", str(out)]) == 0
    again = (out / "comparison.html").read_text()
    assert "Look-ahead p = 1" in again and "href='pid@0/report.html'" in again


def _load_tune():
    import importlib.util
    spec = importlib.util.spec_from_file_location("_tune_script", ROOT / "scripts" / "tune.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.parametrize("name, budget", [("mbc@d", 7), ("pid@0", 24), ("rafc@d", 24), ("fuzzy-fixed@1", 10)])
def test_tuner_spends_exactly_its_budget_and_descends(name, budget):
    tune = _load_tune()
    calls = []

    def fake(nm, params_list):          # a smooth bowl in log parameters, minimum off the start
        out = []
        for p in params_list:
            calls.append(nm)
            v = np.array(p.kp if nm.startswith(("mbc", "pid")) else p.eta, dtype=float)
            out.append(np.abs(np.log(v / 7.0)) + 0.1)
        return out

    p, best, used = tune.tune(name, fake, budget, log=lambda s: None)
    assert used == budget == len(calls)
    start = fake(name, [tune.start_params(name.split("@")[0])])[0]
    assert np.all(best <= start) and np.any(best < start)


def test_adaptation_jobs_pair_each_case_with_its_twin():
    from comet_sim.experiments.benchmark import LONG_RUN_S, MISMATCH_CASES
    from comet_sim.experiments.compare import adaptation_jobs
    jobs = adaptation_jobs({"seed": 0}, "d", 120.0)
    assert len(jobs) == 2 * (len(MISMATCH_CASES) + 1)
    by = {}
    for case, who, sc in jobs:
        by.setdefault(case, {})[who] = sc
    for case, d in by.items():
        a, f = d["adaptive"], d["fixed"]
        assert a["controller"] == "rafc@d" and f["controller"] == "fuzzy-fixed@d"
        # the same parameters, but for the switch the twin's family fixes (adaptation off)
        assert a["controller_params"]["adaptation"] is True and f["controller_params"]["adaptation"] is False
        assert {**a["controller_params"], "adaptation": False} == f["controller_params"]
        same = lambda sc: {k: v for k, v in sc.items() if k not in ("controller", "controller_params")}
        assert same(a) == same(f)
        from comet_sim.sim.scenario import walk_config
        walk_config(a), walk_config(f)                                   # both run (nothing refused)
    assert by["long"]["adaptive"]["duration"] == LONG_RUN_S
    drop = by["pressure drop 30 % mid-run"]["adaptive"]["faults"][0]
    assert drop["time"] == 60.0 and drop["value"] == pytest.approx(0.7 * 14.0)


def test_adaptation_verdicts_by_hand():
    from comet_sim.experiments.compare import adaptation_targets, aggregate_adaptation
    jobs = [("c1", "adaptive", {"id": 1}), ("c1", "fixed", {"id": 2}),
            ("long", "adaptive", {"id": 3}), ("long", "fixed", {"id": 4})]
    row = lambda s, a, b, c, dr=None: {"status": s, "tracking_rms_deg_second_half.shoulder": a,
                                       "tracking_rms_deg_second_half.thigh": b,
                                       "tracking_rms_deg_second_half.shank": c,
                                       **({f"drift_ratio.{t}": dr for t in ("shoulder", "thigh", "shank")}
                                          if dr is not None else {})}
    rows = {1: row("ok", 0.8, 0.95, 0.5), 2: row("ok", 1.0, 1.0, 1.0),
            3: row("ok", 1, 1, 1, dr=1.05), 4: row("ok", 1, 1, 1, dr=1.2)}
    cases = aggregate_adaptation(jobs, rows, lambda kind, sc: sc["id"])
    assert cases["c1"]["ratio"] == pytest.approx({"shoulder": 0.8, "thigh": 0.95, "shank": 0.5})
    assert cases["c1"]["types_within"] == 2 and cases["c1"]["adaptation_pays"]
    t = adaptation_targets("d", cases)
    assert t[0]["met"] is True and "1.050" in t[0]["measured"]
    assert t[1]["met"] is True


def test_windowed_metrics_by_hand():
    from comet_sim.sim.walk import WalkResult
    from comet_sim.sim.metrics import _by_minute, _drift_ratio, window_rms
    n = int(200 / 0.06)
    t = np.arange(n) * 0.06
    q = np.zeros((n, 18))
    q[:, 0::3] = np.deg2rad(np.where(t < 60, 1.0, np.where(t < 120, 2.0, 3.0)))[:, None]   # shoulders
    res = WalkResult.__new__(WalkResult)
    res.t, res.q, res.q_ref = t, q, np.zeros_like(q)
    assert window_rms(res, 60, 120)["shoulder"] == pytest.approx(2.0)
    per = _by_minute(res)
    assert per["shoulder"] == pytest.approx([1.0, 2.0, 3.0]) and per["thigh"] == [0.0, 0.0, 0.0]
    assert _drift_ratio(res)["shoulder"] == pytest.approx(1.5)


# --- the benchmark's numbers on the MuJoCo closed loop (measured levels, small margins) -------
#: Default 60 s walk, tracking RMS [deg] shoulder/thigh/shank, measured with the committed
#: defaults (docs/benchmark.md): mbc@d 0.059/0.091/0.080, mbc@1 0.408/0.221/0.216,
#: mbc@0 0.599/0.369/0.417. Asserted at the measured level + 25 %, and at the benchmark's targets.
MBC_MEASURED = {"mbc@d": (0.059, 0.091, 0.080), "mbc@1": (0.408, 0.221, 0.216), "mbc@0": (0.599, 0.369, 0.417)}
MBC_TARGETS = {"mbc@d": (0.5, 0.2, 0.15), "mbc@1": (1.0, 0.4, 0.3), "mbc@0": (1.5, 0.7, 0.6)}
TYPES = ("shoulder", "thigh", "shank")


@pytest.fixture(scope="module")
def default_walks():
    from comet_sim.sim.scenario import walk_config
    from comet_sim.sim.walk import run_walk
    from comet_sim.sim.metrics import compute_metrics
    names = list(MBC_MEASURED) + [f"{f}@{p}" for p in "01d" for f in ("pid", "rafc")]
    return {n: compute_metrics(run_walk(walk_config(controller=n))) for n in names}


@pytest.mark.parametrize("name", list(MBC_MEASURED))
def test_mbc_floor_on_the_default_walk(default_walks, name):
    m = default_walks[name]
    assert m["status"] == "ok"
    for jt, meas, tgt in zip(TYPES, MBC_MEASURED[name], MBC_TARGETS[name]):
        v = m["tracking_rms_deg"][jt]
        assert v <= tgt and v <= 1.25 * meas, (name, jt, v)


def test_mbc_full_preview_is_level_and_on_speed(default_walks):
    m = default_walks["mbc@d"]
    assert max(m["roll_deg"]["peak"], m["pitch_deg"]["peak"]) <= 0.5      # measured 0.051
    assert abs(m["mean_speed_mps"] / m["commanded_speed_mps"] - 1) <= 0.05  # measured +1.1 %


def test_floor_beats_every_family_at_its_look_ahead(default_walks):
    for p in "01d":
        floor = default_walks[f"mbc@{p}"]["tracking_rms_deg"]
        for fam in ("pid", "rafc"):
            other = default_walks[f"{fam}@{p}"]["tracking_rms_deg"]
            assert all(other[jt] > floor[jt] for jt in TYPES), (fam, p)


def test_paper_claim_at_equal_information_on_the_default_walk(default_walks):
    # measured rafc/pid: p=0 0.72/0.44/0.86, p=1 0.72/0.39/0.79, p=d 0.94/0.29/0.32 (the claim holds)
    for p in "01d":
        r, q = default_walks[f"rafc@{p}"]["tracking_rms_deg"], default_walks[f"pid@{p}"]["tracking_rms_deg"]
        assert all(r[jt] / q[jt] < 1.0 for jt in TYPES), (p, r, q)


def test_best_rafc_at_full_preview_at_its_measured_level(default_walks):
    # The benchmark's target (<= 1 deg on every type) is missed on the shoulder: measured 2.06/0.63/0.57
    # on the default walk (docs/benchmark.md explains why); asserted at the measured level + 20 %.
    v = default_walks["rafc@d"]["tracking_rms_deg"]
    for jt, meas in zip(TYPES, (2.063, 0.628, 0.569)):
        assert v[jt] <= 1.2 * meas, (jt, v)
    assert v["thigh"] <= 1.0 and v["shank"] <= 1.0


def test_committed_defaults_reproduce_their_recorded_training_score():
    """docs/benchmark_tuning.json holds the tuning run that produced DEFAULT_PARAMS; re-scoring a
    committed set on the training scenarios gives exactly its recorded score (deterministic)."""
    from comet_sim.experiments.benchmark import score_run
    from comet_sim.base.config import to_dict
    from comet_sim.controllers.registry import DEFAULT_PARAMS, TUNING_RECORD
    rec = json.loads((ROOT / "docs" / "benchmark_tuning.json").read_text())
    assert rec["record"] == TUNING_RECORD
    name = "rafc@d"
    assert to_dict(DEFAULT_PARAMS[name]) == to_dict(type(DEFAULT_PARAMS[name])(**rec["tuned"][name]["params"]))
    scores = [score_run((name, None, to_dict(DEFAULT_PARAMS[name]), sc, rec["record"]["duration_s"]))
              for sc in scenario_set(rec["record"]["train_seeds"])]
    for jt in TYPES:
        assert np.mean([s[jt] for s in scores]) == pytest.approx(rec["tuned"][name]["train_score_deg"][jt], rel=1e-9)


def test_compare_links_each_runs_recording(tmp_path):
    from comet_sim.cli import main
    out = tmp_path / "cmp"
    assert main(["compare", "--duration", "2", "--quiet", "--out", str(out), "--controllers", "mbc@1"]) == 0
    page = (out / "comparison.html").read_text()
    assert "href='mbc@1/run.rrd'" in page and (out / "mbc@1" / "run.rrd").is_file()


def test_non_finite_valve_command_is_a_divergence():
    from comet_sim.sim.scenario import walk_config
    from comet_sim.sim.walk import run_walk
    from comet_sim.sim.metrics import compute_metrics

    class Broken:
        name, horizon = "broken", 0

        def reset(self, y0):
            self.k = 0

        def step(self, y, r):
            self.k += 1
            return np.full(18, np.nan) if self.k > 20 else np.zeros(18)

    res = run_walk(walk_config(duration=3.0), controller=Broken())
    assert res.status == "diverged" and "non-finite valve command of L1_shoulder at t=1.20 s" in res.cause
    m = compute_metrics(res)
    assert m["diverged"] and res.n == 20


def test_stand_reports_a_sag_as_a_fall(tmp_path):
    p = subprocess.run([sys.executable, "-m", "comet_sim.cli", "stand", "--duration", "3", "--supply-pressure",
                        "0.5", "--out", str(tmp_path / "s")], capture_output=True, text=True, timeout=120)
    assert p.returncode == 1, p.stderr
    m = json.loads((tmp_path / "s" / "metrics.json").read_text())
    assert m["fell"] and m["status"] == "fell" and "sagged" in m["cause"] and "limit 0.15 m" in m["cause"]


@pytest.mark.parametrize("family", ["pid", "fuzzy-fixed", "rafc", "mbc"])
def test_every_tuning_start_point_is_one_its_family_runs(family):
    """scripts/tune.py's start, as the table it passes to each run: fuzzy-fixed's with adaptation off."""
    import importlib.util
    from pathlib import Path

    from comet_sim.base.config import to_dict
    from comet_sim.controllers.registry import make_controller
    path = Path(__file__).resolve().parents[1] / "scripts" / "tune.py"
    spec = importlib.util.spec_from_file_location("tune_script", path)
    tune = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tune)
    for level in ("0", "1", "d"):
        make_controller(f"{family}@{level}", params=to_dict(tune.start_params(family)))

"""Headless walking runs: tracking, stability, recording, report, compare, exit codes."""
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from comet_sim.cli import main
from comet_sim.output.recording import read_joint_series
from comet_sim.sim.scenario import walk_config
from comet_sim.sim.walk import run_walk
from comet_sim.sim.metrics import compute_metrics

# Honest measured levels of the default controllers (tuned by scripts/tune.py, docs/benchmark.md)
# on a 20 s flat forward walk, each about 15 % above the measured value. Measured, 20 s, deg
# shoulder/thigh/shank: rafc (= rafc@1) 6.64/1.14/2.21, roll peak 1.82, pitch peak 1.08;
# pid (= pid@0) 8.27/2.94/2.77; rafc-preview (= rafc@d) 2.30/0.68/0.59.
RAFC_TRACKING_RMS_DEG_MAX = {"shoulder": 7.64, "thigh": 1.31, "shank": 2.54}
ROLL_PITCH_PEAK_DEG_MAX = 2.1
# Tracking-RMS ratios per joint type on the same 20 s walk, at the measured level + 0.1:
# rafc/pid measured 0.80/0.39/0.80 (note: rafc sees r(k+1), pid r(k); the benchmark compares
# them at equal look-ahead, tests/test_benchmark.py), rafc-preview/rafc 0.35/0.60/0.27,
# rafc-preview/pid 0.28/0.23/0.21 (<= 0.7).
RAFC_OVER_PID_MAX = {"shoulder": 0.9, "thigh": 0.49, "shank": 0.9}
PREVIEW_OVER_RAFC_MAX = {"shoulder": 0.45, "thigh": 0.7, "shank": 0.37}
PREVIEW_OVER_PID_MAX = 0.7


@pytest.fixture(scope="module")
def walk_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("walk") / "run"
    rc = main(["walk", "--duration", "20", "--out", str(out), "--quiet"])
    return out, rc


def test_20s_walk_tracks_and_stays_level(walk_dir):
    out, rc = walk_dir
    assert rc == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == "ok" and not m["fell"] and m["cause"] is None
    for jt, lim in RAFC_TRACKING_RMS_DEG_MAX.items():
        assert m["tracking_rms_deg"][jt] <= lim, (jt, m["tracking_rms_deg"])
    assert m["roll_deg"]["peak"] <= ROLL_PITCH_PEAK_DEG_MAX
    assert m["pitch_deg"]["peak"] <= ROLL_PITCH_PEAK_DEG_MAX
    assert m["distance_m"] > 0.5
    assert m["min_margin_m"] > 0.2
    for key in ("controller", "sim_time_s", "fell", "cause", "distance_m", "mean_speed_mps", "lateral_drift_m",
                "yaw_drift_deg", "roll_deg", "pitch_deg", "min_margin_m", "tracking_rms_deg",
                "tracking_rms_mm", "joints", "scenario"):
        assert key in m
    assert {"wall_time_s", "realtime_factor"} <= set(m["wall"])


def test_timeseries_columns(walk_dir):
    out, _ = walk_dir
    header = (out / "timeseries.csv").read_text().splitlines()[0].split(",")
    assert header[0] == "t_s"
    for c in ("L1_shoulder_ref_rad", "L1_shoulder_pos_rad", "L1_shoulder_u_frac", "L1_shoulder_uhyd_frac", "R3_shank_pos_rad",
              "roll_deg", "pitch_deg", "yaw_deg", "x_m", "y_m", "z_m", "margin_m"):
        assert c in header
    units = ("_s", "_rad", "_deg", "_m", "_frac")
    assert all(c.endswith(units) for c in header), [c for c in header if not c.endswith(units)]


def _rerun_bin():
    exe = Path(sys.executable).with_name("rerun")
    return str(exe) if exe.exists() else shutil.which("rerun")


def test_recording_verifies_and_reads_back_one_sample_per_tick(walk_dir):
    out, _ = walk_dir
    rrd = out / "run.rrd"
    assert rrd.stat().st_size > 0
    r = subprocess.run([_rerun_bin(), "rrd", "verify", str(rrd)], capture_output=True, text=True,
                       env={**os.environ, "RERUN_ANALYTICS": "false"})
    assert r.returncode == 0, r.stderr
    n_ticks = len((out / "timeseries.csv").read_text().splitlines()) - 1
    for series in ("ref_deg", "pos_deg", "err_deg", "u", "u_hyd"):
        assert read_joint_series(rrd, f"/joints/L1_thigh/{series}") == n_ticks


def test_report_is_self_contained_and_rerenders(walk_dir, tmp_path):
    out, _ = walk_dir
    html = (out / "report.html").read_text()
    assert html.count("data:image/png;base64,") >= 5
    assert "http://" not in html and "https://" not in html and "<link" not in html
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    (copy / "report.html").unlink()
    assert main(["report", str(copy)]) == 0
    assert (copy / "report.html").read_text().count("data:image/png;base64,") >= 5


def test_compare_runs_every_controller_on_the_same_scenario(tmp_path):
    from comet_sim.experiments.compare import LEADERBOARD
    out = tmp_path / "cmp"
    assert main(["compare", "--duration", "4", "--seed", "3", "--no-rrd", "--quiet", "--out", str(out)]) == 0
    comp = json.loads((out / "comparison.json").read_text())
    assert [r["controller"] for r in comp["leaderboard"]] == list(LEADERBOARD)
    assert len(LEADERBOARD) == 12 and {r["lookahead"] for r in comp["leaderboard"]} == {"0", "1", "d"}
    scen = []
    for name in LEADERBOARD:
        m = json.loads((out / name / "metrics.json").read_text())
        assert m["controller"] == name
        scen.append({k: v for k, v in m["scenario"].items() if k != "controller"})
    assert all(s == scen[0] for s in scen) and scen[0]["seed"] == 3
    html = (out / "comparison.html").read_text()
    assert "<table>" in html and html.count("report.html'") == 12


def test_forced_fall_exits_1_with_cause(tmp_path, capsys):
    out = tmp_path / "fall"
    rc = main(["walk", "--duration", "20", "--supply-pressure", "1.5", "--no-rrd", "--quiet", "--out", str(out)])
    assert rc == 1
    m = json.loads((out / "metrics.json").read_text())
    assert m["fell"] is True and m["cause"] and "t=" in m["cause"]
    assert (out / "report.html").exists()


def test_same_seed_same_numbers():
    cfg = walk_config(duration=3.0)
    a, b = compute_metrics(run_walk(cfg)), compute_metrics(run_walk(cfg))
    a.pop("wall"), b.pop("wall")
    assert json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)


def test_backward_walk_moves_backward():
    m = compute_metrics(run_walk(walk_config(duration=16.0, direction="backward")))
    assert m["status"] == "ok"
    assert m["distance_m"] > 0.3        # distance is measured along the commanded direction


@pytest.fixture(scope="module")
def tracking_20s():
    out = {}
    for name in ("pid", "rafc", "rafc-preview"):
        m = compute_metrics(run_walk(walk_config(controller=name, duration=20.0)))
        assert m["status"] == "ok", (name, m["cause"])
        out[name] = m["tracking_rms_deg"]
    return out


def test_rafc_against_tuned_pid_at_the_measured_level(tracking_20s):
    rafc, pid = tracking_20s["rafc"], tracking_20s["pid"]
    for jt, lim in RAFC_OVER_PID_MAX.items():
        assert rafc[jt] / pid[jt] <= lim, (jt, rafc, pid)


def test_rafc_preview_beats_rafc_and_pid(tracking_20s):
    prev, rafc, pid = tracking_20s["rafc-preview"], tracking_20s["rafc"], tracking_20s["pid"]
    for jt, lim in PREVIEW_OVER_RAFC_MAX.items():
        assert prev[jt] / rafc[jt] <= lim, (jt, prev, rafc)
        assert prev[jt] / pid[jt] <= PREVIEW_OVER_PID_MAX, (jt, prev, pid)


def test_ten_minute_rafc_walk_theta_bounded_adapting_and_compensation_exact():
    """The long run on the MuJoCo closed loop (600 s of walking)."""
    from comet_sim.controllers.registry import make_controller
    cfg = walk_config(duration=600.0)
    ctrl = make_controller("rafc", ts=0.06)
    res = run_walk(cfg, controller=ctrl)
    assert res.status == "ok", res.cause
    M0 = ctrl.M0
    norms = np.linalg.norm(ctrl.theta, axis=1)
    assert np.all(norms <= 2 * M0 * 1.05)                       # eq. 14 bound, small margin
    assert np.max(res.theta_norm) <= 2 * np.max(M0) * 1.05
    moved = np.linalg.norm(ctrl.theta - ctrl.theta0, axis=1) / np.linalg.norm(ctrl.theta0, axis=1)
    for t, name in enumerate(("shoulder", "thigh", "shank")):
        assert moved[t::3].min() > 0.03, (name, moved[t::3])      # adaptation really moved theta
    # eq. 15: u_hyd(k) = eta [r(k+d) - y(k)] exactly, r taken from the logged references
    d = ctrl.d
    n = res.n - int(d.max())
    cols = np.arange(18)
    r_ahead = res.y_ref[np.arange(n)[:, None] + d[None, :], cols[None, :]]
    np.testing.assert_array_equal(res.u_hyd[:n], ctrl.eta * (r_ahead - res.y[:n]))

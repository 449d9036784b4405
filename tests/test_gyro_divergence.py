"""A gyro run whose control or state blows up ends as diverged (exit 1, time and cause, files
written, no MuJoCo warnings); the warp backend's refusal without CUDA is one line on stderr."""
from __future__ import annotations

import dataclasses
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import matplotlib
import numpy as np
import pytest

matplotlib.use("Agg")

import comet_sim.sim.gyro as simgyro  # noqa: E402
from comet_sim.cli import main as cli_main  # noqa: E402
from comet_sim.output.gyro import plottable, write_report  # noqa: E402
from comet_sim.plants.gyro import NOMINAL  # noqa: E402
from comet_sim.sim.gyro import MJ_MAXVAL, simulate  # noqa: E402

QUICK = dict(duration=0.05, t0=0.01)


def _assert_diverged(res, what: str):
    m = res.metrics
    assert res.diverged and res.exit_code == 1 and m["diverged"] is True
    assert m["cause"] is not None and what in m["cause"] and f"at t={m['t_end_nd']:g}" in m["cause"], m["cause"]
    n = len(res.arrays["t"])
    assert m["t_end_nd"] == pytest.approx(n * res.config.timestep)
    # every row kept is one MuJoCo accepted: no reset to zero, nothing beyond MuJoCo's limit
    for key in ("q", "qd", "u"):
        a = res.arrays[key]
        assert np.isfinite(a).all() and (np.abs(a) < MJ_MAXVAL).all(), key
    assert not (res.arrays["q"][1:] == 0.0).all(axis=1).any(), "state reset by MuJoCo"


#: every controlled variant x fuzzy-input reading x a parameter that blows u up (the fuzzy
#: controller alone has no compensator gain kd)
BLOWUPS = [(c, fi, bad) for c in ("fuzzy", "fuzzy-sc", "fuzzy-sc-tanh") for fi in ("q_qdot", "e_edot", "xy")
           for bad in (dict(kd=1e200), dict(kd=1e308), dict(gamma=1e12), dict(gamma=1e300))
           if not (c == "fuzzy" and "kd" in bad)]


@pytest.mark.parametrize("controller, fuzzy_input, bad", BLOWUPS)
def test_huge_control_is_divergence_at_its_step(controller, fuzzy_input, bad, capfd):
    res = simulate(dict(controller=controller, fuzzy_input=fuzzy_input, **QUICK, **bad))
    _assert_diverged(res, "control input")
    # caught at the first bad u (before, MuJoCo reset the state and the run went on to the end)
    assert len(res.arrays["t"]) < 40
    out, err = capfd.readouterr()
    assert "WARNING" not in err and "unstable" not in err and out == "", err[:500]


def test_kd_1e9_still_diverges_in_position():
    res = simulate(dict(kd=1e9, **QUICK))
    _assert_diverged(res, "|x| or |y| reached 1000")


def test_nonfinite_or_huge_velocity_and_acceleration(monkeypatch, capfd):
    for qd0 in ((1e11, 0.0), (math.nan, 0.0), (0.0, math.inf)):
        monkeypatch.setattr(simgyro, "QD0", qd0)
        res = simulate(dict(controller="open-loop", **QUICK))
        _assert_diverged(res, "velocity")
        assert res.metrics["t_end_nd"] == 0.0
    monkeypatch.undo()
    res = simulate(dict(controller="open-loop", **QUICK), params=dataclasses.replace(NOMINAL, wx2=1e13))
    _assert_diverged(res, "acceleration")
    assert "WARNING" not in capfd.readouterr().err


def test_mujoco_warning_counters_are_a_divergence(monkeypatch, tmp_path):
    """What the loop's own checks let through, MuJoCo's bad-value counters catch after the step."""
    monkeypatch.chdir(tmp_path)                          # MuJoCo logs its warning to MUJOCO_LOG.TXT
    monkeypatch.setattr(simgyro, "MJ_MAXVAL", 1e300)     # as if the checks before the step missed it
    res = simulate(dict(kd=1e200, **QUICK))
    assert res.diverged and res.metrics["cause"].startswith("MuJoCo: Nan, Inf or huge value in ")
    assert res.metrics["t_end_nd"] == 0.0 and np.isnan(res.arrays["q_final"]).all()


def test_runs_that_do_not_diverge_are_untouched():
    res = simulate(dict(duration=0.2, t0=0.1))
    assert res.status == "ok" and res.metrics["cause"] is None and len(res.arrays["t"]) == 800


def test_plots_cope_with_nonfinite_and_huge_values(tmp_path):
    a = plottable([1.0, math.nan, math.inf, -1e308, 2.0])
    assert a[0] == 1.0 and a[4] == 2.0 and np.isnan(a[1:4]).all()
    res = simulate(dict(duration=0.02, t0=0.01, csv_stride=1))
    res.arrays["u"][3] = 1e308
    res.arrays["u"][4] = -math.inf
    res.arrays["q"][5] = math.nan
    res.arrays["s"][6] = 1e308
    write_report(res, tmp_path / "report.html")
    assert (tmp_path / "report.html").stat().st_size > 1000


def _config(tmp_path: Path, **kv) -> str:
    p = tmp_path / "gyro.toml"
    p.write_text("".join(f"{k} = {v!r}\n" for k, v in kv.items()))
    return str(p)


@pytest.mark.parametrize("bad, rrd", [(dict(kd=1e200), False), (dict(kd=1e308), False),
                                      (dict(gamma=1e12), True)])
def test_cli_gyro_exits_1_with_files_and_no_warnings(bad, rrd, tmp_path, capfd, monkeypatch):
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "o2"
    argv = ["gyro", "--config", _config(tmp_path, duration=0.5, t0=0.1, **bad), "--out", str(out), "--quiet"]
    rc = cli_main(argv + ([] if rrd else ["--no-rrd"]))
    o, err = capfd.readouterr()
    assert rc == 1 and err == "" and o == "", (rc, err[:500])
    m = json.loads((out / "metrics.json").read_text())
    assert m["diverged"] is True and "control input" in m["cause"] and f"t={m['t_end_nd']:g}" in m["cause"]
    files = {"metrics.json", "timeseries.csv", "report.html"} | ({"run.rrd"} if rrd else set())
    assert files <= set(os.listdir(out)) and not (out / "error.log").exists()
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()


def test_cli_gyro_compare_exits_1_when_a_controlled_run_diverges(tmp_path, capfd, monkeypatch):
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "cmp"
    rc = cli_main(["gyro-compare", "--config", _config(tmp_path, duration=0.01, t0=0.005, kd=1e200),
                   "--out", str(out), "--quiet"])
    assert rc == 1 and capfd.readouterr().err == ""
    rows = {(r["disturbance"], r["controller"]): r for r in json.loads((out / "comparison.json").read_text())["runs"]}
    assert rows[("f1", "fuzzy-sc-tanh")]["diverged"] and not rows[("f1", "fuzzy")]["diverged"]
    assert (out / "comparison.html").exists()


def _warp_state():
    try:
        import mujoco_warp  # noqa: F401
        import warp  # noqa: F401
    except ImportError:
        return None
    return True


@pytest.mark.skipif(_warp_state() is None, reason="MuJoCo Warp is not installed (pip install 'comet-sim[gpu]')")
def test_warp_refusal_without_cuda_is_one_line(tmp_path):
    """In a fresh process (Warp not yet initialised): no banner on stdout, no driver warning."""
    probe = subprocess.run([sys.executable, "-c", "import warp, sys; sys.exit(0 if warp.is_cuda_available() else 3)"],
                           capture_output=True, timeout=300)
    if probe.returncode == 0:
        pytest.skip("a CUDA device is present")
    spec = tmp_path / "s.toml"
    spec.write_text('kind = "walk"\ncontrollers = ["pid"]\n[base]\nduration = 0.6\n')
    r = subprocess.run([sys.executable, "-m", "comet_sim", "sweep", str(spec), "--batch", "2", "--backend", "warp",
                        "--out", str(tmp_path / "out")], capture_output=True, text=True, timeout=300,
                       cwd=tmp_path)
    err = r.stderr.splitlines()
    assert r.returncode == 2 and r.stdout == "" and len(err) == 1 and "CUDA" in err[0], (r.stdout, r.stderr)
    assert not (tmp_path / "out").exists()

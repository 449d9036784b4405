"""Every gyro metric key and identify fit key names its unit (``rms_error_nd``, ``wn_rad_s``, ``T_s``),
a sweep names the metric's column by that key, and files written before the keys named their
units (``rms_error``, ``t_end``, ``wn``, ``T``) are still read: ``comet-sim report`` on an older gyro
run, a resumed sweep's older results.csv, :mod:`comet_sim.base.renames` on older JSON."""
from __future__ import annotations

import csv
import json

import matplotlib
import pytest

matplotlib.use("Agg")

from comet_sim.base import renames  # noqa: E402
from comet_sim.cli import main as cli_main  # noqa: E402
from comet_sim.sim.gyro import METRIC_UNITS, simulate, config_from_mapping  # noqa: E402

OLD_GYRO_KEYS = ("rms_error", "max_abs_error_window", "window", "peak_input", "input_total_variation",
                 "sliding_rms", "theta_max_abs", "t_end")


def _as_before(m: dict) -> dict:
    """A gyro metrics.json as comet-sim wrote it before the keys named their units."""
    back = {new: old for old, new in renames.GYRO_METRIC_KEYS.items()}
    old = {back.get(k, k): v for k, v in m.items()}
    old["units_by_key"] = {back.get(k, k): v for k, v in m["units_by_key"].items()}
    return old


@pytest.fixture(scope="module")
def metrics():
    return json.loads(json.dumps(simulate(config_from_mapping({"duration": 0.4, "t0": 0.2})).metrics))


def test_gyro_metric_keys_name_their_units(metrics):
    assert not set(OLD_GYRO_KEYS) & set(metrics)
    assert {f"{k}_nd" for k in OLD_GYRO_KEYS} <= set(metrics)
    assert set(metrics["units_by_key"]) == set(METRIC_UNITS) and set(METRIC_UNITS) - {"wall"} <= set(metrics)
    for k, unit in METRIC_UNITS.items():          # nd <=> _nd; counts (steps) and the wall clock as they are
        if k != "scenario":
            assert k.endswith("_nd") == unit.startswith("nd"), (k, unit)
    assert metrics["steps"] == 1600 and metrics["window_steps"] == 800 and metrics["window_nd"] == [0.2, 0.4]


def test_an_older_gyro_metrics_file_reads_as_the_new_keys(metrics):
    old = _as_before(metrics)
    assert "rms_error" in old and "rms_error_nd" not in old and "t_end" in old["units_by_key"]
    assert renames.gyro_metrics(old) == metrics
    assert renames.gyro_metrics(metrics) == metrics                      # a current file as it is


def test_report_knows_an_older_gyro_run(tmp_path, metrics, capsys):
    for name, m in (("new", metrics), ("old", _as_before(metrics))):
        d = tmp_path / name
        d.mkdir()
        (d / "metrics.json").write_text(json.dumps(m))
        (d / "timeseries.csv").write_text("t_nd,x_nd\n0,0\n")
        assert cli_main(["report", str(d)]) == 2
        err = capsys.readouterr().err
        assert "holds a gyroscope run" in err, (name, err)
        assert not (d / "report.html").exists()


def test_gyro_compare_rows_and_units_name_their_units(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "c"
    assert cli_main(["gyro-compare", "--duration", "0.4", "--t0", "0.2", "--quiet", "--out", str(out)]) in (0, 1)
    comp = json.loads((out / "comparison.json").read_text())
    for row in comp["runs"]:
        assert not set(OLD_GYRO_KEYS) & set(row) and "rms_error_nd" in row and "t_end_nd" in row
        for k in row:
            if k in comp["units"] and str(comp["units"][k]).startswith("nd"):
                assert k.endswith("_nd"), k
    assert "rms_error_nd" in comp["units"] and "rms_error" not in comp["units"]
    assert comp["targets"]["f1"]["why_no_verdict"] is None
    html = (out / "comparison.html").read_text()
    assert "RMS e_x [nd]" in html and "window scored [nd]" in html


def test_fit_record_names_the_units():
    import numpy as np

    from comet_sim.experiments.identify import UNITS, fit_record
    rec = fit_record({"joint": "L2_thigh", "fit": {"zeta": 2.0, "wn_rad_s": 3.0, "T_s": 0.2},
                      "target": {"zeta": 2.928, "wn_rad_s": 4.477, "T_s": 0.2}, "max_err_db": 0.1,
                      "max_err_deg": 1.0, "omega": np.ones(2), "G": np.ones(2)})
    assert {"zeta", "wn_rad_s", "T_s", "max_error_vs_eq17_db", "max_error_vs_eq17_deg"} <= set(rec)
    assert not {"wn", "T"} & set(rec) and rec["units"] == UNITS == {"T_s": "s", "wn_rad_s": "rad/s",
                                                                    "zeta": "1 (damping ratio)"}


def test_fit_eq17_names_the_units():
    from comet_sim.experiments.identify import fit_eq17
    from comet_sim.hydraulics import eq17_response
    w = [0.1, 0.3, 1.0, 3.0]
    fit = fit_eq17(w, eq17_response(w, 2.5, 4.0, 0.25))
    assert list(fit) == ["zeta", "wn_rad_s", "T_s"]
    assert fit["zeta"] == pytest.approx(2.5, rel=1e-4) and fit["wn_rad_s"] == pytest.approx(4.0, rel=1e-4)
    assert fit["T_s"] == pytest.approx(0.25, rel=1e-4)


@pytest.mark.parametrize("col, old", [("rms_error_nd.x", "rms_error.x"), ("t_end_nd", "t_end"),
                                      ("window_nd", "window"), ("window_steps", "window_steps"),
                                      ("zeta", "zeta"), ("distance_m", "distance_m"), ("wall.total_s", "wall.total_s")])
def test_the_column_an_older_sweep_wrote(col, old):
    from comet_sim.experiments.sweep_results import name_before_units
    assert name_before_units(col) == renames.column_before_units(col) == old

"""Edges a review found in the metrics, the report and the sweep.

1. the seed's whole documented range, 2**63 - 1 included (no float rounding at the end);
2. hydraulic power follows a ``pressure_drop`` fault (supply pressure x flow, the pressure after it);
3. progress on a turning walk: the travel and the command measured along the same line;
4. the walk report tables the course, feet and energy metrics, and names every dimensional
   scenario key's unit;
5. the sweep library checks ``threads`` and ``backend`` even without ``batch``; a device backend
   runs each batch on one plant (grouped) and never falls back to MuJoCo C, and what it cannot
   run is refused before anything runs;
6. an interrupted sweep's results.csv is a CSV of no rows, and its summary warns of nothing.

A few short walks (3-20 s simulated).
"""
from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

import comet_sim as cs
from comet_sim.base.config import ConfigError


# --------------------------------------------------------------------------- 1. seed range
def test_the_seeds_documented_range_is_accepted_to_its_last_value():
    assert cs.walk_config(seed=2**63 - 1).seed == 2**63 - 1
    with pytest.raises(ConfigError, match=r"seed: .*\[0, 9223372036854775807\]"):
        cs.walk_config(seed=2**63)
    with pytest.raises(ConfigError, match="seed"):
        cs.walk_config(seed=-1)


# --------------------------------------------------------------------------- 2. power after a pressure drop
def test_hydraulic_power_uses_the_supply_pressure_after_a_pressure_drop():
    from comet_sim.sim.metrics import supply_pressure_mpa
    dropped = cs.run_walk(cs.walk_config({"terrain": "slope", "duration": 10.0,
                                          "faults": [{"kind": "pressure_drop", "time": 0.0, "value": 10.0}]}))
    low = cs.run_walk(cs.walk_config(terrain="slope", duration=10.0, supply_pressure=10.0))
    p = supply_pressure_mpa(dropped)
    assert p.shape == (dropped.n,) and np.all(p == 10.0)
    a, b = cs.compute_metrics(dropped), cs.compute_metrics(low)
    assert np.array_equal(dropped.q, low.q)           # the same walk: a drop at 0 is a 10 MPa supply
    assert math.isclose(a["hydraulic_power_w"]["mean"], b["hydraulic_power_w"]["mean"], rel_tol=1e-12)
    assert a["cost_of_transport"] is not None
    assert math.isclose(a["cost_of_transport"], b["cost_of_transport"], rel_tol=1e-12)


def test_supply_pressure_steps_down_at_the_faults_tick():
    from types import SimpleNamespace

    from comet_sim.sim.metrics import supply_pressure_mpa
    t = np.arange(10) * 0.06
    res = SimpleNamespace(n=10, t=t, cfg=SimpleNamespace(supply_pressure=14.0),
                          fault_times=[{"t": 0.3, "kind": "pressure_drop", "value": 9.0},
                                       {"t": 0.12, "kind": "valve_stuck", "value": 0.2}])
    assert supply_pressure_mpa(res).tolist() == [14.0] * 5 + [9.0] * 5


# --------------------------------------------------------------------------- 3. progress on a turning walk
def test_progress_of_a_turning_walk_is_measured_along_its_commanded_chord():
    m = cs.compute_metrics(cs.run_walk(cs.walk_config(controller="mbc", yaw_rate=0.05, duration=30.0)))
    # 1.2 rad of turn after the start: along the start heading the body covers a chord's
    # projection only (~0.8 of it); along the commanded chord it covers about all of it
    assert 0.9 < m["progress_ratio"] < 1.15, m["progress_ratio"]
    assert m["cost_of_transport"] is not None and m["cost_of_transport"] > 0
    straight = cs.compute_metrics(cs.run_walk(cs.walk_config(controller="mbc", duration=30.0)))
    assert straight["progress_m"] == pytest.approx(straight["distance_m"], abs=0.02)


# --------------------------------------------------------------------------- 4. report
def test_field_units_come_from_the_help_text():
    from comet_sim.base.config import field_units
    from comet_sim.sim.scenario import WalkConfig
    u = field_units(WalkConfig)
    assert u["speed"] == "m/s" and u["payload"] == "kg" and u["slope_deg"] == "deg" and "controller" not in u


def test_the_walk_report_tables_the_terrain_metrics_and_every_keys_unit(tmp_path):
    from comet_sim.output.walk_report import SCENARIO_UNITS
    for key in ("slope_deg", "step_rise", "step_run", "terrain_length", "terrain_run_in", "obstacle_size",
                "obstacle_height", "obstacle_density", "heading_kp", "heading_ki", "swing_ramp", "duration"):
        assert SCENARIO_UNITS.get(key), key
    out = tmp_path / "run"
    cs.save_run(cs.walk_config(terrain="slope", duration=4.0), out, rrd=False)
    page = (out / "report.html").read_text()
    for words in ("height gained", "foot slip, total / largest leg", "hydraulic power mean / peak",
                  "hydraulic energy", "cost of transport", "touch-down height error median / max",
                  "<th>slope_deg</th><td>10</td><td>deg</td>"):
        assert words in page, words


# --------------------------------------------------------------------------- 5. sweep: threads, backend
SPEC = {"controllers": ["pid"], "base": {"duration": 0.6}, "grid": {"payload": [0.0, 300.0]}}


@pytest.mark.parametrize("kw,field", [(dict(threads=0), "threads"), (dict(threads=5), "threads"),
                                      (dict(backend="nope"), "backend"), (dict(backend="warp-cpu"), "backend")])
def test_the_sweep_library_checks_threads_and_backend_without_batch(kw, field, tmp_path):
    out = tmp_path / "sweep"
    with pytest.raises(ConfigError) as e:
        cs.sweep(SPEC, out, workers=1, **kw)
    assert e.value.field == field
    assert not out.exists()


def test_device_batches_are_grouped_by_plant():
    from comet_sim.experiments.sweep import batch_chunks, expand, as_spec
    spec = as_spec({"controllers": ["pid"], "seeds": [0, 1], "base": {"duration": 0.6},
                    "grid": {"payload": [0.0, 300.0]}})
    scs = expand(spec)
    assert [sc["payload"] for sc in scs] == [0.0, 300.0, 0.0, 300.0]
    cpu = batch_chunks("walk", scs, 2)
    assert [[c["payload"] for c in ch] for ch in cpu] == [[0.0, 300.0], [0.0, 300.0]]      # in order
    dev = batch_chunks("walk", scs, 2, backend="warp-cpu")
    assert [[c["payload"] for c in ch] for ch in dev] == [[0.0, 0.0], [300.0, 300.0]]       # one plant each
    assert sorted(c["seed"] for ch in dev for c in ch) == [0, 0, 1, 1]


def test_a_device_batch_that_fails_never_falls_back_to_mujoco_c(monkeypatch):
    from comet_sim.experiments import sweep
    from comet_sim.experiments.protocol import experiment
    exp = experiment("walk")

    def boom(*a, **k):
        raise RuntimeError("device lost")
    monkeypatch.setattr(type(exp), "simulate_batch", staticmethod(boom), raising=False)
    ran = []
    monkeypatch.setattr(sweep, "run_scenario", lambda kind, sc: ran.append(sc))
    rows = sweep.run_scenarios_batched("walk", [{"controller": "pid", "duration": 0.6}], 1, backend="warp-cpu")
    assert ran == [] and rows[0]["status"] == "error" and "device lost" in rows[0]["error"]


def test_a_warp_sweep_refuses_what_the_device_cannot_run_before_anything_runs(tmp_path):
    pytest.importorskip("mujoco_warp")
    spec = {"controllers": ["pid"], "seeds": [0, 1], "base": {"duration": 0.6,
            "faults": [{"kind": "pressure_drop", "time": 0.3, "value": 9.0}]}}
    out = tmp_path / "sweep"
    with pytest.raises(ConfigError, match="pressure_drop") as e:
        cs.sweep(spec, out, workers=1, batch=2, backend="warp-cpu")
    assert e.value.field == "backend" and not out.exists()


def test_a_sweep_json_names_a_device_backend():
    from comet_sim.experiments.sweep import as_spec, expand, spec_doc
    spec = as_spec(SPEC)
    assert "backend" not in spec_doc(spec, expand(spec))              # cpu: the files of before
    assert spec_doc(spec, expand(spec), "warp-cpu")["backend"] == "warp-cpu"


# --------------------------------------------------------------------------- 6. an interrupted sweep's files
def test_results_csv_without_rows_is_a_header_and_its_summary_warns_of_nothing(tmp_path):
    from comet_sim.experiments.sweep import RESULTS, ResultsCSV, as_spec, expand, read_results, write_summary
    spec = as_spec(SPEC)
    sink = ResultsCSV(tmp_path / RESULTS, ["run_id", "status", "error", "kind", "payload"])
    sink.close()
    text = (tmp_path / RESULTS).read_text()
    assert text.strip() == "run_id,status,error,kind,payload"
    assert read_results(tmp_path / RESULTS) == []
    resumed = ResultsCSV(tmp_path / RESULTS, ["run_id", "status"], resume=True)       # resumable
    resumed.close()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        write_summary(tmp_path, spec, expand(spec))


# --------------------------------------------------------------------------- 7. units in results.csv
def test_results_csv_names_the_unit_of_every_scenario_key_that_has_one(tmp_path):
    """Every CSV header names its units: a scenario key's column carries its field's unit
    (``payload_kg``), the library reads it back as the key, and a results.csv written before
    the units (bare ``payload``) is resumed in its own columns."""
    import csv

    from comet_sim.base.config import field_units
    from comet_sim.experiments.sweep import RESULTS, read_results, result_columns, run_sweep
    from comet_sim.experiments.sweep_results import ResultsCSV, unit_column
    from comet_sim.sim.scenario import WalkConfig
    cols = result_columns("walk")
    assert cols["payload"] == "payload_kg" and cols["speed"] == "speed_mps" and cols["duration"] == "duration_s"
    assert cols["supply_pressure"] == "supply_pressure_mpa" and cols["slope_deg"] == "slope_deg"
    assert cols["obstacle_density"] == "obstacle_density_per_m2" and "faults" not in cols
    assert set(cols) == set(field_units(WalkConfig)) and unit_column("yaw_rate", "rad/s") == "yaw_rate_rad_s"
    spec = {"kind": "walk", "seeds": [0], "base": {"duration": 0.3}, "grid": {"payload": [0.0, 50.0]}}
    out = tmp_path / "sw"
    run_sweep(spec, out, workers=1, quiet=True, summary=False)
    header = next(csv.reader(open(out / RESULTS)))
    assert "payload_kg" in header and "duration_s" in header and "payload" not in header
    metric_cols = set(header) - set(cols.values())
    assert not metric_cols & set(cols.values())           # no metric column takes a key's column name
    rows = read_results(out / RESULTS)
    assert sorted(r["payload"] for r in rows) == [0.0, 50.0] and {r["duration"] for r in rows} == {0.3}
    assert all("payload_kg" in r for r in read_results(out / RESULTS, keys=False))
    # an older file, its key columns bare: resumed rows keep those columns
    old = tmp_path / "old.csv"
    old.write_text("run_id,status,error,kind,payload\n0123456789abcdef,ok,,walk,10.0\n")
    sink = ResultsCSV(old, ["run_id", "status", "error", "kind", "payload"], resume=True, columns=cols)
    sink.append({"run_id": "fedcba9876543210", "status": "ok", "error": None, "kind": "walk", "payload": 20.0})
    sink.close()
    assert next(csv.reader(open(old))) == ["run_id", "status", "error", "kind", "payload"]
    assert [r["payload"] for r in read_results(old)] == [10.0, 20.0]

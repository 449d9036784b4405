"""`comet-sim sweep`: a small sweep on a 2-worker LocalCluster, rows equal direct runs,
interruption + --resume, a failing scenario, random draws, bad input (exit 2, nothing written)."""
from __future__ import annotations

import logging
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("distributed")

import cloudpickle  # noqa: E402  (a dependency of distributed)
from distributed import Client, LocalCluster  # noqa: E402

from comet_sim import cli

import comet_sim.experiments.sweep as sweep  # noqa: E402
from comet_sim.base.config import ConfigError  # noqa: E402
from comet_sim.sim.scenario import walk_config  # noqa: E402
from comet_sim.sim.walk import run_walk
from comet_sim.sim.metrics import compute_metrics  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SHORT = 6.0      # s of walking per run (short runs; the gait plan needs a swing of every leg)

SMALL_TOML = f"""
kind = "walk"
controllers = ["rafc", "pid"]

[base]
duration = {SHORT}

[grid]
payload = [0.0, 150.0]
supply_pressure = [10.0, 14.0]
"""

# the failing scenario: injected through the runner (pickled by value to the workers)
cloudpickle.register_pickle_by_value(sys.modules[__name__])


def failing_runner(kind, scenario):
    """run_scenario, except that the payload-75 scenario raises inside the worker."""
    if scenario.get("payload") == 75.0:
        raise RuntimeError("injected failure for payload 75")
    return sweep.run_scenario(kind, scenario)


@pytest.fixture(scope="module")
def client():
    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                           silence_logs=logging.ERROR)
    c = Client(cluster)
    yield c
    c.close()
    cluster.close()


@pytest.fixture(scope="module")
def small(client, tmp_path_factory):
    """The small sweep, run once: 2 params x 2 values x 2 controllers."""
    d = tmp_path_factory.mktemp("sweep")
    spec = sweep.parse_spec(sweep.loads_toml(SMALL_TOML))
    res = sweep.run_sweep(spec, d / "out", client=client)
    return spec, res, d / "out"


def _scenario_of(row, keys):
    return {k: row[k] for k in keys}


def test_small_sweep_rows_equal_direct_runs(small):
    spec, res, out = small
    rows = sweep.read_results(out / "results.csv")
    assert res.total == 8 and res.ran == 8 and res.errors == 0
    assert len(rows) == 8
    assert len({r["run_id"] for r in rows}) == 8
    keys = ["duration", "controller", "payload", "supply_pressure"]
    for k in ["run_id", "status", "error", "kind", *keys, "tracking_rms_deg.thigh", "roll_deg.peak",
              "pitch_deg.peak", "fell", "wall.wall_time_s"]:
        assert k in rows[0], k
    combos = {(r["controller"], r["payload"], r["supply_pressure"]) for r in rows}
    assert combos == {(c, p, s) for c in ("rafc", "pid") for p in (0.0, 150.0) for s in (10.0, 14.0)}
    for r in rows:
        sc = _scenario_of(r, keys)
        assert r["run_id"] == sweep.run_id("walk", sc)
        m = compute_metrics(run_walk(walk_config(sc)))
        direct = sweep.metrics_row("walk", m)
        got = {k: v for k, v in r.items() if not k.startswith("wall.")}
        for k, v in direct.items():
            if k.startswith("wall."):
                continue
            assert k in got, k
            if isinstance(v, float) and math.isnan(v):
                assert math.isnan(got[k]), k
            else:
                assert got[k] == v, (k, got[k], v)
        # and a few nested values read straight from metrics.json's structure
        assert r["tracking_rms_deg.shank"] == m["tracking_rms_deg"]["shank"]
        assert r["roll_deg.peak"] == m["roll_deg"]["peak"]
        assert r["status"] == m["status"]


def test_summary_html(small):
    _, _, out = small
    html = (out / "summary.html").read_text()
    assert html.count("<img") == 3           # one figure per swept key (payload, supply_pressure), one by controller
    assert "Fall rate" in html and "rafc" in html and "pid" in html
    assert "http://" not in html and "https://" not in html


def test_report_rerenders_a_sweep_summary(small, tmp_path):
    import shutil

    from comet_sim.cli import main
    _, _, out = small
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    (copy / "summary.html").unlink()
    assert main(["report", str(copy)]) == 0
    html = (copy / "summary.html").read_text()
    assert html.count("<img") == 3 and "Fall rate" in html


def test_failing_scenario_gives_error_row(client, tmp_path):
    spec = sweep.parse_spec({"controllers": ["rafc"], "base": {"duration": SHORT},
                             "grid": {"payload": [0.0, 75.0, 150.0]}})
    res = sweep.run_sweep(spec, tmp_path / "out", client=client, runner=failing_runner)
    rows = sweep.read_results(tmp_path / "out" / "results.csv")
    assert len(rows) == 3 and res.errors == 1
    by = {r["payload"]: r for r in rows}
    assert by[75.0]["status"] == "error"
    assert "injected failure for payload 75" in by[75.0]["error"]
    for p in (0.0, 150.0):
        assert by[p]["status"] == "ok" and by[p]["error"] is None
        assert by[p]["tracking_rms_deg.thigh"] is not None


def test_run_that_raises_records_error():
    """run_scenario itself never raises: a run failing inside the simulator is an error row."""
    row = sweep.run_scenario("walk", {"duration": SHORT, "timestep": 0.0007})   # does not divide 0.06 s
    assert row["status"] == "error" and "timestep" in row["error"]
    assert row["run_id"] == sweep.run_id("walk", {"duration": SHORT, "timestep": 0.0007})


def _count(path: Path) -> int:
    try:
        return max(0, len(path.read_text().splitlines()) - 1)
    except FileNotFoundError:
        return 0


def test_interrupted_sweep_resumes_without_repeats(client, tmp_path):
    spec = tmp_path / "sweep.toml"
    spec.write_text(f'controllers = ["rafc"]\nseeds = [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]\n'
                    f'[base]\nduration = {SHORT}\n')
    out = tmp_path / "out"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen([sys.executable, "-m", "comet_sim.cli", "sweep", str(spec), "--out", str(out),
                             "--workers", "1", "--quiet"], cwd=ROOT, env=env, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    results = out / "results.csv"
    t0 = time.time()
    try:
        while _count(results) < 2 and time.time() - t0 < 120 and proc.poll() is None:
            time.sleep(0.05)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)          # the sweep and its worker processes
        proc.wait(timeout=30)
    before = results.read_text()
    n_before = _count(results)
    assert 2 <= n_before < 10, (n_before, proc.stderr.read().decode()[-2000:])
    # re-run with --resume (against the shared cluster, through the CLI)
    rc = cli.main(["sweep", str(spec), "--out", str(out), "--resume", "--quiet",
                   "--scheduler", client.scheduler.address])
    assert rc == 0
    after = results.read_text()
    assert after.startswith(before.rsplit("\n", 1)[0])   # rows already there are kept as they were
    rows = sweep.read_results(results)
    ids = [r["run_id"] for r in rows]
    assert len(rows) == 10 and len(set(ids)) == 10
    assert sorted(r["seed"] for r in rows) == list(range(10))
    assert all(r["status"] == "ok" for r in rows)
    # resuming a finished sweep runs nothing
    res = sweep.run_sweep(sweep.load_spec(spec), out, resume=True, client=client)
    assert res.ran == 0 and res.skipped == 10
    assert sweep.read_results(results) == rows


def test_resume_after_partial_line(small, client, tmp_path):
    """A results.csv cut mid-row (killed while writing): the partial row is dropped and re-run."""
    spec, _, full = small
    out = tmp_path / "out"
    out.mkdir()
    lines = (full / "results.csv").read_text().splitlines(keepends=True)
    (out / "results.csv").write_text("".join(lines[:4]) + lines[4][:37])
    res = sweep.run_sweep(spec, out, resume=True, client=client)
    assert res.skipped == 3 and res.ran == 5
    rows = sweep.read_results(out / "results.csv")
    assert len(rows) == 8 and len({r["run_id"] for r in rows}) == 8
    ref = {r["run_id"]: r for r in sweep.read_results(full / "results.csv")}
    for r in rows:
        assert {k: v for k, v in r.items() if not k.startswith("wall.")} == \
               {k: v for k, v in ref[r["run_id"]].items() if not k.startswith("wall.")}


def test_gyro_sweep(client, tmp_path):
    spec = sweep.parse_spec({"kind": "gyro", "controllers": ["fuzzy", "fuzzy-sc-tanh"],
                             "base": {"duration": 0.3, "t0": 0.1, "disturbance": "f1"}})
    res = sweep.run_sweep(spec, tmp_path / "out", client=client)
    rows = sweep.read_results(tmp_path / "out" / "results.csv")
    assert res.errors == 0 and len(rows) == 2
    for r in rows:
        assert r["status"] == "ok" and r["rms_error_nd.x"] > 0 and r["steps"] == 1200
    # each metric's column is its metrics.json key (which names the unit), not a second name for it
    head = (tmp_path / "out" / "results.csv").read_text().splitlines()[0].split(",")
    from comet_sim.sim.gyro import METRIC_UNITS
    for k in ("rms_error_nd", "max_abs_error_window_nd", "peak_input_nd", "input_total_variation_nd",
              "sliding_rms_nd"):
        assert {f"{k}.x", f"{k}.y"} <= set(head), head
    assert {"t_end_nd", "window_nd", "theta_max_abs_nd", "steps", "window_steps"} <= set(head), head
    assert not [c for c in head if "_nd_nd" in c or c.split(".")[0] in ("rms_error", "t_end", "units_by_key")]
    assert {c.split(".")[0] for c in head} >= set(METRIC_UNITS) - {"wall", "scenario", "scenario_units"}
    html = (tmp_path / "out" / "summary.html").read_text()
    assert "Divergence" in html


# ----------------------------------------------------------------------------- spec parsing

def test_random_draws_and_param_overrides():
    doc = {"controllers": ["rafc"], "base": {"duration": SHORT},
           "grid": {"payload": [0, 100]},
           "random": {"n": 3, "seed": 5, "friction": [0.4, 1.2]}}
    spec = sweep.parse_spec(doc, ["dead_zone=0.05,0.1", "payload=50"])
    scs = sweep.expand(spec)
    assert len(scs) == 1 * 1 * 2 * 3               # controllers x payload(50) x dead_zone x draws
    assert {s["payload"] for s in scs} == {50.0} and {s["dead_zone"] for s in scs} == {0.05, 0.1}
    fr = sorted({s["friction"] for s in scs})
    assert len(fr) == 3 and all(0.4 <= f <= 1.2 for f in fr)
    assert sweep.expand(sweep.parse_spec(doc, ["dead_zone=0.05,0.1", "payload=50"])) == scs   # seeded
    assert sweep.parse_param("seed=1,2") == ("seed", [1, 2])
    assert sweep.parse_param("terrain=flat,rough") == ("terrain", ["flat", "rough"])
    # the run id is of the normalised scenario: 100 and 100.0 are the same run
    a = sweep._normalise("walk", {"payload": 100})
    assert sweep.run_id("walk", a) == sweep.run_id("walk", {"payload": 100.0})


@pytest.mark.parametrize("doc,params,msg", [
    ({"grid": {"paylod": [1, 2]}}, [], "unknown parameter"),
    ({"random": {"n": 2, "friction": [1.0]}}, [], "range"),
    ({"grid": {"payload": [1]}}, ["nope=1"], "unknown parameter"),
    ({"controllers": []}, [], "empty sweep"),
    ({"grid": {"payload": [700.0]}}, [], "outside the allowed range"),
    ({"gird": {}}, [], "unknown sweep key"),
])
def test_spec_errors(doc, params, msg):
    with pytest.raises(ConfigError, match=msg):
        sweep.expand(sweep.parse_spec(doc, params))


# ----------------------------------------------------------------------------- bad input via the CLI

BAD = {
    "unknown key": ('[grid]\npaylod = [1.0, 2.0]\n', [], "unknown parameter"),
    "empty sweep": ('[grid]\npayload = []\n', [], "empty sweep"),
    "nothing swept": ('[base]\nduration = 6.0\n', [], "empty sweep"),
    "malformed TOML": ('[grid\npayload = [1.0]\n', [], "malformed TOML"),
    "unreachable scheduler": (SMALL_TOML, ["--scheduler", "tcp://127.0.0.1:9", "--timeout", "2"], "cannot reach"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_input_exits_2_one_line_nothing_written(case, tmp_path, capsys):
    text, extra, msg = BAD[case]
    spec = tmp_path / "s.toml"
    spec.write_text(text)
    out = tmp_path / "out"
    t0 = time.time()
    rc = cli.main(["sweep", str(spec), "--out", str(out), *extra])
    err = capsys.readouterr().err
    assert rc == 2
    assert time.time() - t0 < 15
    assert err.count("\n") == 1 and err.startswith("comet-sim: error:") and msg in err, err
    assert not out.exists()


def test_a_metric_named_like_a_swept_key_never_overwrites_its_column():
    """The walk's metrics heading_hold and speed_hold (booleans of what ran) and faults (the events
    that fired) share names with scenario keys: the row keeps what was asked for, and the metric
    goes under metric.<name> where it differs (batched or not)."""
    import json

    from comet_sim.experiments.sweep import run_scenario, run_scenarios_batched
    scen = [{"duration": 0.6, "controller": "pid", "terrain": "slope", "heading_hold": "on"},
            {"duration": 0.6, "controller": "pid", "heading_hold": "off",
             "faults": [{"kind": "pressure_drop", "time": 0.3, "value": 10.0}]}]
    for rows in ([run_scenario("walk", sc) for sc in scen], run_scenarios_batched("walk", scen, threads=2)):
        a, b = rows
        assert a["status"] == "ok" and b["status"] == "ok", (a["error"], b["error"])
        assert a["heading_hold"] == "on" and a["metric.heading_hold"] is True
        assert a["terrain"] == "slope" and a["controller"] == "pid" and "metric.controller" not in a
        assert b["heading_hold"] == "off"
        assert json.loads(b["faults"])[0]["kind"] == "pressure_drop"
        assert "metric.faults" in b

"""Reliability: no hangs, bounded sizes, faults that act as written, one exit-code table.

A. ``--scheduler`` honours ``--timeout`` for the whole connection (a listener on
   127.0.0.1 that accepts and never answers); a FIFO where results.csv goes is
   refused instead of blocking; absurd sweeps (grid product or random draws over
   ``MAX_RUNS``) and walks (duration / timestep over ``MAX_PHYSICS_STEPS``) are
   refused at once with their size;
B. faults that could never act (after the run's last control tick) or that name a
   field they would ignore are refused naming the field; faults that fall on one
   tick all act and are all reported (metrics.json and report.html);
C. the README's exit codes per command: ``compare`` 1 when a run fell, ``sweep``
   0 with fell rows (1 only for error rows), ``bench`` 0 with missed targets.

Walks are 1-2 s simulated and run in-process.
"""
from __future__ import annotations

import json
import os
import socket
import threading
import time
from collections import defaultdict
from pathlib import Path

import pytest

from comet_sim import cli
from comet_sim.base.config import ConfigError
from comet_sim.base.constants import CONTROL_PERIOD
from comet_sim.sim.scenario import MAX_PHYSICS_STEPS, walk_config


def run_cli(argv) -> int:
    try:
        return cli.main([str(a) for a in argv])
    except SystemExit as e:
        return int(e.code or 0)


def one_line_error(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("comet-sim: error: ") and "Traceback" not in err, err
    return lines[0]


@pytest.fixture
def cwd(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    return tmp_path


# ============================================================================= A. hangs and sizes

@pytest.fixture
def silent_listener():
    """A TCP listener on 127.0.0.1 that accepts every connection and never sends a byte."""
    srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    srv.bind(("127.0.0.1", 0))
    srv.listen(8)
    held, stop = [], threading.Event()

    def accept():
        srv.settimeout(0.2)
        while not stop.is_set():
            try:
                held.append(srv.accept()[0])
            except (socket.timeout, OSError):
                continue
    th = threading.Thread(target=accept, daemon=True)
    th.start()
    yield f"tcp://127.0.0.1:{srv.getsockname()[1]}", held
    stop.set()
    th.join(2)
    for c in held:
        c.close()
    srv.close()


@pytest.fixture
def alarm():
    """Fail (instead of hanging the suite) if the test blocks for 30 s."""
    import signal

    def hung(signum, frame):
        raise TimeoutError("blocked for 30 s: the connection is not bounded by --timeout")
    old = signal.signal(signal.SIGALRM, hung)
    signal.alarm(30)
    yield
    signal.alarm(0)
    signal.signal(signal.SIGALRM, old)


def test_scheduler_that_never_answers_times_out(silent_listener, cwd, capsys, alarm):
    pytest.importorskip("distributed")
    addr, held = silent_listener
    t0 = time.monotonic()
    rc = run_cli(["sweep", "--param", "seed=0", "--scheduler", addr, "--timeout", "1.5", "--out", "sw", "--quiet"])
    wall = time.monotonic() - t0
    line = one_line_error(capsys.readouterr().err)
    assert rc == 2 and "scheduler" in line and "within 1.5 s" in line, line
    assert held, "the listener was never reached: the test did not exercise the handshake"
    assert wall < 1.5 + 6.0, wall              # the timeout plus start-up (imports), not forever
    assert not (cwd / "sw" / "results.csv").exists()


def test_scheduler_connect_is_bounded_in_the_library(silent_listener, alarm):
    pytest.importorskip("distributed")
    import comet_sim.experiments.sweep as sweep
    addr, _ = silent_listener
    t0 = time.monotonic()
    with pytest.raises(ConfigError) as e:
        sweep.connect(scheduler=addr, timeout=1.0)
    assert e.value.field == "scheduler" and time.monotonic() - t0 < 4.0
    assert not [t for t in threading.enumerate() if not t.daemon and t is not threading.main_thread()], \
        "a non-daemon thread of the failed client is left behind (the process could not exit)"


@pytest.mark.parametrize("mode", ["--resume", "--overwrite"])
def test_fifo_in_place_of_results_csv_is_refused(mode, cwd, capsys):
    (cwd / "sw").mkdir()
    os.mkfifo(cwd / "sw" / "results.csv")
    (cwd / "sw" / "sweep.json").write_text("{}\n")          # a previous sweep's file: left as it was
    (cwd / "s.toml").write_text("seeds = [0]\n[base]\nduration = 0.12\n")
    t0 = time.monotonic()
    rc = run_cli(["sweep", "s.toml", "--out", "sw", mode, "--quiet", "--workers", "1"])
    line = one_line_error(capsys.readouterr().err)
    assert rc == 2 and "not a regular file" in line, line
    assert time.monotonic() - t0 < 5.0           # refused before the cluster starts
    assert (cwd / "sw" / "sweep.json").read_text() == "{}\n"     # nothing removed before refusing


def test_absurd_grid_refused_at_once_with_its_size(cwd, capsys):
    import comet_sim.experiments.sweep as sweep
    # 101 x 100 = 10100 runs; expanding them (each validated, ~10 ms) would take minutes
    payload = ", ".join(str(float(i)) for i in range(101))
    (cwd / "s.toml").write_text(f"seeds = {list(range(100))}\n[grid]\npayload = [{payload}]\n")
    with pytest.raises(ConfigError):           # first in the library: a missing cap fails here, at once
        sweep.load_spec(cwd / "s.toml")
    t0 = time.monotonic()
    rc = run_cli(["sweep", "s.toml", "--out", "sw", "--quiet"])
    line = one_line_error(capsys.readouterr().err)
    assert time.monotonic() - t0 < 3.0
    assert rc == 2 and "10100 runs" in line and "100 seed" in line and "101 payload" in line, line
    assert not (cwd / "sw").exists()


@pytest.mark.parametrize("doc,field,size", [
    ({"random": {"n": 10 ** 9, "friction": [0.1, 1.0]}}, "random.n", "1000000000"),
    ({"seeds": list(range(20)), "random": {"n": 1000, "friction": [0.1, 1.0]}}, "sweep", "20000 runs"),
    ({"grid": {"payload": [0.0, 1.0]}, "controllers": ["pid", "rafc"]}, None, None),     # 4 runs: fine
])
def test_sweep_size_cap(doc, field, size):
    import comet_sim.experiments.sweep as sweep
    if field is None:
        assert sweep.parse_spec(doc).grid["payload"] == [0.0, 1.0]
        return
    with pytest.raises(ConfigError) as e:
        sweep.parse_spec(doc)
    assert e.value.field == field and size in str(e.value) and str(sweep.MAX_RUNS) in str(e.value)


def test_sweep_at_the_cap_is_accepted():
    import comet_sim.experiments.sweep as sweep
    spec = sweep.parse_spec({"random": {"n": sweep.MAX_RUNS, "friction": [0.1, 1.0]}})
    assert spec.n_random == sweep.MAX_RUNS


def test_walk_with_absurd_step_count_refused(cwd, capsys):
    with pytest.raises(ConfigError):           # first in the library: a missing cap fails here, at once
        walk_config({"duration": 7200.0, "timestep": 1e-4})
    (cwd / "c.toml").write_text("duration = 7200.0\ntimestep = 0.0001\n")    # 7.2e7 physics steps
    t0 = time.monotonic()
    rc = run_cli(["walk", "--config", "c.toml", "--out", "run", "--quiet"])
    line = one_line_error(capsys.readouterr().err)
    assert rc == 2 and "timestep" in line and "7.2e+07" in line, line
    assert time.monotonic() - t0 < 3.0 and not (cwd / "run").exists()
    # just under the cap: accepted (and not run here)
    ok = walk_config({"duration": MAX_PHYSICS_STEPS * 1e-4 * 0.999, "timestep": 1e-4})
    assert ok.duration / ok.timestep <= MAX_PHYSICS_STEPS


# ============================================================================= B. faults

def _faults_toml(faults, **keys) -> str:
    lines = [f"{k} = {json.dumps(v)}" for k, v in keys.items()]
    for f in faults:
        lines.append("[[faults]]")
        lines += [f"{k} = {json.dumps(v)}" for k, v in f.items()]
    return "\n".join(lines) + "\n"


@pytest.mark.parametrize("fault,field,words", [
    ({"kind": "pressure_drop", "time": 3.0, "value": 9.8}, "faults[0].time", "never fires"),
    # the last control tick of a 3 s run is at 2.94 s: 2.95 s would never act either
    ({"kind": "pressure_drop", "time": 2.95, "value": 9.8}, "faults[0].time", "2.94"),
    ({"kind": "valve_stuck", "time": 99.0, "joint": "L1_thigh", "value": 0.5}, "faults[0].time", "never fires"),
    ({"kind": "pressure_drop", "time": 1.0, "joint": "L1_thigh", "value": 9.8}, "faults[0].joint", "every joint"),
    ({"kind": "sensor_dropout", "time": 1.0, "joint": "L1_thigh", "value": 0.5}, "faults[0].value", "no value"),
])
def test_faults_that_cannot_act_as_written_are_refused(fault, field, words, cwd, capsys):
    with pytest.raises(ConfigError) as e:
        walk_config({"duration": 3.0, "faults": [fault]})
    assert e.value.field == field and words in str(e.value), str(e.value)
    (cwd / "c.toml").write_text(_faults_toml([fault], duration=3.0))
    rc = run_cli(["walk", "--config", "c.toml", "--out", "run", "--quiet"])
    line = one_line_error(capsys.readouterr().err)
    assert rc == 2 and field in line, line
    assert not (cwd / "run").exists()


def test_fault_at_the_last_tick_is_accepted():
    cfg = walk_config({"duration": 3.0, "faults": [{"kind": "pressure_drop", "time": 2.94, "value": 9.8}]})
    assert cfg.faults[0].time == 2.94


def test_faults_on_one_tick_all_act_and_are_all_reported(cwd, capsys):
    """Three faults inside one control period (0.49, 0.50, 0.53 s -> the tick at 0.54 s) and one later."""
    faults = [{"kind": "pressure_drop", "time": 0.50, "value": 9.8},
              {"kind": "valve_stuck", "time": 0.49, "joint": "L1_thigh", "value": 0.3},
              {"kind": "sensor_dropout", "time": 0.53, "joint": "R2_shank"},
              {"kind": "valve_stuck", "time": 0.9, "joint": "R3_shoulder", "value": -0.2}]
    (cwd / "c.toml").write_text(_faults_toml(faults, duration=1.2, controller="pid"))
    rc = run_cli(["walk", "--config", "c.toml", "--out", "run", "--quiet", "--no-rrd"])
    capsys.readouterr()
    assert rc == 0
    m = json.loads((cwd / "run" / "metrics.json").read_text())
    got = [(f["kind"], f["joint"], round(f["t_s"], 6)) for f in m["faults"]]
    tick = round(9 * CONTROL_PERIOD, 6)                                # 0.54 s
    assert got == [("valve_stuck", "L1_thigh", tick), ("pressure_drop", "all", tick),
                   ("sensor_dropout", "R2_shank", tick), ("valve_stuck", "R3_shoulder", round(15 * CONTROL_PERIOD, 6))]
    html = (cwd / "run" / "report.html").read_text()
    section = html[html.index("Faults (red dotted lines)"):]
    section = section[:section.index("Metrics")]
    for kind, joint in [("valve_stuck", "L1_thigh"), ("pressure_drop", "all"), ("sensor_dropout", "R2_shank"),
                        ("valve_stuck", "R3_shoulder")]:
        assert kind in section and joint in section, (kind, joint)
    assert section.count("valve_stuck") == 2


def test_faults_on_one_tick_all_reach_the_plant():
    from comet_sim.base.constants import JOINT_NAMES
    from comet_sim.plants.comet3 import Comet3
    from comet_sim.sim.walk import run_walk
    cfg = walk_config({"duration": 1.2, "controller": "pid",
                       "faults": [{"kind": "pressure_drop", "time": 0.5, "value": 7.0},
                                  {"kind": "valve_stuck", "time": 0.5, "joint": "L2_thigh", "value": 0.25}]})
    robot = Comet3(cfg.plant_config())
    res = run_walk(cfg, robot=robot)
    after = res.t >= 0.5 - 1e-9
    assert robot.supply_pressure_mpa == 7.0
    assert (res.u[after, JOINT_NAMES.index("L2_thigh")] == 0.25).all()
    assert len(res.fault_times) == 2 and res.fault_times[0]["t"] == res.fault_times[1]["t"]


# ============================================================================= C. exit codes per command

def test_compare_exits_1_when_a_run_fell(cwd, capsys):
    rc = run_cli(["compare", "--controllers", "pid@0", "--duration", "2", "--supply-pressure", "1.5",
                  "--no-rrd", "--quiet", "--out", "c"])
    capsys.readouterr()
    doc = json.loads((cwd / "c" / "comparison.json").read_text())
    assert [r["status"] for r in doc["leaderboard"]] == ["fell"]
    assert rc == 1


def test_sweep_exits_0_with_fell_rows(cwd, capsys):
    pytest.importorskip("distributed")
    import comet_sim.experiments.sweep as sweep
    (cwd / "s.toml").write_text('controllers = ["pid"]\n[base]\nduration = 2.0\n[grid]\nsupply_pressure = [1.5]\n')
    rc = run_cli(["sweep", "s.toml", "--out", "sw", "--quiet", "--workers", "1"])
    capsys.readouterr()
    rows = sweep.read_results(cwd / "sw" / sweep.RESULTS)
    assert [r["status"] for r in rows] == ["fell"]
    assert rc == 0


def test_bench_exits_0_with_missed_targets(cwd, capsys, monkeypatch):
    import comet_sim.experiments.bench as bench

    def missed(quick=False, quiet=True):       # every measured ratio below its target
        doc = defaultdict(lambda: defaultdict(lambda: 0.001))
        doc["mode"] = "quick"
        doc["ratios"] = {k: 0.001 for k in bench.TARGETS}
        doc["targets"] = dict(bench.TARGETS)
        doc["targets_met"] = {k: False for k in bench.TARGETS}
        return doc
    monkeypatch.setattr(bench, "run_all", missed)
    rc = run_cli(["bench", "--out", "b.json"])
    out = capsys.readouterr().out
    assert rc == 0 and "MISSED" in out
    assert not any(json.loads((cwd / "b.json").read_text())["targets_met"].values())


def test_readme_exit_table_names_these_codes():
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    table = readme[readme.index("| code | meaning | commands |"):]
    table = table[:table.index("\n\n")]
    assert "`compare` if any run fell" in table
    assert "fell rows are 0" in table
    assert "`bench`" in table and "missed" in table

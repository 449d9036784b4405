"""The command line's edges found by review (a fuzzer of every command's options, and signals,
concurrency and files):

* an empty ``--out``, ``--config``, ``--scheduler`` or sweep spec is refused, never read as "none";
* ``bench --out`` never replaces a device, FIFO or socket, and a too-long name is bad input;
* a ``--connect`` host the resolver cannot encode is bad input, not an internal error;
* a value in ``--config`` that an option replaces is still checked (walk and gyro);
* numeric options name their range, negative spellings such as ``-inf`` included;
* compare refuses options of the other suites; ``--param`` and ``--controllers`` refuse empty items;
* ``report`` refuses a tampered walk ``metrics.json``;
* ``sweep --resume`` over a results.csv that holds only a header widens it;
* ``stand`` and ``identify`` with ``--overwrite`` remove an older comparison's run folders;
* compare keeps a run whose files were written when a signal came.
"""
from __future__ import annotations

import json
import os
import signal
import stat

import pytest

from comet_sim import cli

WALK = ["walk", "--duration", "0.12", "--no-rrd", "--quiet"]


def run_cli(argv) -> int:
    try:
        return cli.main([str(a) for a in argv])
    except SystemExit as e:
        return int(e.code or 0)


def one_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert "Traceback" not in err[0] and "internal error" not in err[0]
    return err[0]


@pytest.fixture
def cwd(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    return tmp_path


@pytest.mark.parametrize("argv, field", [
    ([*WALK, "--out", ""], "out:"),
    (["stand", "--duration", "0.06", "--out", ""], "out:"),
    ([*WALK, "--config", "", "--out", "o"], "config:"),
    (["stand", "--duration", "0.06", "--config", "", "--out", "o"], "config:"),
    (["gyro", "--config", "", "--out", "o"], "config:"),
    (["sweep", "--param", "payload=0,1", "--scheduler", "", "--out", "o"], "scheduler:"),
    (["compare", "--suite", "heldout", "--scheduler", "", "--out", "o"], "scheduler:"),
    (["bench", "--quick", "--out", ""], "out:"),
])
def test_an_empty_path_or_address_is_refused(cwd, capsys, argv, field):
    assert run_cli(argv) == 2
    assert one_line(capsys).startswith(f"comet-sim: error: {field}")
    assert list(cwd.iterdir()) == []


def test_bench_never_replaces_a_special_file(cwd, capsys):
    fifo = cwd / "pipe.json"
    os.mkfifo(fifo)
    assert run_cli(["bench", "--quick", "--out", fifo]) == 2
    assert "not a regular file" in one_line(capsys)
    assert stat.S_ISFIFO(os.stat(fifo).st_mode)
    assert run_cli(["bench", "--quick", "--out", cwd / ("a" * 300)]) == 2
    assert "allowed at most" in one_line(capsys)


@pytest.mark.parametrize("host", ["a" * 64, "a..b:9876", "x." * 130 + "y"])
def test_a_connect_host_that_cannot_be_encoded_is_bad_input(cwd, capsys, host):
    assert run_cli([*WALK, "--connect", host, "--out", "o"]) == 2
    assert one_line(capsys).startswith("comet-sim: error: connect:")
    assert not (cwd / "o").exists()


def test_a_file_value_that_an_option_replaces_is_still_checked(cwd, capsys):
    (cwd / "w.toml").write_text('duration = "abc"\n[plant]\npayload = 1e9\n')
    assert run_cli([*WALK, "--config", "w.toml", "--duration", "0.12", "--payload", "1", "--out", "o"]) == 2
    assert "duration: expected a number, got 'abc'" in one_line(capsys)
    (cwd / "w.toml").write_text("[plant]\npayload = 1e9\n")
    assert run_cli([*WALK, "--config", "w.toml", "--payload", "1", "--out", "o"]) == 2
    assert "plant.payload: 1000000000.0 is outside the allowed range [0, 600]" in one_line(capsys)
    (cwd / "w.toml").write_text("[gait]\nspeed = 0.3\n")     # in range alone: the option's speed runs
    assert run_cli([*WALK, "--config", "w.toml", "--speed", "0.05", "--out", "o"]) == 0
    (cwd / "g.toml").write_text('gamma = "x"\n')
    assert run_cli(["gyro", "--config", "g.toml", "--gamma", "1", "--out", "g"]) == 2
    assert "gamma: expected a number, got 'x'" in one_line(capsys)
    assert not (cwd / "g").exists()


@pytest.mark.parametrize("opt, value, says", [
    ("--step-rise", "-inf", "step_rise: -inf is not a finite number"),
    ("--duty-factor", "-1e3", "duty_factor: -1000.0 is outside the allowed range"),
    ("--speed", "-.5", "speed: -0.5 is outside the allowed range"),
    ("--video-fps", "1e3", "allowed 1..240"),
    ("--video-fps", "abc", "allowed 1..240"),
])
def test_numeric_options_name_their_range(cwd, capsys, opt, value, says):
    assert run_cli([*WALK, opt, value, "--out", "o"]) == 2
    assert says in one_line(capsys)
    assert not (cwd / "o").exists()


@pytest.mark.parametrize("extra, field", [
    (["--workers", "2"], "workers"), (["--scheduler", "tcp://127.0.0.1:1"], "scheduler"),
    (["--level", "1"], "level"), (["--workers", "99999999999999999999"], "workers"),
    (["--scheduler", "abc"], "scheduler"), (["--controllers", "nope"], "controllers"),
    (["--controllers", "pid@0,,rafc@1"], "controllers"),
])
def test_compare_refuses_what_its_suite_does_not_use(cwd, capsys, extra, field):
    assert run_cli(["compare", "--duration", "0.12", *extra, "--out", "o"]) == 2
    assert one_line(capsys).startswith(f"comet-sim: error: {field}:")
    assert not (cwd / "o").exists()


def test_param_refuses_an_empty_value(cwd, capsys):
    assert run_cli(["sweep", "--param", "payload=1,,2", "--out", "o"]) == 2
    assert "an empty value between commas" in one_line(capsys)


@pytest.mark.parametrize("key, value, says", [
    ("status", 5, "is not a run status"), ("sim_time_s", -5, "a number >= 0"),
    ("controller", 7, "the controller's name as text"), ("fell", "yes", "true or false"),
    ("distance_m", float("nan"), "must be finite"),
])
def test_report_refuses_a_tampered_walk_metrics(cwd, capsys, key, value, says):
    assert run_cli([*WALK, "--out", "r"]) == 0
    m = json.loads((cwd / "r" / "metrics.json").read_text())
    m[key] = value
    (cwd / "r" / "metrics.json").write_text(json.dumps(m))
    capsys.readouterr()
    assert run_cli(["report", "r"]) == 2
    line = one_line(capsys)
    assert f"{key}:" in line and says in line


def test_resume_over_a_header_only_results_csv_widens_it(cwd, capsys):
    from comet_sim.experiments.sweep_results import read_results
    spec = cwd / "s.toml"
    spec.write_text('kind = "walk"\ncontrollers = ["pid"]\n[base]\nduration = 0.12\n[grid]\npayload = [0.0, 50.0]\n')
    assert run_cli(["sweep", spec, "--workers", "1", "--out", "d", "--quiet"]) == 0
    rows = read_results(cwd / "d" / "results.csv")
    header = (cwd / "d" / "results.csv").read_text().splitlines()[0]
    short = ",".join(header.split(",")[:8])                  # what an interrupted sweep leaves: a header only
    (cwd / "d" / "results.csv").write_text(short + "\n")
    assert run_cli(["sweep", spec, "--workers", "1", "--out", "d", "--resume", "--quiet"]) == 0
    again = read_results(cwd / "d" / "results.csv")
    assert len(again) == len(rows) == 2
    assert (cwd / "d" / "results.csv").read_text().splitlines()[0] == header
    assert run_cli(["report", "d"]) == 0


@pytest.mark.parametrize("cmd", [["stand", "--duration", "0.06"], ["identify", "--joint", "shoulder"]])
def test_stand_and_identify_overwrite_remove_a_comparison_runs(cwd, capsys, monkeypatch, cmd):
    import comet_sim.experiments.identify as identify
    monkeypatch.setattr(identify, "identify", lambda name, cfg: {
        "joint": name, "fit": {"zeta": 0.5, "wn_rad_s": 10.0, "T_s": 0.1}, "max_err_db": 0.1, "max_err_deg": 1.0})
    monkeypatch.setattr(identify, "write_outputs", lambda result, st, wall_time_s=0.0: [
        (st / f).write_text("{}") for f in identify.OUTPUT_FILES])
    assert run_cli(["compare", "--duration", "0.12", "--controllers", "pid@0", "--out", "x", "--quiet"]) == 0
    assert (cwd / "x" / "pid@0" / "metrics.json").is_file()
    (cwd / "x" / "mine.txt").write_text("a user's file")
    assert run_cli([*cmd, "--out", "x", "--overwrite", "--quiet"]) == 0
    assert not (cwd / "x" / "pid@0").exists() and (cwd / "x" / "mine.txt").is_file()


def test_compare_keeps_a_run_whose_files_were_written_when_a_signal_came(cwd, capsys, monkeypatch):
    """SIGINT while rafc@1's files are written (held until they are): the run counts as done."""
    import comet_sim.output.walk_report as wr
    real = wr.render_report
    calls = []

    def render(out):
        calls.append(out)
        if len(calls) == 2:
            os.kill(os.getpid(), signal.SIGINT)
        return real(out)
    monkeypatch.setattr(wr, "render_report", render)
    rc = run_cli(["compare", "--duration", "0.12", "--controllers", "pid@0,rafc@1", "--out", "x", "--quiet",
                  "--no-rrd"])
    assert rc == 130
    doc = json.loads((cwd / "x" / "comparison.json").read_text())
    assert doc["not_run"] == []
    assert sorted(r["controller"] for r in doc["leaderboard"]) == ["pid@0", "rafc@1"]


def test_report_of_a_comparison_names_a_broken_run_and_keeps_not_run(cwd, capsys):
    assert run_cli(["compare", "--duration", "0.12", "--controllers", "pid@0", "--out", "x", "--quiet"]) == 0
    doc = json.loads((cwd / "x" / "comparison.json").read_text())
    doc["not_run"] = ["rafc@1"]                  # as an interrupted comparison leaves it
    (cwd / "x" / "comparison.json").write_text(json.dumps(doc))
    assert run_cli(["report", "x"]) == 0
    assert json.loads((cwd / "x" / "comparison.json").read_text())["not_run"] == ["rafc@1"]
    (cwd / "x" / "pid@0" / "metrics.json").write_text("{broken")
    capsys.readouterr()
    assert run_cli(["report", "x"]) == 2
    assert "pid@0/metrics.json is not readable JSON" in one_line(capsys)
    (cwd / "x" / "pid@0" / "metrics.json").write_text(json.dumps({"status": "done"}))
    assert run_cli(["report", "x"]) == 2
    assert "pid@0/metrics.json is not a walk's metrics.json" in one_line(capsys)


def test_every_adaptation_scenario_is_valid():
    """The fixed twin takes rafc's parameters with its own family's switch (adaptation off)."""
    from comet_sim.experiments.compare import adaptation_jobs
    from comet_sim.sim.scenario import walk_config
    for level in ("0", "1", "d"):
        jobs = adaptation_jobs({}, level, 240.0)
        for case, who, sc in jobs:
            cfg = walk_config(sc)
            assert cfg.controller.startswith("rafc@" if who == "adaptive" else "fuzzy-fixed@")
        assert {who for _, who, _ in jobs} == {"adaptive", "fixed"}


@pytest.mark.parametrize("argv, field", [
    (["compare", "--suite", "adaptation", "--controllers", "pid@0", "--out", "o"], "controllers:"),
    (["sweep", "", "--out", "o"], "spec:"),
    (["bench", "--quick", "--out", " "], "out:"),
    (["report", ""], "dir:"),
])
def test_more_options_that_are_refused_not_ignored(cwd, capsys, argv, field):
    assert run_cli(argv) == 2
    assert one_line(capsys).startswith(f"comet-sim: error: {field}")
    assert list(cwd.iterdir()) == []


def test_a_file_controller_name_that_an_option_replaces_is_still_checked(cwd, capsys):
    (cwd / "c.toml").write_text('[controller]\nname = "zzz"\n')
    assert run_cli(["walk", "--config", "c.toml", "--controller", "pid", "--print-config"]) == 2
    assert one_line(capsys).startswith("comet-sim: error: controller.name: unknown value 'zzz'")


def test_the_adaptation_page_draws_its_ratios(tmp_path):
    from comet_sim.experiments.compare import adaptation_jobs, aggregate_adaptation, render_adaptation
    from comet_sim.experiments.sweep import run_id
    jobs = adaptation_jobs({}, "d", 240.0)
    rows = {}
    for case, who, sc in jobs:
        v = 1.0 if who == "fixed" else 0.7
        rows[run_id("walk", sc)] = {"status": "ok", **{f"tracking_rms_deg_second_half.{jt}": v
                                                      for jt in ("shoulder", "thigh", "shank")}}
    cases = aggregate_adaptation(jobs, rows, run_id)
    render_adaptation(tmp_path, "d", cases, 240.0)
    page = (tmp_path / "comparison.html").read_text()
    assert page.count("<img") == 1 and 'alt="adaptive / fixed tracking RMS per case"' in page


def test_adaptation_refuses_what_it_would_drop_and_takes_the_file_duration(cwd, capsys, monkeypatch):
    import comet_sim.experiments.compare as lb
    got = {}

    def stub(scen, level, out, duration=None, **k):
        lb._refuse_dropped(scen, lb.ADAPTATION_KEYS, "adaptation", "each case sets its own plant mismatch")
        got["duration"] = duration
        return []
    monkeypatch.setattr(lb, "run_adaptation_suite", stub)
    assert run_cli(["compare", "--suite", "adaptation", "--payload", "100", "--out", "a", "--quiet"]) == 2
    assert one_line(capsys).startswith("comet-sim: error: payload: not used by the adaptation suite")
    (cwd / "d.toml").write_text("duration = 150.0\n")
    assert run_cli(["compare", "--suite", "adaptation", "--config", "d.toml", "--out", "b", "--quiet"]) == 0
    assert got["duration"] == 150.0


def test_metrics_name_each_scenario_keys_unit():
    import comet_sim as cs
    m = cs.compute_metrics(cs.run_walk({"duration": 0.12}))
    u = m["scenario_units"]
    assert u["supply_pressure"] == "MPa" and u["payload"] == "kg" and u["speed"] == "m/s" and u["duration"] == "s"
    assert set(u) <= set(m["scenario"])


def test_a_sweep_of_controllers_draws_them_and_names_an_incomplete_one(cwd, capsys):
    from comet_sim.experiments.sweep_results import read_results
    (cwd / "s.toml").write_text('controllers = ["pid@0", "rafc@1"]\nseeds = [0, 1]\n[base]\nduration = 0.12\n')
    assert run_cli(["sweep", "s.toml", "--workers", "1", "--out", "d", "--quiet"]) == 0
    page = (cwd / "d" / "summary.html").read_text()
    assert 'alt="metrics by controller"' in page and "Incomplete" not in page
    assert not any(c.startswith("scenario_units") for c in read_results(cwd / "d" / "results.csv")[0])
    lines = (cwd / "d" / "results.csv").read_text().splitlines()
    (cwd / "d" / "results.csv").write_text("\n".join(lines[:3]) + "\n")      # as an interrupted sweep leaves it
    from comet_sim.experiments.sweep import load_spec, write_summary
    from comet_sim.experiments.sweep_spec import expand
    spec = load_spec(cwd / "s.toml")
    write_summary(cwd / "d", spec, expand(spec))
    page = (cwd / "d" / "summary.html").read_text()
    assert "Incomplete:" in page and "2 of 4 runs" in page


@pytest.mark.parametrize("change, says", [
    (lambda d: d.update(kind="gyro"), "gyro"),
    (lambda d: d.update(grid={"zzz": [1]}), "grid.zzz is not a walk scenario key"),
    (lambda d: d.clear(), "is not a sweep.json as written"),
])
def test_report_checks_a_sweeps_spec_file(cwd, capsys, change, says):
    (cwd / "s.toml").write_text('controllers = ["pid@0"]\n[base]\nduration = 0.12\n[grid]\npayload = [0.0]\n')
    assert run_cli(["sweep", "s.toml", "--workers", "1", "--out", "d", "--quiet"]) == 0
    doc = json.loads((cwd / "d" / "sweep.json").read_text())
    change(doc)
    (cwd / "d" / "sweep.json").write_text(json.dumps(doc))
    capsys.readouterr()
    assert run_cli(["report", "d"]) == 2
    line = one_line(capsys)
    assert "sweep.json" in line and says in line


def test_gyro_files_name_their_units_and_the_window_that_ran():
    import comet_sim as cs
    from comet_sim.sim.gyro import compute_metrics
    m = compute_metrics(cs.run_gyro(cs.GyroConfig(duration=1.00015, t0=0.5)))
    assert m["steps"] == 4001 and m["t_end_nd"] == pytest.approx(1.00025, abs=1e-12)
    assert m["window_nd"] == [0.5, m["t_end_nd"]]                       # the steps scored, not the asked end
    assert compute_metrics(cs.run_gyro(cs.GyroConfig(duration=1.5, t0=0.5)))["t_end_nd"] == 1.5
    assert m["scenario_units"]["duration"] == "nd" and m["scenario_units"]["t0"] == "nd"
    for bad in (dict(variation="0.1"), dict(duration="3", t0=1.0), dict(csv_stride=2.5), dict(seed=True)):
        with pytest.raises(cs.ConfigError):
            cs.GyroConfig(**bad)
    c = cs.GyroConfig(duration=1.0, t0=0.5)
    c.duration = 0.1                                                     # set after it was built: checked again
    with pytest.raises(cs.ConfigError, match="duration"):
        cs.run_gyro(c)
    with pytest.raises(cs.ConfigError, match="duration: expected a number"):
        cs.WalkConfig(duration="2")


def test_a_rerendered_incomplete_sweep_says_so(cwd, capsys):
    (cwd / "s.toml").write_text('controllers = ["pid@0"]\n[base]\nduration = 0.12\n[grid]\npayload = [0.0, 50.0]\n')
    assert run_cli(["sweep", "s.toml", "--workers", "1", "--out", "d", "--quiet"]) == 0
    lines = (cwd / "d" / "results.csv").read_text().splitlines()
    (cwd / "d" / "results.csv").write_text("\n".join(lines[:2]) + "\n")
    assert run_cli(["report", "d"]) == 0
    page = (cwd / "d" / "summary.html").read_text()
    assert "Incomplete:" in page and "1 of 2 runs" in page


def test_numpy_numbers_inside_a_tuple_field_pass_the_type_check():
    import numpy as np

    from comet_sim.gaits.gait import GaitConfig
    assert GaitConfig(com_xy=(np.float32(0.0), np.float32(0.01))).com_xy[1] == np.float32(0.01)

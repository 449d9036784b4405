"""Edges of the configuration surface found by a review: sweep specs that take the walk's own
tables, ranges whose ends are accepted, contradictory controller switches, and the files a
fallen run leaves."""
from __future__ import annotations

import tomllib

import pytest

from comet_sim.base.config import ConfigError


# --------------------------------------------------------------------------- 1. a sweep's tables
@pytest.mark.parametrize("text, want", [
    ('[base]\nduration = 0.5\n[base.gait]\nspeed = 0.05\n[grid]\nseed = [1]\n', {"duration": 0.5, "speed": 0.05}),
    ('[base.terrain]\nkind = "slope"\nslope_deg = 5.0\n[grid]\nseed = [1]\n', {"terrain": "slope", "slope_deg": 5.0}),
    ('[base.controller]\nname = "pid"\nparams = {kp = 2.0}\n[grid]\nseed = [1]\n',
     {"controller": "pid", "controller_params": {"kp": 2.0}}),
    ('[base.plant]\npayload = 100.0\n[base.termination]\nfall_angle_deg = 20.0\n[grid]\nseed = [1]\n',
     {"payload": 100.0, "fall_angle_deg": 20.0}),
    ('[grid.gait]\nspeed = [0.05, 0.06]\n', {"speed": 0.05}),
])
def test_a_sweeps_base_and_grid_take_the_walks_own_tables(text, want):
    """``[base.gait] speed = 0.05`` is the walk's ``[gait] speed``; it used to be dropped (the
    table replaced by the gait pattern's name) and the sweep ran the default speed, exit 0."""
    from comet_sim.experiments.sweep_spec import expand, parse_spec
    sc = expand(parse_spec(tomllib.loads(text)))[0]
    assert {k: sc[k] for k in want} == want


@pytest.mark.parametrize("text, field", [
    ('[base.gait]\nsped = 1\n[grid]\nseed = [1]\n', "base.gait.sped"),
    ('[base]\nspeed = 0.05\n[base.gait]\nspeed = 0.05\n[grid]\nseed = [1]\n', "base.gait.speed"),
    ('[random]\nn = 2\n[random.gait]\nnope = [0.05, 0.06]\n', "random.gait.nope"),
])
def test_a_sweep_table_key_unknown_or_given_twice_names_its_place(text, field):
    from comet_sim.experiments.sweep_spec import parse_spec
    with pytest.raises(ConfigError) as e:
        parse_spec(tomllib.loads(text))
    assert e.value.field == field


# --------------------------------------------------------------------------- 2. the duty factor's ends
def test_a_duty_factor_near_one_is_refused_at_once_with_the_range_that_is_accepted():
    """0.999999999 used to spend minutes and hundreds of GiB in the feasibility check (exit 70);
    now the swing must last five control periods, and the printed range's ends are accepted."""
    import re
    import time

    from comet_sim.gaits.gait import MIN_SWING_TIME, GaitConfig
    t0 = time.perf_counter()
    with pytest.raises(ConfigError) as e:
        GaitConfig(duty_factor=0.999999999)
    assert time.perf_counter() - t0 < 5.0 and e.value.field == "duty_factor"
    for ct in (6.0, 7.0, 1.0, 3.0):
        with pytest.raises(ConfigError) as e:
            GaitConfig(duty_factor=0.9999, cycle_time=ct)
        lo, hi = (float(x) for x in re.search(r"allowed range \[([\d.]+), ([\d.]+)\]", e.value.reason).groups())
        assert ct * (1 - hi) >= MIN_SWING_TIME - 1e-12
        GaitConfig(duty_factor=hi, cycle_time=ct)           # both printed ends accepted
        GaitConfig(duty_factor=lo, cycle_time=ct)
    GaitConfig(gait="tripod", duty_factor=0.5)              # the field's own lower end, 0.5, is a gait's
    with pytest.raises(ConfigError, match=r"\[0.5, 1\)"):
        GaitConfig(duty_factor=0.4)


# --------------------------------------------------------------------------- 3. the gait's dynamic ranges
@pytest.mark.parametrize("kw, field", [
    (dict(cycle_time=60.0), "cycle_time"),                 # the key given is the key named (was: speed)
    (dict(speed=0.3), "speed"),
    (dict(speed=1.0, stride=1.9), "stride"),
    (dict(yaw_rate=0.5), "yaw_rate"),
    (dict(step_height=0.45), "step_height"),
    (dict(gait="wave", cycle_time=1.5), "cycle_time"),     # its swing under 0.3 s: was blamed on duty_factor
    (dict(gait="wave", cycle_time=20.0), "cycle_time"),
    (dict(gait="wave", stride=2.0), "stride"),
    (dict(gait="wave", stride=0.1), "stride"),
    (dict(stride=1.9), "stride"),
    (dict(speed=0.01, stride=0.005), "stride"),
])
def test_an_unreachable_gait_names_the_key_given_and_a_range_whose_ends_are_accepted(kw, field):
    import re

    from comet_sim.gaits.gait import GaitConfig
    with pytest.raises(ConfigError) as e:
        GaitConfig(**kw)
    assert e.value.field == field
    lo, hi = re.search(r"allowed range (?:is )?[\[(](-?[\d.e-]+), ([\d.e-]+)\]", e.value.reason).groups()
    GaitConfig(**{**kw, field: float(hi)})                # the printed upper end is accepted
    if field != "step_height":                            # its lower end is open: (0, h]
        GaitConfig(**{**kw, field: float(lo)})


# --------------------------------------------------------------------------- 4. the family's switches
@pytest.mark.parametrize("name, key", [("fuzzy-fixed", "adaptation"), ("rafc-nocomp", "compensation"),
                                       ("rafc", "adaptation"), ("rafc", "compensation")])
def test_a_switch_against_the_controller_family_is_refused_and_its_defaults_say_what_runs(name, key):
    """fuzzy-fixed with ``adaptation = true`` used to be accepted and ignored (the dataclass's
    default matched the table); the defaults now carry the family's switches, as it runs."""
    from comet_sim.controllers.registry import _SWITCHES, default_params, make_controller, params_from_table
    fixed = _SWITCHES[name][key]
    with pytest.raises(ConfigError, match="contradicts the controller"):
        params_from_table(name, {key: not fixed})
    params_from_table(name, {key: fixed})                  # restating the family's value is fine
    assert getattr(default_params(name), key) is fixed
    assert getattr(make_controller(name).params, key) is fixed


# --------------------------------------------------------------------------- 5. wrong types name the range
@pytest.mark.parametrize("text, field, words", [
    ('[gait]\nspeed = "abc"\n', "gait.speed", "allowed range [0, 1]"),
    ('gait = 3\n', "gait", "allowed: tetrapod"),
    ("seed = 1.5\n", "seed", "allowed range [0, 9223372036854775807]"),
    ("duration = " + "9" * 400 + "\n", "duration", "allowed range [0.06, 7200]"),     # was OverflowError, exit 70
    ("[plant]\nfriction = " + "9" * 400 + "\n", "plant.friction", "allowed range"),
])
def test_a_wrong_type_or_a_huge_integer_is_refused_naming_the_fields_range(text, field, words):
    from comet_sim.sim.scenario import walk_config
    with pytest.raises(ConfigError) as e:
        walk_config(tomllib.loads(text))
    assert e.value.field == field and words in e.value.reason and len(str(e.value)) < 300


def test_a_command_line_number_that_does_not_parse_names_the_range(capsys):
    from comet_sim.cli import main
    for argv, words in ((["walk", "--duration", "abc"], "expected a number, got 'abc'; allowed range [0.06, 7200]"),
                        (["walk", "--seed", "1e3"], "expected an integer, got '1e3'; allowed range [0, ")):
        assert main(argv) == 2                   # argparse's exit is returned as the code
        err = capsys.readouterr().err.strip()
        assert words in err and len(err.splitlines()) == 1


# --------------------------------------------------------------------------- 6. which code made the numbers
def test_a_runs_page_names_the_code_that_made_its_numbers_even_when_rendered_again(tmp_path):
    """metrics.json records comet-sim's version, commit (``-dirty`` where tracked files differ) and
    date; ``report`` shows those, and a file without them says so instead of naming the code that
    renders it."""
    import json

    import comet_sim as cs
    from comet_sim.output.htmlreport import provenance_header
    from comet_sim.output.walk_report import render_report
    out = tmp_path / "run"
    m = cs.save_run(cs.walk_config(duration=0.3), out, rrd=False)
    assert set(m["wall"]["provenance"]) == {"comet_sim", "git_commit", "date"} and "provenance" not in m
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["wall"]["provenance"] == m["wall"]["provenance"]
    doc["wall"]["provenance"] = {"comet_sim": "0.0.9", "git_commit": "abc1234", "date": "2026-01-02 03:04 UTC"}
    (out / "metrics.json").write_text(json.dumps(doc))
    page = render_report(out).read_text()
    assert "abc1234" in page and "0.0.9" in page and "2026-01-02 03:04 UTC" in page
    del doc["wall"]["provenance"]
    (out / "metrics.json").write_text(json.dumps(doc))
    assert "not recorded" in render_report(out).read_text()
    assert provenance_header({})["git commit"].startswith("not recorded")


# --------------------------------------------------------------------------- 7. --overwrite leaves nothing stale
def test_compare_over_an_old_run_leaves_none_of_its_files(tmp_path, capsys):
    """``compare --overwrite`` into a walk's directory left its metrics.json, report.html ... beside
    the comparison, and ``report`` then took the directory for a walk."""
    from comet_sim.cli import main
    out = tmp_path / "ow"
    assert main(["walk", "--duration", "0.3", "--no-rrd", "--quiet", "--out", str(out)]) == 0
    assert main(["compare", "--duration", "0.3", "--controllers", "pid@0", "--no-rrd", "--quiet",
                 "--out", str(out), "--overwrite"]) == 0
    assert sorted(p.name for p in out.iterdir() if p.is_file()) == ["comparison.html", "comparison.json"]
    assert main(["report", str(out)]) == 0
    assert "comparison.html" in capsys.readouterr().out


# --------------------------------------------------------------------------- 8. the environment and addresses
def test_a_bad_mujoco_gl_or_connect_address_is_bad_input_with_nothing_written(tmp_path, monkeypatch, capsys):
    """MUJOCO_GL=bogus made ``import mujoco`` raise (exit 70, even for the gyro); a port out of
    range ran the walk with exit 0. Both are exit 2, one line, nothing written."""
    from comet_sim.cli import main
    monkeypatch.setenv("MUJOCO_GL", "bogus")
    assert main(["gyro", "--duration", "6", "--out", str(tmp_path / "g")]) == 2
    assert "MUJOCO_GL" in capsys.readouterr().err and not (tmp_path / "g").exists()
    monkeypatch.delenv("MUJOCO_GL")
    for addr in ("70000", "bogus::x", "http://", "0", "-1"):
        assert main(["walk", "--duration", "0.3", "--connect", addr, "--out", str(tmp_path / "w")]) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("comet-sim: error: connect:") and len(err.splitlines()) == 1
        assert not (tmp_path / "w").exists()


def test_the_sweep_summarys_rate_tables_name_each_keys_unit(tmp_path):
    from comet_sim.experiments.sweep import run_sweep
    out = tmp_path / "sw"
    run_sweep({"kind": "walk", "base": {"duration": 0.3}, "grid": {"speed": [0.06, 0.1]}}, out, workers=1)
    page = (out / "summary.html").read_text()
    assert "<th>speed [m/s]</th>" in page and "<th>speed</th>" not in page


# --------------------------------------------------------------------------- 9. small edges of the surface
def test_print_config_refuses_what_walk_refuses_and_random_draws_take_derived_floats(capsys):
    from comet_sim.cli import main
    from comet_sim.experiments.sweep_spec import expand, parse_spec
    for extra in (["--video-fps", "0"], ["--no-rrd", "--video-rrd"]):
        assert main(["walk", "--print-config", *extra]) == 2
    capsys.readouterr()
    runs = expand(parse_spec(tomllib.loads('[random]\nn = 3\ncycle_time = [5.0, 6.0]\nduty_factor = [0.7, 0.75]\n')))
    assert len(runs) == 3 and all(5.0 <= r["cycle_time"] <= 6.0 and 0.7 <= r["duty_factor"] <= 0.75 for r in runs)
    with pytest.raises(ConfigError, match="seed of the draws"):
        parse_spec(tomllib.loads('[random]\nn = 2\nseed = [1, 5]\n'))


def test_compare_refuses_the_controller_keys_of_its_config_file_but_takes_a_printed_one(tmp_path, capsys):
    """``[controller] name = "foo"`` ran (never checked); ``params = {kp = 1}`` was judged against
    rafc's keys. A file from ``walk --print-config`` (its default name, empty params) still runs."""
    from comet_sim.cli import main
    for text, field in (('[controller]\nname = "foo"\n', "controller.name"),
                        ("[controller]\nparams = {kp = 1.0}\n", "controller.params"), ("lookahead = 1\n", "lookahead")):
        (tmp_path / "c.toml").write_text(text)
        assert main(["compare", "--config", str(tmp_path / "c.toml"), "--controllers", "pid@0",
                     "--out", str(tmp_path / "o")]) == 2
        assert f"error: {field}: not used by compare" in capsys.readouterr().err and not (tmp_path / "o").exists()
    assert main(["walk", "--print-config"]) == 0
    (tmp_path / "p.toml").write_text(capsys.readouterr().out)
    assert main(["compare", "--config", str(tmp_path / "p.toml"), "--controllers", "pid@0", "--duration", "0.3",
                 "--no-rrd", "--quiet", "--out", str(tmp_path / "o")]) == 0
    assert main(["compare", "--suite", "adaptation", "--level", "x"]) == 2
    assert "error: level: unknown level 'x'" in capsys.readouterr().err


def test_a_faults_value_is_asked_for_where_its_kind_needs_one():
    """``[[faults]] time = 1.0`` alone was refused for a default value of 0 MPa the docs listed."""
    from comet_sim.sim.scenario import Fault, walk_config
    with pytest.raises(ConfigError, match="a pressure_drop needs a value") as e:
        walk_config({"faults": [{"time": 1.0}]})
    assert e.value.field == "faults[0].value"
    with pytest.raises(ConfigError, match="valve_stuck needs a value"):
        walk_config({"faults": [{"time": 1.0, "kind": "valve_stuck", "joint": "L1_thigh"}]})
    cfg = walk_config({"faults": [{"time": 1.0, "kind": "sensor_dropout", "joint": "L1_thigh"}]})
    assert cfg.faults[0].value is None and Fault().value is None


# --------------------------------------------------------------------------- 10. the state that stopped a run
def test_a_fallen_runs_metrics_hold_the_state_its_cause_names(tmp_path):
    """The tick rows hold the state before each period, so the state after the last one (the fall)
    was in no file: roll peak 0.81 deg under a cause of 'roll beyond 1 deg'. Now ``end_state`` and
    the peaks, travel and drifts include it; batch and single runs agree."""
    import comet_sim as cs
    from comet_sim.sim.batch import run_walk_batch
    from comet_sim.sim.metrics import compute_metrics
    cfg = cs.walk_config(duration=6.0, controller="pid", start_ramp=0.5, speed=0.12, cycle_time=4.0,
                         fall_angle_deg=1.0, faults=[{"kind": "valve_stuck", "time": 1.2, "joint": "L1_thigh",
                                                      "value": -1.0}])
    m = cs.save_run(cfg, tmp_path / "run", rrd=False)
    assert m["status"] == "fell"
    end = m["end_state"]
    assert end["t_s"] == pytest.approx(m["sim_time_s"]) and f"t={end['t_s']:.2f}" in m["cause"]
    assert max(m["roll_deg"]["peak"], m["pitch_deg"]["peak"]) >= 1.0
    assert max(abs(end["roll_deg"]), abs(end["pitch_deg"])) >= 1.0
    ok = cs.walk_config(duration=1.0)
    a, b = run_walk_batch([ok, cfg], threads=2)
    assert a.end is None and "end_state" not in compute_metrics(a)
    ma, mb = compute_metrics(b), dict(m)
    ma.pop("wall", None), mb.pop("wall", None)
    assert ma == mb


def test_a_sweep_over_an_old_comparison_leaves_none_of_its_files(tmp_path, capsys):
    from comet_sim.cli import main
    out = tmp_path / "D"
    assert main(["compare", "--duration", "0.12", "--controllers", "pid", "--out", str(out), "--no-rrd",
                 "--quiet"]) == 0
    assert main(["sweep", "--param", "duration=0.3", "--param", "speed=0.05", "--out", str(out), "--overwrite",
                 "--workers", "1", "--quiet"]) == 0
    assert sorted(p.name for p in out.iterdir() if p.is_file()) == ["results.csv", "summary.html", "sweep.json"]
    assert main(["report", str(out)]) == 0 and "summary.html" in capsys.readouterr().out


def test_second_review_edges_of_the_surface(capsys):
    """Wrong-typed family switches, a fault's value, nested sweep keys and number options name
    what they take; a sensor_dropout takes no value, not even 0."""
    from comet_sim.cli import main
    from comet_sim.controllers.registry import params_from_table
    from comet_sim.experiments.sweep_spec import parse_spec
    from comet_sim.sim.scenario import walk_config
    with pytest.raises(ConfigError, match="expected true or false"):
        params_from_table("fuzzy-fixed", {"adaptation": "false"})
    with pytest.raises(ConfigError, match=r"allowed \[-1, 1\] for valve_stuck, \(0, 35\] MPa for pressure_drop"):
        walk_config({"faults": [{"kind": "pressure_drop", "time": 0.1, "value": "5"}]})
    with pytest.raises(ConfigError, match="takes no value"):
        walk_config({"faults": [{"kind": "sensor_dropout", "time": 0.1, "joint": "L1_thigh", "value": 0.0}]})
    with pytest.raises(ConfigError) as e:
        parse_spec(tomllib.loads("[grid.gait]\nspeed = 0.05\n"))
    assert e.value.field == "grid.gait.speed"
    for argv, words in ((["stand", "--duration", "abc"], "allowed range [0.06, 3600]"),
                        (["sweep", "--param", "speed=0.05", "--batch", "x"], "allowed 1..256"),
                        (["compare", "--workers", "x"], "allowed 1 to 4 x the CPUs")):
        assert main(argv) == 2
        assert words in capsys.readouterr().err
    assert main(["compare", "--lookahead", "1"]) == 2       # compare takes family@p names, not --lookahead
    assert "unrecognized arguments: --lookahead" in capsys.readouterr().err


# --------------------------------------------------------------------------- 11. links and partial comparisons
def test_links_inside_the_output_directory_are_replaced_and_a_bad_run_folder_is_found_first(tmp_path, capsys):
    """gyro-compare wrote through ``out/f1`` -> elsewhere; compare simulated pid@0, then refused
    ``out/rafc@0`` (a link, a file) with exit 2 and wrote a comparison.json of one run."""
    from comet_sim.cli import main
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (tmp_path / "g").mkdir()
    (tmp_path / "g" / "f1").symlink_to(elsewhere)
    assert main(["gyro-compare", "--duration", "1", "--t0", "0.5", "--out", str(tmp_path / "g"), "--overwrite",
                 "--quiet"]) == 0
    assert not list(elsewhere.iterdir()) and not (tmp_path / "g" / "f1").is_symlink()
    (tmp_path / "c").mkdir()
    (tmp_path / "c" / "rafc@0").symlink_to(elsewhere)
    assert main(["compare", "--controllers", "pid@0,rafc@0", "--duration", "0.3", "--no-rrd", "--quiet",
                 "--out", str(tmp_path / "c"), "--overwrite"]) == 0
    assert not list(elsewhere.iterdir()) and (tmp_path / "c" / "rafc@0" / "metrics.json").is_file()
    (tmp_path / "d").mkdir()
    (tmp_path / "d" / "rafc@0").write_text("mine")
    assert main(["compare", "--controllers", "pid@0,rafc@0", "--duration", "0.3", "--no-rrd", "--quiet",
                 "--out", str(tmp_path / "d"), "--overwrite"]) == 2
    assert sorted(p.name for p in (tmp_path / "d").iterdir()) == ["rafc@0"]      # nothing simulated or written


def test_the_commit_recorded_is_comet_sims_own_whatever_the_environment(monkeypatch, tmp_path):
    """A GIT_DIR of another repository (or comet-sim copied into one) named that repository's commit."""
    from comet_sim.output.htmlreport import git_commit
    own = git_commit()
    other = tmp_path / "other"
    other.mkdir()
    monkeypatch.setenv("GIT_DIR", str(other))
    assert git_commit() == own


def test_resume_refuses_another_commands_directory_and_an_unreachable_scheduler_keeps_old_files(tmp_path):
    from comet_sim.cli import main
    rs = tmp_path / "rs"
    assert main(["walk", "--duration", "0.3", "--no-rrd", "--quiet", "--out", str(rs)]) == 0
    before = sorted(p.name for p in rs.iterdir())
    assert main(["sweep", "--param", "duration=0.3", "--out", str(rs), "--resume", "--workers", "1", "--quiet"]) == 2
    assert sorted(p.name for p in rs.iterdir()) == before
    sw = tmp_path / "sw"
    assert main(["sweep", "--param", "duration=0.3", "--out", str(sw), "--workers", "1", "--quiet"]) == 0
    kept = sorted(p.name for p in sw.iterdir())
    assert main(["sweep", "--param", "duration=0.3", "--param", "speed=0.06", "--out", str(sw), "--overwrite",
                 "--scheduler", "tcp://127.0.0.1:9", "--timeout", "1"]) == 2
    assert sorted(p.name for p in sw.iterdir()) == kept


def test_overwrite_removes_an_older_runs_folders_and_never_a_users(tmp_path):
    """An older compare's rafc@0/ (with a metrics.json saying ok) survived compare, sweep and walk
    --overwrite; now each command removes the run folders it did not write, and nothing else."""
    from comet_sim.cli import main
    out = tmp_path / "ov"
    assert main(["compare", "--controllers", "pid@0,rafc@0", "--duration", "0.3", "--no-rrd", "--quiet",
                 "--out", str(out)]) == 0
    (out / "mydata").mkdir()
    (out / "mydata" / "notes.txt").write_text("mine")
    for name in ("metrics.json", "results.csv", "report.html"):     # comet-sim's names, the user's folder
        (out / "mydata" / name).write_text("mine")
    (out / "runs" / "20240101-000000").mkdir(parents=True)          # an unrelated older run, two levels down
    (out / "runs" / "20240101-000000" / "metrics.json").write_text("{}")
    (out / "placeholder").mkdir()
    (out / "mine.txt").write_text("mine")
    assert main(["compare", "--controllers", "pid@0", "--duration", "0.3", "--no-rrd", "--quiet", "--out", str(out),
                 "--overwrite"]) == 0
    assert not (out / "rafc@0").exists() and (out / "pid@0" / "metrics.json").is_file()
    assert main(["sweep", "--param", "duration=0.3", "--out", str(out), "--overwrite", "--workers", "1",
                 "--quiet"]) == 0
    assert not (out / "pid@0").exists()
    assert (out / "mydata" / "notes.txt").read_text() == "mine" and (out / "mine.txt").read_text() == "mine"
    assert all((out / "mydata" / n).read_text() == "mine" for n in ("metrics.json", "results.csv", "report.html"))
    assert (out / "runs" / "20240101-000000" / "metrics.json").is_file() and (out / "placeholder").is_dir()


def test_overwrite_leaves_a_run_folder_another_live_run_holds(tmp_path):
    from comet_sim.cli import main
    from comet_sim.output.outdir import claim_out_dir
    out = tmp_path / "C"
    assert main(["compare", "--controllers", "pid@0", "--duration", "0.3", "--no-rrd", "--quiet",
                 "--out", str(out)]) == 0
    with claim_out_dir(out / "pid@0", overwrite=True):               # as a compare still running would
        (out / "pid@0" / "metrics.json").write_text("{}")
        assert main(["walk", "--duration", "0.3", "--no-rrd", "--quiet", "--out", str(out), "--overwrite"]) == 0
        assert (out / "pid@0" / "metrics.json").is_file()


def test_resuming_an_older_gyro_results_file_keeps_one_column_per_metric(tmp_path):
    import csv

    from comet_sim.experiments.sweep import RESULTS, run_sweep
    spec = {"kind": "gyro", "base": {"duration": 6.0}, "grid": {"variation": [0.0, 0.1]}}
    out = tmp_path / "gr"
    run_sweep(spec, out, workers=1)
    rows = list(csv.reader(open(out / RESULTS)))
    rows[0] = [c.replace("_nd.", ".") for c in rows[0]]                   # the names of before the units
    csv.writer(open(out / RESULTS, "w", newline="")).writerows(rows[:2])
    run_sweep(spec, out, workers=1, resume=True)
    got = list(csv.DictReader(open(out / RESULTS)))
    assert len(got) == 2 and "rms_error_nd.x" not in got[0] and all(float(r["rms_error.x"]) > 0 for r in got)


def test_an_interrupted_compare_lists_and_leaves_no_folder_for_the_controllers_it_did_not_run(tmp_path, monkeypatch):
    import json

    import comet_sim.experiments.walk as walk
    from comet_sim.experiments.compare import run_default_suite
    from comet_sim.sim.scenario import walk_config
    real = walk.run_to_dir

    def stopped(cfg, out, **kw):                 # the first run is interrupted by a signal
        m = real(cfg, out, **kw)
        return {**m, "status": "interrupted"}
    monkeypatch.setattr(walk, "run_to_dir", stopped)
    out = tmp_path / "c"
    out.mkdir()
    run_default_suite(walk_config(duration=0.3), ["pid@0", "rafc@0", "mbc@0"], out)
    assert sorted(p.name for p in out.iterdir() if p.is_dir()) == ["pid@0"]
    assert json.loads((out / "comparison.json").read_text())["not_run"] == ["rafc@0", "mbc@0"]

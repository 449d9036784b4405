"""Fairness edges of the comparison a review found.

1. controller names are resolved before ranking (an alias is its family@p, each controller once);
2. a verdict on the paper's claim only at equal information (``@d`` is each family's own tuned
   preview, so not equal) and on complete runs; the table shows every row's look-ahead in ticks;
3. the held-out ranking scores the second half of long runs and refuses keys it would drop;
4. the library's compare refuses what the command line refuses, before anything runs;
5. the 20-tick reference window cannot be passed through a tuned preview;
6. a scenario whose seed shapes nothing is not "held out" from a training scenario it equals;
7. a signal between runs still leaves the page of the runs done.

Hand-made metrics, except two short walks in 7.
"""
from __future__ import annotations

import json
import signal
import warnings

import pytest

import comet_sim as cs
import comet_sim.base.signals as signals
import comet_sim.experiments.compare as lb
from comet_sim.base.config import ConfigError
from comet_sim.controllers.registry import lookahead_steps, make_controller
from comet_sim.experiments.benchmark import check_disjoint, scenario_set

TYPES = ("shoulder", "thigh", "shank")


def _m(rms, status="ok"):
    joints = {f"L{i}_{jt}": {"rms_deg": v, "peak_deg": 2 * v} for i in range(1, 7) for jt, v in zip(TYPES, rms)}
    return {"status": status, "tracking_rms_deg": dict(zip(TYPES, rms)), "joints": joints,
            "roll_deg": {"peak": 0.1}, "pitch_deg": {"peak": 0.1}, "mean_speed_mps": 0.08,
            "commanded_speed_mps": 0.0833}


# --------------------------------------------------------------------------- 1. names
def test_names_are_resolved_and_each_controller_ranked_once():
    assert lb.canonical_names(["rafc", "rafc@1", "rafc@01", "pid", "mbc@d"]) == ["rafc@1", "pid@0", "mbc@d"]
    with pytest.raises(ConfigError, match="controller"):
        lb.canonical_names(["pid@0", "foo"])
    with pytest.raises(ConfigError, match="controllers"):
        lb.canonical_names([])


# --------------------------------------------------------------------------- 2. equal information
def test_the_d_level_is_not_equal_information_and_gets_no_verdict():
    assert lookahead_steps("rafc@1") == lookahead_steps("pid@1") == (1, 1, 1)
    assert lookahead_steps("rafc@d") != lookahead_steps("pid@d")          # each family's own tuned d
    ms = {"rafc@1": _m((1.0, 1.0, 1.0)), "pid@1": _m((2.0, 2.0, 2.0)),
          "rafc@d": _m((1.0, 1.0, 1.0)), "pid@d": _m((2.0, 2.0, 2.0))}
    c = lb.paper_claim(ms)
    assert c["1"]["rafc_better_on_every_type"] is True and c["1"]["equal_information"] is True
    assert c["d"]["rafc_better_on_every_type"] is None and "unequal look-ahead" in c["d"]["why_no_verdict"]
    rows = {r["controller"]: r for r in lb.leaderboard_rows(ms)}
    assert rows["pid@d"]["lookahead_ticks"] == list(lookahead_steps("pid@d"))


def test_no_verdict_on_runs_that_did_not_finish():
    ms = {"rafc@0": _m((1.0, 1.0, 1.0), status="interrupted"), "pid@0": _m((2.0, 2.0, 2.0))}
    c = lb.paper_claim(ms)["0"]
    assert c["rafc_better_on_every_type"] is None and "rafc@0 interrupted" in c["why_no_verdict"]


def test_the_page_groups_every_level_and_says_what_is_not_the_fair_ranking(tmp_path):
    ms = {"pid@5": _m((2.0, 2.0, 2.0)), "rafc@3": _m((1.0, 1.0, 1.0)), "mbc@20": _m((0.5, 0.5, 0.5)),
          "rafc@0": _m((1.0, 1.0, 1.0), status="fell")}
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        lb.render_leaderboard(tmp_path, ms, suite="default")
    page = (tmp_path / "comparison.html").read_text()
    for words in ("Look-ahead p = 3", "Look-ahead p = 5", "Look-ahead p = 20", "Not the fair ranking",
                  "look-ahead [ticks]", ">fell<", "--suite heldout"):
        assert words in page, words
    assert "Other controllers" not in page


# --------------------------------------------------------------------------- 3. the held-out ranking
def test_the_heldout_suite_scores_long_runs_and_refuses_keys_it_would_drop():
    assert lb.check_heldout_scenario({})["duration"] == 240.0
    assert lb.check_heldout_scenario({"duration": 120.0, "speed": 0.05}) == {"duration": 120.0, "speed": 0.05}
    with pytest.raises(ConfigError, match=r"duration: .*allowed \[120, 7200\] s"):
        lb.check_heldout_scenario({"duration": 3.0})
    for key, value in (("payload", 300.0), ("terrain", "slope"), ("seed", 7), ("sensor_noise", True)):
        with pytest.raises(ConfigError) as e:
            lb.check_heldout_scenario({key: value})
        assert e.value.field == key and "not used by the held-out suite" in str(e.value)
    defaults = {k: v for k, v in lb.scenario_keys(cs.walk_config({})).items() if k != "duration"}
    assert lb.check_heldout_scenario(defaults)["duration"] == 240.0       # the defaults pass


@pytest.mark.parametrize("suite", ["heldout", "adaptation"])
def test_the_cli_suites_refuse_a_short_run_before_anything_runs(suite, tmp_path, capsys):
    from comet_sim import cli
    out = tmp_path / "ho"
    try:
        rc = cli.main(["compare", "--suite", suite, "--duration", "3", "--out", str(out), "--quiet"])
    except SystemExit as e:
        rc = int(e.code or 0)
    assert rc == 2 and "duration" in capsys.readouterr().err and not out.exists()


# --------------------------------------------------------------------------- 4. the library's compare
@pytest.mark.parametrize("kw,field", [(dict(controller_params={"eta": 100.0}), "controller_params"),
                                      (dict(lookahead=1), "lookahead")])
def test_the_librarys_compare_refuses_what_the_command_line_refuses(kw, field, tmp_path):
    with pytest.raises(ConfigError) as e:
        cs.compare(["rafc@1"], out=tmp_path / "c", duration=1.0, **kw)
    assert e.value.field == field and not (tmp_path / "c").exists()


def test_an_unknown_name_is_refused_before_the_first_run(tmp_path):
    out = tmp_path / "c"
    with pytest.raises(ConfigError):
        cs.compare(["pid@0", "foo"], out=out, duration=1.0)
    assert not out.exists()


# --------------------------------------------------------------------------- 5. the reference window
@pytest.mark.parametrize("name", ["rafc@d", "pid@d", "mbc@d"])
def test_a_tuned_preview_beyond_the_window_is_refused(name):
    with pytest.raises(ConfigError, match=r"tuned_preview.*0\.\.20"):
        make_controller(name, params={"tuned_preview": 50})
    assert make_controller(name, params={"tuned_preview": 20}).horizon == 20


# --------------------------------------------------------------------------- 6. held out in name only
def test_a_scenario_equal_to_a_training_one_but_for_an_idle_seed_is_not_held_out():
    with pytest.raises(ConfigError, match="equals training scenario"):
        check_disjoint(scenario_set([0, 101]), [{"seed": 5}])
    check_disjoint([{"seed": 0}], [{"seed": 5, "sensor_noise": True}])     # there the seed draws the noise


# --------------------------------------------------------------------------- 7. a signal between runs
def test_a_signal_between_runs_leaves_the_page_of_the_runs_done(tmp_path, monkeypatch):
    import comet_sim.experiments.walk as walk_exp
    real = walk_exp.run_to_dir
    calls = []

    def second_is_interrupted(cfg, out, **kw):
        calls.append(cfg.controller)
        if len(calls) == 2:
            raise signals.Interrupted(signal.SIGINT)
        return real(cfg, out, **kw)
    monkeypatch.setattr(walk_exp, "run_to_dir", second_is_interrupted)
    out = tmp_path / "c"
    with pytest.raises(signals.Interrupted):
        lb.run_default_suite(cs.walk_config(duration=1.0), ["pid@0", "mbc@0"], out)
    comp = json.loads((out / "comparison.json").read_text())
    assert [r["controller"] for r in comp["leaderboard"]] == ["pid@0"]
    assert (out / "comparison.html").is_file()


def test_mbc_reports_the_ticks_it_reads():
    """mbc weighs no reference row beyond r(t_k + T_d + Ts) and one more: 6/4/4 at the nominal
    delays, whatever longer window it is given (its tuned @d preview is 14/9/9)."""
    assert lookahead_steps("mbc@d") == lookahead_steps("mbc@20") == (6, 4, 4)
    assert lookahead_steps("mbc@1") == (1, 1, 1) and lookahead_steps("mbc@5") == (5, 4, 4)
    c = make_controller("mbc@d")
    assert c.horizon == 14 and list(c.lookahead_used[:3]) == [6, 4, 4]


def _heldout_rows(fell=()):
    rows = []
    for c in ("rafc@1", "pid@1", "mbc@d", "rafc@d", "pid@0"):
        for seed in range(2):
            st = "fell" if (c, seed) in fell else "ok"
            rows.append({"controller": c, "status": st,
                         **{f"tracking_rms_deg_second_half.{jt}": 1.0 for jt in ("shoulder", "thigh", "shank")}})
    return rows


def test_the_heldout_page_groups_by_lookahead_and_gives_no_verdict_on_a_fall(tmp_path):
    import json
    import re

    from comet_sim.experiments.compare import aggregate_heldout, render_leaderboard, rerender_comparison
    agg = aggregate_heldout(_heldout_rows(fell={("pid@1", 0)}))
    assert agg["units"] == {"mean": "deg", "worst": "deg", "not_ok": "runs", "runs": "runs"}
    render_leaderboard(tmp_path, {}, suite="heldout", heldout=agg)
    doc = json.loads((tmp_path / "comparison.json").read_text())
    claim = doc["paper_claim"]["1"]
    assert claim["rafc_better_on_every_type"] is None and "not complete runs: pid@1" in claim["why_no_verdict"]
    page = (tmp_path / "comparison.html").read_text()
    assert re.findall(r"<h3>Look-ahead p = (\w+)</h3>", page) == ["0", "1", "d"]
    assert "The fair ranking." in page and "second half" in page and "look-ahead [ticks]" in page
    assert "<td class='num'>6/4/4</td>" in page                # mbc@d's ticks as it reads them
    del doc["heldout"]["units"]                                # a file of before the units were named
    (tmp_path / "comparison.json").write_text(json.dumps(doc))
    rerender_comparison(tmp_path)
    assert json.loads((tmp_path / "comparison.json").read_text())["heldout"]["units"]["mean"] == "deg"

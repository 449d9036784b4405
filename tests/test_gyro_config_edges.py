"""The gyroscope's configuration at its edges: huge but valid gains warn nothing (the run ends
diverged, with its cause and time), every printed range has ends that are accepted, a refusal
names the field the user changed with its real range, and the command-line help is built from
GyroConfig's fields (help, unit, range, default)."""
from __future__ import annotations

import dataclasses
import json
import math
import os
import random
import re
import subprocess
import sys
import warnings
from pathlib import Path

import matplotlib
import pytest

matplotlib.use("Agg")

import comet_sim.cli.gyro as cli_gyro  # noqa: E402
import comet_sim.sim.gyro as sg  # noqa: E402
from comet_sim.base.config import ConfigError, describe_range, field_units  # noqa: E402
from comet_sim.cli import build_parser, main as cli_main  # noqa: E402
from comet_sim.sim.gyro import GyroConfig, config_from_mapping, simulate  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
BIG = 1.7976931348623157e308          # the largest float: a valid gamma or kd (range >= 0)


def _toml(path: Path, **kv) -> str:
    path.write_text("".join(f"{k} = {v!r}\n" for k, v in kv.items()))
    return str(path)


def _comet(args, cwd: Path) -> subprocess.CompletedProcess:
    """comet-sim in a fresh process with Python's default warning filters (as a user runs it)."""
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONWARNINGS", "PYTHONDEVMODE")}
    return subprocess.run([sys.executable, "-m", "comet_sim", *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=300)


# ----------------------------------------------------------------------------- 1. huge gains, no warning

def test_reviewer_case_huge_gamma_is_a_divergence_without_a_warning(tmp_path):
    cfg = _toml(tmp_path / "g.toml", duration=2.0, t0=0.0, gamma=1e308)
    r = _comet(["gyro", "--config", cfg, "--no-rrd", "--out", str(tmp_path / "o1")], tmp_path)
    assert r.returncode == 1 and r.stderr == "", r.stderr
    m = json.loads((tmp_path / "o1" / "metrics.json").read_text())
    assert m["diverged"] is True and "control input" in m["cause"] and f"at t={m['t_end_nd']:g}" in m["cause"]
    assert {"metrics.json", "timeseries.csv", "report.html"} <= set(os.listdir(tmp_path / "o1"))
    assert "DIVERGED" in r.stdout and m["cause"] in r.stdout          # the summary says why and when


def test_gyro_compare_with_the_largest_gains_warns_nothing(tmp_path):
    cfg = _toml(tmp_path / "g.toml", duration=0.02, t0=0.0, gamma=BIG, kd=BIG)
    r = _comet(["gyro-compare", "--config", cfg, "--out", str(tmp_path / "c")], tmp_path)
    assert r.returncode == 1 and r.stderr == "", r.stderr
    rows = json.loads((tmp_path / "c" / "comparison.json").read_text())["runs"]
    assert all(row["diverged"] == (row["controller"] != "open-loop") for row in rows)
    assert (tmp_path / "c" / "comparison.html").is_file()


GAINS = [dict(gamma=BIG), dict(kd=BIG), dict(gamma=BIG, kd=BIG), dict(gamma=1e300, kd=1e200), dict(gamma=1e150)]


@pytest.mark.parametrize("controller", ["fuzzy", "fuzzy-sc", "fuzzy-sc-tanh"])
@pytest.mark.parametrize("fuzzy_input", ["q_qdot", "e_edot", "xy"])
def test_large_valid_gains_raise_no_numpy_warning(controller, fuzzy_input, tmp_path):
    from comet_sim.experiments.gyro import write_outputs
    for i, gains in enumerate(GAINS):
        if controller == "fuzzy" and set(gains) == {"kd"}:
            continue                      # the fuzzy system alone has no compensator gain
        with warnings.catch_warnings():
            warnings.simplefilter("error")                    # any warning fails the run
            res = simulate(dict(controller=controller, fuzzy_input=fuzzy_input, disturbance="f2-large",
                                variation=0.5, duration=0.02, t0=0.0, **gains))
            m = res.metrics
            assert res.diverged and res.exit_code == 1 and m["cause"] and "at t=" in m["cause"], (gains, m["cause"])
            if i == 0:
                write_outputs(res, tmp_path / f"{controller}-{fuzzy_input}", rrd=False, report=True)


# ----------------------------------------------------------------------------- 2. honest ranges

#: the other keys with which each printed range end is accepted (the defaults where none is given)
WITNESS = {("duration", 1e-6): dict(timestep=1e-6, t0=0.0),
           ("duration", 1e5): dict(timestep=1e-2, t0=0.0),
           ("t0", 99999.0): dict(duration=1e5, timestep=1e-2)}


def _ranged_fields():
    for f in dataclasses.fields(GyroConfig):
        rng = f.metadata.get("range")
        if rng and any(b is not None for b in rng[:2]):
            yield f, rng


def test_every_static_range_end_is_accepted():
    seen = 0
    for f, (lo, hi, lo_open, hi_open) in _ranged_fields():
        assert not lo_open and not hi_open, f"{f.name}: an open end is never accepted"
        for end in (lo, hi):
            if end is None:
                continue
            cfg = GyroConfig(**{f.name: end, **WITNESS.get((f.name, end), {})})
            assert getattr(cfg, f.name) == end
            seen += 1
    assert seen >= 12


def test_values_just_beyond_the_static_ends_are_refused():
    for f, (lo, hi, _, _) in _ranged_fields():
        kind = type(f.default)
        for end, step in ((lo, -1), (hi, 1)):
            if end is None:
                continue
            beyond = end + step if kind is int else end + step * max(abs(end) * 1e-9, 1e-10)
            with pytest.raises(ConfigError) as e:
                GyroConfig(**{f.name: beyond, **WITNESS.get((f.name, end), {})})
            assert e.value.field == f.name, (f.name, str(e.value))


RANGE = re.compile(r"^(\w+): (\S+) is outside the allowed range \[([^,\]]+), ([^\]]+)\]")
HINT = re.compile(r"; or (\w+) in \[([^,\]]+), ([^\]]+)\] for this")


def _ranges_in(msg: str) -> list[tuple[str, float, float]]:
    head = RANGE.match(msg)
    assert head, msg
    out = [(head.group(1), float(head.group(3)), float(head.group(4)))]
    out += [(m.group(1), float(m.group(2)), float(m.group(3))) for m in HINT.finditer(msg)]
    return out


def _accepted(data: dict) -> bool:
    try:
        config_from_mapping(data)
    except ConfigError:
        return False
    return True


def _check_message(data: dict, e: ConfigError) -> None:
    """Each range a refusal prints (the field's, and a hint's for another field) has accepted ends,
    a value just outside it is refused, and the field named is one the user can change."""
    msg = str(e)
    assert "\n" not in msg and msg.startswith(f"{e.field}: ")
    longest = re.search(r"the longest duration it allows, (\S+) ", msg)
    for name, lo, hi in _ranges_in(msg):
        base = dict(data, duration=float(longest.group(1))) if longest else data
        for v in (lo, hi):
            assert _accepted({**base, name: v}), (msg, name, v)
        for v, step in ((lo, -1), (hi, 1)):   # the range is the allowed one: just beyond it is refused
            assert not _accepted({**base, name: v + step * max(abs(v) * 1e-9, 1e-10)}), (msg, name, v)
        assert _accepted({**base, name: (lo + hi) / 2}), (msg, name)


CASES = [
    # (the user's keys, the field named, words the message holds)
    (dict(duration=2.0), "duration", ["[5.00025, 12500]", "t0 = 5 (default)", "or t0 in [0, 1.99975]"]),
    (dict(duration=1e-9, t0=0.0), "duration", ["[0.00025, 12500]", "at least one step"]),
    (dict(duration=1e-4, t0=0.0), "duration", ["[0.00025, 12500]"]),
    (dict(t0=40.0), "t0", ["[0, 29.99975]", "duration = 30 (default)", "or duration in [40.00025, 12500]"]),
    (dict(duration=0.5, t0=1.0), "duration", ["[1.00025, 12500]", "or t0 in [0, 0.49975]"]),
    (dict(duration=0.5001, t0=0.5), "duration", ["[0.50025, 12500]"]),
    (dict(duration=20000.0), "duration", ["[5.00025, 12500]", "5e7 steps", "or timestep in [0.0004, 0.01]"]),
    (dict(duration=12500.01), "duration", ["[5.00025, 12500]"]),
    (dict(duration=100.0, timestep=1e-6), "duration", ["[5.000001, 50]", "or timestep in [2e-06, 0.01]"]),
    (dict(t0=-1.0), "t0", ["[0, 29.99975]"]),
    (dict(t0=1e6), "t0", ["[0, 29.99975]"]),
    (dict(t0=20000.0), "t0", ["[0, 29.99975]"]),
    (dict(t0=20000.0, duration=30000.0), "t0", ["[0, 12499.99975]", "larger timestep"]),
    (dict(duration=0.005, t0=0.0, timestep=0.01), "duration", ["[0.01, 100000]"]),
]


@pytest.mark.parametrize("data, name, words", CASES, ids=[str(c[0]) for c in CASES])
def test_a_refusal_names_the_field_with_its_real_range(data, name, words):
    with pytest.raises(ConfigError) as e:
        config_from_mapping(data)
    msg = str(e.value)
    assert e.value.field == name and all(w in msg for w in words), msg
    _check_message(data, e.value)


def test_random_durations_windows_and_steps_are_accepted_or_refused_honestly():
    rnd = random.Random(7)
    refused = 0
    for _ in range(400):
        h = rnd.choice([1e-6, 3e-6, 1e-5, 2.5e-4, 3.3e-4, 1e-3, 7e-3, 1e-2])
        data = {"timestep": h}
        if rnd.random() < 0.8:
            data["duration"] = rnd.choice([h, 2 * h, 0.5 * h, 1.5 * h, 10.0 ** rnd.uniform(-7, 5.3)])
        if rnd.random() < 0.8:
            data["t0"] = rnd.choice([0.0, h, 3.3 * h, 10.0 ** rnd.uniform(-7, 5.2)])
        try:
            cfg = config_from_mapping(data)
        except ConfigError as e:
            refused += 1
            assert e.field in ("duration", "t0"), str(e)
            _check_message(data, e)
        else:                              # accepted: the window holds a step, the run <= MAX_STEPS steps
            n = int(round(cfg.duration / cfg.timestep))
            assert 1 <= n <= sg.MAX_STEPS and (n - 1) * cfg.timestep >= cfg.t0 - sg.WINDOW_SLACK
    assert refused > 50


@pytest.mark.parametrize("t0, h", [(0.0, 2.5e-4), (0.5, 2.5e-4), (0.0123, 1e-3), (0.01, 3.3e-4)])
def test_the_shortest_duration_allowed_scores_a_window(t0, h):
    lo, _ = sg.duration_range(h, t0)
    res = simulate(dict(duration=lo, t0=t0, timestep=h))
    m = res.metrics
    assert res.status == "ok" and m["rms_error_nd"]["x"] is not None and not math.isnan(m["rms_error_nd"]["x"])
    with pytest.raises(ConfigError):
        GyroConfig(duration=math.nextafter(lo, 0.0), t0=t0, timestep=h)


# ----------------------------------------------------------------------------- 3. the CLI and its help

@pytest.mark.parametrize("argv, files, words", [
    (["gyro", "--duration", "2"], {}, ["duration: 2.0 is outside the allowed range [5.00025, 12500]", "t0"]),
    (["gyro-compare", "--duration", "2"], {}, ["duration: ", "[5.00025, 12500]"]),
    (["gyro", "--config", "c.toml"], {"c.toml": "duration = 1e-9\nt0 = 0.0\n"}, ["duration: ", "[0.00025, 12500]"]),
    (["gyro", "--t0", "40"], {}, ["t0: 40.0 is outside the allowed range [0, 29.99975]"]),
    (["gyro", "--gamma", "-1"], {}, ["gamma", ">= 0"]),
])
def test_cli_refusals_are_one_line_naming_the_field(argv, files, words, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    for name, text in files.items():
        (tmp_path / name).write_text(text)
    rc = cli_main([*argv, "--out", str(tmp_path / "never")])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and err.startswith("comet-sim: error:"), err
    assert all(w in err for w in words), err
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(files)


def _subparser(name: str):
    parser = build_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    return sub.choices[name]


@pytest.mark.parametrize("command", ["gyro", "gyro-compare"])
def test_help_is_built_from_the_fields(command):
    p = _subparser(command)
    helps = {a.dest: a.help for a in p._actions}
    for f in dataclasses.fields(GyroConfig):
        if command == "gyro-compare" and f.name in ("controller", "disturbance"):
            assert f.name not in helps             # gyro-compare runs every variant under f1 and f2-large
            continue
        text = helps[f.name]
        meta = f.metadata
        assert text.startswith(meta["help"]), (f.name, text)
        rng = meta["range"]
        if any(b is not None for b in rng[:2]):
            assert describe_range(*rng) in text, (f.name, text)
        default = f"{f.default:g}" if isinstance(f.default, float) else str(f.default)
        assert text.endswith(f"default {default})"), (f.name, text)
    assert helps["variation"].count("[0, 0.5]") == 1
    for name in ("duration", "timestep", "t0"):
        assert "[nd]" in helps[name] and "[1e-06" in helps["duration"]
    assert "{fuzzy,fuzzy-sc,fuzzy-sc-tanh,open-loop}" in _subparser("gyro").format_usage()


def test_the_help_and_the_units_come_from_one_place():
    src = (ROOT / "comet_sim" / "cli" / "gyro.py").read_text()
    assert "[0, 0.5]" not in src and "2.5e-4" not in src      # no range or default written out again
    assert field_units(GyroConfig) == {"duration": "nd", "timestep": "nd", "t0": "nd", "gamma": "nd", "kd": "nd"}
    assert set(cli_gyro.SCENARIO_OPTIONS) == {f"--{f.name.replace('_', '-')}" for f in dataclasses.fields(GyroConfig)}


def test_the_command_line_needs_no_mujoco_to_build_its_options():
    code = ("import sys, comet_sim.cli.gyro; sys.exit(1 if 'mujoco' in sys.modules else 0)")
    assert subprocess.run([sys.executable, "-c", code], timeout=120).returncode == 0


# ----------------------------------------------------------------------------- 5. reuse, verdicts, windows, units

QUICK = ["--duration", "0.4", "--t0", "0.2", "--quiet"]


def _files(d: Path) -> list[str]:
    return sorted(str(p.relative_to(d)) for p in d.rglob("*") if p.is_file())


def test_gyro_compare_overwrite_leaves_no_file_of_an_older_gyro_run(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "ow"
    assert cli_main(["gyro", *QUICK, "--out", str(out)]) == 0             # metrics.json, report.html, run.rrd ...
    assert cli_main(["gyro-compare", *QUICK, "--out", str(out), "--overwrite"]) in (0, 1)
    top = sorted(p.name for p in out.iterdir() if p.is_file())
    assert top == ["comparison.html", "comparison.json"], top
    capsys.readouterr()
    assert cli_main(["report", str(out)]) == 2                        # not taken for a gyro run
    assert "gyro-compare" in capsys.readouterr().err
    # and back: a gyro run over the comparison leaves none of its files, nor its run directories
    assert cli_main(["gyro", *QUICK, "--no-rrd", "--out", str(out), "--overwrite"]) == 0
    assert _files(out) == ["metrics.json", "report.html", "timeseries.csv"], _files(out)


def _interrupt_third_run(monkeypatch, after_steps: int = 100):
    """gyro-compare's simulate, with SIGTERM sent to this process after ``after_steps`` steps of its
    third run (f1 fuzzy-sc-tanh): what a user's kill does, at a known point."""
    import signal as _signal
    real = sg.simulate
    calls = {"n": 0}

    def simulate(cfg, *, stop=None, **kw):
        calls["n"] += 1
        if calls["n"] != 3:
            return real(cfg, stop=stop, **kw)
        steps = {"k": 0}

        def poll():
            steps["k"] += 1
            if steps["k"] == after_steps:
                os.kill(os.getpid(), _signal.SIGTERM)          # the guard in force notes it
            return stop() if stop is not None else False
        return real(cfg, stop=poll, **kw)
    monkeypatch.setattr(sg, "simulate", simulate)


def test_interrupted_gyro_compare_gives_no_verdict_and_shows_each_status(tmp_path, monkeypatch):
    import threading

    import comet_sim.base.signals as signals
    if threading.current_thread() is not threading.main_thread():
        pytest.skip("signals reach the guard only in the main thread")
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "gci"
    assert cli_main(["gyro-compare", *QUICK, "--out", str(out)]) in (0, 1)     # a complete one first
    assert (out / "f2-large" / "fuzzy" / "metrics.json").is_file()
    _interrupt_third_run(monkeypatch)
    try:
        rc = cli_main(["gyro-compare", *QUICK, "--out", str(out), "--overwrite"])
    finally:
        signals.reset()
    assert rc == 143
    comp = json.loads((out / "comparison.json").read_text())
    assert comp["interrupted"] is True
    rows = {(r["disturbance"], r["controller"]): r for r in comp["runs"]}
    assert set(rows) == {("f1", "fuzzy"), ("f1", "fuzzy-sc"), ("f1", "fuzzy-sc-tanh")}
    cut = rows[("f1", "fuzzy-sc-tanh")]
    assert cut["status"] == "interrupted" and cut["t_end_nd"] < 0.2                  # stopped before t0
    assert cut["window_nd"] is None and cut["window_steps"] == 0
    assert cut["rms_error_nd"] == {"x": None, "y": None}
    assert cut["input_total_variation_nd"] == {"x": None, "y": None}               # nothing scored: not 0
    assert rows[("f1", "fuzzy")]["status"] == "ok" and rows[("f1", "fuzzy")]["window_nd"] == [0.2, 0.4]
    assert len(comp["not_run"]) == 5
    for d in ("f1", "f2-large"):
        t = comp["targets"][d]
        assert t["ordering_holds"] is None and t["tanh_rms_le_0.02"] is None and t["tanh_tv_below_sgn"] is None
        assert t["tanh_over_fuzzy_rms"] == {"x": None, "y": None}
        assert "not complete runs" in t["why_no_verdict"]
    assert "fuzzy-sc-tanh interrupted" in comp["targets"]["f1"]["why_no_verdict"]
    assert "not run" in comp["targets"]["f2-large"]["why_no_verdict"]
    page = (out / "comparison.html").read_text()
    assert "<th>status</th>" in page and "<td>interrupted</td>" in page and "not run" in page
    assert not re.search(r">\s*nan\s*<", page, re.I) and "no verdict" in page     # no cell shows nan
    assert "diverged False" not in page
    # the older comparison's run directories that this one did not write are gone
    assert _files(out) == ["comparison.html", "comparison.json", "f1/fuzzy-sc-tanh/metrics.json",
                           "f1/fuzzy-sc-tanh/timeseries.csv", "f1/fuzzy-sc/metrics.json",
                           "f1/fuzzy-sc/timeseries.csv", "f1/fuzzy/metrics.json", "f1/fuzzy/timeseries.csv"]


def test_targets_need_complete_runs():
    base = dict(duration=0.4, t0=0.2, disturbance="f1")
    ok = {v: simulate(dict(base, controller=v)) for v in ("fuzzy", "fuzzy-sc", "fuzzy-sc-tanh")}
    t = cli_gyro.compare_targets({("f1", v): r for v, r in ok.items()})
    assert t["f1"]["why_no_verdict"] is None and isinstance(t["f1"]["ordering_holds"], bool)
    assert isinstance(t["f1"]["tanh_tv_below_sgn"], bool) and isinstance(t["f1"]["tanh_rms_le_0.02"], bool)
    assert t["f2-large"]["ordering_holds"] is None and "not run" in t["f2-large"]["why_no_verdict"]
    # a diverged fuzzy-sc: no chattering verdict, the orderings that do not use it stand
    bad = simulate(dict(base, controller="fuzzy-sc", kd=1e200))
    assert bad.diverged
    t = cli_gyro.compare_targets({("f1", "fuzzy"): ok["fuzzy"], ("f1", "fuzzy-sc"): bad,
                                  ("f1", "fuzzy-sc-tanh"): ok["fuzzy-sc-tanh"]})["f1"]
    assert t["tanh_tv_below_sgn"] is None and t["why_no_verdict"] == "not complete runs: fuzzy-sc diverged"
    assert isinstance(t["ordering_holds"], bool) and t["tanh_over_fuzzy_rms"]["x"] is not None
    # an interrupted tanh run, though it scored steps: no verdict on any target
    cut = simulate(dict(base, controller="fuzzy-sc-tanh"), stop=lambda: True)
    t = cli_gyro.compare_targets({("f1", v): ok[v] for v in ("fuzzy", "fuzzy-sc")} | {("f1", "fuzzy-sc-tanh"): cut})
    assert all(t["f1"][k] is None for k in ("ordering_holds", "tanh_rms_le_0.02", "tanh_tv_below_sgn"))


def test_a_diverged_run_is_scored_up_to_where_it_stopped(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    cfg = _toml(tmp_path / "d.toml", duration=2.0, t0=0.0, gamma=1e308)
    assert cli_main(["gyro", "--config", cfg, "--no-rrd", "--out", str(tmp_path / "d")]) == 1
    m = json.loads((tmp_path / "d" / "metrics.json").read_text())
    assert m["diverged"] and m["t_end_nd"] < 2.0
    assert m["window_nd"] == [0.0, m["t_end_nd"]] and m["window_steps"] == m["steps"]
    line = capsys.readouterr().out
    assert f"over [0, {m['t_end_nd']:g}] of [0, 2]" in line and "over [0, 2];" not in line
    # stopped before t0: no window, nothing scored, and the line says so
    res = simulate(dict(duration=0.4, t0=0.2), stop=lambda: True)
    m = res.metrics
    assert res.interrupted and m["window_nd"] is None and m["window_steps"] == 0
    assert all(math.isnan(m[k]["x"]) for k in ("rms_error_nd", "input_total_variation_nd", "sliding_rms_nd"))
    text = cli_gyro._window_text(m, res.config)
    assert "no step scored" in text and "before t0=0.2" in text
    # a complete run: the whole window, as before
    m = simulate(dict(duration=0.4, t0=0.2)).metrics
    assert m["window_nd"] == [0.2, 0.4] and m["window_steps"] == 800


def test_every_metric_and_comparison_key_names_its_unit(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    m = simulate(dict(duration=0.4, t0=0.2)).metrics
    numeric = {k for k, v in m.items() if k not in ("interrupted", "diverged")
               and (isinstance(v, (int, float, list, dict)) and not isinstance(v, bool))}
    assert numeric - {"units_by_key"} <= set(m["units_by_key"]), numeric - set(m["units_by_key"])
    assert m["units"].startswith("non-dimensional")                 # the one-line statement is kept
    out = tmp_path / "c"
    assert cli_main(["gyro-compare", *QUICK, "--out", str(out)]) in (0, 1)
    comp = json.loads((out / "comparison.json").read_text())
    u = comp["units"]
    for row in comp["runs"]:
        for k, v in row.items():
            if isinstance(v, (int, float, list, dict)) and not isinstance(v, bool):
                assert k in u, k
    for t in comp["targets"].values():
        assert "tanh_over_fuzzy_rms" in u and "tanh_rms_le_0.02" in u and t["why_no_verdict"] is None
    assert {"base_config", "wall"} <= set(u) and comp["varied"]["controller"] == list(cli_gyro.VARIANTS)


@pytest.mark.parametrize("key,value", [("controller", "fuzzy"), ("disturbance", "f2")])
def test_gyro_compare_refuses_the_keys_it_would_drop(key, value, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    cfg = tmp_path / "g.toml"
    cfg.write_text(f'duration = 0.4\nt0 = 0.2\n{key} = "{value}"\n')
    out = tmp_path / "k2"
    assert cli_main(["gyro-compare", "--config", str(cfg), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.split(": ")[2] == key, err
    assert "gyro-compare runs every controller" in err and "f1, f2-large" in err
    assert not out.exists()
    # the gyro command itself takes both
    assert cli_main(["gyro", "--config", str(cfg), "--quiet", "--no-rrd", "--out", str(tmp_path / "g")]) == 0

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
    assert m["diverged"] is True and "control input" in m["cause"] and f"at t={m['t_end']:g}" in m["cause"]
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
    assert res.status == "ok" and m["rms_error"]["x"] is not None and not math.isnan(m["rms_error"]["x"])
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

"""Reliability guarantees across the whole program.

1. bad input, table-driven, through the CLI of every subcommand: exit 2, one
   line naming the field, nothing written (the out dir and ``runs/`` untouched);
   hypothesis feeds the walk, gyro and sweep loaders random TOML documents;
2. divergence (NaN injected into a sensor, a diverging gyro config) and falls
   (1.5 MPa supply): the run stops at the first bad step, writes metrics with
   the status, sim time and cause, keeps run.rrd valid, exits 1, no NaN in a
   valve command or a metric;
3. determinism: same config and seed -> byte-identical metrics.json (apart
   from ``wall``) and timeseries.csv, for walk, gyro and a sweep row;
4. interruption: SIGINT during ``walk`` and ``gyro`` -> the period/step is
   finished, the recording closed and readable, ``interrupted: true``, exit 130;
5. faults: rafc stands and walks through a 30 % supply-pressure drop; the
   report marks it; valve_stuck and sensor_dropout run without a crash.

Sim durations are kept to a few seconds (the suite shares two cores).
"""
from __future__ import annotations

import functools
import json
import math
import os
import pty
import re
import select
import shutil
import signal
import string
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from comet_sim import cli

import comet_sim.sim.gyro as mems
import comet_sim.sim.walk as walk_mod
from comet_sim.base.config import ConfigError, loads_toml
from comet_sim.output.recording import read_joint_series
from comet_sim.base.constants import CONTROL_PERIOD, JOINT_NAMES
from comet_sim.plants.comet3 import Comet3
from comet_sim.sim.scenario import WalkConfig, walk_config
from comet_sim.sim.walk import run_walk
from comet_sim.sim.metrics import compute_metrics
from ready_cli import spawn_ready

ROOT = Path(__file__).resolve().parents[1]
CLI = [sys.executable, "-m", "comet_sim.cli"]
RERUN = shutil.which("rerun") or str(Path(sys.executable).parent / "rerun")


# ----------------------------------------------------------------------------- helpers

def run_cli(argv) -> int:
    """``comet-sim ARGV`` in-process; argparse's own errors (SystemExit) give their code."""
    try:
        return cli.main([str(a) for a in argv])
    except SystemExit as e:
        return int(e.code or 0)


def tree(root: Path) -> list[str]:
    return sorted(str(p.relative_to(root)) + ("/" if p.is_dir() else "") for p in root.rglob("*"))


def strict_json(path: Path):
    """Parse JSON refusing NaN / Infinity (what a strict reader such as JavaScript's does)."""
    def bad(c):
        raise ValueError(f"{path.name}: non-finite number {c} in JSON")
    return json.loads(path.read_text(), parse_constant=bad)


def read_csv(path: Path) -> dict[str, np.ndarray]:
    from comet_sim.output.walk_report import read_timeseries   # a generic header + numbers CSV reader
    return read_timeseries(path)


def rrd_verify(path: Path) -> None:
    if not Path(RERUN).exists():
        pytest.skip("rerun CLI not installed")
    r = subprocess.run([RERUN, "rrd", "verify", str(path)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr


def no_wall(m: dict) -> dict:
    return {k: v for k, v in m.items() if k != "wall"}


def without_wall_text(text: str) -> str:
    """metrics.json text (indent 2, sorted keys) with the top-level ``"wall": {...}`` block removed."""
    out = re.sub(r'\n  "wall": \{.*?\n  \}(,?)', "", text, flags=re.S)
    return out.replace(",\n}", "\n}")


# ============================================================================= 1. bad input

W = ["--duration", "2"]          # keeps a case that wrongly passes validation short
G = ["--duration", "1", "--t0", "0.5"]

# (id, argv, files to create in the cwd first, text the one-line message must contain)
BAD_INPUT = [
    # ---- walk: every class
    ("walk-malformed-toml", ["walk", "--config", "c.toml"], {"c.toml": "duration = = 2\n"}, "config"),
    ("walk-missing-config", ["walk", "--config", "nope.toml"], {}, "config"),
    ("walk-unknown-key", ["walk", "--config", "c.toml"], {"c.toml": "duration = 2\nsped = 0.1\n"}, "sped"),
    ("walk-unknown-key-with-newline", ["walk", "--config", "c.toml"], {"c.toml": '"du\\nration" = 2.0\n'},
     "du\\nration"),
    ("walk-wrong-type", ["walk", "--config", "c.toml"], {"c.toml": 'duration = "two"\n'}, "duration"),
    ("walk-wrong-type-bool", ["walk", *W, "--config", "c.toml"], {"c.toml": "sensor_noise = 1\n"}, "sensor_noise"),
    ("walk-wrong-type-cli", ["walk", "--duration", "two"], {}, "--duration"),
    ("walk-duration-neg", ["walk", "--duration", "-1"], {}, "duration"),
    ("walk-duration-zero", ["walk", "--duration", "0"], {}, "duration"),
    ("walk-duration-huge", ["walk", "--duration", "1e6"], {}, "duration"),
    ("walk-speed", ["walk", *W, "--speed", "5"], {}, "speed"),
    ("walk-speed-neg", ["walk", *W, "--speed", "-0.1"], {}, "speed"),
    ("walk-pressure-zero", ["walk", *W, "--supply-pressure", "0"], {}, "supply_pressure"),
    ("walk-pressure-high", ["walk", *W, "--supply-pressure", "50"], {}, "supply_pressure"),
    ("walk-friction", ["walk", *W, "--friction", "0"], {}, "friction"),
    ("walk-payload", ["walk", *W, "--payload", "-5"], {}, "payload"),
    ("walk-payload-high", ["walk", *W, "--payload", "1e4"], {}, "payload"),
    ("walk-dead-zone", ["walk", *W, "--dead-zone", "1.0"], {}, "dead_zone"),
    ("walk-unknown-controller", ["walk", *W, "--controller", "lqr"], {}, "controller"),
    ("walk-unknown-gait", ["walk", *W, "--gait", "gallop"], {}, "gait"),
    ("walk-unknown-terrain", ["walk", *W, "--terrain", "ice"], {}, "terrain"),
    ("walk-unreachable-stride", ["walk", *W, "--stride", "1.9"], {}, "stride"),
    ("walk-unreachable-speed", ["walk", *W, "--speed", "0.9"], {}, "speed"),
    ("walk-nan-cli", ["walk", *W, "--speed", "nan"], {}, "speed"),
    ("walk-inf-cli", ["walk", *W, "--payload", "inf"], {}, "payload"),
    ("walk-nan-toml", ["walk", *W, "--config", "c.toml"], {"c.toml": "friction = nan\n"}, "friction"),
    ("walk-inf-toml", ["walk", "--config", "c.toml"], {"c.toml": "duration = inf\n"}, "duration"),
    ("walk-nan-controller-params", ["walk", *W, "--config", "c.toml"],
     {"c.toml": "[controller_params]\ngamma = nan\n"}, "controller_params.gamma"),
    ("walk-unknown-controller-param", ["walk", *W, "--config", "c.toml"],
     {"c.toml": "[controller_params]\ngama = 1.0\n"}, "controller_params.gama"),
    ("walk-timestep-not-dividing", ["walk", *W, "--config", "c.toml"], {"c.toml": "timestep = 0.0007\n"},
     "timestep"),
    ("walk-fault-kind", ["walk", *W, "--config", "c.toml"],
     {"c.toml": '[[faults]]\nkind = "leak"\ntime = 1.0\n'}, "faults[0].kind"),
    ("walk-fault-value", ["walk", *W, "--config", "c.toml"],
     {"c.toml": '[[faults]]\nkind = "pressure_drop"\ntime = 1.0\nvalue = 0.0\n'}, "faults[0].value"),
    ("walk-fault-joint", ["walk", *W, "--config", "c.toml"],
     {"c.toml": '[[faults]]\nkind = "valve_stuck"\njoint = "L7_knee"\nvalue = 0.5\n'}, "faults[0].joint"),
    ("walk-fault-time-nan", ["walk", *W, "--config", "c.toml"],
     {"c.toml": '[[faults]]\nkind = "sensor_dropout"\ntime = nan\n'}, "faults[0].time"),
    ("walk-out-under-file", ["walk", *W, "--out", "afile/run"], {"afile": "x"}, "out"),
    ("walk-out-proc", ["walk", *W, "--out", "/proc/comet-sim-test/run"], {}, "out"),
    ("walk-out-is-file", ["walk", *W, "--out", "afile"], {"afile": "x"}, "out"),
    ("walk-out-exists", ["walk", *W, "--out", "taken"], {"taken/old.txt": "x"}, "out"),
    # ---- compare (the controller is fixed by compare)
    ("compare-malformed-toml", ["compare", "--config", "c.toml"], {"c.toml": "[x\n"}, "config"),
    ("compare-unknown-key", ["compare", "--config", "c.toml"], {"c.toml": "durtion = 2\n"}, "durtion"),
    ("compare-wrong-type", ["compare", "--config", "c.toml"], {"c.toml": "speed = [1, 2]\n"}, "speed"),
    ("compare-duration", ["compare", "--duration", "-3"], {}, "duration"),
    ("compare-speed", ["compare", *W, "--speed", "2"], {}, "speed"),
    ("compare-pressure", ["compare", *W, "--supply-pressure", "-1"], {}, "supply_pressure"),
    ("compare-friction", ["compare", *W, "--friction", "9"], {}, "friction"),
    ("compare-payload", ["compare", *W, "--payload", "601"], {}, "payload"),
    ("compare-dead-zone", ["compare", *W, "--dead-zone", "-0.1"], {}, "dead_zone"),
    ("compare-unknown-gait", ["compare", *W, "--gait", "hop"], {}, "gait"),
    ("compare-unknown-terrain", ["compare", *W, "--terrain", "sand"], {}, "terrain"),
    ("compare-unreachable-stride", ["compare", *W, "--stride", "1.5"], {}, "stride"),
    ("compare-nan", ["compare", *W, "--friction", "nan"], {}, "friction"),
    ("compare-inf", ["compare", "--duration", "inf"], {}, "duration"),
    ("compare-out-proc", ["compare", *W, "--out", "/proc/comet-sim-test/cmp"], {}, "out"),
    ("compare-out-exists", ["compare", *W, "--out", "taken"], {"taken/old.txt": "x"}, "out"),
    # ---- stand
    ("stand-malformed-toml", ["stand", "--duration", "1", "--config", "c.toml"], {"c.toml": "[plant\n"}, "config"),
    ("stand-unknown-key", ["stand", "--duration", "1", "--config", "c.toml"],
     {"c.toml": "[plant]\nfricton = 0.8\n"}, "plant.fricton"),
    ("stand-unknown-top-key", ["stand", "--duration", "1", "--config", "c.toml"], {"c.toml": "speed = 1\n"}, "speed"),
    ("stand-wrong-type", ["stand", "--duration", "1", "--config", "c.toml"],
     {"c.toml": '[plant]\nfriction = "high"\n'}, "plant.friction"),
    ("stand-duration", ["stand", "--duration", "-1"], {}, "duration"),
    ("stand-pressure", ["stand", "--duration", "1", "--supply-pressure", "40"], {}, "supply_pressure"),
    ("stand-friction", ["stand", "--duration", "1", "--config", "c.toml"], {"c.toml": "[plant]\nfriction = 5.0\n"},
     "plant.friction"),
    ("stand-payload", ["stand", "--duration", "1", "--config", "c.toml"], {"c.toml": "[plant]\npayload_kg = -1\n"},
     "plant.payload_kg"),
    ("stand-dead-zone", ["stand", "--duration", "1", "--dead-zone", "1.5"], {}, "dead_zone"),
    ("stand-unknown-terrain", ["stand", "--duration", "1", "--config", "c.toml"],
     {"c.toml": '[plant]\nterrain = "ice"\n'}, "plant.terrain"),
    ("stand-timestep", ["stand", "--duration", "1", "--timestep", "0.5"], {}, "timestep"),
    ("stand-nan", ["stand", "--duration", "1", "--supply-pressure", "nan"], {}, "supply_pressure"),
    ("stand-inf", ["stand", "--duration", "inf"], {}, "duration"),
    ("stand-out-proc", ["stand", "--duration", "1", "--out", "/proc/comet-sim-test/s"], {}, "out"),
    ("stand-out-exists", ["stand", "--duration", "1", "--out", "taken"], {"taken/old.txt": "x"}, "out"),
    # ---- identify
    ("identify-unknown-joint", ["identify", "--joint", "L7_knee"], {}, "joint"),
    ("identify-malformed-toml", ["identify", "--joint", "thigh", "--config", "c.toml"], {"c.toml": "= 1\n"}, "config"),
    ("identify-unknown-key", ["identify", "--joint", "thigh", "--config", "c.toml"],
     {"c.toml": "[plant]\nhydraulics = {supply = 14.0}\n"}, "plant.hydraulics.supply"),
    ("identify-wrong-type", ["identify", "--joint", "thigh", "--config", "c.toml"],
     {"c.toml": "[plant]\nseed = 1.5\n"}, "plant.seed"),
    ("identify-pressure", ["identify", "--joint", "thigh", "--supply-pressure", "0"], {}, "supply_pressure"),
    ("identify-friction", ["identify", "--joint", "thigh", "--config", "c.toml"],
     {"c.toml": "[plant]\nfriction = 0.0\n"}, "plant.friction"),
    ("identify-payload", ["identify", "--joint", "thigh", "--config", "c.toml"],
     {"c.toml": "[plant]\npayload_kg = 1e5\n"}, "plant.payload_kg"),
    ("identify-dead-zone", ["identify", "--joint", "thigh", "--dead-zone", "2"], {}, "dead_zone"),
    ("identify-nan", ["identify", "--joint", "thigh", "--dead-zone", "nan"], {}, "dead_zone"),
    ("identify-inf", ["identify", "--joint", "thigh", "--supply-pressure", "inf"], {}, "supply_pressure"),
    ("identify-out-proc", ["identify", "--joint", "thigh", "--out", "/proc/comet-sim-test/i"], {}, "out"),
    ("identify-out-exists", ["identify", "--joint", "thigh", "--out", "taken"], {"taken/old.txt": "x"}, "out"),
    # ---- gyro
    ("gyro-malformed-toml", ["gyro", *G, "--config", "c.toml"], {"c.toml": "duration = 1 2\n"}, "config"),
    ("gyro-unknown-key", ["gyro", *G, "--config", "c.toml"], {"c.toml": "gama = 600.0\n"}, "gama"),
    ("gyro-wrong-type", ["gyro", *G, "--config", "c.toml"], {"c.toml": 'variation = "some"\n'}, "variation"),
    ("gyro-duration", ["gyro", "--duration", "-1"], {}, "duration"),
    ("gyro-t0-beyond-duration", ["gyro", "--duration", "1"], {}, "t0"),
    ("gyro-variation", ["gyro", *G, "--variation", "0.9"], {}, "variation"),
    ("gyro-timestep", ["gyro", *G, "--timestep", "0.5"], {}, "timestep"),
    ("gyro-unknown-controller", ["gyro", *G, "--controller", "lqr"], {}, "controller"),
    ("gyro-unknown-disturbance", ["gyro", *G, "--disturbance", "f9"], {}, "disturbance"),
    ("gyro-nan", ["gyro", *G, "--variation", "nan"], {}, "variation"),
    ("gyro-inf", ["gyro", "--t0", "0.5", "--duration", "inf"], {}, "duration"),
    ("gyro-nan-toml", ["gyro", *G, "--config", "c.toml"], {"c.toml": "gamma = nan\n"}, "gamma"),
    ("gyro-out-proc", ["gyro", *G, "--out", "/proc/comet-sim-test/g"], {}, "out"),
    ("gyro-out-under-file", ["gyro", *G, "--out", "afile/g"], {"afile": "x"}, "out"),
    ("gyro-out-exists", ["gyro", *G, "--out", "taken"], {"taken/old.txt": "x"}, "out"),
    # ---- gyro-compare
    ("gyro-compare-malformed-toml", ["gyro-compare", *G, "--out", "o", "--config", "c.toml"],
     {"c.toml": "x = \n"}, "config"),
    ("gyro-compare-unknown-key", ["gyro-compare", *G, "--out", "o", "--config", "c.toml"],
     {"c.toml": "controler = 'fuzzy'\n"}, "controler"),
    ("gyro-compare-wrong-type", ["gyro-compare", *G, "--out", "o", "--config", "c.toml"],
     {"c.toml": "seed = 'zero'\n"}, "seed"),
    ("gyro-compare-duration", ["gyro-compare", "--duration", "0", "--out", "o"], {}, "duration"),
    ("gyro-compare-nan", ["gyro-compare", *G, "--variation", "nan", "--out", "o"], {}, "variation"),
    ("gyro-compare-out-proc", ["gyro-compare", *G, "--out", "/proc/comet-sim-test/gc"], {}, "out"),
    ("gyro-compare-out-exists", ["gyro-compare", *G, "--out", "taken"], {"taken/old.txt": "x"}, "out"),
    # ---- report
    ("report-missing-dir", ["report", "nowhere"], {}, "dir"),
    ("report-no-metrics", ["report", "run"], {"run/timeseries.csv": "t\n"}, "dir"),
    ("report-corrupt-metrics", ["report", "run"], {"run/metrics.json": "{", "run/timeseries.csv": "t\n"}, "dir"),
    ("report-metrics-not-a-run", ["report", "run"], {"run/metrics.json": "[1, 2]", "run/timeseries.csv": "t\n"},
     "dir"),
]

SW = ["sweep", "s.toml", "--quiet", "--workers", "1"]
BAD_INPUT += [
    ("sweep-malformed-toml", SW, {"s.toml": "[grid\n"}, "spec"),
    ("sweep-missing-spec", ["sweep", "nope.toml"], {}, "spec"),
    ("sweep-unknown-top-key", SW, {"s.toml": "gird = {}\n"}, "gird"),
    ("sweep-unknown-key", SW, {"s.toml": "[grid]\nsped = [0.1]\n"}, "grid.sped"),
    ("sweep-wrong-type", SW, {"s.toml": "[grid]\npayload = 100.0\n"}, "grid.payload"),
    ("sweep-wrong-type-value", SW, {"s.toml": "[grid]\npayload = ['heavy']\n"}, "payload"),
    ("sweep-duration", SW, {"s.toml": "[base]\nduration = -2.0\n[grid]\nseed = [0]\n"}, "duration"),
    ("sweep-speed", SW, {"s.toml": "[base]\nduration = 2.0\n[grid]\nspeed = [0.05, 3.0]\n"}, "speed"),
    ("sweep-pressure", SW, {"s.toml": "[base]\nduration = 2.0\n[grid]\nsupply_pressure = [0.0]\n"},
     "supply_pressure"),
    ("sweep-friction", SW, {"s.toml": "[base]\nduration = 2.0\n[random]\nn = 2\nfriction = [0.0, 0.01]\n"},
     "friction"),
    ("sweep-payload", SW, {"s.toml": "[base]\nduration = 2.0\n[grid]\npayload = [-1.0]\n"}, "payload"),
    ("sweep-dead-zone", SW, {"s.toml": "[base]\nduration = 2.0\n[grid]\ndead_zone = [1.0]\n"}, "dead_zone"),
    ("sweep-unknown-controller", SW, {"s.toml": "controllers = ['rafc', 'lqr']\n[base]\nduration = 2.0\n"},
     "controller"),
    ("sweep-unknown-gait", SW, {"s.toml": "[base]\nduration = 2.0\n[grid]\ngait = ['crawl']\n"}, "gait"),
    ("sweep-unknown-terrain", SW, {"s.toml": "[base]\nduration = 2.0\n[grid]\nterrain = ['ice']\n"}, "terrain"),
    ("sweep-unreachable-stride", SW, {"s.toml": "[base]\nduration = 2.0\n[grid]\nstride = [1.9]\n"}, "stride"),
    ("sweep-nan", SW, {"s.toml": "[base]\nduration = 2.0\n[grid]\nfriction = [nan]\n"}, "friction"),
    ("sweep-inf", SW, {"s.toml": "[base]\nduration = inf\n[grid]\nseed = [0]\n"}, "duration"),
    ("sweep-empty", SW, {"s.toml": "[grid]\n"}, "sweep"),
    ("sweep-param-unknown", ["sweep", "--param", "sped=0.1", "--quiet"], {}, "sped"),
    ("sweep-out-proc", [*SW, "--out", "/proc/comet-sim-test/sw"],
     {"s.toml": "[base]\nduration = 2.0\n[grid]\nseed = [0]\n"}, "out"),
    ("sweep-out-exists", [*SW, "--out", "taken"],
     {"s.toml": "[base]\nduration = 2.0\n[grid]\nseed = [0]\n", "taken/old.txt": "x"}, "out"),
]

#: The bad-input classes, and the cases that cover each (checked below).
CLASSES = {
    "malformed TOML": "malformed-toml", "unknown key": "unknown-", "wrong type": "wrong-type",
    "duration": "-duration", "speed": "-speed", "pressure": "-pressure", "friction": "-friction",
    "payload": "-payload", "dead zone": "-dead-zone", "unknown controller": "unknown-controller",
    "unknown gait": "unknown-gait", "unknown terrain": "unknown-terrain", "unreachable stride": "unreachable-stride",
    "NaN": "-nan", "inf": "-inf", "unwritable output path": "-out-proc", "existing out dir": "-out-exists",
}


def test_bad_input_table_covers_every_class_and_subcommand():
    ids = [c[0] for c in BAD_INPUT]
    for cls, tag in CLASSES.items():
        assert sum(tag in i for i in ids) >= 2, cls
    subs = {"walk", "compare", "stand", "identify", "gyro", "gyro-compare", "report", "sweep"}
    assert subs <= {c[1][0] for c in BAD_INPUT}
    assert len(CLASSES) >= 12


@pytest.mark.parametrize("case,argv,files,field", BAD_INPUT, ids=[c[0] for c in BAD_INPUT])
def test_bad_input_exits_2_one_line_nothing_written(case, argv, files, field, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    for name, text in files.items():
        p = tmp_path / name
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
    before = tree(tmp_path)
    rc = run_cli(argv)
    out, err = capsys.readouterr()
    assert rc == 2, (case, rc, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1, f"{case}: expected one line on stderr, got {err!r}"
    assert lines[0].startswith("comet-sim: error:") and "Traceback" not in err
    assert field in lines[0], f"{case}: message does not name {field!r}: {lines[0]}"
    assert out == ""
    assert tree(tmp_path) == before, f"{case}: files were written"
    assert not (tmp_path / "runs").exists()
    assert not Path("/proc/comet-sim-test").exists()


# ----------------------------------------------------------------------------- hypothesis: the loaders

WALK_KEYS = [f for f in WalkConfig.__dataclass_fields__]
GYRO_KEYS = [f for f in mems.GyroConfig.__dataclass_fields__]
NAMES = ["rafc", "pid", "lqr", "tetrapod", "tripod", "wave", "gallop", "flat", "rough", "forward", "backward",
         "f1", "f2-large", "none", "fuzzy", "fuzzy-sc-tanh", "q_qdot", "valve_stuck", "sensor_dropout",
         "pressure_drop", "all", "L1_thigh", "R3_shoulder", "", "nan"]
SPECIAL_NUMBERS = [0, 1, -1, 2, 0.0, -0.0, 0.002, 0.02, 0.007, 0.05, 0.0833, 0.3, 0.5, 0.999, 1.0, 1.5, 9.8, 14.0,
                   35.0, 60.0, 600.0, 7200.0, 1e5, 1e9, 2**63 - 1, -(2**63), 1e-300, 5e-324,
                   math.nan, math.inf, -math.inf]

scalars = st.one_of(
    st.booleans(),
    st.integers(min_value=-(2**63), max_value=2**63 - 1),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from(SPECIAL_NUMBERS),
    st.sampled_from(NAMES),
    st.text(max_size=6),
)
fault_tables = st.fixed_dictionaries({}, optional={
    "kind": st.one_of(st.sampled_from(["valve_stuck", "sensor_dropout", "pressure_drop", "leak"]), scalars),
    "time": scalars, "joint": st.one_of(st.sampled_from(["all", "L1_thigh", "R2_shank", "X9"]), scalars),
    "value": scalars, "bogus": scalars})
values = st.one_of(
    scalars,
    st.lists(scalars, max_size=4),
    st.lists(fault_tables, max_size=3),
    st.dictionaries(st.sampled_from(["gamma", "eta", "M0", "kp", "preview", "rho", "bogus"]),
                    st.one_of(scalars, st.lists(scalars, min_size=1, max_size=4)), max_size=3),
)


def keys_from(valid):
    return st.one_of(st.sampled_from(valid), st.sampled_from([k + "x" for k in valid] + [k.upper() for k in valid]),
                     st.text(min_size=1, max_size=8))


def toml_key(k: str) -> str:
    return k if k and re.fullmatch(r"[A-Za-z0-9_-]+", k) else json.dumps(k, ensure_ascii=False)


def toml_value(v) -> str:
    """A tiny TOML writer for the generated values (inline tables and arrays)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{toml_key(k)} = {toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(v)


def toml_doc(d: dict, junk: str | None = None) -> str:
    text = "".join(f"{toml_key(k)} = {toml_value(v)}\n" for k, v in d.items())
    return text + (junk + "\n" if junk is not None else "")


plausible = st.one_of(st.sampled_from(SPECIAL_NUMBERS), st.sampled_from(NAMES), st.booleans(),
                      st.floats(-100.0, 100.0), st.integers(-10, 10000), st.lists(fault_tables, max_size=2))
junk = st.tuples(st.integers(0, 9), st.text(alphabet=string.printable, max_size=10)).map(
    lambda t: t[1] if t[0] == 0 else None)                # a garbage line in one document of ten


def documents(valid_keys):
    """(mapping, junk line or None): hostile documents (any key, any value) and near-valid ones
    (real keys, values at and around the ranges) so both the loading and the refusing paths run."""
    hostile = st.dictionaries(keys_from(valid_keys), values, max_size=8)
    near_valid = st.dictionaries(st.sampled_from(valid_keys), plausible, max_size=6)
    return st.tuples(st.one_of(hostile, near_valid, near_valid), junk)


def _load_or_config_error(loader, text: str):
    try:
        return loader(loads_toml(text))
    except ConfigError as e:
        assert str(e)                 # a message to print
        assert len(str(e).splitlines()) == 1, f"multi-line ConfigError: {e!r}"
        return None


PROPERTY = settings(max_examples=250, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@PROPERTY
@given(documents(WALK_KEYS))
def test_walk_loader_loads_or_raises_config_error(doc):
    cfg = _load_or_config_error(walk_config, toml_doc(*doc))
    if cfg is not None:
        assert isinstance(cfg, WalkConfig)
        for k, v in cfg.to_dict().items():
            if isinstance(v, float):
                assert math.isfinite(v), k


@PROPERTY
@given(documents(GYRO_KEYS))
def test_gyro_loader_loads_or_raises_config_error(doc):
    cfg = _load_or_config_error(mems.config_from_mapping, toml_doc(*doc))
    if cfg is not None:
        assert isinstance(cfg, mems.GyroConfig)
        assert cfg.t0 < cfg.duration


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.dictionaries(st.sampled_from(["kind", "controllers", "seeds", "base", "grid", "random", "extra"]),
                       st.one_of(scalars, st.lists(scalars, max_size=3),
                                 st.dictionaries(keys_from(WALK_KEYS + ["n", "seed"]),
                                                 st.one_of(scalars, st.lists(scalars, max_size=3)), max_size=3)),
                       max_size=5))
def test_sweep_loader_loads_or_raises_config_error(doc):
    import comet_sim.experiments.sweep as sweep

    def load(d):
        spec = sweep.parse_spec(d)
        n = 1
        for v in spec.grid.values():
            n *= len(v)
        if n * max(spec.n_random, 1) <= 64:
            sweep.expand(spec)
        return spec
    _load_or_config_error(load, toml_doc(doc))


def test_toml_writer_round_trips():
    d = {"a b": [1, 2.5, "x\"y"], "c": {"d": math.inf}, "e": True}
    back = loads_toml(toml_doc(d))
    assert back["a b"] == [1, 2.5, 'x"y'] and back["c"]["d"] == math.inf and back["e"] is True


# ============================================================================= 2. divergence and falls

def _check_walk_dir(out: Path, *, status: str) -> dict:
    """The files of a stopped walk: strict metrics, finite valve commands, a valid readable run.rrd."""
    m = strict_json(out / "metrics.json")
    assert m["status"] == status and m[status] is True
    assert m["cause"] and f"t={m['sim_time_s']:.2f}" in m["cause"], m["cause"]
    ts = read_csv(out / "timeseries.csv")
    n = len(ts["t"])
    assert m["sim_time_s"] == pytest.approx(n * CONTROL_PERIOD, abs=1e-9)
    u = np.array([ts[c] for c in ts if c.endswith(("_u_frac", "_uhyd_frac"))])
    assert u.shape[0] == 36 and np.all(np.isfinite(u)), "NaN reached a valve command"
    assert np.all(np.abs(u[::2]) <= 1.0 + 1e-12)
    rrd_verify(out / "run.rrd")
    assert read_joint_series(out / "run.rrd") == n
    assert (out / "report.html").is_file()
    return m


def _nan_hook(k_bad: int, joint: int = 4):
    def hook(k, y):
        if k >= k_bad:
            y = y.copy()
            y[joint] = np.nan
        return y
    return hook


def test_nan_sensor_stops_at_the_first_bad_step():
    cfg = walk_config({"duration": 3.0})
    res = run_walk(cfg, sensor_hook=_nan_hook(20))
    assert res.status == "diverged" and res.n == 20
    assert "non-finite sensor" in res.cause and "t=1.20" in res.cause
    assert np.all(np.isfinite(res.u)) and np.all(np.isfinite(res.y))
    m = compute_metrics(res)
    json.dumps(m, allow_nan=False)
    assert m["diverged"] and not m["fell"] and m["sim_time_s"] == pytest.approx(1.2)


@pytest.mark.parametrize("k_bad", [0, 25])
def test_nan_sensor_through_the_cli(k_bad, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(walk_mod, "run_walk", functools.partial(walk_mod.run_walk, sensor_hook=_nan_hook(k_bad)))
    rc = run_cli(["walk", "--duration", "4", "--out", "run", "--quiet"])
    err = capsys.readouterr().err
    assert rc == 1, err
    assert "diverged" in err and "non-finite sensor" in err
    m = _check_walk_dir(tmp_path / "run", status="diverged")
    assert m["sim_time_s"] == pytest.approx(k_bad * CONTROL_PERIOD)
    assert "non-finite sensor" in m["cause"]


def test_fall_at_low_supply_pressure(tmp_path, monkeypatch, capsys):
    """1.5 MPa cannot carry the 1.2 t robot: it sags onto its joint stops; the run stops as 'fell'."""
    monkeypatch.chdir(tmp_path)
    rc = run_cli(["walk", "--duration", "5", "--supply-pressure", "1.5", "--out", "run", "--quiet"])
    err = capsys.readouterr().err
    assert rc == 1, err
    m = _check_walk_dir(tmp_path / "run", status="fell")
    assert m["sim_time_s"] < 5.0 and "sagged" in m["cause"]
    # stopped at the first bad step: every logged tick (the state before its period) was still standing
    z = read_csv(tmp_path / "run" / "timeseries.csv")["z"]
    assert np.max(z[0] - z) <= m["scenario"]["fall_drop_m"]


def test_fall_with_a_starved_supply(tmp_path, monkeypatch, capsys):
    """A 0.5 MPa supply on a fast tripod: no NaN, the robot falls, exit 1."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "c.toml").write_text('supply_pressure = 0.5\ngait = "tripod"\nspeed = 0.3\nduration = 8.0\n')
    rc = run_cli(["walk", "--config", "c.toml", "--out", "run", "--quiet"])
    capsys.readouterr()
    m = strict_json(tmp_path / "run" / "metrics.json")
    assert rc == 1 and m["status"] in ("fell", "diverged"), m["status"]
    _check_walk_dir(tmp_path / "run", status=m["status"])


def test_timestep_longer_than_the_model_integrates_is_refused(tmp_path, monkeypatch, capsys):
    """Above 0.002 s the body chatters on its contacts and falls (0.003 s on a 20 deg slope,
    0.004 s on flat ground): refused as bad input naming the range, nothing written."""
    monkeypatch.chdir(tmp_path)
    rc = run_cli(["walk", "--timestep", "0.003", "--out", "run", "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and "timestep" in err and "0.002" in err and not (tmp_path / "run").exists()


def test_gyro_divergence(tmp_path, monkeypatch, capsys):
    """An absurd adaptation gain blows the gyroscope up: exit 1, strict metrics with the cause, valid rrd."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "c.toml").write_text("gamma = 1e12\ntimestep = 1e-3\nduration = 2.0\nt0 = 0.5\n")
    rc = run_cli(["gyro", "--config", "c.toml", "--out", "run", "--quiet"])
    capsys.readouterr()
    assert rc == 1
    m = strict_json(tmp_path / "run" / "metrics.json")
    assert m["diverged"] is True and m["interrupted"] is False
    assert m["t_end_nd"] < 2.0 and m["steps"] == round(m["t_end_nd"] / 1e-3)
    assert m["cause"] and "t=" in m["cause"]
    ts = read_csv(tmp_path / "run" / "timeseries.csv")
    assert np.all(np.isfinite(np.column_stack(list(ts.values()))))
    rrd_verify(tmp_path / "run" / "run.rrd")


# ============================================================================= 3. determinism

def _walk_files(out: Path) -> tuple[str, bytes]:
    return (out / "metrics.json").read_text(), (out / "timeseries.csv").read_bytes()


DET_WALK = 'duration = 3.0\nseed = 7\nsensor_noise = true\nterrain = "rough"\ncontroller = "rafc"\n'


def test_walk_is_deterministic(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "c.toml").write_text(DET_WALK)
    assert run_cli(["walk", "--config", "c.toml", "--out", "a", "--quiet", "--no-rrd"]) == 0
    # the second run in a fresh process: no state shared through the interpreter
    r = subprocess.run([*CLI, "walk", "--config", "c.toml", "--out", "b", "--quiet", "--no-rrd"],
                       cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    (ma, ta), (mb, tb) = _walk_files(tmp_path / "a"), _walk_files(tmp_path / "b")
    assert without_wall_text(ma) == without_wall_text(mb)
    assert no_wall(json.loads(ma)) == no_wall(json.loads(mb))
    assert ta == tb
    # and the seed matters (noise and terrain differ)
    assert run_cli(["walk", "--config", "c.toml", "--seed", "8", "--out", "c", "--quiet", "--no-rrd"]) == 0
    assert _walk_files(tmp_path / "c")[1] != ta


def test_gyro_is_deterministic(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    args = ["gyro", "--duration", "1", "--t0", "0.5", "--variation", "0.2", "--seed", "3", "--quiet", "--no-rrd"]
    assert run_cli([*args, "--out", "a"]) == 0
    r = subprocess.run([*CLI, *args, "--out", "b"], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    (ma, ta), (mb, tb) = _walk_files(tmp_path / "a"), _walk_files(tmp_path / "b")
    assert "wall" in json.loads(ma)
    assert without_wall_text(ma) == without_wall_text(mb)
    assert no_wall(json.loads(ma)) == no_wall(json.loads(mb))
    assert ta == tb


@pytest.mark.parametrize("kind,scenario", [
    ("walk", {"duration": 2.0, "seed": 5, "sensor_noise": True, "payload": 100.0}),
    ("gyro", {"duration": 0.6, "t0": 0.3, "seed": 5, "variation": 0.3}),
])
def test_sweep_row_is_deterministic(kind, scenario):
    import comet_sim.experiments.sweep as sweep
    a, b = sweep.run_scenario(kind, scenario), sweep.run_scenario(kind, scenario)
    assert a["status"] in ("ok", "fell") and a["error"] is None, a["error"]
    strip = lambda r: {k: v for k, v in r.items() if not k.startswith("wall.")}
    assert strip(a) == strip(b)
    assert any(k.startswith("wall.") for k in a)


# ============================================================================= 4. interruption

def _sigint_when(proc, ready, *, master=None, timeout=90.0) -> bytes:
    """Wait until ``ready(buf)`` (buf: what the child wrote to the pty so far), then send SIGINT."""
    buf = b""
    t0 = time.monotonic()
    while not ready(buf):
        assert proc.poll() is None, f"child exited early: {buf.decode(errors='replace')}"
        assert time.monotonic() - t0 < timeout, "child never got running"
        if master is not None:
            r, _, _ = select.select([master], [], [], 0.2)
            if r:
                try:
                    buf += os.read(master, 4096)
                except OSError:
                    pass
        else:
            time.sleep(0.1)
    proc.send_signal(signal.SIGINT)
    return buf


def _drain_until_exit(proc, master, timeout=120.0) -> bytes:
    buf = b""
    t0 = time.monotonic()
    while proc.poll() is None:
        assert time.monotonic() - t0 < timeout, "child did not stop after SIGINT"
        r, _, _ = select.select([master], [], [], 0.2)
        if r:
            try:
                buf += os.read(master, 4096)
            except OSError:
                break
    proc.wait(timeout=timeout)
    return buf


def test_sigint_during_walk(tmp_path):
    out = tmp_path / "run"
    master, slave = pty.openpty()     # stderr a terminal: the progress bar says when the loop runs
    proc = subprocess.Popen([*CLI, "walk", "--duration", "60", "--out", str(out)], cwd=tmp_path,
                            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=slave)
    os.close(slave)
    try:
        buf = _sigint_when(proc, lambda b: re.search(rb"t=\s*[3-9]\.\d", b) is not None, master=master)
        buf += _drain_until_exit(proc, master)
    finally:
        if proc.poll() is None:
            proc.kill()
        os.close(master)
    assert proc.returncode == 130, buf.decode(errors="replace")
    m = strict_json(out / "metrics.json")
    assert m["interrupted"] is True and m["status"] == "interrupted"
    assert not m["fell"] and not m["diverged"]
    assert 3.0 <= m["sim_time_s"] < 60.0 and "SIGINT" in m["cause"]
    ts = read_csv(out / "timeseries.csv")
    n = len(ts["t"])
    # the current control period was finished: the sim time is a whole number of periods
    assert m["sim_time_s"] == pytest.approx(n * CONTROL_PERIOD, abs=1e-9)
    rrd_verify(out / "run.rrd")
    assert read_joint_series(out / "run.rrd") == n
    assert (out / "report.html").is_file()


def test_sigint_during_gyro(tmp_path):
    out = tmp_path / "run"
    h = 2.5e-4
    proc = spawn_ready(["gyro", "--duration", "1000", "--t0", "0.5", "--out", str(out), "--quiet"], tmp_path)
    try:
        time.sleep(1.0)                               # well inside the simulation loop
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, stderr.decode(errors="replace")
    m = strict_json(out / "metrics.json")
    assert m["interrupted"] is True and m["diverged"] is False
    assert 0.0 < m["t_end_nd"] < 1000.0
    assert m["steps"] * h == pytest.approx(m["t_end_nd"], rel=1e-9)   # whole steps
    assert m["cause"] and "SIGINT" in m["cause"]
    rrd_verify(out / "run.rrd")
    assert (out / "timeseries.csv").is_file() and (out / "report.html").is_file()


# ============================================================================= 5. faults

FAULT_DROP = {"kind": "pressure_drop", "time": 3.0, "value": 9.8}     # 14 -> 9.8 MPa: -30 %


def _fault_toml(faults: list[dict], **keys) -> str:
    lines = [f"{k} = {toml_value(v)}" for k, v in keys.items()]
    for f in faults:
        lines.append("[[faults]]")
        lines += [f"{k} = {toml_value(v)}" for k, v in f.items()]
    return "\n".join(lines) + "\n"


@pytest.mark.parametrize("speed", [0.0, 0.0833])
def test_rafc_survives_a_30_percent_pressure_drop(speed, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "c.toml").write_text(_fault_toml([FAULT_DROP], controller="rafc", duration=8.0, speed=speed))
    rc = run_cli(["walk", "--config", "c.toml", "--out", "run", "--quiet", "--no-rrd"])
    capsys.readouterr()
    m = strict_json(tmp_path / "run" / "metrics.json")
    assert rc == 0 and m["status"] == "ok", m["cause"]
    assert m["faults"] == [{"t_s": pytest.approx(3.0), "kind": "pressure_drop", "joint": "all", "value": 9.8, "value_unit": "MPa"}]
    ts = read_csv(tmp_path / "run" / "timeseries.csv")
    after = ts["t"] >= 3.0
    z0 = ts["z"][0]
    assert np.max(z0 - ts["z"][after]) < 0.10, "the body sagged after the drop"
    assert np.max(np.abs(ts["roll_deg"][after])) < 4.0 and np.max(np.abs(ts["pitch_deg"][after])) < 4.0
    html = (tmp_path / "run" / "report.html").read_text()
    assert "Faults (red dotted lines)" in html and "pressure_drop" in html and "9.8" in html


def test_pressure_drop_reaches_the_plant():
    cfg = walk_config({"duration": 2.0, "faults": [dict(FAULT_DROP, time=1.0)]})
    robot = Comet3(cfg.plant_config())
    cap0 = robot.m.actuator_forcerange[robot.act_id].copy()
    res = run_walk(cfg, robot=robot)
    assert res.status == "ok" and robot.supply_pressure_mpa == 9.8
    np.testing.assert_allclose(robot.m.actuator_forcerange[robot.act_id], cap0 * 0.7, rtol=1e-9)


def test_valve_stuck_runs_and_holds_the_command():
    j = JOINT_NAMES.index("L1_thigh")
    cfg = walk_config({"duration": 5.0, "faults": [{"kind": "valve_stuck", "time": 2.0, "joint": "L1_thigh",
                                                     "value": 0.5}]})
    res = run_walk(cfg)
    assert res.status in ("ok", "fell"), res.cause
    after = res.t >= 2.0 - 1e-9            # the fault acts from the first control tick at or after its time
    t_fault = res.t[after][0]
    assert 2.0 <= t_fault < 2.0 + CONTROL_PERIOD
    assert np.all(res.u[after, j] == 0.5) and not np.all(res.u[~after, j] == 0.5)
    m = compute_metrics(res)
    json.dumps(m, allow_nan=False)
    assert m["faults"][0]["kind"] == "valve_stuck" and m["faults"][0]["t_s"] == pytest.approx(t_fault)


@pytest.mark.parametrize("joint", ["L1_thigh", "all"])
def test_sensor_dropout_runs_and_holds_the_reading(joint):
    cfg = walk_config({"duration": 5.0, "faults": [{"kind": "sensor_dropout", "time": 2.0, "joint": joint}]})
    res = run_walk(cfg)
    assert res.status in ("ok", "fell"), res.cause
    idx = slice(None) if joint == "all" else JOINT_NAMES.index(joint)
    after = res.t >= 2.0 - 1e-9
    held = res.y[after][:, idx]
    assert np.all(held == held[0])                   # the last value is held
    assert np.all(np.isfinite(res.u))
    json.dumps(compute_metrics(res), allow_nan=False)

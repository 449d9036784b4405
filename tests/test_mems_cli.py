"""`comet-sim gyro` / `gyro-compare`: outputs, determinism, bad input, Ctrl-C, HTML helper."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import matplotlib
import pytest

matplotlib.use("Agg")

from comet_sim import cli

import comet_sim.cli.gyro as cmd_gyro

import comet_sim.output.htmlreport as htmlreport  # noqa: E402
from comet_sim.base.config import ConfigError  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
QUICK = ["--duration", "0.4", "--t0", "0.2", "--quiet"]


def run_cli(argv) -> int:
    """What cli.main does, with only the gyro commands registered."""
    parser = cli._Parser(prog="comet-sim")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=cli._Parser)
    cmd_gyro.register(sub)
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except ConfigError as e:
        print(f"comet-sim: error: {e}", file=sys.stderr)
        return cli.EXIT_BAD_INPUT


def test_gyro_writes_outputs(tmp_path):
    out = tmp_path / "run"
    assert run_cli(["gyro", *QUICK, "--out", str(out)]) == 0
    names = sorted(p.name for p in out.iterdir())
    assert names == ["metrics.json", "report.html", "run.rrd", "timeseries.csv"]
    m = json.loads((out / "metrics.json").read_text())
    for k in ("rms_error_nd", "window_nd", "peak_input_nd", "input_total_variation_nd", "sliding_rms_nd",
              "scenario", "interrupted", "wall"):
        assert k in m
    assert set(m["rms_error_nd"]) == {"x", "y"} and m["window_nd"] == [0.2, 0.4]
    assert m["interrupted"] is False
    assert m["scenario"]["config"]["controller"] == "fuzzy-sc-tanh"
    assert m["scenario"]["config"]["disturbance"] == "f1"
    head = (out / "timeseries.csv").read_text().splitlines()[0]
    assert head == "t_nd,x_nd,y_nd,xd_nd,yd_nd,xm_nd,ym_nd,ux_nd,uy_nd,s_x_nd,s_y_nd"
    assert (out / "run.rrd").stat().st_size > 1000
    html = (out / "report.html").read_text()
    assert html.count("data:image/png;base64,") >= 5
    assert "http://" not in html and "https://" not in html
    rerun_cli = Path(sys.executable).parent / "rerun"
    if rerun_cli.exists():                   # the rerun SDK's own file check
        v = subprocess.run([str(rerun_cli), "rrd", "verify", str(out / "run.rrd")], capture_output=True, timeout=60)
        assert v.returncode == 0, v.stderr


def test_same_seed_is_byte_identical(tmp_path):
    for name in "ab":
        assert run_cli(["gyro", *QUICK, "--seed", "3", "--no-rrd", "--out", str(tmp_path / name)]) == 0
    a, b = (json.loads((tmp_path / n / "metrics.json").read_text()) for n in "ab")
    a.pop("wall"), b.pop("wall")
    assert json.dumps(a, sort_keys=True, indent=2) == json.dumps(b, sort_keys=True, indent=2)
    assert (tmp_path / "a" / "timeseries.csv").read_bytes() == (tmp_path / "b" / "timeseries.csv").read_bytes()
    assert not (tmp_path / "a" / "run.rrd").exists()
    # the metrics file itself differs only in the "wall" key
    ta = (tmp_path / "a" / "metrics.json").read_text().splitlines()
    tb = (tmp_path / "b" / "metrics.json").read_text().splitlines()
    assert len(ta) == len(tb) and sum(x != y for x, y in zip(ta, tb)) <= 4


def test_config_toml_same_keys(tmp_path):
    cfg = tmp_path / "g.toml"
    cfg.write_text('controller = "fuzzy-sc"\ndisturbance = "f2"\nduration = 1.0\nt0 = 0.5\nseed = 2\n')
    out = tmp_path / "o"
    assert run_cli(["gyro", "--config", str(cfg), "--quiet", "--no-rrd", "--seed", "4", "--out", str(out)]) == 0
    c = json.loads((out / "metrics.json").read_text())["scenario"]["config"]
    assert (c["controller"], c["disturbance"], c["seed"]) == ("fuzzy-sc", "f2", 4)  # CLI wins


BAD = [
    ["--controller", "pid"],
    ["--disturbance", "f3"],
    ["--duration", "-1"],
    ["--duration", "0"],
    ["--duration", "nan"],
    ["--variation", "0.6"],
    ["--variation", "-0.1"],
    ["--variation", "nan"],
    ["--seed", "-1"],
    ["--fuzzy-input", "foo"],
    ["--timestep", "inf"],
    ["--duration", "2"],        # t0 = 5 default is not below the duration
]


@pytest.mark.parametrize("bad", BAD, ids=[" ".join(b) for b in BAD])
def test_bad_input_exit_2_nothing_written(tmp_path, capsys, bad):
    out = tmp_path / "never"
    assert run_cli(["gyro", *bad, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("comet-sim: error:") and err.count("\n") == 1, err
    assert not out.exists()
    assert list(tmp_path.iterdir()) == []


def test_bad_toml_and_existing_out(tmp_path, capsys):
    cfg = tmp_path / "g.toml"
    cfg.write_text('controler = "fuzzy"\n')
    assert run_cli(["gyro", "--config", str(cfg), "--out", str(tmp_path / "o")]) == 2
    assert "controler" in capsys.readouterr().err
    full = tmp_path / "full"
    full.mkdir()
    (full / "keep.txt").write_text("x")
    assert run_cli(["gyro", *QUICK, "--out", str(full)]) == 2
    assert sorted(p.name for p in full.iterdir()) == ["keep.txt"]
    assert run_cli(["gyro-compare", "--variation", "0.7", "--out", str(tmp_path / "c")]) == 2
    assert not (tmp_path / "c").exists() and not (tmp_path / "o").exists()


def test_registered_in_cli_main(tmp_path, capsys):
    assert "comet_sim.cli.gyro" in cli.COMMAND_MODULES
    code = cli.main(["gyro", "--controller", "nope", "--out", str(tmp_path / "x")])
    assert code == 2 and not (tmp_path / "x").exists()


def test_gyro_compare(tmp_path):
    out = tmp_path / "cmp"
    assert run_cli(["gyro-compare", *QUICK, "--out", str(out)]) in (0, 1)
    comp = json.loads((out / "comparison.json").read_text())
    assert len(comp["runs"]) == 8
    assert {(r["disturbance"], r["controller"]) for r in comp["runs"]} == {
        (d, v) for d in ("f1", "f2-large") for v in ("fuzzy", "fuzzy-sc", "fuzzy-sc-tanh", "open-loop")}
    html = (out / "comparison.html").read_text()
    assert "<table>" in html and html.count("data:image/png;base64,") >= 4
    assert (out / "f1" / "fuzzy" / "metrics.json").exists()


SIGINT_SCRIPT = textwrap.dedent("""
    import sys
    sys.path.insert(0, {root!r})
    from tests.test_mems_cli import run_cli
    sys.exit(run_cli(sys.argv[1:]))
""")


def test_sigint_finishes_step_and_writes(tmp_path):
    out = tmp_path / "int"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    p = subprocess.Popen([sys.executable, "-c", SIGINT_SCRIPT.format(root=str(ROOT)), "gyro", "--duration", "60",
                          "--quiet", "--out", str(out)], cwd=str(tmp_path), env=env,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    t_end = time.time() + 60
    while not out.exists() and time.time() < t_end and p.poll() is None:
        time.sleep(0.05)
    time.sleep(1.0)                      # well inside the simulation loop
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130, err.decode()
    m = json.loads((out / "metrics.json").read_text())
    assert m["interrupted"] is True and 0 < m["t_end_nd"] < 60
    assert (out / "run.rrd").stat().st_size > 0
    rows = (out / "timeseries.csv").read_text().splitlines()
    assert len(rows) > 2


# ----------------------------------------------------------------------------- htmlreport (generic)

def test_htmlreport_helpers(tmp_path):
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots()
    ax.plot([0, 1], [1, 0])
    tag = htmlreport.fig_to_img_tag(fig)
    plt.close(fig)
    assert tag.startswith('<img alt="figure" src="data:image/png;base64,')
    t = htmlreport.metrics_table({"a": 1.234567891, "b": {"x": 1, "y": [1, 2]}, "c": "<s>", "d": True})
    assert "<table>" in t and t.count("<table>") == 2 and "&lt;s&gt;" in t and "1.23457" in t
    p = htmlreport.write_page(tmp_path / "r.html", "T & U", [("One", t), ("Two", tag)])
    s = p.read_text()
    assert s.startswith("<!DOCTYPE html>") and "<style>" in s and "T &amp; U" in s
    assert s.count("<h2>") == 2

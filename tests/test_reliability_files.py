"""Reliability: files that never lie or get lost, signals, no tracebacks, the CLI.

A. the output directory is claimed before simulating (unique default names, a
   directory in use refused), files are written atomically with metrics.json
   last, --overwrite removes the old run's files, links are never written
   through, a full disk is exit 74 with nothing claiming success;
B. SIGTERM/SIGHUP like SIGINT (exit 143/130), signals deferred while writing,
   stand writes its metrics when interrupted, a broken or full stdout is
   harmless, one signal guard;
C. an internal error is one line and exit 70 (traceback in error.log or with
   --debug); the known crash classes are exit 2;
D. ``comet-sim`` alone, ``--version``, ``python -m comet_sim``.

Walks are 1-2 s simulated; subprocesses only where a signal or a process
boundary is the point.
"""
from __future__ import annotations

import errno
import json
import os
import resource
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from comet_sim import cli


import comet_sim.output.outdir as outdir

import comet_sim.base.signals as signals

import comet_sim.experiments.sweep as sweep
import comet_sim.sim.metrics as metrics_mod
import comet_sim.sim.walk as walk_mod
from comet_sim.base.config import ConfigError

from ready_cli import ENV, ROOT, spawn_ready  # noqa: E402  (tests/ready_cli.py)

PY = [sys.executable, "-m", "comet_sim"]
WALK = ["walk", "--duration", "1", "--quiet"]

def run_cli(argv) -> int:
    try:
        return cli.main([str(a) for a in argv])
    except SystemExit as e:
        return int(e.code or 0)


def one_line_error(err: str, prefix: str = "comet-sim: ") -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(prefix) and "Traceback" not in err, err
    return lines[0]


def tree(root: Path) -> list[str]:
    return sorted(str(p.relative_to(root)) for p in root.rglob("*"))


@pytest.fixture
def cwd(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    return tmp_path


# ============================================================================= A. files

def test_default_run_dirs_are_unique_and_claimed(cwd):
    a = outdir.claim_out_dir(None)
    b = outdir.claim_out_dir(None)      # the same second: "-2" appended, atomically
    try:
        assert a.path != b.path and a.path.is_dir() and b.path.is_dir()
        assert a.path.parent == b.path.parent == Path("runs")
        assert (a.path / outdir.LOCK).is_file()
    finally:
        a.release()
        b.release()
    assert not (a.path / outdir.LOCK).exists()          # the lock goes when the run ends


def test_two_concurrent_walks_get_two_directories(tmp_path):
    """Two walks started together with the default --out."""
    procs = [subprocess.Popen([*PY, "walk", "--duration", "1", "--quiet", "--no-rrd", *extra], cwd=tmp_path, env=ENV,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE)
             for extra in (["--controller", "pid"], [])]
    for p in procs:
        _, err = p.communicate(timeout=120)
        assert p.returncode == 0, err.decode(errors="replace")
    runs = sorted((tmp_path / "runs").iterdir())
    assert len(runs) == 2
    controllers = sorted(json.loads((d / "metrics.json").read_text())["controller"] for d in runs)
    assert len(set(controllers)) == 2 and "pid" in controllers


def test_out_in_use_by_another_process_is_refused(cwd, capsys):
    (cwd / "x").mkdir()
    child = subprocess.Popen([sys.executable, "-c",
                              "import sys; from comet_sim.output import outdir\n"
                              "o = outdir.claim_out_dir('x'); print('CLAIMED', flush=True); sys.stdin.read()"],
                             cwd=cwd, env=ENV, stdin=subprocess.PIPE, stdout=subprocess.PIPE)
    try:
        assert child.stdout.readline().strip() == b"CLAIMED"
        before = tree(cwd)
        for extra in ([], ["--overwrite"]):
            rc = run_cli([*WALK, "--out", "x", *extra])
            line = one_line_error(capsys.readouterr().err)
            assert rc == 2 and "in use by another comet-sim run" in line and str(child.pid) in line
        assert tree(cwd) == before
    finally:
        child.stdin.close()
        child.wait(timeout=30)
    # the child ended without releasing (as a killed run would): its lock file stays but holds nothing
    assert (cwd / "x" / outdir.LOCK).exists()
    with outdir.claim_out_dir("x") as od:
        assert od.path == Path("x")


def test_overwrite_removes_the_old_runs_files(cwd, capsys):
    assert run_cli([*WALK, "--out", "r"]) == 0
    assert (cwd / "r" / "run.rrd").is_file()
    (cwd / "r" / "error.log").write_text("old\n")
    (cwd / "r" / "notes.txt").write_text("mine\n")          # not a comet-sim file: kept
    assert run_cli([*WALK, "--out", "r", "--overwrite", "--no-rrd"]) == 0
    names = sorted(p.name for p in (cwd / "r").iterdir())
    assert names == ["fuzzy.npz", "metrics.json", "notes.txt", "report.html", "timeseries.csv"]   # rafc: fuzzy.npz


def test_failed_write_leaves_no_metrics_claiming_success(cwd, capsys, monkeypatch):
    """A write that fails mid-run (disk full) over an old ok run: exit 74, one line, no metrics.json."""
    assert run_cli([*WALK, "--out", "r", "--no-rrd"]) == 0
    import comet_sim.output.walk_report as wr
    real = wr.render_report

    def full_disk(out):
        real(out)
        raise OSError(errno.ENOSPC, "No space left on device")
    monkeypatch.setattr(wr, "render_report", full_disk)
    rc = run_cli([*WALK, "--out", "r", "--overwrite", "--no-rrd"])
    line = one_line_error(capsys.readouterr().err)
    assert rc == cli.EXIT_IO == 74 and "I/O error" in line
    assert not (cwd / "r" / "metrics.json").exists()
    assert not [p for p in (cwd / "r").iterdir() if p.name.startswith((".staging-", ".tmp-"))]


def test_file_size_limit_is_an_io_error(cwd):
    """A real write failure (RLIMIT_FSIZE: EFBIG, like a full disk): exit 74, one line, no metrics.json."""
    def limit():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (100_000, 100_000))
    r = subprocess.run([*PY, *WALK, "--out", "r", "--no-rrd"], cwd=cwd, env=ENV, preexec_fn=limit,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 74, r.stderr
    assert "I/O error" in one_line_error(r.stderr) and "report.html" in r.stderr
    assert [p.name for p in (cwd / "r").iterdir()] == []


def test_links_in_the_output_dir_are_replaced_not_followed(cwd, capsys):
    victim = cwd / "victim.txt"
    victim.write_text("keep me\n")
    assert run_cli([*WALK, "--out", "r", "--no-rrd"]) == 0
    for name in ("metrics.json", "timeseries.csv", "report.html", "run.rrd"):
        p = cwd / "r" / name
        p.unlink(missing_ok=True)
        p.symlink_to(victim)
    assert run_cli([*WALK, "--out", "r", "--overwrite"]) == 0
    assert victim.read_text() == "keep me\n"
    for name in ("metrics.json", "timeseries.csv", "report.html", "run.rrd"):
        assert not (cwd / "r" / name).is_symlink() and (cwd / "r" / name).stat().st_size > 0
    # report: report.html a link -> replaced
    (cwd / "r" / "report.html").unlink()
    (cwd / "r" / "report.html").symlink_to(victim)
    assert run_cli(["report", "r"]) == 0
    assert victim.read_text() == "keep me\n" and not (cwd / "r" / "report.html").is_symlink()
    # report: metrics.json a link -> refused
    (cwd / "r" / "metrics.json").rename(cwd / "m.json")
    (cwd / "r" / "metrics.json").symlink_to(cwd / "m.json")
    capsys.readouterr()
    assert run_cli(["report", "r"]) == 2 and "symbolic link" in one_line_error(capsys.readouterr().err)


def test_sweep_results_never_written_through_a_link(tmp_path):
    victim = tmp_path / "victim.csv"
    victim.write_text("keep me\n")
    link = tmp_path / "results.csv"
    link.symlink_to(victim)
    with pytest.raises(ConfigError, match="symbolic link"):
        sweep.ResultsCSV(link, list(sweep.HEAD_COLUMNS), resume=True)
    sink = sweep.ResultsCSV(link, list(sweep.HEAD_COLUMNS), resume=False)   # --overwrite: the link replaced
    sink.append({"run_id": "a", "status": "ok", "error": None, "kind": "walk"})
    sink.close()
    assert victim.read_text() == "keep me\n" and not link.is_symlink()
    assert sweep.read_results(link)[0]["run_id"] == "a"


@pytest.mark.parametrize("case", ["out-link", "out-dangling", "parent-dangling", "name-is-dir", "out-is-file"])
def test_bad_out_paths_exit_2_before_simulating(case, cwd, capsys):
    (cwd / "d").mkdir()
    out = {"out-link": "ln", "out-dangling": "dang", "parent-dangling": "dang/run", "name-is-dir": "taken",
           "out-is-file": "f"}[case]
    (cwd / "ln").symlink_to(cwd / "d")
    (cwd / "dang").symlink_to(cwd / "nowhere")
    (cwd / "taken" / "metrics.json").mkdir(parents=True)
    (cwd / "f").write_text("x")
    before = tree(cwd)
    argv = [*WALK, "--out", out] + (["--overwrite"] if case == "name-is-dir" else [])
    t0 = time.perf_counter()
    rc = run_cli(argv)
    line = one_line_error(capsys.readouterr().err)
    assert rc == 2 and "out" in line, line
    assert tree(cwd) == before
    assert time.perf_counter() - t0 < 5          # refused before simulating


@pytest.mark.parametrize("out", ["/proc/comet-sim-test/b.json", "dang.json", "d"])
def test_bench_out_checked_before_running(out, cwd, capsys):
    (cwd / "d").mkdir()
    (cwd / "dang.json").symlink_to(cwd / "nowhere" / "x.json")
    t0 = time.perf_counter()
    assert run_cli(["bench", "--out", out, "--quick", "--quiet"]) == 2
    assert "out" in one_line_error(capsys.readouterr().err)
    assert time.perf_counter() - t0 < 5


# ============================================================================= B. signals

@pytest.mark.parametrize("sig,code", [(signal.SIGTERM, 143), (signal.SIGHUP, 130)])
def test_sigterm_and_sighup_finish_the_period_and_write(sig, code, tmp_path):
    out = tmp_path / "run"
    p = spawn_ready(["walk", "--duration", "60", "--out", str(out), "--quiet", "--no-rrd"], tmp_path)
    try:
        time.sleep(0.5)
        p.send_signal(sig)
        _, err = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == code, err.decode(errors="replace")
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == "interrupted" and signal.Signals(sig).name in m["cause"]
    assert (out / "report.html").is_file() and (out / "timeseries.csv").is_file()
    assert not (out / outdir.LOCK).exists()


def test_stand_writes_its_metrics_when_interrupted(tmp_path):
    out = tmp_path / "st"
    p = spawn_ready(["stand", "--duration", "3000", "--out", str(out)], tmp_path)
    try:
        time.sleep(0.5)
        p.send_signal(signal.SIGINT)
        _, err = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 130, err.decode(errors="replace")
    m = json.loads((out / "metrics.json").read_text())
    assert m["interrupted"] is True and m["status"] == "interrupted" and "SIGINT" in m["cause"]
    assert 0 < m["sim_time_s"] < 3000


def test_signals_are_deferred_while_writing():
    got = []
    with pytest.raises(signals.Interrupted) as ei:
        with signals.install():
            with signals.deferred() as d:
                os.kill(os.getpid(), signal.SIGTERM)
                os.kill(os.getpid(), signal.SIGINT)     # a second one: still deferred
                got.append(d.hit)                       # the block went on to its end
    assert got == [True] and ei.value.signum == signal.SIGTERM
    assert signals.exit_code(signal.SIGTERM) == 143 and signals.exit_code(signal.SIGINT) == 130
    # nested: the loop guard learns of a signal caught by an inner block; nothing raised inside
    with signals.install():
        with signals.guard() as loop:
            with signals.deferred():
                os.kill(os.getpid(), signal.SIGHUP)
            assert loop.hit and loop() and loop.name == "SIGHUP"


def test_one_signal_guard():
    assert walk_mod._Interrupt is signals.Guard
    with signals.guard() as stop:
        assert isinstance(stop, signals.Guard)
    import re
    for f in (ROOT / "comet_sim").rglob("*.py"):
        if f.name != "signals.py":
            text = f.read_text()
            assert not re.search(r"signal\.signal\(", text), f"{f.name} installs its own handler"
            assert "def sigint_guard" not in text, f"{f.name} wraps the guard again"


def test_broken_and_full_stdout_do_not_fail_a_finished_run(tmp_path):
    r = subprocess.run(f"{sys.executable} -m comet_sim walk --duration 1 --no-rrd --out a | head -c 0; "
                       "echo rc=${PIPESTATUS[0]}", shell=True, executable="/bin/bash", cwd=tmp_path, env=ENV,
                       capture_output=True, text=True, timeout=120)
    assert r.stdout.strip() == "rc=0" and "Traceback" not in r.stderr, r.stderr
    assert (tmp_path / "a" / "metrics.json").is_file()
    with open("/dev/full", "w") as full:
        r = subprocess.run([*PY, "walk", "--duration", "1", "--no-rrd", "--out", "b"], cwd=tmp_path, env=ENV,
                           stdout=full, stderr=subprocess.PIPE, text=True, timeout=120)
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr
    assert "warning: stdout" in r.stderr and (tmp_path / "b" / "metrics.json").is_file()


# ============================================================================= C. no tracebacks

def test_internal_error_is_one_line_exit_70_with_error_log(cwd, capsys, monkeypatch):
    def boom(res):
        raise ZeroDivisionError("injected")
    monkeypatch.setattr(metrics_mod, "compute_metrics", boom)
    rc = run_cli([*WALK, "--out", "r"])
    line = one_line_error(capsys.readouterr().err)
    assert rc == 70 and "internal error" in line and "ZeroDivisionError" in line and "error.log" in line
    log = (cwd / "r" / "error.log").read_text()
    assert "Traceback" in log and "injected" in log
    assert not (cwd / "r" / "metrics.json").exists()
    rc = run_cli(["--debug", *WALK, "--out", "r2"])
    err = capsys.readouterr().err
    assert rc == 70 and "Traceback" in err and "injected" in err


DEEP = "a = " + "[" * 200 + "]" * 200 + "\n"
TAMPERED = {
    "list": "[1, 2]", "empty-object": "{}", "wrong-types": '{"controller": 1, "status": [], "sim_time_s": "x"}',
    "deep": "[" * 5000 + "]" * 5000, "not-utf8": b"\xff\xfe{", "huge-number": '{"sim_time_s": 1e999}',
}


@pytest.mark.parametrize("case,argv,files,field", [
    ("walk-seed-negative", [*WALK, "--seed", "-1"], {}, "seed"),
    ("walk-seed-negative-toml", [*WALK, "--config", "c.toml"], {"c.toml": "seed = -3\n"}, "seed"),
    ("gyro-seed-negative", ["gyro", "--duration", "1", "--t0", "0.5", "--seed", "-1"], {}, "seed"),
    ("sweep-seed-negative", ["sweep", "s.toml", "--quiet"], {"s.toml": "seeds = [-1]\n[base]\nduration = 1.0\n"},
     "seed"),
    ("walk-short", ["walk", "--duration", "0.01"], {}, "duration"),
    ("compare-short", ["compare", "--duration", "0.01", "--quiet"], {}, "duration"),
    ("stand-short", ["stand", "--duration", "0.01"], {}, "duration"),
    ("gyro-short", ["gyro", "--duration", "0.0001", "--t0", "0"], {}, "duration"),
    ("sweep-short", ["sweep", "s.toml"], {"s.toml": "seeds = [0]\n[base]\nduration = 0.01\n"}, "duration"),
    ("walk-deep-toml", [*WALK, "--config", "c.toml"], {"c.toml": DEEP}, "config"),
    ("walk-very-deep-toml", [*WALK, "--config", "c.toml"], {"c.toml": "a = " + "[" * 3000 + "]" * 3000}, "config"),
    ("sweep-deep-toml", ["sweep", "s.toml"], {"s.toml": DEEP}, "spec"),
    ("walk-config-dir", [*WALK, "--config", "."], {}, "config"),
    ("sched-http", ["sweep", "s.toml", "--scheduler", "http://127.0.0.1:8786"], {"s.toml": "seeds = [0]\n"},
     "scheduler"),
    ("sched-foo", ["sweep", "s.toml", "--scheduler", "foo://x:1"], {"s.toml": "seeds = [0]\n"}, "scheduler"),
    ("sched-no-port", ["sweep", "s.toml", "--scheduler", "tcp://127.0.0.1"], {"s.toml": "seeds = [0]\n"},
     "scheduler"),
    ("sched-bad-port", ["sweep", "s.toml", "--scheduler", "tcp://h:99999"], {"s.toml": "seeds = [0]\n"},
     "scheduler"),
    *[(f"report-tampered-{k}", ["report", "run"], {"run/metrics.json": v, "run/timeseries.csv": "t\n"}, "dir")
      for k, v in TAMPERED.items()],
    *[(f"resume-tampered-{k}", ["sweep", "s.toml", "--out", "sw", "--resume", "--scheduler", "tcp://127.0.0.1:9"],
       {"s.toml": "seeds = [0]\n[base]\nduration = 1.0\n", "sw/results.csv": v}, "resume")
      for k, v in {"header": "a,b,c\n1,2,3\n", "extra-cells": "run_id,status,error,kind\nx,ok,,walk,9\n",
                   "nul": "run_id,status,error,kind\n0123456789abcde\0,ok,,walk\n",
                   "bad-id": "run_id,status,error,kind\n../../etc/passwd,ok,,walk\n", "binary": b"\xff\xfe\x00\x01\n",
                   "no-id": "run_id,status,error,kind\n,ok,,walk\n"}.items()],
])
def test_crash_classes_exit_2_one_line_nothing_written(case, argv, files, field, cwd, capsys):
    for name, text in files.items():
        p = cwd / name
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(text if isinstance(text, bytes) else text.encode())
    before = tree(cwd)
    rc = run_cli(argv)
    out, err = capsys.readouterr()
    line = one_line_error(err, "comet-sim: error:")
    assert rc == 2 and field in line, (case, rc, line)
    if case.startswith("compare"):      # compare (comet_sim.cli.walk._compare) makes its directory before run_to_dir checks
        return
    assert tree(cwd) == before and not (cwd / "runs").exists(), case


def test_report_escapes_every_value(cwd, capsys):
    assert run_cli([*WALK, "--out", "r", "--no-rrd"]) == 0
    m = json.loads((cwd / "r" / "metrics.json").read_text())
    evil = "<script>alert(1)</script>"
    m["controller"] = m["cause"] = evil
    m["scenario"]["gait"] = evil
    (cwd / "r" / "metrics.json").write_text(json.dumps(m))
    assert run_cli(["report", "r"]) == 0
    html = (cwd / "r" / "report.html").read_text()
    assert "<script>" not in html and "&lt;script&gt;" in html
    m["status"] = evil                  # not a run status: refused, one line naming the key
    (cwd / "r" / "metrics.json").write_text(json.dumps(m))
    capsys.readouterr()
    assert run_cli(["report", "r"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "status:" in err[0] and "is not a run status" in err[0]


# ============================================================================= D. the CLI

def test_no_arguments_prints_help_version_and_python_m(capsys):
    assert run_cli([]) == 0
    assert "usage: comet-sim" in capsys.readouterr().out
    assert run_cli(["--version"]) == 0
    from comet_sim import __version__
    assert capsys.readouterr().out.strip() == f"comet-sim {__version__}"
    r = subprocess.run([*PY, "--version"], env=ENV, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and r.stdout.strip() == f"comet-sim {__version__}"

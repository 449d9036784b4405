"""Reliability edges a review found: signals at awkward moments, a full disk under run.rrd, a
live-view port that never answers, and the library's file-writing entry point.

1. a signal wrapped by an import into another error is an interruption (130/143, nothing left);
   the console script takes the signals before it loads the command line;
2. a signal the process was started with ignored (``nohup``) stays ignored;
3. a signal that comes while the files of a finished run are written: the files are complete and
   the exit code is the run's; one that stops the video: the files are written and exit 130;
4. rerun failing to write run.rrd is an I/O error naming the file (exit 74), not exit 70;
5. ``--connect`` to a port that accepts TCP but does not answer HTTP/2 is refused at once;
6. ``save_run`` claims its directory (no symbolic link or file, never one another run holds);
   a duration below one control period is refused by every entry point;
7. a task made by a callable (a WalkTask subclass) through ``run_walk(task=...)``.
"""
from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time

import pytest

import comet_sim as cs
import comet_sim.base.signals as signals
import comet_sim.output.outdir as outdir
from comet_sim import cli
from comet_sim.base.config import ConfigError


def run_cli(argv) -> int:
    try:
        return cli.main([str(a) for a in argv])
    except SystemExit as e:
        return int(e.code or 0)


# --------------------------------------------------------------------------- 1. signals wrapped by imports
def test_an_interruption_wrapped_in_another_error_is_found():
    try:
        try:
            raise signals.Interrupted(signal.SIGTERM)
        except KeyboardInterrupt as e:
            raise ImportError("initialization failed") from e
    except ImportError as wrapped:
        stop = signals.interruption(wrapped)
    assert isinstance(stop, signals.Interrupted) and stop.signum == signal.SIGTERM
    assert signals.interruption(ValueError("x")) is None and signals.interruption(None) is None


def test_an_import_interrupted_by_a_signal_exits_143_and_leaves_nothing(tmp_path, monkeypatch, capsys):
    import comet_sim.experiments.walk as walk_exp
    out = tmp_path / "run"

    def interrupted_import(*a, **k):
        try:
            raise signals.Interrupted(signal.SIGTERM)
        except KeyboardInterrupt as e:
            raise ImportError("initialization failed") from e    # what pybind11 makes of it
    monkeypatch.setattr(walk_exp, "_run_to_dir", interrupted_import)
    assert run_cli(["walk", "--duration", "1", "--out", out, "--quiet"]) == 143
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["comet-sim: interrupted (SIGTERM)"], err
    assert not out.exists()


def test_the_console_script_takes_the_signals_before_it_loads_the_command_line():
    code = ("import os, signal, sys, comet_sim.__main__ as m\n"
            "import comet_sim.base.signals as s\n"
            "orig = s.install.__enter__\n"
            "def enter(self):\n"
            "    r = orig(self); os.kill(os.getpid(), signal.SIGINT); return r\n"
            "s.install.__enter__ = enter\n"        # a Ctrl-C right after the first install
            "sys.argv = ['comet-sim', 'walk', '--duration', '1']\n"
            "sys.exit(m.entry())\n")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert p.returncode == 130, p.stderr
    assert p.stderr.strip() == "comet-sim: interrupted (SIGINT)" and "Traceback" not in p.stderr


# --------------------------------------------------------------------------- 2. nohup
def test_an_ignored_hangup_stays_ignored():
    if not hasattr(signal, "SIGHUP"):
        pytest.skip("no SIGHUP here")
    old = signal.signal(signal.SIGHUP, signal.SIG_IGN)
    try:
        with signals.install():
            assert signal.getsignal(signal.SIGHUP) == signal.SIG_IGN
            with signals.guard() as g:
                os.kill(os.getpid(), signal.SIGHUP)
                time.sleep(0.05)
                assert not g.hit
            assert signal.getsignal(signal.SIGINT) == signals._raise        # the others are taken
        assert signal.getsignal(signal.SIGHUP) == signal.SIG_IGN
    finally:
        signal.signal(signal.SIGHUP, old)


# --------------------------------------------------------------------------- 3. a signal after the run
def test_a_signal_while_the_files_of_a_finished_run_are_written_keeps_the_runs_exit_code(tmp_path, monkeypatch,
                                                                                         capsys):
    import comet_sim.experiments.walk as walk_exp
    real = walk_exp.publish if hasattr(walk_exp, "publish") else None
    from comet_sim.output import outdir as od
    orig = od.publish

    def publish_then_signal(*a, **k):
        written = orig(*a, **k)
        os.kill(os.getpid(), signal.SIGTERM)        # held: the writing block finishes first
        return written
    monkeypatch.setattr(od, "publish", publish_then_signal)
    out = tmp_path / "run"
    assert run_cli(["walk", "--duration", "1", "--out", out, "--quiet", "--no-rrd"]) == 0
    err = capsys.readouterr().err
    assert "SIGTERM came after the run had finished" in err and "Traceback" not in err
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == "ok" and (out / "report.html").is_file()
    assert real is None or real is orig


def test_a_signal_during_the_video_still_writes_the_runs_files(tmp_path, monkeypatch, capsys):
    import comet_sim.output.video as video

    def interrupted(*a, **k):
        raise signals.Interrupted(signal.SIGINT)
    monkeypatch.setattr(video, "render_walk_video", interrupted)
    out = tmp_path / "run"
    assert run_cli(["walk", "--duration", "1", "--out", out, "--quiet", "--no-rrd",
                    "--video", tmp_path / "w.mp4"]) == 130
    err = capsys.readouterr().err
    assert "video: interrupted" in err and "Traceback" not in err
    assert json.loads((out / "metrics.json").read_text())["status"] == "ok"


# --------------------------------------------------------------------------- 4. run.rrd on a full disk
def test_rerun_failing_to_write_the_recording_is_an_io_error_naming_the_file(tmp_path, monkeypatch, capsys):
    import rerun as rr

    def broken_flush(self, *a, **k):
        raise RuntimeError("File-writer thread shut down prematurely")
    monkeypatch.setattr(rr.RecordingStream, "flush", broken_flush)
    out = tmp_path / "run"
    assert run_cli(["walk", "--duration", "1", "--out", out, "--quiet"]) == 74
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("comet-sim: I/O error: cannot write ") and "run.rrd" in err[0], err
    assert not (out / "metrics.json").exists() and not (out / "error.log").exists()


# --------------------------------------------------------------------------- 5. a port that never answers
def test_connect_to_a_port_that_never_answers_is_refused_at_once(tmp_path, capsys):
    from comet_sim.output.liveview import unreachable
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(4)
    port = srv.getsockname()[1]
    held = []
    stop = threading.Event()

    def accept():
        srv.settimeout(0.2)
        while not stop.is_set():
            try:
                held.append(srv.accept()[0])     # accepted, never answered
            except OSError:
                pass
    th = threading.Thread(target=accept, daemon=True)
    th.start()
    try:
        t0 = time.perf_counter()
        why = unreachable(f"rerun+http://127.0.0.1:{port}/proxy", timeout_s=1.0)
        assert why and "does not answer" in why and time.perf_counter() - t0 < 5
        assert run_cli(["walk", "--duration", "0.6", "--out", tmp_path / "r", "--quiet", "--no-rrd",
                        "--connect", f"127.0.0.1:{port}"]) == 0
        assert "does not answer" in capsys.readouterr().err
    finally:
        stop.set()
        th.join(2)
        for c in held:
            c.close()
        srv.close()


# --------------------------------------------------------------------------- 6. save_run claims its directory
def test_save_run_refuses_a_link_or_a_file_and_reuses_a_directory(tmp_path):
    real = tmp_path / "real"
    real.mkdir()
    link = tmp_path / "link"
    link.symlink_to(real)
    afile = tmp_path / "afile"
    afile.write_text("keep")
    for bad in (link, afile):
        with pytest.raises(ConfigError) as e:
            cs.save_run({"duration": 0.5}, bad, rrd=False)
        assert e.value.field == "out"
    assert link.is_symlink() and afile.read_text() == "keep" and list(real.iterdir()) == []
    out = tmp_path / "run"
    assert cs.save_run({"duration": 0.5}, out, rrd=False)["status"] == "ok"
    assert cs.save_run({"duration": 0.5}, out, rrd=False)["status"] == "ok"       # reused
    assert not (out / outdir.LOCK).exists() and not outdir.holds(out)


def test_save_run_refuses_a_directory_another_run_holds(tmp_path):
    out = tmp_path / "run"
    code = ("import sys, time, comet_sim.output.outdir as o\n"
            "with o.claim_out_dir(sys.argv[1]):\n"
            "    print('held', flush=True); time.sleep(30)\n")
    p = subprocess.Popen([sys.executable, "-c", code, str(out)], stdout=subprocess.PIPE, text=True)
    try:
        assert p.stdout.readline().strip() == "held"
        with pytest.raises(ConfigError, match="in use by another comet-sim run"):
            cs.save_run({"duration": 0.5}, out, rrd=False)
    finally:
        p.kill()
        p.wait()


@pytest.mark.parametrize("call", ["run_walk", "save_run", "walk_config", "compare"])
def test_a_duration_below_one_control_period_is_refused_everywhere(call, tmp_path):
    with pytest.raises(ConfigError, match="duration"):
        if call == "run_walk":
            cs.run_walk({"duration": 0.001})
        elif call == "save_run":
            cs.save_run({"duration": 0.001}, tmp_path / "r", rrd=False)
        elif call == "walk_config":
            cs.walk_config(duration=0.05)
        else:
            cs.compare(["pid@0"], duration=0.01)
    assert not (tmp_path / "r").exists()


# --------------------------------------------------------------------------- 7. a task from a callable
def test_run_walk_takes_a_task_class():
    class StopAtTick(cs.WalkTask):
        def get_termination(self, k, t, robot):
            return ("ok", f"stopped at tick {k}") if k == 9 else None
    res = cs.run_walk(cs.walk_config(duration=5.0), task=StopAtTick)
    assert res.status == "ok" and res.cause == "stopped at tick 9" and res.n == 10
    with pytest.raises(ConfigError, match="task"):
        cs.run_walk(cs.walk_config(duration=1.0), task=42)


# --------------------------------------------------------------------------- 8. other commands and the model card
def test_an_older_plant_table_refuses_the_options_it_would_drop(tmp_path, capsys):
    cfg = tmp_path / "l.toml"
    cfg.write_text("[plant]\npayload_kg = 100\n")
    out = tmp_path / "st"
    assert run_cli(["stand", "--config", cfg, "--duration", "1", "--payload", "600", "--out", out]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "payload" in err[0] and "--supply-pressure" in err[0] and not out.exists()


def test_report_on_a_gyro_run_says_what_it_re_renders(tmp_path, capsys):
    out = tmp_path / "g"
    assert run_cli(["gyro", "--duration", "1", "--t0", "0.5", "--out", out, "--quiet", "--no-rrd"]) == 0
    capsys.readouterr()
    assert run_cli(["report", out]) == 2
    err = capsys.readouterr().err
    assert "comet-sim gyro" in err and "KeyError" not in err


def test_the_model_cards_usage_snippet_runs_and_the_folder_has_its_licence():
    import re
    from pathlib import Path
    card = Path(__file__).resolve().parents[1] / "models" / "comet3"
    assert (card / "LICENSE").read_text() == (card.parents[1] / "LICENSE").read_text()
    code = re.search(r"## Usage\n\n```python\n(.*?)```", (card / "README.md").read_text(), re.S).group(1)
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd="/")
    assert p.returncode == 0, p.stderr

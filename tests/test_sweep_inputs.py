"""`comet-sim sweep`: the inputs that must be refused before anything runs (exit 2, one line
naming the field and its allowed range, no output directory), and a quiet interruption.

1. ``--timeout`` NaN, inf, huge, <= 0 (and the library's ``timeout=``);
2. a ``tls://`` scheduler without Dask's TLS settings (or with settings that cannot be loaded), a
   scheduler that does not speak Dask's protocol;
3. ``[random]`` ranges outside the key's own allowed range (an int key beyond int64 included);
4. ``--workers`` above 4 x os.cpu_count() (at least 4), for ``sweep`` and ``compare --suite heldout``;
5. ``--resume`` into a directory that holds another sweep (the same sweep still resumes);
6. SIGINT / SIGTERM to the process group of a Dask-backed sweep: the exit code and one line,
   no traceback of Dask, tornado, asyncio or the worker processes.

Nothing here simulates, except the two interrupted sweeps of 6 (about 5-8 s each).
"""
from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("distributed")

import dask  # noqa: E402

import comet_sim.experiments.sweep as sweep  # noqa: E402
from comet_sim import cli  # noqa: E402
from comet_sim.base.config import ConfigError  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SPEC = 'controllers = ["pid"]\n[base]\nduration = 1.0\n[grid]\npayload = [0.0, 100.0]\n'


def run_cli(argv) -> int:
    try:
        return cli.main([str(a) for a in argv])
    except SystemExit as e:
        return int(e.code or 0)


def one_line_error(capsys, *words: str) -> str:
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and err.endswith("\n"), err
    assert lines[0].startswith("comet-sim: error: ") and "Traceback" not in err, err
    for w in words:
        assert w in lines[0], (w, lines[0])
    return lines[0]


@pytest.fixture
def spec(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text(SPEC)
    return p


# ----------------------------------------------------------------------------- 1. --timeout

@pytest.mark.parametrize("value", ["nan", "inf", "-inf", "1e308", "3600.5", "0", "-1"])
def test_timeout_out_of_range_is_exit_2_nothing_written(value, spec, tmp_path, capsys):
    out = tmp_path / "o2"
    rc = run_cli(["sweep", spec, "--out", out, f"--timeout={value}", "--scheduler", "tcp://127.0.0.1:1"])
    assert rc == 2
    one_line_error(capsys, "timeout", "(0, 3600]")
    assert not out.exists()


def test_timeout_checked_by_the_library(tmp_path):
    for bad in (math.nan, math.inf, 1e308, 0.0, True):
        with pytest.raises(ConfigError, match=r"timeout.*\(0, 3600\]"):
            sweep.check_timeout(bad)
        with pytest.raises(ConfigError, match="timeout"):
            sweep.connect(scheduler="tcp://127.0.0.1:1", timeout=bad)
        with pytest.raises(ConfigError, match="timeout"):
            sweep.run_sweep(sweep.loads_toml(SPEC), tmp_path / "lib", scheduler="tcp://127.0.0.1:1", timeout=bad)
    assert not (tmp_path / "lib").exists()
    assert sweep.check_timeout(3600) == 3600.0 and sweep.check_timeout(0.5) == 0.5


# ----------------------------------------------------------------------------- 2. tls://

def test_tls_scheduler_without_tls_settings_is_exit_2(spec, tmp_path, capsys):
    out = tmp_path / "o2"
    with dask.config.set({"distributed.comm.tls.ca-file": None, "distributed.comm.tls.client.cert": None}):
        t0 = time.monotonic()
        rc = run_cli(["sweep", spec, "--out", out, "--scheduler", "tls://127.0.0.1:1", "--timeout", "1"])
    assert rc == 2 and time.monotonic() - t0 < 15
    one_line_error(capsys, "scheduler", "tls://127.0.0.1:1", "distributed.comm.tls", "none are set")
    assert not out.exists()


def test_tls_settings_that_cannot_be_loaded_are_exit_2(spec, tmp_path, capsys):
    out = tmp_path / "o2"
    missing = str(tmp_path / "no-such-ca.pem")
    with dask.config.set({"distributed.comm.tls.ca-file": missing, "distributed.comm.tls.client.cert": missing}):
        rc = run_cli(["sweep", spec, "--out", out, "--scheduler", "tls://127.0.0.1:1", "--timeout", "1"])
        with pytest.raises(ConfigError, match="scheduler.*could not be loaded"):
            sweep.connect(scheduler="tls://127.0.0.1:1", timeout=1)
    assert rc == 2
    one_line_error(capsys, "scheduler", "could not be loaded")
    assert not out.exists()


def test_a_scheduler_that_does_not_speak_dask_is_exit_2(spec, tmp_path, capsys):
    """A web server on the port: its answer read as Dask frame lengths (a MemoryError in Dask)."""
    import socket
    import threading
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen()
    port = srv.getsockname()[1]

    def serve():
        while True:
            try:
                c, _ = srv.accept()
            except OSError:
                return
            with c:
                c.sendall(b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\n\r\n" * 4)

    threading.Thread(target=serve, daemon=True).start()
    out = tmp_path / "o2"
    try:
        rc = run_cli(["sweep", spec, "--out", out, "--scheduler", f"tcp://127.0.0.1:{port}", "--timeout", "2"])
    finally:
        srv.close()
    assert rc == 2
    one_line_error(capsys, "scheduler", "cannot reach")
    assert not out.exists()


# ----------------------------------------------------------------------------- 3. [random] ranges

@pytest.mark.parametrize("kind,key,rng,words", [
    ("walk", "noslip_iterations", "[0, 1e300]", ["random.noslip_iterations", "[0, 100]"]),
    ("walk", "noslip_iterations", "[-1, 5]", ["random.noslip_iterations", "[0, 100]"]),
    ("walk", "noslip_iterations", "[0.5, 5]", ["random.noslip_iterations", "integer"]),
    ("walk", "friction", "[0.0, 1.0]", ["random.friction", "[0.05, 2]"]),
    ("walk", "payload", "[-1e308, 1e308]", ["random.payload", "[0, 600]"]),
    ("walk", "duration", "[0.0, 5.0]", ["random.duration", "[0.06, 7200]"]),
    ("walk", "dead_zone", "[0.0, 1.0]", ["random.dead_zone", "[0, 1)"]),
    ("gyro", "csv_stride", "[1, 1e300]", ["random.csv_stride", "int64"]),
])
def test_random_range_outside_the_keys_range_is_exit_2(kind, key, rng, words, tmp_path, capsys):
    p = tmp_path / "r.toml"
    p.write_text(f'kind = "{kind}"\n[base]\nduration = 1.0\n[random]\nn = 2\n{key} = {rng}\n'
                 if key != "duration" else f'kind = "{kind}"\n[random]\nn = 2\n{key} = {rng}\n')
    out = tmp_path / "o2"
    assert run_cli(["sweep", p, "--out", out, "--workers", "1"]) == 2
    one_line_error(capsys, *words)
    assert not out.exists()


def test_random_ranges_inside_the_keys_range_draw_in_range():
    spec = sweep.parse_spec({"random": {"n": 50, "seed": 3, "noslip_iterations": [0, 100],
                                        "friction": [0.05, 2.0]}})
    draws = sweep.random_draws(spec)
    assert all(isinstance(d["noslip_iterations"], int) and 0 <= d["noslip_iterations"] <= 100 for d in draws)
    assert all(0.05 <= d["friction"] <= 2.0 for d in draws)
    # the same draws as before the int64-safe form: integers(lo, hi + 1)
    import numpy as np
    rng = np.random.default_rng(3)
    ref = []
    for _ in range(50):
        ref.append(int(rng.integers(0, 101)))
        rng.uniform(0.05, 2.0)
    assert [d["noslip_iterations"] for d in draws] == ref
    # an int key up to int64's top: drawn as ints, without overflow
    big = sweep.parse_spec({"kind": "gyro", "random": {"n": 5, "csv_stride": [1, 2 ** 63 - 1]}})
    assert all(1 <= d["csv_stride"] <= 2 ** 63 - 1 for d in sweep.random_draws(big))
    # integral floats are accepted for an int key, as ints
    assert sweep.parse_spec({"random": {"n": 1, "noslip_iterations": [1.0, 3.0]}}).random == \
        {"noslip_iterations": (1, 3, True)}


# ----------------------------------------------------------------------------- 4. --workers

def test_workers_above_the_cap_is_exit_2(spec, tmp_path, capsys):
    cap = sweep.max_workers()
    assert cap == max(4, 4 * (os.cpu_count() or 1))
    out = tmp_path / "o2"
    t0 = time.monotonic()
    assert run_cli(["sweep", spec, "--out", out, "--workers", "100000"]) == 2
    assert time.monotonic() - t0 < 15
    one_line_error(capsys, "workers", "100000", f"1..{cap}", "4 x")
    assert not out.exists()
    assert run_cli(["sweep", spec, "--out", out, "--workers", cap + 1]) == 2
    one_line_error(capsys, "workers")
    assert run_cli(["sweep", spec, "--out", out, "--workers", "0"]) == 2
    one_line_error(capsys, "workers")
    assert not out.exists()
    with pytest.raises(ConfigError, match="workers"):
        sweep.connect(workers=100000)


def test_workers_cap_in_the_help(capsys):
    assert run_cli(["sweep", "--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    assert "4 x os.cpu_count()" in text and "at least 4" in text


def test_compare_heldout_workers_above_the_cap_is_exit_2(tmp_path, capsys):
    out = tmp_path / "o3"
    t0 = time.monotonic()
    assert run_cli(["compare", "--suite", "heldout", "--workers", "100000", "--out", out, "--quiet"]) == 2
    assert time.monotonic() - t0 < 30
    one_line_error(capsys, "workers", f"1..{sweep.max_workers()}")
    assert not out.exists()


# ----------------------------------------------------------------------------- 5. --resume

def _fake_sweep_dir(d: Path, spec_text: str, json_too: bool = True) -> list[dict]:
    """DIR as `comet-sim sweep` leaves it for ``spec_text`` (sweep.json, results.csv of every run),
    written from the library's own pieces (no simulation)."""
    spec = sweep.parse_spec(sweep.loads_toml(spec_text))
    scenarios = sweep.expand(spec)
    d.mkdir()
    if json_too:
        (d / sweep.SPEC_JSON).write_text(json.dumps(sweep.spec_doc(spec, scenarios), indent=2, sort_keys=True))
    sink = sweep.ResultsCSV(d / sweep.RESULTS, list(sweep.HEAD_COLUMNS) + ["payload"])
    for sc in scenarios:
        sink.append({"run_id": sweep.run_id(spec.kind, sc), "status": "ok", "error": None, "kind": spec.kind, **sc})
    sink.close()
    return scenarios


def _snapshot(d: Path) -> dict:
    return {p.name: p.read_bytes() for p in sorted(d.iterdir())}


OTHER = SPEC.replace("100.0]", "200.0]")


@pytest.mark.parametrize("json_too", [True, False])
def test_resume_into_another_sweep_is_exit_2_nothing_written(json_too, tmp_path, capsys):
    d = tmp_path / "sw"
    _fake_sweep_dir(d, SPEC, json_too)
    before = _snapshot(d)
    p = tmp_path / "other.toml"
    p.write_text(OTHER)
    # an unreachable scheduler: had the check not come first, the error would name it
    rc = run_cli(["sweep", p, "--out", d, "--resume", "--scheduler", "tcp://127.0.0.1:9", "--timeout", "1"])
    assert rc == 2
    one_line_error(capsys, "resume", "holds another sweep")
    assert _snapshot(d) == before


def test_resume_with_an_unreadable_sweep_json_is_exit_2(spec, tmp_path, capsys):
    d = tmp_path / "sw"
    _fake_sweep_dir(d, SPEC)
    (d / sweep.SPEC_JSON).write_text('{"kind": ')
    before = _snapshot(d)
    assert run_cli(["sweep", spec, "--out", d, "--resume", "--scheduler", "tcp://127.0.0.1:9"]) == 2
    one_line_error(capsys, "resume", "sweep.json")
    assert _snapshot(d) == before


@pytest.mark.parametrize("json_too", [True, False])
def test_the_same_sweep_still_resumes(json_too, tmp_path):
    d = tmp_path / "sw"
    scenarios = _fake_sweep_dir(d, SPEC, json_too)
    res = sweep.run_sweep(sweep.loads_toml(SPEC), d, resume=True, client=object(), summary=False)
    assert res.skipped == len(scenarios) == 2 and res.ran == 0
    assert json.loads((d / sweep.SPEC_JSON).read_text())["grid"]["payload"] == [0.0, 100.0]


# ----------------------------------------------------------------------------- 6. signals

SLOW = 'controllers = ["pid"]\nseeds = [0, 1, 2, 3]\n[base]\nduration = 60.0\n'


def _has_child(pid: int) -> bool:
    """Whether process ``pid`` has started a child (a Dask worker: the cluster is starting)."""
    try:
        return any((t / "children").read_text().strip() for t in Path(f"/proc/{pid}/task").iterdir())
    except OSError:
        return False


def _interrupted(tmp_path: Path, sig: int, ready: str) -> tuple[int, str]:
    """A Dask-backed sweep (2 workers) signalled like Ctrl-C or `timeout` do (its process group),
    once ``ready`` ("starting": a worker process exists, the cluster is starting; "running":
    results.csv exists, the runs go)."""
    spec = tmp_path / "slow.toml"
    spec.write_text(SLOW)
    out = tmp_path / f"ssw-{sig}"
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.Popen([sys.executable, "-m", "comet_sim.cli", "sweep", str(spec), "--out", str(out),
                             "--workers", "2", "--quiet"], cwd=tmp_path, env=env, start_new_session=True,
                            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    is_ready = (lambda: _has_child(proc.pid)) if ready == "starting" else (out / sweep.RESULTS).exists
    try:
        t0 = time.monotonic()
        while not is_ready() and proc.poll() is None and time.monotonic() - t0 < 60:
            time.sleep(0.01)
        assert proc.poll() is None, proc.stderr.read().decode(errors="replace")
        os.killpg(proc.pid, sig)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    return proc.returncode, err.decode(errors="replace")


@pytest.mark.parametrize("sig,ready,rc,name", [
    (signal.SIGTERM, "starting", 143, "SIGTERM"),      # while the embedded cluster starts
    (signal.SIGINT, "running", 130, "SIGINT"),         # while the runs go
])
def test_interrupted_dask_sweep_prints_one_line(sig, ready, rc, name, tmp_path):
    got, err = _interrupted(tmp_path, sig, ready)
    assert got == rc, err
    assert err == f"comet-sim: interrupted ({name})\n", err

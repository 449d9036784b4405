"""Watching a run: the live rerun stream (against a local gRPC sink on 127.0.0.1), MuJoCo's
viewer without a display, the offscreen video (skipped with a reason without a GL backend or
PyAV), and the richer recording (transform tree, valves, controller, events, run.rbl, _rad CSV)."""
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from comet_sim.cli import main
from comet_sim.output.recording import read_entity_rows

ENV = {**os.environ, "RERUN_ANALYTICS": "false"}
DURATION = "3"


def _rerun_bin():
    exe = Path(sys.executable).with_name("rerun")
    return str(exe) if exe.exists() else shutil.which("rerun")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_listening(port: int, proc, timeout: float = 20.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end and proc.poll() is None:
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.5):
                return True
        except OSError:
            time.sleep(0.2)
    return False


def _ticks(out: Path) -> int:
    return len((out / "timeseries.csv").read_text().splitlines()) - 1


@pytest.fixture(scope="module")
def live_run(tmp_path_factory):
    """A walk streamed with --connect to a headless rerun gRPC server on 127.0.0.1 that saves what
    it receives (``rerun --bind 127.0.0.1 --port P --save sink.rrd``)."""
    exe = _rerun_bin()
    if exe is None:
        pytest.skip("no rerun executable to host a local gRPC sink")
    tmp = tmp_path_factory.mktemp("live")
    port = _free_port()
    sink = tmp / "sink.rrd"
    proc = subprocess.Popen([exe, "--bind", "127.0.0.1", "--port", str(port), "--save", str(sink)],
                            env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)      # its own group: the SIGINT reaches the real binary
    try:
        if not _wait_listening(port, proc):
            pytest.skip(f"the installed rerun could not host a gRPC server on 127.0.0.1:{port}")
        out = tmp / "run"
        rc = main(["walk", "--duration", DURATION, "--connect", f"127.0.0.1:{port}", "--out", str(out), "--quiet"])
        time.sleep(1.0)
    finally:
        os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    return out, rc, sink


@pytest.mark.filterwarnings("ignore:RRD file has no footer")     # the sink was stopped by SIGINT
def test_connect_streams_to_a_local_grpc_sink_and_still_writes_run_rrd(live_run):
    out, rc, sink = live_run
    assert rc == 0
    n = _ticks(out)
    assert sink.is_file() and sink.stat().st_size > 0
    got = read_entity_rows(sink)
    # per tick during the run (n) plus the full columns at the end (n)
    assert got.get("/world/robot/chassis", 0) == 2 * n
    assert got.get("/world/robot/chassis/L1_hip/L1_thigh/L1_shank", 0) == 2 * n
    assert got.get("/joints/L1_thigh/pos_deg", 0) == 2 * n
    assert got.get("/valves/L1_thigh/opening", 0) == n
    assert "/world/terrain" in got and "/world" in got
    rrd = read_entity_rows(out / "run.rrd")
    assert rrd["/world/robot/chassis"] == n and rrd["/joints/L1_thigh/pos_deg"] == n


def test_recording_has_tree_valves_controller_events_and_blueprint(live_run):
    out, _, _ = live_run
    n = _ticks(out)
    rows = read_entity_rows(out / "run.rrd")
    for leg in ("L1", "R3"):
        for path in (f"chassis/{leg}_hip", f"chassis/{leg}_hip/{leg}_thigh", f"chassis/{leg}_hip/{leg}_thigh/{leg}_shank"):
            assert rows[f"/world/robot/{path}"] == n, path
    assert not any(k.startswith("/world/robot/L1_") for k in rows), "links must not be logged flat"
    for j in ("L1_shoulder", "R3_shank"):
        assert rows[f"/valves/{j}/opening"] == n and rows[f"/valves/{j}/flow_lpm"] == n
        assert rows[f"/controller/{j}/strongest_rule"] == n and rows[f"/controller/{j}/firing"] == n
    assert rows["/controller/theta_norm"] == n
    assert rows["/events"] >= 2                    # lift-offs of the first legs (3 s run)
    assert (out / "run.rbl").is_file()
    r = subprocess.run([_rerun_bin(), "rrd", "verify", str(out / "run.rrd"), str(out / "run.rbl")],
                       capture_output=True, text=True, env=ENV)
    assert r.returncode == 0, r.stderr


def test_view_coordinates_and_events_content(tmp_path):
    from rerun.chunk import RrdReader

    from comet_sim.output.recording import gait_events, write_walk_rrd
    from comet_sim.plants.comet3 import Comet3
    from comet_sim.sim.scenario import walk_config
    from comet_sim.sim.walk import run_walk
    cfg = walk_config({"faults": [{"kind": "valve_stuck", "joint": "L1_thigh", "value": 0.2, "time": 1.5}]},
                      duration=2.5)
    robot = Comet3(cfg.plant_config())
    res = run_walk(cfg, robot=robot)
    ev = gait_events(res)
    texts = [e[2] for e in ev]
    assert any("lift-off" in s for s in texts) and any(s.startswith("fault valve_stuck on L1_thigh") for s in texts)
    assert [e[0] for e in ev] == sorted(e[0] for e in ev)
    p = write_walk_rrd(tmp_path / "run.rrd", res, robot.m)
    world = [c for c in RrdReader(str(p)).stream() if str(c.entity_path) == "/world"]
    assert world and "ViewCoordinates" in str(world[0].to_record_batch().schema)


def test_relative_poses_compose_back_to_world():
    import mujoco

    from comet_sim.output.recording import _quat_mul, _rotate, relative_poses
    from comet_sim.plants.comet3 import Comet3
    r = Comet3()
    r.d.qpos[r.qadr] += np.linspace(-0.2, 0.2, 18)
    mujoco.mj_kinematics(r.m, r.d)
    pos, quat = relative_poses(r.m, r.d.xpos.copy(), r.d.xquat.copy())
    par = r.m.body_parentid
    for b in range(1, r.m.nbody):
        p = par[b]
        assert np.allclose(_rotate(r.d.xquat[p], pos[b]) + r.d.xpos[p], r.d.xpos[b])
        assert np.allclose(_quat_mul(r.d.xquat[p], quat[b]), r.d.xquat[b])


def test_connect_to_nothing_says_one_line_and_completes(tmp_path, capsys):
    port = _free_port()                 # nothing listens there
    out = tmp_path / "run"
    assert main(["walk", "--duration", "1", "--quiet", "--out", str(out), "--connect", f"127.0.0.1:{port}"]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"connect: nothing accepts connections at 127.0.0.1:{port}"), err
    assert (out / "run.rrd").is_file()


def test_grpc_url_forms():
    from comet_sim.output.liveview import grpc_url
    assert grpc_url("9876") == "rerun+http://127.0.0.1:9876/proxy"
    assert grpc_url("127.0.0.1:9000") == "rerun+http://127.0.0.1:9000/proxy"
    assert grpc_url("rerun+http://h:1/proxy") == "rerun+http://h:1/proxy"


def test_viewer_and_spawn_without_display_say_one_line_and_complete(tmp_path, monkeypatch, capsys):
    for v in ("DISPLAY", "WAYLAND_DISPLAY"):
        monkeypatch.delenv(v, raising=False)
    out = tmp_path / "run"
    assert main(["walk", "--duration", "1", "--viewer", "--no-rrd", "--quiet", "--out", str(out)]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("viewer: no display")
    assert json.loads((out / "metrics.json").read_text())["status"] == "ok"
    assert main(["walk", "--duration", "1", "--spawn", "--quiet", "--out", str(tmp_path / "s")]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("spawn: no display")
    assert (tmp_path / "s" / "run.rrd").is_file()


@pytest.fixture
def xvfb_display():
    """A virtual X display (Xvfb) for MuJoCo's viewer, or a skip where Xvfb is not installed."""
    exe = shutil.which("Xvfb")
    if exe is None:
        pytest.skip("Xvfb is not installed: MuJoCo's viewer needs a display (apt-get install xvfb)")
    n = next(i for i in range(90, 200) if not Path(f"/tmp/.X11-unix/X{i}").exists() and not Path(f"/tmp/.X{i}-lock").exists())
    proc = subprocess.Popen([exe, f":{n}", "-screen", "0", "1024x768x24", "-nolisten", "tcp"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    end = time.monotonic() + 10
    while not Path(f"/tmp/.X11-unix/X{n}").exists() and time.monotonic() < end and proc.poll() is None:
        time.sleep(0.1)
    if not Path(f"/tmp/.X11-unix/X{n}").exists():
        proc.kill()
        pytest.skip("Xvfb did not start")
    yield f":{n}"
    proc.terminate()
    proc.wait(timeout=10)


def test_viewer_opens_on_a_display_and_paces_the_run(xvfb_display, tmp_path):
    """``walk --viewer`` on a virtual display, in a child process (it holds the X connection): no
    'viewer:' line, and the run paced to real time, which only an open viewer does."""
    env = {**ENV, "DISPLAY": xvfb_display}
    env.pop("WAYLAND_DISPLAY", None)
    r = subprocess.run([sys.executable, "-m", "comet_sim", "walk", "--duration", "2", "--viewer", "--no-rrd",
                        "--quiet", "--out", str(tmp_path / "run")], env=env, capture_output=True, text=True,
                       timeout=120)
    if "viewer: MuJoCo's viewer could not open" in r.stderr:
        pytest.skip(f"MuJoCo's viewer could not open on Xvfb here: {r.stderr.strip()}")
    assert r.returncode == 0, r.stderr
    assert "viewer:" not in r.stderr, r.stderr
    wall = json.loads((tmp_path / "run" / "metrics.json").read_text())["wall"]["wall_time_s"]
    assert wall >= 1.5                 # 2 s simulated, paced to real time (unpaced: about 0.1 s)


def test_watch_options_are_checked_before_simulating(tmp_path, capsys):
    for extra in (["--spawn", "--connect", "1234"], ["--video", str(tmp_path / "v.avi")],
                  ["--video", str(tmp_path / "nodir" / "v.mp4")], ["--video-size", "641x480"],
                  ["--video-fps", "0"], ["--video-rrd", "--no-rrd"]):
        assert main(["walk", "--duration", "1", "--quiet", "--out", str(tmp_path / "r"), *extra]) == 2, extra
        assert not (tmp_path / "r" / "metrics.json").exists()


def test_video_without_backend_or_encoder_says_one_line_and_completes(tmp_path, monkeypatch, capsys):
    import comet_sim.output.video as video
    monkeypatch.delenv("MUJOCO_GL", raising=False)      # (an unknown MUJOCO_GL is bad input, exit 2)
    monkeypatch.setattr(video, "BACKENDS", ("no-such-backend",))   # the only backend tried fails to load
    mp4 = tmp_path / "v.mp4"
    if video.encoder_available() is None:
        assert main(["walk", "--duration", "1", "--quiet", "--no-rrd", "--out", str(tmp_path / "a"),
                     "--video", str(mp4)]) == 0
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("video: no OpenGL backend"), err
        assert not mp4.exists() and (tmp_path / "a" / "metrics.json").is_file()
        assert not [p for p in tmp_path.iterdir() if ".tmp-" in p.name]
    monkeypatch.setattr(video, "encoder_available", lambda: "PyAV is not installed (test)")
    assert main(["walk", "--duration", "1", "--quiet", "--out", str(tmp_path / "b"), "--video", str(mp4),
                 "--video-rrd"]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["video: PyAV is not installed (test); no video written"]
    assert (tmp_path / "b" / "run.rrd").is_file() and not mp4.exists()


def test_video_renders_the_run_and_embeds_it(tmp_path, capsys):
    av = pytest.importorskip("av", reason="PyAV (the video extra) is not installed")
    from comet_sim.output.video import frame_times
    mp4 = tmp_path / "walk.mp4"
    out = tmp_path / "run"
    assert main(["walk", "--duration", "2", "--quiet", "--out", str(out), "--video", str(mp4), "--video-rrd",
                 "--video-size", "320x240", "--video-fps", "15"]) == 0
    err = capsys.readouterr().err
    if not mp4.exists():
        assert "video: no OpenGL backend" in err, err
        pytest.skip(f"no GL backend for offscreen rendering here: {err.strip()}")
    t = np.loadtxt(out / "timeseries.csv", delimiter=",", skiprows=1, usecols=0)
    with av.open(str(mp4)) as c:
        s = c.streams.video[0]
        assert (s.width, s.height) == (320, 240) and s.average_rate == 15
        frames = [f.to_ndarray(format="rgb24") for f in c.decode(video=0)]
    assert len(frames) == len(frame_times(t, 15))
    assert frames[-1].std() > 5                       # a picture, not a blank frame
    assert read_entity_rows(out / "run.rrd")["/camera/video"] == 1 + len(frames)   # asset + one ref per frame
    assert not [p for p in out.iterdir() if p.name.startswith(".video-")]


def test_timeseries_angle_units_and_old_headers(tmp_path):
    from comet_sim.output.walk_report import read_timeseries, timeseries_columns
    cols = timeseries_columns()
    assert "L1_shoulder_ref_rad" in cols and "R3_shank_pos_rad" in cols and "L1_shoulder_u_frac" in cols
    assert not any(c.endswith(("_ref", "_pos")) for c in cols)
    old = [c.replace("_rad", "") for c in cols]
    p = tmp_path / "old.csv"
    p.write_text(",".join(old) + "\n" + ",".join(str(i) for i in range(len(old))) + "\n")
    ts = read_timeseries(p)
    assert ts["L1_shoulder_ref"][0] == ts["L1_shoulder_ref_rad"][0] == 1.0
    p.write_text(",".join(cols) + "\n" + ",".join(str(i) for i in range(len(cols))) + "\n")
    ts = read_timeseries(p)
    assert ts["L1_shoulder_pos"][0] == ts["L1_shoulder_pos_rad"][0] == 2.0

"""Watching a walk while it runs: a live rerun stream and MuJoCo's passive viewer.

Both are ``on_tick(k, t, robot, ctrl)`` observers of :func:`comet_sim.sim.walk.run_walk`,
called once per control period (never per physics step), and never change the
robot or the controller.

* :class:`LiveStream` (``--spawn``, ``--connect ADDR``): a rerun recording
  with the same recording id as ``run.rrd``, sent over gRPC. The static scene
  and the blueprint go out first; each tick sends the body tree's poses and a
  few scalars (roll, pitch, L1's joint angles), sent in batches of up to 25
  ticks or 0.2 s of wall time; at the end of the run the full
  columns of ``run.rrd`` follow (:func:`comet_sim.output.recording.log_walk`), so the
  viewer ends with the same data as the file. ``run.rrd`` is written as usual.
* :class:`PassiveViewer` (``--viewer``): ``mujoco.viewer.launch_passive``,
  synced each tick. Without a display (no ``$DISPLAY`` / ``$WAYLAND_DISPLAY``),
  or where the viewer cannot start, one line says so and the run goes on.
"""
from __future__ import annotations

import math
import os
import re
import sys
import time

import numpy as np

DISPLAY_VARS = ("DISPLAY", "WAYLAND_DISPLAY")


def has_display(env=None) -> bool:
    env = os.environ if env is None else env
    return any(env.get(v) for v in DISPLAY_VARS)


def grpc_url(addr: str) -> str:
    """A rerun gRPC proxy URL from ``PORT``, ``HOST:PORT`` or a full ``rerun+http://HOST:PORT/proxy``."""
    addr = addr.strip()
    if re.fullmatch(r"\d+", addr):
        return f"rerun+http://127.0.0.1:{addr}/proxy"
    if "://" in addr:
        return addr if addr.rstrip("/").endswith("/proxy") else addr.rstrip("/") + "/proxy"
    return f"rerun+http://{addr}/proxy"


def address_error(url: str) -> str | None:
    """Why ``url`` (a :func:`grpc_url`) is not an address that can be connected to: a port out of
    0-65535, no host, a malformed URL; None if it is one (whether anything answers there is
    :func:`unreachable`'s)."""
    from urllib.parse import urlsplit
    try:
        u = urlsplit(url)
        host, port = u.hostname, u.port
    except ValueError as e:
        return f"{url!r} is not an address ({e})"
    if not host:
        return f"{url!r} names no host"
    if port == 0:
        return f"{url!r}: port 0 is no port to connect to (1-65535)"
    if not re.fullmatch(r"[A-Za-z0-9_](?:[A-Za-z0-9_.-]*[A-Za-z0-9_])?|[0-9A-Fa-f:.]+", host):
        return f"{url!r}: {host!r} is not a host name or address"
    if ":" not in host and (len(host) > 253 or not all(0 < len(part) <= 63 for part in host.split("."))):
        return f"{url!r}: {host!r} is not a host name (each dot-separated label 1-63 characters, 253 in all)"
    return None


#: what an HTTP/2 client sends first: the connection preface and an empty SETTINGS frame
_H2_PREFACE = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n" + b"\x00\x00\x00\x04\x00\x00\x00\x00\x00"


def unreachable(url: str, timeout_s: float = 2.0) -> str | None:
    """None if a gRPC (HTTP/2) server answers at the URL's host and port, else why not.

    A TCP connection alone is not enough: a port that accepts it but never answers (another
    program, a firewall's black hole) would make rerun's stream wait for ever when it flushes at
    the end of the run. So the HTTP/2 preface is sent and the server's SETTINGS frame awaited
    (``timeout_s``), as a rerun viewer or ``rerun --serve-grpc`` sends at once. Over TLS
    (``rerun+https``) only the TCP connection is checked."""
    import socket
    from urllib.parse import urlsplit
    bad = address_error(url)
    if bad:
        return bad
    u = urlsplit(url)
    host, port = u.hostname, u.port or 9876
    try:
        sock = socket.create_connection((host, port), timeout=timeout_s)
    except OSError as e:
        return f"nothing accepts connections at {host}:{port} ({e.strerror or type(e).__name__})"
    except UnicodeError as e:             # a name the resolver cannot encode (IDNA)
        return f"{host!r} cannot be resolved ({e})"
    with sock:
        if u.scheme.endswith("https"):     # TLS first: a plain preface would not be answered; TCP is the check
            return None
        try:
            sock.sendall(_H2_PREFACE)
            head = sock.recv(9)
        except OSError as e:              # a timeout included
            head, why = b"", e.strerror or type(e).__name__
        else:
            why = "no reply" if not head else "not HTTP/2"
        if len(head) >= 4 and head[3] == 0x04:       # a SETTINGS frame: an HTTP/2 server
            return None
        return (f"{host}:{port} accepts connections but does not answer as a rerun viewer's gRPC server "
                f"({why} within {timeout_s:g} s)")


def _say(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


class LiveStream:
    """A rerun stream of the run as it goes: ``mode`` is ``"spawn"`` or a gRPC address (``--connect``)."""

    BATCH = 25          # ticks (1.5 s simulated) per send at most
    FLUSH_S = 0.2       # s of wall time between sends at most

    def __init__(self, m, mode: str, *, recording_id: str, joints=("L1_shoulder", "L1_thigh", "L1_shank")):
        import rerun as rr

        from comet_sim.output.recording import APP_ID, blueprint, body_paths, log_static_scene
        from comet_sim.base.constants import JOINT_NAMES
        self.m = m
        self.rec = rr.RecordingStream(APP_ID, recording_id=recording_id, send_properties=False)
        bp = blueprint()
        if mode == "spawn":
            self.rec.spawn(default_blueprint=bp)
            self.where = "a spawned rerun viewer"
        else:
            self.url = grpc_url(mode)
            self.rec.connect_grpc(self.url, default_blueprint=bp)
            self.where = self.url
        self._paths = body_paths(m)
        self._joints = [(j, JOINT_NAMES.index(j)) for j in joints]
        log_static_scene(self.rec, m)
        self.ticks = 0
        self._buf: list = []
        self._last = time.perf_counter()

    def on_tick(self, k, t, robot, ctrl) -> None:
        """Buffer the tick (body-tree poses, roll, pitch, L1's joints); send every ``BATCH`` ticks or
        ``FLUSH_S`` of wall time, whichever comes first (columns cost ~4x less than one log per tick)."""
        from comet_sim.output.recording import relative_poses
        pos, quat = relative_poses(self.m, robot.d.xpos, robot.d.xquat)
        rpy = robot.roll_pitch_yaw()
        qj = robot.joint_angles()
        self._buf.append((t, pos, quat, rpy[0], rpy[1], qj[[i for _, i in self._joints]]))
        self.ticks += 1
        if len(self._buf) >= self.BATCH or time.perf_counter() - self._last >= self.FLUSH_S:
            self._send()

    def _send(self) -> None:
        import rerun as rr

        from comet_sim.output.recording import _quat_xyzw
        if not self._buf:
            return
        t, pos, quat, roll, pitch, qj = (np.array(v) for v in zip(*self._buf))
        self._buf = []
        times = [rr.TimeColumn("sim_time", duration=t)]
        q = _quat_xyzw(quat)
        for b, path in self._paths.items():
            rr.send_columns(path, indexes=times, recording=self.rec,
                            columns=rr.Transform3D.columns(translation=pos[:, b], quaternion=q[:, b]))
        scal = lambda ent, a: rr.send_columns(ent, indexes=times, columns=rr.Scalars.columns(scalars=a),
                                              recording=self.rec)
        scal("body/roll_deg", np.rad2deg(roll))
        scal("body/pitch_deg", np.rad2deg(pitch))
        for c, (name, _) in enumerate(self._joints):
            scal(f"joints/{name}/pos_deg", np.rad2deg(qj[:, c]))
        self._last = time.perf_counter()

    def finish(self, res, timeout_s: float = 10.0) -> None:
        """Send what is buffered, then the run's full columns (as in run.rrd); flush and disconnect."""
        from comet_sim.output.recording import log_walk
        self._send()
        if res is not None:
            log_walk(self.rec, res, self.m)
        self.rec.flush(timeout_sec=timeout_s)
        self.rec.disconnect()


class PassiveViewer:
    """MuJoCo's passive viewer, synced once per control tick; ``None``-safe where it cannot open."""

    def __init__(self, m, d, *, realtime: bool = True):
        self.handle = None
        self.realtime = realtime
        if not has_display():
            _say("viewer: no display ($DISPLAY / $WAYLAND_DISPLAY unset); running headless "
                 "(watch with --connect/--spawn and 'rerun --web-viewer', or render --video)")
            return
        try:
            import mujoco.viewer
            self.handle = mujoco.viewer.launch_passive(m, d, show_left_ui=False, show_right_ui=False)
        except Exception as e:       # no GLFW, no GL context, a display that refuses: one line, go on
            _say(f"viewer: MuJoCo's viewer could not open ({' '.join(f'{type(e).__name__}: {e}'.split())[:200]}); "
                 "running headless")
            self.handle = None
            return
        self._t0 = time.perf_counter()
        self._sim0 = float(d.time)

    def on_tick(self, k, t, robot, ctrl) -> None:
        h = self.handle
        if h is None:
            return
        if not h.is_running():        # the user closed the window: the run goes on
            self.handle = None
            return
        h.sync()
        if self.realtime:
            ahead = (t - self._sim0) - (time.perf_counter() - self._t0)
            if ahead > 0:
                time.sleep(min(ahead, 0.1))

    def close(self) -> None:
        if self.handle is not None:
            try:
                self.handle.close()
            except Exception:
                pass
            self.handle = None


def open_live(m, spawn: bool, connect: str | None, recording_id: str, rrd: bool = True) -> LiveStream | None:
    """The live stream of ``--spawn`` / ``--connect``, or None (one line says why) where it cannot start.
    ``rrd``: whether the run writes run.rrd (the line says so, or that the run goes on without)."""
    if not spawn and not connect:
        return None
    after = "run.rrd is written" if rrd else "the run goes on without run.rrd (--no-rrd)"
    if spawn and not connect and not has_display():
        _say("spawn: no display ($DISPLAY / $WAYLAND_DISPLAY unset), no viewer spawned; stream to a viewer "
             f"elsewhere with --connect HOST:PORT (e.g. one started by 'rerun --web-viewer'); {after}")
        return None
    if connect:
        why = unreachable(grpc_url(connect))
        if why:
            _say(f"connect: {why}; no live view; {after}")
            return None
    try:
        return LiveStream(m, connect or "spawn", recording_id=recording_id)
    except Exception as e:          # no rerun executable to spawn, a malformed URL: one line, go on
        _say(f"live view: could not start ({' '.join(f'{type(e).__name__}: {e}'.split())[:200]}); {after}")
        return None


def observers(*objs):
    """One ``on_tick`` calling each of ``objs``' (None ones skipped), or None if there are none."""
    ticks = [o.on_tick for o in objs if o is not None]
    if not ticks:
        return None
    if len(ticks) == 1:
        return ticks[0]

    def on_tick(k, t, robot, ctrl):
        for f in ticks:
            f(k, t, robot, ctrl)
    return on_tick


__all__ = ["LiveStream", "PassiveViewer", "grpc_url", "has_display", "observers", "open_live"]

"""Offscreen video of a walking run (``--video FILE.mp4``).

After the run, the logged MuJoCo positions (``WalkResult.qpos``, one per
0.06 s control tick) are interpolated to the video's frame times
(``mj_differentiatePos`` / ``mj_integratePos``, so the free joint's
quaternion stays a rotation) and rendered with ``mujoco.Renderer`` from a
tracking camera that follows the chassis. Defaults: **640 x 480 pixels, 30
frames per second**, H.264 (libx264 through PyAV, yuv420p, CRF 23, no
B-frames) in an mp4; shadows and reflections are off (about 3-4x faster
with a software GL). The frame at video time 0 is the first tick.

Rendering runs in a child process (``python -m comet_sim.output.video``) because
MuJoCo picks its GL backend once, from ``MUJOCO_GL``, when it is imported:
the child tries ``$MUJOCO_GL`` if set, else EGL, then OSMesa. Without a
backend, or without PyAV (``pip install 'comet-sim[video]'``), one line says
so and no video is written; the run itself is unaffected.
"""
from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

WIDTH, HEIGHT, FPS = 640, 480, 30
BACKENDS = ("egl", "osmesa")
#: Tracking camera: distance [m], azimuth and elevation [deg] around the chassis.
CAMERA = {"distance": 6.0, "azimuth": 150.0, "elevation": -22.0}


def _say(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def encoder_available() -> str | None:
    """None if PyAV is importable, else the one-line reason."""
    if importlib.util.find_spec("av") is None:
        return "PyAV is not installed (pip install 'comet-sim[video]')"
    return None


def frame_times(t: np.ndarray, fps: float) -> np.ndarray:
    """Video frame times [s] from the first to the last logged tick, every 1/fps."""
    if len(t) == 0:
        return np.zeros(0)
    n = int(np.floor((t[-1] - t[0]) * fps + 1e-9)) + 1
    return t[0] + np.arange(n) / fps


def interpolate_qpos(m, t: np.ndarray, qpos: np.ndarray, tf: np.ndarray) -> np.ndarray:
    """qpos at the times ``tf``, interpolated on the joint manifold between the logged ticks."""
    import mujoco
    out = np.zeros((len(tf), m.nq))
    v = np.zeros(m.nv)
    k = np.clip(np.searchsorted(t, tf, side="right") - 1, 0, len(t) - 1)
    for i, (ki, ti) in enumerate(zip(k, tf)):
        if ki + 1 >= len(t):
            out[i] = qpos[ki]
            continue
        a = (ti - t[ki]) / (t[ki + 1] - t[ki])
        mujoco.mj_differentiatePos(m, v, 1.0, qpos[ki], qpos[ki + 1])
        q = qpos[ki].copy()
        mujoco.mj_integratePos(m, q, v, a)
        out[i] = q
    return out


def render_frames(m, qpos_frames: np.ndarray, width: int, height: int, body: str = "chassis"):
    """Yield RGB frames (height, width, 3) uint8 of each qpos, from a camera tracking ``body``."""
    import mujoco
    m.vis.global_.offwidth = max(int(m.vis.global_.offwidth), width)
    m.vis.global_.offheight = max(int(m.vis.global_.offheight), height)
    d = mujoco.MjData(m)
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_TRACKING
    cam.trackbodyid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, body)
    cam.distance, cam.azimuth, cam.elevation = CAMERA["distance"], CAMERA["azimuth"], CAMERA["elevation"]
    with mujoco.Renderer(m, height, width) as r:
        for q in qpos_frames:
            d.qpos[:] = q
            mujoco.mj_forward(m, d)
            r.update_scene(d, cam)
            r.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
            r.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
            yield r.render()


def encode(frames, path: str | Path, width: int, height: int, fps: int) -> int:
    """Encode RGB frames into an H.264 mp4 (MPEG-4 part 2 if libx264 is missing); returns the count."""
    import av
    codec = "libx264" if "libx264" in av.codecs_available else "mpeg4"
    n = 0
    with av.open(str(path), "w", format="mp4") as c:
        s = c.add_stream(codec, rate=fps)
        s.width, s.height, s.pix_fmt = width, height, "yuv420p"
        if codec == "libx264":
            s.options = {"crf": "23", "preset": "veryfast", "x264-params": "bframes=0"}
        for px in frames:
            for p in s.encode(av.VideoFrame.from_ndarray(np.ascontiguousarray(px), format="rgb24")):
                c.mux(p)
            n += 1
        for p in s.encode():
            c.mux(p)
    return n


def _child(work: str, out: str, width: int, height: int, fps: int) -> int:
    """The rendering process: model.mjb + qpos.npz in ``work`` -> ``out`` (mp4)."""
    import mujoco
    m = mujoco.MjModel.from_binary_path(str(Path(work) / "model.mjb"))
    z = np.load(Path(work) / "qpos.npz")
    t, qpos = z["t"], z["qpos"]
    tf = frame_times(t, fps)
    t0 = time.perf_counter()
    n = encode(render_frames(m, interpolate_qpos(m, t, qpos, tf), width, height), out, width, height, fps)
    print(json.dumps({"frames": n, "render_s": time.perf_counter() - t0,
                      "backend": os.environ.get("MUJOCO_GL", "")}))
    return 0


def render_video(m, t: np.ndarray, qpos: np.ndarray, path: str | Path, *, width: int = WIDTH,
                 height: int = HEIGHT, fps: int = FPS, timeout_s: float | None = None) -> dict | None:
    """Render ``qpos`` (n, nq) logged at ``t`` into the mp4 ``path`` (written atomically).

    Returns ``{"path", "frames", "fps", "width", "height", "bytes", "backend", "wall_s"}``, or
    None after one line on stderr saying why no video was written (no encoder, no GL backend).
    """
    import mujoco
    why = encoder_available()
    if why:
        _say(f"video: {why}; no video written")
        return None
    if width % 2 or height % 2 or width < 16 or height < 16:
        _say(f"video: {width}x{height} must be even and at least 16x16; no video written")
        return None
    if len(t) == 0:
        _say("video: the run has no ticks; no video written")
        return None
    path = Path(path)
    wall0 = time.perf_counter()
    env_gl = os.environ.get("MUJOCO_GL", "").strip().lower()
    backends = (env_gl,) if env_gl and env_gl not in ("glfw", "glx") else BACKENDS
    errors = []
    with tempfile.TemporaryDirectory(prefix="comet-video-") as work:
        mujoco.mj_saveModel(m, str(Path(work) / "model.mjb"), None)
        np.savez(Path(work) / "qpos.npz", t=np.asarray(t, float), qpos=np.asarray(qpos, float))
        tmp = path.with_name(f".{path.stem}.tmp-{os.getpid()}.mp4")
        for gl in backends:
            env = {**os.environ, "MUJOCO_GL": gl, "PYOPENGL_PLATFORM": gl}
            r = subprocess.run([sys.executable, "-m", "comet_sim.output.video", work, str(tmp), str(width), str(height),
                                str(fps)], env=env, capture_output=True, text=True, timeout=timeout_s)
            if r.returncode == 0:
                info = json.loads(r.stdout.strip().splitlines()[-1])
                os.replace(tmp, path)
                return {"path": str(path), "frames": info["frames"], "fps": fps, "width": width,
                        "height": height, "bytes": path.stat().st_size, "backend": gl,
                        "wall_s": time.perf_counter() - wall0}
            tmp.unlink(missing_ok=True)
            last = [ln for ln in (r.stderr or "").strip().splitlines() if ln.strip()]
            why = " ".join(last[-1].split()) if last else f"exit {r.returncode}"
            errors.append(f"{gl}: {why if len(why) <= 200 else why[:197] + '...'}")
    _say(f"video: no OpenGL backend for offscreen rendering ({'; '.join(errors)}); no video written "
         "(install EGL or OSMesa, see README 'Watching a run')")
    return None


def render_walk_video(m, res, path: str | Path, **kw) -> dict | None:
    """:func:`render_video` of a :class:`~comet_sim.sim.walk.WalkResult`."""
    return render_video(m, res.t, res.qpos, path, **kw)


if __name__ == "__main__":
    a = sys.argv[1:]
    sys.exit(_child(a[0], a[1], int(a[2]), int(a[3]), int(a[4])))

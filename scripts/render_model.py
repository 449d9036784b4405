#!/usr/bin/env python
"""Render COMET-III standing on flat ground to a PNG (the picture of models/comet3/README.md).

``python scripts/render_model.py [--out models/comet3/comet3.png] [--width 800]
[--height 500] [--azimuth -135] [--elevation -15] [--distance 5.5]`` loads
``models/comet3/scene.xml`` from the installed package, puts the robot in its
``stand`` keyframe and renders it offscreen with ``mujoco.Renderer`` through a
free camera looking at it from the front-left (the robot walks along +x, its
left legs are on +y). Only the default-visible geom groups are drawn: the
visual meshes (group 2), the cylinder tendons and the floor; the collision
geoms (group 3) and the sites (group 4) stay hidden.

Offscreen rendering needs a GL backend: set ``MUJOCO_GL=egl`` (GPU or Mesa
EGL) or ``MUJOCO_GL=osmesa`` (software; ``apt-get install libosmesa6``). If
MUJOCO_GL is unset, the script sets it to ``egl`` before importing mujoco.
"""
from __future__ import annotations

import argparse
import os
from pathlib import Path

DEFAULT_OUT = Path("models") / "comet3" / "comet3.png"


def parse_args(argv=None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT,
                    help=f"output PNG (default {DEFAULT_OUT})")
    ap.add_argument("--width", type=int, default=800, help="image width in pixels (default 800, max 1280)")
    ap.add_argument("--height", type=int, default=500, help="image height in pixels (default 500, max 720)")
    ap.add_argument("--azimuth", type=float, default=-135.0,
                    help="camera azimuth [deg]; -135 looks from the front-left (default -135)")
    ap.add_argument("--elevation", type=float, default=-15.0, help="camera elevation [deg] (default -15)")
    ap.add_argument("--distance", type=float, default=5.5, help="camera distance to the chassis [m] (default 5.5)")
    ap.add_argument("--keyframe", default="stand", help="keyframe to render (default stand)")
    return ap.parse_args(argv)


def render(a: argparse.Namespace):
    """The RGB image (height, width, 3) of the scene in keyframe ``a.keyframe``."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    import mujoco

    from comet_sim import models

    model = mujoco.MjModel.from_xml_path(str(models.path("comet3/scene.xml")))
    data = mujoco.MjData(model)
    key = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, a.keyframe)
    if key < 0:
        raise SystemExit(f"no keyframe named {a.keyframe!r} in comet3/scene.xml")
    mujoco.mj_resetDataKeyframe(model, data, key)
    mujoco.mj_forward(model, data)

    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    chassis = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "chassis")
    cam.lookat[:] = data.xpos[chassis] - [0.0, 0.0, 0.25]
    cam.distance = a.distance
    cam.azimuth = a.azimuth
    cam.elevation = a.elevation

    with mujoco.Renderer(model, height=a.height, width=a.width) as renderer:
        renderer.update_scene(data, camera=cam)
        return renderer.render()


def main(argv=None) -> int:
    a = parse_args(argv)
    pixels = render(a)
    from PIL import Image

    a.out.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(pixels).save(a.out, optimize=True)
    print(f"wrote {a.out} ({a.width}x{a.height}, {a.out.stat().st_size / 1024:.0f} kB)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

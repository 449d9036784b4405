#!/usr/bin/env python
"""Render COMET-III on each terrain type to a PNG (the README's terrain pictures).

``python scripts/render_terrain.py [--only slope,steps] [--outdir docs] [--width 960] [--height 540]``
walks the scenario of each terrain (the keys below, through ``walk_config``, the
default ``rafc`` controller) for its duration, then renders the final state
offscreen with ``mujoco.Renderer`` from a camera beside the robot. Writes
``docs/terrain-<kind>.png``. Offscreen rendering needs a GL backend
(``MUJOCO_GL=egl``, set if unset, or ``osmesa``).
"""
from __future__ import annotations

import argparse
import os
from pathlib import Path

#: kind -> (scenario keys, camera azimuth [deg], elevation [deg], distance [m])
SCENES = {
    "slope": (dict(terrain="slope", slope_deg=20.0, slope_blend_m=2.5, terrain_run_in=2.0, terrain_length=20.0,
                   duration=120.0), 100.0, -8.0, 9.0),
    "steps": (dict(terrain="steps", step_rise=0.10, step_run=1.0, terrain_length=6.0, duration=75.0),
              105.0, -6.0, 8.0),
    "rough": (dict(terrain="rough", terrain_amplitude=0.05, terrain_scale=0.5, duration=60.0), 120.0, -18.0, 8.0),
    "obstacles": (dict(terrain="obstacles", obstacle_height=0.08, duration=75.0), 120.0, -25.0, 8.5),
    "course": (dict(terrain="course", slope_deg=10.0, slope_blend_m=2.5, duration=150.0), 100.0, -10.0, 11.0),
}


def render(kind: str, width: int, height: int):
    """The RGB image of the robot at the end of the terrain's walk."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    import mujoco

    from comet_sim.plants.comet3 import Comet3
    from comet_sim.sim.scenario import walk_config
    from comet_sim.sim.walk import run_walk

    keys, az, el, dist = SCENES[kind]
    cfg = walk_config(keys)
    robot = Comet3(cfg.plant_config())
    res = run_walk(cfg, robot=robot)
    m, d = robot.m, robot.d
    floor = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "floor")
    m.geom_matid[floor] = -1                     # plain earth colour: the relief shows in the shading
    m.geom_rgba[floor] = (0.55, 0.5, 0.42, 1.0)
    for j, g in enumerate(range(m.body_geomadr[0], m.body_geomadr[0] + m.body_geomnum[0])):
        if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX:           # stairs and obstacles, alternate shades
            m.geom_rgba[g] = (0.38, 0.42, 0.5, 1.0) if j % 2 else (0.5, 0.54, 0.62, 1.0)
    m.vis.global_.offwidth, m.vis.global_.offheight = max(width, 640), max(height, 480)
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = d.xpos[robot.chassis_id] + [0.8, 0.0, -0.3]
    cam.distance, cam.azimuth, cam.elevation = dist, az, el
    with mujoco.Renderer(m, height=height, width=width) as r:
        r.update_scene(d, camera=cam)
        img = r.render()
    return img, res


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", default=None, help="comma-separated terrain kinds (default: all)")
    ap.add_argument("--outdir", type=Path, default=Path("docs"))
    ap.add_argument("--width", type=int, default=960)
    ap.add_argument("--height", type=int, default=540)
    a = ap.parse_args(argv)
    from PIL import Image
    kinds = a.only.split(",") if a.only else list(SCENES)
    for kind in kinds:
        img, res = render(kind, a.width, a.height)
        out = a.outdir / f"terrain-{kind}.png"
        Image.fromarray(img).save(out, optimize=True)
        print(f"wrote {out} ({res.status} after {res.t[-1] + 0.06:.0f} s, x = {res.xyz[-1, 0]:.2f} m)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Rerun recording of a walking run (``run.rrd``), saved headless on the timeline ``sim_time``.

Everything is sent as columns after the run (``rr.send_columns``), so
recording costs nothing per physics step and little per tick. Layout:

* ``world/robot/<body>``: Transform3D per tick (MuJoCo's wxyz quaternion
  converted to rerun's xyzw) and the body's visual meshes (static);
* ``world/terrain``: the floor (plane or heightfield mesh);
* ``world/feet/points`` and ``world/feet/forces``: foot contact points
  (green on the ground) and contact-force arrows;
* ``world/feet/paths``: the six foot paths; ``world/support``: the support
  polygon of the planned stance feet;
* ``joints/<joint>/{ref_deg,pos_deg,err_deg,u,u_hyd}``;
* ``body/{roll_deg,pitch_deg,yaw_deg}`` and ``stability/margin_m``.

A default blueprint shows the 3D view beside the time-series panels. Open it
with ``rerun run.rrd``.
"""
from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from .robot import JOINT_NAMES

FORCE_SCALE = 1.0 / 5000.0   # m of arrow per N


def blueprint() -> rrb.Blueprint:
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(origin="world", name="COMET-III"),
            rrb.Vertical(
                rrb.TimeSeriesView(origin="body", name="roll / pitch / yaw [deg]"),
                rrb.TimeSeriesView(origin="joints/L1_shoulder", name="L1 shoulder"),
                rrb.TimeSeriesView(origin="joints/L1_thigh", name="L1 thigh"),
                rrb.TimeSeriesView(origin="joints/L1_shank", name="L1 shank"),
                rrb.TimeSeriesView(origin="stability", name="stability margin [m]"),
            ),
            column_shares=[3, 2],
        ),
        rrb.TimePanel(state="collapsed"),
    )


def _quat_xyzw(q_wxyz: np.ndarray) -> np.ndarray:
    return np.concatenate([q_wxyz[..., 1:], q_wxyz[..., :1]], axis=-1)


def _mesh_in_body(m: mujoco.MjModel, g: int):
    mid = m.geom_dataid[g]
    v = m.mesh_vert[m.mesh_vertadr[mid]:m.mesh_vertadr[mid] + m.mesh_vertnum[mid]]
    f = m.mesh_face[m.mesh_faceadr[mid]:m.mesh_faceadr[mid] + m.mesh_facenum[mid]]
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, m.geom_quat[g])
    return v @ R.reshape(3, 3).T + m.geom_pos[g], f


def _log_static_scene(rec, m: mujoco.MjModel) -> None:
    for b in range(1, m.nbody):
        name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b)
        for g in range(m.body_geomadr[b], m.body_geomadr[b] + m.body_geomnum[b]):
            if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH:
                v, f = _mesh_in_body(m, g)
                rgba = (m.geom_rgba[g] * 255).astype(np.uint8) if m.geom_matid[g] < 0 else \
                    (m.mat_rgba[m.geom_matid[g]] * 255).astype(np.uint8)
                rec.log(f"world/robot/{name}/mesh_{g}",
                        rr.Mesh3D(vertex_positions=v, triangle_indices=f, albedo_factor=rgba), static=True)
            elif m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX and m.geom_group[g] == 2:
                rec.log(f"world/robot/{name}/box_{g}",
                        rr.Boxes3D(half_sizes=[m.geom_size[g]], centers=[m.geom_pos[g]],
                                   colors=[(m.geom_rgba[g] * 255).astype(np.uint8)]), static=True)
    floor = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "floor")
    if m.geom_type[floor] == mujoco.mjtGeom.mjGEOM_HFIELD:
        h = m.geom_dataid[floor]
        nr, nc = m.hfield_nrow[h], m.hfield_ncol[h]
        sx, sy, sz, _ = m.hfield_size[h]
        z = m.hfield_data[m.hfield_adr[h]:m.hfield_adr[h] + nr * nc].reshape(nr, nc) * sz + m.geom_pos[floor][2]
        X, Y = np.meshgrid(np.linspace(-sx, sx, nc), np.linspace(-sy, sy, nr))
        verts = np.column_stack([X.ravel(), Y.ravel(), z.ravel()])
        i = np.arange(nr * nc).reshape(nr, nc)
        a, b, c, d = i[:-1, :-1].ravel(), i[:-1, 1:].ravel(), i[1:, :-1].ravel(), i[1:, 1:].ravel()
        faces = np.concatenate([np.column_stack([a, b, d]), np.column_stack([a, d, c])])
        rec.log("world/terrain", rr.Mesh3D(vertex_positions=verts, triangle_indices=faces,
                                           albedo_factor=[90, 110, 130, 255]), static=True)
    else:
        rec.log("world/terrain", rr.Boxes3D(half_sizes=[[20, 20, 0.005]], centers=[[0, 0, -0.005]],
                                            colors=[[60, 80, 100]]), static=True)


def write_walk_rrd(path: str | Path, res, m: mujoco.MjModel, contact: np.ndarray) -> Path:
    """Write ``run.rrd`` for a :class:`~comet_sim.walk.WalkResult` (``contact`` (n, 6) planned stance)."""
    path = Path(path)
    seed = res.cfg.seed
    rec = rr.RecordingStream("comet-sim", recording_id=f"walk-{res.cfg.controller}-{seed}", send_properties=False)
    rec.save(str(path), default_blueprint=blueprint())
    _log_static_scene(rec, m)
    n = res.n
    if n == 0:
        rec.flush()
        return path
    times = [rr.TimeColumn("sim_time", duration=res.t)]
    # body poses from the logged positions (forward kinematics once per tick)
    d = mujoco.MjData(m)
    xpos, xquat = np.zeros((n, m.nbody, 3)), np.zeros((n, m.nbody, 4))
    for k in range(n):
        d.qpos[:] = res.qpos[k]
        mujoco.mj_kinematics(m, d)
        xpos[k], xquat[k] = d.xpos, d.xquat
    for b in range(1, m.nbody):
        name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b)
        rr.send_columns(f"world/robot/{name}", indexes=times,
                        columns=rr.Transform3D.columns(translation=xpos[:, b],
                                                       quaternion=_quat_xyzw(xquat[:, b])),
                        recording=rec)
    feet = res.feet.reshape(-1, 3)
    on = (res.foot_force > 50.0).reshape(-1)
    colors = np.where(on[:, None], [[40, 220, 60, 255]], [[220, 60, 40, 255]]).astype(np.uint8)
    rr.send_columns("world/feet/points", indexes=times,
                    columns=rr.Points3D.columns(positions=feet, colors=colors, radii=np.full(len(feet), 0.04))
                    .partition([6] * n), recording=rec)
    vec = np.zeros_like(feet)
    vec[:, 2] = res.foot_force.reshape(-1) * FORCE_SCALE
    rr.send_columns("world/feet/forces", indexes=times,
                    columns=rr.Arrows3D.columns(origins=feet, vectors=vec).partition([6] * n), recording=rec)
    rec.log("world/feet/paths", rr.LineStrips3D([res.feet[:, i] for i in range(6)],
                                                colors=[[250, 200, 50]] * 6, radii=0.01), static=True)
    # support polygon of the stance feet, one closed strip per tick (ordered by angle)
    strips = []
    for k in range(n):
        p = res.feet[k][contact[k]]
        if len(p) >= 2:
            c = p[:, :2].mean(0)
            p = p[np.argsort(np.arctan2(p[:, 1] - c[1], p[:, 0] - c[0]))]
            p = np.vstack([p, p[:1]])
        strips.append(p)
    rr.send_columns("world/support", indexes=times,
                    columns=rr.LineStrips3D.columns(strips=strips), recording=rec)
    for name, col in (("roll_deg", 0), ("pitch_deg", 1), ("yaw_deg", 2)):
        rr.send_columns(f"body/{name}", indexes=times,
                        columns=rr.Scalars.columns(scalars=np.rad2deg(res.rpy[:, col])), recording=rec)
    rr.send_columns("stability/margin_m", indexes=times,
                    columns=rr.Scalars.columns(scalars=res.margin), recording=rec)
    series = {"ref_deg": np.rad2deg(res.q_ref), "pos_deg": np.rad2deg(res.q),
              "err_deg": np.rad2deg(res.q - res.q_ref), "u": res.u, "u_hyd": res.u_hyd}
    for j, jn in enumerate(JOINT_NAMES):
        for s, a in series.items():
            rr.send_columns(f"joints/{jn}/{s}", indexes=times,
                            columns=rr.Scalars.columns(scalars=a[:, j]), recording=rec)
    rec.flush()
    rec.disconnect()
    return path


def read_joint_series(path: str | Path, entity: str = "/joints/L1_thigh/pos_deg") -> int:
    """Number of samples of one scalar entity in an .rrd (read back with rerun's own reader)."""
    from rerun.chunk import RrdReader
    reader = RrdReader(str(path))
    n = 0
    for chunk in reader.stream():
        if str(chunk.entity_path) == entity:
            n += chunk.num_rows
    return n

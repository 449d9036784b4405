"""Rerun recording of a walking run (``run.rrd``, blueprint ``run.rbl``), on the timeline ``sim_time``.

Everything is sent as columns after the run (``rr.send_columns``), so
recording costs nothing per physics step and little per tick (a live viewer,
:mod:`comet_sim.output.liveview`, gets the body poses per tick and the same columns
at the end). Layout:

* ``world``: ``ViewCoordinates`` RIGHT_HAND_Z_UP (MuJoCo's frame, metres);
* ``world/robot/chassis/<leg>_hip/<leg>_thigh/<leg>_shank``: the links as a
  transform tree (MuJoCo's body tree: the hip carries the shoulder joint),
  each a Transform3D per tick relative to its parent, with its visual meshes
  (static, in the body frame);
* ``world/terrain``: the floor (plane or heightfield mesh); ``world/terrain_boxes``: stairs and
  obstacles;
* ``world/feet/points`` and ``world/feet/forces``: foot contact points
  (green on the ground) and contact-force arrows;
* ``world/feet/paths``: the six foot paths; ``world/support``: the support
  polygon of the planned stance feet;
* ``joints/<joint>/{ref_deg,pos_deg,err_deg,u,u_hyd}``;
* ``valves/<joint>/opening`` (the dead-zoned command, -1..1) and
  ``valves/<joint>/flow_lpm`` (oil flow [L/min] from the actuator velocity:
  cap area when extending, rod annulus when retracting, displacement for the
  shoulder motors);
* ``controller/theta_norm`` (max over joints of RAFC's ``|theta|``) and
  ``controller/<joint>/{strongest_rule,firing}`` (the index ``i*7 + j`` of
  the rule that fires most, and its strength) where the controller has them;
* ``events``: gait events (lift-off and touch-down of the planned contact,
  faults, the outcome) as text log entries;
* ``body/{roll_deg,pitch_deg,yaw_deg}`` and ``stability/margin_m``;
* ``camera/video``: the tracking-camera video (``--video-rrd``), an
  AssetVideo with one frame reference per video frame.

A default blueprint shows the 3D view beside the time-series panels; it is
also saved beside the recording as ``run.rbl``. Open it with
``rerun run.rrd`` (or ``rerun --web-viewer run.rrd`` without a display).
"""
from __future__ import annotations

import sys
from pathlib import Path

import mujoco
import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from comet_sim.base.constants import CONTROL_PERIOD, JOINT_NAMES, JOINT_TYPE_INDEX
from comet_sim.base.nativeio import native_output_captured

APP_ID = "comet-sim"
FORCE_SCALE = 1.0 / 5000.0   # m of arrow per N
M3S_TO_LPM = 60_000.0        # m^3/s -> L/min
VIDEO_ENTITY = "camera/video"
BLUEPRINT_FILE = "run.rbl"


#: a joint's series in degrees and its valve commands (fractions of the valve range, -1..1), each
#: logged under ``joints/<joint>/`` and shown in views of their own unit
DEG_SERIES = ("ref_deg", "pos_deg", "err_deg")
COMMAND_SERIES = ("u", "u_hyd")


def blueprint(video: bool = False) -> rrb.Blueprint:
    """The default layout: the 3D view beside tabs of time series (and the video, if logged)."""
    left = rrb.Spatial3DView(origin="world", name="COMET-III")
    if video:
        left = rrb.Vertical(left, rrb.Spatial2DView(origin="camera", name="tracking camera"), row_shares=[3, 2])
    return rrb.Blueprint(
        rrb.Horizontal(
            left,
            rrb.Tabs(
                rrb.Vertical(
                    rrb.TimeSeriesView(origin="body", name="roll / pitch / yaw [deg]"),
                    *(rrb.TimeSeriesView(origin=f"joints/L1_{j}", contents=[f"$origin/{s}" for s in DEG_SERIES],
                                         name=f"L1 {j}: reference, position, error [deg]")
                      for j in ("shoulder", "thigh", "shank")),
                    rrb.TimeSeriesView(origin="stability", name="stability margin [m]"),
                    name="tracking",
                ),
                rrb.Vertical(
                    rrb.TimeSeriesView(origin="joints/L1_thigh", contents=[f"$origin/{s}" for s in COMMAND_SERIES],
                                       name="L1 thigh: valve command u, compensation u_hyd [fraction of the "
                                            "valve range, -1..1]"),
                    rrb.TimeSeriesView(origin="valves/L1_thigh", name="L1 thigh valve: opening, flow [L/min]"),
                    rrb.TimeSeriesView(origin="valves/L1_shank", name="L1 shank valve: opening, flow [L/min]"),
                    rrb.TimeSeriesView(origin="controller", contents=["$origin/theta_norm"],
                                       name="RAFC |theta| (max over joints)"),
                    rrb.TimeSeriesView(origin="controller/L1_thigh", name="L1 thigh: strongest rule, firing"),
                    name="valves / controller",
                ),
                rrb.TextLogView(origin="events", name="gait events"),
            ),
            column_shares=[3, 2],
        ),
        rrb.TimePanel(state="collapsed"),
    )


def save_blueprint(path: str | Path, video: bool = False) -> Path:
    """The default blueprint as an ``.rbl`` file (``rerun run.rrd run.rbl`` applies it)."""
    blueprint(video).save(APP_ID, str(path))
    return Path(path)


def _quat_xyzw(q_wxyz: np.ndarray) -> np.ndarray:
    return np.concatenate([q_wxyz[..., 1:], q_wxyz[..., :1]], axis=-1)


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of wxyz quaternions (broadcast over leading axes)."""
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw], -1)


def _rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """v rotated by the wxyz quaternion q."""
    w, u = q[..., :1], q[..., 1:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def body_paths(m: mujoco.MjModel) -> dict[int, str]:
    """Entity path of every body but the world: ``world/robot/chassis/L1_hip/L1_thigh/L1_shank``."""
    paths = {}
    for b in range(1, m.nbody):
        name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b)
        p = m.body_parentid[b]
        paths[b] = f"{paths[p] if p else 'world/robot'}/{name}"
    return paths


def relative_poses(m: mujoco.MjModel, xpos: np.ndarray, xquat: np.ndarray):
    """Each body's pose relative to its parent from world poses (..., nbody, 3|4); wxyz quaternions."""
    par = np.asarray(m.body_parentid)
    qp_inv = xquat[..., par, :] * np.array([1.0, -1.0, -1.0, -1.0])
    pos = _rotate(qp_inv, xpos - xpos[..., par, :])
    quat = _quat_mul(qp_inv, xquat)
    return pos, quat


def _mesh_in_body(m: mujoco.MjModel, g: int):
    mid = m.geom_dataid[g]
    v = m.mesh_vert[m.mesh_vertadr[mid]:m.mesh_vertadr[mid] + m.mesh_vertnum[mid]]
    f = m.mesh_face[m.mesh_faceadr[mid]:m.mesh_faceadr[mid] + m.mesh_facenum[mid]]
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, m.geom_quat[g])
    return v @ R.reshape(3, 3).T + m.geom_pos[g], f


def log_static_scene(rec, m: mujoco.MjModel) -> None:
    """Up axis, body meshes (in their body frames) and the terrain, all static."""
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    paths = body_paths(m)
    for b in range(1, m.nbody):
        for g in range(m.body_geomadr[b], m.body_geomadr[b] + m.body_geomnum[b]):
            if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH:
                v, f = _mesh_in_body(m, g)
                rgba = (m.geom_rgba[g] * 255).astype(np.uint8) if m.geom_matid[g] < 0 else \
                    (m.mat_rgba[m.geom_matid[g]] * 255).astype(np.uint8)
                rec.log(f"{paths[b]}/mesh_{g}",
                        rr.Mesh3D(vertex_positions=v, triangle_indices=f, albedo_factor=rgba), static=True)
            elif m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX and m.geom_group[g] == 2:
                rec.log(f"{paths[b]}/box_{g}",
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
    boxes = [g for g in range(m.body_geomadr[0], m.body_geomadr[0] + m.body_geomnum[0])
             if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX]          # stairs and obstacles
    if boxes:
        rec.log("world/terrain_boxes", rr.Boxes3D(half_sizes=m.geom_size[boxes], centers=m.geom_pos[boxes],
                                                  colors=[[140, 128, 102]] * len(boxes)), static=True)


_log_static_scene = log_static_scene      # the old private name


def log_body_poses(rec, m: mujoco.MjModel, times, xpos: np.ndarray, xquat: np.ndarray) -> None:
    """Transform3D columns of the body tree from world poses (n, nbody, 3|4) at ``times``."""
    pos, quat = relative_poses(m, xpos, xquat)
    for b, path in body_paths(m).items():
        rr.send_columns(path, indexes=times,
                        columns=rr.Transform3D.columns(translation=pos[:, b], quaternion=_quat_xyzw(quat[:, b])),
                        recording=rec)


def valve_flow(res) -> tuple[np.ndarray, np.ndarray | None]:
    """(opening, flow [L/min]) per tick and joint: the dead-zoned command and the oil flow from the
    actuator velocity (None if the run did not log it)."""
    from comet_sim.base.constants import JOINT_TYPES
    from comet_sim.hydraulics import dead_zone
    hyd = res.cfg.plant_config().hydraulics
    opening = dead_zone(res.u, hyd.dead_zone)
    vel = getattr(res, "act_vel", None)
    if vel is None:
        return opening, None
    cap = np.array([hyd.joint(JOINT_TYPES[i]).cap_area for i in JOINT_TYPE_INDEX])
    rod = np.array([hyd.joint(JOINT_TYPES[i]).rod_area for i in JOINT_TYPE_INDEX])
    return opening, np.where(vel >= 0, cap, rod) * vel * M3S_TO_LPM


def gait_events(res) -> list[tuple[float, str, str]]:
    """(t, level, text) of the run's events, sorted by time: lift-off and touch-down of the planned
    contact, faults, and the outcome if the run stopped early."""
    from comet_sim.base.constants import LEGS
    ev = []
    c = np.asarray(res.contact, bool)
    if len(c) > 1:
        for k, i in zip(*np.nonzero(c[:-1] != c[1:])):
            ev.append((float(res.t[k + 1]), "INFO",
                       f"{LEGS[i]} {'touch-down' if c[k + 1, i] else 'lift-off'}"))
    for f in res.fault_times:
        ev.append((float(f["t"]), "WARN", f"fault {f['kind']} on {f['joint']} (value {f['value']})"))
    if res.status != "ok" and res.n:
        ev.append((float(res.t[-1] + CONTROL_PERIOD), "ERROR", f"{res.status}: {res.cause}"))
    return sorted(ev, key=lambda e: e[0])


def log_walk(rec, res, m: mujoco.MjModel, contact: np.ndarray | None = None) -> None:
    """Log a run's per-tick columns to ``rec`` (the static scene is logged by :func:`log_static_scene`)."""
    n = res.n
    if n == 0:
        return
    contact = res.contact if contact is None else contact
    times = [rr.TimeColumn("sim_time", duration=res.t)]
    # body poses from the logged positions (forward kinematics once per tick)
    d = mujoco.MjData(m)
    xpos, xquat = np.zeros((n, m.nbody, 3)), np.zeros((n, m.nbody, 4))
    for k in range(n):
        d.qpos[:] = res.qpos[k]
        mujoco.mj_kinematics(m, d)
        xpos[k], xquat[k] = d.xpos, d.xquat
    log_body_poses(rec, m, times, xpos, xquat)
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
    scal = lambda ent, a: rr.send_columns(ent, indexes=times, columns=rr.Scalars.columns(scalars=a),
                                          recording=rec)
    for name, col in (("roll_deg", 0), ("pitch_deg", 1), ("yaw_deg", 2)):
        scal(f"body/{name}", np.rad2deg(res.rpy[:, col]))
    scal("stability/margin_m", res.margin)
    series = {"ref_deg": np.rad2deg(res.q_ref), "pos_deg": np.rad2deg(res.q),
              "err_deg": np.rad2deg(res.q - res.q_ref), "u": res.u, "u_hyd": res.u_hyd}
    opening, flow = valve_flow(res)
    rule, fire = getattr(res, "rule_top", None), getattr(res, "rule_top_xi", None)
    for j, jn in enumerate(JOINT_NAMES):
        for s, a in series.items():
            scal(f"joints/{jn}/{s}", a[:, j])
        scal(f"valves/{jn}/opening", opening[:, j])
        if flow is not None:
            scal(f"valves/{jn}/flow_lpm", flow[:, j])
        if rule is not None:
            scal(f"controller/{jn}/strongest_rule", rule[:, j].astype(float))
            scal(f"controller/{jn}/firing", fire[:, j])
    if rule is not None or np.any(res.theta_norm):
        scal("controller/theta_norm", res.theta_norm)
    ev = gait_events(res)
    if ev:
        rr.send_columns("events", indexes=[rr.TimeColumn("sim_time", duration=[e[0] for e in ev])],
                        columns=rr.TextLog.columns(level=[e[1] for e in ev], text=[e[2] for e in ev]),
                        recording=rec)


def log_video(rec, mp4: str | Path, t0: float = 0.0) -> int:
    """Embed an mp4 as ``camera/video`` (AssetVideo) with a frame reference per frame on ``sim_time``
    (frame time + ``t0``); returns the number of frames."""
    asset = rr.AssetVideo(path=str(mp4))
    rec.log(VIDEO_ENTITY, asset, static=True)
    ts_ns = np.asarray(asset.read_frame_timestamps_nanos())
    rr.send_columns(VIDEO_ENTITY, indexes=[rr.TimeColumn("sim_time", duration=ts_ns * 1e-9 + t0)],
                    columns=rr.VideoFrameReference.columns_nanos(ts_ns), recording=rec)
    return len(ts_ns)


def recording_id(cfg) -> str:
    """The rerun recording id of a run's WalkConfig (run.rrd and a live stream share it)."""
    return f"walk-{cfg.controller}-{cfg.seed}"


def write_walk_rrd(path: str | Path, res, m: mujoco.MjModel, contact: np.ndarray | None = None,
                   video: str | Path | None = None) -> Path:
    """Write ``run.rrd`` for a :class:`~comet_sim.sim.walk.WalkResult` (``contact`` (n, 6) planned stance,
    default ``res.contact``; ``video`` an mp4 of the run to embed as ``camera/video``)."""
    path = Path(path)
    failed: Exception | None = None
    rec = None
    with native_output_captured() as said:        # rerun's file writer logs its errors on fd 2
        try:
            rec = rr.RecordingStream(APP_ID, recording_id=recording_id(res.cfg), send_properties=False)
            rec.save(str(path), default_blueprint=blueprint(video is not None))
            log_static_scene(rec, m)
            log_walk(rec, res, m, contact)
            if video is not None:
                log_video(rec, video)
            rec.flush()
            rec.disconnect()
        except RuntimeError as e:                 # "File-writer thread shut down prematurely" (disk full, ...)
            failed = e
            if rec is not None:                   # closed here, so what it logs as it closes is captured too
                try:
                    rec.disconnect()
                except Exception:  # noqa: BLE001 - the error above is the one reported
                    pass
        finally:
            del rec
    if failed is not None:
        raise _rrd_error(path, failed)
    for line in said:                             # it worked: pass on what rerun warned of
        if line.strip():
            print(line, file=sys.stderr)
    return path


def _rrd_error(path: Path, e: Exception) -> OSError:
    """The :class:`~comet_sim.output.outdir.OutputError` of a run.rrd that rerun could not write
    (ENOSPC where the file system is full, else EIO), naming the file."""
    import errno
    import os

    from comet_sim.output.outdir import io_error
    try:
        full = os.statvfs(path.parent).f_bavail == 0
    except OSError:
        full = False
    code = errno.ENOSPC if full else errno.EIO
    why = f"{os.strerror(code)} (rerun: {' '.join(str(e).split())[:120]})"
    return io_error(OSError(code, why), path)


def read_entity_rows(path: str | Path) -> dict[str, int]:
    """Rows per entity path in an .rrd (read back with rerun's own reader)."""
    from rerun.chunk import RrdReader
    rows: dict[str, int] = {}
    for chunk in RrdReader(str(path)).stream():
        e = str(chunk.entity_path)
        rows[e] = rows.get(e, 0) + chunk.num_rows
    return rows


def read_joint_series(path: str | Path, entity: str = "/joints/L1_thigh/pos_deg") -> int:
    """Number of samples of one scalar entity in an .rrd (read back with rerun's own reader)."""
    return read_entity_rows(path).get(entity, 0)

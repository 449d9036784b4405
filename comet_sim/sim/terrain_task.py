"""The walk over shaped ground: footholds, posture and heading hold in the closed loop.

:class:`TerrainTask` is a :class:`~comet_sim.sim.tasks.WalkTask` whose
reference window is rebuilt each control tick from the precomputed gait:

1. **gait clock**: the gait's plan row advances one row per tick, except while
   a leg searches for ground (:class:`~comet_sim.gaits.foothold.FootholdTracker`
   ``holding``): the gait holds, so no other leg lifts off meanwhile;
2. **footholds** (``foothold``: ``blind`` or ``map``): each foot's height
   offset from the touch sensors, the stance feet's plane (blind) or the
   terrain's height map (map), the touch-down search; the swing lifts the
   foot with :func:`~comet_sim.gaits.gait.box_lift` (up and down over 35 % of
   the swing each, full ``step_height`` between) so it clears risers and
   obstacles over most of its travel;
3. **posture** (``posture``: ``plane`` or ``level``): a rigid correction of
   every stance foot (:func:`~comet_sim.gaits.posture.rigid_offsets`) drives
   the body to its standing height above the stance feet's plane and its
   attitude to that plane (``plane``) or to level from the IMU (``level``);
   the feet shift by the gravity projection of the centre of mass
   (:func:`~comet_sim.gaits.posture.gravity_shift`), i.e. the body moves
   up-slope, to keep the static margin; the loop's time constant is
   :func:`posture_time_constant` (1.5 s, one support phase for the tripod);
4. **heading hold** (``heading_hold``): the IMU yaw against the gait's
   planned heading, leaning against the cross-track offset dead-reckoned from
   the commanded speed and the IMU yaw (0.5 rad/m, at most 0.05 rad), drives
   :class:`~comet_sim.controllers.heading.HeadingHold`,
   whose yaw-rate correction turns the stance feet about the chassis centre
   (each swing returns its foot to the planned point). The sideways crab of the
   loaded feet, which neither the IMU nor leg odometry sees, is cancelled in the
   gait instead: with the hold on a straight walk the scenario fires the swing
   order's mirror image every other cycle (``mirror_every``, see
   :mod:`comet_sim.gaits.gait`);
5. **speed hold** (``speed_hold``): leg odometry integrates the body's travel along
   its x axis from the stance feet loaded at two successive ticks (their motion in the
   chassis frame, from the joint sensors, as on the real robot) against the commanded
   travel; while the body lags, every stance foot moves back by an extra
   ``speed_hold_kp`` x lag (at most ``speed_hold_max``), which lengthens the stance
   strokes, and each swing returns its foot to the planned point. It recovers the
   travel lost to the gait's holds and to tracking lag (on the walk's default 20 deg
   slope rafc's progress rises from 0.77 to 0.88), never slows the gait (a controller
   whose strokes overshoot keeps them), and cannot see the loaded feet sliding
   down-slope, which no joint sensor measures;
6. the feet targets go through the inverse kinematics (clipped to the joint
   ranges: on shaped ground a target may lie out of reach) to the sensor
   references.

With every feature off the window equals the precomputed one. The per-tick
logs (:meth:`result_log`) feed the terrain metrics of
:mod:`comet_sim.sim.metrics`.
"""
from __future__ import annotations

import math

import numpy as np

from comet_sim.controllers.heading import HeadingHold, rpy_from_quat, wrap_angle
from comet_sim.gaits import geometry as _geometry
from comet_sim.gaits.foothold import FootholdTracker, stance_plane_prediction
from comet_sim.gaits.gait import box_lift, smoothstep5
from comet_sim.gaits.ik import _ik_raw, legs_fk
from comet_sim.gaits.posture import fit_plane, gravity_shift, rigid_offsets
from comet_sim.sim.tasks import WalkTask

__all__ = ["TerrainTask", "resolve_modes", "needs_terrain_task", "CONTACT_N"]

CONTACT_N = 50.0            # N, a touch-sensor force that counts as ground contact
POSTURE_TAU = 1.5           # s, time constant of the posture loop (at least four stance feet)
SHIFT_TAU = 3.0             # s, time constant of the up-slope shift
SHIFT_MAX = 0.25            # m, largest up-slope shift of the feet
COM_HEIGHT = 0.63           # m, the centre of mass above the feet's plane when standing
STEP_DZ = 0.01              # m, largest height correction per tick
STEP_ANGLE = 0.005          # rad, largest attitude correction per tick
LIFT_RAMP = 0.35            # fraction of the swing spent lifting (and lowering) the foot
REACH_MARGIN = 0.05         # m, the posture keeps every foot this far inside its vertical reach
CROSS_TRACK_GAIN = 0.5      # rad/m, heading lean per metre of dead-reckoned cross-track offset
CROSS_TRACK_MAX = 0.05      # rad, the largest lean


def resolve_modes(cfg) -> tuple[str, str, bool]:
    """(foothold, posture, heading_hold) of a scenario: "auto" means blind footholds, the body
    on the stance feet's plane and heading hold on shaped terrain
    (:meth:`~comet_sim.sim.scenario.WalkConfig.terrain_adaptive`), all off on flat ground and
    on the benchmark's smooth field (whose runs stay as recorded)."""
    adaptive = cfg.terrain_adaptive()
    fh = ("blind" if adaptive else "none") if cfg.foothold == "auto" else cfg.foothold
    po = ("plane" if adaptive else "none") if cfg.posture == "auto" else cfg.posture
    return fh, po, cfg.heading_hold_on()


def needs_terrain_task(cfg) -> bool:
    """True when a scenario asks for any of the terrain task's features."""
    fh, po, hh = resolve_modes(cfg)
    return fh != "none" or po != "none" or hh or cfg.speed_hold_on()


def posture_time_constant(min_stance: int, t_swing: float) -> float:
    """The posture loop's time constant [s] for a gait whose stance has at least ``min_stance``
    feet and whose support phases last ``t_swing`` [s].

    With four or more stance feet the stance plane is a least-squares fit and :data:`POSTURE_TAU`
    follows it. With three (the tripod) it passes exactly through three touch-down heights, so it
    jumps at every support switch by the difference of the two tripods' height errors, and a
    1.5 s loop follows each jump: on the 20 deg slope the body rolled 1.75-2.04 deg RMS (rafc, mbc).
    There the loop averages over one support phase (``max(POSTURE_TAU, t_swing)``): 1.1-1.4 deg.
    """
    return POSTURE_TAU if min_stance >= 4 else max(POSTURE_TAU, t_swing)


def _ik_clipped(p6, g) -> np.ndarray:
    """Closed-form IK of (..., 6, 3) targets, joints clipped to their ranges (never raises)."""
    q = _ik_raw(g.hip, np.broadcast_to(g.yaw0, p6.shape[:-1]), p6, g)[0]
    return np.clip(q, g.lower, g.upper)


def _rot_z(xy, phi) -> np.ndarray:
    """Rotate points xy (..., 6, 2) by angles phi (6,) about the chassis origin."""
    c, s = np.cos(phi), np.sin(phi)
    return np.stack([c * xy[..., 0] - s * xy[..., 1], s * xy[..., 0] + c * xy[..., 1]], axis=-1)


class TerrainTask(WalkTask):
    """Footholds, posture and heading hold on top of the precomputed gait (see the module doc)."""

    def __init__(self, cfg, robot, ctrl):
        super().__init__(cfg, robot, ctrl)
        self.terrain = getattr(robot, "terrain", None)
        self.foothold, self.posture, self.heading_on = resolve_modes(cfg)
        pipe, plan = self.pipe, self.pipe.plan
        self.g = _geometry.leg_geometry()
        self.dt = float(robot.control_period)
        self.neutral = plan.neutral.copy()
        self.z_nom = self.neutral[:, 2]
        N = len(pipe.t)
        tau = np.zeros((N, 6))
        for i in range(6):
            iv = plan.swing_intervals(i)
            if len(iv):
                j = np.searchsorted(iv[:, 0], pipe.t, side="right") - 1
                jj = np.clip(j, 0, len(iv) - 1)
                inside = (j >= 0) & (pipe.t < iv[jj, 1])
                tau[:, i] = np.where(inside, (pipe.t - iv[jj, 0]) / (iv[jj, 1] - iv[jj, 0]), 0.0)
        self.swing = ~pipe.contact
        self.tau = tau
        if self.foothold != "none":          # over uneven ground the foot travels at full height
            self.lift = np.where(self.swing, self.gait.step_height * box_lift(tau, LIFT_RAMP), 0.0)
        else:
            self.lift = pipe.feet[..., 2] - self.z_nom
        self.yaw_plan = plan.body_pose(pipe.t)[2]
        self.posture_tau = posture_time_constant(int(pipe.contact.sum(axis=1).min()), float(plan.t_swing))
        self.vx = plan.body_velocity(pipe.t)[0]
        self.y_est = 0.0
        down, up = _reach()
        self.tracker = FootholdTracker("map" if self.foothold == "map" else "blind",
                                       reach_down=down - 0.01, reach_up=up - 0.01, contact_n=CONTACT_N)
        self.hold = HeadingHold(kp=cfg.heading_kp, ki=cfg.heading_ki, omega_max=cfg.heading_max_rate)
        self.yaw0 = float(robot.roll_pitch_yaw()[2])
        self.p = 0
        self.phi = np.zeros(6)
        self.phi_lo = np.zeros(6)
        self.was_swing = np.zeros(6, bool)
        self.shift = np.zeros(2)
        self.xy_cmd = self.neutral[:, :2].copy()
        self.q_now = pipe.joint[0].copy()
        self.speed_on = bool(cfg.speed_hold_on()) and float(self.gait.vx) != 0.0   # no travel to hold in place
        self.speed_kp, self.speed_max = float(cfg.speed_hold_kp), float(cfg.speed_hold_max)
        self.ex = np.zeros(6)               # stance feet's extra x offsets of the speed hold [m]
        self.ex_lo = np.zeros(6)
        self.x_cmd = 0.0                    # commanded travel [m]
        self.x_odo = 0.0                    # travel by leg odometry [m]
        self.fk_prev = np.zeros((6, 3))
        self.loaded_prev = np.zeros(6, bool)
        K = self.n_ticks
        self._vextra = np.zeros(K)
        self._lag = np.zeros(K)
        self._row = np.zeros(K, int)
        self._att_cmd = np.zeros((K, 2))
        self._att = np.zeros((K, 2))
        self._omega = np.zeros(K)
        self._hold = np.zeros(K, bool)
        self._shift = np.zeros((K, 2))
        self._offsets = np.zeros((K, 6))
        self._landings: list[dict] = []
        self._lost_at: dict[int, float] = {}

    # ------------------------------------------------------------------ hooks
    def before_step(self, k, t, robot, sensors):
        p, dt = self.p, self.dt
        swing, tau = self.swing[p], self.tau[p]
        roll, pitch, yaw = rpy_from_quat(sensors["quat"])
        q = _geometry.sensor_to_joint(np.asarray(sensors["y"], float).reshape(6, 3), self.g)
        fk = legs_fk(q, self.g)
        o_meas = fk[:, 2] - self.z_nom
        tr = self.tracker
        stance = tr.landed & ~tr.swinging
        if self.foothold == "map" and self.terrain is not None:
            o_pred = self._map_prediction(robot, p)
        else:
            o_pred = stance_plane_prediction(self.xy_cmd, tr.o, stance, self.neutral[:, :2] + self.shift)
        n_land = len(tr.landings)
        if self.foothold != "none":
            tr.update(swing, tau, sensors["foot_force"], o_meas, o_pred, dt)
        else:                                       # the gait's own heights: no search, no landing
            tr.swinging = swing.copy()
        lift_off = swing & ~self.was_swing
        for i, o_pr, o_got in tr.landings[n_land:]:
            self._landings.append(self._landing_truth(robot, k, t, i, o_pr, o_got, fk[i]))
        for i in np.flatnonzero(tr.lost):
            self._lost_at.setdefault(int(i), float(t))
        # posture: a rigid correction of every foot toward the body's reference pose
        if self.posture != "none":
            stance = tr.landed & ~tr.swinging
            pts = np.column_stack([self.xy_cmd, tr.o])
            a, b, c = fit_plane(pts, stance) if stance.sum() >= 3 else (0.0, 0.0, 0.0)
            gain = dt / self.posture_tau
            # the body's height: on the stance feet's plane, but never leaving a foot out of reach
            # (at a bend of the ground the middle feet sit far off the plane)
            o_all = np.where(tr.swinging & ~tr.landed, tr.o_td, tr.o)
            lo, hi = float(o_all.min()), float(o_all.max())
            err = a
            if lo < -(tr.reach_down - REACH_MARGIN):
                err = min(err, lo + (tr.reach_down - REACH_MARGIN))
            if hi > tr.reach_up - REACH_MARGIN:
                err = max(err, hi - (tr.reach_up - REACH_MARGIN))
            dh = float(np.clip(gain * err, -STEP_DZ, STEP_DZ))
            if self.posture == "plane":
                dpitch, droll = -gain * b, gain * c
            else:
                dpitch, droll = -gain * pitch, -gain * roll
            dpitch = float(np.clip(dpitch, -STEP_ANGLE, STEP_ANGLE))
            droll = float(np.clip(droll, -STEP_ANGLE, STEP_ANGLE))
            tr.rigid(rigid_offsets(self.xy_cmd, dh, droll, dpitch))
            target = np.clip(gravity_shift(roll, pitch, COM_HEIGHT), -SHIFT_MAX, SHIFT_MAX)
            self.shift = self.shift + (target - self.shift) * (dt / SHIFT_TAU)
        # heading hold: the stance feet turn about the chassis centre
        omega = 0.0
        if self.heading_on:
            # dead reckoning of the cross-track offset from the commanded speed and the IMU yaw;
            # the heading reference leans against it (at most CROSS_TRACK_MAX)
            rel = wrap_angle(yaw - self.yaw0 - self.yaw_plan[p])
            self.y_est += self.vx[p] * dt * math.sin(rel)
            lean = float(np.clip(-CROSS_TRACK_GAIN * self.y_est * np.sign(self.vx[p] or 1.0),
                                 -CROSS_TRACK_MAX, CROSS_TRACK_MAX))
            omega = self.hold.step(wrap_angle(rel - lean), dt)
        if self.speed_on:
            self._speed_hold(k, fk, sensors["foot_force"], swing, tau, lift_off)
        self.phi_lo = np.where(lift_off, self.phi, self.phi_lo)
        self.phi = np.where(swing, self.phi_lo * (1.0 - smoothstep5(tau)), self.phi + omega * dt)
        self.was_swing = swing.copy()
        # logs
        self._row[k] = p
        self._att[k] = (roll, pitch)
        self._att_cmd[k] = self._commanded_attitude(robot)
        self._omega[k] = omega
        self._hold[k] = tr.holding
        self._shift[k] = self.shift
        self._offsets[k] = tr.o

    def reference(self, k, t, robot, sensors):
        rows = np.minimum(self.p + np.arange(self.horizon + 1), len(self.pipe.t) - 1)
        feet = self.pipe.feet[rows].copy()
        feet[..., 0] += self.ex
        feet[..., :2] = _rot_z(feet[..., :2], -self.phi) + self.shift
        if self.foothold != "none":
            offs = self.tracker.window(self.swing[rows], self.tau[rows], self.dt)
        else:
            offs = np.broadcast_to(self.tracker.o, (len(rows), 6))
        feet[..., 2] = self.z_nom + offs + self.lift[rows]
        q = _ik_clipped(feet, self.g)
        self.q_now = q[0].reshape(18)
        self.xy_cmd = feet[0, :, :2].copy()
        return _geometry.joint_to_sensor(q, self.g).reshape(len(rows), 18)

    def joint_reference(self, k):
        return self.q_now

    def after_step(self, k, t, robot):
        if not self.tracker.holding:
            self.p = min(self.p + 1, len(self.pipe.t) - 1 - self.horizon)

    def contact_plan(self, n):
        return self.pipe.contact[self._row[:n]]

    # ------------------------------------------------------------------ helpers
    def _speed_hold(self, k, fk, foot_force, swing, tau, lift_off) -> None:
        """Leg odometry against the commanded travel; the stance feet's extra stroke (module doc, 5)."""
        tr, dt = self.tracker, self.dt
        loaded = (np.asarray(foot_force, float) > CONTACT_N) & ~tr.swinging
        both = loaded & self.loaded_prev
        if both.any():
            self.x_odo += float(np.mean(self.fk_prev[both, 0] - fk[both, 0]))
        self.fk_prev, self.loaded_prev = fk.copy(), loaded
        v = float(self.vx[min(k, len(self.vx) - 1)])        # the plan's speed at this time (not held)
        self.x_cmd += v * dt
        sign = 1.0 if v >= 0 else -1.0
        lag = sign * (self.x_cmd - self.x_odo)
        extra = 0.0 if tr.holding else float(np.clip(self.speed_kp * lag, 0.0, self.speed_max))
        self.ex_lo = np.where(lift_off, self.ex, self.ex_lo)
        self.ex = np.where(swing, self.ex_lo * (1.0 - smoothstep5(tau)), self.ex - sign * extra * dt)
        self._vextra[k] = extra
        self._lag[k] = lag

    def _commanded_attitude(self, robot) -> tuple[float, float]:
        """The attitude the posture asks for: the ground plane under the robot (plane) or level."""
        if self.posture != "plane" or self.terrain is None:
            return 0.0, 0.0
        x, y, _ = robot.d.xpos[robot.chassis_id]
        r, p, _ = self.terrain.ground_pose(x, y, robot.roll_pitch_yaw()[2])
        return r, p

    def _map_prediction(self, robot, p) -> np.ndarray:
        """Offsets of the map's ground under each foot's next planned touch-down point, seen from
        the body's pose (the map and the robot's place on it known, as for a perceptive robot)."""
        K = len(self.pipe.t)
        rows = np.minimum(p + np.arange(0, int(round(self.pipe.plan.t_swing / self.dt)) + 2), K - 1)
        sw = self.swing[rows]
        # first stance row after the current/next swing of each leg
        td = np.empty(6, int)
        for i in range(6):
            s = sw[:, i]
            start = np.argmax(s) if s.any() else 0
            after = np.flatnonzero(~s[start:])
            td[i] = rows[start + after[0]] if len(after) else rows[-1]
        xy = _rot_z(self.pipe.feet[td, np.arange(6), :2][None], -self.phi)[0] + self.shift
        R = robot.d.xmat[robot.chassis_id].reshape(3, 3)
        pos = robot.d.xpos[robot.chassis_id]
        pc = np.column_stack([xy, self.z_nom])
        pw = pos + pc @ R.T
        h = self.terrain.height(pw[:, 0], pw[:, 1]) + self.g.foot_radius
        ground = np.column_stack([pw[:, :2], h])
        zc = ((ground - pos) @ R)[:, 2]
        return zc - self.z_nom

    def _landing_truth(self, robot, k, t, i, o_pred, o_got, fk_i) -> dict:
        """A landing with the true ground under the foot, in the same chassis-frame offsets."""
        rec = {"t": float(t), "leg": int(i), "predicted": o_pred, "landed": o_got}
        if self.terrain is None:
            return rec
        R = robot.d.xmat[robot.chassis_id].reshape(3, 3)
        pos = robot.d.xpos[robot.chassis_id]
        fw = pos + R @ fk_i
        h = float(self.terrain.height(fw[0], fw[1])) + self.g.foot_radius
        truth = float((R.T @ (np.array([fw[0], fw[1], h]) - pos))[2]) - float(self.z_nom[i])
        rec.update(truth=truth, error=o_got - truth, prediction_error=o_pred - truth)
        return rec

    def result_log(self, n):
        return {"foothold": self.foothold, "posture": self.posture, "heading_hold": self.heading_on,
                "plan_row": self._row[:n].copy(), "attitude": self._att[:n].copy(),
                "attitude_cmd": self._att_cmd[:n].copy(), "yaw_rate_correction": self._omega[:n].copy(),
                "holding": self._hold[:n].copy(), "shift": self._shift[:n].copy(),
                "offsets": self._offsets[:n].copy(), "landings": list(self._landings),
                "speed_hold": self.speed_on, "speed_extra": self._vextra[:n].copy(),
                "travel_lag": self._lag[:n].copy(),
                "lost": {int(i): v for i, v in self._lost_at.items()}}


def _reach():
    from comet_sim.plants.terrain import leg_reach
    return leg_reach()

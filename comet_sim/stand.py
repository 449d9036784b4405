r"""Standing: a simple proportional hold through the valves, and the ``stand`` run.

The hold is the loop the hydraulics were calibrated under
(:mod:`comet_sim.hydraulics`): per joint :math:`u = dz^{-1}(K_p (r - y))`,
with :math:`K_p = K / v_{max}` in valve command per sensor unit and the
nominal dead zone pre-compensated by :func:`~comet_sim.hydraulics.dead_zone_inverse`.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from gaits.geometry import JOINT_TYPES

from . import hydraulics, signals
from .outdir import write_text_atomic
from .robot import JOINT_TYPE_INDEX, Comet3, PlantConfig


class HoldController:
    """Proportional sensor-space hold with dead-zone pre-compensation (all 18 joints)."""

    def __init__(self, robot: Comet3):
        hyd = robot.cfg.hydraulics
        self.kp = np.array([hyd.joint(jt).kp for jt in JOINT_TYPES])[JOINT_TYPE_INDEX]
        self.dead_zone = hyd.dead_zone

    def command(self, y: np.ndarray, r: np.ndarray) -> np.ndarray:
        return hydraulics.dead_zone_inverse(self.kp * (r - y), self.dead_zone)


def run_stand(duration: float, cfg: PlantConfig | None = None) -> dict:
    """Stand for ``duration`` s under the hold; returns metrics (SI units, degrees where named).

    A SIGINT, SIGTERM or SIGHUP finishes the current control period and stops
    (``interrupted: true``, the cause names the signal); the metrics cover the
    periods simulated.
    """
    robot = Comet3(cfg)
    hold = HoldController(robot)
    q_ref = robot.geom.stand_q.ravel()
    y_ref = robot.to_sensor(q_ref)
    n = int(round(duration / robot.control_period))
    z = np.zeros(n + 1)
    z[0] = robot.chassis_pos()[2]
    touched, cause = False, None
    lim_margin = np.inf
    lo = np.tile(robot.geom.lower, 6)
    hi = np.tile(robot.geom.upper, 6)
    max_force_frac = 0.0
    done = 0                              # periods simulated
    interrupted = None
    with signals.guard() as intr:
        for k in range(n):
            y = robot.sensors()["y"]
            robot.write_valves(hold.command(y, y_ref))
            robot.step_period()
            done = k + 1
            cause = robot.diverged()
            if cause:
                break
            z[k + 1] = robot.chassis_pos()[2]
            touched |= robot.chassis_touches_ground()
            q = robot.joint_angles()
            lim_margin = min(lim_margin, float(np.min(np.minimum(q - lo, hi - q))))
            f = robot.actuator_forces()
            fr = robot.m.actuator_forcerange[robot.act_id]
            max_force_frac = max(max_force_frac, float(np.max(np.where(f > 0, f / fr[:, 1], f / fr[:, 0]))))
            if intr.hit:
                interrupted = f"interrupted by {intr.name} at t={robot.time:.2f} s"
                break
    z = z[: done + 1]
    settled = z[min(len(z) - 1, int(round(1.0 / robot.control_period))):]
    rpy = robot.roll_pitch_yaw()
    fell = bool(touched or cause is not None)
    return {
        "sim_time_s": robot.time,
        "status": "fell" if fell else ("interrupted" if interrupted else "ok"),
        "fell": fell,
        "interrupted": interrupted is not None,
        "cause": cause or ("chassis touched the ground" if touched else None) or interrupted,
        "height_initial_m": float(z[0]),
        "height_final_m": float(z[-1]),
        "height_drift_m": float(np.max(settled) - np.min(settled)),
        "chassis_touched_ground": bool(touched),
        "min_joint_limit_margin_deg": float(np.rad2deg(lim_margin)) if np.isfinite(lim_margin) else None,
        "max_force_fraction_of_cap": max_force_frac,
        "roll_deg": float(np.rad2deg(rpy[0])),
        "pitch_deg": float(np.rad2deg(rpy[1])),
        "supply_pressure_mpa": robot.supply_pressure_mpa,
        "timestep_s": float(robot.m.opt.timestep),
    }


def write_metrics(metrics: dict, out: Path) -> None:
    """``out/metrics.json``, strict JSON, written atomically."""
    write_text_atomic(Path(out) / "metrics.json", json.dumps(metrics, indent=2, sort_keys=True, allow_nan=False) + "\n")

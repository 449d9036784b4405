r"""Standing: a simple proportional hold through the valves, and the ``stand`` run.

The hold is the loop the hydraulics were calibrated under
(:mod:`comet_sim.hydraulics`): per joint :math:`u = dz^{-1}(K_p (r - y))`,
with :math:`K_p = K / v_{max}` in valve command per sensor unit and the
nominal dead zone pre-compensated by :func:`~comet_sim.hydraulics.dead_zone_inverse`.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable

import numpy as np

from comet_sim.base.config import ConfigError, check_range, describe_range, field_range
from comet_sim.base.constants import CONTROL_PERIOD, JOINT_TYPES
from comet_sim.base.status import RunStatus

from comet_sim import hydraulics

import comet_sim.base.signals as signals
from comet_sim.output.jsonio import write_json
from comet_sim.base.constants import JOINT_TYPE_INDEX
from comet_sim.plants.config import PlantConfig

if TYPE_CHECKING:                 # imported where a robot is built: this module's settings load no MuJoCo
    from comet_sim.plants.comet3 import Comet3


@dataclass
class StandRun:
    """A stand run's own setting beside the plant: its duration, the one declaration of its range
    (``comet-sim stand --duration``, its ``--help`` and its error take it from here)."""

    duration: float = field(default=30.0, metadata=field_range(
        CONTROL_PERIOD, 3600.0, help="simulated time [s], at least one control period"))


def duration_field() -> dataclasses.Field:
    """:attr:`StandRun.duration`'s field: its ``default`` and its metadata's ``range`` and ``help``."""
    return {f.name: f for f in dataclasses.fields(StandRun)}["duration"]


def check_duration(value: Any, name: str = "duration") -> float:
    """``value`` as a stand duration [s]: ConfigError naming ``name`` and the allowed range
    (:attr:`StandRun.duration`'s) unless it is a finite number in that range (a TOML string,
    array, table or boolean included)."""
    rng = duration_field().metadata["range"]
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(name, f"expected a number of seconds in {describe_range(*rng)}, got {value!r}")
    return check_range(name, value, rng[0], rng[1], lo_open=rng[2], hi_open=rng[3])   # (a huge integer too)


class HoldController:
    """Proportional sensor-space hold with dead-zone pre-compensation (all 18 joints)."""

    def __init__(self, robot: Comet3):
        hyd = robot.cfg.hydraulics
        self.kp = np.array([hyd.joint(jt).kp for jt in JOINT_TYPES])[JOINT_TYPE_INDEX]
        self.dead_zone = hyd.dead_zone

    def command(self, y: np.ndarray, r: np.ndarray) -> np.ndarray:
        return hydraulics.dead_zone_inverse(self.kp * (r - y), self.dead_zone)


def _fall_limits() -> tuple[float, float]:
    """(fall_drop_m, fall_angle_deg): the defaults of a walking scenario, one definition."""
    import dataclasses

    from comet_sim.sim.scenario import WalkConfig
    f = {x.name: x.default for x in dataclasses.fields(WalkConfig)}
    return float(f["fall_drop_m"]), float(f["fall_angle_deg"])


def run_stand(duration: float, cfg: PlantConfig | None = None, trace: dict | None = None, *,
              stop: Callable[[], bool] | None = None, on_tick: Callable | None = None) -> dict:
    """Stand for ``duration`` s under the hold; returns metrics (SI units, degrees where named).

    ``trace``, if given, is filled with per-period arrays for the report: ``t`` [s],
    ``height_m``, ``roll_deg``, ``pitch_deg`` (the first entry is the initial state).

    A SIGINT, SIGTERM or SIGHUP finishes the current control period and stops
    (``interrupted: true``, the cause names the signal); the metrics cover the
    periods simulated. ``stop()``, if given, is polled once per period likewise;
    ``on_tick(k, t, robot, hold)`` is called after each period (it must not change the run).
    """
    from comet_sim.plants.comet3 import Comet3
    robot = Comet3(cfg)
    hold = HoldController(robot)
    q_ref = robot.geom.stand_q.ravel()
    y_ref = robot.to_sensor(q_ref)
    n = int(round(duration / robot.control_period))
    z = np.zeros(n + 1)
    z[0] = robot.chassis_pos()[2]
    att = np.zeros((n + 1, 2))
    att[0] = robot.roll_pitch_yaw()[:2]
    touched, cause, fall = False, None, None
    drop_lim, angle_lim = _fall_limits()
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
            if on_tick is not None:
                on_tick(k, robot.time, robot, hold)
            cause = robot.diverged()
            if cause:
                break
            z[k + 1] = robot.chassis_pos()[2]
            att[k + 1] = robot.roll_pitch_yaw()[:2]
            touched |= robot.chassis_touches_ground()
            drop = z[0] - z[k + 1]
            if drop > drop_lim:          # the same fall checks as a walk (WalkConfig's defaults)
                fall = (f"body sagged {drop:.2f} m below its standing height (limit {drop_lim:g} m) "
                        f"at t={robot.time:.2f} s")
            elif np.max(np.abs(att[k + 1])) > math.radians(angle_lim):
                which = "roll" if abs(att[k + 1, 0]) >= abs(att[k + 1, 1]) else "pitch"
                fall = (f"body {which} {math.degrees(np.max(np.abs(att[k + 1]))):.1f} deg beyond "
                        f"{angle_lim:g} deg at t={robot.time:.2f} s")
            q = robot.joint_angles()
            lim_margin = min(lim_margin, float(np.min(np.minimum(q - lo, hi - q))))
            f = robot.actuator_forces()
            fr = robot.m.actuator_forcerange[robot.act_id]
            max_force_frac = max(max_force_frac, float(np.max(np.where(f > 0, f / fr[:, 1], f / fr[:, 0]))))
            if fall is not None:
                break
            if intr.hit:
                interrupted = f"interrupted by {intr.name} at t={robot.time:.2f} s"
                break
            if stop is not None and stop():
                interrupted = f"stopped at t={robot.time:.2f} s"
                break
    z = z[: done + 1]
    if trace is not None:
        trace.update(t=np.arange(len(z)) * robot.control_period, height_m=z.copy(),
                     roll_deg=np.rad2deg(att[: len(z), 0]), pitch_deg=np.rad2deg(att[: len(z), 1]))
    settled = z[min(len(z) - 1, int(round(1.0 / robot.control_period))):]
    rpy = robot.roll_pitch_yaw()
    fell = bool(touched or cause is not None or fall is not None)
    return {
        "sim_time_s": robot.time,
        "status": RunStatus.of(fell=fell, interrupted=interrupted is not None).value,
        "fell": fell,
        "interrupted": interrupted is not None,
        "cause": cause or fall or ("chassis touched the ground" if touched else None) or interrupted,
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
    """``out/metrics.json``, strict JSON, written atomically (:func:`comet_sim.output.jsonio.write_json`)."""
    write_json(Path(out) / "metrics.json", metrics)


#: units and meanings of the stand metrics, for the report
_STAND_ROWS = (
    ("status", "", "ok, fell or interrupted"),
    ("sim_time_s", "s", "simulated time"),
    ("height_initial_m", "m", "chassis height at the start (standing keyframe)"),
    ("height_final_m", "m", "chassis height at the end"),
    ("height_drift_m", "m", "peak-to-peak chassis height after the first second"),
    ("chassis_touched_ground", "", "the chassis touched the ground at any time"),
    ("min_joint_limit_margin_deg", "deg", "smallest distance of any joint to its limit"),
    ("max_force_fraction_of_cap", "", "largest actuator force over its cap"),
    ("roll_deg", "deg", "body roll at the end"),
    ("pitch_deg", "deg", "body pitch at the end"),
    ("supply_pressure_mpa", "MPa", "hydraulic supply pressure"),
    ("timestep_s", "s", "physics timestep"),
    ("cause", "", "why the run stopped early (n/a: it did not)"),
)


def write_report(metrics: dict, out: Path, trace: dict | None = None, wall_time_s: float | None = None) -> Path:
    """``out/report.html``: the stand metrics as a table (units, meanings), the standing targets
    marked met or missed, and (with ``trace``) chassis height, roll and pitch over time."""
    import html as _html

    from comet_sim.output.htmlreport import LEGEND_OUTSIDE, fig_to_img_tag, format_value, targets_table, write_page
    e = _html.escape
    rows = "".join(f"<tr><th>{e(k)}</th><td class=\"num\">{e(format_value(metrics.get(k), 5))}</td>"
                   f"<td>{e(u)}</td><td>{e(d)}</td></tr>" for k, u, d in _STAND_ROWS if k in metrics)
    table = f"<table><tr><th>metric</th><th>value</th><th>unit</th><th>meaning</th></tr>{rows}</table>"
    checks = targets_table([
        ("does not fall", metrics["status"], not metrics["fell"]),
        ("height drift < 10 mm", f"{metrics['height_drift_m'] * 1000:.2f} mm", metrics["height_drift_m"] < 0.01),
        ("joint limit margin > 1 deg", "n/a" if metrics.get("min_joint_limit_margin_deg") is None else
         f"{metrics['min_joint_limit_margin_deg']:.1f} deg",
         None if metrics.get("min_joint_limit_margin_deg") is None else metrics["min_joint_limit_margin_deg"] > 1.0),
        ("chassis clear of the ground", "touched" if metrics["chassis_touched_ground"] else "clear",
         not metrics["chassis_touched_ground"]),
    ])
    sections = [("Outcome and targets", checks), ("Metrics", table)]
    if trace is not None and len(trace.get("t", ())):
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        fig, (a, b) = plt.subplots(2, 1, figsize=(9, 4.5), sharex=True)
        a.plot(trace["t"], 1000 * (trace["height_m"] - trace["height_m"][0]), label="chassis height")
        a.set_ylabel("height change [mm]")
        b.plot(trace["t"], trace["roll_deg"], label="roll")
        b.plot(trace["t"], trace["pitch_deg"], label="pitch")
        b.set_ylabel("roll, pitch [deg]")
        b.set_xlabel("time [s]")
        for ax in (a, b):
            ax.grid(alpha=.3)
            ax.legend(**LEGEND_OUTSIDE)
        a.set_title("Standing under the proportional hold")
        fig.tight_layout()
        sections.append(("Height and attitude over time", fig_to_img_tag(fig, alt="standing")))
        plt.close(fig)
    header = {"scenario": f"stand {metrics['sim_time_s']:.1f} s, supply {metrics['supply_pressure_mpa']:g} MPa, "
                          f"timestep {metrics['timestep_s']:g} s"}
    if wall_time_s is not None:
        header["wall time"] = f"{wall_time_s:.1f} s"
    return write_page(Path(out) / "report.html", "COMET-III standing", sections, header=header)

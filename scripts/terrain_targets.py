#!/usr/bin/env python3
"""Measure the shaped-terrain targets (slopes, stairs, rough ground, obstacles, heading hold).

Slow (several CPU minutes; not part of the test suite). Each scenario runs with
``rafc`` and the other controllers listed, through the public configuration
(``walk_config``), and its metrics are checked against the targets:

* slope up and down, 10 and 20 deg, blind: no fall; progress >= 80 % of the
  commanded travel; body attitude error <= 2 deg RMS. The ramp's rounded foot
  (4 m, the default) begins 0.2 m ahead of the front feet; the runs last
  150 s, most of it with some feet on the rounded foot (its last 60 s are on the
  straight ramp only for a robot that keeps up with the command);
* the walk's defaults for a slope (``--terrain slope --slope-deg D``: 60 s, the 4 m rounded
  foot after a 2 m run-in), every controller: the same checks over the run;
* the same ramps walked for 300 s (60 m long), every controller: the robot is wholly past
  the rounded foot for the last 60 s, whose progress is checked (the "60 s on the slope");
* slope 30 deg (the same ramp; 4 m is about the least rounding that keeps the
  feet in reach), 150 s: walks, or the numbers show what stops it;
* stairs, 10 cm rise and 1 m run, up and down, 90 s: no fall;
* rough ground +-5 cm at 0.5 m scale, blind, 60 s: no fall; roll/pitch peak
  <= 4 deg; the touch-down height error <= 1 cm at the median;
* obstacles 8 cm high, 90 s: no fall;
* straight flat walk with heading hold, 10 min, every controller: yaw drift
  <= 1 deg per minute, lateral drift <= 0.3 m (and the same walk with the hold
  off, for comparison). Ten minutes of walking are chaotic, so the walk is also
  run ``--heading-runs`` - 1 more times (default 6 runs in all), run i with the first
  shoulder pot's reading raised by i x 1e-9 rad at tick 3, and the targets are
  checked on every run as well;
* "robust" rows, the terrain scenarios' controllers: rough ground and obstacles on the
  terrain seeds :data:`ROBUST_SEEDS`, and the default 20 deg slope walk up and down with
  :data:`ROBUST_VARIANTS` (payload, speed, friction, supply pressure), each against the same
  targets as its recorded row;
* the swing profiles, 60 s flat walk, every controller: joint tracking with the
  cycloid and the trapezoidal swing (the trapezoid is the default only if it
  improves every controller).

    python scripts/terrain_targets.py                     # everything, writes docs/terrain_targets.json
    python scripts/terrain_targets.py --only slope,rough  # a subset (names start with these)
    python scripts/terrain_targets.py --only robust --merge   # the robust rows, into the record
    python scripts/terrain_targets.py --out FILE.json --controllers rafc,pid
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

from comet_sim.output.jsonio import write_json
from comet_sim.sim.metrics import compute_metrics
from comet_sim.sim.scenario import walk_config
from comet_sim.sim.walk import perturbed_readings, run_walk
from comet_sim.base.constants import CONTROL_PERIOD

ROOT = Path(__file__).resolve().parents[1]
SLOPE = dict(terrain="slope", slope_blend_m=4.0, terrain_run_in=2.0, terrain_length=20.0, duration=150.0)
#: the same ramp walked for 300 s: the robot (3.9 m long) is wholly past the rounded foot for the
#: last 60 s even at 0.6 of the commanded speed, so that minute is the issue's "60 s on the slope"
RAMP = dict(SLOPE, terrain_length=60.0, duration=300.0)
#: terrain seeds and scenario variants of the "robust" rows (the recorded rows use seed 0 and the defaults)
ROBUST_SEEDS = (1, 2, 3)
ROBUST_VARIANTS = (("payload 200 kg", dict(payload=200.0)), ("0.05 m/s", dict(speed=0.05)),
                   ("0.1 m/s", dict(speed=0.1)), ("friction 0.6", dict(friction=0.6)),
                   ("12 MPa", dict(supply_pressure=12.0)))
#: the heading-hold walk's targets: yaw drift [deg/min] and lateral drift [m], at most
YAW_DRIFT_MAX, LATERAL_DRIFT_MAX = 1.0, 0.3


def scenarios(ctrls: list[str], all_ctrls: list[str]) -> list[tuple[str, str, dict, str]]:
    """(name, controller, keys, kind of check)."""
    out = []
    for c in all_ctrls:
        for deg in (10.0, 20.0):
            for d in ("up", "down"):
                out.append((f"default slope {deg:g} deg {d}, 60 s", c,
                            dict(terrain="slope", slope_deg=deg, terrain_direction=d), "slope60"))
                out.append((f"ramp {deg:g} deg {d}, 300 s", c, dict(RAMP, slope_deg=deg, terrain_direction=d),
                            "ramp"))
    for c in ctrls:
        for deg in (10.0, 20.0):
            for d in ("up", "down"):
                out.append((f"slope {deg:g} deg {d}", c, dict(SLOPE, slope_deg=deg, terrain_direction=d), "slope"))
        out.append(("slope 30 deg up", c, dict(SLOPE, slope_deg=30.0), "slope30"))
        for d in ("up", "down"):
            out.append((f"stairs 10 cm {d}", c, dict(terrain="steps", step_rise=0.10, step_run=1.0,
                                                     terrain_length=6.0, terrain_direction=d, duration=90.0),
                        "nofall"))
        out.append(("rough 5 cm 0.5 m", c, dict(terrain="rough", terrain_amplitude=0.05, terrain_scale=0.5,
                                                duration=60.0), "rough"))
        out.append(("obstacles 8 cm", c, dict(terrain="obstacles", obstacle_height=0.08, duration=90.0),
                    "nofall"))
    # the same targets over the class, not one example: other terrain seeds, and the default
    # 20 deg slope walk under other payloads, speeds, friction and pressure
    for c in ctrls:
        for seed in ROBUST_SEEDS:
            out.append((f"robust rough 5 cm 0.5 m, seed {seed}", c,
                        dict(terrain="rough", terrain_amplitude=0.05, terrain_scale=0.5, duration=60.0, seed=seed),
                        "rough"))
            out.append((f"robust obstacles 8 cm, seed {seed}", c,
                        dict(terrain="obstacles", obstacle_height=0.08, duration=90.0, seed=seed), "nofall"))
        for d in ("up", "down"):
            for label, extra in ROBUST_VARIANTS:
                out.append((f"robust default slope 20 deg {d}, {label}", c,
                            dict(extra, terrain="slope", slope_deg=20.0, terrain_direction=d), "slope60"))
    for c in all_ctrls:
        for prof in ("cycloid", "trapezoid"):
            out.append((f"swing {prof} flat 60 s", c, dict(swing_profile=prof, duration=60.0), "info"))
    for c in all_ctrls:
        for hh in ("on", "off"):
            out.append((f"heading hold {hh} 10 min", c, dict(heading_hold=hh, duration=600.0),
                        "heading" if hh == "on" else "info"))
    return out


def last_minute_progress(res) -> float | None:
    """Progress along the course over the run's last 60 s, over the commanded travel then."""
    from comet_sim.gaits.gait import GaitPlan
    t = res.t
    if res.n < 2 or t[-1] - t[0] < 60.0:
        return None
    i0 = int(np.searchsorted(t, t[-1] - 60.0))
    yaw0 = res.rpy[0, 2]
    d = res.xyz[-1] - res.xyz[i0]
    along = d[0] * math.cos(yaw0) + d[1] * math.sin(yaw0)
    plan = GaitPlan(res.cfg.gait_config(), duration=float(t[-1]) + CONTROL_PERIOD, start_time=res.gait_start)
    (x0, y0, _), (x1, y1, _) = plan.body_pose(float(t[i0])), plan.body_pose(float(t[-1]))
    cmd = math.hypot(x1 - x0, y1 - y0)
    return float(math.copysign(math.hypot(along, d[2]), along) / cmd) if cmd > 1e-9 else None


def _ratio(v) -> str:
    """A ratio for the progress line; "n/a" where the run is too short to have one."""
    return " n/a " if v is None else f"{v:5.2f}"


def checks(kind: str, m: dict) -> dict:
    ok = m["status"] == "ok"
    att = m["attitude_error_deg"]["rms"]
    rp = max(m["roll_deg"]["peak"] or 0.0, m["pitch_deg"]["peak"] or 0.0)
    if kind == "slope":
        return {"no fall": ok, "progress >= 80 % (whole run)": (m["progress_ratio"] or 0) >= 0.8,
                "progress >= 80 % (last 60 s, on the ramp)": (m["progress_ratio_last_60s"] or 0) >= 0.8,
                "attitude RMS <= 2 deg": att <= 2.0}
    if kind == "slope60":
        return {"no fall": ok, "progress >= 80 %": (m["progress_ratio"] or 0) >= 0.8,
                "attitude RMS <= 2 deg": att <= 2.0}
    if kind == "ramp":
        return {"no fall": ok, "progress >= 80 % (last 60 s, all feet on the straight ramp)":
                (m["progress_ratio_last_60s"] or 0) >= 0.8, "attitude RMS <= 2 deg": att <= 2.0}
    if kind == "slope30":
        return {"no fall": ok, "progress >= 80 %": (m["progress_ratio"] or 0) >= 0.8}
    if kind == "nofall":
        return {"no fall": ok}
    if kind == "rough":
        td = m["touchdown_height_error_m"]["median"]
        return {"no fall": ok, "roll/pitch peak <= 4 deg": rp <= 4.0,
                "touch-down error median <= 1 cm": td is not None and td <= 0.01}
    if kind == "heading":
        return {"no fall": ok, f"yaw drift <= {YAW_DRIFT_MAX:g} deg/min": abs(m["yaw_drift_deg_per_min"]) <= YAW_DRIFT_MAX,
                f"lateral drift <= {LATERAL_DRIFT_MAX:g} m": abs(m["lateral_drift_m"]) <= LATERAL_DRIFT_MAX}
    return {}


def summary(m: dict) -> dict:
    keys = ("status", "cause", "progress_m", "commanded_progress_m", "progress_ratio", "progress_ratio_last_60s",
            "height_gained_m",
            "min_margin_m", "yaw_drift_deg_per_min", "lateral_drift_m", "gait_hold_s", "legs_without_ground",
            "cost_of_transport")
    out = {k: m.get(k) for k in keys}
    out["attitude_error_deg"] = m["attitude_error_deg"]
    out["roll_peak_deg"], out["pitch_peak_deg"] = m["roll_deg"]["peak"], m["pitch_deg"]["peak"]
    out["foot_slip_m"] = m["foot_slip_m"]
    out["hydraulic_power_w"] = m.get("hydraulic_power_w")
    out["touchdown_height_error_m"] = m["touchdown_height_error_m"]
    out["touchdown_prediction_error_m"] = m["touchdown_prediction_error_m"]
    out["tracking_rms_deg"] = m["tracking_rms_deg"]
    return out


def heading_ensemble(cfg, runs: int, first: dict) -> tuple[dict, dict]:
    """Lateral and yaw drift of ``runs`` perturbed walks (run 0 is ``first``'s metrics) and the
    heading targets checked on every one of them."""
    lat, yaw = [first["lateral_drift_m"]], [first["yaw_drift_deg_per_min"]]
    for i in range(1, runs):
        m = compute_metrics(run_walk(cfg, sensor_hook=perturbed_readings(i)))
        lat.append(m["lateral_drift_m"])
        yaw.append(m["yaw_drift_deg_per_min"])
    ens = {"runs": runs, "perturbation": "first shoulder pot reading + i x 1e-9 rad at tick 3, run i",
           "lateral_drift_m": lat, "yaw_drift_deg_per_min": yaw,
           "within_0.3_m": int(sum(abs(v) <= LATERAL_DRIFT_MAX for v in lat))}
    checks = {f"yaw drift <= {YAW_DRIFT_MAX:g} deg/min in all {runs} runs": all(abs(v) <= YAW_DRIFT_MAX for v in yaw),
              f"lateral drift <= {LATERAL_DRIFT_MAX:g} m in all {runs} runs": all(abs(v) <= LATERAL_DRIFT_MAX for v in lat)}
    return ens, checks


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--controllers", default="rafc,pid", help="controllers of the terrain scenarios")
    ap.add_argument("--heading-controllers", default="pid,fuzzy-fixed,rafc,mbc",
                    help="controllers of the heading-hold walk")
    ap.add_argument("--only", default=None, help="comma-separated scenario name prefixes")
    ap.add_argument("--out", default=str(ROOT / "docs" / "terrain_targets.json"))
    ap.add_argument("--merge", action="store_true", help="keep the rows of --out not measured now")
    ap.add_argument("--heading-runs", type=int, default=6,
                    help="runs of each heading-hold walk, all but the first perturbed (default 6)")
    a = ap.parse_args(argv)
    if a.heading_runs < 1:
        print("terrain_targets.py: error: heading_runs: allowed >= 1", file=sys.stderr)
        return 2
    rows = scenarios(a.controllers.split(","), a.heading_controllers.split(","))
    if a.only:
        pre = tuple(p.strip() for p in a.only.split(","))
        rows = [r for r in rows if r[0].startswith(pre)]
    results = []
    for name, ctrl, keys, kind in rows:
        t0 = time.perf_counter()
        cfg = walk_config(dict(keys, controller=ctrl))
        res = run_walk(cfg)
        m = compute_metrics(res)
        m["progress_ratio_last_60s"] = last_minute_progress(res)
        ch = checks(kind, m)
        row = {"scenario": name, "controller": ctrl, "keys": keys, "checks": ch, **summary(m)}
        if kind == "heading" and a.heading_runs > 1:
            row["ensemble"], more = heading_ensemble(cfg, a.heading_runs, m)
            ch.update(more)
        results.append(row)
        flag = "info" if not ch else ("met" if all(ch.values()) else "missed")
        print(f"{name:28s} {ctrl:12s} {flag:6s} {m['status']:8s} progress {m['progress_ratio'] or 0:5.2f} "
              f"last-60s {_ratio(m['progress_ratio_last_60s'])} "
              f"att {m['attitude_error_deg']['rms']:.2f} deg rp-peak "
              f"{max(m['roll_deg']['peak'] or 0, m['pitch_deg']['peak'] or 0):.2f} yaw/min "
              f"{m['yaw_drift_deg_per_min']:+.2f} lat {m['lateral_drift_m']:+.3f} m "
              f"td-med {m['touchdown_height_error_m']['median'] or math.nan:.4f} "
              f"({time.perf_counter() - t0:.0f} s){'  ' + m['cause'] if m['cause'] else ''}", flush=True)
        if "ensemble" in row:
            e = row["ensemble"]
            print(f"{'':28s} {e['runs']} runs: lateral drift [m] "
                  f"{', '.join(f'{v:+.3f}' for v in e['lateral_drift_m'])} ({e['within_0.3_m']} within 0.3 m); "
                  f"yaw drift at most {max(abs(v) for v in e['yaw_drift_deg_per_min']):.2f} deg/min", flush=True)
    if a.merge and Path(a.out).exists():           # replace the rows measured now, keep the others
        import json
        new = {(r["scenario"], r["controller"]) for r in results}
        old = [r for r in json.loads(Path(a.out).read_text())["results"]
               if (r["scenario"], r["controller"]) not in new]
        results = old + results
    write_json(a.out, {"results": results}, indent=1)
    print(f"-> {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

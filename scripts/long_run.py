#!/usr/bin/env python
"""Long-run benchmark (not a test): a 30-minute (sim time) walk, memory growth and theta bound.

Runs one walking scenario (default: rafc, flat, the paper's 300 m/h, 1800 s
simulated) through :func:`comet_sim.sim.walk.run_walk` and reports

* memory: process RSS (psutil if installed, else ``resource``'s peak RSS) and
  Python-traced memory (``tracemalloc``, which also sees numpy buffers),
  sampled every ``--sample`` sim seconds from inside the loop (through the
  ``sensor_hook``), so the growth from the first minute to the end of the run
  is measured while it runs; then the same for writing the run's files
  (timeseries.csv, metrics.json, run.rrd, report.html) with ``--write``;
* the per-tick log that :func:`run_walk` keeps by design (arrays preallocated
  for the whole run, pages committed as the run fills them): its size is
  printed so RSS growth can be split into "the log filling" and the rest;
* theta: max over joints of |theta| (the RAFC consequent vector norm) per
  window of ``--window`` sim seconds, and the overall bound.

Usage::

    python scripts/long_run.py                 # 1800 s, rafc
    python scripts/long_run.py --duration 300 --controller pid --write /tmp/lr
"""
from __future__ import annotations

import argparse
import gc
import json
import math
import resource
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np

try:
    import psutil
except ImportError:  # pragma: no cover
    psutil = None


def rss_mb() -> float:
    if psutil is not None:
        return psutil.Process().memory_info().rss / 2**20
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0   # peak, KiB on Linux


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=1800.0, help="simulated seconds (default 1800)")
    ap.add_argument("--controller", default="rafc")
    ap.add_argument("--fall-drop-m", type=float, default=None,
                    help="sag that counts as a fall [m] (default the scenario's 0.15; up to 1.0 to keep a sagging "
                         "robot running for the memory measurement)")
    ap.add_argument("--fall-angle-deg", type=float, default=None, help="roll/pitch that counts as a fall")
    ap.add_argument("--sample", type=float, default=60.0, help="memory sample period [sim s] (default 60)")
    ap.add_argument("--window", type=float, default=300.0, help="theta window [sim s] (default 300)")
    ap.add_argument("--no-tracemalloc", action="store_true", help="RSS only (tracemalloc slows the loop)")
    ap.add_argument("--write", default=None, metavar="DIR", help="also write the run's files into DIR")
    ap.add_argument("--json", default=None, metavar="FILE", help="write the numbers as JSON")
    args = ap.parse_args(argv)

    from comet_sim.plants.comet3 import Comet3
    from comet_sim.sim.scenario import walk_config
    from comet_sim.sim.walk import run_walk
    from comet_sim.sim.metrics import compute_metrics

    cfg = walk_config({"duration": args.duration, "controller": args.controller},
                      fall_drop_m=args.fall_drop_m, fall_angle_deg=args.fall_angle_deg)
    robot = Comet3(cfg.plant_config())
    gc.collect()
    if not args.no_tracemalloc:
        tracemalloc.start()
    rss0 = rss_mb()
    every = max(1, int(round(args.sample / robot.control_period)))
    samples = []          # (sim t, rss MB, traced MB)
    last = {}             # the last tick's (sim t, rss MB, traced MB): the end of the loop proper
    wall0 = time.perf_counter()

    def hook(k, y):
        tr = tracemalloc.get_traced_memory()[0] / 2**20 if tracemalloc.is_tracing() else float("nan")
        last["s"] = (k * robot.control_period, rss_mb(), tr)
        if k % every == 0:
            samples.append(last["s"])
        return y

    res = run_walk(cfg, robot=robot, sensor_hook=hook)
    wall = time.perf_counter() - wall0
    tr_end = tracemalloc.get_traced_memory() if tracemalloc.is_tracing() else (math.nan, math.nan)
    rss_end = rss_mb()
    m = compute_metrics(res)

    log_arrays = [res.q_ref, res.q, res.y_ref, res.y, res.u, res.u_hyd, res.rpy, res.xyz, res.quat,
                  res.feet, res.foot_force, res.qpos, res.theta_norm]
    log_mb = sum(a.nbytes for a in log_arrays) / 2**20

    # growth while the loop runs: from the first sample after one minute to the end
    if last and (not samples or samples[-1] != last["s"]):
        samples.append(last["s"])
    s = np.array(samples) if samples else np.zeros((0, 3))
    i1 = int(np.searchsorted(s[:, 0], 60.0)) if len(s) else 0
    i1 = min(i1, max(len(s) - 1, 0))
    out = {
        "scenario": {"controller": cfg.controller, "duration_s": cfg.duration, "speed_mps": cfg.speed},
        "status": m["status"], "cause": m["cause"], "sim_time_s": m["sim_time_s"],
        "wall_s": wall, "realtime_factor": m["sim_time_s"] / wall if wall > 0 else None,
        "rss_start_mb": rss0, "rss_end_mb": rss_end, "rss_growth_mb": rss_end - rss0,
        "rss_growth_after_1min_mb": (rss_end - s[i1, 1]) if len(s) else None,
        "rss_loop_growth_after_1min_mb": (s[-1, 1] - s[i1, 1]) if len(s) else None,
        "rss_loop_end_mb": float(s[-1, 1]) if len(s) else None,
        "traced_loop_growth_after_1min_mb": (s[-1, 2] - s[i1, 2]) if len(s) else None,
        "per_tick_log_mb": log_mb,
        "rss_growth_minus_log_mb": rss_end - rss0 - log_mb,
        "traced_at_1min_mb": float(s[i1, 2]) if len(s) else None,
        "traced_end_mb": tr_end[0] / 2**20, "traced_peak_mb": tr_end[1] / 2**20,
        "traced_growth_after_1min_mb": (tr_end[0] / 2**20 - s[i1, 2]) if len(s) else None,
        "memory_samples": [{"t": float(a), "rss_mb": float(b), "traced_mb": float(c)} for a, b, c in s],
    }
    # theta per window
    th = res.theta_norm
    win = max(1, int(round(args.window / robot.control_period)))
    out["theta_norm_max"] = float(np.max(th)) if th.size else None
    out["theta_norm_per_window"] = [
        {"t0": float(res.t[i]), "t1": float(res.t[min(i + win, len(th)) - 1] + robot.control_period),
         "max": float(np.max(th[i:i + win]))} for i in range(0, len(th), win)]
    out["theta_finite"] = bool(np.all(np.isfinite(th)))
    out["roll_peak_deg"], out["pitch_peak_deg"] = m["roll_deg"]["peak"], m["pitch_deg"]["peak"]
    out["tracking_rms_deg"] = m["tracking_rms_deg"]
    out["distance_m"] = m["distance_m"]

    if args.write:
        from comet_sim.output.outdir import make_out_dir
        from comet_sim.output.recording import write_walk_rrd
        from comet_sim.output.walk_report import render_report, write_metrics, write_timeseries
        d = make_out_dir(Path(args.write))
        w0, r0 = time.perf_counter(), rss_mb()
        write_timeseries(res, d / "timeseries.csv")
        write_metrics(m, d / "metrics.json")
        write_walk_rrd(d / "run.rrd", res, robot.m, res.contact)
        render_report(d)
        gc.collect()
        out["write"] = {"wall_s": time.perf_counter() - w0, "rss_before_mb": r0, "rss_after_mb": rss_mb(),
                        "rrd_mb": (d / "run.rrd").stat().st_size / 2**20,
                        "traced_peak_mb": tracemalloc.get_traced_memory()[1] / 2**20
                        if tracemalloc.is_tracing() else None}

    print(f"walk {cfg.controller}, {cfg.duration:g} s simulated: {out['status']} "
          f"(sim {out['sim_time_s']:.1f} s, wall {wall:.1f} s, x{out['realtime_factor']:.1f} real time)")
    if out["cause"]:
        print(f"  cause: {out['cause']}")
    print(f"  RSS: {rss0:.1f} -> {rss_end:.1f} MB (growth {rss_end - rss0:.1f} MB; per-tick log kept by "
          f"run_walk {log_mb:.1f} MB; growth minus log {out['rss_growth_minus_log_mb']:.1f} MB; "
          f"growth after the first minute {out['rss_growth_after_1min_mb']:.1f} MB)")
    print(f"  inside the loop: RSS {s[i1, 1]:.1f} MB at t={s[i1, 0]:.0f} s -> {s[-1, 1]:.1f} MB at the last tick "
          f"(t={s[-1, 0]:.0f} s): growth {out['rss_loop_growth_after_1min_mb']:.1f} MB; the rest of the RSS growth "
          f"is the gait pipeline and the end-of-run analysis (static margins)")
    if not args.no_tracemalloc:
        print(f"  tracemalloc: {out['traced_at_1min_mb']:.1f} MB at 1 min -> {s[-1, 2]:.1f} MB at the last tick "
              f"(growth {out['traced_loop_growth_after_1min_mb']:.3f} MB; the per-tick log is preallocated), "
              f"{out['traced_end_mb']:.1f} MB after the run, peak {out['traced_peak_mb']:.1f} MB")
    print(f"  max |theta| (norm per joint, max over joints) {out['theta_norm_max']:.4g}; finite: {out['theta_finite']}")
    for w in out["theta_norm_per_window"]:
        print(f"    [{w['t0']:7.1f}, {w['t1']:7.1f}] s: {w['max']:.4g}")
    print(f"  roll/pitch peak {out['roll_peak_deg']:.3f}/{out['pitch_peak_deg']:.3f} deg; "
          f"distance {out['distance_m']:.2f} m")
    if "write" in out:
        w = out["write"]
        print(f"  writing files: {w['wall_s']:.1f} s, RSS {w['rss_before_mb']:.1f} -> {w['rss_after_mb']:.1f} MB, "
              f"run.rrd {w['rrd_mb']:.1f} MB")
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2, allow_nan=False) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())

#!/usr/bin/env python
"""Measure the walking targets (tracking, level body, speed, RAFC against PID) with the committed (tuned) controller defaults.

On the MuJoCo plant, default scenario (tetrapod, 0.0833 m/s, flat, friction 0.8,
seed 0) unless a case says otherwise, with ``comet_sim.sim.walk`` directly (no files):

* ``forward``: a 60 s forward walk of each of pid, fuzzy-fixed, rafc-nocomp, rafc,
  rafc-preview: fell?, mean speed against the command (+-15 %), roll/pitch RMS
  and peak (targets: peak <= 2 deg, RMS <= 1 deg), tracking RMS per joint type
  (target <= 1 deg), and the ratios rafc/pid (<= 0.7) and rafc/rafc-nocomp (<= 0.9);
* ``backward``: a 60 s backward walk with rafc;
* ``robust``: rafc with a 300 kg payload, 10 MPa supply, friction 0.4, rough
  terrain +-3 cm (60 s each): falls?, roll/pitch peak <= 4 deg?;
* ``long``: a 10-minute rafc walk: max |theta| per joint type against 2 M0,
  how far theta moved from its initial FAM table, fall, heading (yaw) drift.

The runs go to ``--workers`` processes (default 2). ``--json FILE`` writes every
number; the table goes to stdout.

Usage::

    python scripts/walk_targets.py                  # everything (~10 min wall on 2 cores)
    python scripts/walk_targets.py --only forward --duration 20
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np


TYPES = ("shoulder", "thigh", "shank")
FORWARD = ("pid", "fuzzy-fixed", "rafc-nocomp", "rafc", "rafc-preview")
ROBUST = {"payload 300 kg": dict(payload=300.0), "supply 10 MPa": dict(supply_pressure=10.0),
          "friction 0.4": dict(friction=0.4), "rough +-3 cm": dict(terrain="rough", terrain_amplitude=0.03)}


def _run(job: tuple) -> dict:
    """One walk; for RAFC variants also the per-joint |theta| history and the final theta."""
    label, kw = job
    import comet_sim.sim.walk as walk
    from comet_sim.sim.metrics import compute_metrics
    from comet_sim.sim.scenario import walk_config
    captured = {}

    def watch(k, t, robot, ctrl):            # the loop's per-tick hook: observe theta, change nothing
        if hasattr(ctrl, "theta"):
            nrm = np.linalg.norm(ctrl.theta, axis=1)
            captured["ctrl"] = ctrl
            captured["max_norm"] = np.maximum(captured.get("max_norm", nrm), nrm)

    res = walk.run_walk(walk_config(**kw), on_tick=watch)
    m = compute_metrics(res)
    out = {k: m[k] for k in ("controller", "status", "fell", "cause", "sim_time_s", "distance_m",
                             "mean_speed_mps", "lateral_drift_m", "yaw_drift_deg", "roll_deg",
                             "pitch_deg", "min_margin_m", "tracking_rms_deg", "tracking_rms_mm")}
    out["label"], out["wall_s"] = label, res.wall_time_s
    if "ctrl" in captured:
        c = captured["ctrl"]
        jt = np.tile(np.arange(3), 6)
        moved = np.linalg.norm(c.theta - c.theta0, axis=1) / np.linalg.norm(c.theta0, axis=1)
        out["theta"] = {t: {"max_norm": float(captured["max_norm"][jt == i].max()),
                            "M0": float(c.M0[jt == i][0]),
                            "bound_2M0": float(2 * c.M0[jt == i][0]),
                            "moved_rel_min": float(moved[jt == i].min()),
                            "moved_rel_max": float(moved[jt == i].max())}
                        for i, t in enumerate(TYPES)}
    return out


def _fmt(x, nd=2):
    return "-" if x is None else f"{x:.{nd}f}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", choices=("forward", "backward", "robust", "long"), action="append")
    ap.add_argument("--duration", type=float, default=60.0, help="forward/backward/robust runs [s]")
    ap.add_argument("--long-duration", type=float, default=600.0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args(argv)
    which = args.only or ["long", "forward", "backward", "robust"]   # long first: it is the slowest
    D = args.duration
    jobs = []
    if "long" in which:
        jobs.append((f"long {args.long_duration:g} s rafc", dict(controller="rafc", duration=args.long_duration)))
    if "forward" in which:
        jobs += [(f"forward {c}", dict(controller=c, duration=D)) for c in FORWARD]
    if "backward" in which:
        jobs.append(("backward rafc", dict(controller="rafc", duration=D, direction="backward")))
    if "robust" in which:
        jobs += [(f"robust {k}", dict(controller="rafc", duration=D, **kw)) for k, kw in ROBUST.items()]
    t0 = time.time()
    with ProcessPoolExecutor(args.workers) as ex:
        res = dict(zip([j[0] for j in jobs], ex.map(_run, jobs)))
    wall = time.time() - t0
    v_cmd = 0.0833
    print(f"# {len(jobs)} runs in {wall:.0f} s wall ({args.workers} workers)\n")
    print("| run | status | sim s | mean speed m/s (err %) | roll rms/peak deg | pitch rms/peak deg | "
          "tracking RMS deg sh/th/sk | yaw drift deg |")
    print("|---|---|---|---|---|---|---|---|")
    for lab, m in res.items():
        sp = m["mean_speed_mps"]
        err = None if sp is None else 100 * (sp - v_cmd) / v_cmd
        tr = m["tracking_rms_deg"]
        print(f"| {lab} | {m['status']}{' (' + m['cause'] + ')' if m['cause'] else ''} | "
              f"{m['sim_time_s']:.1f} | {_fmt(sp, 4)} ({_fmt(err, 1)}) | "
              f"{_fmt(m['roll_deg']['rms'])}/{_fmt(m['roll_deg']['peak'])} | "
              f"{_fmt(m['pitch_deg']['rms'])}/{_fmt(m['pitch_deg']['peak'])} | "
              f"{'/'.join(_fmt(tr[t]) for t in TYPES)} | {_fmt(m['yaw_drift_deg'])} |")
    ratios = {}
    fw = {lab.split(" ", 1)[1]: m for lab, m in res.items() if lab.startswith("forward ")}
    for a, b in (("rafc", "pid"), ("rafc", "rafc-nocomp"), ("rafc-preview", "pid"), ("rafc-preview", "rafc")):
        if a in fw and b in fw:
            ratios[f"{a}/{b}"] = {t: fw[a]["tracking_rms_deg"][t] / fw[b]["tracking_rms_deg"][t] for t in TYPES}
    if ratios:
        print("\n| ratio | shoulder | thigh | shank |\n|---|---|---|---|")
        for k, r in ratios.items():
            print(f"| {k} | " + " | ".join(f"{r[t]:.3f}" for t in TYPES) + " |")
    for lab, m in res.items():
        if "theta" in m and lab.startswith("long"):
            print(f"\n{lab}: theta per type (max |theta| over the run vs 2 M0; |theta - theta0|/|theta0| min..max)")
            for t, th in m["theta"].items():
                print(f"  {t}: max |theta| {th['max_norm']:.3f} (M0 {th['M0']:.3f}, 2 M0 {th['bound_2M0']:.3f}); "
                      f"moved {th['moved_rel_min']:.3f}..{th['moved_rel_max']:.3f}")
    if args.json:
        args.json.write_text(json.dumps({"runs": res, "ratios": ratios, "wall_s": wall}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())

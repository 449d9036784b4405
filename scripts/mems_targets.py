"""Measure the MEMS-gyroscope targets and print them (optionally as JSON).

    python scripts/mems_targets.py [--duration 30] [--seeds 20] [--json out.json] [--jobs 2]

Scenario defaults are the CLI's: variation 0.1, seed 0, metrics window
[5, duration], timestep and fuzzy inputs as in comet_sim.sim.gyro.GyroConfig.

Targets:
1. f1 and f2: fuzzy-sc-tanh RMS <= 0.02 on both axes and <= 0.2 x fuzzy.
2. fuzzy alone stays bounded; its error level against the paper's "around 0.2".
3. f2-large: the same ordering (tanh < fuzzy).
4. chattering: fuzzy-sc-tanh input total variation < fuzzy-sc.
5. 20 seeds of +-10 % variation: worst fuzzy-sc-tanh RMS <= 0.03.
Plus the fuzzy-input study (e_edot, xy against the default) under f1.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path


import comet_sim.sim.gyro as mems  # noqa: E402


def _one(kw: dict) -> dict:
    cfg = mems.config_from_mapping(kw)
    t = time.perf_counter()
    r = mems.simulate(cfg)
    m = r.metrics
    keys = ("rms_error_nd", "max_abs_error_window_nd", "peak_input_nd", "input_total_variation_nd",
            "sliding_rms_nd", "theta_max_abs_nd", "diverged")      # the metrics.json keys ([nd])
    return {"config": kw, **{k: m[k] for k in keys}, "wall_s": time.perf_counter() - t}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--json", default=None)
    ap.add_argument("--no-study", action="store_true", help="skip the fuzzy-input study")
    a = ap.parse_args(argv)
    base = {"duration": a.duration, "variation": 0.1, "seed": 0}
    jobs = []
    for d in ("f1", "f2", "f2-large"):
        for v in ("fuzzy", "fuzzy-sc", "fuzzy-sc-tanh", "open-loop"):
            jobs.append(("main", {**base, "controller": v, "disturbance": d}))
    for s in range(a.seeds):
        jobs.append(("seeds", {**base, "controller": "fuzzy-sc-tanh", "disturbance": "f1", "seed": s}))
    if not a.no_study:
        for fi in ("e_edot", "xy"):
            for v in ("fuzzy", "fuzzy-sc", "fuzzy-sc-tanh"):
                jobs.append(("study", {**base, "controller": v, "disturbance": "f1", "fuzzy_input": fi}))
    with ProcessPoolExecutor(max_workers=a.jobs) as ex:
        outs = list(ex.map(_one, [kw for _, kw in jobs]))
    res = {"main": {}, "seeds": [], "study": {}}
    for (kind, kw), o in zip(jobs, outs):
        if kind == "main":
            res["main"][f"{kw['disturbance']}/{kw['controller']}"] = o
        elif kind == "seeds":
            res["seeds"].append(o)
        else:
            res["study"][f"{kw['fuzzy_input']}/{kw['controller']}"] = o

    def rms(k):
        return res["main"][k]["rms_error_nd"]

    print(f"{'scenario':28s} {'rms x':>9s} {'rms y':>9s} {'max|e| x':>9s} {'max|e| y':>9s} "
          f"{'peak ux':>8s} {'peak uy':>8s} {'TV ux':>10s} {'TV uy':>10s}")
    for k, o in list(res["main"].items()) + [(f"study {k}", o) for k, o in res["study"].items()]:
        r, mx = o["rms_error_nd"], o["max_abs_error_window_nd"]
        p, tv = o["peak_input_nd"], o["input_total_variation_nd"]
        print(f"{k:28s} {r['x']:9.4g} {r['y']:9.4g} {mx['x']:9.4g} {mx['y']:9.4g} {p['x']:8.4g} {p['y']:8.4g} "
              f"{tv['x']:10.4g} {tv['y']:10.4g}{'  DIVERGED' if o['diverged'] else ''}")
    verdict = {}
    for d in ("f1", "f2", "f2-large"):
        f, sc, th = rms(f"{d}/fuzzy"), rms(f"{d}/fuzzy-sc"), rms(f"{d}/fuzzy-sc-tanh")
        tvs = res["main"][f"{d}/fuzzy-sc"]["input_total_variation_nd"]
        tvt = res["main"][f"{d}/fuzzy-sc-tanh"]["input_total_variation_nd"]
        verdict[d] = {
            "tanh_rms": th, "fuzzy_rms": f, "sgn_rms": sc,
            "tanh_over_fuzzy": {k: th[k] / f[k] for k in "xy"},
            "tanh_le_0.02": all(th[k] <= 0.02 for k in "xy"),
            "tanh_le_0.2x_fuzzy": all(th[k] <= 0.2 * f[k] for k in "xy"),
            "fuzzy_bounded": not res["main"][f"{d}/fuzzy"]["diverged"],
            "fuzzy_max_abs_error": res["main"][f"{d}/fuzzy"]["max_abs_error_window_nd"],
            "tv_tanh_over_sgn": {k: tvt[k] / tvs[k] for k in "xy"},
            "tv_tanh_lt_sgn": all(tvt[k] < tvs[k] for k in "xy"),
        }
    worst = max(max(o["rms_error_nd"]["x"], o["rms_error_nd"]["y"]) for o in res["seeds"]) if res["seeds"] else None
    verdict["seeds"] = {"n": len(res["seeds"]), "worst_rms": worst,
                        "worst_rms_x": max((o["rms_error_nd"]["x"] for o in res["seeds"]), default=None),
                        "worst_rms_y": max((o["rms_error_nd"]["y"] for o in res["seeds"]), default=None),
                        "le_0.03": worst is not None and worst <= 0.03}
    res["verdict"] = verdict
    print(json.dumps(verdict, indent=2))
    if a.json:
        Path(a.json).write_text(json.dumps(res, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())

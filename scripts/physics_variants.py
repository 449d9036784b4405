#!/usr/bin/env python
"""Physics-step variants against the shipped model: raw speed, and the default walk's metrics as an ensemble.

``python scripts/physics_variants.py [--runs 16] [--duration 60] [--variants sparse,tol1e-5,...]
[--json docs/physics_variants.json]``

Why an ensemble. The default walk is chaotic: a 1e-9 rad change of one sensor reading at
tick 3 moves its peak roll by about 30 % and its lateral drift by 80 % (the same run, the same
physics). So a single run cannot tell whether a change of the solver's arithmetic changed the
behaviour or only picked another trajectory of the same behaviour. Each variant is therefore
run ``--runs`` times, run i with the reading of the first shoulder pot raised by i x 1e-9 rad
at tick 3 (run 0 unperturbed), and compared with the same ensemble of the shipped model:

* ``rel``: the difference of the ensemble means, in % of the shipped model's mean;
* ``z``: that difference over its standard error (both ensembles' spreads);
* a metric **passes** when ``|rel| <= 2 %``, or, where the ensembles' spread makes 2 %
  unresolvable (twice the standard error of ``rel`` above 2 %), when the difference is not
  significant (``|z| < 2``). With 14 metrics about one in 20 comparisons of two equal
  behaviours still reads as significant, so a lone marginal ``z`` is a hint to rerun with more
  ``--runs``, not a verdict.

Raw speed: the valve openings of a 10 s default walk replayed with ``step_period`` on each
variant, interleaved, best of 4 rounds of process CPU time, as a ratio to the shipped model.
"""
from __future__ import annotations

import argparse
import math
import sys
import time

import numpy as np
from comet_sim import compute_metrics, run_walk, walk_config
from comet_sim import hydraulics
from comet_sim.base.progress import Progress
from comet_sim.output.jsonio import write_json
from comet_sim.experiments.bench import replay_valves
from comet_sim.plants.comet3 import Comet3
from comet_sim.sim.walk import perturbed_readings

#: name -> (settings on ``m.opt``, or a model array set to one value, what it is)
VARIANTS: dict[str, tuple[dict, str]] = {
    "shipped": ({}, "the model as shipped (dense Jacobian, Newton, elliptic cones, tolerance 1e-8)"),
    "sparse": ({"jacobian": 1}, "sparse constraint Jacobian (the same equations, other rounding)"),
    "tol1e-5": ({"tolerance": 1e-5}, "solver tolerance 1e-5"),
    "tol1e-10": ({"tolerance": 1e-10}, "solver tolerance 1e-10 (tighter than the shipped 1e-8)"),
    "sparse_tol1e-5": ({"jacobian": 1, "tolerance": 1e-5}, "sparse Jacobian and tolerance 1e-5"),
    "pyramidal": ({"cone": 0}, "pyramidal friction cones (a different friction law)"),
    "iterations2": ({"iterations": 2}, "at most 2 Newton iterations"),
    "sparse_tol1e-5_it2": ({"jacobian": 1, "tolerance": 1e-5, "iterations": 2},
                           "sparse Jacobian, tolerance 1e-5, at most 2 Newton iterations"),
    "sparse_tol1e-4": ({"jacobian": 1, "tolerance": 1e-4}, "sparse Jacobian and tolerance 1e-4"),
    "sparse_tol1e-3": ({"jacobian": 1, "tolerance": 1e-3}, "sparse Jacobian and tolerance 1e-3"),
    "sparse_tol1e-4_ls0.05": ({"jacobian": 1, "tolerance": 1e-4, "ls_tolerance": 0.05},
                              "sparse Jacobian, tolerance 1e-4, line-search tolerance 0.05"),
    "no_joint_friction": ({"dof_frictionloss": 0.0},
                          "no joint Coulomb friction (frictionloss 5 N m on the 18 joints: 18 of the solver's 27 rows)"),
}

#: metrics compared (flattened from metrics.json), with their units
METRICS = {
    "distance_m": ("distance_m",), "progress_ratio": ("progress_ratio",),
    "lateral_drift_m": ("lateral_drift_m",), "yaw_drift_deg": ("yaw_drift_deg",),
    "min_margin_m": ("min_margin_m",),
    "roll_rms_deg": ("roll_deg", "rms"), "roll_peak_deg": ("roll_deg", "peak"),
    "pitch_rms_deg": ("pitch_deg", "rms"), "pitch_peak_deg": ("pitch_deg", "peak"),
    "shoulder_rms_deg": ("tracking_rms_deg", "shoulder"), "thigh_rms_deg": ("tracking_rms_deg", "thigh"),
    "shank_rms_deg": ("tracking_rms_deg", "shank"),
    "foot_slip_total_m": ("foot_slip_m", "total"),
    "hydraulic_power_mean_w": ("hydraulic_power_w", "mean"),
}


def _get(mt: dict, path: tuple) -> float:
    for k in path:
        mt = mt[k]
    return float(mt)  # type: ignore[arg-type]


def _robot(cfg, opts: dict) -> Comet3:
    robot = Comet3(cfg.plant_config())
    for k, v in opts.items():
        if hasattr(robot.m.opt, k):
            setattr(robot.m.opt, k, v)
        else:                                   # a model array (dof_frictionloss): every entry
            getattr(robot.m, k)[:] = v
    return robot


def ensemble(name: str, runs: int, duration: float, controller: str) -> list[dict]:
    opts = VARIANTS[name][0]
    out = []
    bar = Progress(runs, f"{name:>15s}")
    for i in range(runs):
        bar.update(i, f"walk {i + 1}/{runs}")
        cfg = walk_config(duration=duration, controller=controller)
        mt = compute_metrics(run_walk(cfg, robot=_robot(cfg, opts), sensor_hook=perturbed_readings(i)))
        out.append({m: _get(mt, p) for m, p in METRICS.items()} | {"status": mt["status"]})
    bar.close()
    return out


def raw_speed(names: list[str], rounds: int = 4) -> dict[str, float]:
    cfg = walk_config(duration=10.0)
    res = run_walk(cfg)
    v = hydraulics.dead_zone(res.u, cfg.dead_zone)
    best = {n: math.inf for n in names}
    for _ in range(rounds):
        for n in names:
            best[n] = min(best[n], replay_valves(_robot(cfg, VARIANTS[n][0]), v[:res.n], clock=time.process_time))
    steps = res.n * Comet3(cfg.plant_config()).nstep
    return {n: steps / best[n] for n in names}


def compare(base: list[dict], var: list[dict]) -> dict:
    out = {}
    for m in METRICS:
        b = np.array([r[m] for r in base])
        x = np.array([r[m] for r in var])
        mb, sb = float(b.mean()), float(b.std(ddof=1))
        se = math.sqrt(sb ** 2 / len(b) + float(x.var(ddof=1)) / len(x))
        rel = 100.0 * (float(x.mean()) - mb) / abs(mb)
        z = (float(x.mean()) - mb) / se if se > 0 else (0.0 if x.mean() == mb else math.inf)
        resolvable = 2.0 * 100.0 * se / abs(mb) <= 2.0          # 2 % is resolved by the ensembles
        out[m] = {"shipped_mean": mb, "shipped_cv_pct": 100.0 * sb / abs(mb), "variant_mean": float(x.mean()),
                  "rel_pct": rel, "z": z, "resolvable": resolvable,
                  "pass": bool(abs(rel) <= 2.0 or (not resolvable and abs(z) < 2.0))}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=16, help="walks per ensemble (default 16)")
    ap.add_argument("--duration", type=float, default=60.0, help="walk length [s] (default 60)")
    ap.add_argument("--controller", default="rafc", help="controller of the default walk (default rafc)")
    ap.add_argument("--variants", default=",".join(n for n in VARIANTS if n != "shipped"),
                    help="comma-separated, of: " + ", ".join(n for n in VARIANTS if n != "shipped"))
    ap.add_argument("--json", default=None, help="write the results here")
    a = ap.parse_args(argv)
    names = [n for n in a.variants.split(",") if n]
    bad = [n for n in names if n not in VARIANTS or n == "shipped"]
    if bad or a.runs < 3:
        print(f"error: unknown variant {bad[0]!r}" if bad else "error: --runs must be at least 3", file=sys.stderr)
        return 2
    speed = raw_speed(["shipped"] + names)
    base = ensemble("shipped", a.runs, a.duration, a.controller)
    doc = {"runs": a.runs, "duration_s": a.duration, "controller": a.controller,
           "perturbation": "first shoulder pot reading + i x 1e-9 rad at tick 3, run i",
           "raw_steps_per_s": {"shipped": speed["shipped"]}, "variants": {}}
    print(f"raw steps/s, shipped: {speed['shipped']:.0f}; {a.runs} walks of {a.duration:g} s each ({a.controller})")
    for n in names:
        cmp = compare(base, ensemble(n, a.runs, a.duration, a.controller))
        fails = [m for m, c in cmp.items() if not c["pass"]]
        doc["variants"][n] = {"settings": VARIANTS[n][0], "what": VARIANTS[n][1],
                              "raw_speedup": speed[n] / speed["shipped"], "metrics": cmp, "fails": fails}
        print(f"\n{n}: {VARIANTS[n][1]}; raw speed {speed[n] / speed['shipped']:.3f}x the shipped model; "
              f"{'passes' if not fails else 'fails on ' + ', '.join(fails)}")
        print(f"  {'metric':24s} {'shipped mean':>12s} {'cv %':>6s} {'rel %':>7s} {'z':>6s}")
        for m, c in cmp.items():
            print(f"  {m:24s} {c['shipped_mean']:12.4g} {c['shipped_cv_pct']:6.1f} {c['rel_pct']:+7.2f} "
                  f"{c['z']:+6.1f}{'' if c['pass'] else '  <- differs'}")
    if a.json:
        write_json(a.json, doc, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())

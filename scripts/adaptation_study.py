#!/usr/bin/env python
"""Where does RAFC's adaptation pay? Adaptive RAFC against its own fixed-table twin.

The twin has the *same* parameters and look-ahead with eq. 13 switched off
(theta stays the Fig. 8 table: the ``fuzzy-fixed`` family run with the rafc
parameters). Both run every mismatch case for ``--duration`` s (default 120)
and are scored by the tracking RMS [deg] per joint type over the second half
of the run (:func:`comet_sim.benchmark.second_half_rms`). Cases (one plant
mismatch each, unknown to the controllers):

* ``nominal``; ``payload`` 300 kg; ``pressure`` 10 MPa supply; ``dead_zone``
  0.15; ``delay+20`` / ``delay-20`` and ``lag+20`` / ``lag-20`` (valve delay
  and lag +-20 %); ``friction`` 0.5; ``rough`` +-3 cm terrain;
* ``pressure_drop``: the supply drops by 30 % (14 -> 9.8 MPa) at mid-run;
* ``long``: the nominal walk for 600 s; reports the RMS of the second and
  of the last minute (the no-drift target: last <= 1.1 x second).

Prints a table and, with ``--json FILE``, writes the numbers.

Usage::

    python scripts/adaptation_study.py                # rafc@d
    python scripts/adaptation_study.py --level 1 --json adapt.json
"""
from __future__ import annotations

import argparse
import json
import sys
from concurrent.futures import ProcessPoolExecutor

from comet_sim.benchmark import JOINT_TYPE_NAMES, SCORE_DURATION_S, second_half_rms, window_rms

CASES = {
    "nominal": {},
    "payload": {"payload": 300.0},
    "pressure": {"supply_pressure": 10.0},
    "dead_zone": {"dead_zone": 0.15},
    "delay+20": {"delay_scale": 1.2},
    "delay-20": {"delay_scale": 0.8},
    "lag+20": {"lag_scale": 1.2},
    "lag-20": {"lag_scale": 0.8},
    "friction": {"friction": 0.5},
    "rough": {"terrain": "rough"},
    "pressure_drop": "drop",
}


def _one(job):
    case, level, adaptive, duration = job
    from comet_sim.scenario import walk_config
    from comet_sim.walk import run_walk
    from controllers.registry import default_params, make_controller
    keys = {} if CASES.get(case) in (None, "drop") else dict(CASES[case])
    if case == "pressure_drop":
        keys["faults"] = [{"kind": "pressure_drop", "time": duration / 2, "value": 9.8}]
    if case == "long":
        duration = 600.0
    cfg = walk_config(keys, duration=duration)
    params = default_params(f"rafc@{level}")
    name = f"rafc@{level}" if adaptive else f"fuzzy-fixed@{level}"   # the twin: same params, eq. 13 off
    res = run_walk(cfg, controller=make_controller(name, params=params))
    out = {"status": res.status}
    if case == "long":
        out["second_minute"] = window_rms(res, 60.0, 120.0)
        out["last_minute"] = window_rms(res, 540.0, 600.0)
    else:
        out["rms"] = second_half_rms(res)
    return case, adaptive, out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--level", default="d", choices=("0", "1", "d"), help="look-ahead level (default d)")
    ap.add_argument("--duration", type=float, default=SCORE_DURATION_S)
    ap.add_argument("--cases", nargs="+", default=list(CASES) + ["long"], choices=list(CASES) + ["long"])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--json", help="write the results here")
    args = ap.parse_args(argv)
    jobs = [(c, args.level, a, args.duration) for c in args.cases for a in (True, False)]
    with ProcessPoolExecutor(args.workers) as pool:
        res = list(pool.map(_one, jobs))
    table: dict = {}
    for case, adaptive, out in res:
        table.setdefault(case, {})["adaptive" if adaptive else "fixed"] = out
    print(f"rafc@{args.level}: adaptive / fixed twin, tracking RMS [deg] over the second half "
          "(long: last minute / second minute)")
    print(f"{'case':14s} " + " ".join(f"{jt:>22s}" for jt in JOINT_TYPE_NAMES) + "  ratio<=0.9 on")
    for case, d in table.items():
        if case == "long":
            for who in ("adaptive", "fixed"):
                sm, lm = d[who]["second_minute"], d[who]["last_minute"]
                print(f"long {who:9s} " + " ".join(f"{lm[jt]:8.3f}/{sm[jt]:6.3f} x{lm[jt] / sm[jt]:5.2f}"
                                                   for jt in JOINT_TYPE_NAMES))
            continue
        a, f = d["adaptive"]["rms"], d["fixed"]["rms"]
        ratios = {jt: a[jt] / f[jt] if (a[jt] and f[jt]) else None for jt in JOINT_TYPE_NAMES}
        d["ratio"] = ratios
        n_ok = sum(1 for v in ratios.values() if v is not None and v <= 0.9)
        print(f"{case:14s} " + " ".join(f"{a[jt] or float('nan'):7.3f}/{f[jt] or float('nan'):6.3f} "
                                        f"x{(ratios[jt] or float('nan')):5.2f}" for jt in JOINT_TYPE_NAMES)
              + f"  {n_ok}/3  ({d['adaptive']['status']}/{d['fixed']['status']})")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"level": args.level, "duration_s": args.duration, "cases": table}, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())

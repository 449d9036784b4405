#!/usr/bin/env python
"""Raw COMET-III model speed at its default timestep on one core: physics steps/s and real-time factor.

``python scripts/bench_model_speed.py [--seconds 20] [--cpu 0] [--standing]``: raw
``step_period(m, d, nstep)`` (``mj_step`` over the period) once per 0.06 s control period, replaying the valve
openings of a closed-loop default walk (so the contacts are those of walking;
``--standing`` keeps the valves closed instead). ``--cpu N`` pins the process
to core N (MuJoCo's stepping is single-threaded anyway).
"""
from __future__ import annotations

import argparse
import json
import os
import sys


from comet_sim.experiments.bench import raw_model_speed  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="simulated seconds (default 20)")
    ap.add_argument("--cpu", type=int, default=None, help="pin to this core")
    ap.add_argument("--standing", action="store_true", help="valves closed instead of a walking replay")
    ap.add_argument("--repeat", type=int, default=3, help="best of N (default 3)")
    ap.add_argument("--json", action="store_true", help="print the result as JSON")
    a = ap.parse_args(argv)
    if a.cpu is not None and hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {a.cpu})
    best = None
    for _ in range(max(1, a.repeat)):
        r = raw_model_speed(a.seconds, walking=not a.standing)
        if best is None or r["wall_s"] < best["wall_s"]:
            best = r
    if a.json:
        print(json.dumps(best, indent=2))
    else:
        print(f"COMET-III raw mj_step at timestep {best['timestep_s']:g} s "
              f"({'walking replay' if best['walking'] else 'standing'}, {best['steps']} steps, best of {a.repeat}): "
              f"{best['steps_per_s']:.0f} steps/s, real-time factor {best['realtime_factor']:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

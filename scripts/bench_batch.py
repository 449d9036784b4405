"""How the batched loop's cost grows with the batch size N (1, 2, 4, 8, 16, 64).

For each N: N default-walk scenarios (speed, seed, supply pressure varied) run
in lock step by ``run_walk_batch`` on ``min(threads, N)`` threads; printed per N:
wall time [s], scenario-seconds simulated per wall second, physics steps per
second and the cost per scenario relative to the first size given (N = 1 by default). Then the resident memory
per batched scenario [MB] (a fresh process, 16 scenarios of ``--mem-duration``
s). Best of ``--repeat``; the machine may be shared, so compare the ratios
within one run.

    python scripts/bench_batch.py --duration 5 --threads 2
"""
import argparse
import json
import time

from comet_sim.experiments.bench import batch_scenarios, bench_memory
from comet_sim.plants.comet3 import Comet3
from comet_sim.sim.batch import run_walk_batch
from comet_sim.base.constants import CONTROL_PERIOD


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=5.0, help="simulated seconds per scenario")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--sizes", default="1,2,4,8,16,64")
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--mem-duration", type=float, default=60.0)
    ap.add_argument("--json", default=None, help="also write the numbers to this file")
    args = ap.parse_args(argv)
    rows = []
    sizes = [int(x) for x in args.sizes.split(",")]
    ref = f"cost/scenario vs N={sizes[0]}"          # the first size given is the reference row
    print(f"{'N':>4s} {'threads':>7s} {'wall s':>8s} {'scen-s/s':>9s} {'steps/s':>9s} {ref:>21s}")
    for n in sizes:
        cfgs = batch_scenarios(n, args.duration)
        best = float("inf")
        for _ in range(args.repeat):
            robots = [Comet3(c.plant_config()) for c in cfgs]
            t0 = time.perf_counter()
            res = run_walk_batch(cfgs, threads=min(args.threads, n), robots=robots)
            best = min(best, time.perf_counter() - t0)
        ticks = sum(r.n for r in res)
        row = {"n": n, "threads": min(args.threads, n), "wall_s": best, "scenario_s_per_s": ticks * CONTROL_PERIOD / best,
               "steps_per_s": ticks * robots[0].nstep / best, "per_scenario_s": best / n}
        row["cost_vs_first"] = row["per_scenario_s"] / rows[0]["per_scenario_s"] if rows else 1.0
        rows.append(row)
        print(f"{n:4d} {row['threads']:7d} {best:8.2f} {row['scenario_s_per_s']:9.1f} {row['steps_per_s']:9.0f} "
              f"{row['cost_vs_first']:21.3f}", flush=True)
    mem = bench_memory(16, args.mem_duration)
    print(f"memory per batched scenario: {mem['mb_per_scenario']:.2f} MB ({args.mem_duration:g} s walks, N = 16)")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"rows": rows, "memory": mem, "duration_s": args.duration}, f, indent=1)


if __name__ == "__main__":
    main()

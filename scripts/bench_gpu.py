#!/usr/bin/env python
"""GPU throughput of the MuJoCo Warp backend: raw physics steps/s and the closed loop.

For each batch size N (default 1024, 4096, 8192):

* raw: N worlds of the default COMET-III scene stepped with ``mujoco_warp.step`` (valve
  commands held), physics steps per wall second summed over the worlds;
* closed loop: ``run_walk_batch`` of N default walks with ``backend="warp"`` (controllers,
  dead zone, references and logs on the host, vectorised over N; physics on the device),
  simulated scenario-seconds per wall second, and its ratio to the raw rate.

Needs the ``gpu`` extra (``pip install -e '.[gpu]'``) and a CUDA device; ``--device cpu``
runs the same on Warp's CPU device (very slow: only for checking the script, with small
``--sizes``). Prints the device name and writes nothing unless ``--json FILE``.

    python scripts/bench_gpu.py                         # on the GPU
    python scripts/bench_gpu.py --device cpu --sizes 2 --walk-s 0.6 --raw-steps 30
"""
from __future__ import annotations

import argparse
import json
import sys
import time


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", default="1024,4096,8192", help="comma-separated batch sizes")
    ap.add_argument("--device", default="cuda", choices=("cuda", "cpu"), help="Warp device (default cuda)")
    ap.add_argument("--raw-steps", type=int, default=300, help="physics steps timed for the raw rate")
    ap.add_argument("--walk-s", type=float, default=6.0, help="simulated seconds of each closed-loop walk")
    ap.add_argument("--json", default=None, help="write the results to this file")
    args = ap.parse_args(argv)
    try:
        import mujoco_warp as mjw
        import warp as wp
    except ImportError:
        print("bench_gpu: MuJoCo Warp is not installed: pip install 'comet-sim[gpu]'", file=sys.stderr)
        return 2
    if args.device == "cuda" and not wp.is_cuda_available():
        print("bench_gpu: no CUDA device; --device cpu runs Warp's CPU device (slow)", file=sys.stderr)
        return 2
    from comet_sim.plants.comet3 import Comet3
    from comet_sim.sim.batch import MAX_BATCH_WARP, run_walk_batch
    from comet_sim.sim.scenario import walk_config
    wp.config.quiet = True
    dev = wp.get_device(args.device)
    robot = Comet3()
    out = {"device": str(dev.name), "rows": []}
    print(f"device: {dev.name}")
    for n in (int(s) for s in args.sizes.split(",")):
        row: dict = {"worlds": n}
        with wp.ScopedDevice(dev):
            m = mjw.put_model(robot.m)
            d = mjw.put_data(robot.m, robot.d, nworld=n)
            mjw.step(m, d)                              # compile the kernels
            wp.synchronize()
            t0 = time.perf_counter()
            for _ in range(args.raw_steps):
                mjw.step(m, d)
            wp.synchronize()
            raw = n * args.raw_steps / (time.perf_counter() - t0)
        row["raw_steps_per_s"] = raw
        if n <= MAX_BATCH_WARP:
            cfgs = [walk_config(duration=args.walk_s, seed=i) for i in range(n)]
            t0 = time.perf_counter()
            res = run_walk_batch(cfgs, backend="warp" if args.device == "cuda" else "warp-cpu")
            wall = time.perf_counter() - t0
            steps = sum(r.n for r in res) * robot.nstep
            row["closed_loop_scenario_s_per_s"] = sum(r.n for r in res) * robot.control_period / wall
            row["closed_loop_vs_raw"] = steps / wall / raw
        else:
            row["closed_loop_scenario_s_per_s"] = row["closed_loop_vs_raw"] = None   # above the batch cap
        out["rows"].append(row)
        cl = row["closed_loop_vs_raw"]
        print(f"N={n:5d}: raw {raw:12.0f} steps/s; closed loop "
              f"{'n/a (N above the batch cap ' + str(MAX_BATCH_WARP) + ')' if cl is None else f'{cl:.2f} of raw'}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())

#!/usr/bin/env python
"""Benchmark: one controller tick for all 18 joints, per controller (target for mbc: <= 100 us).

Each controller steps ``--ticks`` times on a gait reference with noisy
readings (after a warm-up); the mean wall time of one ``step`` is printed in
microseconds with the target. Exit 0 always (a benchmark reports; it does not
fail a build).

Usage::

    python scripts/bench_mbc_tick.py                 # mbc@d, mbc@1, mbc@0, rafc@d, pid@0
    python scripts/bench_mbc_tick.py --ticks 20000 --controllers mbc@d
"""
from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

MBC_TICK_TARGET_US = 100.0


def tick_us(name: str, ticks: int) -> float:
    from comet_sim.controllers.registry import make_controller
    from comet_sim.controllers.synthetic_plant import GaitReference
    c = make_controller(name)
    ref = GaitReference()(np.arange(ticks + 200 + c.horizon + 1) * c.ts)
    ys = ref + np.random.default_rng(0).normal(0, 1e-3, ref.shape)
    c.reset(ref[0])
    for k in range(200):
        c.step(ys[k], ref[k:k + c.horizon + 1])
    t0 = time.perf_counter()
    for k in range(200, 200 + ticks):
        c.step(ys[k], ref[k:k + c.horizon + 1])
    return (time.perf_counter() - t0) / ticks * 1e6


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=5000)
    ap.add_argument("--controllers", nargs="+", default=["mbc@d", "mbc@1", "mbc@0", "rafc@d", "pid@0"])
    ap.add_argument("--json", action="store_true", help="print JSON instead of a table")
    args = ap.parse_args(argv)
    res = {n: tick_us(n, args.ticks) for n in args.controllers}
    if args.json:
        print(json.dumps({"tick_us": res, "mbc_target_us": MBC_TICK_TARGET_US}))
        return 0
    for n, us in res.items():
        mark = ""
        if n.startswith("mbc"):
            mark = f"  target <= {MBC_TICK_TARGET_US:g} us: {'met' if us <= MBC_TICK_TARGET_US else 'MISSED'}"
        print(f"{n:10s} {us:8.1f} us per 18-joint tick{mark}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

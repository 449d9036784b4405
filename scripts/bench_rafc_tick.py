#!/usr/bin/env python
"""One 18-joint RAFC control tick in microseconds: vectorised library vs a plain per-joint loop.

The reference is :class:`comet_sim.experiments.loop_rafc.LoopRAFC`, a
straightforward Python loop over the 18 joints and the 7x7 rules (the structure
of the paper's Fig. 9 pseudo code). Both are checked to give the same command
before timing. Usage: ``python scripts/bench_rafc_tick.py [--ticks N]``.
"""
from __future__ import annotations

import argparse
import math
import sys
import time

import numpy as np


from comet_sim.controllers.registry import make_controller  # noqa: E402
from comet_sim.controllers.synthetic_plant import GaitReference  # noqa: E402
from comet_sim.experiments.loop_rafc import LoopRAFC  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=2000)
    ap.add_argument("--controller", default="rafc-preview")
    a = ap.parse_args(argv)
    vec = make_controller(a.controller)
    ref = GaitReference()(np.arange(a.ticks + vec.horizon + 1) * vec.ts)
    rng = np.random.default_rng(0)
    ys = ref[:a.ticks] + rng.normal(0, 0.01, (a.ticks, 18)) * np.tile([1, 0.1, 0.1], 6)
    vec.reset(ref[0])
    loop = LoopRAFC(vec)
    for k in range(50):                               # same command from both
        uv = vec.step(ys[k], ref[k:k + vec.horizon + 1]).u
        ul = loop.step(ys[k].tolist(), ref[k:k + vec.horizon + 1].tolist())
        assert np.allclose(uv, ul, atol=1e-9), (k, np.max(np.abs(uv - np.array(ul))))
    rl = ref.tolist()
    yl = ys.tolist()
    t0 = time.perf_counter()
    for k in range(a.ticks):
        vec.step(ys[k], ref[k:k + vec.horizon + 1])
    t_vec = (time.perf_counter() - t0) / a.ticks * 1e6
    t0 = time.perf_counter()
    for k in range(a.ticks):
        loop.step(yl[k], rl[k:k + vec.horizon + 1])
    t_loop = (time.perf_counter() - t0) / a.ticks * 1e6
    print(f"{a.controller}: one 18-joint tick, mean of {a.ticks}: vectorised {t_vec:.1f} us, "
          f"python loop {t_loop:.1f} us ({t_loop / t_vec:.1f}x); budget Ts = {vec.ts * 1e6:.0f} us")
    return 0


if __name__ == "__main__":
    sys.exit(main())

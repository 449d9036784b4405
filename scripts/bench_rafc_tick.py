#!/usr/bin/env python
"""One 18-joint RAFC control tick in microseconds: vectorised library vs a plain per-joint loop.

The reference implementation below is a straightforward Python loop over the
18 joints and the 7x7 rules (the structure of the paper's Fig. 9 pseudo code),
kept here and not in the library. Both are checked to give the same command
before timing. Usage: ``python scripts/bench_rafc_tick.py [--ticks N]``.
"""
from __future__ import annotations

import argparse
import math
import sys
import time

import numpy as np


from controllers.registry import make_controller  # noqa: E402
from controllers.synthetic_plant import GaitReference  # noqa: E402


class LoopRAFC:
    """Per-joint, per-rule Python reference of the same tick (Fig. 9 order)."""

    def __init__(self, vec):
        self.v = vec
        self.theta = [list(map(float, vec.theta0[j])) for j in range(vec.n)]
        self.u_fb = [0.0] * vec.n
        self.e_prev = [None] * vec.n

    @staticmethod
    def _mf(x):
        c = [-1 + i / 3 for i in range(7)]
        x = min(max(x, -1.0), 1.0)
        return [max(0.0, 1.0 - abs(x - ci) * 3.0) for ci in c]

    def step(self, y, r):
        v, u = self.v, [0.0] * self.v.n
        for j in range(v.n):
            e = r[0][j] - y[j]
            edot = 0.0 if self.e_prev[j] is None else (e - self.e_prev[j]) / v.ts
            self.e_prev[j] = e
            m1, m2 = self._mf(v.se[j] * e), self._mf(v.sd[j] * edot)
            num = [m1[a] * m2[b] for a in range(7) for b in range(7)]
            den = sum(num)
            xi = [w / den for w in num]
            e_bar = v.se[j] * (v.btp[j, 0] * e + v.btp[j, 1] * edot)
            th = self.theta[j]
            nrm = math.sqrt(sum(t * t for t in th))
            s = v.sigma0[j] * min(max(nrm / v.M0[j] - 1.0, 0.0), 1.0)
            g = v.ts * v.gamma[j]
            th = [t + g * (x * e_bar - s * t) for t, x in zip(th, xi)]
            self.theta[j] = th
            du = v.os[j] * sum(t * x for t, x in zip(th, xi))
            uh = v.eta[j] * (r[v.d[j]][j] - y[j])
            cand = min(max(self.u_fb[j] + du, -1.0), 1.0)
            tot = cand + uh
            if not (abs(tot) > 1.0 and (du > 0) == (tot > 0) and du != 0):
                self.u_fb[j] = cand
            u[j] = min(max(self.u_fb[j] + uh, -1.0), 1.0)
        return u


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
        uv = vec.step(ys[k], ref[k:k + vec.horizon + 1])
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

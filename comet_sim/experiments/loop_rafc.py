"""A plain per-joint, per-rule Python RAFC tick: the reference that benchmark (b) times and checks.

It is a straightforward loop over the 18 joints and the 7 x 7 rules, in the order
of the paper's Fig. 9 pseudo code (the incremental adaptation form, without the
projection), reading its parameters from a vectorised
:class:`comet_sim.controllers.rafc.RAFC`. ``comet-sim bench`` checks that both give
the same command before timing them.
"""
from __future__ import annotations

import math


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

"""Plug your own joint controller into the closed loop (the Controller protocol).

A controller has ``name``, ``horizon`` (its look-ahead p: it is given the
reference rows r(k) .. r(k+p)), ``reset(y0)`` and ``step(y, r)`` returning a
``StepResult(u, u_fb, u_hyd)`` (the command and its feedback and delay-compensation
parts; a bare array is taken as u) for the 18 joints (sensor units: shoulder rad, thigh/shank cylinder metres; u is the
normalised valve command in [-1, 1]). This one is a proportional law on the
error one step ahead, compared with the model-based floor at the same look-ahead.

    python examples/custom_controller.py --duration 20
"""
import argparse

import numpy as np

import comet_sim as cs


class LookAheadP:
    """u = K [r(k+1) - y(k)], with one gain per joint type (shoulder, thigh, shank)."""

    name = "my-p@1"
    horizon = 1

    def __init__(self, gains=(1.5, 30.0, 30.0)):
        self.k = np.tile(gains, 6)

    def reset(self, y0):
        pass

    def step(self, y, r):
        u = np.clip(self.k * (r[1] - y), -1.0, 1.0)
        return cs.StepResult(u, u, np.zeros(18))     # all feedback, no delay-compensation part


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=20.0)
    args = ap.parse_args(argv)
    mine = LookAheadP()
    assert isinstance(mine, cs.Controller)     # the protocol is runtime-checkable
    cfg = cs.walk_config(duration=args.duration)
    for name, ctrl in (("my-p@1", mine), ("mbc@1", cs.make_controller("mbc@1"))):
        m = cs.compute_metrics(cs.run_walk(cfg, controller=ctrl))
        rms = m["tracking_rms_deg"]
        print(f"{name:8s} {m['status']:4s} RMS shoulder {rms['shoulder']:.2f} thigh {rms['thigh']:.2f} "
              f"shank {rms['shank']:.2f} deg")


if __name__ == "__main__":
    main()

"""MEMS gyroscope targets at their honest measured levels, plus timestep and Theta bounds.

Runs here are 10 time units with the window [5, 10] (variation 0.1, seed 0,
the CLI defaults otherwise) to keep the suite fast; the 30-unit numbers of
the targets are measured by scripts/mems_targets.py. Measured here
(x / y):

==================  =================  ==================  =================
run                 RMS error          max |e| in window   input TV
==================  =================  ==================  =================
fuzzy-sc-tanh f1    0.00571 / 0.00385  0.0194 / 0.0087     6.8e3 / 9.2e3
fuzzy-sc      f1    0.00476 / 0.00299  0.0178 / 0.0061     3.5e6 / 3.7e6
fuzzy         f1    0.0739  / 0.0727   0.156  / 0.157      8.0e3 / 1.0e4
fuzzy-sc-tanh f2    0.00667 / 0.00375  0.0220 / 0.0096     1.6e4 / 3.2e4
fuzzy         f2    0.0655  / 0.0709   0.157  / 0.185
==================  =================  ==================  =================

The bounds below are these levels with about 15 % room for platform
floating-point differences, and never looser than the targets.
The f2-large ordering and seeds 1-5 run here too (15 s together on this 2-core machine); the
30-unit runs over 20 seeds are ``python scripts/mems_targets.py``.
"""
from __future__ import annotations

import functools

import numpy as np
import pytest

import comet_sim.sim.gyro as mems

H0 = mems.GyroConfig().timestep


def run(controller: str, disturbance: str = "f1", timestep: float = H0, seed: int = 0):
    return _run(controller, disturbance, timestep, seed)   # one cache key per scenario


@functools.lru_cache(maxsize=None)
def _run(controller: str, disturbance: str, timestep: float, seed: int):
    cfg = mems.GyroConfig(controller=controller, disturbance=disturbance, duration=10.0, t0=5.0,
                          timestep=timestep, seed=seed)
    return mems.simulate(cfg, record_theta_every=400)


def rms(*a):
    return run(*a).metrics["rms_error_nd"]


def test_timestep_halving_changes_rms_below_2_percent():
    r1, r2 = rms("fuzzy-sc-tanh", "f1", H0), rms("fuzzy-sc-tanh", "f1", H0 / 2)
    for k in "xy":
        assert abs(r1[k] - r2[k]) / r2[k] < 0.02, (k, r1, r2)   # measured 0.2 % on both axes


def test_theta_bounded_over_run():
    for v in ("fuzzy-sc-tanh", "fuzzy"):
        th = np.abs(run(v).arrays["theta"]).max(axis=(1, 2))
        half = len(th) // 2
        assert np.all(np.isfinite(th))
        assert th[half:].max() <= 1.2 * th[:half].max()      # no drift after the transient
        assert th.max() < 2500                                 # measured 1100 (tanh), 1690 (fuzzy)


@pytest.mark.parametrize("dist,bound", [("f1", (0.0066, 0.0045)), ("f2", (0.0077, 0.0044))])
def test_compensator_tracks_almost_zero(dist, bound):
    th, fz = rms("fuzzy-sc-tanh", dist), rms("fuzzy", dist)
    for i, k in enumerate("xy"):
        assert th[k] <= min(0.02, bound[i]), (k, th)            # target 0.02
        assert th[k] <= 0.2 * fz[k], (k, th, fz)                # target 0.2x fuzzy
        assert th[k] <= 0.12 * fz[k], (k, th, fz)               # measured 0.05-0.10


@pytest.mark.parametrize("dist", ["f1", "f2"])
def test_fuzzy_alone_bounded_around_paper_level(dist):
    r = run("fuzzy", dist)
    assert not r.diverged
    m = r.metrics
    for k in "xy":
        # measured RMS 0.065-0.074; the error envelope (max |e|) 0.16-0.19, the paper's "around 0.2"
        assert 0.05 <= m["rms_error_nd"][k] <= 0.09, m["rms_error_nd"]
        assert 0.12 <= m["max_abs_error_window_nd"][k] <= 0.25, m["max_abs_error_window_nd"]


def test_tanh_chatters_less_than_sgn():
    tvt = run("fuzzy-sc-tanh").metrics["input_total_variation_nd"]
    tvs = run("fuzzy-sc").metrics["input_total_variation_nd"]
    r = rms("fuzzy-sc")
    for k in "xy":
        assert tvt[k] < 0.01 * tvs[k], (tvt, tvs)               # measured 0.2 %
        assert r[k] <= 0.0055                                   # sgn tracks as well (0.0048 / 0.0030)


def test_variation_other_seeds():
    worst = max(max(rms("fuzzy-sc-tanh", "f1", H0, s).values()) for s in range(1, 6))
    assert worst <= 0.03          # target; 30-unit runs over 20 seeds: worst 0.0046


def test_ordering_under_f2_large():
    th, fz = rms("fuzzy-sc-tanh", "f2-large"), rms("fuzzy", "f2-large")
    for k in "xy":   # measured 0.0099 / 0.0051 against 0.074 / 0.064
        assert th[k] <= 0.012 and th[k] <= 0.2 * fz[k]

r"""The fair controller benchmark: scenario sets, the long-run score, and one scored run.

Fairness rules (docs/benchmark.md):

* **Same information.** Controllers are compared at the same look-ahead p of
  the reference (``family@p``, :mod:`comet_sim.controllers.registry`).
* **Same tuning budget.** ``scripts/tune.py`` gives every family and look-ahead
  the same number of evaluations.
* **Long runs.** A candidate is scored on runs of :data:`SCORE_DURATION_S`
  (240 s; at least 120 s) by the RMS over their *second half*
  (:func:`second_half_rms`), so adaptation that drifts is penalised.
* **Held-out scenarios.** Tuning uses :data:`TRAINING_SEEDS`; results are
  reported on :data:`HELDOUT_SEEDS`, drawn from the same ranges
  (:data:`SCENARIO_RANGES`) with other seeds. :func:`check_disjoint` refuses
  a held-out set that shares a scenario with the training set.

A drawn scenario (:func:`draw_scenario`) varies payload, supply pressure,
friction, terrain (flat or rough +-3 cm), the valve dead zone, and the valve
delay and lag (+-20 % around the nominal, which the controllers do not know).
Seed 0 is the nominal default walk (:func:`nominal_scenario`).
"""
from __future__ import annotations

import math
from typing import Mapping

import numpy as np

from comet_sim.base.config import ConfigError
from comet_sim.base.constants import JOINT_TYPES
from comet_sim.sim.metrics import window_rms          # the RMS the run metrics use (re-exported)

__all__ = ["SCENARIO_RANGES", "TRAINING_SEEDS", "HELDOUT_SEEDS", "SCORE_DURATION_S", "MIN_SCORE_DURATION_S",
           "FAIL_PENALTY_DEG",
           "LONG_RUN_S", "MISMATCH_CASES", "mismatch_scenario",
           "JOINT_TYPE_NAMES", "nominal_scenario", "draw_scenario", "scenario_set", "check_disjoint",
           "second_half_rms", "window_rms", "score_run"]

JOINT_TYPE_NAMES = JOINT_TYPES            # (shoulder, thigh, shank): the hydraulics module's names

#: Ranges of the drawn scenarios: key -> (low, high) uniform, or a tuple of choices.
SCENARIO_RANGES: dict = {
    "payload": (0.0, 300.0),            # kg
    "supply_pressure": (10.0, 14.0),    # MPa
    "friction": (0.5, 0.8),
    "terrain": ("flat", "rough"),       # rough: +-3 cm heightfield
    "dead_zone": (0.08, 0.15),          # fraction of the command
    "delay_scale": (0.8, 1.2),          # valve delay / nominal
    "lag_scale": (0.8, 1.2),            # valve lag / nominal
}

#: Seeds of the tuning set (0 = the nominal default walk) and of the held-out set.
TRAINING_SEEDS = (0, 101)
HELDOUT_SEEDS = (201, 202, 203, 204, 205, 206)

#: length of a scored run [s]: its second half (2-4 min) shows adaptation that drifts
#: within minutes (the protocol's minimum is 120 s)
SCORE_DURATION_S = 240.0
MIN_SCORE_DURATION_S = 120.0
#: the long run of the no-drift check [s]
LONG_RUN_S = 600.0

#: One plant mismatch per case (scenario keys; unknown to the controllers), for the
#: comparison of adaptive RAFC with its fixed-table twin. ``pressure_drop``: the
#: supply drops by 30 % (14 -> 9.8 MPa) at mid-run.
MISMATCH_CASES: dict = {
    "nominal": {},
    "payload 300 kg": {"payload": 300.0},
    "supply 10 MPa": {"supply_pressure": 10.0},
    "dead zone 0.15": {"dead_zone": 0.15},
    "delay +20 %": {"delay_scale": 1.2},
    "delay -20 %": {"delay_scale": 0.8},
    "lag +20 %": {"lag_scale": 1.2},
    "lag -20 %": {"lag_scale": 0.8},
    "friction 0.5": {"friction": 0.5},
    "rough +-3 cm": {"terrain": "rough"},
    "pressure drop 30 % mid-run": {"faults": [{"kind": "pressure_drop", "time": 0.5, "value": 9.8}]},
}
#: score of a run that falls, diverges or is refused [deg, every joint type]
FAIL_PENALTY_DEG = 1.0e3


def nominal_scenario() -> dict:
    """The default walk's scenario keys (flat, no payload, 14 MPa, nominal valves, seed 0)."""
    return {"seed": 0}


def draw_scenario(seed: int) -> dict:
    """Scenario keys (walk_config) drawn from :data:`SCENARIO_RANGES` with ``seed``; 0 = nominal.

    The values are rounded to 3 decimals so that the scenario reads well in
    reports; the terrain heightfield uses the same seed.
    """
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ConfigError("seed", f"{seed!r}: allowed integers >= 0")
    if seed == 0:
        return nominal_scenario()
    rng = np.random.default_rng(int(seed))
    out: dict = {"seed": int(seed)}
    for key, rg in SCENARIO_RANGES.items():
        if isinstance(rg[0], str):
            out[key] = rg[int(rng.integers(len(rg)))]
        else:
            out[key] = round(float(rng.uniform(rg[0], rg[1])), 3)
    return out


def mismatch_scenario(case: str, duration: float) -> dict:
    """Scenario keys of a :data:`MISMATCH_CASES` case for a run of ``duration`` s (fault times
    given as a fraction of the run are scaled to it)."""
    keys = dict(MISMATCH_CASES[case])
    if "faults" in keys:
        keys["faults"] = [dict(f, time=f["time"] * duration) for f in keys["faults"]]
    return keys


def scenario_set(seeds) -> list[dict]:
    """The scenarios of a list of seeds."""
    return [draw_scenario(int(s)) for s in seeds]


def _key(sc: Mapping) -> tuple:
    from comet_sim.sim.scenario import walk_config
    d = walk_config(dict(sc)).to_dict()
    d.pop("controller", None)
    d.pop("lookahead", None)
    d.pop("controller_params", None)
    d.pop("duration", None)
    if d.get("terrain") == "flat" and not d.get("sensor_noise"):
        d.pop("seed", None)          # the seed shapes only the terrain and the sensor noise: here neither
    return tuple(sorted((k, repr(v)) for k, v in d.items()))


def check_disjoint(training: list[Mapping], heldout: list[Mapping]) -> None:
    """Raise ConfigError if a held-out scenario equals a training scenario: the same seed, or the
    same keys (a seed that shapes nothing, on flat ground without sensor noise, does not count)."""
    tkeys = {_key(s): i for i, s in enumerate(training)}
    tseeds = {int(s.get("seed", 0)) for s in training}
    for j, s in enumerate(heldout):
        if int(s.get("seed", 0)) in tseeds:
            raise ConfigError("heldout", f"held-out scenario {j} uses seed {s.get('seed', 0)}, which the "
                                         "training set uses; allowed: seeds disjoint from the training set")
        if _key(s) in tkeys:
            raise ConfigError("heldout", f"held-out scenario {j} equals training scenario {tkeys[_key(s)]}; "
                                         "allowed: scenarios the tuning never saw")


def second_half_rms(res) -> dict:
    """Tracking RMS [deg] per joint type over the second half of the scenario's duration."""
    return window_rms(res, 0.5 * res.cfg.duration, math.inf)


def score_run(job: tuple) -> dict:
    """One scored run (picklable, for worker processes).

    ``job = (controller, lookahead, params_table, scenario_keys, duration)``;
    returns per-type second-half RMS [deg], :data:`FAIL_PENALTY_DEG` on every
    type for a fall, a divergence or a refused parameter set.
    """
    controller, lookahead, table, scenario, duration = job
    from comet_sim.sim.scenario import walk_config
    from comet_sim.sim.walk import run_walk
    fail = {t: FAIL_PENALTY_DEG for t in JOINT_TYPE_NAMES}
    try:
        cfg = walk_config(dict(scenario), controller=controller, lookahead=lookahead,
                          duration=duration, controller_params=table or None)
        with np.errstate(all="ignore"):
            res = run_walk(cfg)
    except (ConfigError, FloatingPointError, ValueError):
        return fail
    if res.status != "ok":
        return fail
    sc = second_half_rms(res)
    return {t: (v if v is not None and np.isfinite(v) else FAIL_PENALTY_DEG) for t, v in sc.items()}

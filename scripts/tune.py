#!/usr/bin/env python
r"""The tuning protocol of the controller benchmark (docs/benchmark.md).

Every controller family (``pid``, ``fuzzy-fixed``, ``rafc``, ``mbc``) at every
look-ahead level (``0``, ``1``, ``d``) is tuned with **the same budget**:
``--budget`` evaluations (default 30) of one deterministic search, started
from the family's dataclass field defaults (never from committed tuned
values, so a re-run reproduces them).

Evaluation
----------
One evaluation of a candidate runs it on every scenario of the **training
set** (:data:`comet_sim.experiments.benchmark.TRAINING_SEEDS`: the nominal default walk
and one drawn scenario) for ``--duration`` s (default 240; the protocol's
minimum is 120) and scores, per joint type, the mean over the scenarios of the
tracking RMS [deg] over the **second half** of each run
(:func:`comet_sim.experiments.benchmark.second_half_rms`), so drift is penalised. A fall,
a divergence or a refused set scores 1000 deg.

Search
------
A coordinate pattern search on a log grid. Each parameter is per joint type;
one closed-loop run scores all three types, and each type keeps its own best.
In turn, for each tuned parameter, the two candidates ``x * s`` and ``x / s``
(integers such as the preview d: ``d +- step``) are evaluated (only the first
when one evaluation of the budget is left); after a sweep over all parameters the combined per-type centre is re-scored in one
joint evaluation (the joints couple through the body: one type's own winner
can hurt another type) and is accepted only if it improves on the sweep's
reference, by the mean over the three types of log(new / old); otherwise the
sweep is undone. The step shrinks ``s -> sqrt(s)`` (``step -> ceil(step / 2)``)
after a sweep that was undone or did not move. The search stops when the
budget is spent: every family and level gets exactly ``--budget``
evaluations, whatever its number of parameters. The result is the best
*evaluated* point by the same joint criterion, with its measured scores.

Tuned parameters (:data:`SPACES`):

* ``pid``: kp, ki, kd, and eta (the eq. 15 look-ahead term; at p = 0 it is a
  second proportional gain on r(k), which the search may use or not);
* ``fuzzy-fixed``: eta, out_scale, e_scale;
* ``rafc``: eta, out_scale, gamma, sigma0 and the projection bound of the
  adapted part, adaptation_bound (positional form; M0 at its field default);
* ``mbc``: kp, ki (the nominal plant is fixed: it is what the designer knows);
* at level ``d`` every family also tunes its preview d (``tuned_preview``).

After tuning, the held-out report of ``comet-sim compare --suite heldout``
(or ``--heldout`` here) scores every tuned set on
:data:`comet_sim.experiments.benchmark.HELDOUT_SEEDS`, scenarios the search never saw;
``--heldout-seeds`` that overlap the training seeds are refused (exit 2).

Usage::

    python scripts/tune.py                          # all families and levels; print the Python table
    python scripts/tune.py --only rafc@d --budget 8
    python scripts/tune.py --write tuned.json       # also write the results as JSON
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import signal
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Callable

import numpy as np

from comet_sim.experiments.benchmark import (FAIL_PENALTY_DEG, HELDOUT_SEEDS, JOINT_TYPE_NAMES, MIN_SCORE_DURATION_S,
                                 SCORE_DURATION_S, TRAINING_SEEDS, check_disjoint, scenario_set, score_run)
import comet_sim.base.signals as signals
from comet_sim.base.config import ConfigError, to_dict
from comet_sim.base.constants import CONTROL_PERIOD
from comet_sim.base.progress import Progress
from comet_sim.controllers.rafc import fam_table_pi
from comet_sim.controllers.registry import (FAMILIES, LOOKAHEAD_LEVELS, MBCParams, PIDParams, RAFCParams,
                                  family_switches, make_controller)

THETA0_NORM = float(np.linalg.norm(fam_table_pi()))
TS = CONTROL_PERIOD

#: family -> {parameter: (lo, hi, kind)}; kind "log" (multiplicative) or "int" (additive)
SPACES = {
    "pid": {"kp": (1e-2, 1e3, "log"), "ki": (1e-3, 1e3, "log"), "kd": (1e-5, 1e2, "log"),
            "eta": (1e-2, 1e3, "log")},
    "fuzzy-fixed": {"eta": (1e-2, 1e3, "log"), "out_scale": (1e-4, 1.0, "log"),
                    "e_scale": (1e-3, 1e3, "log")},
    "rafc": {"eta": (1e-2, 1e3, "log"), "out_scale": (1e-4, 1.0, "log"),
             "gamma": (1e-2, 1e5, "log"), "sigma0": (1e-5, 1e1, "log"),
             "adaptation_bound": (0.1, 1e3, "log")},
    "mbc": {"kp": (1e-2, 30.0, "log"), "ki": (1e-3, 30.0, "log")},
}
PREVIEW_SPACE = {"tuned_preview": (0, 16, "int")}
#: Starting values that differ from the dataclass field defaults. The PID
#: starts where the RAFC scale factors were derived (controllers/rafc.py): the
#: loop crossover wc = 1.45 / 2.6 / 2.7 rad/s on a velocity source of speed
#: v_max behind the dead zone gives kp = wc (1 - dz) / v_max and an integral
#: corner at wc/4 (ki = kp wc / 4); every family's eq. 15 term starts at the
#: same eta (the eta fields default to 0 or to hand-set values, and a
#: multiplicative search cannot leave 0).
_WC, _VMAX = (1.45, 2.6, 2.7), (1.0, 0.08, 0.08)
_KP = tuple(w * 0.9 / v for w, v in zip(_WC, _VMAX))
START = {
    "pid": dict(kp=_KP, ki=tuple(k * w / 4 for k, w in zip(_KP, _WC)), kd=(1e-3, 1e-3, 1e-3),
                eta=(2.2, 11.7, 12.2)),
    "fuzzy-fixed": dict(eta=(2.2, 11.7, 12.2)),
    "rafc": dict(eta=(2.2, 11.7, 12.2), adaptation_form="positional", adaptation_bound=(8.0, 8.0, 8.0)),
    "mbc": {},
}
_TYPES = {"pid": PIDParams, "fuzzy-fixed": RAFCParams, "rafc": RAFCParams, "mbc": MBCParams}


def start_params(family: str):
    """The fixed starting point of a family's search, with the switches its family fixes
    (fuzzy-fixed: adaptation off), so every candidate is one the family can run."""
    return dataclasses.replace(_TYPES[family](**START[family]), **family_switches(family))


class Evaluator:
    """Mean second-half RMS per type over the training scenarios, runs in ``workers`` processes."""

    def __init__(self, scenarios: list[dict], duration: float, workers: int = 2):
        self.scenarios, self.duration = scenarios, float(duration)
        self.pool = ProcessPoolExecutor(workers) if workers > 1 else None
        self.runs = 0

    def __call__(self, name: str, params_list: list) -> list[np.ndarray]:
        jobs = [(name, None, to_dict(p), sc, self.duration) for p in params_list for sc in self.scenarios]
        res = list(self.pool.map(score_run, jobs)) if self.pool else [score_run(j) for j in jobs]
        self.runs += len(jobs)
        out, n = [], len(self.scenarios)
        for i in range(len(params_list)):
            block = res[i * n:(i + 1) * n]
            out.append(np.array([np.mean([b[t] for b in block]) for t in JOINT_TYPE_NAMES]))
        return out

    def close(self, kill: bool = False):
        """Shut the worker processes down; ``kill``: at once (an interrupted tuning leaves none running)."""
        if self.pool:
            if kill:
                for proc in list((getattr(self.pool, "_processes", None) or {}).values()):
                    proc.terminate()
            self.pool.shutdown(wait=not kill, cancel_futures=kill)


def _with(base, values: dict):
    kw = {k: tuple(int(x) for x in v) if k == "tuned_preview" else tuple(float(f"{x:.6g}") for x in v)
          for k, v in values.items()}
    p = dataclasses.replace(base, **kw)
    if isinstance(p, RAFCParams):        # keep the discretised leakage stable (gamma sigma0 Ts < 1)
        p = dataclasses.replace(p, sigma0=tuple(float(f"{min(s, 0.9 / (g * TS)):.6g}")
                                                for s, g in zip(p.sigma0, p.gamma)))
    return p


def _valid(name, p) -> bool:
    try:
        make_controller(name, TS, p)
        return True
    except (ConfigError, ValueError):
        return False


def tune(name: str, evaluate: Callable, budget: int, step: float = 4.0, int_step: int = 4,
         log: Callable[[str], None] = print) -> tuple[object, np.ndarray, int]:
    """Coordinate pattern search of controller ``name`` (``family@level``) with ``budget`` evaluations.

    Returns ``(best params, best per-type scores, evaluations used)``.
    """
    family, level = name.split("@")
    space = dict(SPACES[family], **(PREVIEW_SPACE if level == "d" else {}))
    base = start_params(family)
    cur = {k: np.clip(np.array(getattr(base, k), dtype=float), lo, hi) for k, (lo, hi, _) in space.items()}
    if level == "d":
        cur["tuned_preview"] = np.array([6.0, 5.0, 5.0])    # the delay plus two periods (mbc.lead_steps)
    used = 0
    seen: list = []                           # every evaluated point and its scores

    def score(cands):
        nonlocal used
        ps = [_with(base, c) for c in cands]
        valid = [_valid(name, p) for p in ps]
        ok = [p for p, v in zip(ps, valid) if v]
        res = iter(evaluate(name, ok) if ok else [])
        used += len(cands)
        out = [next(res) if v else np.full(3, FAIL_PENALTY_DEG) for v in valid]
        seen.extend((dict((k, v.copy()) for k, v in c.items()), sc) for c, sc in zip(cands, out))
        return out

    best = score([cur])[0]
    log(f"[{name}] start -> {np.round(best, 3).tolist()}")
    s, si = step, int_step
    while used < budget:
        moved = False
        ref, ref_cur = best.copy(), {k: v.copy() for k, v in cur.items()}
        for k in space:
            if used >= budget:
                break
            lo, hi, kind = space[k]
            cands = []
            for m in ((si, -si) if kind == "int" else (s, 1 / s)):
                c = {kk: v.copy() for kk, v in cur.items()}
                c[k] = np.clip(cur[k] + m if kind == "int" else cur[k] * m, lo, hi)
                cands.append(c)
            cands = cands[:budget - used]          # the last evaluation of the budget: one direction
            for c, sc in zip(cands, score(cands)):
                better = sc < best
                if better.any():
                    best = np.where(better, sc, best)
                    cur[k] = np.where(better, c[k], cur[k])
                    moved = True
        if moved and used < budget:
            joint = score([cur])[0]           # the combined centre, in one joint evaluation
            if np.mean(np.log(joint / ref)) < 0:
                best = joint                  # the joints couple: accept only a joint improvement
            else:
                cur, best, moved = ref_cur, ref, False
        if not moved:
            s, si = math.sqrt(s), max(1, math.ceil(si / 2))
        log(f"[{name}] {used}/{budget} evals: " + ", ".join(
            f"{k}={np.array2string(np.asarray(v), precision=4)}" for k, v in cur.items())
            + f" -> {np.round(best, 3).tolist()}")
    # the result is an evaluated point: the best one by the joint criterion (an
    # unconfirmed last sweep is not returned on per-type evidence alone)
    point, sc = min(seen, key=lambda ps: float(np.mean(np.log(ps[1]))))
    return _with(base, point), sc, used


def _py(p) -> str:
    d = to_dict(p)
    return f"{type(p).__name__}(" + ", ".join(f"{k}={v!r}" for k, v in d.items()) + ")"


def main(argv=None) -> int:
    names = [f"{f}@{lv}" for f in FAMILIES for lv in LOOKAHEAD_LEVELS]
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", action="append", choices=names, help="tune only these (repeatable)")
    ap.add_argument("--budget", type=int, default=30, help="evaluations per family and level (default 30)")
    ap.add_argument("--duration", type=float, default=SCORE_DURATION_S,
                    help="simulated seconds per run, >= 120 (default 240)")
    ap.add_argument("--train-seeds", type=int, nargs="+", default=list(TRAINING_SEEDS))
    ap.add_argument("--heldout-seeds", type=int, nargs="+", default=list(HELDOUT_SEEDS))
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--write", type=Path, help="write the tuned sets and the record as JSON")
    args = ap.parse_args(argv)
    try:
        if args.duration < MIN_SCORE_DURATION_S:
            raise ConfigError("duration", f"{args.duration:g} s: allowed >= {MIN_SCORE_DURATION_S:g} s "
                                          "(long runs, scored on their second half)")
        if args.budget < 3:
            raise ConfigError("budget", f"{args.budget}: allowed >= 3")
        for key, seeds in (("train_seeds", args.train_seeds), ("heldout_seeds", args.heldout_seeds)):
            if len(set(seeds)) != len(seeds):        # a seed twice would weigh its scenario twice
                raise ConfigError(key, f"{seeds}: each seed once")
        train, held = scenario_set(args.train_seeds), scenario_set(args.heldout_seeds)
        check_disjoint(train, held)
    except ConfigError as e:
        print(f"tune.py: error: {e}", file=sys.stderr)
        return 2
    ev = Evaluator(train, args.duration, args.workers)
    todo = args.only or names
    out, t0 = {}, time.time()
    bar = Progress(len(todo), "tune")
    stopped = None
    try:
        with signals.install():          # SIGINT/SIGTERM/SIGHUP: stop, and take the workers down with it
            for i, name in enumerate(todo):
                p, sc, n = tune(name, ev, args.budget, log=lambda s: print(s, file=sys.stderr))
                out[name] = {"params": to_dict(p), "train_score_deg": dict(zip(JOINT_TYPE_NAMES, sc.tolist())),
                             "evaluations": n, "python": _py(p)}
                bar.update(i + 1, name)
    except KeyboardInterrupt as e:
        stopped = getattr(e, "signum", None) or signal.SIGINT
    finally:
        bar.close()
        ev.close(kill=stopped is not None)
    if stopped is not None:
        print(f"tune.py: interrupted ({signals.name(stopped)}); nothing written", file=sys.stderr)
        return signals.exit_code(stopped)
    record = {"budget": args.budget, "duration_s": args.duration, "train_seeds": args.train_seeds,
              "heldout_seeds": args.heldout_seeds, "score": "mean over the training scenarios of the "
              "second-half tracking RMS [deg] per joint type", "wall_s": round(time.time() - t0, 1),
              "runs": ev.runs}
    for name, r in out.items():
        print(f"    {name!r}: {r['python']},  # train {np.round(list(r['train_score_deg'].values()), 3).tolist()}")
    print(f"# {json.dumps(record)}")
    if args.write:
        args.write.write_text(json.dumps({"record": record, "tuned": out}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())

#!/usr/bin/env python
r"""Fair automatic tuning of the PID baseline and of the RAFC, per joint type.

Objective
---------
``evaluate(name, [params, ...]) -> [{"shoulder": rms, "thigh": rms, "shank": rms}, ...]``:
the tracking RMS per joint type of a batch of candidates (one closed-loop run each).

* ``--plant mujoco`` (the default): the real MuJoCo plant
  (:class:`MujocoEvaluate`). A candidate runs
  ``run_walk(walk_config(controller=name, duration=D, controller_params=table))``
  on the default scenario (tetrapod, 0.0833 m/s forward, flat, friction 0.8,
  seed 0), ``table`` being the *complete* parameter set (so the score never
  depends on the committed defaults), and scores
  ``compute_metrics(...)["tracking_rms_deg"]``: the joint-angle RMS in degrees
  over all legs after the first gait cycle, the very number the walk reports
  use. A fall, a divergence or a refused parameter set scores
  ``FAIL_PENALTY_DEG`` on every type. ``--duration D`` defaults to 30 s (the
  scored window is t = 7..30 s, ~4 gait cycles); the candidates of one round
  run in ``--workers`` processes (default 2), and the results are consumed in
  stencil order, so the outcome is independent of the worker count.
* ``--plant synthetic``: the MuJoCo-free synthetic plant of
  :mod:`controllers.synthetic_plant` (:func:`~controllers.synthetic_plant.evaluate_synthetic`,
  gait-like reference, 108 s), which the controller unit tests use.

Search (the same for every controller)
--------------------------------------
Every parameter is per joint type, and one closed-loop run scores a candidate
for all three joint types at once; each type keeps its own best. On the
synthetic plant the joints are independent, so that is exact. **On the MuJoCo
plant it is an approximation**: the joints couple through the body (a leg's
tracking changes the body motion and the loads every other joint sees), so the
per-type winners of one round, picked from different runs, need not combine
into a point that scores as well as each did. To keep the search honest, the
combined centre of every round is evaluated once more in one joint run and
its scores become the new reference (``best``) for the next round; after the
search, ``--verify`` (on by default) runs the final set once more and prints
it. The search is a deterministic **pattern search on a log grid**:

* start at the dataclass field defaults (``RAFCParams()``: the derived scale
  factors and hand-set adaptation constants; ``PIDParams()``), never at the
  committed tuned values, so a re-run reproduces them;
* each round evaluates the full-factorial 3^n stencil ``x * {1/s, 1, s}`` of the
  n tuned parameters around the current centre (integers such as the
  preview d use ``d + {-step, 0, +step}``), clipped to the bounds below;
* each type moves to its best point; the combined centre is re-scored (above);
  the step shrinks ``s -> sqrt(s)`` when no type moved (and after
  ``rounds_per_step`` rounds at a step);
* it stops after ``--rounds`` rounds.

Both controllers get the same number of tuned parameters (PID: kp, ki, kd, tf;
RAFC: eta, gamma, M0, sigma0), the same stencil, the same number of rounds and
therefore the same evaluation budget (1 + rounds * 3^4 runs: 80 stencil points
and one joint re-score a round). The variants start from the tuned ``rafc``
and re-tune what their switch touches: ``rafc-preview`` the preview d
(integer, 0..``--d-max``) jointly with eta (the feed-forward of eq. 15 is about
``eta d Ts r_dot``, so the two interact); ``rafc-nocomp`` gamma, M0, sigma0;
``fuzzy-fixed`` eta. Everything is deterministic, so a re-run reproduces the
numbers (``--rounds``, ``--duration`` and the plant being equal). With
``--only`` leaving ``rafc`` out, the variants start from the committed
``DEFAULT_PARAMS["rafc"]`` instead.

Usage::

    python scripts/tune.py                    # MuJoCo plant: all variants; print TOML
    python scripts/tune.py --plant synthetic  # the synthetic plant
    python scripts/tune.py --only pid --rounds 4
    python scripts/tune.py --out tuned.toml   # also write the TOML tables
"""
from __future__ import annotations

import argparse
import dataclasses
import itertools
import math
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from comet_sim.config import ConfigError, to_dict  # noqa: E402
from controllers.registry import PIDParams, RAFCParams, default_params, make_controller  # noqa: E402
from controllers.rafc import fam_table_pi  # noqa: E402
from controllers.synthetic_plant import TYPE_NAMES, evaluate_synthetic  # noqa: E402

THETA0_NORM = float(np.linalg.norm(fam_table_pi()))
#: score of a candidate that falls, diverges or is refused (deg, every type)
FAIL_PENALTY_DEG = 1.0e3
TS = 0.06

#: Tuned parameters and their bounds per controller: name -> (lo, hi, kind);
#: kind "log" (multiplicative stencil) or "int" (additive stencil).
SPACES = {
    "pid": {"kp": (1e-2, 1e3, "log"), "ki": (1e-3, 1e3, "log"), "kd": (1e-4, 1e2, "log"),
            "tf": (0.01, 2.0, "log")},
    "rafc": {"eta": (1e-2, 1e3, "log"), "gamma": (1e-2, 1e6, "log"),
             "M0": (THETA0_NORM * 1.001, 1e3, "log"), "sigma0": (1e-5, 1e2, "log")},
}
# the variants re-tune, around the tuned ``rafc``, the parameters their switch touches
SPACES["rafc-preview"] = {"eta": SPACES["rafc"]["eta"], "tuned_preview": (0, 25, "int")}
SPACES["rafc-nocomp"] = {k: v for k, v in SPACES["rafc"].items() if k != "eta"}
SPACES["fuzzy-fixed"] = {"eta": SPACES["rafc"]["eta"]}

#: ``evaluate(name, [params, ...]) -> [scores, ...]`` (scores: type name -> RMS)
Evaluate = Callable[[str, Sequence[object]], list]


# --- plants -----------------------------------------------------------------------------------
def synthetic_evaluate(name: str, params_list: Sequence[object]) -> list:
    """The synthetic plant (:func:`controllers.synthetic_plant.evaluate_synthetic`), serially."""
    out = []
    for p in params_list:
        try:
            with np.errstate(all="ignore"):
                out.append(evaluate_synthetic(make_controller(name, TS, p)))
        except (ConfigError, FloatingPointError, ValueError):
            out.append({t: np.inf for t in TYPE_NAMES})
    return out


def _mujoco_one(job: tuple) -> dict:
    """One MuJoCo walk of the default scenario (runs in a worker process)."""
    name, table, duration = job
    from comet_sim.scenario import walk_config
    from comet_sim.walk import compute_metrics, run_walk
    fail = {t: FAIL_PENALTY_DEG for t in TYPE_NAMES}
    try:
        with np.errstate(all="ignore"):
            m = compute_metrics(run_walk(walk_config(controller=name, duration=duration,
                                                     controller_params=table)))
    except (ConfigError, FloatingPointError, ValueError):
        return fail
    if m["status"] != "ok":
        return fail
    rms = m["tracking_rms_deg"]
    return {t: (float(rms[t]) if rms[t] is not None and np.isfinite(rms[t]) else FAIL_PENALTY_DEG)
            for t in TYPE_NAMES}


class MujocoEvaluate:
    """The real plant: ``run_walk`` on the default scenario, ``duration`` s, in ``workers`` processes.

    Each candidate is passed as its complete parameter table (``to_dict``), so the
    score does not depend on the committed ``DEFAULT_PARAMS``. ``pool.map``
    keeps the order of the batch, so the search is deterministic whatever the
    worker count.
    """

    def __init__(self, duration: float = 30.0, workers: int = 2):
        self.duration, self.workers = float(duration), int(workers)
        self._pool = ProcessPoolExecutor(self.workers) if self.workers > 1 else None

    def __call__(self, name: str, params_list: Sequence[object]) -> list:
        jobs = [(name, to_dict(p), self.duration) for p in params_list]
        if self._pool is None:
            return [_mujoco_one(j) for j in jobs]
        return list(self._pool.map(_mujoco_one, jobs))

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown()


# --- search -----------------------------------------------------------------------------------
def _objective(scores: dict) -> np.ndarray:
    v = np.array([scores.get(t, np.inf) for t in TYPE_NAMES], dtype=float)
    return np.where(np.isfinite(v), v, np.inf)


def _params(name: str, base, values: dict, ts: float = TS):
    """Parameters of ``name`` with per-type ``values`` (name -> array of 3) over ``base``."""
    kw = {}
    for k, v in values.items():
        kw[k] = tuple(int(x) for x in v) if k == "tuned_preview" else tuple(float(x) for x in v)
    if "gamma" in kw and "sigma0" in kw:   # keep the discretised leakage stable
        kw["sigma0"] = tuple(min(s, 0.9 / (g * ts)) for s, g in zip(kw["sigma0"], kw["gamma"]))
    return dataclasses.replace(base, **kw)


def _safe_params(name, base, values, ts=TS):
    try:
        p = _params(name, base, values, ts)
        make_controller(name, ts, p)        # refused sets are scored without a run
        return p
    except (ConfigError, ValueError):
        return None


def _score_batch(name, base, cands: list, ts, evaluate: Evaluate) -> list:
    ps = [_safe_params(name, base, c, ts) for c in cands]
    ok = [p for p in ps if p is not None]
    res = iter(evaluate(name, ok) if ok else [])
    return [_objective(next(res)) if p is not None else np.full(3, np.inf) for p in ps]


def tune(name: str, evaluate: Evaluate, base=None, space: dict | None = None, rounds: int = 4,
         step: float = 4.0, int_step: int = 4, rounds_per_step: int = 2, ts: float = TS,
         rescore: bool = True, log: Callable[[str], None] = print) -> tuple[object, dict, int]:
    """Pattern-search the parameters of ``space`` for controller ``name``.

    ``rescore``: evaluate each round's combined per-type centre once more and
    take its scores as the reference (the MuJoCo plant couples the joints).
    Returns ``(best params, best per-type scores, number of evaluations)``.
    """
    if base is None:   # the fixed starting point: the derived / hand-set dataclass defaults
        base = PIDParams() if name == "pid" else RAFCParams()
    space = space or SPACES[name]
    keys = list(space)
    cur = {k: np.array(getattr(base, k), dtype=float) for k in keys}
    for k, (lo, hi, kind) in space.items():
        cur[k] = np.clip(cur[k], lo, hi)
    best = _score_batch(name, base, [cur], ts, evaluate)[0]
    n_eval, s, si, at_step = 1, step, int_step, 0
    log(f"[{name}] start {_fmt(cur)} -> {np.round(best, 4).tolist()}")
    for rnd in range(rounds):
        t0 = time.time()
        prev = {k: v.copy() for k, v in cur.items()}
        centre = {k: v.copy() for k, v in cur.items()}
        moves = [(-si, 0, si) if space[k][2] == "int" else (1 / s, 1.0, s) for k in keys]
        cands = []
        for combo in itertools.product(*moves):
            if all(m in (0, 1.0) for m in combo):
                continue
            cand = {}
            for k, m in zip(keys, combo):
                lo, hi, kind = space[k]
                c = centre[k] + m if kind == "int" else centre[k] * m
                cand[k] = np.clip(c, lo, hi)
            cands.append(cand)
        scores = _score_batch(name, base, cands, ts, evaluate)
        n_eval += len(cands)
        for cand, sc in zip(cands, scores):        # stencil order: deterministic ties
            better = sc < best
            if better.any():
                best = np.where(better, sc, best)
                for k in keys:
                    cur[k] = np.where(better, cand[k], cur[k])
        moved = any(not np.array_equal(prev[k], cur[k]) for k in keys)
        if rescore:     # the combined centre, scored in one joint run
            n_eval += 1
            if moved:
                joint = _score_batch(name, base, [cur], ts, evaluate)[0]
                log(f"[{name}] round {rnd + 1}: per-type bests {np.round(best, 4).tolist()}, "
                    f"combined centre {np.round(joint, 4).tolist()}")
                best = joint
        at_step += 1
        if not moved or at_step >= rounds_per_step:
            s, si, at_step = math.sqrt(s), max(1, si // 2), 0
        log(f"[{name}] round {rnd + 1}: {_fmt(cur)} -> {np.round(best, 4).tolist()} "
            f"(evals {n_eval}, {time.time() - t0:.0f} s, next step x{s:.3g}/+{si})")
    kw = {k: (tuple(int(x) for x in v) if space[k][2] == "int" else tuple(float(f"{x:.6g}") for x in v))
          for k, v in cur.items()}
    out = dataclasses.replace(base, **kw)
    if "gamma" in kw and "sigma0" in kw:   # the leakage clamp the runs used (see _params)
        out = dataclasses.replace(out, sigma0=tuple(float(f"{min(sg, 0.9 / (g * ts)):.6g}")
                                                    for sg, g in zip(out.sigma0, out.gamma)))
    return out, dict(zip(TYPE_NAMES, best.tolist())), n_eval


def _fmt(d: dict) -> str:
    return ", ".join(f"{k}={np.array2string(np.asarray(v), precision=4)}" for k, v in d.items())


def to_toml(name: str, params, keys) -> str:
    lines = [f"[controller.{name}]"]
    for k in keys:
        v = getattr(params, k)
        lines.append(f"{k} = [{', '.join(f'{x:.6g}' if isinstance(x, float) else str(x) for x in v)}]")
    return "\n".join(lines)


def sweep_preview(d_max: int, evaluate: Evaluate, ts: float = TS) -> int:
    """Print every variant's RMS with its defaults, and rafc-preview's RMS against d."""
    from controllers.registry import CONTROLLER_NAMES
    for name in CONTROLLER_NAMES:
        sc = evaluate(name, [default_params(name)])[0]
        print(f"{name:13s} " + "  ".join(f"{t} {v:.5g}" for t, v in sc.items()))
    base = default_params("rafc-preview")
    print("\nrafc-preview, eta as tuned, d swept (same d for all types):")
    ps = [dataclasses.replace(base, tuned_preview=d) for d in range(d_max + 1)]
    for d, sc in enumerate(evaluate("rafc-preview", ps)):
        print(f"d={d:2d} ({d * ts:.2f} s) " + "  ".join(f"{t} {v:.5g}" for t, v in sc.items()))
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plant", choices=("mujoco", "synthetic"), default="mujoco")
    ap.add_argument("--only", choices=tuple(SPACES), action="append")
    ap.add_argument("--rounds", type=int, default=4)
    ap.add_argument("--duration", type=float, default=30.0,
                    help="MuJoCo plant: simulated seconds per candidate (default 30)")
    ap.add_argument("--workers", type=int, default=2, help="MuJoCo plant: parallel processes (default 2)")
    ap.add_argument("--d-max", type=int, default=25)
    ap.add_argument("--no-verify", action="store_true", help="skip the final joint run of the tuned set")
    ap.add_argument("--out", type=Path, help="also write the TOML tables here")
    ap.add_argument("--sweep-preview", action="store_true",
                    help="only measure the default rafc-preview over d = 0..d-max (eta fixed) and "
                         "every variant's RMS with its defaults; no tuning")
    args = ap.parse_args(argv)
    mujoco = args.plant == "mujoco"
    evaluate = MujocoEvaluate(args.duration, args.workers) if mujoco else synthetic_evaluate
    try:
        if args.sweep_preview:
            return sweep_preview(args.d_max, evaluate)
        which = args.only or ["pid", "rafc", "rafc-preview", "rafc-nocomp", "fuzzy-fixed"]
        SPACES["rafc-preview"]["tuned_preview"] = (0, args.d_max, "int")
        tables, results, tuned = [], {}, {}
        t0 = time.time()
        rafc_best = default_params("rafc")   # replaced by this run's result if "rafc" is tuned
        for name in which:
            base = None
            if name not in ("rafc", "pid"):
                base = dataclasses.replace(rafc_best, tuned_preview=RAFCParams().tuned_preview)
                # the ablations start from the tuned paper controller
            p, sc, n = tune(name, evaluate, base=base, rounds=args.rounds, rescore=mujoco)
            if name == "rafc":
                rafc_best = p
            results[name], tuned[name] = (sc, n), p
            tables.append(to_toml(name, p, SPACES[name]))
        wall = time.time() - t0
        how = (f"scripts/tune.py --plant {args.plant} --rounds {args.rounds}"
               + (f" --duration {args.duration:g}" if mujoco else ""))
        print(f"\n# tuned in {wall:.0f} s with {how}")
        for name, (sc, n) in results.items():
            print(f"# {name}: {n} evaluations, RMS " + ", ".join(f"{t} {v:.5g}" for t, v in sc.items()))
        if not args.no_verify:
            names = list(tuned)
            ver = [evaluate(nm, [tuned[nm]])[0] for nm in names]
            for nm, sc in zip(names, ver):
                print(f"# verify {nm} (one joint run of the final set): "
                      + ", ".join(f"{t} {v:.5g}" for t, v in sc.items()))
        text = "\n\n".join(tables)
        print(text)
        if args.out:
            args.out.write_text(text + "\n")
    finally:
        if isinstance(evaluate, MujocoEvaluate):
            evaluate.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())

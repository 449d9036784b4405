#!/usr/bin/env python
r"""Fair automatic tuning of the PID baseline and of the RAFC, per joint type.

Objective
---------
``evaluate(controller) -> {"shoulder": rms, "thigh": rms, "shank": rms}``: the
tracking RMS of r(k) - y(k) per joint type, the metric of
:func:`controllers.synthetic_plant.tracking_rms` (the one the reports use).
The built-in ``evaluate`` is :func:`controllers.synthetic_plant.evaluate_synthetic`
(synthetic plant, gait-like reference, one warm-up gait cycle then 20 scored
cycles, 108 s: long enough to see slow adaptation drift); the real MuJoCo plant plugs in later through the same callable
(:func:`tune` takes any ``evaluate``).

Search (the same for every controller)
--------------------------------------
The joints are independent and every parameter is per joint type, so the
objective is separable: one closed-loop run scores a candidate for all three
joint types at once, and each type keeps its own best. The search is a
deterministic **pattern search on a log grid**:

* start at the dataclass field defaults (``RAFCParams()``: the derived scale
  factors and hand-set adaptation constants; ``PIDParams()``), never at the
  committed tuned values, so a re-run reproduces them;
* each round evaluates the full-factorial 3^n stencil ``x * {1/s, 1, s}`` of the
  n tuned parameters around the current per-type best (integers such as the
  preview d use ``d + {-step, 0, +step}``), clipped to the bounds below;
* each type moves to its best point; the step shrinks ``s -> sqrt(s)`` when no
  type moved (and after ``rounds_per_step`` rounds at a step);
* it stops after ``--rounds`` rounds.

Both controllers get the same number of tuned parameters (PID: kp, ki, kd, tf;
RAFC: eta, gamma, M0, sigma0), the same stencil, the same number of rounds and
therefore the same evaluation budget (3^4 = 81 runs a round). The variants
start from the tuned ``rafc`` and re-tune what their switch touches:
``rafc-preview`` the preview d (integer, 0..``--d-max``) jointly with eta (the
feed-forward of eq. 15 is about ``eta d Ts r_dot``, so the two interact);
``rafc-nocomp`` gamma, M0, sigma0; ``fuzzy-fixed`` eta. Everything is deterministic,
so a re-run reproduces the numbers (``--rounds`` and the plant being equal).
With ``--only`` leaving ``rafc`` out, the variants start from the committed
``DEFAULT_PARAMS["rafc"]`` instead.

Usage::

    python scripts/tune.py                    # tune pid, rafc, rafc-preview; print TOML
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
from pathlib import Path
from typing import Callable

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from comet_sim.config import ConfigError  # noqa: E402
from controllers.registry import PIDParams, RAFCParams, default_params, make_controller  # noqa: E402
from controllers.rafc import fam_table_pi  # noqa: E402
from controllers.synthetic_plant import TYPE_NAMES, evaluate_synthetic  # noqa: E402

THETA0_NORM = float(np.linalg.norm(fam_table_pi()))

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

Evaluate = Callable[[object], dict]


def _objective(scores: dict) -> np.ndarray:
    v = np.array([scores.get(t, np.inf) for t in TYPE_NAMES], dtype=float)
    return np.where(np.isfinite(v), v, np.inf)


def _build(name: str, base, values: dict, ts: float):
    """Controller ``name`` with per-type ``values`` (name -> array of 3) over ``base``."""
    kw = {}
    for k, v in values.items():
        kw[k] = tuple(int(x) for x in v) if k == "tuned_preview" else tuple(float(x) for x in v)
    if "gamma" in kw and "sigma0" in kw:   # keep the discretised leakage stable
        kw["sigma0"] = tuple(min(s, 0.9 / (g * ts)) for s, g in zip(kw["sigma0"], kw["gamma"]))
    return make_controller(name, ts, dataclasses.replace(base, **kw))


def tune(name: str, evaluate: Evaluate, base=None, space: dict | None = None, rounds: int = 4,
         step: float = 4.0, int_step: int = 4, rounds_per_step: int = 2, ts: float = 0.06,
         log: Callable[[str], None] = print) -> tuple[object, dict, int]:
    """Pattern-search the parameters of ``space`` for controller ``name``.

    Returns ``(best params, best per-type scores, number of evaluations)``.
    """
    if base is None:   # the fixed starting point: the derived / hand-set dataclass defaults
        base = PIDParams() if name == "pid" else RAFCParams()
    space = space or SPACES[name]
    keys = list(space)
    cur = {k: np.array(getattr(base, k), dtype=float) for k in keys}
    for k, (lo, hi, kind) in space.items():
        cur[k] = np.clip(cur[k], lo, hi)
    best = _objective(_safe_eval(name, base, cur, ts, evaluate))
    n_eval, s, si, at_step = 1, step, int_step, 0
    log(f"[{name}] start {_fmt(cur)} -> {np.round(best, 6).tolist()}")
    for rnd in range(rounds):
        prev = {k: v.copy() for k, v in cur.items()}
        centre = {k: v.copy() for k, v in cur.items()}
        moves = []
        for k in keys:
            lo, hi, kind = space[k]
            moves.append([(-si, 0, si) if kind == "int" else (1 / s, 1.0, s)][0])
        for combo in itertools.product(*moves):
            if all(m in (0, 1.0) for m in combo):
                continue
            cand = {}
            for k, m in zip(keys, combo):
                lo, hi, kind = space[k]
                c = centre[k] + m if kind == "int" else centre[k] * m
                cand[k] = np.clip(c, lo, hi)
            sc = _objective(_safe_eval(name, base, cand, ts, evaluate))
            n_eval += 1
            better = sc < best
            if better.any():
                best = np.where(better, sc, best)
                for k in keys:
                    cur[k] = np.where(better, cand[k], cur[k])
        moved = any(not np.array_equal(prev[k], cur[k]) for k in keys)
        at_step += 1
        if not moved or at_step >= rounds_per_step:
            s, si, at_step = math.sqrt(s), max(1, si // 2), 0
        log(f"[{name}] round {rnd + 1}: {_fmt(cur)} -> {np.round(best, 6).tolist()} "
            f"(evals {n_eval}, next step x{s:.3g}/+{si})")
    kw = {k: (tuple(int(x) for x in v) if space[k][2] == "int" else tuple(float(f"{x:.6g}") for x in v))
          for k, v in cur.items()}
    out = dataclasses.replace(base, **kw)
    return out, dict(zip(TYPE_NAMES, best.tolist())), n_eval


def _safe_eval(name, base, values, ts, evaluate) -> dict:
    try:
        with np.errstate(all="ignore"):
            return evaluate(_build(name, base, values, ts))
    except (ConfigError, FloatingPointError, ValueError):
        return {t: np.inf for t in TYPE_NAMES}


def _fmt(d: dict) -> str:
    return ", ".join(f"{k}={np.array2string(np.asarray(v), precision=4)}" for k, v in d.items())


def to_toml(name: str, params, keys) -> str:
    lines = [f"[controller.{name}]"]
    for k in keys:
        v = getattr(params, k)
        lines.append(f"{k} = [{', '.join(f'{x:.6g}' if isinstance(x, float) else str(x) for x in v)}]")
    return "\n".join(lines)


def sweep_preview(d_max: int, evaluate: Evaluate = evaluate_synthetic, ts: float = 0.06) -> int:
    """Print every variant's RMS with its defaults, and rafc-preview's RMS against d."""
    from controllers.registry import CONTROLLER_NAMES
    for name in CONTROLLER_NAMES:
        sc = evaluate(make_controller(name, ts))
        print(f"{name:13s} " + "  ".join(f"{t} {v:.5g}" for t, v in sc.items()))
    base = default_params("rafc-preview")
    print("\nrafc-preview, eta as tuned, d swept (same d for all types):")
    for d in range(d_max + 1):
        sc = evaluate(make_controller("rafc-preview", ts, dataclasses.replace(base, tuned_preview=d)))
        print(f"d={d:2d} ({d * ts:.2f} s) " + "  ".join(f"{t} {v:.5g}" for t, v in sc.items()))
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", choices=tuple(SPACES), action="append")
    ap.add_argument("--rounds", type=int, default=4)
    ap.add_argument("--d-max", type=int, default=25)
    ap.add_argument("--out", type=Path, help="also write the TOML tables here")
    ap.add_argument("--sweep-preview", action="store_true",
                    help="only measure the default rafc-preview over d = 0..d-max (eta fixed) and "
                         "every variant's RMS with its defaults; no tuning")
    args = ap.parse_args(argv)
    if args.sweep_preview:
        return sweep_preview(args.d_max)
    which = args.only or ["pid", "rafc", "rafc-preview", "rafc-nocomp", "fuzzy-fixed"]
    SPACES["rafc-preview"]["tuned_preview"] = (0, args.d_max, "int")
    tables, results = [], {}
    t0 = time.time()
    rafc_best = default_params("rafc")   # replaced by this run's result if "rafc" is tuned
    for name in which:
        base = None
        if name not in ("rafc", "pid"):
            base = dataclasses.replace(rafc_best, tuned_preview=RAFCParams().tuned_preview)
            # the ablations start from the tuned paper controller
        p, sc, n = tune(name, evaluate_synthetic, base=base, rounds=args.rounds)
        if name == "rafc":
            rafc_best = p
        results[name] = (sc, n)
        tables.append(to_toml(name, p, SPACES[name]))
    print(f"\n# tuned in {time.time() - t0:.0f} s with scripts/tune.py --rounds {args.rounds}")
    for name, (sc, n) in results.items():
        print(f"# {name}: {n} evaluations, RMS " + ", ".join(f"{t} {v:.5g}" for t, v in sc.items()))
    text = "\n\n".join(tables)
    print(text)
    if args.out:
        args.out.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())

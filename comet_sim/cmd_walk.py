"""``comet-sim walk``, ``comet-sim compare`` and ``comet-sim report``."""
from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

from .config import ConfigError, load_toml
from .outdir import check_out_dir, claim_out_dir, make_out_dir
from .scenario import CONTROLLERS, WalkConfig, walk_config

EXIT = {"ok": 0, "fell": 1, "diverged": 1, "interrupted": 130}

#: CLI option -> WalkConfig key (None: the same name with underscores)
SCENARIO_OPTIONS = {
    "--controller": dict(choices=None, help=f"one of {', '.join(CONTROLLERS)} (default rafc)"),
    "--lookahead": dict(help="reference look-ahead p: 0, 1, d or an integer 0..20 (default: the "
                             "controller's own level: pid 0, rafc 1, rafc-preview d, mbc d)"),
    "--duration": dict(type=float, help="simulated seconds (default 60)"),
    "--speed": dict(type=float, help="walking speed [m/s] (default 0.0833, the paper's 300 m/h)"),
    "--direction": dict(help="forward or backward (default forward)"),
    "--gait": dict(help="tetrapod, wave or tripod (default tetrapod)"),
    "--stride": dict(type=float, help="body advance per gait cycle [m] (default speed x 6 s)"),
    "--step-height": dict(type=float, help="swing height [m] (default 0.10)"),
    "--yaw-rate": dict(type=float, help="turning rate [rad/s] (default 0)"),
    "--terrain": dict(help="flat or rough (default flat)"),
    "--terrain-amplitude": dict(type=float, help="rough terrain amplitude [m] (default 0.03)"),
    "--friction": dict(type=float, help="friction coefficient (default 0.8)"),
    "--payload": dict(type=float, help="payload [kg] (default 0)"),
    "--supply-pressure": dict(type=float, help="hydraulic supply pressure [MPa] (default 14)"),
    "--dead-zone": dict(type=float, help="valve dead zone, fraction of the command (default 0.1)"),
    "--seed": dict(type=int, help="random seed (default 0)"),
}


def add_scenario_options(p: argparse.ArgumentParser, with_controller: bool = True) -> None:
    for opt, kw in SCENARIO_OPTIONS.items():
        if opt == "--controller" and not with_controller:
            continue
        kw = {k: v for k, v in kw.items() if k != "choices"}
        p.add_argument(opt, default=None, **kw)
    p.add_argument("--config", default=None, help="TOML file with the same keys (underscores)")
    p.add_argument("--out", default=None, help="output directory, claimed before simulating; refused if "
                                               "another run uses it (default: a new runs/<timestamp>)")
    p.add_argument("--overwrite", action="store_true",
                   help="reuse an existing output directory (the old run's files not rewritten are removed)")
    p.add_argument("--no-rrd", action="store_true", help="skip the rerun recording")
    p.add_argument("--quiet", action="store_true", help="no progress bar or summary")


def scenario_from_args(args, **fixed) -> WalkConfig:
    """WalkConfig from ``--config`` plus command-line options (options win)."""
    data = load_toml(args.config) if args.config else {}
    over = {}
    for opt in SCENARIO_OPTIONS:
        key = opt[2:].replace("-", "_")
        if hasattr(args, key):
            over[key] = getattr(args, key)
    over.update(fixed)
    return walk_config(data, **over)


#: The files of a walking run, in the order they are put in place (metrics.json, the outcome, last).
RUN_FILES = ("timeseries.csv", "run.rrd", "report.html", "metrics.json")


def check_walk_runnable(cfg: WalkConfig) -> WalkConfig:
    """Refuse (ConfigError, exit 2) what WalkConfig lets through but cannot run: a duration
    shorter than one control period, a negative seed."""
    from .config import check_range
    from .robot import CONTROL_PERIOD
    if cfg.duration < CONTROL_PERIOD:
        raise ConfigError("duration", f"{cfg.duration:g} s is shorter than one control period "
                                      f"({CONTROL_PERIOD:g} s); allowed >= {CONTROL_PERIOD:g}")
    check_range("seed", cfg.seed, 0, 2**63 - 1)
    return cfg


def run_to_dir(cfg: WalkConfig, out: Path, *, rrd: bool = True, quiet: bool = True) -> dict:
    """Simulate ``cfg`` and write timeseries.csv, metrics.json, report.html (and run.rrd) into ``out``.

    ``out`` should be claimed first (:func:`comet_sim.outdir.claim_out_dir`); it is made if missing
    (a symbolic link there is replaced). The files are written in a hidden staging directory inside
    ``out`` and renamed into place, metrics.json last, with signals deferred meanwhile; files of a
    previous run that this one does not rewrite (run.rrd with ``rrd=False``) are removed.
    """
    from . import signals
    from .outdir import ensure_dir, publish, remove_stale, staging
    from .recording import write_walk_rrd
    from .robot import Comet3
    from .walk import compute_metrics, run_walk
    from .walk_report import render_report, write_metrics, write_timeseries
    check_walk_runnable(cfg)
    out = ensure_dir(out)
    robot = Comet3(cfg.plant_config())
    res = run_walk(cfg, quiet=quiet, robot=robot)
    with signals.deferred(), staging(out) as st:
        metrics = compute_metrics(res)
        write_timeseries(res, st / "timeseries.csv")
        write_metrics(metrics, st / "metrics.json")
        if rrd:
            write_walk_rrd(st / "run.rrd", res, robot.m, res.contact)
        render_report(st)
        written = publish(st, out, RUN_FILES, last="metrics.json")
        remove_stale(out, written)
    return metrics


def _summary(m: dict, out: Path) -> str:
    tr = m["tracking_rms_deg"]
    f = lambda v: "n/a" if v is None else f"{v:.2f}"
    s = (f"{m['controller']}: {m['status']} after {m['sim_time_s']:.1f} s; tracking RMS deg "
         f"shoulder {f(tr['shoulder'])} thigh {f(tr['thigh'])} shank {f(tr['shank'])}; "
         f"roll/pitch peak {f(m['roll_deg']['peak'])}/{f(m['pitch_deg']['peak'])} deg -> {out}")
    return s + (f"\n  cause: {m['cause']}" if m.get("cause") else "")


def _walk(args) -> int:
    from . import signals
    cfg = check_walk_runnable(scenario_from_args(args))
    with claim_out_dir(args.out, args.overwrite) as od:      # claimed before simulating
        out = od.path
        m = run_to_dir(cfg, out, rrd=not args.no_rrd, quiet=args.quiet)
    if not args.quiet or m["status"] != "ok":
        print(_summary(m, out), file=sys.stderr if m["status"] != "ok" else sys.stdout)
    if m["status"] == "interrupted" or signals.received() is not None:
        return signals.exit_code()
    return EXIT[m["status"]]


def _compare(args) -> int:
    from .walk_report import render_comparison
    base = scenario_from_args(args, controller="rafc")
    if base.controller_params:
        raise ConfigError("controller_params", "not used by compare: every controller runs with its "
                                               "own tuned defaults, so the comparison stays fair")
    out = check_out_dir(args.out, args.overwrite)
    make_out_dir(out)
    runs, worst = {}, 0
    for c in ("pid", "fuzzy-fixed", "rafc-nocomp", "rafc", "rafc-preview"):
        cfg = dataclasses.replace(base, controller=c)
        m = run_to_dir(cfg, out / c, rrd=not args.no_rrd, quiet=args.quiet)
        runs[c] = out / c
        if not args.quiet:
            print(_summary(m, out / c))
        if m["status"] == "interrupted":
            worst = 130
            break
    render_comparison(out, runs)
    if not args.quiet:
        print(f"comparison -> {out / 'comparison.html'}")
    return worst


def _report(args) -> int:
    from .outdir import check_links
    from .walk_report import render_report
    d = Path(args.dir)
    check_links(d, "dir")
    for f in ("metrics.json", "timeseries.csv"):
        if (d / f).is_symlink():
            raise ConfigError("dir", f"{d / f} is a symbolic link; give a directory written by 'comet-sim walk'")
        if not (d / f).is_file():
            raise ConfigError("dir", f"{d} has no {f}; give a directory written by 'comet-sim walk'")
    try:
        p = render_report(d)      # report.html is written atomically (a link there is replaced, not followed)
    except (ValueError, KeyError, TypeError, IndexError, AttributeError, RecursionError,
            OverflowError, UnicodeDecodeError) as e:   # json.JSONDecodeError is a ValueError
        msg = " ".join(f"{type(e).__name__}: {e}".split())[:300]
        raise ConfigError("dir", f"{d} does not hold a readable run ({msg})") from None
    print(f"report -> {p}")
    return 0


def register(sub) -> None:
    p = sub.add_parser("walk", help="a headless walking run: run.rrd, timeseries.csv, metrics.json, report.html")
    add_scenario_options(p)
    p.set_defaults(func=_walk)
    p = sub.add_parser("compare", help="pid, fuzzy-fixed, rafc-nocomp, rafc and rafc-preview on one scenario")
    add_scenario_options(p, with_controller=False)
    p.set_defaults(func=_compare)
    p = sub.add_parser("report", help="re-render DIR/report.html from a run's files")
    p.add_argument("dir", help="a run directory")
    p.set_defaults(func=_report)

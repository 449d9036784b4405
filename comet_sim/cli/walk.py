"""``comet-sim walk``, ``comet-sim compare`` and ``comet-sim report``."""
from __future__ import annotations

import argparse
import dataclasses
import typing
import sys
from pathlib import Path

from comet_sim.base.config import ConfigError, describe_range, load_toml, toml_dumps
from comet_sim.output.outdir import claim_out_dir
from comet_sim.experiments.walk import EXIT, check_walk_runnable, run_to_dir
from comet_sim.sim.scenario import WalkConfig, walk_config


#: Option metavars where the field's choices do not say it all.
_METAVAR = {"controller": "{pid,fuzzy-fixed,rafc,mbc}[@{0,1,d,N}]", "lookahead": "{0,1,d,N}"}
#: Fields that have no command-line option (tables; use --config).
_NO_OPTION = ("faults", "controller_params")


def _parse_bool(text: str) -> bool:
    v = text.strip().lower()
    if v in ("true", "1", "yes", "on"):
        return True
    if v in ("false", "0", "no", "off"):
        return False
    raise argparse.ArgumentTypeError(f"expected true or false, got {text!r}")


def number_option(kind: type, allowed) -> "typing.Callable[[str], float | int]":
    """argparse ``type`` of a numeric option: the value, or an error that names what it takes;
    ``allowed`` a field's range (lo, hi, lo_open, hi_open) or the text of the allowed values."""
    if isinstance(allowed, str):
        text = allowed
    else:
        text = f"allowed range {describe_range(*allowed)}" if allowed and any(b is not None for b in allowed[:2]) else ""

    def parse(value: str):
        try:
            return kind(value)
        except ValueError:
            what = "an integer" if kind is int else "a number"
            raise argparse.ArgumentTypeError(f"expected {what}, got {value!r}{'; ' + text if text else ''}") from None
    parse.__name__ = kind.__name__
    return parse


def field_option(cls, f: dataclasses.Field, metavars: "typing.Mapping[str, str] | None" = None) -> dict:
    """argparse keywords of field ``f`` of configuration dataclass ``cls`` (the walk's, the gyro's),
    from its type and metadata: help, range, default, choices (``metavars`` names some fields'
    values instead), and the TOML table it sits in."""
    hint = typing.get_type_hints(cls)[f.name]
    args = [a for a in typing.get_args(hint) if a is not type(None)] or [hint]
    kind = args[0] if len(args) == 1 else str
    kw: dict = {}
    if kind is bool:
        kw.update(type=_parse_bool, metavar="{true,false}")
    elif kind in (int, float):
        kw["type"] = number_option(kind, f.metadata.get("range"))
    meta = f.metadata
    text = meta.get("help", f.name.replace("_", " "))
    choices = meta.get("choices")
    if choices:
        kw["metavar"] = "{" + ",".join(map(str, choices)) + "}"
    if f.name in (metavars or {}):
        kw["metavar"] = metavars[f.name]
    rng = meta.get("range")
    extra = []
    if rng and any(b is not None for b in rng[:2]):
        extra.append(describe_range(*rng))
    default = f.default if f.default is not dataclasses.MISSING else None
    if isinstance(default, bool):
        extra.append(f"default {str(default).lower()}")
    elif isinstance(default, float):
        extra.append(f"default {default:g}")
    elif default is not None:
        extra.append(f"default {default}")
    kw["help"] = text + (f" ({'; '.join(extra)})" if extra else "")
    tab, key = meta.get("table"), meta.get("key") or f.name
    if tab:
        kw["help"] += f"; TOML [{tab}] {key}"
    return kw


#: CLI option -> argparse keywords, generated from WalkConfig's fields (the flat aliases of the tree).
SCENARIO_OPTIONS = {f"--{f.name.replace('_', '-')}": field_option(WalkConfig, f, _METAVAR)
                    for f in dataclasses.fields(WalkConfig) if f.name not in _NO_OPTION}


def add_scenario_options(p: argparse.ArgumentParser, with_controller: bool = True,
                         watch: bool | None = None) -> None:
    """The scenario options; ``watch`` (default: with the controller option, i.e. for ``walk``)
    adds the live-view and video options."""
    for opt, kw in SCENARIO_OPTIONS.items():
        if opt in ("--controller", "--lookahead") and not with_controller:   # compare: --controllers family@p
            continue
        kw = {k: v for k, v in kw.items() if k != "choices"}
        p.add_argument(opt, default=None, **kw)
    p.add_argument("--config", default=None, help="TOML file: the scenario tree ([gait], [plant], [terrain], "
                                                  "[controller], [termination], [[faults]]) or the flat keys "
                                                  "(the options' names with underscores); options win")
    p.add_argument("--out", default=None, help="output directory, claimed before simulating; refused if "
                                               "another run uses it (default: a new runs/<timestamp>)")
    p.add_argument("--overwrite", action="store_true",
                   help="reuse an existing output directory (the old run's files not rewritten are removed)")
    p.add_argument("--no-rrd", action="store_true", help="skip the rerun recording")
    p.add_argument("--quiet", action="store_true", help="no progress bar or summary")
    if not (with_controller if watch is None else watch):
        return
    g = p.add_argument_group("watching a run")
    g.add_argument("--spawn", action="store_true",
                   help="stream the recording live to a spawned rerun viewer (needs a display); run.rrd is "
                        "still written")
    g.add_argument("--connect", default=None, metavar="ADDR",
                   help="stream the recording live to a running rerun viewer or gRPC server: PORT, HOST:PORT "
                        "or rerun+http://HOST:PORT/proxy; run.rrd is still written")
    g.add_argument("--viewer", action="store_true",
                   help="open MuJoCo's passive viewer, synced each control tick and paced to real time "
                        "(needs a display; without one a line says so and the run goes on)")
    g.add_argument("--video", default=None, metavar="FILE.mp4",
                   help="render the run offscreen (EGL or OSMesa) from a camera tracking the chassis into "
                        "an H.264 mp4 (needs PyAV: pip install 'comet-sim[video]')")
    g.add_argument("--video-size", default="640x480", metavar="WxH", help="video resolution (default 640x480)")
    g.add_argument("--video-fps", type=number_option(int, "allowed 1..240"), default=30,
                   help="video frame rate [1/s] (1..240, default 30)")
    g.add_argument("--video-rrd", action="store_true",
                   help="also embed the video in run.rrd as camera/video (rendered even without --video)")


def scenario_from_args(args, data: dict | None = None, **fixed) -> WalkConfig:
    """WalkConfig from ``--config`` (``data``, where the caller has read it) plus command-line options
    (options win)."""
    if data is None:
        data = load_toml(args.config) if args.config is not None else {}
    over = {}
    for opt in SCENARIO_OPTIONS:
        key = opt[2:].replace("-", "_")
        if hasattr(args, key):
            over[key] = getattr(args, key)
    over.update(fixed)
    return walk_config(data, **over)


#: The files of a walking run, in the order they are put in place (metrics.json, the outcome, last).
def _summary(m: dict, out: Path) -> str:
    tr = m["tracking_rms_deg"]
    f = lambda v: "n/a" if v is None else f"{v:.2f}"
    s = (f"{m['controller']}: {m['status']} after {m['sim_time_s']:.1f} s; tracking RMS deg "
         f"shoulder {f(tr['shoulder'])} thigh {f(tr['thigh'])} shank {f(tr['shank'])}; "
         f"roll/pitch peak {f(m['roll_deg']['peak'])}/{f(m['pitch_deg']['peak'])} deg -> {out}")
    return s + (f"\n  cause: {m['cause']}" if m.get("cause") else "")


def _watch_options(args) -> dict:
    """run_to_dir's watching keywords from the walk options (refused, exit 2, before simulating)."""
    import re
    if args.spawn and args.connect:
        raise ConfigError("connect", "give --spawn or --connect, not both")
    if args.connect is not None and not args.connect.strip():
        raise ConfigError("connect", "an empty address; give PORT, HOST:PORT or rerun+http://HOST:PORT/proxy")
    if args.connect is not None:
        from comet_sim.output.liveview import address_error, grpc_url
        bad = address_error(grpc_url(args.connect))
        if bad:                              # malformed: bad input; one that does not answer is only told
            raise ConfigError("connect", f"{bad}; give PORT (1-65535), HOST:PORT or rerun+http://HOST:PORT/proxy")
    size = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", args.video_size or "")
    if not size or not all(16 <= int(v) <= 4096 and int(v) % 2 == 0 for v in size.groups()):
        raise ConfigError("video_size", f"{args.video_size!r}; give WxH, even numbers 16..4096 (e.g. 640x480)")
    if not 1 <= args.video_fps <= 240:
        raise ConfigError("video_fps", f"{args.video_fps}; allowed 1..240")
    if args.video_rrd and args.no_rrd:
        raise ConfigError("video_rrd", "embeds the video in run.rrd; drop --no-rrd or --video-rrd")
    video = None
    if args.video is not None:
        video = Path(args.video)
        if video.suffix.lower() != ".mp4":
            raise ConfigError("video", f"{args.video!r} must name an .mp4 file")
        if video.is_dir() or not video.parent.is_dir():
            raise ConfigError("video", f"{args.video!r}: give a file in an existing directory")
    return dict(live="spawn" if args.spawn else args.connect, viewer=args.viewer, video=video,
                video_rrd=args.video_rrd, video_size=tuple(int(v) for v in size.groups()),
                video_fps=args.video_fps)


def config_toml(cfg: WalkConfig) -> str:
    """The scenario as a complete TOML tree, each key with its help as a comment."""
    from comet_sim.base.config import flat_to_tree, to_dict
    notes = {}
    for f in dataclasses.fields(WalkConfig):
        tab, key = f.metadata.get("table"), f.metadata.get("key") or f.name
        if "help" in f.metadata:
            notes[f"{tab}.{key}" if tab else key] = f.metadata["help"]
    head = "# comet-sim walk scenario (comet-sim walk --config FILE); units SI, pressure MPa, angles deg where named\n"
    return head + toml_dumps(flat_to_tree(WalkConfig, to_dict(cfg)), comments=notes)


def _walk(args) -> int:
    import comet_sim.base.signals as signals
    cfg = check_walk_runnable(scenario_from_args(args))
    watch = _watch_options(args)                 # refused as the walk refuses them, --print-config too
    if args.print_config:                        # nothing simulated, nothing written
        sys.stdout.write(config_toml(cfg))
        return 0
    out = None
    try:
        with claim_out_dir(args.out, args.overwrite) as od:      # claimed before simulating
            out = od.path
            m = run_to_dir(cfg, out, rrd=not args.no_rrd, quiet=args.quiet, **watch)
    except KeyboardInterrupt as e:
        m = _published_metrics(out)
        if m is None or m.get("status") == "interrupted" or getattr(e, "comet_sim_stage", None) == "video":
            raise
        # the signal came while the files were written (held until they were): the run had
        # finished and its files are complete, so its outcome is the exit code
    if not args.quiet or m["status"] != "ok":
        print(_summary(m, out), file=sys.stderr if m["status"] != "ok" else sys.stdout)
    if m["status"] == "interrupted":
        return signals.exit_code()
    if signals.received() is not None:
        print(f"comet-sim: {signals.name(signals.received())} came after the run had finished; its files are "
              f"complete (status {m['status']})", file=sys.stderr)
    return EXIT[m["status"]]


def _read_metrics(path: Path) -> dict | None:
    """A metrics.json as a dict, or None where it is missing or unreadable (even too deep)."""
    import json
    try:
        m = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError, RecursionError):
        return None
    return m if isinstance(m, dict) else None


def _published_metrics(out) -> dict | None:
    """This run's metrics.json if it was published (a run directory's claim removes an old one)."""
    m = None if out is None else _read_metrics(out / "metrics.json")
    return m if m is not None and m.get("status") in EXIT else None


def _compare_names(text: str | None) -> list[str]:
    from comet_sim.experiments.compare import LEADERBOARD, canonical_names
    if text is None:
        return list(LEADERBOARD)
    parts = [n.strip() for n in text.split(",")]
    if not any(parts) or not all(parts):
        raise ConfigError("controllers", f"{text!r}: {'an empty name' if any(parts) else 'names no controller'}; "
                                         "allowed: comma-separated family@p names such as pid@0,rafc@1,mbc@d")
    try:
        return canonical_names(parts)  # unknown names: exit 2; aliases resolved, each controller once
    except ConfigError as e:
        raise ConfigError("controllers", e.reason) from None


def _compare(args) -> int:
    """The leaderboard: every controller on the scenario (default suite) or the held-out set."""
    import comet_sim.experiments.compare as lb
    data = load_toml(args.config) if args.config is not None else {}
    if data:                             # the file's controller keys would be overridden or judged as rafc's
        from comet_sim.base.config import tree_to_flat      # (the options have none: --controllers)
        origin: dict = {}
        flat = tree_to_flat(WalkConfig, data, origin)
        unset = {"controller": WalkConfig.controller, "controller_params": {}, "lookahead": None}
        for key, why in lb.NOT_USED.items():
            if key in flat and flat[key] != unset[key]:     # a --print-config file's defaults pass
                raise ConfigError(origin[key], f"not used by compare: {why}; remove it from {args.config}")
    base = scenario_from_args(args, data, controller="rafc")
    # the file's duration, where it sets one away from the walk's default (a `walk --print-config`
    # file carries 60 s, which the held-out and adaptation suites read as "their own default")
    from comet_sim.base.config import tree_to_flat as _flat
    fd = _flat(WalkConfig, data).get("duration") if data else None
    args.file_duration = None if fd is None or fd == WalkConfig.duration else fd
    import comet_sim.base.signals as signals
    names = _compare_names(args.controllers)
    check_walk_runnable(base)
    from comet_sim.experiments.sweep_cluster import check_scheduler, check_workers
    check_workers(args.workers)                  # 1..4 x the CPUs (at least 4)
    if args.scheduler is not None:
        check_scheduler(args.scheduler)          # an empty or malformed address is refused, never ignored
    if args.suite == "default":                  # options of the other suites are refused, not ignored
        for opt, v in (("workers", args.workers), ("scheduler", args.scheduler)):
            if v is not None:
                raise ConfigError(opt, f"--{opt} runs the heldout and adaptation suites on Dask; the default "
                                       "suite runs in this process: remove it, or give --suite heldout")
    if args.suite == "adaptation" and args.controllers is not None:
        raise ConfigError("controllers", f"{args.controllers!r}: the adaptation suite runs rafc against its "
                                         "fixed-table twin (choose the look-ahead with --level); remove it")
    if args.level is not None and args.suite != "adaptation":
        raise ConfigError("level", f"{args.level!r}: --level is the adaptation suite's look-ahead of rafc; "
                                   "give --suite adaptation, or remove it")
    if args.suite == "adaptation":
        from comet_sim.controllers.registry import resolve_controller
        args.level = "d" if args.level is None else args.level
        try:
            resolve_controller("rafc", args.level)   # a bad --level: exit 2 before anything is claimed
        except ConfigError as e:
            raise ConfigError("level", e.reason.replace("look-ahead", "level")) from None
    scen = lb.scenario_keys(base)
    if args.suite in ("heldout", "adaptation") and args.scheduler:
        # an unreachable --scheduler is bad input: found before the claim removes an old run's files
        from comet_sim.experiments.sweep import _close_client, connect
        _close_client(*connect(None, args.scheduler))
    with claim_out_dir(args.out, args.overwrite) as od:   # before simulating; an old run's metrics.json goes
        out = od.path
        if args.suite == "heldout":
            rc = _compare_heldout(args, base, names, out, scen)
        elif args.suite == "adaptation":
            rc = _compare_adaptation(args, base, out, scen)
        else:
            rc = _compare_default(args, base, names, out, scen)
        from comet_sim.output.outdir import remove_stale, remove_stale_runs
        # --overwrite: an older run's report.html, run.rrd ... are not this one's (the default suite
        # streams no results.csv), nor an older comparison's or gyro-compare's run folders
        sweep_engine = args.suite in ("heldout", "adaptation")
        remove_stale(out, COMPARE_FILES if sweep_engine else COMPARE_FILES[:2])
        remove_stale_runs(out, keep=() if sweep_engine else names)
    if signals.received() is not None:
        return signals.exit_code()
    return rc


#: the files a comparison writes at the top of its directory (its runs are in subdirectories;
#: results.csv only for the suites run through the sweep engine)
COMPARE_FILES = ("comparison.json", "comparison.html", "results.csv")


def _compare_default(args, base, names, out, scen) -> int:
    import comet_sim.experiments.compare as lb
    say = None if args.quiet else (lambda c, m: print(_summary(m, out / c)))
    metrics = lb.run_default_suite(base, names, out, rrd=not args.no_rrd, quiet=args.quiet, on_run=say)
    if not args.quiet:
        print(f"comparison -> {out / 'comparison.html'}")
    statuses = {m["status"] for m in metrics.values()}
    return 130 if "interrupted" in statuses else (1 if statuses - {"ok"} else 0)


def _compare_heldout(args, base, names, out, scen) -> int:
    import comet_sim.experiments.compare as lb
    if args.duration is None and args.file_duration is None:     # the ranking's own default: the tuning's 240 s
        scen = {k: v for k, v in scen.items() if k != "duration"}
    agg = lb.run_heldout_suite(scen, names, out, workers=args.workers, scheduler=args.scheduler, quiet=args.quiet)
    if not args.quiet:
        print(f"comparison -> {out / 'comparison.html'}")
    return 1 if any(agg["not_ok"].values()) else 0


def _compare_adaptation(args, base, out, scen) -> int:
    import comet_sim.experiments.compare as lb
    duration = args.duration if args.duration is not None else args.file_duration
    scen = {k: v for k, v in scen.items() if k != "duration"}
    rows = lb.run_adaptation_suite(scen, args.level, out, duration=duration, workers=args.workers,
                                   scheduler=args.scheduler, quiet=args.quiet)
    if not args.quiet:
        print(f"comparison -> {out / 'comparison.html'}")
    return 1 if any(r.get("status") != "ok" for r in rows) else 0


def _report(args) -> int:
    from comet_sim.output.outdir import check_links, locked
    if not args.dir.strip():
        raise ConfigError("dir", f"an empty path {args.dir!r}; give a directory written by comet-sim")
    d = Path(args.dir)
    check_links(d, "dir")
    if not d.is_dir():
        raise ConfigError("dir", f"{d} is not a directory; give a directory written by comet-sim")
    with locked(d, "dir"):           # not while a run is writing there
        return _report_locked(d)


def _report_locked(d: Path) -> int:
    from comet_sim.output.walk_report import render_report
    if not (d / "metrics.json").exists() and ((d / "comparison.json").is_file() or (d / "results.csv").is_file()):
        which = "comparison.json" if (d / "comparison.json").is_file() else "results.csv"
        if (d / which).is_symlink():
            raise ConfigError("dir", f"{d / which} is a symbolic link; give a directory written by comet-sim")
        try:
            if which == "comparison.json":
                from comet_sim.experiments.compare import rerender_comparison
                p = rerender_comparison(d)
            else:
                from comet_sim.experiments.sweep import rerender_summary
                p = rerender_summary(d)
        except ConfigError as e:
            if e.field == "resume":            # the results.csv check of --resume: here it is the directory's
                raise ConfigError("dir", e.reason) from None
            raise
        except (ValueError, KeyError, TypeError, IndexError, AttributeError, RecursionError, OSError,
                OverflowError, UnicodeDecodeError) as e:
            msg = " ".join(f"{type(e).__name__}: {e}".split())[:300]
            raise ConfigError("dir", f"{d} does not hold a readable {which} ({msg})") from None
        print(f"report -> {p}")
        return 0
    for f in ("metrics.json", "timeseries.csv"):
        if (d / f).is_symlink():
            raise ConfigError("dir", f"{d / f} is a symbolic link; give a directory written by 'comet-sim walk'")
        if not (d / f).is_file():
            raise ConfigError("dir", f"{d} has no {f}; give a directory written by 'comet-sim walk'")
    if _is_gyro_run(d / "metrics.json"):
        raise ConfigError("dir", f"{d} holds a gyroscope run (of 'comet-sim gyro', which writes its report.html "
                                 "as it runs, or of gyro-compare, whose page is its comparison.html); report "
                                 "re-renders walk runs, comparisons and sweeps (run the gyro again to redraw it)")
    try:
        p = render_report(d)      # report.html is written atomically (a link there is replaced, not followed)
    except ConfigError:           # a metrics.json that is not one as written (check_walk_metrics)
        raise
    except (ValueError, KeyError, TypeError, IndexError, AttributeError, RecursionError,
            OverflowError, UnicodeDecodeError) as e:   # json.JSONDecodeError is a ValueError
        msg = " ".join(f"{type(e).__name__}: {e}".split())[:300]
        raise ConfigError("dir", f"{d} does not hold a readable run ({msg})") from None
    print(f"report -> {p}")
    return 0


def _is_gyro_run(path: Path) -> bool:
    """Whether ``path`` (a metrics.json) is a gyroscope run's: its tracking errors, no controller
    (an unreadable one is not: render_report says why). An older run's keys (``rms_error``, of
    before the units were named) are read as the current ones (``rms_error_nd``)."""
    from comet_sim.base.renames import gyro_metrics
    m = _read_metrics(path)
    m = None if m is None else gyro_metrics(m)
    return m is not None and "rms_error_nd" in m and "sliding_rms_nd" in m and "controller" not in m


def register(sub) -> None:
    p = sub.add_parser("walk", help="a headless walking run: run.rrd, timeseries.csv, metrics.json, report.html")
    add_scenario_options(p)
    p.add_argument("--print-config", action="store_true",
                   help="print the complete scenario as TOML (the defaults, with --config and the options "
                        "applied) and exit; nothing is simulated or written")
    p.set_defaults(func=_walk)
    p = sub.add_parser("compare", help="the controller benchmark: every family at look-ahead 0, 1 and d "
                                       "on one scenario or on the held-out set; comparison.html/.json")
    add_scenario_options(p, with_controller=False)
    p.add_argument("--suite", choices=("default", "heldout", "adaptation"), default="default",
                   help="default: the scenario of the options (the default walk); heldout: the held-out "
                        "set through the sweep engine, mean and worst case per controller; adaptation: "
                        "adaptive rafc against its fixed-table twin under each plant mismatch and a "
                        "10-minute walk (the mismatch runs last 240 s unless --duration; the nominal walk "
                        "always 10 minutes)")
    p.add_argument("--level", default=None, help="adaptation suite: the look-ahead of rafc (0, 1, d; default d)")
    p.add_argument("--controllers", default=None,
                   help="comma-separated family@p names (default: pid, fuzzy-fixed, rafc, mbc at p = 0, 1, d)")
    p.add_argument("--workers", type=number_option(int, "allowed 1 to 4 x the CPUs"), default=None,
                   help="heldout suite: Dask worker processes, 1 to 4 x os.cpu_count() (at least 4; default: cores)")
    p.add_argument("--scheduler", default=None, help="heldout suite: an existing Dask scheduler tcp://HOST:PORT")
    p.set_defaults(func=_compare)
    p = sub.add_parser("report", help="re-render DIR/report.html of a walk from its files (or comparison.html "
                                      "of a compare directory, summary.html of a sweep directory; stand, "
                                      "identify and gyro write their pages when they run)")
    p.add_argument("dir", help="a directory written by walk, compare or sweep")
    p.set_defaults(func=_report)

"""comet-sim gyro and comet-sim gyro-compare: the MEMS gyroscope of Fei et al. (2011).

``gyro`` runs one scenario (controller variant x disturbance x parameter
variation) and writes run.rrd (on the timeline ``step``, the non-dimensional time as the series
``timeseries/t_nd``; every series in [nd]), timeseries.csv, metrics.json and report.html
into ``--out`` (default a new runs/<timestamp>). ``gyro-compare`` runs every variant under ``f1`` and
``f2-large`` and writes comparison.json and comparison.html (a table and
overlays), with each run's metrics.json and timeseries.csv in
``<out>/<disturbance>/<variant>/``. Its ``controller`` and ``disturbance`` are its own (every
variant under each disturbance): in ``--config`` they are refused (exit 2). Each run's row
carries its status (ok, diverged, interrupted) and the window it was scored over; a target
(the paper's orderings) is given only where every run it uses is complete, else it is null and
``why_no_verdict`` names the runs. ``--overwrite`` removes an older run's files that this one
does not rewrite (at the top and in the run directories), whichever command wrote them.

The metrics window is [t0, duration] for a complete run; a diverged or interrupted run is
scored up to where it stopped ([t0, t_end]; ``window_nd`` null and the windowed metrics null when
it stopped before t0), and the summary line says so. Every metric key names its unit (``_nd``:
non-dimensional, as eq. 2: ``rms_error_nd``, ``t_end_nd``; counts: ``steps``, ``window_steps``).

Each option is a field of :class:`comet_sim.sim.gyro.GyroConfig` (the same key in ``--config``),
its help built from the field's metadata: its text with the unit ([nd]: non-dimensional, as
eq. 2), its range and its default. All input is validated (config keys, types, ranges, output
directory) before anything is simulated or written; a problem raises
:class:`comet_sim.base.config.ConfigError`, which the CLI turns into a one-line
message and exit code 2. A run that diverges (a huge gain, say) exits 1 with its files
written; the summary line (and metrics.json) gives the cause and the time.
"""
from __future__ import annotations

import argparse
import dataclasses
import math
import time
import typing
from pathlib import Path

import comet_sim.base.signals as signals
from comet_sim.base.config import ConfigError, load_toml, to_dict
from comet_sim.cli.walk import field_option
from comet_sim.output.outdir import claim_out_dir, ensure_dir, remove_stale, remove_stale_runs
from comet_sim.base.progress import Progress
from comet_sim.controllers.mems_afc import VARIANTS
from comet_sim.sim.gyro import GyroConfig

COMPARE_DISTURBANCES = ("f1", "f2-large")
#: GyroConfig fields that gyro-compare sets itself (every variant under each of COMPARE_DISTURBANCES).
_COMPARE_FIXED = ("controller", "disturbance")


#: CLI option -> argparse keywords, generated from GyroConfig's fields (a TOML key each, the same name).
SCENARIO_OPTIONS = {f"--{f.name.replace('_', '-')}": (f.name, field_option(GyroConfig, f))
                    for f in dataclasses.fields(GyroConfig)}


def _add_scenario_options(p: argparse.ArgumentParser, *, single: bool) -> None:
    for opt, (name, kw) in SCENARIO_OPTIONS.items():
        if single or name not in _COMPARE_FIXED:
            p.add_argument(opt, dest=name, default=None, **kw)
    p.add_argument("--config", default=None, help="TOML file with the same keys (CLI options win)")
    p.add_argument("--overwrite", action="store_true", help="reuse an existing non-empty --out")
    p.add_argument("--quiet", action="store_true", help="print nothing on success, no progress bar")
    p.add_argument("--no-rrd", dest="no_rrd", action="store_true",
                   help="do not write run.rrd" if single else "no effect: gyro-compare writes no run.rrd "
                                                              "(kept so that gyro's options work here too)")


def register(subparsers) -> None:
    """Add the ``gyro`` and ``gyro-compare`` subcommands."""
    p = subparsers.add_parser("gyro", help="MEMS gyroscope under adaptive fuzzy control (Fei et al. 2011)",
                              description="One MEMS gyroscope run (Fei et al. 2011): run.rrd, timeseries.csv, "
                                          "metrics.json and report.html in --out. Quantities are "
                                          "non-dimensional, as eq. 2 ([nd]: time in 1/w0).")
    _add_scenario_options(p, single=True)
    p.add_argument("--out", default=None, help="output directory (default a new runs/<timestamp>)")
    p.set_defaults(func=cmd_gyro)

    c = subparsers.add_parser("gyro-compare", help="all gyro controller variants under f1 and f2-large",
                              description="Every gyro controller variant under f1 and f2-large: comparison.json "
                                          "and comparison.html in --out, each run in <out>/<disturbance>/<variant>/. "
                                          "Quantities are non-dimensional, as eq. 2 ([nd]: time in 1/w0).")
    _add_scenario_options(c, single=False)
    c.add_argument("--out", default=None, help="output directory (default a new runs/<timestamp>)")
    c.set_defaults(func=cmd_gyro_compare)


def config_from_args(args, *, refuse: typing.Mapping[str, str] | None = None, **fixed) -> GyroConfig:
    """GyroConfig from ``--config`` TOML overlaid with the options given on the command line.

    ``refuse``: key -> why, the keys the command would drop; one of them in ``--config`` is a
    ConfigError naming it (exit 2, nothing written)."""
    from comet_sim.experiments.protocol import EXPERIMENTS
    data: dict = {}
    if getattr(args, "config", None) is not None:
        data.update(load_toml(args.config))
        for key, why in (refuse or {}).items():
            if key in data:
                raise ConfigError(key, f"{data[key]!r} in --config {args.config} is not used: {why}; "
                                       f"remove the key")
    from comet_sim.base.config import check_value
    for name, _ in SCENARIO_OPTIONS.values():
        v = getattr(args, name, None)
        if v is not None:
            if name in data:             # the file's value, which the option replaces, is still checked
                check_value(GyroConfig, name, data[name])
            data[name] = v
    data.update(fixed)
    return EXPERIMENTS["gyro"].config(data)     # the ranges, the run's steps and its metrics window


def _say(args, msg: str) -> None:
    if not args.quiet:
        print(msg, flush=True)


def _num(v) -> str:
    """A metric as the summary lines write it: 4 significant digits, n/a where none was measured."""
    return f"{v:.4g}" if isinstance(v, (int, float)) and math.isfinite(v) else "n/a"


def _fmt_xy(d: dict) -> str:
    return f"x {_num(d['x'])}, y {_num(d['y'])}"


def _window_text(m: dict, cfg) -> str:
    """Where the windowed metrics were taken: ``over [t0, t_end]`` (t_end < duration when the run
    stopped early), or why there are none."""
    w = m.get("window_nd")
    if w:
        return f"over [{w[0]:g}, {w[1]:g}]" + ("" if w[1] >= cfg.duration else f" of [{cfg.t0:g}, {cfg.duration:g}]")
    return f"(no step scored: stopped at t={m['t_end_nd']:g}, before t0={cfg.t0:g})"


#: runs of at least this many steps get a progress bar (on a terminal, without --quiet)
PROGRESS_MIN_STEPS = 20000


def _n_steps(cfg) -> int:
    return int(round(cfg.duration / cfg.timestep))


def _counting_stop(stop, bar: Progress, offset: int = 0, every: int = 1000):
    """``stop`` (the signal guard's poll, called after every step) that also advances ``bar``."""
    count = 0

    def poll() -> bool:
        nonlocal count
        count += 1
        if count % every == 0:
            bar.update(offset + count)
        return stop()
    return poll


def _bar(args, total: int, label: str) -> Progress:
    return Progress(total, label, enabled=not args.quiet and total >= PROGRESS_MIN_STEPS)


def _run_one(args, cfg, out: Path):
    """:func:`comet_sim.experiments.gyro.run` with a progress bar over the steps of the run."""
    from comet_sim.experiments.gyro import write_outputs
    from comet_sim.output.gyro import write_metrics
    from comet_sim.sim.gyro import simulate
    started, t_wall = time.time(), time.perf_counter()
    n = _n_steps(cfg)
    bar = _bar(args, n, f"gyro {cfg.controller}")
    try:
        with signals.guard() as stop:
            res = simulate(cfg, stop=_counting_stop(stop, bar, every=max(1, n // 200)))
            bar.update(len(res.arrays["t"]) if "t" in res.arrays else n)
            bar.close()
            wall = {"started_unix": started, "simulate_s": time.perf_counter() - t_wall}
            write_outputs(res, out, rrd=not args.no_rrd, report=True, wall=wall)
            wall["total_s"] = time.perf_counter() - t_wall
            write_metrics(res.metrics, Path(out) / "metrics.json", wall)
    finally:
        bar.close()
    return res


def cmd_gyro(args) -> int:
    cfg = config_from_args(args)
    with claim_out_dir(args.out, args.overwrite) as od:   # all checks, and the claim, before anything runs
        out = od.path
        res = _run_one(args, cfg, out)
        if not od.created:
            with signals.deferred():
                remove_stale_runs(out)                      # --overwrite over a gyro-compare: its runs go
    m = res.metrics
    state = "interrupted" if res.interrupted else ("DIVERGED" if res.diverged else "ok")
    if res.diverged and m.get("cause"):
        state += f" ({m['cause']})"
    elif res.interrupted and m.get("cause"):
        state = m["cause"]                                  # "interrupted by SIGTERM at t=..."
    _say(args, f"gyro {cfg.controller} / {cfg.disturbance}: {state}; rms_error_nd {_fmt_xy(m['rms_error_nd'])} "
               f"{_window_text(m, cfg)}; peak_input_nd {_fmt_xy(m['peak_input_nd'])}; wrote {out}")
    if res.interrupted or signals.received() is not None:
        return signals.exit_code()
    return res.exit_code


def _comparison_figures(results: dict) -> list[tuple[str, str]]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from comet_sim.output.gyro import plottable
    from comet_sim.output.htmlreport import fig_to_img_tag

    out = []
    colors = {"fuzzy": "tab:red", "fuzzy-sc": "tab:blue", "fuzzy-sc-tanh": "tab:green", "open-loop": "0.6"}
    figs_of = {"f1": "Figs. 5 and 7", "f2-large": "Figs. 10 and 11"}
    for dist in COMPARE_DISTURBANCES:
        runs = {v: r for (d, v), r in results.items() if d == dist and v != "open-loop"}
        if not runs:
            continue
        for what, key, ylabel in (("Tracking errors", "e", "e"), ("Control inputs", "u", "u")):
            fig, ax = plt.subplots(2, 1, figsize=(9, 5.5), sharex=True)
            for v, r in runs.items():
                a = r.arrays
                st = r.config.csv_stride
                with np.errstate(all="ignore"):
                    sig = plottable((a["qm"] - a["q"]) if key == "e" else a["u"])
                for i, n in enumerate("xy"):
                    ax[i].plot(a["t"][::st], sig[::st, i], color=colors[v], lw=0.6, label=v)
                    ax[i].set_ylabel(f"{ylabel}_{n} [nd]")
            ax[0].legend(fontsize=8, loc="upper right")
            ax[1].set_xlabel("t [nd] (non-dimensional time)")
            if key == "e":
                for i in range(2):
                    ax[i].set_ylim(-0.5, 0.5)
            title = f"{what} under {dist}" + (f" (cf. {figs_of[dist]})" if key == "e" else " (cf. Fig. 8)")
            fig.suptitle(title)
            out.append((title, fig_to_img_tag(fig)))
            plt.close(fig)
    return out


#: why gyro-compare refuses ``controller`` and ``disturbance`` in --config (it would drop them)
_COMPARE_REFUSED = {k: f"gyro-compare runs every controller ({', '.join(VARIANTS)}) under each disturbance "
                       f"({', '.join(COMPARE_DISTURBANCES)})" for k in _COMPARE_FIXED}
#: the files gyro-compare writes at the top of its directory (each run in <disturbance>/<variant>/)
COMPARE_FILES = ("comparison.json", "comparison.html")


def cmd_gyro_compare(args) -> int:
    from comet_sim.sim.gyro import config_from_mapping
    base = config_from_args(args, refuse=_COMPARE_REFUSED)
    cfgs = {(d, v): config_from_mapping({**to_dict(base), "controller": v, "disturbance": d})
            for d in COMPARE_DISTURBANCES for v in VARIANTS}
    # the default markers: a reused directory's metrics.json (a gyro run's) goes at once, the rest
    # of an older run's files at the end (remove_stale)
    with claim_out_dir(args.out, args.overwrite) as od:
        return _gyro_compare_into(args, od.path, base, cfgs)


def _status(r) -> str:
    return str(r.status)


#: the metrics of each run's row of comparison.json (as its metrics.json names them)
ROW_METRICS = ("rms_error_nd", "max_abs_error_window_nd", "peak_input_nd", "input_total_variation_nd",
               "sliding_rms_nd", "diverged", "interrupted", "window_nd", "window_steps", "t_end_nd", "cause")


def _run_row(d: str, v: str, r) -> dict:
    m = r.metrics
    return {"disturbance": d, "controller": v, "status": _status(r), **{k: m[k] for k in ROW_METRICS}}


def comparison_units() -> dict:
    """The unit of each key of comparison.json (its ``units``): the runs' metrics as in a gyro
    run's metrics.json (:data:`comet_sim.sim.gyro.METRIC_UNITS`), and the targets' ratios."""
    from comet_sim.sim.gyro import METRIC_UNITS
    u = {k: METRIC_UNITS[k] for k in ROW_METRICS if k in METRIC_UNITS}
    u.update({"base_config": "nd, as eq. 2 (duration, t0, timestep in 1/w0; gamma, kd nd)",
              "tanh_over_fuzzy_rms": "1 (ratio of the RMS errors, per axis)",
              "tanh_rms_le_0.02": "threshold 0.02 nd (q0) on the RMS error",
              "wall": METRIC_UNITS["wall"]})
    return u


def _gyro_compare_into(args, out: Path, base, cfgs: dict) -> int:
    from comet_sim.experiments.gyro import write_outputs
    from comet_sim.output.jsonio import write_json
    from comet_sim.sim.gyro import simulate
    t_wall = time.perf_counter()
    results: dict = {}
    interrupted = False
    total = sum(_n_steps(c) for c in cfgs.values())
    bar = _bar(args, total, "gyro-compare")
    done = 0
    with signals.guard() as stop:
        for (d, v), cfg in cfgs.items():
            n = _n_steps(cfg)
            res = simulate(cfg, stop=_counting_stop(stop, bar, offset=done, every=max(1, total // 400)))
            done += n
            bar.update(done)
            results[(d, v)] = res
            sub = ensure_dir(out / d / v)
            write_outputs(res, sub, rrd=False, report=False)
            if bar.enabled:                   # the bar's line is cleared before the run's summary is printed;
                bar.close()                   # the next run draws a new one, its ETA over the whole comparison
                t0 = bar.t0
                bar = _bar(args, total, "gyro-compare")
                bar.t0 = t0
            cause = res.metrics.get("cause")
            flag = "  DIVERGED" if res.diverged else ("  INTERRUPTED" if res.interrupted else "")
            _say(args, f"  {d:9s} {v:14s} rms_error_nd {_fmt_xy(res.metrics['rms_error_nd'])}"
                       f"{flag}{f' ({cause})' if cause else ''}")
            if res.interrupted or stop():
                interrupted = True
                break
        bar.close()
        rows = [_run_row(d, v, r) for (d, v), r in results.items()]
        not_run = [{"disturbance": d, "controller": v} for d, v in cfgs if (d, v) not in results]
        comp = {"runs": rows, "not_run": not_run,
                # what every run shares: the varied keys (each run's controller and disturbance) left out
                "base_config": {k: v for k, v in to_dict(base).items() if k not in ("controller", "disturbance")},
                "varied": {"controller": list(VARIANTS),
                                                         "disturbance": list(COMPARE_DISTURBANCES)},
                "interrupted": interrupted, "targets": compare_targets(results), "units": comparison_units()}
        wall = {"total_s": time.perf_counter() - t_wall}
        with signals.deferred():
            _write_comparison_html(out / "comparison.html", comp, results)
            write_json(out / "comparison.json", {**comp, "wall": wall})
            # --overwrite: an older run's files here (a gyro run's report.html, timeseries.csv, run.rrd ...)
            # and the run directories this comparison did not write (an interrupted one) are not this one's
            remove_stale(out, COMPARE_FILES)
            remove_stale_runs(out, keep=[f"{d}/{v}" for d, v in results])
    _say(args, f"gyro-compare: wrote {out}/comparison.json and comparison.html")
    if interrupted or signals.received() is not None:
        return signals.exit_code()
    return 1 if any(r.diverged and c != "open-loop" for (_, c), r in results.items()) else 0


#: the runs each target of :func:`compare_targets` is measured on
_TARGET_RUNS = {"tanh_over_fuzzy_rms": ("fuzzy", "fuzzy-sc-tanh"), "ordering_holds": ("fuzzy", "fuzzy-sc-tanh"),
                "tanh_rms_le_0.02": ("fuzzy-sc-tanh",), "tanh_tv_below_sgn": ("fuzzy-sc", "fuzzy-sc-tanh")}


def compare_targets(results: dict) -> dict:
    """The paper's orderings on the runs at hand: compensator vs fuzzy alone, tanh vs sgn chattering.

    Every disturbance of :data:`COMPARE_DISTURBANCES` gets an entry. A target (and the RMS ratio)
    is given only where every run it uses finished ``ok``: where one diverged, was interrupted or
    was not run (an interrupted comparison), it is None and ``why_no_verdict`` names those runs."""
    t = {}
    for d in COMPARE_DISTURBANCES:
        runs = {v: results.get((d, v)) for v in ("fuzzy", "fuzzy-sc", "fuzzy-sc-tanh")}
        bad = {v: ("not run" if r is None else _status(r)) for v, r in runs.items()
               if r is None or r.interrupted or r.diverged}
        f, sc, th = runs["fuzzy"], runs["fuzzy-sc"], runs["fuzzy-sc-tanh"]

        def given(name: str) -> bool:
            return not any(v in bad for v in _TARGET_RUNS[name])

        entry: dict = {}
        if given("tanh_over_fuzzy_rms"):
            rf, rt = f.metrics["rms_error_nd"], th.metrics["rms_error_nd"]
            entry["tanh_over_fuzzy_rms"] = {k: rt[k] / rf[k] if rf[k] else None for k in "xy"}
            entry["ordering_holds"] = all(rt[k] < rf[k] for k in "xy")
        else:
            entry["tanh_over_fuzzy_rms"] = {"x": None, "y": None}
            entry["ordering_holds"] = None
        entry["tanh_rms_le_0.02"] = (all(th.metrics["rms_error_nd"][k] <= 0.02 for k in "xy")
                                     if given("tanh_rms_le_0.02") else None)
        if given("tanh_tv_below_sgn"):
            tvs, tvt = sc.metrics["input_total_variation_nd"], th.metrics["input_total_variation_nd"]
            entry["tanh_tv_below_sgn"] = all(tvt[k] < tvs[k] for k in "xy")
        else:
            entry["tanh_tv_below_sgn"] = None
        entry["why_no_verdict"] = ("not complete runs: " + ", ".join(f"{v} {b}" for v, b in bad.items())
                                   if bad else None)
        t[d] = entry
    return t


def _cell(v, digits: int = 4) -> str:
    """A table cell: a number to ``digits`` significant digits, n/a where none was measured."""
    if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v):
        return f"{v:.{digits}g}"
    return "n/a"


def _verdict(v) -> str:
    return "no verdict" if v is None else ("holds" if v else "does not hold")


def _write_comparison_html(path: Path, comp: dict, results: dict) -> None:
    import html as _html

    from comet_sim.output.htmlreport import write_page

    esc = _html.escape
    head = ("<tr><th>disturbance</th><th>controller</th><th>status</th><th>RMS e_x [nd]</th><th>RMS e_y [nd]</th>"
            "<th>max |e| x [nd]</th><th>max |e| y [nd]</th><th>peak u_x [nd]</th><th>peak u_y [nd]</th>"
            "<th>TV u_x [nd]</th><th>TV u_y [nd]</th><th>window scored [nd]</th><th>cause</th></tr>")
    body = []
    for r in comp["runs"]:
        cells = [r[k][a] for k in ("rms_error_nd", "max_abs_error_window_nd", "peak_input_nd",
                                   "input_total_variation_nd") for a in "xy"]
        w = r["window_nd"]
        win = f"[{w[0]:g}, {w[1]:g}]" if w else f"none (stopped at t={r['t_end_nd']:g})"
        body.append("<tr><td>" + esc(r["disturbance"]) + "</td><td>" + esc(r["controller"]) + "</td><td>"
                    + esc(r["status"]) + "</td>" + "".join(f'<td class="num">{_cell(c)}</td>' for c in cells)
                    + f"<td>{esc(win)}</td><td>{esc(r['cause'] or '')}</td></tr>")
    for r in comp.get("not_run", ()):
        body.append("<tr><td>" + esc(r["disturbance"]) + "</td><td>" + esc(r["controller"])
                    + "</td><td>not run</td>" + "<td class=\"num\">n/a</td>" * 8 + "<td></td><td></td></tr>")
    table = "<table>\n" + head + "\n" + "\n".join(body) + "\n</table>"
    w = comp["base_config"]
    note = (f"<p>Metrics window [{w['t0']:g}, {w['duration']:g}] (a run that diverged or was interrupted is "
            f"scored up to where it stopped: its window column); variation {w['variation']:g}, seed "
            f"{w['seed']}, timestep {w['timestep']:g}, fuzzy inputs {w['fuzzy_input']}. Quantities are "
            f"non-dimensional, as eq. 2 ([nd]: errors in q0, inputs in q0 w0^2, time in 1/w0).</p>")
    if comp.get("interrupted"):
        done = sum(1 for r in comp["runs"] if r.get("status") != "interrupted")
        note += (f"<p><b>Interrupted</b>: {done} of {len(comp['runs']) + len(comp.get('not_run', ()))} "
                 f"runs done; no verdict rests on an incomplete run.</p>")
    trows = []
    for d, t in comp["targets"].items():
        ratio = t["tanh_over_fuzzy_rms"]
        trows.append(f"<tr><td>{esc(d)}</td><td class=\"num\">{_cell(ratio['x'])}</td>"
                     f"<td class=\"num\">{_cell(ratio['y'])}</td><td>{_verdict(t['ordering_holds'])}</td>"
                     f"<td>{_verdict(t['tanh_rms_le_0.02'])}</td><td>{_verdict(t['tanh_tv_below_sgn'])}</td>"
                     f"<td>{esc(t['why_no_verdict'] or '')}</td></tr>")
    targets = ("<p>The paper's orderings, each judged only on complete runs (status ok) of the runs it uses.</p>"
               "<table>\n<tr><th>disturbance</th><th>RMS tanh / fuzzy x [1]</th><th>RMS tanh / fuzzy y [1]</th>"
               "<th>tanh below fuzzy on both axes</th><th>tanh RMS &le; 0.02 [nd]</th>"
               "<th>tanh TV u below sgn's</th><th>why no verdict</th></tr>\n" + "\n".join(trows) + "\n</table>")
    sections = [("Comparison", note + table), ("Targets", targets)]
    sections += _comparison_figures(results)
    write_page(path, "MEMS gyroscope: controller comparison", sections)

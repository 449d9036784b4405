"""``comet-sim compare``: the controller leaderboard, grouped by look-ahead.

Two suites:

* ``default``: every controller (:data:`LEADERBOARD`, ``family@p`` for the
  four families at p = 0, 1, d) walks the scenario given on the command line
  (the default walk unless changed); each run is written to its own folder
  with its report, which the page links.
* ``heldout``: every controller walks every scenario of the held-out set
  (:data:`comet_sim.experiments.benchmark.HELDOUT_SEEDS`, never seen by the tuning),
  through the sweep engine (:mod:`comet_sim.experiments.sweep`, Dask); rows stream into
  ``results.csv`` and the page reports the mean and the worst case per
  controller.

Each leaderboard row shows, per joint type, the tracking RMS and peak [deg],
the ratio of the RMS to ``mbc`` at the same look-ahead, the body roll and
pitch peak [deg], the mean speed [m/s] and whether the robot fell; each look-ahead
group states rafc/pid per joint type (the paper's claim at equal information).
The benchmark's targets are marked met or missed with the measured value.
``comparison.json`` holds the same numbers for machines.
"""
from __future__ import annotations

import contextlib
import dataclasses
import html
import json
import math
from pathlib import Path
from typing import Any, Mapping, Sequence

from comet_sim.base.config import ConfigError
from comet_sim.controllers.registry import FAMILIES, LOOKAHEAD_LEVELS

from comet_sim.experiments.benchmark import HELDOUT_SEEDS, JOINT_TYPE_NAMES, draw_scenario
from comet_sim.output.htmlreport import metrics_table, write_page
from comet_sim.output.jsonio import write_json

__all__ = ["LEADERBOARD", "TARGETS", "leaderboard_rows", "check_targets", "render_leaderboard",
           "heldout_scenarios", "aggregate_heldout"]

#: The controllers of the leaderboard, grouped by look-ahead level.
LEADERBOARD = tuple(f"{f}@{p}" for p in LOOKAHEAD_LEVELS for f in FAMILIES)

#: Targets of the benchmark on the default walk: controller -> per-type RMS bound [deg].
TARGETS = {
    "mbc@d": (0.5, 0.2, 0.15),
    "mbc@1": (1.0, 0.4, 0.3),
    "mbc@0": (1.5, 0.7, 0.6),
    "rafc@d": (1.0, 1.0, 1.0),
}
MBC_ATTITUDE_PEAK_DEG = 0.5
MBC_SPEED_TOL = 0.05


def canonical_names(names) -> list[str]:
    """The controllers' canonical ``family@p`` names (an alias resolved: ``rafc`` is ``rafc@1``,
    ``rafc@01`` is ``rafc@1``), each once, in order; ConfigError for an unknown one (before
    anything runs)."""
    from comet_sim.controllers.registry import resolve_controller
    if isinstance(names, str):
        names = [names]
    out = [resolve_controller(n).name for n in names]
    if not out:
        raise ConfigError("controllers", "empty; give at least one family@p name (e.g. rafc@1)")
    return list(dict.fromkeys(out))


def _family_level(name: str) -> tuple[str, str]:
    """(family, level) of a controller name; a name that no longer resolves (an older
    comparison.json) is split at its ``@``."""
    from comet_sim.controllers.registry import resolve_controller
    try:
        spec = resolve_controller(name)
    except ConfigError:
        return tuple(name.split("@", 1)) if "@" in name else (name, "?")    # type: ignore[return-value]
    return spec.family, spec.level


def _steps(name: str) -> tuple[int, int, int] | None:
    from comet_sim.controllers.registry import lookahead_steps
    try:
        return lookahead_steps(name)
    except ConfigError:
        return None


def _type_peak(m: Mapping, jt: str) -> float | None:
    vals = [v["peak_deg"] for k, v in m.get("joints", {}).items() if k.endswith("_" + jt) and v["peak_deg"] is not None]
    return max(vals) if vals else None


def leaderboard_rows(metrics: Mapping[str, Mapping]) -> list[dict]:
    """One row per controller (name -> metrics.json dict), in :data:`LEADERBOARD` order."""
    rows = []
    for name, m in metrics.items():
        fam, lvl = _family_level(name)
        base = metrics.get(f"mbc@{lvl}")
        steps = _steps(name)
        row: dict[str, Any] = {"controller": name, "family": fam, "lookahead": lvl, "status": m["status"],
                               "fell": m["status"] == "fell", "report": m.get("_report"),
                               "recording": m.get("_recording"),
                               "lookahead_ticks": list(steps) if steps else None}
        for jt in JOINT_TYPE_NAMES:
            v = m["tracking_rms_deg"][jt]
            b = base["tracking_rms_deg"][jt] if base else None
            row[f"{jt}_rms_deg"] = v
            row[f"{jt}_peak_deg"] = _type_peak(m, jt)
            row[f"{jt}_ratio_to_mbc"] = (v / b) if (v is not None and b) else None
        row["roll_pitch_peak_deg"] = max(m["roll_deg"]["peak"] or 0.0, m["pitch_deg"]["peak"] or 0.0)
        row["mean_speed_mps"] = m.get("mean_speed_mps")
        row["commanded_speed_mps"] = m.get("commanded_speed_mps")
        rows.append(row)
    return rows


def paper_claim(metrics: Mapping[str, Mapping]) -> dict:
    """rafc/pid tracking RMS per joint type at each look-ahead, and whether rafc wins on every type.

    A verdict is given only at equal information and on complete runs: where the two see
    different look-aheads (``@d``: each family's own tuned preview) or one of the runs did not
    finish ``ok`` (fell, diverged, interrupted), ``rafc_better_on_every_type`` is None and
    ``why`` says so."""
    out = {}
    for lvl in LOOKAHEAD_LEVELS:
        a, b = metrics.get(f"rafc@{lvl}"), metrics.get(f"pid@{lvl}")
        if not (a and b):
            continue
        r = {jt: (a["tracking_rms_deg"][jt] / b["tracking_rms_deg"][jt])
             if a["tracking_rms_deg"][jt] is not None and b["tracking_rms_deg"][jt] else None
             for jt in JOINT_TYPE_NAMES}
        vals = [v for v in r.values() if v is not None]
        sa, sb = _steps(f"rafc@{lvl}"), _steps(f"pid@{lvl}")
        why = None
        if sa != sb:
            why = (f"unequal look-ahead: rafc@{lvl} sees {'/'.join(map(str, sa or ()))} ticks, pid@{lvl} "
                   f"{'/'.join(map(str, sb or ()))} (shoulder/thigh/shank)")
        else:
            bad = [f"{n} {m.get('status')}" for n, m in ((f"rafc@{lvl}", a), (f"pid@{lvl}", b))
                   if m.get("status", "ok") != "ok"]
            if bad:
                why = "not complete runs: " + ", ".join(bad)
        out[lvl] = {"rafc_over_pid": r, "equal_information": sa == sb, "why_no_verdict": why,
                    "rafc_better_on_every_type": None if why else (bool(vals) and all(v < 1 for v in vals))}
    return out


def check_targets(metrics: Mapping[str, Mapping], heldout_mean: Mapping[str, Mapping] | None = None) -> list[dict]:
    """The benchmark targets as rows ``{target, measured, met}`` (met None: not measured here)."""
    rows = []
    for name, lim in TARGETS.items():
        m = metrics.get(name)
        if m is None:
            continue
        v = [m["tracking_rms_deg"][jt] for jt in JOINT_TYPE_NAMES]
        ok = all(x is not None and x <= b for x, b in zip(v, lim)) and m["status"] == "ok"
        rows.append({"target": f"{name} tracking RMS <= {'/'.join(f'{b:g}' for b in lim)} deg",
                     "measured": "/".join("n/a" if x is None else f"{x:.3f}" for x in v) + f" deg ({m['status']})",
                     "met": ok})
    m = metrics.get("mbc@d")
    if m is not None:
        pk = max(m["roll_deg"]["peak"] or 0.0, m["pitch_deg"]["peak"] or 0.0)
        rows.append({"target": f"mbc@d roll and pitch peak <= {MBC_ATTITUDE_PEAK_DEG:g} deg",
                     "measured": f"{pk:.3f} deg", "met": pk <= MBC_ATTITUDE_PEAK_DEG})
        ms, cs = m.get("mean_speed_mps"), m.get("commanded_speed_mps")
        if ms is not None and cs:
            rel = ms / cs - 1
            rows.append({"target": f"mbc@d speed within +-{MBC_SPEED_TOL:.0%} of the command",
                         "measured": f"{ms:.4f} m/s ({rel:+.1%})", "met": abs(rel) <= MBC_SPEED_TOL})
    if heldout_mean:
        hm = heldout_mean.get("rafc@d")
        if hm:
            v = [hm.get(jt) for jt in JOINT_TYPE_NAMES]
            rows.append({"target": "rafc@d mean tracking RMS over the held-out set <= 1 deg on every type",
                         "measured": "/".join("n/a" if x is None else f"{x:.3f}" for x in v) + " deg",
                         "met": all(x is not None and x <= 1.0 for x in v)})
    return rows


def _f(v, digits=3) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "n/a"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.{digits}f}"
    return html.escape(str(v))


def _table(rows: list[dict], link: bool) -> str:
    head = ["controller", "look-ahead [ticks]"] + [f"{jt} RMS / peak [deg] (x mbc)" for jt in JOINT_TYPE_NAMES] + [
        "roll/pitch peak [deg]", "mean speed [m/s]", "status"]
    out = ["<table><tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in head) + "</tr>"]
    for r in rows:
        name = html.escape(r["controller"])
        if link and r.get("report"):
            name = f"<a href='{html.escape(r['report'])}'>{name}</a>"
        if link and r.get("recording"):
            name += f" (<a href='{html.escape(r['recording'])}'>run.rrd</a>)"
        cells = [name, "/".join(map(str, r["lookahead_ticks"])) if r.get("lookahead_ticks") else "n/a"]
        for jt in JOINT_TYPE_NAMES:
            cells.append(f"{_f(r[f'{jt}_rms_deg'])} / {_f(r[f'{jt}_peak_deg'], 2)} "
                         f"(x{_f(r[f'{jt}_ratio_to_mbc'], 2)})")
        cells += [_f(r["roll_pitch_peak_deg"]), _f(r["mean_speed_mps"], 4), _f(r["status"])]
        out.append("<tr>" + "".join(f"<td class='num'>{c}</td>" for c in cells) + "</tr>")
    return "".join(out) + "</table>"


def _targets_html(rows: list[dict]) -> str:
    mark = {True: "met", False: "MISSED", None: "not measured"}
    body = "".join(f"<tr><td>{html.escape(r['target'])}</td><td>{html.escape(r['measured'])}</td>"
                   f"<td>{mark[r['met']]}</td></tr>" for r in rows)
    return f"<table><tr><th>target</th><th>measured</th><th></th></tr>{body}</table>"


def _claim_html(claim: dict) -> str:
    if not claim:
        return "<p>rafc and pid were not both run at one look-ahead.</p>"
    rows = []
    for lvl, c in claim.items():
        r = c["rafc_over_pid"]
        v = c["rafc_better_on_every_type"]
        verdict = f"no verdict ({c.get('why_no_verdict')})" if v is None else ("holds" if v else "does not hold")
        rows.append(f"<tr><td>p = {html.escape(lvl)}</td>" + "".join(f"<td class='num'>{_f(r[jt])}</td>"
                                                                  for jt in JOINT_TYPE_NAMES)
                    + f"<td>{verdict}</td></tr>")
    return ("<p>The paper claims RAFC tracks better than PID. The ratio of their tracking RMS at each "
            "look-ahead level; a verdict only at equal information (the same look-ahead in ticks) and on "
            "complete runs:</p><table><tr><th>look-ahead</th>"
            + "".join(f"<th>rafc/pid {jt}</th>" for jt in JOINT_TYPE_NAMES)
            + "<th>RAFC better on every joint type</th></tr>" + "".join(rows) + "</table>")


def render_leaderboard(out: Path, metrics: Mapping[str, Mapping], *, suite: str = "default",
                       scenario: Mapping | None = None, heldout: Mapping | None = None,
                       not_run: Sequence[str] = ()) -> Path:
    """Write ``comparison.json`` and ``comparison.html`` into ``out``.

    ``metrics``: controller -> metrics.json dict of the default-suite runs (a
    ``_report`` key, if present, is the relative link to that run's report).
    ``heldout``: the output of :func:`aggregate_heldout`, for the held-out suite.
    ``not_run``: the controllers asked for that an interruption left unrun (listed, never ranked).
    """
    out = Path(out)
    rows = leaderboard_rows(metrics) if metrics else []
    claim = paper_claim(metrics) if metrics else {}
    if not metrics and heldout:          # the claim on the held-out means
        # a controller with a run that did not end ok has no mean: no verdict ("not complete runs")
        claim = paper_claim({c: {"tracking_rms_deg": v,
                                 "status": "ok" if not heldout.get("not_ok", {}).get(c) else
                                 f"{heldout['not_ok'][c]} of {heldout.get('runs', {}).get(c, '?')} runs not ok"}
                             for c, v in heldout.get("mean", {}).items()})
    targets = check_targets(metrics, (heldout or {}).get("mean"))
    data = {"suite": suite, "scenario": dict(scenario or {}), "leaderboard": rows, "paper_claim": claim,
            "targets": targets, "heldout": heldout, "not_run": list(not_run)}
    write_json(out / "comparison.json", data)
    intro = _HELDOUT_INTRO if heldout and not metrics else _INTRO + (_DEFAULT_SUITE_NOTE if suite == "default" else "")
    sections = [("How to read this page", intro)]
    if not_run:
        sections.append(("Not run", "<p>The run was interrupted before these controllers ran: "
                                    f"{html.escape(', '.join(not_run))}.</p>"))
    if targets:
        sections.append(("Targets", _targets_html(targets)))
    if rows:
        from comet_sim.output.htmlreport import fig_to_img_tag
        sections.append(("Tracking RMS by look-ahead", fig_to_img_tag(leaderboard_figure(rows),
                                                                      alt="tracking RMS by look-ahead")))
    for lvl in _levels(rows):
        g = [r for r in rows if r["lookahead"] == lvl]
        sections.append((f"Look-ahead p = {lvl}", _table(g, link=True)))
    if metrics or claim:
        sections.append(("The paper's claim at equal information"
                         + (" (held-out means)" if not metrics else ""), _claim_html(claim)))
    if heldout:
        from comet_sim.output.htmlreport import fig_to_img_tag
        mean_rows = []
        for c, v in heldout.get("mean", {}).items():
            fam, lvl = _family_level(c)
            mean_rows.append({"controller": c, "family": fam, "lookahead": lvl,
                              **{f"{jt}_rms_deg": v.get(jt) for jt in JOINT_TYPE_NAMES}})
        body = ("<p>Tracking RMS over the second half of each run (the tuning's score), mean and worst "
                "case over the held-out scenarios; a controller with a run that fell or diverged has no "
                "mean.</p>" + _heldout_html(heldout))
        if mean_rows:
            body = fig_to_img_tag(leaderboard_figure(mean_rows), alt="held-out mean tracking RMS") + body
        sections.append(("Held-out set: mean and worst case per controller", body))
    if scenario:
        sections.append(("Scenario", metrics_table(dict(scenario))))
    return write_page(out / "comparison.html", f"COMET-III controller benchmark ({suite} suite)", sections,
                      footer="comet-sim controller benchmark; see docs/benchmark.md for the protocol")


def _levels(rows: list[dict]) -> list[str]:
    """The look-ahead levels of ``rows``: 0, 1, d, then the other integers in order."""
    got = {r["lookahead"] for r in rows}
    rest = sorted((lv for lv in got if lv not in LOOKAHEAD_LEVELS), key=lambda v: (not v.isdigit(), int(v)
                                                                                    if v.isdigit() else 0, v))
    return [lv for lv in LOOKAHEAD_LEVELS if lv in got] + rest


def leaderboard_figure(rows: list[dict]):
    """Grouped bars: tracking RMS [deg] per joint type of every controller, one panel per look-ahead
    (log scale, so that the floor stays visible). A matplotlib Figure (no pyplot state)."""
    from matplotlib.figure import Figure
    levels = _levels(rows)
    fig = Figure(figsize=(4.0 * max(len(levels), 1) + 1.5, 3.6))
    axes = fig.subplots(1, max(len(levels), 1), sharey=True, squeeze=False)[0]
    colours = {"shoulder": "#4c72b0", "thigh": "#dd8452", "shank": "#55a868"}
    for ax, lv in zip(axes, levels):
        g = [r for r in rows if r["lookahead"] == lv]
        for i, jt in enumerate(JOINT_TYPE_NAMES):
            vals = [r[f"{jt}_rms_deg"] or float("nan") for r in g]
            ax.bar([k + (i - 1) * 0.26 for k in range(len(g))], vals, width=0.26, color=colours[jt],
                   label=jt)
        ax.set_xticks(range(len(g)))
        ax.set_xticklabels([r["family"] for r in g], rotation=20)
        ax.set_yscale("log")
        ax.set_title(f"look-ahead p = {lv}", fontsize=10)
        ax.grid(axis="y", which="both", alpha=0.3)
    axes[0].set_ylabel("tracking RMS [deg] (log)")
    axes[-1].legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=9)
    fig.tight_layout()
    return fig


_INTRO = ("<p>Each controller is a family at a look-ahead p: it sees the reference r(k) .. r(k+p) "
          "(p = 0: r(k) only; p = 1: the paper's one step ahead; p = d: each family's own tuned "
          "preview, so at p = d the families see <b>different</b> look-aheads: the look-ahead column "
          "gives the ticks per joint type). Rank rows only within an integer look-ahead group (equal "
          "information); the p = d group shows what each family does with its best preview. "
          "<b>mbc</b> is the model-based reference controller (the floor): (x mbc) is a row's RMS over "
          "mbc's at the same level. RMS and peak are joint-angle tracking errors [deg] over all legs "
          "after the first gait cycle; controller names link to each run's own report.</p>")

_HELDOUT_INTRO = ("<p><b>The fair ranking.</b> Each controller is a family at a look-ahead p: it sees the "
                  "reference r(k) .. r(k+p) (p = d: each family's own tuned preview, so at p = d the families "
                  "see <b>different</b> look-aheads; the look-ahead column gives the ticks each reads per joint "
                  "type). Rank rows only within an integer look-ahead group (equal information). Every "
                  "controller ran every held-out scenario, which the tuning never saw; the score is the "
                  "joint-angle tracking RMS [deg] over the <b>second half</b> of each run (the tuning's "
                  "score, so drift shows), its mean and worst case over the scenarios. A controller with a "
                  "run that fell or diverged has no mean and no verdict.</p>")

_DEFAULT_SUITE_NOTE = ("<p><b>Not the fair ranking.</b> This page ranks one scenario over its whole run; "
                       "the default walk (seed 0) is also one of the tuning's training scenarios. The "
                       "fair ranking is <code>comet-sim compare --suite heldout</code>: held-out "
                       "scenarios the tuning never saw, scored on the second half of long runs.</p>")


# ------------------------------------------------------------------ held-out suite
def heldout_scenarios(base: Mapping, controllers, seeds=HELDOUT_SEEDS) -> list[dict]:
    """Sweep scenarios: every controller on every held-out scenario (base keys underneath)."""
    out = []
    for c in controllers:
        for s in seeds:
            sc = dict(base)
            sc.update(draw_scenario(int(s)))
            sc["controller"] = c
            out.append(sc)
    return out


#: the score of the held-out ranking: tracking RMS over the second half of each run (the tuning's)
HELDOUT_SCORE = "tracking_rms_deg_second_half"


def aggregate_heldout(rows: list[Mapping]) -> dict:
    """Mean and worst tracking RMS [deg] per controller and joint type from sweep rows, over the
    second half of each run (:data:`HELDOUT_SCORE`, the tuning's score, so drift shows); falls counted."""
    by: dict[str, list] = {}
    for r in rows:
        by.setdefault(str(r.get("controller")), []).append(r)
    mean, worst, falls, n = {}, {}, {}, {}
    for c, rs in by.items():
        n[c] = len(rs)
        falls[c] = sum(1 for r in rs if r.get("status") != "ok")
        mean[c], worst[c] = {}, {}
        for jt in JOINT_TYPE_NAMES:
            vals = [_num(r.get(f"{HELDOUT_SCORE}.{jt}")) for r in rs if r.get("status") == "ok"]
            vals = [v for v in vals if v is not None]
            ok = len(vals) == len(rs) and vals
            mean[c][jt] = sum(vals) / len(vals) if ok else None
            worst[c][jt] = max(vals) if ok else None
    return {"mean": mean, "worst": worst, "not_ok": falls, "runs": n, "score": HELDOUT_SCORE,
            "units": dict(HELDOUT_UNITS)}


#: the units of the held-out aggregate's tables (comparison.json's ``heldout.units``)
HELDOUT_UNITS = {"mean": "deg", "worst": "deg", "not_ok": "runs", "runs": "runs"}


def _heldout_html(h: Mapping) -> str:
    """The held-out table, one per look-ahead group (rank rows only within a group), each row with
    the ticks of reference its controller reads per joint type."""
    head = (["controller", "look-ahead [ticks]", "runs", "fell / diverged"]
            + [f"{jt} mean [deg]" for jt in JOINT_TYPE_NAMES] + [f"{jt} worst [deg]" for jt in JOINT_TYPE_NAMES])
    names = [c for c in LEADERBOARD if c in h["mean"]] + [c for c in h["mean"] if c not in LEADERBOARD]
    rows = [{"controller": c, "lookahead": _family_level(c)[1]} for c in names]
    out = []
    for lvl in _levels(rows):
        out.append(f"<h3>Look-ahead p = {html.escape(lvl)}</h3>"
                   "<table><tr>" + "".join(f"<th>{html.escape(x)}</th>" for x in head) + "</tr>")
        for c in (r["controller"] for r in rows if r["lookahead"] == lvl):
            steps = _steps(c)
            cells = [html.escape(c), "/".join(map(str, steps)) if steps else "n/a", str(h["runs"][c]),
                     str(h["not_ok"][c])]
            cells += ([_f(h["mean"][c][jt]) for jt in JOINT_TYPE_NAMES]
                      + [_f(h["worst"][c][jt]) for jt in JOINT_TYPE_NAMES])
            out.append("<tr>" + "".join(f"<td class='num'>{x}</td>" for x in cells) + "</tr>")
        out.append("</table>")
    return "".join(out)


def replace_controller(cfg, name: str):
    """``cfg`` with controller ``name`` and no look-ahead override."""
    return dataclasses.replace(cfg, controller=name, lookahead=None)


# ------------------------------------------------------------------ adaptation suite
#: adaptive RAFC against its twin: at most this ratio of RMS ...
TWIN_RATIO = 0.9
#: ... on at least this many of the 3 joint types, per mismatch case
TWIN_MIN_TYPES = 2
#: no drift: last minute's RMS <= this x the second minute's
DRIFT_MAX = 1.1


def adaptation_jobs(base: Mapping, level: str, duration: float) -> list[tuple[str, str, dict]]:
    """(case, "adaptive" | "fixed", scenario) for every mismatch case and the long nominal run.

    The fixed twin is the ``fuzzy-fixed`` family run with the *same* parameters
    as ``rafc@level`` (eq. 13 off, theta stays the Fig. 8 table).
    """
    from comet_sim.base.config import to_dict
    from comet_sim.controllers.registry import default_params, family_switches

    from comet_sim.experiments.benchmark import LONG_RUN_S, MISMATCH_CASES, mismatch_scenario
    params = to_dict(default_params(f"rafc@{level}"))
    out = []
    cases = [(c, duration) for c in MISMATCH_CASES] + [("long", LONG_RUN_S)]
    for case, dur in cases:
        keys = {} if case == "long" else mismatch_scenario(case, dur)
        for who, ctrl in (("adaptive", f"rafc@{level}"), ("fixed", f"fuzzy-fixed@{level}")):
            sc = dict(base)
            sc.update(keys)
            # the twin's switch is its family's (adaptation off); every other parameter is rafc's
            sc.update(controller=ctrl, duration=dur,
                      controller_params=params if who == "adaptive" else {**params, **family_switches("fuzzy-fixed")})
            out.append((case, who, sc))
    return out


def _num(v):
    """A result cell as a finite float, else None (rows from the sweep engine; text cells parsed)."""
    from comet_sim.experiments.sweep_results import as_number as num, parse_cell
    return num(parse_cell(v) if isinstance(v, str) else v)


def aggregate_adaptation(jobs: list, rows_by_id: Mapping[str, Mapping], run_id) -> dict:
    """Per case: adaptive and fixed second-half RMS per type, their ratio, and the verdicts."""
    cases: dict = {}
    for case, who, sc in jobs:
        r = rows_by_id.get(run_id("walk", sc), {})
        d = cases.setdefault(case, {})
        d[who] = {"status": r.get("status"),
                  "rms": {jt: _num(r.get(f"tracking_rms_deg_second_half.{jt}")) for jt in JOINT_TYPE_NAMES},
                  "drift_ratio": {jt: _num(r.get(f"drift_ratio.{jt}")) for jt in JOINT_TYPE_NAMES}}
    for case, d in cases.items():
        a, f = d.get("adaptive", {}).get("rms", {}), d.get("fixed", {}).get("rms", {})
        d["ratio"] = {jt: (a[jt] / f[jt]) if (a.get(jt) is not None and f.get(jt)) else None
                      for jt in JOINT_TYPE_NAMES}
        d["types_within"] = sum(1 for v in d["ratio"].values() if v is not None and v <= TWIN_RATIO)
        d["adaptation_pays"] = d["types_within"] >= TWIN_MIN_TYPES
    return cases


def adaptation_targets(level: str, cases: Mapping) -> list[dict]:
    """The no-drift target of the long run and the adaptive-vs-twin target per mismatch case."""
    rows = []
    long = cases.get("long", {}).get("adaptive")
    if long:
        dr = long["drift_ratio"]
        ok = all(v is not None and v <= DRIFT_MAX for v in dr.values()) and long["status"] == "ok"
        rows.append({"target": f"rafc@{level} 10-minute walk: last minute RMS <= {DRIFT_MAX:g} x the second minute's",
                     "measured": "/".join("n/a" if v is None else f"{v:.3f}" for v in dr.values())
                     + f" x ({long['status']})", "met": ok})
    for case, d in cases.items():
        if case == "long":
            continue
        rows.append({"target": f"{case}: adaptive / fixed twin <= {TWIN_RATIO:g} on >= {TWIN_MIN_TYPES} of 3 types",
                     "measured": "/".join("n/a" if v is None else f"{v:.3f}" for v in d["ratio"].values()),
                     "met": d["adaptation_pays"]})
    return rows


def adaptation_figure(cases: Mapping):
    """Grouped bars: adaptive / fixed tracking RMS ratio [1] per case and joint type, with the
    target's TWIN_RATIO line (below it adaptation helps). A matplotlib Figure (no pyplot state)."""
    from matplotlib.figure import Figure
    names = list(cases)
    fig = Figure(figsize=(max(6.0, 0.8 * len(names) + 2.0), 3.8))
    ax = fig.subplots()
    colours = {"shoulder": "#4c72b0", "thigh": "#dd8452", "shank": "#55a868"}
    for i, jt in enumerate(JOINT_TYPE_NAMES):
        vals = [(cases[c].get("ratio") or {}).get(jt) for c in names]
        ax.bar([k + (i - 1) * 0.26 for k in range(len(names))], [float("nan") if v is None else v for v in vals],
               width=0.26, color=colours[jt], label=jt)
    ax.axhline(TWIN_RATIO, color="k", lw=0.8, ls="--", label=f"target {TWIN_RATIO:g}")
    ax.axhline(1.0, color="0.5", lw=0.6)
    ax.set_xticks(range(len(names)))
    ax.set_xticklabels(["10-minute nominal" if c == "long" else c for c in names], rotation=30, ha="right",
                       fontsize=8)
    ax.set_ylabel("adaptive / fixed RMS [1]")
    ax.grid(axis="y", alpha=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=8)
    fig.tight_layout()
    return fig


def render_adaptation(out: Path, level: str, cases: Mapping, duration: float) -> Path:
    """comparison.json and comparison.html of the adaptation suite."""
    out = Path(out)
    targets = adaptation_targets(level, cases)
    data = {"suite": "adaptation", "level": level, "duration_s": duration, "cases": cases, "targets": targets}
    write_json(out / "comparison.json", data)
    head = ["case"] + [f"{jt}: adaptive / fixed [deg] (ratio)" for jt in JOINT_TYPE_NAMES] + ["types <= 0.9", "status"]
    body = ["<table><tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in head) + "</tr>"]
    for case, d in cases.items():
        if case == "long":
            continue
        a, f = d["adaptive"]["rms"], d["fixed"]["rms"]
        cells = [html.escape(case)] + [f"{_f(a[jt])} / {_f(f[jt])} ({_f(d['ratio'][jt], 2)})" for jt in JOINT_TYPE_NAMES]
        cells += [str(d["types_within"]), html.escape(f"{d['adaptive']['status']} / {d['fixed']['status']}")]
        body.append("<tr>" + "".join(f"<td class='num'>{c}</td>" for c in cells) + "</tr>")
    body.append("</table>")
    intro = (f"<p>Adaptive <b>rafc@{html.escape(level)}</b> against its fixed-table twin (the same parameters "
             f"and look-ahead, eq. 13 off). Each case is one plant mismatch the controllers do not know; "
             f"RMS over the second half of {duration:g} s runs. The long run is the nominal walk for 10 minutes.</p>")
    from comet_sim.output.htmlreport import fig_to_img_tag
    sections = [("How to read this page", intro), ("Targets", _targets_html(targets)),
                ("Adaptive over fixed, per case", fig_to_img_tag(adaptation_figure(cases),
                                                                 alt="adaptive / fixed tracking RMS per case")),
                ("Mismatch cases", "".join(body))]
    return write_page(out / "comparison.html", f"RAFC adaptation against its fixed twin (rafc@{level})", sections,
                      footer="comet-sim controller benchmark; see docs/benchmark.md")


# ------------------------------------------------------------------ Python API
def scenario_keys(cfg) -> dict:
    """The scenario a comparison shares: the config's keys less the controller's."""
    return {k: v for k, v in cfg.to_dict().items() if k not in ("controller", "lookahead", "controller_params")}


def link_run(m: dict, out: str | Path, name: str) -> dict:
    """Mark a run's metrics with the relative links of its report (and recording, if written)."""
    m["_report"] = f"{name}/report.html"
    if (Path(out) / name / "run.rrd").is_file():
        m["_recording"] = f"{name}/run.rrd"
    return m


def run_default_suite(base, names, out: str | Path | None = None, *, rrd: bool = False, quiet: bool = True,
                      on_run=None) -> dict:
    """Every controller of ``names`` on scenario ``base`` (a WalkConfig); controller -> metrics.

    With ``out`` each run is saved to ``out/<name>/`` and the leaderboard page is
    written there. ``on_run(name, metrics)`` is called after each run; an
    interrupted run ends the suite (the page covers the runs done).
    """
    import comet_sim.base.signals as signals
    from comet_sim.sim.walk import run_walk
    from comet_sim.sim.metrics import compute_metrics
    names = canonical_names(names)
    cfgs = [replace_controller(base, c) for c in names]
    for cfg in cfgs:
        cfg.validate()                       # every controller checked before the first run
    metrics = {}

    def page():
        if out is not None and metrics:      # the page of the runs done, a signal between runs included
            with signals.deferred():
                render_leaderboard(Path(out), metrics, suite="default", scenario=scenario_keys(base),
                                   not_run=[c for c in names if c not in metrics])
    folders = {}
    with contextlib.ExitStack() as held:
        if out is not None:                  # every run's folder claimed before the first run: one that
            from comet_sim.output.outdir import claim_out_dir, holds   # cannot be is refused before simulating
            for c in names:
                p = Path(out) / c
                if p.is_symlink() and holds(out):
                    p.unlink()               # a link in the directory is replaced, never written through
                if not holds(p):
                    folders[c] = held.enter_context(claim_out_dir(p, overwrite=True))
        try:
            for c, cfg in zip(names, cfgs):
                if out is not None:
                    from comet_sim.experiments.walk import run_to_dir
                    try:
                        m = link_run(run_to_dir(cfg, Path(out) / c, rrd=rrd, quiet=quiet), out, c)
                    except KeyboardInterrupt as e:   # a signal held while its files were written: it ran
                        if getattr(e, "comet_sim_metrics", None) is not None:
                            metrics[c] = link_run(e.comet_sim_metrics, out, c)
                        raise
                else:
                    m = compute_metrics(run_walk(cfg, quiet=quiet))
                metrics[c] = m
                if on_run is not None:
                    on_run(c, m)
                if m["status"] == "interrupted":
                    break
        except KeyboardInterrupt:            # a signal between runs: the page of those done
            page()
            raise
        finally:
            for c, od in folders.items():    # the folder of a controller never run goes (if this run made it)
                if c not in metrics:
                    od.release(abandon=True)
        page()                               # (an error writes no page: nothing claims a finished comparison)
    return metrics


#: the scenario keys compare does not take, and why: the controllers are named (family@p) apart
NOT_USED = {"controller_params": "every controller runs with its own tuned defaults, so the comparison stays fair",
            "lookahead": "choose controllers as family@p names (every level is run by default)",
            "controller": "the controllers are named apart, as family@p (compare's controllers, --controllers)"}


def compare(controllers=None, *, out: str | Path | None = None, rrd: bool = False, **scenario) -> dict:
    """The leaderboard of the default suite from Python.

    ``controllers``: ``family@p`` names (default :data:`LEADERBOARD`);
    ``scenario``: walk_config keys shared by every run (default: the default
    walk). With ``out``, each run is saved to ``out/<name>/`` (:func:`comet_sim.save_run`)
    and ``comparison.json`` / ``comparison.html`` are written there. Returns the
    comparison dict (``leaderboard`` rows, ``paper_claim``, ``targets``).
    """
    from comet_sim.sim.scenario import walk_config
    for key, why in NOT_USED.items():
        if scenario.get(key) is not None:
            raise ConfigError(key, f"not used by compare: {why}")
    names = canonical_names(LEADERBOARD if controllers is None else controllers)   # refused before anything runs
    metrics = run_default_suite(walk_config(dict(scenario)), names, out, rrd=rrd)
    return {"leaderboard": leaderboard_rows(metrics), "paper_claim": paper_claim(metrics),
            "targets": check_targets(metrics)}


# ----------------------------------------------------------------------------- the sweep-engine suites

def _run_through_sweep(out: Path, scenarios: list[dict], *, workers: int | None = None,
                       scheduler: str | None = None, quiet: bool = True) -> list[dict]:
    """Run walk scenario dicts through the sweep engine; rows stream into out/results.csv."""
    from comet_sim.experiments.sweep import (HEAD_COLUMNS, RESULTS, ResultsCSV, SweepProgress, check_workers,
                                             connect, execute, result_columns)
    from comet_sim.sim.scenario import walk_config
    check_workers(workers)               # 1..4 x the CPUs: refused before anything is built or written
    for sc in scenarios:
        walk_config(sc)                  # every scenario validated before anything runs
    client, cluster = connect(workers, scheduler)
    try:
        cols = list(HEAD_COLUMNS) + list(dict.fromkeys(k for sc in scenarios for k in sc))
        sink = ResultsCSV(out / RESULTS, cols, columns=result_columns("walk"))
        bar = SweepProgress(len(scenarios), 0, enabled=not quiet)
        try:
            rows = execute(client, "walk", scenarios, sink, progress=bar)
        finally:
            bar.close()
            sink.close()
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    return rows


#: the keys a held-out suite takes from its caller; every other key is drawn per held-out scenario
HELDOUT_KEYS = ("duration", "speed", "direction", "gait", "timestep")


def _refuse_dropped(scenario: Mapping[str, Any], keys, suite: str, why: str) -> None:
    """ConfigError for a key of ``scenario`` set away from its default that ``suite`` would drop."""
    from comet_sim.sim.scenario import WalkConfig
    default = WalkConfig().to_dict()
    for k, v in scenario.items():
        if k in keys or k in ("controller", "lookahead", "controller_params"):
            continue
        if k not in default or default[k] != v:
            raise ConfigError(k, f"not used by the {suite} suite: {why}; allowed keys: {', '.join(keys)}")


#: the scenario keys the adaptation suite takes from the options (the rest are its mismatch cases')
ADAPTATION_KEYS = ("duration", "speed", "direction", "gait", "timestep", "seed")


def check_heldout_scenario(scenario: Mapping[str, Any]) -> dict:
    """The keys of ``scenario`` the held-out suite uses (:data:`HELDOUT_KEYS`; ``duration`` at least
    :data:`~comet_sim.experiments.benchmark.MIN_SCORE_DURATION_S`, by default the tuning's 240 s).
    ConfigError for a key set away from its default that the suite would drop (each held-out
    scenario draws its own plant, terrain and seed) or a run too short to score."""
    from comet_sim.experiments.benchmark import MIN_SCORE_DURATION_S, SCORE_DURATION_S
    _refuse_dropped(scenario, HELDOUT_KEYS, "held-out", "each held-out scenario draws its own plant, terrain and seed")
    keep = {k: v for k, v in scenario.items() if k in HELDOUT_KEYS}
    keep.setdefault("duration", SCORE_DURATION_S)
    if not MIN_SCORE_DURATION_S <= float(keep["duration"]) <= 7200.0:
        raise ConfigError("duration", f"{keep['duration']:g} s: the held-out ranking scores the second half of "
                                      f"long runs, so that drift shows: allowed [{MIN_SCORE_DURATION_S:g}, 7200] s "
                                      f"(default {SCORE_DURATION_S:g})")
    return keep


def run_heldout_suite(scenario: Mapping[str, Any], names: list[str], out: Path, *, workers: int | None = None,
                      scheduler: str | None = None, quiet: bool = True) -> dict:
    """The held-out suite (``compare --suite heldout``) into ``out``: every controller on every held-out
    scenario through the sweep engine, aggregated (mean and worst case) and rendered; returns the aggregate."""
    keep = check_heldout_scenario(scenario)
    rows = _run_through_sweep(out, heldout_scenarios(keep, names), workers=workers, scheduler=scheduler,
                              quiet=quiet)
    agg = aggregate_heldout(rows)
    render_leaderboard(out, {}, suite="heldout", scenario=keep, heldout=agg)
    return agg


def run_adaptation_suite(scenario: Mapping[str, Any], level: str, out: Path, *, duration: float | None = None,
                         workers: int | None = None, scheduler: str | None = None, quiet: bool = True) -> list[dict]:
    """The adaptation suite (``compare --suite adaptation``) into ``out``: adaptive rafc at ``level`` against
    its fixed-table twin under each plant mismatch; returns the sweep rows."""
    from comet_sim.controllers.registry import resolve_controller
    from comet_sim.experiments.benchmark import SCORE_DURATION_S
    from comet_sim.experiments.sweep import run_id
    from comet_sim.experiments.benchmark import MIN_SCORE_DURATION_S
    lvl = resolve_controller("rafc", level).level
    duration = duration if duration is not None else SCORE_DURATION_S
    if not MIN_SCORE_DURATION_S <= float(duration) <= 7200.0:
        raise ConfigError("duration", f"{duration:g} s: the adaptation suite scores the second half of long "
                                      f"runs: allowed [{MIN_SCORE_DURATION_S:g}, 7200] s (default {SCORE_DURATION_S:g})")
    _refuse_dropped(scenario, ADAPTATION_KEYS, "adaptation",
                    "each case sets its own plant mismatch (payload, pressure, dead zone, delay, lag, friction, terrain)")
    keep = {k: v for k, v in scenario.items() if k in ADAPTATION_KEYS and k != "duration"}
    jobs = adaptation_jobs(keep, lvl, duration)
    rows = _run_through_sweep(out, [sc for _, _, sc in jobs], workers=workers, scheduler=scheduler, quiet=quiet)
    cases = aggregate_adaptation(jobs, {r["run_id"]: r for r in rows}, run_id)
    render_adaptation(out, lvl, cases, duration)
    return rows


def rerender_comparison(d: Path) -> Path:
    """comparison.html of a ``compare`` directory, from its comparison.json (and the runs' metrics)."""
    data = json.loads((d / "comparison.json").read_text())
    suite = data.get("suite") if isinstance(data, dict) else None
    if suite == "default":
        metrics = {}
        for row in data["leaderboard"]:
            name = str(row["controller"])
            sub = d / name
            if "/" in name or name.startswith(".") or not (sub / "metrics.json").is_file():
                raise ConfigError("dir", f"{d} lacks {name}/metrics.json, which comparison.json lists")
            from comet_sim.output.walk_report import check_walk_metrics
            try:
                m = json.loads((sub / "metrics.json").read_text())
            except (ValueError, OSError, RecursionError) as e:    # json.JSONDecodeError is a ValueError
                raise ConfigError("dir", f"{sub / 'metrics.json'} is not readable JSON "
                                         f"({' '.join(str(e).split())[:200]})") from None
            check_walk_metrics(m, str(sub / "metrics.json"))
            metrics[name] = link_run(m, d, name)
        not_run = data.get("not_run")
        not_run = [str(c) for c in not_run] if isinstance(not_run, list) else []
        return render_leaderboard(d, metrics, suite="default", scenario=data.get("scenario"), not_run=not_run)
    if suite == "heldout":
        heldout = data["heldout"]
        if isinstance(heldout, dict) and "units" not in heldout:     # a file of before the units were named
            heldout = {**heldout, "units": dict(HELDOUT_UNITS)}
        return render_leaderboard(d, {}, suite="heldout", scenario=data.get("scenario"), heldout=heldout)
    if suite == "adaptation":
        return render_adaptation(d, str(data["level"]), data["cases"], float(data["duration_s"]))
    raise ConfigError("dir", f"{d}/comparison.json is not a walking benchmark (a gyro-compare directory is "
                             "re-rendered by running gyro-compare again)")

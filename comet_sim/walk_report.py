"""Files of a walking run: ``timeseries.csv``, ``metrics.json``, ``report.html``, comparisons.

The report is rendered from the run's files only (``comet-sim report DIR``
re-renders it without simulating). Figures follow the paper (Barai & Nonami
2007): joint tracking per joint type (Figs. 10-12), the foot path in the X-Z
plane (Fig. 13), the compensation input (Fig. 14), the total input (Fig. 15),
roll and pitch (Fig. 16), plus the stability margin and a metrics table.
"""
from __future__ import annotations

import html
import json
import math
import warnings
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from gaits.ik import leg_fk  # noqa: E402

from .htmlreport import fig_to_img_tag, metrics_table, write_page  # noqa: E402
from .outdir import atomic_target, write_text_atomic  # noqa: E402
from .robot import JOINT_NAMES  # noqa: E402

TYPES = ("shoulder", "thigh", "shank")


def timeseries_columns() -> list[str]:
    cols = ["t"]
    for j in JOINT_NAMES:
        cols += [f"{j}_ref", f"{j}_pos", f"{j}_u", f"{j}_uhyd"]
    return cols + ["roll_deg", "pitch_deg", "yaw_deg", "x", "y", "z", "margin_m"]


def write_timeseries(res, path: Path) -> None:
    """One row per control tick; joint angles in rad."""
    n = res.n
    parts = [res.t[:, None]]
    per = np.stack([res.q_ref, res.q, res.u, res.u_hyd], axis=-1).reshape(n, 4 * len(JOINT_NAMES))
    parts += [per, np.rad2deg(res.rpy), res.xyz, res.margin[:, None]]
    data = np.hstack(parts) if n else np.zeros((0, len(timeseries_columns())))
    with atomic_target(path) as tmp:          # a temporary name, fsync, rename: never a partial file
        np.savetxt(tmp, data, delimiter=",", header=",".join(timeseries_columns()), comments="", fmt="%.10g")


def read_timeseries(path: Path) -> dict[str, np.ndarray]:
    with open(path) as fh:
        cols = fh.readline().strip().split(",")
    with warnings.catch_warnings():       # a run stopped at tick 0 has a header and no rows
        warnings.simplefilter("ignore", UserWarning)
        data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    if data.size == 0:
        data = np.zeros((0, len(cols)))
    return {c: data[:, i] for i, c in enumerate(cols)}


def write_metrics(metrics: dict, path: Path) -> None:
    """metrics.json, strict JSON, written atomically (a temporary name, fsync, rename)."""
    write_text_atomic(path, json.dumps(metrics, indent=2, sort_keys=True, allow_nan=False) + "\n")


def target_checks(m: dict) -> list[tuple[str, str, bool | None]]:
    """The issue's walking targets as (target, measured, holds) rows for one run."""
    sc = m["scenario"]
    rough = sc.get("terrain") == "rough"
    stressed = rough or sc.get("payload", 0) > 0 or sc.get("supply_pressure", 14) < 14 or sc.get("friction", 0.8) < 0.8
    lim = 4.0 if stressed else 2.0
    rows = [("does not fall", m["status"], m["status"] == "ok")]
    pk = max(m["roll_deg"]["peak"] or 0, m["pitch_deg"]["peak"] or 0)
    rows.append((f"roll/pitch peak <= {lim:g} deg", f"{pk:.2f} deg", pk <= lim))
    if not stressed:
        rms = max(m["roll_deg"]["rms"] or 0, m["pitch_deg"]["rms"] or 0)
        rows.append(("roll/pitch RMS <= 1 deg", f"{rms:.2f} deg", rms <= 1.0))
        ms = m.get("mean_speed_mps")
        if ms is not None and sc.get("speed"):
            rel = ms / sc["speed"] - 1
            rows.append(("mean speed within +-15 % of command", f"{ms:.4f} m/s ({rel:+.1%})", abs(rel) <= 0.15))
        for jt in TYPES:
            v = m["tracking_rms_deg"][jt]
            rows.append((f"{jt} tracking RMS <= 1 deg", "n/a" if v is None else f"{v:.2f} deg",
                         None if v is None else v <= 1.0))
    return rows


def _targets_html(m: dict) -> str:
    mark = {True: "holds", False: "NOT met", None: "n/a"}
    e = lambda v: html.escape(str(v))
    rows = "".join(f"<tr><td>{e(a)}</td><td>{e(b)}</td><td>{e(mark.get(c, c))}</td></tr>"
                   for a, b, c in target_checks(m))
    return f"<table><tr><th>target</th><th>measured</th><th></th></tr>{rows}</table>"


def _mark_faults(ax, m):
    for f in m.get("faults", []):
        ax.axvline(f["t"], color="red", ls=":", lw=1)


def steady_cycle(ts, m) -> np.ndarray | None:
    """Mask of the last complete gait cycle of a run (phase-aligned), or None if there is none."""
    per, t0 = m.get("gait_period_s"), m.get("gait_start_s")
    t = ts["t"]
    if not per or t0 is None or not len(t):
        return None
    n = math.floor((t[-1] + 1e-9 - t0) / per)           # cycles completed by the last sample
    if n < 2:
        return None
    a = t0 + (n - 1) * per
    mask = (t >= a - 1e-9) & (t < a + per - 1e-9)
    return mask if mask.sum() > 2 else None


def _fig_tracking(ts, m, leg="L1"):
    cyc = steady_cycle(ts, m)
    ncol = 2 if cyc is not None else 1
    fig, axes = plt.subplots(3, ncol, figsize=(12 if ncol == 2 else 9, 7), squeeze=False,
                             gridspec_kw={"width_ratios": [3, 1] if ncol == 2 else [1]})
    for row, jt in enumerate(TYPES):
        j = f"{leg}_{jt}"
        for col in range(ncol):
            ax = axes[row, col]
            sel = slice(None) if col == 0 else cyc
            tt = ts["t"][sel]
            ax.plot(tt, np.rad2deg(ts[f"{j}_ref"][sel]), "k--", lw=1.2, label="reference")
            ax.plot(tt, np.rad2deg(ts[f"{j}_pos"][sel]), lw=1.2, label=m["controller"])
            ax.grid(alpha=.3)
            if col == 0:
                ax.set_ylabel(f"{jt} angle [deg]")
                _mark_faults(ax, m)
        axes[row, 0].sharex(axes[0, 0])
    axes[-1, 0].set_xlabel("time [s]")
    if ncol == 2:
        axes[0, 1].set_title("one steady cycle", fontsize=10)
        axes[-1, 1].set_xlabel("time [s]")
    axes[0, 0].set_title("full run", fontsize=10)
    fig.legend(*axes[0, 0].get_legend_handles_labels(), loc="upper right", ncol=2, fontsize=9)
    fig.suptitle(f"Joint tracking, leg {leg} (cf. Figs. 10-12)", x=0.3)
    fig.tight_layout(rect=(0, 0, 1, 0.95))
    return fig


def _fig_foot_path(ts, m=None, leg="L1"):
    q_ref = np.stack([ts[f"{leg}_{jt}_ref"] for jt in TYPES], -1)
    q = np.stack([ts[f"{leg}_{jt}_pos"] for jt in TYPES], -1)
    p_ref, p = leg_fk(leg, q_ref), leg_fk(leg, q)
    cyc = steady_cycle(ts, m) if m is not None else None
    ncol = 2 if cyc is not None else 1
    fig, axes = plt.subplots(1, ncol, figsize=(12 if ncol == 2 else 7, 4), squeeze=False)
    for col in range(ncol):
        ax = axes[0, col]
        sel = slice(None) if col == 0 else cyc
        ax.plot(p_ref[sel, 0], p_ref[sel, 2], "k--", lw=1.2, label="reference")
        ax.plot(p[sel, 0], p[sel, 2], lw=1.2, label="actual")
        ax.set_xlabel("X (body frame) [m]")
        ax.set_ylabel("Z (body frame) [m]")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=.3)
        ax.set_title("full run" if col == 0 else "one steady cycle", fontsize=10)
    axes[0, 0].legend(loc="best", fontsize=9)
    fig.suptitle(f"Foot path of {leg} in the X-Z plane (cf. Fig. 13)")
    fig.tight_layout()
    return fig


def _fig_inputs(ts, m, key, title, leg="L1"):
    fig, ax = plt.subplots(figsize=(9, 3.5))
    for jt in TYPES:
        ax.plot(ts["t"], ts[f"{leg}_{jt}_{key}"], lw=1, label=jt)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("valve command")
    ax.grid(alpha=.3)
    ax.legend()
    _mark_faults(ax, m)
    ax.set_title(title)
    return fig


def _fig_attitude(ts, m):
    fig, axes = plt.subplots(2, 1, figsize=(9, 5), sharex=True)
    axes[0].plot(ts["t"], ts["roll_deg"], label="roll")
    axes[0].plot(ts["t"], ts["pitch_deg"], label="pitch")
    axes[0].set_ylabel("[deg]")
    axes[0].legend()
    axes[0].set_title("Body roll and pitch (cf. Fig. 16)")
    axes[1].plot(ts["t"], ts["margin_m"], color="tab:green")
    axes[1].set_ylabel("static margin [m]")
    axes[1].set_xlabel("time [s]")
    for ax in axes:
        ax.grid(alpha=.3)
        _mark_faults(ax, m)
    return fig


def render_report(out: Path) -> Path:
    """Render ``out/report.html`` from ``out/timeseries.csv`` and ``out/metrics.json``."""
    out = Path(out)
    m = json.loads((out / "metrics.json").read_text())
    ts = read_timeseries(out / "timeseries.csv")
    sections = []
    esc = lambda v: html.escape(str(v))
    head = (f"<p>controller <b>{esc(m['controller'])}</b>, status <b>{esc(m['status'])}</b>"
            + (f" ({esc(m['cause'])})" if m.get("cause") else "") + f", {float(m['sim_time_s']):.1f} s simulated.</p>")
    sections.append(("Outcome and targets", head + _targets_html(m)))
    if len(ts["t"]):
        figs = [("Joint tracking (Figs. 10-12)", _fig_tracking(ts, m)),
                ("Foot path, X-Z plane (Fig. 13)", _fig_foot_path(ts, m)),
                ("Compensation input u_hyd (Fig. 14)",
                 _fig_inputs(ts, m, "uhyd", "Delay compensation input u_hyd, leg L1 (cf. Fig. 14)")),
                ("Total input u (Fig. 15)", _fig_inputs(ts, m, "u", "Total valve command u, leg L1 (cf. Fig. 15)")),
                ("Roll, pitch and stability margin (Fig. 16)", _fig_attitude(ts, m))]
        for title, fig in figs:
            sections.append((title, fig_to_img_tag(fig, alt=title)))
            plt.close(fig)
    if m.get("faults"):
        sections.append(("Faults (red dotted lines)", metrics_table({f"t={f['t']:.2f} s": f for f in m["faults"]})))
    summary = {k: m[k] for k in ("tracking_rms_deg", "tracking_rms_mm", "roll_deg", "pitch_deg", "distance_m",
                                 "mean_speed_mps", "lateral_drift_m", "yaw_drift_deg", "min_margin_m",
                                 "theta_norm_max") if k in m}
    sections.append(("Metrics", metrics_table(summary, digits=4)))
    sections.append(("Per joint", metrics_table(m["joints"], digits=4)))
    sections.append(("Scenario", metrics_table(m["scenario"])))
    return write_page(out / "report.html", f"COMET-III walk: {m['controller']}", sections,
                      footer="comet-sim; figures after Barai & Nonami, Robotica 25 (2007)")

"""Files of a MEMS gyroscope run: the time series CSV, metrics.json, the rerun recording, the report.

``timeseries.csv`` (t_nd, x_nd, y_nd, xd_nd, yd_nd, xm_nd, ym_nd, ux_nd, uy_nd, s_x_nd, s_y_nd;
every ``csv_stride``-th step; ``_nd``: the gyroscope's quantities are non-dimensional), ``metrics.json``
(byte-deterministic except the ``wall`` key), ``run.rrd`` (rerun: the
proof-mass path beside the reference in the x-y plane, and the time series)
and ``report.html`` (the metrics, the scenario and the figures of the paper's
section 4). Each is written atomically; :func:`comet_sim.experiments.gyro.write_outputs`
writes the set.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from comet_sim.output.jsonio import write_json
from comet_sim.output.outdir import atomic_target
from comet_sim.sim.gyro import GyroResult

__all__ = ["CSV_COLUMNS", "timeseries_table", "write_csv", "write_metrics", "write_rrd", "write_report",
           "plottable"]

#: The header of timeseries.csv. ``_nd``: non-dimensional, the units of eq. 2 (time in 1/w0,
#: displacement in q0, velocity in q0 w0, force per unit mass in q0 w0^2; docs/papers.md).
CSV_COLUMNS = ("t_nd", "x_nd", "y_nd", "xd_nd", "yd_nd", "xm_nd", "ym_nd", "ux_nd", "uy_nd", "s_x_nd", "s_y_nd")


#: Values beyond this magnitude are left out of the figures (matplotlib's axis limits overflow near 1e308).
PLOT_LIMIT = 1e100


#: the gyroscope's time axis: the model is non-dimensional, as eq. 2 (time in 1/w0, lengths in q0)
T_AXIS = "t [nd]"


def plottable(a) -> np.ndarray:
    """``a`` as floats with NaN in place of non-finite values and of those beyond :data:`PLOT_LIMIT`
    (matplotlib leaves NaN out), so a diverged run's figures show what is finite."""
    a = np.array(a, dtype=float)
    with np.errstate(invalid="ignore"):
        a[~(np.abs(a) <= PLOT_LIMIT)] = np.nan
    return a


def timeseries_table(res: GyroResult, stride: int | None = None) -> np.ndarray:
    a = res.arrays
    st = stride or res.config.csv_stride
    tab = np.column_stack([a["t"], a["q"], a["qd"], a["qm"], a["u"], a["s"]])
    return tab[::st]


def write_csv(res: GyroResult, path: Path) -> None:
    tab = timeseries_table(res)
    with atomic_target(path) as tmp:
        np.savetxt(tmp, tab, delimiter=",", header=",".join(CSV_COLUMNS), comments="", fmt="%.10g")


def write_metrics(metrics: dict, path: Path, wall: dict | None = None) -> None:
    out = dict(metrics)
    if wall is not None:
        out["wall"] = wall
    write_json(path, out)  # a diverged run's empty window: its metrics are null


def write_rrd(res: GyroResult, path: Path) -> None:
    """run.rrd: proof-mass path beside the reference in the x-y plane, plus time series (atomically)."""
    with atomic_target(path) as tmp:
        _write_rrd(res, tmp)


def _write_rrd(res: GyroResult, path: Path) -> None:
    import rerun as rr

    a = res.arrays
    st = res.config.csv_stride
    t = a["t"][::st]
    q, qm, u, s = a["q"][::st], a["qm"][::st], a["u"][::st], a["s"][::st]
    e = qm - q
    rec = rr.RecordingStream("comet-sim-gyro", recording_id=f"gyro-{res.config.controller}-"
                             f"{res.config.disturbance}-{res.config.seed}")
    rec.save(str(path))
    try:
        rec.log("plane/reference_path", rr.LineStrips2D([qm], colors=[[120, 120, 255]]), static=True)
        rec.log("plane/proof_mass_path", rr.LineStrips2D([q], colors=[[255, 140, 0]]), static=True)
        # the model's time is non-dimensional (1/w0), which a duration timeline would show as seconds:
        # the timeline is the step (the time is step x timestep) and every series names [nd]
        times = [rr.TimeColumn("step", sequence=np.arange(0, len(a["t"]), st)[:len(t)])]
        rec.send_columns("plane/proof_mass", times, rr.Points2D.columns(positions=q))
        rec.send_columns("plane/reference", times, rr.Points2D.columns(positions=qm))
        rec.send_columns("timeseries/t_nd", times, rr.Scalars.columns(scalars=t))
        for name, col in (("x", q[:, 0]), ("y", q[:, 1]), ("x_m", qm[:, 0]), ("y_m", qm[:, 1]),
                          ("e_x", e[:, 0]), ("e_y", e[:, 1]), ("u_x", u[:, 0]), ("u_y", u[:, 1]),
                          ("s_x", s[:, 0]), ("s_y", s[:, 1])):
            group = {"x": "position", "y": "position", "x_m": "position", "y_m": "position",
                     "e_x": "error", "e_y": "error", "u_x": "input", "u_y": "input",
                     "s_x": "sliding", "s_y": "sliding"}[name]
            rec.send_columns(f"timeseries/{group}/{name}_nd", times, rr.Scalars.columns(scalars=col))
    finally:
        rec.flush()
        rec.disconnect()


def _figures(res: GyroResult) -> list[tuple[str, object]]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    a = res.arrays
    st = max(1, res.config.csv_stride)
    t, q, qm, u, s = a["t"][::st], a["q"][::st], a["qm"][::st], a["u"][::st], a["s"][::st]
    with np.errstate(all="ignore"):
        e = plottable(qm - q)
    q, u, s = plottable(q), plottable(u), plottable(s)
    lab = f"{res.config.controller}, {res.config.disturbance}"
    figs = []
    fig, ax = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    for i, n in enumerate("xy"):
        ax[i].plot(t, qm[:, i], "b--", lw=1, label=f"{n}_m (reference)")
        ax[i].plot(t, q[:, i], "r", lw=0.8, label=n)
        ax[i].set_ylabel(f"{n} [nd]"); ax[i].legend(loc="upper right", fontsize=8)
    ax[1].set_xlabel(T_AXIS); fig.suptitle(f"Tracking trajectories ({lab}) - cf. Figs. 4, 6")
    figs.append(("Trajectories x, y against the reference (Figs. 4, 6)", fig))
    fig, ax = plt.subplots(figsize=(5, 5))
    ax.plot(qm[:, 0], qm[:, 1], "b--", lw=0.8, label="reference")
    ax.plot(q[:, 0], q[:, 1], "r", lw=0.5, label="proof mass")
    ax.set_xlabel("x [nd]"); ax.set_ylabel("y [nd]"); ax.set_aspect("equal"); ax.legend(fontsize=8)
    ax.set_title("Proof-mass path in the x-y plane")
    figs.append(("Proof-mass path in the x-y plane", fig))
    fig, ax = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    for i, n in enumerate("xy"):
        ax[i].plot(t, e[:, i], "k", lw=0.8); ax[i].set_ylabel(f"e_{n} [nd]")
        ax[i].axvline(res.config.t0, color="g", ls=":", lw=1)
    ax[1].set_xlabel(T_AXIS); fig.suptitle(f"Tracking errors ({lab}) - cf. Figs. 5, 7, 10, 11")
    figs.append(("Tracking errors e = q_m - q (Figs. 5, 7, 10, 11); dotted: window start t0", fig))
    w = t >= res.config.t0
    if w.any():
        fig, ax = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
        for i, n in enumerate("xy"):
            ax[i].plot(t[w], e[w, i], "k", lw=0.6); ax[i].set_ylabel(f"e_{n} [nd]")
        ax[1].set_xlabel(T_AXIS); fig.suptitle(f"Tracking errors in the metrics window ({lab})")
        win = res.metrics.get("window_nd")
        span = f"[{win[0]:g}, {win[1]:g}]" if win else f"from t0 = {res.config.t0:g}"
        figs.append((f"Tracking errors in the metrics window {span} (zoom)", fig))
    fig, ax = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    for i, n in enumerate("xy"):
        ax[i].plot(t, u[:, i], "m", lw=0.6); ax[i].set_ylabel(f"u_{n} [nd]")
    ax[1].set_xlabel(T_AXIS); fig.suptitle(f"Control inputs ({lab}) - cf. Fig. 8")
    figs.append(("Control inputs (Fig. 8)", fig))
    fig, ax = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    for i, n in enumerate("xy"):
        ax[i].plot(t, s[:, i], "c", lw=0.6); ax[i].set_ylabel(f"s_{n} [nd]")
    ax[1].set_xlabel(T_AXIS); fig.suptitle(f"Sliding variable s = e^T P b_c ({lab}) - cf. Fig. 9")
    figs.append(("Sliding variable s = e^T P b_c (Fig. 9)", fig))
    return figs


def write_report(res: GyroResult, path: Path) -> None:
    import matplotlib.pyplot as plt

    from comet_sim.output.htmlreport import fig_to_img_tag, metrics_table, write_page

    sections = []
    m = {k: v for k, v in res.metrics.items() if k != "scenario"}
    sections.append(("Metrics", metrics_table(m)))
    sections.append(("Scenario", metrics_table(res.metrics["scenario"])))
    for title, fig in _figures(res):
        sections.append((title, fig_to_img_tag(fig)))
        plt.close(fig)
    write_page(path, f"MEMS gyroscope: {res.config.controller} under {res.config.disturbance}", sections)

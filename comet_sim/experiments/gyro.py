"""The MEMS gyroscope experiment: simulate one scenario and write its files.

The plant is :mod:`comet_sim.plants.gyro` (eq. 2, the paper's scenario and
disturbances), the loop and its metrics :mod:`comet_sim.sim.gyro`, the files
:mod:`comet_sim.output.gyro`.

Outputs (:func:`write_outputs`)
-------------------------------
``timeseries.csv`` (t_nd, x_nd, y_nd, ..., s_y_nd: non-dimensional; every ``csv_stride``-th
step), ``metrics.json`` (byte-deterministic except the ``wall`` key),
``run.rrd`` (rerun) and ``report.html``.
"""
from __future__ import annotations

import contextlib
import time
from pathlib import Path

import comet_sim.base.signals as signals
from comet_sim.output.gyro import write_csv, write_metrics, write_report, write_rrd
from comet_sim.output.outdir import ensure_dir, remove_stale
from comet_sim.sim.gyro import GyroConfig, GyroResult, simulate

__all__ = ["write_outputs", "run"]


def write_outputs(res: GyroResult, out: Path, *, rrd: bool = True, report: bool = True,
                  wall: dict | None = None) -> None:
    """Write timeseries.csv, run.rrd (unless ``rrd`` is false), report.html and metrics.json, last.

    Each file atomically, with signals deferred; files of a previous run in ``out`` that this one
    does not rewrite (run.rrd with ``rrd=False``, say) are removed.
    """
    out = ensure_dir(out)
    with signals.deferred():
        write_csv(res, out / "timeseries.csv")
        written = ["timeseries.csv", "metrics.json"]
        if rrd:
            write_rrd(res, out / "run.rrd")
            written.append("run.rrd")
        if report:
            write_report(res, out / "report.html")
            written.append("report.html")
        write_metrics(res.metrics, out / "metrics.json", wall)
        remove_stale(out, written)


def run(cfg: GyroConfig, out: Path | None, *, rrd: bool = True, report: bool = True,
        handle_sigint: bool = True) -> GyroResult:
    """Simulate and (if ``out``) write every output; Ctrl-C (or SIGTERM/SIGHUP) stops after the current step."""
    started = time.time()
    t_wall = time.perf_counter()
    guard = signals.guard() if handle_sigint else contextlib.nullcontext(None)
    with guard as stop:
        res = simulate(cfg, stop=stop)
        sim_s = time.perf_counter() - t_wall
        if out is not None:
            wall = {"started_unix": started, "simulate_s": sim_s}
            write_outputs(res, out, rrd=rrd, report=report, wall=wall)
            wall["total_s"] = time.perf_counter() - t_wall
            write_metrics(res.metrics, Path(out) / "metrics.json", wall)
    return res

"""Save a walking run: simulate a scenario and write its files into an output directory.

:func:`run_to_dir` (``comet_sim.save_run``) writes ``timeseries.csv``, ``metrics.json``,
``report.html`` and ``run.rrd`` (with its blueprint ``run.rbl``), atomically, metrics.json last.
"""
from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Any, Mapping

from comet_sim.base.config import ConfigError
from comet_sim.base.status import RunStatus
from comet_sim.sim.scenario import WalkConfig

__all__ = ["EXIT", "RUN_FILES", "check_walk_runnable", "run_to_dir", "save_run"]

#: The exit code of each run status (the CLI's; :class:`comet_sim.base.status.RunStatus`).
EXIT = {s.value: s.exit_code for s in RunStatus}

RUN_FILES = ("timeseries.csv", "run.rrd", "report.html", "metrics.json")


def check_walk_runnable(cfg: WalkConfig) -> WalkConfig:
    """Refuse (ConfigError, exit 2) what WalkConfig lets through but cannot run: a duration
    shorter than one control period, a negative seed."""
    from comet_sim.base.config import check_range
    from comet_sim.base.constants import CONTROL_PERIOD, SEED_MAX
    if cfg.duration < CONTROL_PERIOD:
        raise ConfigError("duration", f"{cfg.duration:g} s is shorter than one control period "
                                      f"({CONTROL_PERIOD:g} s); allowed >= {CONTROL_PERIOD:g}")
    check_range("seed", cfg.seed, 0, SEED_MAX)
    return cfg


def run_to_dir(cfg: WalkConfig | Mapping[str, Any], out: str | Path, *, rrd: bool = True, quiet: bool = True,
               live: str | None = None, viewer: bool = False, video: str | Path | None = None,
               video_rrd: bool = False, video_size: tuple[int, int] = (640, 480), video_fps: int = 30) -> dict:
    """Simulate ``cfg`` and write timeseries.csv, metrics.json, report.html (and run.rrd; fuzzy.npz for a
    controller with fuzzy tables, e.g. rafc) into ``out``, and run.rbl (the recording's blueprint) beside run.rrd.
    ``cfg``: a :class:`~comet_sim.sim.scenario.WalkConfig` or a mapping of its keys.

    ``out`` is claimed here unless this process holds it already (the command line claims it
    first): made if missing, reused if it exists (the files of a run there replaced), refused
    (ConfigError naming ``out``) where it is a symbolic link, a file or a directory another run
    holds (:func:`comet_sim.output.outdir.claimed`). The files are written in a hidden staging directory inside
    ``out`` and renamed into place, metrics.json last, with signals deferred meanwhile; files of a
    previous run that this one does not rewrite (run.rrd, run.rbl with ``rrd=False``) are removed.

    Watching (:mod:`comet_sim.output.liveview`, :mod:`comet_sim.output.video`): ``live`` ``"spawn"`` or a gRPC
    address streams the recording as the run goes; ``viewer`` opens MuJoCo's passive viewer;
    ``video`` renders an mp4 after the run, ``video_rrd`` embeds it in run.rrd. Where one of them
    cannot work (no display, no GL backend, no encoder) one line says so and the run completes.
    """
    from comet_sim.output.outdir import claimed
    from comet_sim.sim.batch import as_walk_config
    cfg = check_walk_runnable(as_walk_config(cfg))      # or a mapping of its keys, as run_walk takes
    with claimed(out) as path:
        return _run_to_dir(cfg, path, rrd=rrd, quiet=quiet, live=live, viewer=viewer, video=video,
                           video_rrd=video_rrd, video_size=video_size, video_fps=video_fps)


def _run_to_dir(cfg: WalkConfig, out: Path, *, rrd: bool, quiet: bool, live: str | None, viewer: bool,
                video: str | Path | None, video_rrd: bool, video_size: tuple[int, int], video_fps: int) -> dict:
    """:func:`run_to_dir` into the claimed directory ``out``."""
    from comet_sim.output.outdir import ensure_dir
    from comet_sim.plants.comet3 import Comet3
    from comet_sim.sim.walk import run_walk
    out = ensure_dir(out)
    robot = Comet3(cfg.plant_config())
    from comet_sim.output.liveview import PassiveViewer, observers, open_live
    from comet_sim.output.recording import recording_id
    stream = open_live(robot.m, live == "spawn", None if live in (None, "spawn") else live,
                       recording_id(cfg), rrd=rrd)
    view = PassiveViewer(robot.m, robot.d) if viewer else None
    try:
        res = run_walk(cfg, quiet=quiet, robot=robot, on_tick=observers(stream, view))
    finally:
        if view is not None:
            view.close()
    if stream is not None:
        try:
            stream.finish(res)
        except Exception as e:             # the viewer went away: the run's files are still written
            print(f"live view: {' '.join(f'{type(e).__name__}: {e}'.split())[:200]}", file=sys.stderr)
    mp4 = tmp_mp4 = None
    cut: KeyboardInterrupt | None = None             # a signal that stopped the video: raised once the files are written
    try:
        if (video is not None or (video_rrd and rrd)) and res.status == "interrupted":
            print("video: the run was interrupted; no video rendered", file=sys.stderr)
        elif video is not None or (video_rrd and rrd):
            from comet_sim.output.video import render_walk_video
            if video is None:                                    # --video-rrd alone: a temporary mp4
                tmp_mp4 = out / f".video-{os.getpid()}.mp4"
            try:
                info = render_walk_video(robot.m, res, video or tmp_mp4, width=video_size[0],
                                         height=video_size[1], fps=video_fps)
            except KeyboardInterrupt as e:                       # the run's files are still written
                print("video: interrupted; no video written (the run's files are)", file=sys.stderr)
                info, cut = None, e
                e.comet_sim_stage = "video"                      # type: ignore[attr-defined]
            mp4 = info and info["path"]
            if info and not quiet:
                print(f"video: {info['frames']} frames {info['width']}x{info['height']} at {info['fps']} fps "
                      f"({info['bytes'] / 1e6:.1f} MB, {info['backend']}, {info['wall_s']:.0f} s) -> {info['path']}")
        embed = mp4 if (video_rrd and mp4) else None
        done: list = []
        try:
            _write_run(out, res, robot, rrd, embed, done)
        except KeyboardInterrupt as e:        # a signal while the files were written: they are, whole
            if done:
                e.comet_sim_metrics = done[0]                    # type: ignore[attr-defined]
            raise
        metrics = done[0]
    finally:
        if tmp_mp4 is not None:
            tmp_mp4.unlink(missing_ok=True)
    if cut is not None:
        cut.comet_sim_metrics = metrics                          # type: ignore[attr-defined]
        raise cut
    return metrics


def _write_run(out, res, robot, rrd: bool, embed, done: list) -> None:
    """Write a walk's files into ``out`` (staged, metrics.json last, signals deferred meanwhile);
    its metrics are appended to ``done`` once published, so that a signal held meanwhile (raised
    as the writing ends) still finds them."""
    import comet_sim.base.signals as signals
    from comet_sim.output.outdir import KNOWN_FILES, publish, remove_stale, remove_stale_runs, staging
    from comet_sim.output.recording import BLUEPRINT_FILE, save_blueprint, write_walk_rrd
    from comet_sim.output.walk_report import FUZZY_FILE, render_report, write_fuzzy, write_metrics, write_timeseries
    from comet_sim.sim.metrics import compute_metrics
    with signals.deferred(), staging(out) as st:
        from comet_sim.output.htmlreport import provenance
        metrics = compute_metrics(res)
        # what made these numbers, for a later `report`: under "wall", with what the configuration
        # and seed do not determine (the wall-clock time), so that the rest stays identical
        metrics["wall"] = {**metrics.get("wall", {}), "provenance": provenance()}
        write_timeseries(res, st / "timeseries.csv")
        write_metrics(metrics, st / "metrics.json")
        write_fuzzy(res, st / FUZZY_FILE)          # fuzzy controllers only (theta, xi): the report's fuzzy views
        if rrd:
            write_walk_rrd(st / "run.rrd", res, robot.m, res.contact, video=embed)
            save_blueprint(st / BLUEPRINT_FILE, video=embed is not None)
        render_report(st)
        written = publish(st, out, (FUZZY_FILE, BLUEPRINT_FILE) + RUN_FILES, last="metrics.json")
        done.append(metrics)
        remove_stale(out, written, names=tuple(KNOWN_FILES) + (FUZZY_FILE, BLUEPRINT_FILE))
        remove_stale_runs(out)             # --overwrite over a comparison: its run folders go


#: The public name (``comet_sim.save_run``).
save_run = run_to_dir

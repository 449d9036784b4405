"""One shape for every experiment: walk, gyro, stand and identify behind one protocol.

An :class:`Experiment` is

* a config type (:attr:`~Experiment.config_type`) and :meth:`~Experiment.config`, which
  builds it from a mapping (a TOML table, CLI options, a sweep scenario) and validates it:
  a bad value raises :class:`~comet_sim.base.config.ConfigError` naming the field;
* :meth:`~Experiment.simulate` ``(cfg, *, stop=None, on_tick=None)``: runs it, no files;
  ``stop()`` is polled once per control period (walk, stand, identify) or step (gyro) and
  ends the run as ``interrupted`` when true; ``on_tick(k, t, plant, controller)`` is called
  after each period (step) ``k`` at simulated time ``t`` and must not change the run;
* :meth:`~Experiment.metrics`: the metrics dict of a result (what metrics.json holds),
  and :meth:`~Experiment.status`, the :class:`~comet_sim.base.status.RunStatus` in them;
* :meth:`~Experiment.write` ``(result, out)``: the experiment's files into ``out``;
* for sweeps, :attr:`~Experiment.summary_plots` (the metric columns of summary.html, as
  ``(label, column)``, a column being a results.csv column name or a function of a row)
  and :attr:`~Experiment.summary_flag` (the boolean column of its failure-rate table).

:data:`EXPERIMENTS` maps the kind names to them; :mod:`comet_sim.experiments.sweep` and
:mod:`comet_sim.experiments.bench` dispatch through it. Importing this module loads no
MuJoCo: each experiment imports its loop when it is first used.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Protocol, Union, runtime_checkable

from comet_sim.base.config import ConfigError, check_range, copy_field, field_range, from_dict
from comet_sim.experiments.stand import StandRun
from comet_sim.base.status import RunStatus
from comet_sim.experiments.sweep_results import as_number as _num

__all__ = ["Experiment", "EXPERIMENTS", "SummaryColumn", "WalkExperiment", "GyroExperiment",
           "StandExperiment", "IdentifyExperiment", "StandConfig", "IdentifyConfig", "experiment"]

#: A column of a sweep summary: a results.csv column name, or a function of one row.
SummaryColumn = Union[str, Callable[[Mapping[str, Any]], Union[float, None]]]
Stop = Callable[[], bool]
OnTick = Callable[[int, float, Any, Any], None]


@runtime_checkable
class Experiment(Protocol):
    """What every experiment provides (see the module docstring)."""

    name: str
    config_type: type
    summary_plots: tuple[tuple[str, SummaryColumn], ...]
    summary_flag: str

    def config(self, mapping: Mapping[str, Any]) -> Any: ...

    def simulate(self, cfg: Any, *, stop: Stop | None = None, on_tick: OnTick | None = None) -> Any: ...

    def metrics(self, result: Any) -> dict: ...

    def status(self, metrics: Mapping[str, Any]) -> RunStatus: ...

    def write(self, result: Any, out: Path) -> None: ...




def walk_tracking(row: Mapping[str, Any]) -> float | None:
    """Mean of a walk row's shoulder, thigh and shank tracking RMS [deg] (None: none is a number)."""
    vals = [_num(row.get(f"tracking_rms_deg.{j}")) for j in ("shoulder", "thigh", "shank")]
    vals = [v for v in vals if v is not None]
    return sum(vals) / len(vals) if vals else None


def _check_seed(cfg) -> None:
    from comet_sim.base.constants import SEED_MAX
    check_range("seed", cfg.seed, 0, SEED_MAX)


# ----------------------------------------------------------------------------- walk

class WalkExperiment:
    """A walking scenario: :class:`~comet_sim.sim.scenario.WalkConfig`, :func:`~comet_sim.sim.walk.run_walk`."""

    name = "walk"
    summary_plots: tuple[tuple[str, SummaryColumn], ...] = (
        ("tracking RMS [deg], mean of shoulder/thigh/shank", walk_tracking),
        ("roll peak [deg]", "roll_deg.peak"), ("pitch peak [deg]", "pitch_deg.peak"))
    summary_flag = "fell"

    @property
    def config_type(self) -> type:
        from comet_sim.sim.scenario import WalkConfig
        return WalkConfig

    def config(self, mapping: Mapping[str, Any]):
        """walk_config of the mapping, refusing what cannot run (a duration under one control
        period, a negative seed) as ``comet-sim walk`` does."""
        from comet_sim.experiments.walk import check_walk_runnable
        from comet_sim.sim.scenario import walk_config
        return check_walk_runnable(walk_config(dict(mapping)))

    def simulate(self, cfg, *, stop: Stop | None = None, on_tick: OnTick | None = None):
        from comet_sim.sim.walk import run_walk
        if stop is None:
            return run_walk(cfg, quiet=True, on_tick=on_tick)
        from comet_sim.sim.batch import run_walk_batch
        from comet_sim.sim.tasks import make_task

        def task(c, robot, ctrl):            # the scenario's own task, which also ends when stop() is true
            t = make_task(c, robot, ctrl)
            own = t.get_termination

            def get_termination(k, tk, robot):
                r = own(k, tk, robot)
                if r is None and stop():
                    return ("interrupted", f"stopped at t={tk:.2f} s")
                return r
            t.get_termination = get_termination
            return t
        return run_walk_batch([cfg], threads=1, quiet=True, tasks=task, on_tick=[on_tick])[0]

    def simulate_batch(self, cfgs, threads: int = 1, backend: str = "cpu") -> list:
        """The scenarios run in lock step (:func:`~comet_sim.sim.batch.run_walk_batch`): the
        same results as :meth:`simulate` gives each. Experiments without this method run one
        scenario at a time."""
        from comet_sim.sim.batch import run_walk_batch
        return run_walk_batch(list(cfgs), threads=max(1, min(threads, len(cfgs))), backend=backend)

    def metrics(self, result) -> dict:
        from comet_sim.sim.metrics import compute_metrics
        return compute_metrics(result)

    def status(self, metrics: Mapping[str, Any]) -> RunStatus:
        return RunStatus(metrics["status"])

    def write(self, result, out: Path) -> None:
        """timeseries.csv, metrics.json, report.html (no recording: :func:`comet_sim.save_run`
        simulates and writes run.rrd too)."""
        from comet_sim.output.outdir import ensure_dir
        from comet_sim.output.walk_report import render_report, write_metrics, write_timeseries
        out = ensure_dir(out)
        write_timeseries(result, out / "timeseries.csv")
        write_metrics(self.metrics(result), out / "metrics.json")
        render_report(out)


# ----------------------------------------------------------------------------- gyro

class GyroExperiment:
    """A MEMS gyroscope scenario: :class:`~comet_sim.sim.gyro.GyroConfig`, :func:`~comet_sim.sim.gyro.simulate`."""

    name = "gyro"
    summary_plots: tuple[tuple[str, SummaryColumn], ...] = (("rms_error x [nd]", "rms_error_nd.x"),
                                                            ("rms_error y [nd]", "rms_error_nd.y"))
    summary_flag = "diverged"

    @property
    def config_type(self) -> type:
        from comet_sim.sim.gyro import GyroConfig
        return GyroConfig

    def config(self, mapping: Mapping[str, Any]):
        """GyroConfig of the mapping, refusing a duration under one step and a negative seed."""
        from comet_sim.sim.gyro import config_from_mapping
        cfg = config_from_mapping(dict(mapping))
        if cfg.duration < cfg.timestep:
            raise ConfigError("duration", f"{cfg.duration:g} is shorter than one step ({cfg.timestep:g}); "
                                          f"allowed >= {cfg.timestep:g}")
        _check_seed(cfg)
        return cfg

    def simulate(self, cfg, *, stop: Stop | None = None, on_tick: OnTick | None = None):
        """:func:`comet_sim.sim.gyro.simulate`; ``on_tick(k, t, None, None)`` after each step."""
        from comet_sim.sim.gyro import simulate
        if on_tick is None:
            return simulate(cfg, stop=stop)
        k = 0

        def poll() -> bool:                  # simulate polls stop once after every step
            nonlocal k
            on_tick(k, (k + 1) * cfg.timestep, None, None)
            k += 1
            return stop() if stop is not None else False
        return simulate(cfg, stop=poll)

    def metrics(self, result) -> dict:
        return dict(result.metrics)

    def status(self, metrics: Mapping[str, Any]) -> RunStatus:
        return RunStatus.of(diverged=bool(metrics["diverged"]), interrupted=bool(metrics["interrupted"]))

    def write(self, result, out: Path) -> None:
        """timeseries.csv, metrics.json, report.html (no run.rrd)."""
        from comet_sim.experiments.gyro import write_outputs
        write_outputs(result, out, rrd=False)


# ----------------------------------------------------------------------------- stand, identify

def _plant_part(mapping: Mapping[str, Any], own: tuple[str, ...]):
    """(WalkConfig of the keys that are not the experiment's own, the own keys)."""
    from comet_sim.sim.scenario import walk_config
    rest = {k: v for k, v in mapping.items() if k not in own}
    return walk_config(rest), {k: mapping[k] for k in own if k in mapping}


@dataclass
class StandConfig:
    """Standing under the proportional hold: the walk's scenario keys (its plant) and a duration."""

    plant: Any = None                        # WalkConfig; its plant keys are the ones used
    duration: float = copy_field(StandRun, "duration")


@dataclass
class IdentifyConfig:
    """One joint's identification: the walk's scenario keys (its plant) and the joint."""

    plant: Any = None                        # WalkConfig; its plant keys are the ones used
    joint: str = "L2_thigh"
    settle_s: float = field(default=15.0, metadata=field_range(0.0, 1.0e4))
    amplitude_deg: float = field(default=0.4, metadata=field_range(0.0, 10.0, lo_open=True))


class StandExperiment:
    """Standing (:func:`comet_sim.experiments.stand.run_stand`); the result is
    ``{"metrics": ..., "trace": ...}``."""

    name = "stand"
    summary_plots: tuple[tuple[str, SummaryColumn], ...] = (("height drift [m]", "height_drift_m"),
                                                            ("max force / cap", "max_force_fraction_of_cap"))
    summary_flag = "fell"
    config_type = StandConfig

    def config(self, mapping: Mapping[str, Any]) -> StandConfig:
        plant, own = _plant_part(mapping, ("duration",))
        cfg = from_dict(StandConfig, own)
        return dataclasses.replace(cfg, plant=plant)

    def simulate(self, cfg: StandConfig, *, stop: Stop | None = None, on_tick: OnTick | None = None) -> dict:
        from comet_sim.experiments.stand import run_stand
        trace: dict = {}
        m = run_stand(cfg.duration, cfg.plant.plant_config(), trace=trace, stop=stop, on_tick=on_tick)
        return {"metrics": m, "trace": trace}

    def metrics(self, result) -> dict:
        return dict(result["metrics"])

    def status(self, metrics: Mapping[str, Any]) -> RunStatus:
        return RunStatus(metrics["status"])

    def write(self, result, out: Path) -> None:
        """metrics.json and report.html."""
        from comet_sim.experiments.stand import write_metrics, write_report
        from comet_sim.output.outdir import ensure_dir
        out = ensure_dir(out)
        write_report(result["metrics"], out, trace=result["trace"])
        write_metrics(result["metrics"], out)


class IdentifyExperiment:
    """One joint's frequency response and eq.-17 fit (:func:`comet_sim.experiments.identify.identify`)."""

    name = "identify"
    summary_plots: tuple[tuple[str, SummaryColumn], ...] = (
        ("max magnitude error vs eq. 17 [dB]", "max_error_vs_eq17_db"),
        ("max phase error vs eq. 17 [deg]", "max_error_vs_eq17_deg"))
    summary_flag = "interrupted"
    config_type = IdentifyConfig

    def config(self, mapping: Mapping[str, Any]) -> IdentifyConfig:
        from comet_sim.plants.config import joint_index
        plant, own = _plant_part(mapping, ("joint", "settle_s", "amplitude_deg"))
        cfg = from_dict(IdentifyConfig, own)
        joint_index(cfg.joint if "_" in cfg.joint else f"L2_{cfg.joint}")      # ConfigError naming joint
        return dataclasses.replace(cfg, plant=plant)

    def simulate(self, cfg: IdentifyConfig, *, stop: Stop | None = None, on_tick: OnTick | None = None) -> dict:
        """The identification; a ``stop`` that fires raises :class:`comet_sim.base.signals.Interrupted`
        (an identification needs its whole excitation period: there is no partial result)."""
        from comet_sim.experiments.identify import identify
        return identify(cfg.joint, cfg.plant.plant_config(), settle_s=cfg.settle_s,
                        amplitude_deg=cfg.amplitude_deg, stop=stop, on_tick=on_tick)

    def metrics(self, result) -> dict:
        """What fit.json holds (an identification that ends has status ok; one that cannot
        finish raises)."""
        from comet_sim.experiments.identify import fit_record
        return fit_record(result)

    def status(self, metrics: Mapping[str, Any]) -> RunStatus:
        return RunStatus.OK

    def write(self, result, out: Path) -> None:
        """frf.csv, fit.json, bode.png, report.html."""
        from comet_sim.experiments.identify import write_outputs
        from comet_sim.output.outdir import ensure_dir
        write_outputs(result, ensure_dir(out))


#: The experiments by kind name.
EXPERIMENTS: dict[str, Experiment] = {"walk": WalkExperiment(), "gyro": GyroExperiment(),
                                      "stand": StandExperiment(), "identify": IdentifyExperiment()}


def experiment(kind: str, allowed: tuple[str, ...] | None = None) -> Experiment:
    """The experiment of ``kind`` (ConfigError naming ``kind`` if unknown or not in ``allowed``)."""
    names = tuple(EXPERIMENTS) if allowed is None else allowed
    if kind not in names:
        raise ConfigError("kind", f"unknown value {kind!r}; allowed: {', '.join(names)}")
    return EXPERIMENTS[kind]

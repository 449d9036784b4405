"""comet-sim: a MuJoCo simulator of the COMET-III hydraulic hexapod and of a MEMS gyroscope.

The public Python API, imported lazily (``import comet_sim`` loads neither
MuJoCo nor matplotlib, and changes no global state)::

    import comet_sim as cs
    res = cs.run_walk(cs.walk_config(duration=20, controller="rafc@d"))
    print(cs.compute_metrics(res)["tracking_rms_deg"])

* scenarios and results: :func:`walk_config`, :class:`WalkConfig`, :func:`run_walk`,
  :func:`run_walk_batch` (N scenarios in lock step in one process), :class:`WalkResult`,
  :func:`compute_metrics`;
* saving and comparing: :func:`save_run` (timeseries.csv, metrics.json, report.html,
  run.rrd into a directory), :func:`compare` (the controller leaderboard);
* the parts: :class:`Comet3` (the MuJoCo robot), :func:`make_controller`, the
  :class:`Controller` protocol and its :class:`StepResult`, :class:`GaitConfig`;
* tasks (what a scenario asks of the robot, dm_control's split): :class:`Task` and its hooks
  ``before_step``, ``reference``, ``after_step``, ``get_termination``; :class:`WalkTask`, the
  default walk, to subclass (``run_walk(cfg, task=MyTask)``);
* the gyroscope and sweeps: :class:`GyroConfig`, :func:`run_gyro`, :func:`sweep` (run a sweep
  from a dict shaped like the sweep TOML), with :func:`sweep_spec` (that dict as a checked
  definition) and :func:`run_sweep` (run a definition);
* errors: :class:`ConfigError`.
"""
from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from comet_sim.base.version import __version__

#: public name -> (module, attribute)
_EXPORTS = {
    "walk_config": ("comet_sim.sim.scenario", "walk_config"),
    "WalkConfig": ("comet_sim.sim.scenario", "WalkConfig"),
    "run_walk": ("comet_sim.sim.walk", "run_walk"),
    "run_walk_batch": ("comet_sim.sim.batch", "run_walk_batch"),
    "WalkResult": ("comet_sim.sim.walk", "WalkResult"),
    "compute_metrics": ("comet_sim.sim.metrics", "compute_metrics"),
    "save_run": ("comet_sim.experiments.walk", "run_to_dir"),
    "compare": ("comet_sim.experiments.compare", "compare"),
    "Comet3": ("comet_sim.plants.comet3", "Comet3"),
    "make_controller": ("comet_sim.controllers.registry", "make_controller"),
    "Controller": ("comet_sim.controllers.registry", "Controller"),
    "StepResult": ("comet_sim.controllers.base", "StepResult"),
    "GaitConfig": ("comet_sim.gaits.gait", "GaitConfig"),
    "Task": ("comet_sim.sim.tasks", "Task"),
    "WalkTask": ("comet_sim.sim.tasks", "WalkTask"),
    "GyroConfig": ("comet_sim.sim.gyro", "GyroConfig"),
    "run_gyro": ("comet_sim.sim.gyro", "simulate"),
    "sweep": ("comet_sim.experiments.sweep", "sweep"),
    "run_sweep": ("comet_sim.experiments.sweep", "run_sweep"),
    "sweep_spec": ("comet_sim.experiments.sweep", "parse_spec"),
    "ConfigError": ("comet_sim.base.config", "ConfigError"),
}

__all__ = ["__version__", *_EXPORTS]

if TYPE_CHECKING:  # pragma: no cover - for type checkers and IDEs only
    from comet_sim.controllers.base import StepResult
    from comet_sim.controllers.registry import Controller, make_controller
    from comet_sim.gaits.gait import GaitConfig
    from comet_sim.sim.tasks import Task, WalkTask

    from comet_sim.experiments.walk import run_to_dir as save_run
    from comet_sim.base.config import ConfigError
    from comet_sim.experiments.compare import compare
    from comet_sim.sim.gyro import GyroConfig
    from comet_sim.sim.gyro import simulate as run_gyro
    from comet_sim.plants.comet3 import Comet3
    from comet_sim.sim.scenario import WalkConfig, walk_config
    from comet_sim.experiments.sweep import parse_spec as sweep_spec
    from comet_sim.experiments.sweep import run_sweep, sweep
    from comet_sim.sim.batch import run_walk_batch
    from comet_sim.sim.walk import WalkResult, run_walk
    from comet_sim.sim.metrics import compute_metrics


def __getattr__(name: str) -> Any:
    try:
        mod, attr = _EXPORTS[name]
    except KeyError:
        raise AttributeError(f"module 'comet_sim' has no attribute {name!r}") from None
    value = getattr(importlib.import_module(mod), attr)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)

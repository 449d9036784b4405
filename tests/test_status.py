"""One status type: RunStatus values are the strings of metrics.json, with one exit code each."""
import json
import signal

import comet_sim.base.signals as signals
import comet_sim.cli as cli
from comet_sim.base.status import EXIT_CODES, RunStatus
from comet_sim.experiments.walk import EXIT


def test_status_is_its_string_everywhere():
    assert [s.value for s in RunStatus] == ["ok", "fell", "diverged", "interrupted"]
    for s in RunStatus:
        assert s == s.value and str(s) == s.value and f"{s}" == s.value and f"{s:>4}" == f"{s.value:>4}"
        assert json.dumps({"status": s}) == json.dumps({"status": s.value})
        assert RunStatus(s.value) is s


def test_one_exit_code_table():
    assert {s.value: c for s, c in EXIT_CODES.items()} == EXIT == {"ok": 0, "fell": 1, "diverged": 1,
                                                                   "interrupted": 130}
    assert (cli.EXIT_OK, cli.EXIT_FELL, cli.EXIT_BAD_INPUT, cli.EXIT_INTERNAL, cli.EXIT_IO,
            cli.EXIT_INTERRUPTED, cli.EXIT_TERMINATED) == (0, 1, 2, 70, 74, 130, 143)
    assert signals.exit_code(signal.SIGTERM) == cli.EXIT_TERMINATED
    assert signals.exit_code(signal.SIGINT) == RunStatus.INTERRUPTED.exit_code


def test_status_of_flags():
    assert RunStatus.of() is RunStatus.OK
    assert RunStatus.of(interrupted=True) is RunStatus.INTERRUPTED
    assert RunStatus.of(fell=True, interrupted=True) is RunStatus.FELL
    assert RunStatus.of(fell=True, diverged=True) is RunStatus.DIVERGED


def test_gyro_result_flags_follow_its_status():
    import numpy as np

    import comet_sim.plants.gyro as plant
    from comet_sim.sim.gyro import GyroConfig, simulate
    cfg = GyroConfig(duration=0.02, t0=0.01)
    r = simulate(cfg)
    assert r.status is RunStatus.OK and not r.diverged and not r.interrupted and r.exit_code == 0
    r = simulate(cfg, stop=lambda: True)
    assert r.status is RunStatus.INTERRUPTED and r.interrupted and r.exit_code == 130
    assert r.metrics["interrupted"] is True and len(r.arrays["t"]) == 1
    unstable = plant.PlantParams(wx2=-1e6, wy2=-1e6)        # exponential growth: |x| passes 1e3 at once
    r = simulate(GyroConfig(duration=0.05, t0=0.04), params=unstable)
    assert r.status is RunStatus.DIVERGED and r.diverged and r.exit_code == 1
    assert r.metrics["diverged"] is True and np.isnan(r.metrics["rms_error_nd"]["x"])

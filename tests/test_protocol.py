"""One shape for every experiment: config (validated), simulate with stop and on_tick, metrics,
status, write; the sweep dispatches through the registry."""
import inspect

import pytest

import comet_sim.base.signals as signals
import comet_sim.experiments.sweep as sweep
from comet_sim.base.config import ConfigError
from comet_sim.base.status import RunStatus
from comet_sim.experiments.protocol import EXPERIMENTS, Experiment


def test_registry_holds_the_four_experiments():
    assert list(EXPERIMENTS) == ["walk", "gyro", "stand", "identify"]
    for name, e in EXPERIMENTS.items():
        assert isinstance(e, Experiment) and e.name == name and e.summary_plots and e.summary_flag


@pytest.mark.parametrize("kind,bad,field", [
    ("walk", {"duration": -5}, "duration"), ("walk", {"duration": 0.01}, "duration"),
    ("gyro", {"variation": 0.9}, "variation"), ("gyro", {"duration": 1e-5, "t0": 0.0}, "duration"),
    ("stand", {"duration": 0.01}, "duration"), ("stand", {"supply_pressure": -1}, "supply_pressure"),
    ("identify", {"joint": "L9_knee"}, "joint"), ("identify", {"nope": 1}, "nope"),
])
def test_config_validates_and_names_the_field(kind, bad, field):
    with pytest.raises(ConfigError) as e:
        EXPERIMENTS[kind].config(bad)
    assert e.value.field == field


def test_gyro_simulate_stop_and_on_tick():
    g = EXPERIMENTS["gyro"]
    cfg = g.config({"duration": 0.01, "t0": 0.005})
    ticks = []
    r = g.simulate(cfg, on_tick=lambda k, t, p, c: ticks.append((k, t)))
    assert len(ticks) == 40 and ticks[0] == (0, cfg.timestep) and g.status(g.metrics(r)) is RunStatus.OK
    r = g.simulate(cfg, stop=lambda: len(ticks) >= 43, on_tick=lambda k, t, p, c: ticks.append(k))
    assert g.status(g.metrics(r)) is RunStatus.INTERRUPTED and len(r.arrays["t"]) == 3


def test_walk_through_the_protocol_is_run_walk(tmp_path):
    from comet_sim.sim.metrics import compute_metrics
    from comet_sim.sim.walk import run_walk
    w = EXPERIMENTS["walk"]
    cfg = w.config({"duration": 0.6})
    ticks = []
    m = w.metrics(w.simulate(cfg, on_tick=lambda k, t, robot, ctrl: ticks.append(k)))
    ref = compute_metrics(run_walk(cfg, quiet=True))
    drop = lambda d: {k: v for k, v in d.items() if k != "wall"}
    assert drop(m) == drop(ref) and ticks == list(range(10)) and w.status(m) is RunStatus.OK
    m = w.metrics(w.simulate(cfg, stop=lambda: True))
    assert w.status(m) is RunStatus.INTERRUPTED and m["sim_time_s"] < cfg.duration


def test_stand_simulate_stop_and_write(tmp_path):
    s = EXPERIMENTS["stand"]
    cfg = s.config({"duration": 0.3})
    ticks = []
    r = s.simulate(cfg, on_tick=lambda k, t, robot, hold: ticks.append(k))
    assert ticks == list(range(5)) and s.status(s.metrics(r)) is RunStatus.OK
    s.write(r, tmp_path / "st")
    assert sorted(p.name for p in (tmp_path / "st").iterdir()) == ["metrics.json", "report.html"]
    r = s.simulate(cfg, stop=lambda: True)
    assert s.status(s.metrics(r)) is RunStatus.INTERRUPTED and r["metrics"]["sim_time_s"] == pytest.approx(0.06)


def test_identify_stop_ends_it_with_interrupted():
    i = EXPERIMENTS["identify"]
    with pytest.raises(signals.Interrupted):
        i.simulate(i.config({"joint": "thigh"}), stop=lambda: True)


def test_sweep_dispatches_without_kind_branches():
    for f in (sweep.config_class, sweep.scenario_keys, sweep.build_config, sweep.run_scenario, sweep.write_summary):
        src = inspect.getsource(f)
        assert 'kind == "' not in src and 'kind != "' not in src, f.__name__
    assert sweep.config_class("gyro") is EXPERIMENTS["gyro"].config_type
    with pytest.raises(ConfigError):
        sweep.config_class("identify")           # not a sweep kind

"""The batched lock-step loop: a scenario gives the same numbers alone and in a batch; bad input."""
import dataclasses
import subprocess
import sys

import numpy as np
import pytest

from comet_sim.base.config import ConfigError
from comet_sim.controllers.base import StepResult, stack_controllers, unstack_controllers
from comet_sim.controllers.registry import make_controller
from comet_sim.sim.batch import MAX_BATCH, run_period, run_walk_batch
from comet_sim.sim.metrics import compute_metrics
from comet_sim.sim.scenario import walk_config
from comet_sim.sim.walk import run_walk


def _same(va, vb) -> bool:
    if isinstance(va, np.ndarray):
        return isinstance(vb, np.ndarray) and np.array_equal(va, vb)
    if isinstance(va, dict):
        return isinstance(vb, dict) and va.keys() == vb.keys() and all(_same(va[k], vb[k]) for k in va)
    if isinstance(va, (list, tuple)):
        return type(va) is type(vb) and len(va) == len(vb) and all(_same(x, y) for x, y in zip(va, vb))
    return va == vb


def _assert_same(a, b):
    for f in dataclasses.fields(a):
        if f.name in ("wall_time_s", "cfg"):
            continue
        assert _same(getattr(a, f.name), getattr(b, f.name)), f.name
    ma, mb = compute_metrics(a), compute_metrics(b)
    ma.pop("wall"), mb.pop("wall")
    assert ma == mb


def _nan_after(k_bad):
    return lambda k, y: np.full(18, np.nan) if k >= k_bad else y


def test_batch_equals_single_runs_bit_for_bit():
    # controllers (two rafc stack into one, two mbc, one rafc@d alone), speed, pressure, dead zone,
    # seed with sensor noise, a shorter scenario and one that diverges: each leaves the batch
    # without disturbing the others
    cfgs = [walk_config(duration=1.5, controller="rafc"),
            walk_config(duration=1.5, controller="rafc", speed=0.05, seed=3, sensor_noise=True),
            walk_config(duration=1.5, controller="mbc", supply_pressure=10.0),
            walk_config(duration=1.5, controller="mbc", dead_zone=0.2),
            walk_config(duration=0.9, controller="rafc@d"),
            walk_config(duration=1.5, controller="pid", seed=5)]
    hooks = [None, None, None, None, None, _nan_after(8)]
    single = [run_walk(c, sensor_hook=h) for c, h in zip(cfgs, hooks)]
    assert single[5].status == "diverged" and single[4].n < single[0].n
    batch = run_walk_batch(cfgs, threads=2, sensor_hooks=hooks)
    for a, b in zip(single, batch):
        _assert_same(a, b)


@pytest.mark.parametrize("threads", [1, 2])
def test_run_period_runs_meanwhile_once_and_steps_every_scenario(threads):
    from concurrent.futures import ThreadPoolExecutor

    from comet_sim.plants.comet3 import Comet3, step_period
    robots = [Comet3(walk_config().plant_config()) for _ in range(3)]
    twins = [Comet3(walk_config().plant_config()) for _ in range(3)]
    for r in robots + twins:
        r.d.ctrl[r.act_id] = 0.3
    calls = []
    pool = ThreadPoolExecutor(threads) if threads > 1 else None
    try:
        run_period(pool, [(r.m, r.d, r.nstep) for r in robots], threads, meanwhile=lambda: calls.append(1))
    finally:
        if pool is not None:
            pool.shutdown()
    for r in twins:
        step_period(r.m, r.d, r.nstep)
    assert calls == [1]
    for a, b in zip(robots, twins):
        assert np.array_equal(a.d.qpos, b.d.qpos) and np.array_equal(a.d.act, b.d.act)


def test_stacked_controllers_write_their_state_back():
    a, b = make_controller("rafc"), make_controller("rafc")
    rng = np.random.default_rng(1)
    ys, rs = rng.normal(0, 0.01, (5, 2, 18)), rng.normal(0, 0.01, (5, 2, 2, 18))
    solo = [make_controller("rafc"), make_controller("rafc")]
    st = stack_controllers([a, b])
    assert st.n == 36 and st is not a
    for k in range(5):
        out = st.step(ys[k].reshape(-1), np.concatenate(list(rs[k]), axis=1))
        for i, c in enumerate(solo):
            ref = c.step(ys[k, i], rs[k, i])
            assert isinstance(ref, StepResult)
            assert np.array_equal(out.u[18 * i:18 * (i + 1)], ref.u)
    unstack_controllers(st, [a, b])
    assert np.array_equal(a.theta, solo[0].theta) and np.array_equal(b.theta, solo[1].theta)
    with pytest.raises(ValueError, match="cannot stack"):
        stack_controllers([make_controller("rafc"), make_controller("pid")])


@pytest.mark.parametrize("n, threads, field", [(0, 1, "batch"), (MAX_BATCH + 1, 1, "batch"), (2, 3, "threads"),
                                                (2, 0, "threads")])
def test_bad_batch_sizes_are_config_errors(n, threads, field):
    with pytest.raises(ConfigError) as e:
        run_walk_batch([walk_config(duration=0.12)] * n, threads=threads)
    assert e.value.field == field


@pytest.mark.parametrize("args", [["--batch", "0"], ["--batch", "-3"], ["--batch", str(MAX_BATCH + 1)],
                                  ["--batch", "2", "--threads", "3"]])
def test_sweep_bad_batch_exits_2_one_line_nothing_written(tmp_path, args):
    spec = tmp_path / "s.toml"
    spec.write_text('kind = "walk"\ncontrollers = ["pid"]\nseeds = [0]\n[base]\nduration = 0.6\n')
    out = tmp_path / "out"
    p = subprocess.run([sys.executable, "-m", "comet_sim.cli", "sweep", str(spec), "--out", str(out), *args],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert not out.exists()


def test_model_cache_gives_a_fresh_compile(tmp_path):
    """A model reused from the per-process cache (same structure, other runtime parameters)
    gives exactly the run a fresh process gives; a different structure is not reused."""

    from comet_sim.plants import comet3
    a = walk_config({"duration": 1.2, "supply_pressure": 12.0, "friction": 0.6})
    b = walk_config({"duration": 1.2, "supply_pressure": 14.0, "friction": 0.9, "dead_zone": 0.12,
                     "controller": "pid@0"})
    run_walk(a)
    assert comet3._structure_key(a.plant_config()) == comet3._structure_key(b.plant_config())
    res = run_walk(b)                                   # built from the cached model of a
    code = ("import sys, numpy as np\n"
            "from comet_sim.sim.scenario import walk_config\nfrom comet_sim.sim.walk import run_walk\n"
            "r = run_walk(walk_config({'duration': 1.2, 'supply_pressure': 14.0, 'friction': 0.9, "
            "'dead_zone': 0.12, 'controller': 'pid@0'}))\n"
            f"np.save({str(tmp_path / 'q.npy')!r}, r.qpos)\n")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert np.array_equal(np.load(tmp_path / "q.npy"), res.qpos)
    c = walk_config({"duration": 1.2, "delay_scale": 1.2, "payload": 50.0})
    assert comet3._structure_key(c.plant_config()) != comet3._structure_key(a.plant_config())


def test_batch_of_mixed_terrain_sides_and_noslip_equals_single_runs():
    """Scenarios whose terrain lies ahead or behind (the walk's direction) and whose noslip
    iterations and solver settings differ share a batch; each equals its single run."""
    from comet_sim.sim.walk import run_walk
    cfgs = [walk_config(dict(terrain="slope", slope_deg=15.0, duration=4.0, direction=d, noslip_iterations=n,
                             solver=sv))
            for d, n, sv in (("forward", 0, "default"), ("backward", 0, "fast"), ("forward", 5, "default"),
                             ("backward", 3, "default"), ("forward", 0, "fast"))]
    for c, b in zip(cfgs, run_walk_batch(cfgs, threads=2)):
        s = run_walk(c)
        assert np.array_equal(s.qpos, b.qpos) and np.array_equal(s.u, b.u), (c.direction, c.noslip_iterations,
                                                                              c.solver)


def test_batch_mixing_task_references_with_precomputed_ones_equals_single_runs():
    """One controller family over a slope (the terrain task computes its references each tick),
    a flat walk (precomputed references), a flat walk with heading hold and a pressure drop: the
    family steps as one stacked controller, each scenario its own references, and each equals its
    single run (this batch used to fail, so a sweep fell back to one scenario at a time)."""
    cfgs = [walk_config(duration=1.5, controller="rafc", terrain="slope", slope_deg=10.0),
            walk_config(duration=1.5, controller="rafc"),
            walk_config(duration=1.5, controller="rafc", heading_hold="on", seed=4),
            walk_config(duration=1.5, controller="rafc", faults=[{"kind": "pressure_drop", "time": 0.5,
                                                                   "value": 10.0}]),
            walk_config(duration=1.2, controller="pid", terrain="steps", step_rise=0.1),
            walk_config(duration=1.5, controller="pid")]
    for c, b in zip(cfgs, run_walk_batch(cfgs, threads=2)):
        _assert_same(run_walk(c), b)


def test_a_failing_batch_falls_back_to_single_runs_and_says_so(monkeypatch, capsys):
    """run_scenarios_batched: if the lock-step run raises, each scenario runs alone (the same rows)
    and one line on stderr says the batch was not used."""
    from comet_sim.experiments import sweep
    from comet_sim.experiments.protocol import experiment
    scen = [{"duration": 0.6, "controller": "pid"}, {"duration": 0.6, "controller": "pid", "speed": 0.05}]
    good = sweep.run_scenarios_batched("walk", scen, threads=1)
    capsys.readouterr()

    def broken(self, cfgs, threads=1, backend="cpu"):
        raise RuntimeError("boom")
    monkeypatch.setattr(type(experiment("walk")), "simulate_batch", broken)
    rows = sweep.run_scenarios_batched("walk", scen, threads=1)
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "batch of 2 scenarios failed (RuntimeError: boom)" in err[0], err
    strip = lambda r: {k: v for k, v in r.items() if not k.startswith("wall")}
    assert [strip(r) for r in rows] == [strip(r) for r in good]


def test_batch_and_single_runs_take_mappings_and_refuse_other_types():
    """A scenario may be given as a mapping of its keys (validated as walk_config validates it);
    a bare scenario where a list is expected, or an item of another type, is a TypeError."""
    a = run_walk_batch([{"duration": 0.6, "controller": "pid"}, walk_config(duration=0.6, controller="pid")])
    assert np.array_equal(a[0].qpos, a[1].qpos)
    assert np.array_equal(run_walk({"duration": 0.6, "controller": "pid"}).qpos, a[0].qpos)
    with pytest.raises(ConfigError) as e:
        run_walk_batch([{"duration": -1.0}])
    assert e.value.field == "duration"
    with pytest.raises(TypeError, match="list of scenarios"):
        run_walk_batch(walk_config(duration=0.6))
    with pytest.raises(TypeError, match="scenario 1"):
        run_walk_batch([walk_config(duration=0.6), 3])

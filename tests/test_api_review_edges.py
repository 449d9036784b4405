"""The public API's edges found by review: what a user's own objects may pass in, and what
a plain install must do without an optional package.

* a controller passed to ``run_walk`` is checked (name, horizon, reset, step) and its name,
  not the scenario's, labels the metrics;
* a task's ``get_termination`` result is checked; a bare ``Task`` subclass runs with the
  documented overrides only;
* ``sweep_spec`` refuses a value no run could take, naming its place;
* sweeps, held-out comparisons and the benchmark refuse to start (exit 2, nothing written)
  where Dask distributed does not import;
* ``stand`` and ``identify`` take ``--quiet`` as every other command does;
* the walking speed has one default.
"""
from __future__ import annotations

import sys

import numpy as np
import pytest

import comet_sim as cs
from comet_sim import cli
from comet_sim.sim.batch import check_batch


def run_cli(argv) -> int:
    try:
        return cli.main([str(a) for a in argv])
    except SystemExit as e:
        return int(e.code or 0)


class OwnP:
    """A user's controller: a proportional valve command on r(k+1)."""
    name = "own-p@1"
    horizon = 1

    def reset(self, y0):
        self.e = np.zeros(18)
        self.edot = np.zeros(18)

    def step(self, y, r):
        self.e = r[0] - y
        return np.clip(20.0 * (r[1] - y), -1.0, 1.0)


def labels(m) -> tuple:
    return m["controller"], m["controller_name"], m["family"], m["controller_lookahead"]


def test_metrics_name_the_controller_that_ran():
    cfg = cs.walk_config(duration=0.3)          # the scenario says rafc
    assert labels(cs.compute_metrics(cs.run_walk(cfg, controller=OwnP()))) == ("own-p@1", "own-p@1", "custom", 1)
    assert labels(cs.compute_metrics(cs.run_walk(cfg, controller=cs.make_controller("mbc@1")))) == \
        ("mbc@1", "mbc@1", "mbc", 1)
    assert labels(cs.compute_metrics(cs.run_walk(cfg, controller=cs.make_controller("rafc")))) == \
        ("rafc", "rafc@1", "rafc", 1)
    assert labels(cs.compute_metrics(cs.run_walk(cfg))) == ("rafc", "rafc@1", "rafc", 1)


@pytest.mark.parametrize("bad, says", [("pid@0", "is a name"), (object(), "no reset or step"),
                                       (3, "no reset or step")])
def test_a_controller_that_is_not_one_is_refused(bad, says):
    with pytest.raises(cs.ConfigError, match=says) as e:
        cs.run_walk({"duration": 0.3}, controller=bad)
    assert e.value.field == "controller"


@pytest.mark.parametrize("horizon", [-1, 21, 1.0, True, None])
def test_a_controller_horizon_outside_its_range_is_refused(horizon):
    c = OwnP()
    c.horizon = horizon
    with pytest.raises(cs.ConfigError, match=r"allowed integers 0\.\.20"):
        cs.run_walk({"duration": 0.3}, controller=c)


@pytest.mark.parametrize("ret", ["fell", ("stopped", "x"), ("fell",), ("fell", 3), ["ok", "a", "b"]])
def test_a_termination_that_is_not_one_is_refused(ret):
    class Bad(cs.WalkTask):
        def get_termination(self, k, t, robot):
            return ret
    with pytest.raises(cs.ConfigError, match="get_termination returned") as e:
        cs.run_walk({"duration": 0.3}, task=Bad)
    assert e.value.field == "task"


def test_a_task_subclass_with_the_documented_overrides_runs():
    class Mini(cs.Task):
        def __init__(self, cfg, robot, ctrl):
            self.walk = cs.WalkTask(cfg, robot, ctrl)
            self.n_ticks, self.horizon = self.walk.n_ticks, self.walk.horizon

        def reference(self, k, t, robot, sensors):
            return self.walk.reference(k, t, robot, sensors)

        def joint_reference(self, k):
            return self.walk.joint_reference(k)

        def contact_plan(self, n):
            return self.walk.contact_plan(n)

    a = cs.run_walk({"duration": 0.6}, task=Mini)
    b = cs.run_walk({"duration": 0.6})
    assert a.status == "ok" and np.array_equal(a.t, b.t) and np.array_equal(a.qpos, b.qpos)


@pytest.mark.parametrize("doc, field", [
    ({"grid": {"payload": [1e9]}}, "grid.payload"),
    ({"grid": {"gait": {"speed": [0.05, "x"]}}}, "grid.gait.speed"),
    ({"base": {"duration": -1.0}, "grid": {"payload": [1.0]}}, "base.duration"),
    ({"controllers": ["zzz"]}, "controllers"),
    ({"seeds": [-1]}, "seeds"),
])
def test_sweep_spec_refuses_a_value_no_run_could_take(doc, field):
    with pytest.raises(cs.ConfigError) as e:
        cs.sweep_spec({"kind": "walk", **doc})
    assert e.value.field == field


def test_sweep_spec_leaves_combinations_to_the_run():
    """A speed the default cycle time cannot reach, swept with a cycle time that can: accepted."""
    spec = cs.sweep_spec({"kind": "walk", "grid": {"speed": [0.3], "cycle_time": [3.0]}})
    assert spec.grid == {"speed": [0.3], "cycle_time": [3.0]}


@pytest.fixture
def no_distributed(monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)       # import distributed -> ImportError


@pytest.mark.parametrize("argv", [
    ["sweep", "--param", "payload=0,100"],
    ["compare", "--suite", "heldout", "--controllers", "pid@0"],
    ["bench", "--quick"],
])
def test_without_dask_distributed_the_commands_that_need_it_refuse(no_distributed, tmp_path, capsys, argv):
    out = tmp_path / ("bench.json" if argv[0] == "bench" else "out")
    assert run_cli([*argv, "--out", out]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Dask distributed" in err[0] and "Traceback" not in err[0]
    assert not out.exists()


def test_stand_and_identify_take_quiet(tmp_path, capsys, monkeypatch):
    import comet_sim.experiments.identify as identify
    import comet_sim.experiments.stand as stand
    monkeypatch.setattr(stand, "run_stand", lambda d, cfg, trace=None: {
        "sim_time_s": d, "height_drift_m": 0.0, "fell": False, "interrupted": False})
    monkeypatch.setattr(stand, "write_report", lambda *a, **k: None)
    monkeypatch.setattr(stand, "write_metrics", lambda m, out: (out / "metrics.json").write_text("{}"))
    assert run_cli(["stand", "--duration", 0.06, "--quiet", "--out", tmp_path / "s"]) == 0
    assert capsys.readouterr().out == ""
    monkeypatch.setattr(identify, "identify", lambda name, cfg: {
        "joint": name, "fit": {"zeta": 0.5, "wn_rad_s": 10.0, "T_s": 0.1}, "max_err_db": 0.1, "max_err_deg": 1.0})
    monkeypatch.setattr(identify, "write_outputs", lambda result, st, wall_time_s=0.0: [
        (st / f).write_text("{}") for f in identify.OUTPUT_FILES])
    assert run_cli(["identify", "--joint", "shoulder", "--quiet", "--out", tmp_path / "i"]) == 0
    assert capsys.readouterr().out == ""


@pytest.mark.parametrize("n, threads, field, says", [
    (2, 1.0, "threads", "expected an integer"), (2, True, "threads", "expected an integer"),
    (1.5, 1, "batch", "expected an integer"), (2, 3, "threads", "outside the allowed range"),
])
def test_batch_sizes_of_the_wrong_type_say_so(n, threads, field, says):
    with pytest.raises(cs.ConfigError, match=says) as e:
        check_batch(n, threads)
    assert e.value.field == field


def test_the_walking_speed_has_one_default():
    assert cs.walk_config().speed == cs.GaitConfig().speed == 0.0833


def test_a_task_whose_horizon_is_not_the_controllers_is_refused_before_the_run():
    class Short(cs.Task):
        n_ticks = 5

        def __init__(self, cfg, robot, ctrl):
            self.walk = cs.WalkTask(cfg, robot, ctrl)

        def reference(self, k, t, robot, sensors):
            return self.walk.reference(k, t, robot, sensors)[:1]

        def joint_reference(self, k):
            return self.walk.joint_reference(k)

        def contact_plan(self, n):
            return self.walk.contact_plan(n)
    with pytest.raises(cs.ConfigError, match=r"Short.horizon is 0, but the controller rafc takes r\(k..k\+1\)"):
        cs.run_walk(cs.walk_config(duration=0.6), task=Short)

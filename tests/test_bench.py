"""`comet-sim bench --quick`: runs in seconds and writes every key; bad --out exits 2."""
from __future__ import annotations

import json

import pytest

pytest.importorskip("distributed")

from comet_sim import cli

import comet_sim.experiments.bench as bench  # noqa: E402

KEYS = {
    "a_closed_loop": ["raw_steps_per_s", "loop_steps_per_s", "loop_rrd_steps_per_s", "ratio_logging_off",
                      "ratio_logging_on", "rrd_write_s", "physics_steps", "replay_matches"],
    "b_rafc_tick": ["vectorised_us", "python_loop_us", "speedup", "same_command"],
    "c_sweep": ["t_1_worker_s", "t_2_workers_s", "speedup", "runs", "errors", "two_core_ceiling"],
    "d_realtime": ["realtime_factor", "sim_time_s", "wall_s"],
    "e_mems": ["mems_wall_s", "mems_error", "ivp_wall_s", "ivp_error", "ivp_rtol", "speedup"],
    "f_batch": ["serial_wall_s", "batch_wall_s", "speedup"],
    "g_batch_vs_raw": ["raw_wall_s", "loop_wall_s", "ratio"],
    "h_physics": ["steps_per_s_now", "steps_per_s_previous", "speedup"],
    "memory": ["mb_per_scenario"],
    "ratios": ["a_logging_off", "a_logging_on", "b_rafc_tick_speedup", "b_rafc_tick_us", "c_sweep_speedup",
               "d_realtime_factor", "e_mems_vs_solve_ivp", "f_batch_speedup", "g_batch_vs_raw",
               "h_physics_speedup", "memory_mb_per_scenario"],
}


def test_bench_quick_writes_every_key(tmp_path, capsys):
    out = tmp_path / "bench.json"
    assert cli.main(["bench", "--quick", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    doc = json.loads(out.read_text())
    assert doc["mode"] == "quick"
    for section, keys in KEYS.items():
        for k in keys:
            assert doc[section].get(k) is not None, (section, k)
    for k in ("targets", "targets_met", "machine", "wall"):
        assert k in doc
    a = doc["a_closed_loop"]
    assert a["replay_matches"] is True               # raw replay integrates the same trajectory
    assert 0 < a["ratio_logging_on"] <= a["ratio_logging_off"] * 1.2
    assert doc["b_rafc_tick"]["same_command"] is True
    assert doc["c_sweep"]["errors"] == 0
    assert doc["e_mems"]["ivp_error"] <= doc["e_mems"]["mems_error"]
    assert doc["f_batch"]["identical"] is True                  # batched runs equal the serial ones
    assert doc["g_batch_vs_raw"]["replay_matches"] is True
    for v in doc["ratios"].values():
        assert v > 0
    assert "(a) closed loop / raw mj_step" in printed and "(e)" in printed
    assert set(doc["targets_met"]) == set(bench.TARGETS)


def test_bench_bad_out_exits_2(tmp_path, capsys):
    rc = cli.main(["bench", "--quick", "--out", str(tmp_path / "missing" / "b.json")])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "out" in err
    assert not (tmp_path / "missing").exists()

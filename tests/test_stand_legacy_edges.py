"""stand and identify: the duration's one range, and the older [plant] files they still accept.

* a ``duration`` of any type in a TOML file is bad input (exit 2, one line naming it and its range);
* stand's duration range is declared once (StandRun.duration) and is the one the command checks,
  prints in its error and states in --help, with both ends accepted;
* an older [plant] file: its ``seed`` has the walk's range, ``stand`` takes it without
  ``--duration``, and a partial per-joint hydraulics table overrides only the keys it names.
"""
from __future__ import annotations

import argparse
import dataclasses
import json

import pytest

from comet_sim import cli
from comet_sim.base.config import ConfigError, describe_range, from_dict
from comet_sim.hydraulics import default_joint_params
from comet_sim.plants.config import PlantConfig, plant_from_dict


def run_cli(argv) -> int:
    try:
        return cli.main([str(a) for a in argv])
    except SystemExit as e:
        return int(e.code or 0)


def one_error_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert "internal error" not in err[0] and "Traceback" not in err[0]
    return err[0]


def stand_range() -> str:
    from comet_sim.experiments.stand import duration_field
    return describe_range(*duration_field().metadata["range"])


@pytest.fixture
def fake_stand(monkeypatch):
    """run_stand replaced by one that records its duration and simulates nothing."""
    import comet_sim.experiments.stand as stand
    seen: dict = {}

    def fake(duration, cfg=None, trace=None, **kw):
        seen["duration"], seen["cfg"] = duration, cfg
        return {"sim_time_s": float(duration), "status": "ok", "fell": False, "interrupted": False,
                "cause": None, "height_initial_m": 0.7, "height_final_m": 0.7, "height_drift_m": 0.0,
                "chassis_touched_ground": False, "min_joint_limit_margin_deg": 20.0,
                "max_force_fraction_of_cap": 0.3, "roll_deg": 0.0, "pitch_deg": 0.0,
                "supply_pressure_mpa": 14.0, "timestep_s": 0.002}
    monkeypatch.setattr(stand, "run_stand", fake)
    return seen


# --------------------------------------------------------------------------- 1. duration's type in TOML
@pytest.mark.parametrize("value", ['"abc"', "[1]", "{a = 1}", "true", "5000", "0.01", "nan", "9" * 40])
def test_a_bad_duration_in_the_file_is_bad_input_naming_its_range(tmp_path, capsys, value):
    cfg = tmp_path / "d.toml"
    cfg.write_text(f"duration = {value}\n")
    out = tmp_path / "o"
    assert run_cli(["stand", "--config", cfg, "--out", out]) == 2
    line = one_error_line(capsys)
    assert "duration" in line and stand_range() in line and not out.exists()


# --------------------------------------------------------------------------- 5. one range, used everywhere
def test_stand_duration_has_one_range_in_its_check_error_and_help(tmp_path, capsys, fake_stand):
    from comet_sim.experiments.stand import StandRun, check_duration, duration_field
    lo, hi, lo_open, hi_open = duration_field().metadata["range"]
    assert not lo_open and not hi_open
    assert check_duration(lo) == lo and check_duration(hi) == hi          # printed ends are accepted
    with pytest.raises(ConfigError, match="duration"):
        from_dict(StandRun, {"duration": hi * 1.5})
    # the command line: the same range in the refusal, both ends accepted
    out = tmp_path / "o"
    assert run_cli(["stand", "--duration", hi * 1.5, "--out", out]) == 2
    assert stand_range() in one_error_line(capsys) and not out.exists()
    for end in (lo, hi):
        assert run_cli(["stand", "--duration", end, "--out", tmp_path / f"ok{end}"]) == 0
        assert fake_stand["duration"] == end
    capsys.readouterr()
    # --help states the range and the default
    assert cli.main(["stand", "--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    assert stand_range() in text and f"else {duration_field().default:g}" in text


# --------------------------------------------------------------------------- 2. the older file's seed
def test_plant_seed_has_the_walks_seed_range():
    from comet_sim.sim.scenario import WalkConfig
    walk = {f.name: f for f in dataclasses.fields(WalkConfig)}["seed"].metadata["range"]
    plant = {f.name: f for f in dataclasses.fields(PlantConfig)}["seed"].metadata["range"]
    assert plant == walk == (0, 2**63 - 1, False, False)
    assert plant_from_dict({"seed": 2**63 - 1}).seed == 2**63 - 1
    for bad in (-1, 2**63, 99999999999999999999999):
        with pytest.raises(ConfigError, match=r"plant\.seed.*\[0, 9223372036854775807\]"):
            plant_from_dict({"payload_kg": 1.0, "seed": bad}, prefix="plant")


@pytest.mark.parametrize("seed", ["-1", "99999999999999999999999"])
@pytest.mark.parametrize("command", [["stand", "--duration", "0.5"], ["identify", "--joint", "L2_thigh"]])
def test_an_older_files_bad_seed_is_bad_input_writing_nothing(tmp_path, capsys, seed, command):
    cfg = tmp_path / "s.toml"
    cfg.write_text(f'[plant]\npayload_kg = 10.0\nseed = {seed}\nterrain = "rough"\n')
    out = tmp_path / "o"
    assert run_cli(command + ["--config", cfg, "--out", out]) == 2
    line = one_error_line(capsys)
    assert "plant.seed" in line and "[0, 9223372036854775807]" in line and not out.exists()


# --------------------------------------------------------------------------- 3. stand without --duration
def test_stand_takes_an_older_file_without_duration(tmp_path, capsys, fake_stand):
    cfg = tmp_path / "l.toml"
    cfg.write_text("[plant]\npayload_kg = 10.0\n")
    assert run_cli(["stand", "--config", cfg, "--out", tmp_path / "o"]) == 0
    from comet_sim.experiments.stand import duration_field
    assert fake_stand["duration"] == duration_field().default
    assert fake_stand["cfg"].payload_kg == 10.0


def test_a_walk_form_files_duration_is_still_the_stands(tmp_path, fake_stand):
    cfg = tmp_path / "w.toml"
    cfg.write_text("duration = 2.5\n[plant]\npayload = 10.0\n")
    assert run_cli(["stand", "--config", cfg, "--out", tmp_path / "o"]) == 0
    assert fake_stand["duration"] == 2.5 and fake_stand["cfg"].payload_kg == 10.0


def test_an_older_file_with_only_terrain_keys_is_accepted(tmp_path, fake_stand):
    cfg = tmp_path / "t.toml"
    cfg.write_text('[plant]\nterrain = "rough"\nterrain_amplitude = 0.02\n')
    assert run_cli(["stand", "--duration", "1", "--config", cfg, "--out", tmp_path / "o"]) == 0
    assert fake_stand["cfg"].terrain == "rough" and fake_stand["cfg"].terrain_amplitude == 0.02


def test_an_older_files_hydraulics_not_a_table_is_bad_input(tmp_path, capsys):
    cfg = tmp_path / "h.toml"
    cfg.write_text("[plant]\npayload_kg = 1.0\nhydraulics = 3\n")
    out = tmp_path / "o"
    assert run_cli(["stand", "--duration", "1", "--supply-pressure", "12", "--config", cfg, "--out", out]) == 2
    assert "plant.hydraulics" in one_error_line(capsys) and not out.exists()


# --------------------------------------------------------------------------- 4. partial per-joint tables
@pytest.mark.parametrize("joint", ["shoulder", "thigh", "shank"])
def test_a_partial_joint_table_overrides_only_its_keys(tmp_path, joint):
    from comet_sim.cli.model import plant_config
    d = default_joint_params(joint)
    cfg = tmp_path / "p.toml"
    cfg.write_text(f"[plant]\npayload_kg = 10.0\n[plant.hydraulics.{joint}]\ndelay_s = {d.delay_s!r}\n")
    ns = argparse.Namespace(config=str(cfg), supply_pressure=12.0, dead_zone=None, timestep=None)
    hyd = plant_config(ns).hydraulics
    assert getattr(hyd, joint) == d and hyd.supply_pressure_mpa == 12.0
    cfg.write_text(f"[plant]\n[plant.hydraulics.{joint}]\nloop_gain = 0.5\n")
    ns.supply_pressure = None
    got = getattr(plant_config(ns).hydraulics, joint)
    assert got == dataclasses.replace(d, loop_gain=0.5)


def test_a_partial_joint_tables_errors_name_the_key():
    with pytest.raises(ConfigError, match=r"plant\.hydraulics\.shoulder\.delay_s"):
        plant_from_dict({"hydraulics": {"shoulder": {"delay_s": -1.0}}}, prefix="plant")
    with pytest.raises(ConfigError, match=r"plant\.hydraulics\.thigh\.bogus: unknown key"):
        plant_from_dict({"hydraulics": {"thigh": {"bogus": 1.0}}}, prefix="plant")
    with pytest.raises(ConfigError, match=r"plant\.hydraulics\.shank: expected a table"):
        plant_from_dict({"hydraulics": {"shank": 3}}, prefix="plant")


def test_restating_the_shoulders_default_delay_changes_no_metric(tmp_path):
    """The reviewer's case: the same stand with and without the shoulder's own delay restated."""
    d = default_joint_params("shoulder")
    plain, restated = tmp_path / "a.toml", tmp_path / "b.toml"
    plain.write_text("[plant]\npayload_kg = 10.0\n")
    restated.write_text(f"[plant]\npayload_kg = 10.0\n[plant.hydraulics.shoulder]\ndelay_s = {d.delay_s!r}\n")
    got = []
    for i, cfg in enumerate((plain, restated)):
        out = tmp_path / f"o{i}"
        assert run_cli(["stand", "--duration", "1", "--config", cfg, "--out", out]) == 0
        got.append({k: v for k, v in json.loads((out / "metrics.json").read_text()).items()
                    if "wall" not in k})
    assert got[0] == got[1]

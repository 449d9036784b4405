"""The walking scenario as one tree of TOML tables, with the flat keys as aliases."""
import dataclasses
import subprocess
import sys

import pytest

from comet_sim.base.config import ConfigError, loads_toml
from comet_sim.cli import main as cli_main
from comet_sim.cli.walk import SCENARIO_OPTIONS, config_toml
from comet_sim.gaits.gait import GaitConfig
from comet_sim.plants.config import PlantConfig
from comet_sim.sim.scenario import GAIT_FIELDS, WalkConfig, walk_config


def test_print_config_round_trips_to_the_defaults(capsys):
    assert cli_main(["walk", "--print-config"]) == 0
    text = capsys.readouterr().out
    tree = loads_toml(text)
    assert {"controller", "gait", "plant", "terrain", "termination"} <= set(tree)
    assert walk_config(tree) == WalkConfig()


def test_print_config_applies_options_and_writes_nothing(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert cli_main(["walk", "--print-config", "--speed", "0.05", "--supply-pressure", "11"]) == 0
    tree = loads_toml(capsys.readouterr().out)
    assert tree["gait"]["speed"] == 0.05 and tree["plant"]["supply_pressure"] == 11.0
    assert list(tmp_path.iterdir()) == []


def test_tree_and_flat_aliases_give_the_same_scenario():
    tree = {"duration": 5.0, "controller": {"name": "pid@1", "params": {"kp": 2.0}},
            "gait": {"pattern": "wave", "speed": 0.05, "duty_factor": 0.8, "start_ramp": 2.0},
            "plant": {"supply_pressure": 12.0, "payload": 100.0}, "terrain": {"kind": "rough", "amplitude": 0.02},
            "termination": {"fall_angle_deg": 25.0}, "faults": [{"kind": "pressure_drop", "time": 1.0, "value": 9.0}]}
    flat = {"duration": 5.0, "controller": "pid@1", "controller_params": {"kp": 2.0}, "gait": "wave",
            "speed": 0.05, "duty_factor": 0.8, "start_ramp": 2.0, "supply_pressure": 12.0, "payload": 100.0,
            "terrain": "rough", "terrain_amplitude": 0.02, "fall_angle_deg": 25.0,
            "faults": [{"kind": "pressure_drop", "time": 1.0, "value": 9.0}]}
    a, b = walk_config(tree), walk_config(flat)
    assert a == b
    assert a.gait_config().duty_factor == 0.8 and a.gait_config().start_ramp == 2.0   # reachable from TOML


@pytest.mark.parametrize("doc, field", [
    ({"gait": {"speed": 2.0}}, "gait.speed"),
    ({"plant": {"friction": "high"}}, "plant.friction"),
    ({"gait": {"bogus": 1}}, "gait.bogus"),
    ({"speed": 0.1, "gait": {"speed": 0.1}}, "gait.speed"),
    ({"faults": [{"kind": "valve_stuck", "time": -1.0, "joint": "L1_thigh"}]}, "faults[0].time"),
    ({"termination": {"fall_drop_m": 5.0}}, "termination.fall_drop_m"),
])
def test_errors_name_the_key_as_written(doc, field):
    with pytest.raises(ConfigError) as e:
        walk_config(doc)
    assert e.value.field == field, str(e.value)


def test_constructing_directly_validates():
    with pytest.raises(ConfigError, match="duration"):
        WalkConfig(duration=-5)
    with pytest.raises(ConfigError, match="speed"):
        WalkConfig(speed=3.0)
    with pytest.raises(ConfigError, match="controller"):
        WalkConfig(controller="nope")


def test_one_range_in_one_place():
    """The walk's gait and plant fields carry exactly the ranges of the parts' own configurations."""
    def meta(cls, name):
        return {k: v for k, v in {f.name: f for f in dataclasses.fields(cls)}[name].metadata.items()
                if k in ("range", "choices")}
    walk = {f.name: f for f in dataclasses.fields(WalkConfig)}
    for name in GAIT_FIELDS:
        assert meta(WalkConfig, name) == meta(GaitConfig, name), name
    for mine, theirs in (("friction", "friction"), ("payload", "payload_kg"), ("timestep", "timestep"),
                         ("terrain", "terrain")):
        assert meta(WalkConfig, mine) == meta(PlantConfig, theirs), mine
    assert walk["speed"].default == 0.0833


def test_every_scalar_key_has_an_option_with_its_help_and_default():
    for f in dataclasses.fields(WalkConfig):
        if f.name in ("faults", "controller_params"):
            continue
        kw = SCENARIO_OPTIONS[f"--{f.name.replace('_', '-')}"]
        assert f.metadata["help"] in kw["help"], f.name
        if f.default not in (dataclasses.MISSING, None) and not isinstance(f.default, bool):
            assert "default" in kw["help"], f.name


def test_stand_takes_the_walks_keys(tmp_path):
    cfg = tmp_path / "walk.toml"
    cfg.write_text(config_toml(walk_config({"supply_pressure": 12.0, "duration": 0.6})))
    out = tmp_path / "stand"
    r = subprocess.run([sys.executable, "-m", "comet_sim.cli", "stand", "--config", str(cfg), "--out", str(out)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    import json
    m = json.loads((out / "metrics.json").read_text())
    assert m["sim_time_s"] == pytest.approx(0.6, abs=0.07)


def test_legacy_plant_table_still_accepted(tmp_path):
    cfg = tmp_path / "plant.toml"
    cfg.write_text("[plant]\npayload_kg = 50.0\n[plant.hydraulics]\nsupply_pressure_mpa = 12.0\n")
    import argparse

    from comet_sim.cli.model import plant_config
    args = argparse.Namespace(config=str(cfg), supply_pressure=None, dead_zone=None, timestep=None)
    pc = plant_config(args)
    assert pc.payload_kg == 50.0 and pc.hydraulics.supply_pressure_mpa == 12.0


def test_readme_scenario_example_loads():
    import re
    from pathlib import Path
    text = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    block = re.search(r"tree of TOML tables.*?```toml\n(.*?)```", text, re.S).group(1)
    cfg = walk_config(loads_toml(block))
    assert cfg.controller == "rafc@d" and cfg.supply_pressure == 12.0 and cfg.faults[0].value == 9.0

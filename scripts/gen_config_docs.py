#!/usr/bin/env python3
"""Write docs/config.md: every configuration key, generated from the configuration dataclasses.

For each key: its TOML name, type, default and allowed range or choices (from the
``field_range`` metadata of :mod:`comet_sim.base.config`), and a description: the
command-line help of the matching option where there is one, else the field's own
comment in its dataclass, else the short text below.

    python scripts/gen_config_docs.py            # writes docs/config.md
    python scripts/gen_config_docs.py --check    # exit 1 if docs/config.md is not current

tests/test_reports.py checks that the committed file is current.
"""
from __future__ import annotations

import argparse
import dataclasses
import inspect
import re
import sys
import typing
from pathlib import Path

from comet_sim.base.config import allowed_text

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "docs" / "config.md"

#: descriptions of the keys that have neither a command-line option nor a comment in their dataclass
DESCRIPTIONS = {
    "WalkConfig.delay_scale": "scale of every valve's transport delay (1 = nominal)",
    "WalkConfig.lag_scale": "scale of every valve's first-order lag (1 = nominal)",
    "WalkConfig.sensor_noise": "add the nominal sensor noise (pots 2e-4 rad, cylinders 1e-4 m)",
    "WalkConfig.fall_angle_deg": "roll or pitch beyond which the run stops as fallen [deg]",
    "WalkConfig.fall_drop_m": "body sag below the standing height at which the run stops as fallen [m]",
    "WalkConfig.faults": "faults injected during the run: an array of [[faults]] tables (see Fault)",
    "WalkConfig.controller_params": "a table overriding the controller's parameters (see the controller tables)",
    "Fault.kind": "valve_stuck (valve of joint stuck at value), sensor_dropout (pot of joint holds its "
                  "last value), pressure_drop (supply pressure drops to value MPa)",
    "Fault.time": "when the fault starts [s]",
    "Fault.joint": "joint name <leg>_<type> (e.g. L1_thigh) or all",
    "Fault.value": "valve command in [-1, 1] (valve_stuck) or pressure [MPa] (pressure_drop)",
    "PlantConfig.hydraulics": "valves and actuators: a [plant.hydraulics] table (see HydraulicsConfig)",
    "PlantConfig.sensors": "sensor noise: a [plant.sensors] table (see SensorConfig)",
    "PlantConfig.friction": "foot-ground friction coefficient",
    "PlantConfig.payload_kg": "payload on the chassis [kg]",
    "PlantConfig.timestep": "physics timestep [s]",
    "PlantConfig.terrain": "the terrain kind (see the walking scenario's [terrain] table)",
    "PlantConfig.terrain_amplitude": "rough terrain amplitude [m]",
    "PlantConfig.seed": "seed of the rough terrain and the sensor noise",
    "HydraulicsConfig.supply_pressure_mpa": "hydraulic supply pressure [MPa]",
    "HydraulicsConfig.dead_zone": "valve dead zone, fraction of the command",
    "HydraulicsConfig.shoulder": "the shoulder's valve and motor (see JointHydraulics)",
    "HydraulicsConfig.thigh": "the thigh's valve and cylinder (see JointHydraulics)",
    "HydraulicsConfig.shank": "the shank's valve and cylinder (see JointHydraulics)",
    "SensorConfig.shoulder_noise_rad": "standard deviation of the shoulder pot noise [rad]",
    "SensorConfig.cylinder_noise_m": "standard deviation of the linear pot noise [m]",
    "SensorConfig.shoulder_quant_rad": "quantisation step of the shoulder pot [rad] (0: off)",
    "SensorConfig.cylinder_quant_m": "quantisation step of the linear pots [m] (0: off)",
    "SensorConfig.gyro_noise_rad_s": "standard deviation of the IMU rate noise [rad/s]",
    "GyroConfig.controller": "controller variant",
    "GyroConfig.disturbance": "disturbance",
    "GyroConfig.variation": "parameter variation, fraction of the nominal values",
    "GyroConfig.duration": "simulated time (time units of Fei et al.)",
    "GyroConfig.seed": "seed of the parameter variation",
    "GyroConfig.timestep": "physics and control step",
    "GyroConfig.t0": "start of the metrics window",
    "GyroConfig.fuzzy_input": "inputs of the fuzzy system",
    "GyroConfig.gamma": "adaptation gain",
    "GyroConfig.kd": "gain of the supervisory compensator, eq. 12 (u_d = kd sgn(s), or kd tanh(s))",
    "GyroConfig.csv_stride": "write every n-th step to timeseries.csv",
    "RAFCParams.e_scale": "input scale Se of the error e [1/sensor unit] (e normalised onto [-1, 1])",
    "RAFCParams.edot_scale": "input scale Sd of the error rate edot [s/sensor unit]",
    "RAFCParams.out_scale": "output scale: valve command per unit of theta^T xi",
    "RAFCParams.gamma": "adaptation gain of eq. 13",
    "RAFCParams.M0": "bound on |theta| of the sigma-modification, eq. 14 (>= |theta(0)| = 15.23)",
    "RAFCParams.sigma0": "leakage of the sigma-modification, eq. 14",
    "RAFCParams.k1": "desired error dynamics s^2 + k1 s + k2 of eq. 11 (Hurwitz)",
    "RAFCParams.k2": "desired error dynamics s^2 + k1 s + k2 of eq. 11 (Hurwitz)",
    "RAFCParams.r_weight": "weight r of the Riccati equation of eq. 11",
    "RAFCParams.rho": "attenuation level rho of eq. 11 (2 rho^2 > r)",
    "RAFCParams.eta": "delay compensation gain of eq. 15 [u per sensor unit]",
    "RAFCParams.preview": "preview d of eq. 15: u_hyd = eta [r(k+d) - y(k)] (1 = the paper)",
    "RAFCParams.tuned_preview": "d used at the @d look-ahead level",
    "RAFCParams.compensation": "eq. 15 delay compensation on or off",
    "RAFCParams.adaptation": "eq. 13 adaptation on or off (off: the fixed Fig. 8 table)",
    "RAFCParams.adaptation_bound": "projection of the adapted part: |theta - theta(0)| <= adaptation_bound "
                                   "(none: the sigma-modification of eq. 14 alone)",
    "RAFCParams.adaptation_form": "incremental (Fig. 9 literally) or positional (adapted part acts as eq. 9)",
    "PIDParams.kp": "proportional gain [u per sensor unit]",
    "PIDParams.ki": "integral gain [u per sensor unit and second]",
    "PIDParams.kd": "derivative gain [u s per sensor unit]",
    "PIDParams.antiwindup": "anti-windup: back-calculation or conditional integration",
    "PIDParams.eta": "reference feed-forward gain on r(k+p) - y(k) [u per sensor unit]",
    "MBCParams.v_max": "valve speed of the internal model [rad/s shoulder, m/s cylinders]",
    "MBCParams.delay_s": "transport delay of the internal model [s]",
    "MBCParams.lag_s": "first-order lag of the internal model [s]",
    "MBCParams.dead_zone": "valve dead zone inverted by the controller, fraction of the command",
    "MBCParams.dz_blend": "width of the smooth dead-zone inverse, fraction of the command",
    "JointHydraulics.kind": "cylinder (thigh, shank) or motor (shoulder)",
    "JointHydraulics.bore_m": "cylinder bore [m]",
    "JointHydraulics.rod_m": "cylinder rod diameter [m]",
    "JointHydraulics.displacement_m3_per_rad": "motor displacement [m^3/rad]",
    "JointHydraulics.v_max": "actuator speed at full valve opening [m/s cylinder, rad/s motor]",
    "JointHydraulics.x_sat": "valve opening at which the blocked-port pressure reaches supply (fraction)",
    "JointHydraulics.delay_s": "valve transport delay [s]",
    "JointHydraulics.lag_s": "valve first-order lag [s]",
    "JointHydraulics.loop_gain": "loop gain K of the calibration hold, Kp = K / v_max [1/s]",
}


def _classes():
    from comet_sim.hydraulics import HydraulicsConfig, JointHydraulics
    from comet_sim.experiments.gyro import GyroConfig
    from comet_sim.plants.config import PlantConfig, SensorConfig
    from comet_sim.sim.scenario import Fault, WalkConfig
    from comet_sim.controllers.registry import MBCParams, PIDParams, RAFCParams
    return [
        ("Walking scenario", "the keys of `comet-sim walk --config FILE.toml` (and of `compare`, `stand`, "
                             "`identify`, and a sweep's [base] for kind walk): a tree of tables, first column "
                             "(`comet-sim walk --print-config` writes it whole); each key's flat name (second "
                             "column) is an alias that works at the top level of the file too, and each has a "
                             "command-line option, underscores as hyphens, where one is listed (`stand` "
                             "takes the plant's keys and `duration`, 30 s by default there, at most 3600 s; "
                             "`compare --suite heldout` and `adaptation` 240 s by default, at least 120 s)",
         WalkConfig),
        ("Fault", "one entry of `faults` in a walking scenario (`[[faults]]`)", Fault),
        ("RAFC parameters", "`controller_params` of rafc, rafc-preview and fuzzy-fixed; per joint type "
                            "(shoulder, thigh, shank) as a 3-list, or one number for all three", RAFCParams),
        ("PID parameters", "`controller_params` of pid; per joint type as a 3-list or one number", PIDParams),
        ("MBC parameters", "`controller_params` of mbc; per joint type as a 3-list or one number", MBCParams),
        ("Plant", "the plant a walking scenario builds (and the [plant] table of older `stand`/`identify` "
                  "configuration files, still accepted)", PlantConfig),
        ("Hydraulics", "[plant.hydraulics]", HydraulicsConfig),
        ("Joint hydraulics", "[plant.hydraulics.shoulder], [plant.hydraulics.thigh], "
                             "[plant.hydraulics.shank]", JointHydraulics),
        ("Sensors", "[plant.sensors]", SensorConfig),
        ("Gyroscope", "the keys of `comet-sim gyro --config` and `gyro-compare --config` (and a sweep's "
                      "[base] for kind gyro); command-line options as listed", GyroConfig),
    ]


#: the sweep TOML's keys as a user writes them (the parsed SweepSpec differs: its n_random and
#: random_seed are [random]'s n and seed); every key of sweep_spec.TOP_KEYS has a row
SWEEP_KEYS = [
    ("`kind`", "str", '"walk"', "walk, gyro", "what each run of the sweep is"),
    ("`controllers`", "list", "", "controller names", "the controllers swept (the same as `[grid] controller`)"),
    ("`seeds`", "list", "", "integers [0, 2**63 - 1]", "the seeds swept (the same as `[grid] seed`)"),
    ("`[base]`", "table", "{}", "the kind's keys", "the keys every run shares, flat (`speed = 0.05`) or in the "
     "kind's own tables (`[base.gait] speed = 0.05`), as in its `--config` file"),
    ("`[grid]`", "table", "{}", "key = list of values", "the runs are the product of the lists (tables as in "
     "`[base]`: `[grid.gait] speed = [0.05, 0.1]`)"),
    ("`[random]`", "table", "{}", "key = [lo, hi]", "n draws of each numeric key, uniform in [lo, hi] (integers "
     "for an integer key), within the key's own range"),
    ("`[random] n`", "int", "", ">= 1", "the number of random draws (each a run, times the grid)"),
    ("`[random] seed`", "int", "0", ">= 0", "the seed of the draws (not the runs' seed: sweep that with "
     "`seeds`)"),
]


#: what a default of None means where it is not "derived" (computed from the other keys)
NONE_MEANS = {
    "WalkConfig.max_joint_rate": "none (no check)",
    "WalkConfig.terrain_scale": "none (the smooth field)",
    "PlantConfig.terrain_scale": "none (the smooth field)",
    "RAFCParams.adaptation_bound": "none (no projection)",
    "Fault.value": "none (valve_stuck and pressure_drop need one)",
}


def _comments(cls) -> dict[str, str]:
    """Each field's comment in the class's source (its own documentation): the ``#:`` lines
    just above it, else its inline ``# comment``."""
    try:
        src = inspect.getsource(cls)
    except (OSError, TypeError):
        return {}
    out: dict[str, str] = {}
    above: list[str] = []
    for line in src.splitlines():
        m = re.match(r"\s+#:\s?(.*)$", line)
        if m:
            above.append(m.group(1).strip())
            continue
        m = re.match(r"\s+(\w+)\s*:\s*[^#]*?(?:#\s*(.+))?$", line)
        if m and re.match(r"\s+\w+\s*:", line):
            inline = m.group(2) or ""
            if above:
                out[m.group(1)] = " ".join(above)
            elif inline and not inline.startswith("noqa"):
                out[m.group(1)] = inline.strip()
        above = []
    return out


def _cli_help() -> dict[str, tuple[str, str]]:
    """WalkConfig/GyroConfig key -> (option, help) from the command line's own parsers."""
    from comet_sim.cli import build_parser
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    found: dict[str, tuple[str, str]] = {}
    for cmd, prefix in (("walk", "WalkConfig"), ("gyro", "GyroConfig")):
        for a in sub.choices[cmd]._actions:
            if a.option_strings and a.help and a.dest not in ("help", "config", "out", "overwrite", "quiet"):
                found[f"{prefix}.{a.dest}"] = (a.option_strings[-1], a.help)
    return found


def _type_name(tp) -> str:
    if isinstance(tp, str):
        return tp.replace("Triple", "3-list").replace("typing.", "")
    s = getattr(tp, "__name__", None) if not typing.get_args(tp) else None
    return s or str(tp).replace("typing.", "")


def _default(f, key: str = "") -> str:
    if f.default is not dataclasses.MISSING:
        v = f.default
    elif f.default_factory is not dataclasses.MISSING:
        v = f.default_factory()
    else:
        return "required"
    if dataclasses.is_dataclass(v):
        return "(table)"
    if v is None:
        return NONE_MEANS.get(key, "derived")
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, dict):
        return "{}" if not v else str(v)
    return _value(v)


def _allowed(f) -> str:
    return allowed_text(f.metadata or {})


def _cell(s: str) -> str:
    return " ".join(str(s).split()).replace("|", "\\|")


def _value(v) -> str:
    """A value as the tables show it: true/false, [a, b, c], floats in %g, None as "none"."""
    if v is None:
        return "none"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(f"{x:g}" if isinstance(x, float) else str(x) for x in v) + "]"
    return f"{v:g}" if isinstance(v, float) else str(v)


def _tuned_table(cls) -> list[str]:
    """The tuned parameter sets of the controllers that use ``cls`` (``DEFAULT_PARAMS``), one
    column each: what a controller built by name starts from, under its ``controller_params``."""
    import dataclasses as _dc

    from comet_sim.controllers.registry import _SWITCHES, DEFAULT_PARAMS
    sets = {k: _dc.replace(v, **_SWITCHES.get(k.split("@")[0], {}))     # as they run: the family's switches
            for k, v in DEFAULT_PARAMS.items() if type(v) is cls}
    if not sets:
        return []
    names = list(sets)
    lines = [f"The **defaults in use**: a controller built by name (`--controller {names[0]}`) starts "
             "from its tuned set below (`scripts/tune.py`, docs/benchmark.md), not from the "
             "column above, which is the dataclass's own value and the tuning's starting point; "
             "a `controller_params` table is laid over the tuned set. An integer look-ahead other "
             "than 0 and 1 uses the `@d` set with its preview replaced.", "",
             "| key | " + " | ".join(f"`{n}`" for n in names) + " |", "|" + "---|" * (len(names) + 1)]
    for f in dataclasses.fields(cls):
        lines.append(f"| `{f.name}` | " + " | ".join(_cell(_value(getattr(sets[n], f.name))) for n in names) + " |")
    return lines + [""]


def render() -> str:
    cli = _cli_help()
    lines = ["# Configuration keys", "",
             "Generated by `python scripts/gen_config_docs.py` from the configuration dataclasses "
             "(types, defaults, and the allowed ranges of their `field_range` metadata, checked when a "
             "file is loaded: a bad value exits 2 naming the key). Do not edit by hand; "
             "`tests/test_reports.py` checks that this file is current.", "",
             "A command-line option wins over the same key in a `--config` TOML file. \"derived\": "
             "computed at run time from the other keys; \"none\": that feature is off.", ""]
    for title, where, cls in _classes():
        comments = _comments(cls)
        has_cli = any(k.startswith(cls.__name__ + ".") for k in cli)
        lines += [f"## {title} (`{cls.__name__}`)", "", f"{where[0].upper()}{where[1:]}.", ""]
        tree = any(f.metadata.get("table") for f in dataclasses.fields(cls))
        head = ["key", "type", "default", "allowed", "description"]
        if has_cli:
            head.insert(1, "option")
        if tree:
            head.insert(0, "TOML")
        lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for f in dataclasses.fields(cls):
            key = f"{cls.__name__}.{f.name}"
            opt, desc = cli.get(key, ("", ""))
            desc = f.metadata.get("help") or desc or DESCRIPTIONS.get(key) or comments.get(f.name, "")
            tp = f.type
            row = [f"`{f.name}`", _type_name(tp), _default(f, key), _allowed(f), desc]
            if has_cli:
                row.insert(1, f"`{opt}`" if opt else "")
            if tree:
                tab, k = f.metadata.get("table"), f.metadata.get("key") or f.name
                row.insert(0, f"`[{tab}] {k}`" if tab else (f"`[[{f.name}]]`" if f.name == "faults" else f"`{k}`"))
            lines.append("| " + " | ".join(_cell(c) for c in row) + " |")
        lines.append("")
        lines += _tuned_table(cls)
    from comet_sim.experiments.sweep_spec import MAX_RUNS, TOP_KEYS
    documented = {k.strip("`[]").split("]")[0] for k, *_ in SWEEP_KEYS}
    assert set(TOP_KEYS) <= documented, set(TOP_KEYS) - documented
    lines += ["## Sweep", "", f"The sweep TOML of `comet-sim sweep` (at most {MAX_RUNS} runs; `--param KEY=V1,V2` "
              "adds or replaces a grid key).", "", "| key | type | default | allowed | description |",
              "|---|---|---|---|---|"]
    lines += ["| " + " | ".join(_cell(c) for c in row) + " |" for row in SWEEP_KEYS]
    return "\n".join(lines).rstrip() + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="Write docs/config.md from the configuration dataclasses.")
    ap.add_argument("--check", action="store_true", help="exit 1 if docs/config.md is not current")
    ap.add_argument("--out", default=str(OUT), help="file to write (default docs/config.md)")
    args = ap.parse_args(argv)
    text = render()
    out = Path(args.out)
    if args.check:
        if not out.is_file() or out.read_text() != text:
            print(f"{out} is not current: run python scripts/gen_config_docs.py", file=sys.stderr)
            return 1
        return 0
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    print(f"-> {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

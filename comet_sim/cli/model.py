"""comet-sim stand and comet-sim identify: the model's own subcommands."""
from __future__ import annotations

import argparse
import dataclasses
from typing import Mapping

import comet_sim.base.signals as signals
from comet_sim.base.config import ConfigError, describe_range, load_toml
from comet_sim.output.outdir import claim_out_dir, publish, remove_stale, remove_stale_runs, staging
from comet_sim.plants.config import PlantConfig, joint_index, plant_from_dict


#: The walk scenario's tables whose options stand and identify take (the same keys as walk).
_PLANT_TABLES = ("plant", "terrain")


def _legacy_plant_keys() -> set[str]:
    """The keys that mark the plant table of an older stand/identify configuration file: PlantConfig's
    own names that the walk's [plant] table lacks (payload_kg, hydraulics, sensors, the terrain's, seed)."""
    from comet_sim.sim.scenario import WalkConfig
    walk_plant = {f.metadata.get("key") or f.name for f in dataclasses.fields(WalkConfig)
                  if f.metadata.get("table") == "plant"}
    return {f.name for f in dataclasses.fields(PlantConfig)} - walk_plant


def legacy_plant_table(doc: Mapping) -> dict | None:
    """The [plant] table of an older stand/identify file (PlantConfig's keys, the file holding nothing
    else), or None for a file in the walk's form."""
    plant = doc.get("plant")
    if isinstance(plant, dict) and set(plant) & _legacy_plant_keys() and set(doc) <= {"plant"}:
        return plant
    return None


def _plant_keys() -> list[str]:
    """The walk's keys that stand and identify take: its plant and terrain tables, and the seed."""
    import dataclasses

    from comet_sim.sim.scenario import WalkConfig
    return [f.name for f in dataclasses.fields(WalkConfig)
            if f.metadata.get("table") in _PLANT_TABLES or f.name == "seed"]


def add_plant_options(p: argparse.ArgumentParser) -> None:
    """Options shared by every subcommand that builds the robot: the walk's plant and terrain keys."""
    from comet_sim.cli.walk import SCENARIO_OPTIONS
    for name in _plant_keys():
        opt = f"--{name.replace('_', '-')}"
        p.add_argument(opt, default=None, **SCENARIO_OPTIONS[opt])
    p.add_argument("--config", default=None,
                   help="TOML file with the walk's keys (its [plant] and [terrain] tables, or flat keys; the "
                        "other keys of a walk scenario are accepted and unused), or an older [plant] table "
                        "of PlantConfig keys")
    p.add_argument("--out", default=None, help="output directory (default: a new runs/<timestamp>)")
    p.add_argument("--overwrite", action="store_true", help="reuse an existing output directory")
    p.add_argument("--quiet", action="store_true", help="print nothing on success")


def _legacy_plant(args, plant: dict) -> PlantConfig:
    """PlantConfig of an older [plant] table with --supply-pressure, --dead-zone and --timestep over it;
    a partial [plant.hydraulics.<joint>] table overrides only its keys (:func:`plant_from_dict`)."""
    data = dict(plant)
    over = {k: v for k, v in (("supply_pressure_mpa", getattr(args, "supply_pressure", None)),
                              ("dead_zone", getattr(args, "dead_zone", None))) if v is not None}
    hyd = data.get("hydraulics", {})
    if over and isinstance(hyd, Mapping):       # not a table: plant_from_dict names plant.hydraulics
        data["hydraulics"] = {**hyd, **over}
    if getattr(args, "timestep", None) is not None:
        data["timestep"] = args.timestep
    return plant_from_dict(data, prefix="plant")


def scenario_doc(args) -> dict:
    return load_toml(args.config) if args.config is not None else {}


def plant_config(args, doc: dict | None = None) -> PlantConfig:
    """PlantConfig from ``--config`` (the walk's keys) and the command-line overrides, validated."""
    from comet_sim.sim.scenario import walk_config
    doc = scenario_doc(args) if doc is None else doc
    plant = legacy_plant_table(doc)
    if plant is not None:
        given = [k for k in _plant_keys() if getattr(args, k, None) is not None
                 and k not in ("supply_pressure", "dead_zone", "timestep")]
        if given:              # an older file takes only these three from the command line: never drop one silently
            raise ConfigError(given[0], f"not applied over the older [plant] table of {args.config}: it takes "
                                        "only --supply-pressure, --dead-zone and --timestep; write the file in "
                                        "the scenario form (comet-sim walk --print-config) to set the others")
        return _legacy_plant(args, plant)
    over = {name: getattr(args, name, None) for name in _plant_keys()}
    return walk_config(doc, **over).plant_config()


def _stand(args) -> int:
    import time

    from comet_sim.experiments.stand import check_duration, duration_field, run_stand, write_metrics, write_report
    doc = scenario_doc(args)
    if args.duration is None:                   # the file's duration if it has one, else StandRun's default
        default = duration_field().default
        if legacy_plant_table(doc) is not None:     # an older [plant] file has no duration
            args.duration = default
        else:
            from comet_sim.base.config import tree_to_flat
            from comet_sim.sim.scenario import WalkConfig
            args.duration = tree_to_flat(WalkConfig, doc).get("duration", default)
    args.duration = check_duration(args.duration)   # StandRun.duration's range, whatever the type
    cfg = plant_config(args, doc)
    with claim_out_dir(args.out, args.overwrite) as od:     # claimed before simulating
        out = od.path
        trace: dict = {}
        t0 = time.perf_counter()
        metrics = run_stand(args.duration, cfg, trace=trace)
        with signals.deferred():
            write_report(metrics, out, trace, wall_time_s=time.perf_counter() - t0)
            write_metrics(metrics, out)
            remove_stale(out, ["report.html", "metrics.json"])
            remove_stale_runs(out)             # --overwrite over a comparison: its run folders go
    if not args.quiet or metrics["fell"] or metrics["interrupted"]:     # a fall is said even when quiet
        print(f"stood {metrics['sim_time_s']:.1f} s: height drift {metrics['height_drift_m'] * 1000:.2f} mm, "
              f"fell={metrics['fell']}{' (interrupted)' if metrics['interrupted'] else ''} -> {out}")
    if metrics["interrupted"] or signals.received() is not None:
        return signals.exit_code()
    return 1 if metrics["fell"] else 0


def _identify(args) -> int:
    import time

    from comet_sim.experiments.identify import OUTPUT_FILES, identify, write_outputs
    from comet_sim.output.outdir import KNOWN_FILES
    name = args.joint if "_" in args.joint else f"L2_{args.joint}"
    joint_index(name)
    cfg = plant_config(args)
    with claim_out_dir(args.out, args.overwrite) as od:     # claimed before simulating
        out = od.path
        t0 = time.perf_counter()
        result = identify(name, cfg)
        with signals.deferred(), staging(out) as st:
            write_outputs(result, st, wall_time_s=time.perf_counter() - t0)
            written = publish(st, out, OUTPUT_FILES, last="fit.json")
            remove_stale(out, written, names=tuple(KNOWN_FILES) + ("bode.png",))
            remove_stale_runs(out)
    f = result["fit"]
    if not args.quiet:
        print(f"{result['joint']}: zeta={f['zeta']:.3f} wn={f['wn_rad_s']:.3f} rad/s T={f['T_s']:.3f} s; vs eq. 17: "
              f"{result['max_err_db']:.2f} dB, {result['max_err_deg']:.1f} deg max -> {out}")
    return 0


def _duration_help() -> str:
    """--duration's help, from StandRun.duration's metadata (its one range)."""
    from comet_sim.experiments.stand import duration_field
    f = duration_field()
    return (f"{f.metadata['help']} ({describe_range(*f.metadata['range'])}; default: the config file's "
            f"duration, else {f.default:g})")


def register(sub) -> None:
    p = sub.add_parser("stand", help="stand on six legs under a proportional hold; writes metrics.json and report.html",
                       description="Stand on six legs under the proportional hold the hydraulics were calibrated "
                                   "under; writes metrics.json and report.html into --out.")
    from comet_sim.cli.walk import number_option
    from comet_sim.experiments.stand import duration_field
    p.add_argument("--duration", type=number_option(float, duration_field().metadata["range"]), default=None,
                   help=_duration_help())
    add_plant_options(p)
    p.set_defaults(func=_stand)
    p = sub.add_parser("identify", help="identify one joint's frequency response and fit eq. 17; "
                                        "writes frf.csv, fit.json, bode.png and report.html",
                       description="Excite one joint of the standing robot with a multisine, measure its "
                                   "frequency response and fit eq. 17; writes frf.csv, fit.json, bode.png "
                                   "(a Bode plot against eq. 17) and report.html into --out.")
    p.add_argument("--joint", required=True, metavar="{shoulder,thigh,shank,L1_shoulder,...,R3_shank}",
                   help="joint name, e.g. L2_thigh, or a joint type (shoulder, thigh, shank) for leg L2")
    add_plant_options(p)
    p.set_defaults(func=_identify)

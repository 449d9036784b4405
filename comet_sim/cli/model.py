"""comet-sim stand and comet-sim identify: the model's own subcommands."""
from __future__ import annotations

import argparse
import json

import comet_sim.base.signals as signals
from comet_sim.base.config import ConfigError, check_range, from_dict, load_toml
from comet_sim.output.outdir import claim_out_dir, publish, remove_stale, staging
from comet_sim.plants.config import PlantConfig, joint_index


def add_plant_options(p: argparse.ArgumentParser) -> None:
    """Options shared by every subcommand that builds the robot."""
    p.add_argument("--supply-pressure", type=float, default=None, metavar="MPA",
                   help="hydraulic supply pressure [MPa] (default 14)")
    p.add_argument("--dead-zone", type=float, default=None, help="valve dead zone, fraction of the command [0, 1)")
    p.add_argument("--timestep", type=float, default=None, help="physics timestep [s] (default 0.002)")
    p.add_argument("--config", default=None, help="TOML file with a [plant] table (PlantConfig keys)")
    p.add_argument("--out", default=None, help="output directory (default: a new runs/<timestamp>)")
    p.add_argument("--overwrite", action="store_true", help="reuse an existing output directory")


def plant_config(args) -> PlantConfig:
    """PlantConfig from ``--config`` and the command-line overrides, validated."""
    data = {}
    if args.config:
        doc = load_toml(args.config)
        unknown = [k for k in doc if k != "plant"]
        if unknown:
            raise ConfigError(unknown[0], "unknown key; allowed: plant")
        data = dict(doc.get("plant", {}))
    hyd = dict(data.get("hydraulics", {}))
    if args.supply_pressure is not None:
        hyd["supply_pressure_mpa"] = args.supply_pressure
    if args.dead_zone is not None:
        hyd["dead_zone"] = args.dead_zone
    if hyd:
        data["hydraulics"] = hyd
    if args.timestep is not None:
        data["timestep"] = args.timestep
    return from_dict(PlantConfig, data, prefix="plant")


def _stand(args) -> int:
    from comet_sim.base.constants import CONTROL_PERIOD
    import time

    from comet_sim.experiments.stand import run_stand, write_metrics, write_report
    check_range("duration", args.duration, CONTROL_PERIOD, 3600.0)
    cfg = plant_config(args)
    with claim_out_dir(args.out, args.overwrite) as od:     # claimed before simulating
        out = od.path
        trace: dict = {}
        t0 = time.perf_counter()
        metrics = run_stand(args.duration, cfg, trace=trace)
        with signals.deferred():
            write_report(metrics, out, trace, wall_time_s=time.perf_counter() - t0)
            write_metrics(metrics, out)
            remove_stale(out, ["report.html", "metrics.json"])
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
    f = result["fit"]
    print(f"{result['joint']}: zeta={f['zeta']:.3f} wn={f['wn']:.3f} rad/s T={f['T']:.3f} s; vs eq. 17: "
          f"{result['max_err_db']:.2f} dB, {result['max_err_deg']:.1f} deg max -> {out}")
    return 0


def register(sub) -> None:
    p = sub.add_parser("stand", help="stand on six legs under a proportional hold; writes metrics.json and report.html",
                       description="Stand on six legs under the proportional hold the hydraulics were calibrated "
                                   "under; writes metrics.json and report.html into --out.")
    p.add_argument("--duration", type=float, default=30.0,
                   help="seconds of simulated time, at least one control period (0.06 s; default 30)")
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

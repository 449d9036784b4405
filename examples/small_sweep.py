"""A small robustness sweep: two controllers x two payloads, on Dask, with the public API.

    python examples/small_sweep.py --out runs/example-sweep --duration 10
"""
import argparse
import csv
from pathlib import Path

import comet_sim as cs


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="runs/example-sweep")
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--workers", type=int, default=1)
    args = ap.parse_args(argv)
    spec = {"kind": "walk", "controllers": ["rafc@d", "pid@0"], "base": {"duration": args.duration},
            "grid": {"payload": [0.0, 300.0]}}                   # the sweep TOML's shape
    res = cs.sweep(spec, args.out, workers=args.workers, overwrite=True)
    print(f"{res.ran} runs, {res.errors} errors -> {res.out}")
    with open(Path(res.out) / "results.csv", newline="") as fh:
        for row in csv.DictReader(fh):
            print(f"{row['controller']:8s} payload {float(row['payload_kg']):5.0f} kg: {row['status']}, "
                  f"shoulder RMS {float(row['tracking_rms_deg.shoulder']):.2f} deg")


if __name__ == "__main__":
    main()

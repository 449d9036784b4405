"""The MEMS gyroscope with the adaptive fuzzy controller and its supervisory compensator.

    python examples/gyroscope.py --duration 10
"""
import argparse

import comet_sim as cs


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=10.0)
    args = ap.parse_args(argv)
    for controller in ("fuzzy", "fuzzy-sc-tanh"):
        # the error is scored after t0 (the transient); here the second half of the run
        res = cs.run_gyro(cs.GyroConfig(controller=controller, duration=args.duration, t0=args.duration / 2))
        e = res.metrics["rms_error_nd"]
        print(f"{controller:14s} RMS tracking error x {e['x']:.4f}, y {e['y']:.4f} (non-dimensional)")


if __name__ == "__main__":
    main()

"""Walk COMET-III and plot a joint's tracking, with the public API only.

    python examples/walk_and_plot.py --duration 20 --controller rafc@d --out walk.png
"""
import argparse

import numpy as np

import comet_sim as cs


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=20.0, help="simulated seconds (default 20)")
    ap.add_argument("--controller", default="rafc@d", help="family@p or an alias (default rafc@d)")
    ap.add_argument("--out", default="walk.png", help="the figure (PNG)")
    args = ap.parse_args(argv)

    res = cs.run_walk(cs.walk_config(duration=args.duration, controller=args.controller))
    m = cs.compute_metrics(res)
    rms = m["tracking_rms_deg"]
    print(f"{args.controller}: {m['status']}; tracking RMS shoulder {rms['shoulder']:.2f}, "
          f"thigh {rms['thigh']:.2f}, shank {rms['shank']:.2f} deg")

    import matplotlib
    matplotlib.use("Agg")               # a script's own choice; importing comet_sim sets no backend
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(3, 1, figsize=(8, 6), sharex=True)
    for ax, j, name in zip(axes, range(3), ("shoulder", "thigh", "shank")):
        ax.plot(res.t, np.rad2deg(res.q_ref[:, j]), "k--", label="reference")
        ax.plot(res.t, np.rad2deg(res.q[:, j]), label=args.controller)
        ax.set_ylabel(f"L1 {name} [deg]")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper left", bbox_to_anchor=(1.0, 1.0))
    axes[-1].set_xlabel("time [s]")
    fig.tight_layout()
    fig.savefig(args.out, dpi=90)
    print(f"figure -> {args.out}")


if __name__ == "__main__":
    main()

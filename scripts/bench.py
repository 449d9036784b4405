#!/usr/bin/env python
"""The benchmark suite in full mode: ``python scripts/bench.py [--out bench.json] [--quick]``.

A thin wrapper of :mod:`comet_sim.experiments.bench` (the same as ``comet-sim bench``):
prints the table of ratios (a)-(e) against their targets and writes the JSON.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path


import comet_sim.experiments.bench as bench  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="bench.json", help="JSON file to write (default bench.json)")
    ap.add_argument("--quick", action="store_true", help="reduced sizes")
    ap.add_argument("--quiet", action="store_true")
    a = ap.parse_args(argv)
    bench.main_run(Path(a.out), quick=a.quick, quiet=a.quiet)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""``comet-sim sweep`` (robustness sweeps on Dask) and ``comet-sim bench`` (the benchmark suite).

``sweep SPEC.toml --out DIR`` runs every scenario of the sweep (format in
:mod:`comet_sim.experiments.sweep`) and streams one row per finished run to
``DIR/results.csv``; ``--resume`` continues an interrupted sweep in DIR.
Exit 0 when every run finished without an error row, 1 if any run raised
(its row says why), 2 on bad input (nothing written; a tampered results.csv
given to ``--resume`` included, and a DIR that holds another sweep; ``--workers``
above 4 x os.cpu_count(), ``--timeout`` outside (0, 3600] s), 74 if results could
not be written, 130 on Ctrl-C or SIGHUP, 143 on SIGTERM (the finished rows are
kept; one line, no Dask traceback).

``bench [--out FILE.json] [--quick]`` measures the simulator's cost as ratios
(:mod:`comet_sim.experiments.bench`), prints a table and writes the JSON.
"""
from __future__ import annotations

import os
import stat
import sys
import tempfile
from pathlib import Path

from comet_sim.base.config import ConfigError
from comet_sim.cli.walk import number_option


def _sweep(args) -> int:
    import comet_sim.experiments.sweep as sweep
    spec_path = args.spec_opt if args.spec_opt is not None else args.spec
    if args.spec_opt is not None and args.spec is not None and args.spec_opt != args.spec:
        raise ConfigError("spec", "give the sweep TOML once (positional or --spec)")
    sweep.check_workers(args.workers)          # 1..4 x the CPUs (at least 4)
    sweep.check_timeout(args.timeout)          # (0, 3600] s: NaN and inf refused
    if args.scheduler is not None:
        sweep.check_scheduler(args.scheduler)  # an empty or malformed address is refused, not ignored
    if args.workers is not None and args.scheduler:
        raise ConfigError("workers", "--workers applies to the embedded cluster; not with --scheduler")
    if args.batch is not None or args.threads is not None:
        from comet_sim.sim.batch import check_batch
        check_batch(args.batch if args.batch is not None else 1, args.threads if args.threads is not None else 1,
                    args.backend)
    if args.backend != "cpu":
        from comet_sim.sim.warp_backend import check_backend
        check_backend(args.backend)
        if not args.batch:
            raise ConfigError("backend", f"{args.backend} steps batches: give --batch N")
    spec = sweep.load_spec(spec_path, args.param or (), kind=args.kind)
    if args.scheduler:
        sweep.check_scheduler(args.scheduler)  # tls:// without Dask's TLS settings included
    res = sweep.run_sweep(spec, args.out, workers=args.workers, scheduler=args.scheduler,
                          resume=args.resume, overwrite=args.overwrite, quiet=args.quiet,
                          timeout=args.timeout, batch=args.batch,
                          threads=args.threads if args.threads is not None else 1, backend=args.backend)
    if not args.quiet:
        st = ", ".join(f"{k} {v}" for k, v in sorted(res.statuses.items()))
        print(f"sweep: {res.total} runs ({res.skipped} already done, {res.ran} run now: {st or 'none'}) "
              f"-> {res.out / sweep.RESULTS}, {res.out / sweep.SUMMARY}")
    if res.errors:
        print(f"comet-sim: {res.errors} run(s) raised; see the error column of {res.out / sweep.RESULTS}",
              file=sys.stderr)
        return 1
    return 0


def _bench(args) -> int:
    import comet_sim.experiments.bench as bench
    from comet_sim.output.outdir import check_links, check_path_length
    if args.out is None:                    # runs/<timestamp>/bench.json, claimed before anything runs
        bench.main_run(None, quick=args.quick, quiet=args.quiet)
        return 0
    if not args.out.strip():
        raise ConfigError("out", "an empty path; give a FILE.json (without --out: runs/<timestamp>/bench.json)")
    out = Path(args.out)
    check_path_length(out, "out")
    check_links(out)
    if out.is_dir():
        raise ConfigError("out", f"{out} is a directory; give a FILE.json")
    if os.path.lexists(out) and not stat.S_ISREG(os.stat(out, follow_symlinks=False).st_mode):
        raise ConfigError("out", f"{out} exists and is not a regular file (a device, a FIFO or a socket is "
                                 "never replaced); give a FILE.json")
    parent = out.parent if str(out.parent) else Path(".")
    if not parent.is_dir():
        raise ConfigError("out", f"cannot write {out}: {parent} is not a directory")
    try:                                    # an unwritable place is found before anything runs
        probe = tempfile.NamedTemporaryFile(prefix=".comet-sim-probe-", dir=parent)
        probe.close()
    except OSError as e:
        raise ConfigError("out", f"cannot write {out}: {parent} is not writable ({e.strerror})") from None
    bench.main_run(out, quick=args.quick, quiet=args.quiet)     # the JSON is written atomically
    return 0


def register(sub) -> None:
    p = sub.add_parser("sweep", help="a robustness sweep on Dask: DIR/results.csv (streamed) and summary.html")
    p.add_argument("spec", nargs="?", default=None, help="sweep TOML (kind, controllers, seeds, [base], [grid], [random])")
    p.add_argument("--spec", dest="spec_opt", default=None, help="the sweep TOML, as an option")
    p.add_argument("--param", action="append", default=None, metavar="KEY=V1,V2",
                   help="sweep KEY over the values (adds or replaces a grid key; repeatable)")
    p.add_argument("--kind", default=None, choices=("walk", "gyro"), help="override the spec's kind (default walk)")
    p.add_argument("--workers", type=number_option(int, "allowed 1 to 4 x the CPUs"), default=None,
                   help="embedded LocalCluster workers, 1 to 4 x os.cpu_count() (at least 4; "
                        "default: one per core)")
    p.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT", help="use an existing Dask cluster")
    p.add_argument("--batch", type=number_option(int, "allowed 1..256"), default=None, metavar="N",
                   help="walk sweeps: run N scenarios per task in lock step in one process "
                        "(1..256; the rows are the same as without it)")
    p.add_argument("--threads", type=number_option(int, "allowed 1..N, the batch"), default=None, metavar="T",
                   help="native threads stepping the physics of each batch (1..N, default 1)")
    p.add_argument("--backend", default="cpu", choices=("cpu", "warp", "warp-cpu"),
                   help="the physics of each batch: cpu (MuJoCo C, default), warp (MuJoCo Warp on a CUDA "
                        "GPU; pip install 'comet-sim[gpu]'), warp-cpu (MuJoCo Warp on the CPU, for checks); "
                        "a warp backend needs --batch and batches the scenarios of one plant together")
    p.add_argument("--timeout", type=number_option(float, "allowed (0, 3600] seconds"), default=10.0,
                   help="seconds to reach --scheduler, handshake included: more than 0, at most 3600 (default 10)")
    p.add_argument("--out", default=None, help="output directory (default: a new runs/<timestamp>)")
    p.add_argument("--overwrite", action="store_true", help="reuse an existing directory (results.csv restarts)")
    p.add_argument("--resume", action="store_true",
                   help="continue DIR/results.csv of the same spec, skipping the runs already done")
    p.add_argument("--quiet", action="store_true", help="no progress bar or summary line")
    p.set_defaults(func=_sweep)
    b = sub.add_parser("bench", help="the simulator's cost as ratios across machines (table + JSON)")
    b.add_argument("--out", default=None, help="FILE.json to write (default: a new runs/<timestamp>/bench.json)")
    b.add_argument("--quick", action="store_true", help="reduced sizes (seconds, for the test suite)")
    b.add_argument("--quiet", action="store_true", help="do not print the table")
    b.set_defaults(func=_bench)

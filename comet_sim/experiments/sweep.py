"""Robustness sweeps over walking or gyroscope scenarios, run on Dask distributed.

Sweep definition (TOML)
-----------------------
::

    kind = "walk"                      # or "gyro" (default walk)
    controllers = ["rafc", "pid"]      # optional: the controller key, swept
    seeds = [0, 1, 2]                  # optional: the seed key, swept

    [base]                             # fixed scenario keys of every run
    duration = 20.0

    [grid]                             # full factorial: every combination
    payload = [0.0, 200.0]
    supply_pressure = [10.0, 14.0]

    [random]                           # n joint draws from numpy default_rng(seed)
    n = 8
    seed = 0
    friction = [0.4, 1.2]              # uniform on [lo, hi] (integers for int keys)
    delay_scale = [0.5, 2.0]

The runs are the product controllers x seeds x grid x random draws, each a
*scenario dict* (base keys overlaid by the swept values). Every key is checked
against :class:`comet_sim.sim.scenario.WalkConfig` (``kind = "walk"``) or
:class:`comet_sim.sim.gyro.GyroConfig` (``kind = "gyro"``) and every scenario is
built and validated before anything runs; ``--param key=v1,v2`` on the command
line adds or replaces a grid key (``controller=`` / ``seed=`` replace the lists).
Problems raise :class:`~comet_sim.base.config.ConfigError` (exit 2, nothing written),
a sweep of more than :data:`MAX_RUNS` (10 000) runs included, at once and with its size.

Execution
---------
:func:`run_scenario` is a pure function of ``(kind, scenario)``: it builds the
config, runs it, computes the metrics and returns one flat row (nested metrics
dotted, ``wall.*`` columns for the wall-clock values, ``status`` = ok / fell /
diverged / error, ``error`` = the exception text). Runs are submitted to a Dask
client (an embedded ``LocalCluster`` with one single-threaded worker process
per core by default, or ``--scheduler tcp://HOST:PORT``), and each row is
appended to ``DIR/results.csv`` and flushed as its future completes. The run id
is a hash of the normalised scenario dict, so ``--resume`` skips the ids already
in the file (error rows included: a run is never run twice) and an interrupted
sweep loses at most the runs in flight; ``--resume`` refuses (exit 2) a DIR whose
``sweep.json`` is another spec, or whose results.csv has runs the spec does not have.
``--workers`` is at most 4 x ``os.cpu_count()`` (at least 4) and ``--timeout`` in
(0, 3600] s (:func:`check_workers`, :func:`check_timeout`). A signal stops a sweep quietly:
Dask's shutdown messages and the worker processes' stderr are dropped from then on
(:func:`_quiet_signals`, :class:`_WorkerStderr`). ``DIR/summary.html`` plots the metrics
against each swept key, one line per controller.

Modules
-------
This module runs a sweep (:func:`run_scenario`, the Dask execution, :func:`run_sweep`) and
exports the names of the three beside it: :mod:`~comet_sim.experiments.sweep_spec` (the
definition, its parser, the scenarios), :mod:`~comet_sim.experiments.sweep_results`
(results.csv) and :mod:`~comet_sim.experiments.sweep_summary` (summary.html).
"""
from __future__ import annotations

import contextlib
import json
import logging
import os
import select
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import comet_sim.base.signals as signals
from comet_sim.base.config import ConfigError, load_toml, loads_toml  # noqa: F401 - load_toml, loads_toml re-exported
from comet_sim.output.outdir import claim_out_dir, write_text_atomic
from comet_sim.base.progress import Progress

from comet_sim.experiments.sweep_spec import (KINDS, MAX_RUNS, TOP_KEYS, SweepSpec, _experiment,  # noqa: E402, F401
                                              _normalise, build_config, config_class, expand, load_spec,
                                              parse_param, parse_spec, parse_value, random_draws, run_id,
                                              scenario_keys)
from comet_sim.experiments.sweep_results import (HEAD_COLUMNS, RESULTS, ResultsCSV, check_results,  # noqa: E402, F401
                                                 parse_cell, read_results)
from comet_sim.experiments.sweep_summary import SUMMARY, write_summary  # noqa: E402, F401
from comet_sim.experiments.sweep_summary import preload as preload_summary  # noqa: E402

SPEC_JSON = "sweep.json"


# ----------------------------------------------------------------------------- one run

def _cell(v):
    """A metric value as stored: scalars as they are, lists (and odd objects) as JSON text."""
    if v is None or isinstance(v, (bool, int, float, str)):
        return v
    if hasattr(v, "item") and getattr(v, "ndim", 1) == 0:     # numpy scalar
        return v.item()
    return json.dumps(v, sort_keys=True, default=str)


def flatten(d: Mapping[str, Any], prefix: str = "") -> dict:
    """Nested dict -> one level with dotted keys; lists become JSON text."""
    out = {}
    for k, v in d.items():
        name = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.update(flatten(v, name + "."))
        else:
            out[name] = _cell(v)
    return out


def metrics_row(kind: str, metrics: Mapping[str, Any]) -> dict:
    """Flat metric columns of a run: the scenario echo dropped, ``wall`` under ``wall.*``."""
    m = {k: v for k, v in metrics.items() if k not in ("scenario", "wall")}
    row = flatten(m)
    row.update(flatten(metrics.get("wall") or {}, "wall."))
    return row


def add_metrics(row: dict, scenario: Mapping[str, Any], cols: Mapping[str, Any]) -> None:
    """Put a run's metric columns (:func:`metrics_row`) into its row. A metric named like one of the
    scenario's keys (the walk's ``heading_hold`` and ``speed_hold``, booleans of what ran, beside
    the asked ``"on"``/``"auto"``; its ``faults``, the events that fired) never overwrites that
    key's column: where its value differs it goes under ``metric.<name>``."""
    for k, v in cols.items():
        if k in scenario:
            if _cell(v) != row.get(k):
                row[f"metric.{k}"] = v
        else:
            row[k] = v


def _one_line(e: BaseException) -> str:
    text = f"{type(e).__name__}: {e}"
    return " ".join(text.split())[:500]


def run_scenario(kind: str, scenario: Mapping[str, Any]) -> dict:
    """Run one scenario and return its row (never raises: a failure is a ``status=error`` row).

    A pure function of its arguments (apart from the ``wall.*`` columns); this
    is the task each Dask worker runs.
    """
    scenario = dict(scenario)
    row: dict = {"run_id": run_id(kind, scenario), "status": "error", "error": None, "kind": kind,
                 **{k: _cell(v) for k, v in scenario.items()}}
    try:
        exp = _experiment(kind)
        cfg = exp.config(scenario)
        t0 = time.perf_counter()
        metrics = exp.metrics(exp.simulate(cfg))
        metrics.setdefault("wall", {"simulate_s": time.perf_counter() - t0})   # walks time themselves
        add_metrics(row, scenario, metrics_row(kind, metrics))
        row["status"] = exp.status(metrics).value
        row["error"] = None
    except Exception as e:  # noqa: BLE001 - recorded in the row
        row["status"], row["error"] = "error", _one_line(e)
    return row


def run_scenarios_batched(kind: str, scenarios: Sequence[Mapping[str, Any]], threads: int = 1,
                          backend: str = "cpu") -> list[dict]:
    """Rows of ``scenarios`` (walk) run in lock step as one batch
    (:func:`comet_sim.sim.batch.run_walk_batch`, ``threads`` native threads); the same rows as
    :func:`run_scenario` gives each (apart from the ``wall.*`` columns). A scenario whose config
    is refused gets its error row; if the batch itself raises, each scenario runs alone."""
    from comet_sim.experiments.protocol import experiment
    exp = experiment(kind)
    if not hasattr(exp, "simulate_batch") or len(scenarios) == 1:
        return [run_scenario(kind, sc) for sc in scenarios]
    rows: list = [None] * len(scenarios)
    cfgs, where = [], []
    for i, sc in enumerate(scenarios):
        try:
            cfgs.append(build_config(kind, dict(sc)))
            where.append(i)
        except Exception:  # noqa: BLE001 - run_scenario writes its error row
            rows[i] = run_scenario(kind, sc)
    if cfgs:
        try:
            results = exp.simulate_batch(cfgs, threads=threads, backend=backend)
            for i, res in zip(where, results):
                sc = dict(scenarios[i])
                row: dict = {"run_id": run_id(kind, sc), "status": "error", "error": None, "kind": kind,
                             **{k: _cell(v) for k, v in sc.items()}}
                metrics = exp.metrics(res)
                add_metrics(row, sc, metrics_row(kind, metrics))
                row["status"], row["error"] = str(exp.status(metrics)), None
                rows[i] = row
        except Exception as e:  # noqa: BLE001 - fall back to one at a time, each with its own error row
            print(f"comet-sim: a batch of {len(cfgs)} scenarios failed ({type(e).__name__}: {e}); "
                  f"running them one at a time", file=sys.stderr, flush=True)
            for i in where:
                rows[i] = run_scenario(kind, scenarios[i])
    return rows


# ----------------------------------------------------------------------------- Dask

class SweepProgress(Progress):
    """``sweep [#####     ] 12/40 (1 error)`` on stderr, only when it is a terminal."""

    def __init__(self, total: int, done: int = 0, enabled: bool = True):
        super().__init__(total, "sweep", enabled)
        self.done, self.errors = done, 0
        self._draw()

    def _draw(self) -> None:
        err = f" ({self.errors} error{'s' if self.errors != 1 else ''})" if self.errors else ""
        super().update(self.done, f"{self.done}/{self.total}{err} {self.elapsed:6.1f} s")

    def update(self, error: bool = False) -> None:  # noqa: D102 - one finished run
        self.done += 1
        self.errors += bool(error)
        self._draw()


def default_workers() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def max_workers() -> int:
    """Most worker processes of an embedded cluster: 4 x ``os.cpu_count()``, at least 4."""
    return max(4, 4 * (os.cpu_count() or 1))


#: Longest ``--timeout`` to reach a ``--scheduler``, seconds (one hour).
MAX_TIMEOUT_S = 3600.0


def check_workers(workers: int | None) -> None:
    """Refuse (ConfigError naming ``workers``) a worker count outside 1..:func:`max_workers`."""
    if workers is None:
        return
    cap = max_workers()
    if isinstance(workers, bool) or not isinstance(workers, int) or not 1 <= workers <= cap:
        raise ConfigError("workers", f"{workers!r}: allowed 1..{cap} (at most 4 x the {os.cpu_count() or 1} "
                                     f"CPUs of this machine, at least 4)")


def check_timeout(timeout: float) -> float:
    """``timeout`` as a float, or ConfigError naming ``timeout`` unless finite and in (0, 3600] s."""
    try:
        t = float(timeout)
    except (TypeError, ValueError):
        t = float("nan")
    if isinstance(timeout, bool) or not 0.0 < t <= MAX_TIMEOUT_S:      # NaN fails both comparisons
        raise ConfigError("timeout", f"{timeout!r}: allowed (0, {MAX_TIMEOUT_S:g}] seconds")
    return t


#: Address schemes accepted for ``--scheduler``.
SCHEDULER_SCHEMES = ("tcp", "tls")


def check_scheduler(scheduler: str) -> None:
    """Refuse (ConfigError) a ``--scheduler`` that is not ``tcp://HOST:PORT`` or ``tls://HOST:PORT``,
    and a ``tls://`` one when Dask has no TLS client settings to connect with (before anything runs)."""
    if "://" not in scheduler:
        raise ConfigError("scheduler", f"{scheduler!r}: expected an address like tcp://HOST:PORT")
    scheme, _, rest = scheduler.partition("://")
    if scheme.lower() not in SCHEDULER_SCHEMES:
        raise ConfigError("scheduler", f"{scheduler!r}: unsupported scheme {scheme!r}; allowed: "
                                       f"{', '.join(s + '://' for s in SCHEDULER_SCHEMES)}")
    host, sep, port = rest.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536 or "/" in rest:
        raise ConfigError("scheduler", f"{scheduler!r}: expected {scheme}://HOST:PORT with a port in 1-65535")
    if scheme.lower() == "tls":
        _check_tls(scheduler)


def _check_tls(scheduler: str) -> None:
    """ConfigError unless Dask's configuration gives the TLS client context a ``tls://`` scheduler needs."""
    from distributed.security import Security
    need = ("tls:// needs Dask's TLS security settings (distributed.comm.tls.ca-file and "
            "distributed.comm.tls.client.cert/key in the Dask config)")
    try:
        ctx = Security().get_connection_args("client").get("ssl_context")
    except (OSError, ValueError, TypeError, KeyError) as e:     # ssl.SSLError is an OSError
        msg = " ".join(str(e).split()) or type(e).__name__
        raise ConfigError("scheduler", f"cannot connect to {scheduler}: {need}, and they could not be "
                                       f"loaded ({msg})") from None
    if ctx is None:
        raise ConfigError("scheduler", f"cannot connect to {scheduler}: {need}, and none are set")


def _bounded_client(client_cls):
    """``client_cls`` (Dask's Client) whose start, handshake included, gives up after its ``timeout``.

    Dask bounds the TCP connect by ``timeout`` but then waits for the scheduler's
    handshake without a limit, so a listener that accepts and never answers would
    block forever; here the whole start runs under the timeout (TimeoutError) and a
    client that did not start is closed.
    """
    class BoundedClient(client_cls):
        def start(self, **kwargs):
            if kwargs.get("timeout") is not None:
                kwargs.setdefault("callback_timeout", kwargs["timeout"])
            try:
                super().start(**kwargs)
            except BaseException:
                try:
                    self.close()
                except Exception:  # noqa: BLE001 - the start's own error is the one to report
                    pass
                raise
    return BoundedClient


# ----------------------------------------------------------------------------- quiet shutdown

#: Set by the first signal while a sweep runs on Dask: what Dask, tornado, asyncio and the worker
#: processes print while they are stopped is dropped from then on (see :func:`_quiet_signals`).
_quiet = threading.Event()

#: The loggers whose shutdown noise follows a signal (a tornado callback error, "Task exception
#: was never retrieved", "Nanny failed to start").
_NOISY_LOGGERS = ("distributed", "tornado", "asyncio")


def _silence_dask() -> None:
    """Raise the Dask, tornado and asyncio loggers (and their children with a level of their own)
    to CRITICAL for the rest of the process: called once a signal has stopped a sweep."""
    _quiet.set()
    names = set(_NOISY_LOGGERS) | {n for n in logging.root.manager.loggerDict
                                   if n.startswith(tuple(f"{p}." for p in _NOISY_LOGGERS))}
    for n in names:
        logging.getLogger(n).setLevel(logging.CRITICAL)


def _quiet_signals(defer: bool = False) -> signals.Relay:
    """While a sweep runs on Dask: the first SIGINT, SIGTERM or SIGHUP silences Dask's shutdown
    (:func:`_silence_dask`) before the handler in force gets it (the CLI's raises
    :class:`comet_sim.base.signals.Interrupted`); later ones are noted only, so the shutdown the
    first one started is not cut short. ``defer``: the first one is held until ``resume()`` (a
    cluster that is starting is started, then closed, never left half made). See
    :class:`comet_sim.base.signals.Relay`."""
    return signals.Relay(_silence_dask, defer=defer)


class _WorkerStderr:
    """The stderr of an embedded cluster's worker processes: a pipe, relayed to ours by a thread.

    A signal from the terminal (Ctrl-C) or from ``timeout`` reaches the whole process group, so the
    workers get it too and print the tracebacks of their KeyboardInterrupt or CancelledError while
    they stop. Whatever they write is relayed after 0.3 s, unless a signal came meanwhile
    (``quiet``, :data:`_quiet` when the cluster started): from then on it is dropped. Entered
    around the cluster's start (the workers inherit the pipe as their fd 2; ours is restored at
    the exit); :meth:`finish` flushes it. Workers that Dask restarts later write to our stderr.
    """

    HOLD_S = 0.3

    def __init__(self, quiet: threading.Event) -> None:
        self._quiet = quiet
        self._r = self._out = -1
        self._flush = threading.Event()
        self._thread: threading.Thread | None = None
        self._saved = -1

    def __enter__(self):
        try:
            sys.stderr.flush()
        except (OSError, ValueError, AttributeError):
            pass
        try:
            self._out = os.dup(2)
            self._saved = os.dup(2)
            self._r, w = os.pipe()
        except OSError:                       # no stderr to relay to: the workers keep ours
            for fd in (self._out, self._saved):
                if fd >= 0:
                    os.close(fd)
            self._out = self._saved = -1
            return self
        self._thread = threading.Thread(target=self._relay, name="comet-sim-worker-stderr", daemon=True)
        self._thread.start()
        os.dup2(w, 2)
        os.close(w)
        return self

    def __exit__(self, *exc) -> None:
        if self._saved >= 0:
            try:
                sys.stderr.flush()
            except (OSError, ValueError, AttributeError):
                pass
            os.dup2(self._saved, 2)           # ours again; the workers keep the pipe
            os.close(self._saved)
            self._saved = -1

    def finish(self, timeout: float = 2.0) -> None:
        """Relay what is held at once and wait (at most ``timeout`` s) for the workers' last output."""
        self._flush.set()
        if self._thread is not None:
            self._thread.join(timeout)

    def _write(self, data: bytes) -> None:
        while data:
            data = data[os.write(self._out, data):]

    def _relay(self) -> None:
        held: list[tuple[float, bytes]] = []
        try:
            while True:
                wait = None if not held else max(0.0, held[0][0] + self.HOLD_S - time.monotonic())
                if self._flush.is_set():
                    wait = 0.0 if held else 0.1
                ready, _, _ = select.select([self._r], [], [], wait)
                if ready:
                    data = os.read(self._r, 65536)
                    if not data:
                        break
                    held.append((time.monotonic(), data))
                if self._quiet.is_set():
                    held.clear()
                    continue
                now = time.monotonic()
                while held and (self._flush.is_set() or held[0][0] + self.HOLD_S <= now):
                    self._write(held.pop(0)[1])
            if held and not self._quiet.wait(0.0 if self._flush.is_set() else self.HOLD_S):
                for _, data in held:
                    self._write(data)
        except OSError:
            pass
        finally:
            os.close(self._r)
            os.close(self._out)


def _start_resource_tracker() -> None:
    """Start multiprocessing's resource tracker (the process that the queues of Dask's worker
    processes register with) before the workers, with our stderr (so it never holds the workers'
    pipe of :class:`_WorkerStderr`) and SIGHUP ignored: it ignores SIGINT and SIGTERM itself, and
    one killed by a hang-up is restarted and prints a KeyError traceback for each queue it never
    saw (:func:`comet_sim.base.signals.hangup_ignored`)."""
    try:
        from multiprocessing import resource_tracker
    except ImportError:  # pragma: no cover - not POSIX
        return
    with signals.hangup_ignored():
        resource_tracker.ensure_running()


@contextlib.contextmanager
def _signals_held():
    """A block that a signal must not cut short (closing the cluster, the results and the summary:
    Dask's exit hook would fail loudly on a cluster left half closed); the signal is acted on
    after it, by the handler in force (:func:`_quiet_signals`)."""
    held = _quiet_signals(defer=True)
    with held:
        yield
    held.resume()


def _abandon(client, cluster, before: set) -> None:
    """After a signal while an embedded cluster started: close what was made, quietly; a cluster
    that cannot be closed (its start failed) is left to the exit (its workers stop with us)."""
    from distributed.deploy.spec import SpecCluster
    for obj in (client, cluster):
        if obj is not None:
            try:
                obj.close()
            except Exception:  # noqa: BLE001 - the signal is what is reported
                pass
    for c in list(SpecCluster._instances):
        if c not in before and getattr(c, "status", None) is not None and c.status.name != "closed":
            c.shutdown_on_close = False       # Dask's exit hook would fail on it, loudly


def connect(workers: int | None = None, scheduler: str | None = None, timeout: float = 10.0):
    """A Dask client: to ``scheduler`` (ConfigError if unreachable within ``timeout`` s) or an
    embedded LocalCluster of ``workers`` single-threaded processes. Returns (client, cluster|None).

    A signal while the embedded cluster starts is held until it has started; then it is closed
    and the signal acted on (Interrupted under the CLI). The workers' stderr is relayed
    (:class:`_WorkerStderr`), not after a signal."""
    check_workers(workers)
    timeout = check_timeout(timeout)
    from distributed import Client, LocalCluster
    if scheduler:
        check_scheduler(scheduler)
        try:
            client = _bounded_client(Client)(scheduler, timeout=f"{timeout}s")
        except Exception as e:  # noqa: BLE001 - Dask's connect and handshake: the scheduler is unusable
            # (refused, silent, closed, TLS refused, or not speaking Dask's protocol: a web server's answer
            # read as frame lengths is a MemoryError, a bad frame a ValueError or TypeError)
            msg = " ".join(str(e).split()) or type(e).__name__
            if not isinstance(e, (OSError, TimeoutError)):
                msg = f"{type(e).__name__}: {msg}"[:300]
            raise ConfigError("scheduler", f"cannot reach {scheduler} within {timeout:g} s ({msg})") from None
        return client, None
    n = workers or default_workers()
    import warnings
    global _quiet
    if _quiet.is_set():                   # a signal stopped an earlier sweep of this process
        _quiet = threading.Event()

    from distributed.deploy.spec import SpecCluster
    before = set(SpecCluster._instances)
    client = cluster = None
    relay = _WorkerStderr(_quiet)
    with _quiet_signals(defer=True) as held:
        try:
            _start_resource_tracker()
            with warnings.catch_warnings(), relay:
                # the scheduler's HTTP server (no dashboard here) moves to a free port when 8787 is busy;
                # Dask says so in a four-line UserWarning that means nothing for a sweep: silenced
                warnings.filterwarnings("ignore", message=r"(?s).*Port \d+ is already in use", category=UserWarning)
                cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None,
                                       silence_logs=logging.ERROR)
            setattr(cluster, "_comet_sim_stderr", relay)      # _close_client flushes it
            client = Client(cluster)
        except Exception:
            if held.signum is None:
                raise
            # the start failed because the signal stopped the workers: the signal is what counts
    if held.signum is not None:
        _abandon(client, cluster, before)
        held.resume()
    return client, cluster


def _close_client(client, cluster) -> None:
    """Close a client of :func:`connect` and its embedded cluster (None: an external scheduler)."""
    client.close()
    if cluster is not None:
        cluster.close()
        relay = getattr(cluster, "_comet_sim_stderr", None)
        if relay is not None:
            relay.finish()


class _Closer(threading.Thread):
    """:func:`_close_client` on a thread: an embedded cluster's workers take 0.3-0.9 s to stop,
    which then overlaps the summary's plotting. :meth:`join` re-raises what the close raised."""

    def __init__(self, client, cluster) -> None:
        super().__init__(name="comet-sim-close-cluster", daemon=True)
        self._args, self._error = (client, cluster), None

    def run(self) -> None:
        try:
            _close_client(*self._args)
        except BaseException as e:  # noqa: BLE001 - handed to join()
            self._error = e

    def join(self, timeout: float | None = None) -> None:
        super().join(timeout)
        if self._error is not None:
            raise self._error


def execute(client, kind: str, scenarios: Sequence[Mapping], sink: ResultsCSV | None = None, *,
            runner: Callable = run_scenario, progress: SweepProgress | None = None,
            retries: int = 2, workers: Sequence[str] | None = None, batch: int | None = None,
            threads: int = 1, backend: str = "cpu") -> list[dict]:
    """Submit every scenario, append each row to ``sink`` as it completes; returns the rows.

    ``batch`` > 1 (walk sweeps): each task runs ``batch`` scenarios in lock step on ``threads``
    native threads (:func:`run_scenarios_batched`); the rows are the same. A signal stops it
    quietly (:func:`_quiet_signals`): the rows done are kept, Dask's shutdown noise is dropped."""
    with _quiet_signals():
        return _execute(client, kind, scenarios, sink, runner=runner, progress=progress, retries=retries,
                        workers=workers, batch=batch, threads=threads, backend=backend)


def _execute(client, kind: str, scenarios: Sequence[Mapping], sink: ResultsCSV | None, *,
             runner: Callable, progress: SweepProgress | None, retries: int, workers: Sequence[str] | None,
             batch: int | None, threads: int, backend: str) -> list[dict]:
    from distributed import as_completed
    futs = {}
    if batch and batch > 1:         # chunks of `batch` scenarios, each one task of lock-step runs
        for j in range(0, len(scenarios), batch):
            chunk = [dict(sc) for sc in scenarios[j:j + batch]]
            rid = run_id(kind, chunk[0])
            f = client.submit(run_scenarios_batched, kind, chunk, threads, backend, key=f"comet-sim-batch-{rid}",
                              pure=False, retries=retries, workers=workers)
            futs[f] = chunk
    else:
        for sc in scenarios:
            rid = run_id(kind, sc)
            f = client.submit(runner, kind, dict(sc), key=f"comet-sim-run-{rid}", pure=False,
                              retries=retries, workers=workers)
            futs[f] = sc
    rows = []
    try:
        for f in as_completed(futs):
            sc = futs.pop(f)
            chunk = sc if isinstance(sc, list) else [sc]
            try:
                got = f.result()
                got = got if isinstance(got, list) else [got]
            except Exception as e:  # noqa: BLE001 - e.g. KilledWorker after the retries
                got = [{"run_id": run_id(kind, c), "status": "error", "error": _one_line(e),
                        "kind": kind, **{k: _cell(v) for k, v in c.items()}} for c in chunk]
            f.release()
            for row in got:
                rows.append(row)
                if sink is not None:
                    sink.append(row)
                if progress is not None:
                    progress.update(row.get("status") == "error")
    finally:
        for f in list(futs):
            f.cancel()
    return rows


@dataclass
class SweepOutcome:
    out: Path
    total: int
    skipped: int
    ran: int
    errors: int
    statuses: dict


def sweep(spec: SweepSpec | Mapping[str, Any] | str | Path, out: str | Path | None = None, **options: Any) -> SweepOutcome:
    """Run a sweep (``comet_sim.sweep``): ``spec`` a :class:`SweepSpec`, a mapping shaped like
    the sweep TOML (``{"kind": "walk", "controllers": [...], "base": {...}, "grid": {...}}``), or
    the path of a sweep TOML.

    ``options`` are those of :func:`run_sweep` (``workers``, ``scheduler``, ``batch``,
    ``threads``, ``resume``, ``overwrite``, ``quiet``...). Returns the :class:`SweepOutcome`
    (the output directory, the rows, the counts per status).
    """
    return run_sweep(spec, out, **options)


def as_spec(spec) -> SweepSpec:
    """A checked :class:`SweepSpec` from a SweepSpec, a mapping shaped like the sweep TOML, or the
    path of a sweep TOML (ConfigError naming the key; TypeError for anything else)."""
    if isinstance(spec, SweepSpec):
        return spec
    if isinstance(spec, (str, Path)):
        return load_spec(spec)
    if isinstance(spec, Mapping):
        return parse_spec(spec)
    raise TypeError(f"a sweep is a SweepSpec, a mapping or a TOML path, got {type(spec).__name__}")


def run_sweep(spec: SweepSpec | Mapping[str, Any] | str | Path, out: str | Path | None, *, workers: int | None = None, scheduler: str | None = None,
              resume: bool = False, overwrite: bool = False, quiet: bool = True, client=None,
              runner: Callable = run_scenario, timeout: float = 10.0, summary: bool = True,
              batch: int | None = None, threads: int = 1, backend: str = "cpu") -> SweepOutcome:
    """Expand, validate, connect, run and write DIR/results.csv (+ sweep.json, summary.html).

    Everything is checked (the spec, each scenario, ``workers`` (1..:func:`max_workers`),
    ``timeout`` ((0, :data:`MAX_TIMEOUT_S`] s), the scheduler address, a resumed results.csv and
    that DIR holds this sweep and no other) and the output directory claimed
    (:func:`comet_sim.output.outdir.claim_out_dir`; ``out`` None: a new
    ``runs/<timestamp>``) before anything runs. ``client``: an existing Dask
    client to use (not closed here). ``batch``: scenarios per task run in lock step
    (1 <= batch <= :data:`comet_sim.sim.batch.MAX_BATCH`; walk sweeps), ``threads`` native
    threads per task (1 <= threads <= batch). ``spec``: a :class:`SweepSpec`, a mapping shaped
    like the sweep TOML, or the path of a sweep TOML.
    """
    spec = as_spec(spec)
    check_workers(workers)
    timeout = check_timeout(timeout)
    if batch is not None:
        from comet_sim.sim.batch import check_batch
        from comet_sim.sim.warp_backend import check_backend
        check_backend(backend)
        check_batch(batch, threads, backend)
        from comet_sim.experiments.protocol import experiment
        if batch > 1 and not hasattr(experiment(spec.kind), "simulate_batch"):
            raise ConfigError("batch", f"{batch}: {spec.kind} scenarios run one at a time; allowed 1 for {spec.kind}")
    scenarios = expand(spec)
    if scheduler and client is None:
        check_scheduler(scheduler)
    doc = spec_doc(spec, scenarios)
    markers = () if resume else (RESULTS, SUMMARY, SPEC_JSON, "metrics.json")
    with claim_out_dir(out, overwrite or resume, markers=markers) as od:     # claimed before anything runs
        out = od.path
        results = out / RESULTS
        if resume and (results.is_file() or results.is_symlink()):
            check_results(results)                                # a tampered file: exit 2, before running
        elif results.is_dir() and not results.is_symlink():
            raise ConfigError("out", f"{results} is a directory; the sweep writes a file of that name")
        elif results.exists() and not results.is_file() and not results.is_symlink():     # a FIFO, a device
            raise ConfigError("out", f"{results} is not a regular file; the sweep writes a file of that name")
        if resume:
            check_same_sweep(out, doc, {run_id(spec.kind, sc) for sc in scenarios})
        own = closer = None
        with _quiet_signals():           # a signal: Dask's shutdown is quiet and not cut short by another
            if client is None:
                client, own = connect(workers, scheduler, timeout)
                own = (client, own)
            try:
                write_text_atomic(out / SPEC_JSON, json.dumps(doc, indent=2, sort_keys=True, default=str) + "\n")
                cols = list(HEAD_COLUMNS) + list(dict.fromkeys(k for sc in scenarios for k in sc))
                sink = ResultsCSV(results, cols, resume=resume)
                todo = [sc for sc in scenarios if run_id(spec.kind, sc) not in sink.done]
                skipped = len(scenarios) - len(todo)
                bar = SweepProgress(len(scenarios), skipped, enabled=not quiet)
                if summary and todo:
                    preload_summary()
                try:
                    rows = execute(client, spec.kind, todo, sink, runner=runner, progress=bar,
                                   batch=batch, threads=threads, backend=backend) if todo else []
                finally:
                    with _signals_held():
                        bar.close()
                        sink.close()
                        if own is not None:     # summary.html needs no cluster: it shuts down meanwhile
                            closer, own = _Closer(*own), None
                            closer.start()
                        if summary:
                            try:
                                write_summary(out, spec, scenarios)
                            except Exception as e:  # noqa: BLE001 - the results are what matters
                                print(f"comet-sim: warning: summary.html not written: {_one_line(e)}",
                                      file=sys.stderr)
            finally:
                with _signals_held():
                    if own is not None:
                        _close_client(*own)
                    if closer is not None:
                        closer.join()
    statuses: dict = {}
    for r in rows:
        statuses[r["status"]] = statuses.get(r["status"], 0) + 1
    return SweepOutcome(out, len(scenarios), skipped, len(rows), statuses.get("error", 0), statuses)


def spec_doc(spec: SweepSpec, scenarios: Sequence[Mapping]) -> dict:
    """The sweep as DIR/sweep.json holds it (JSON types: what the file reads back as)."""
    doc = {"kind": spec.kind, "base": spec.base, "grid": spec.grid,
           "random": {k: list(v[:2]) for k, v in spec.random.items()},
           "n_random": spec.n_random, "random_seed": spec.random_seed, "runs": len(scenarios)}
    return json.loads(json.dumps(doc, sort_keys=True, default=str))


def check_same_sweep(out: Path, doc: Mapping[str, Any], ids: set[str]) -> None:
    """Refuse (ConfigError naming ``resume``) to resume into ``out`` when it holds another sweep:
    a sweep.json that is not ``doc`` (another spec), or a results.csv with runs this sweep does
    not have (a results.csv without sweep.json is resumed only if every row is one of its runs)."""
    sj = out / SPEC_JSON
    other = f"{out} holds another sweep"
    hint = "give another --out, or --overwrite to replace it"
    if os.path.lexists(sj):
        if sj.is_symlink() or not sj.is_file():
            raise ConfigError("resume", f"{other}? its {SPEC_JSON} is not a regular file; {hint}")
        try:
            old = json.loads(sj.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, ValueError, RecursionError) as e:
            why = e.strerror if isinstance(e, OSError) else "not the JSON that comet-sim sweep writes"
            raise ConfigError("resume", f"{other}? its {SPEC_JSON} cannot be read ({why}); {hint}") from None
        if old != doc:
            where = ""
            if isinstance(old, dict):
                keys = sorted(str(k) for k in set(old) | set(doc) if old.get(k) != doc.get(k))
                where = f" (it differs in {', '.join(keys)})"
            raise ConfigError("resume", f"{other}: its {SPEC_JSON} is not this spec{where}; {hint}")
    results = out / RESULTS
    if results.is_file() and not results.is_symlink():
        _, _, done = check_results(results)
        foreign = done - ids
        if foreign:
            raise ConfigError("resume", f"{other}: {results} has {len(foreign)} run(s) that this spec does not "
                                        f"have (e.g. {sorted(foreign)[0]}); {hint}")


def rerender_summary(d: Path) -> Path:
    """summary.html of a sweep directory, from its results.csv and sweep.json (``comet-sim report DIR``)."""
    check_results(d / RESULTS)
    doc = json.loads((d / SPEC_JSON).read_text())
    spec = SweepSpec(kind=str(doc["kind"]), base=dict(doc["base"]), grid=dict(doc["grid"]),
                     random={k: tuple(v) for k, v in doc["random"].items()},
                     n_random=int(doc["n_random"]), random_seed=int(doc["random_seed"]))
    return write_summary(d, spec)

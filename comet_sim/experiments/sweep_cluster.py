"""The Dask cluster a sweep runs on: connecting, its checks, and a quiet shutdown after a signal.

:func:`connect` gives a client of an existing scheduler (``--scheduler``; :func:`check_scheduler`,
``tls://`` only with Dask's TLS settings) or of an embedded LocalCluster of single-threaded
worker processes (``--workers``, 1..:func:`max_workers`). A signal while a sweep runs on it stops
the sweep quietly: Dask's, tornado's and asyncio's loggers are silenced from then on and the worker
processes' stderr, relayed through a pipe (:class:`_WorkerStderr`), is dropped; a cluster that is
starting is started, then closed (:func:`_quiet_signals`, over
:class:`comet_sim.base.signals.Relay`). :class:`_Closer` closes a cluster on a thread while the
caller goes on (the sweep draws its summary meanwhile). Re-exported by
:mod:`comet_sim.experiments.sweep`.
"""
from __future__ import annotations

import contextlib
import logging
import os
import select
import sys
import threading
import time

import comet_sim.base.signals as signals
from comet_sim.base.config import ConfigError

__all__ = ["default_workers", "max_workers", "MAX_TIMEOUT_S", "check_workers", "check_timeout",
           "SCHEDULER_SCHEMES", "check_scheduler", "connect"]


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
        self._closing = threading.Event()     # the cluster is being closed: its shutdown noise is dropped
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

    def closing(self) -> None:
        """The sweep is done and the cluster closes: what the workers write from now on (a
        heartbeat that found the scheduler gone, with its traceback) is dropped."""
        self._closing.set()

    def _dropping(self) -> bool:
        return self._quiet.is_set() or self._closing.is_set()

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
                if self._dropping():
                    held.clear()
                    continue
                now = time.monotonic()
                while held and (self._flush.is_set() or held[0][0] + self.HOLD_S <= now):
                    self._write(held.pop(0)[1])
            if held and not self._closing.is_set() and not self._quiet.wait(0.0 if self._flush.is_set() else self.HOLD_S):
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


def require_distributed() -> None:
    """ConfigError (field ``workers``) where Dask distributed, a dependency of comet-sim that runs
    every sweep, does not import (an environment installed without it)."""
    try:
        import distributed  # noqa: F401
    except ImportError as e:
        raise ConfigError("workers", f"sweeps run on Dask distributed, which does not import here "
                                     f"({e.name or e}): pip install 'dask[distributed]>=2024.1'") from None


def connect(workers: int | None = None, scheduler: str | None = None, timeout: float = 10.0):
    """A Dask client: to ``scheduler`` (ConfigError if unreachable within ``timeout`` s) or an
    embedded LocalCluster of ``workers`` single-threaded processes. Returns (client, cluster|None).

    A signal while the embedded cluster starts is held until it has started; then it is closed
    and the signal acted on (Interrupted under the CLI). The workers' stderr is relayed
    (:class:`_WorkerStderr`), not after a signal."""
    check_workers(workers)
    timeout = check_timeout(timeout)
    require_distributed()
    from distributed import Client, LocalCluster
    if scheduler is not None:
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
    relay = getattr(cluster, "_comet_sim_stderr", None) if cluster is not None else None
    if relay is not None:
        relay.closing()
    client.close()
    if cluster is not None:
        cluster.close()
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

"""One signal guard for every loop of comet-sim, and the process-wide signal policy.

SIGINT (Ctrl-C), SIGTERM and SIGHUP are handled alike:

* inside a :class:`Guard` (every simulation loop, and every block that writes
  a run's files) a signal only raises a flag; the loop checks it once per
  control period (walk, stand) or step (gyro), finishes that period, stops
  and writes its files; a block of file writing is finished first;
* outside a guard (set up by :func:`install` for the whole command) a signal
  raises :class:`Interrupted`, a :class:`KeyboardInterrupt`, which the CLI
  turns into its exit code.

Exit codes: 130 for SIGINT and SIGHUP, 143 (128 + 15) for SIGTERM
(:func:`exit_code`). The first signal received is kept (:func:`received`).
"""
from __future__ import annotations

import contextlib
import signal
import threading

#: The signals handled, in this order.
SIGNALS = tuple(s for s in (getattr(signal, n, None) for n in ("SIGINT", "SIGTERM", "SIGHUP")) if s is not None)

_received: int | None = None        # the first signal since install() / reset()
_active: list["Guard"] = []         # guards entered in the main thread, outermost first


class Interrupted(KeyboardInterrupt):
    """Raised by a handled signal outside a guard (and at the end of a :func:`deferred` block)."""

    def __init__(self, signum: int):
        super().__init__(name(signum))
        self.signum = signum


def name(signum: int | None) -> str:
    try:
        return signal.Signals(signum).name if signum is not None else "signal"
    except (ValueError, TypeError):
        return "signal"


def exit_code(signum: int | None = None) -> int:
    """130 for SIGINT/SIGHUP, 143 for SIGTERM (``signum`` defaults to the first received)."""
    from comet_sim.base.status import EXIT_INTERRUPTED, EXIT_TERMINATED
    s = _received if signum is None else signum
    return EXIT_TERMINATED if s == signal.SIGTERM else EXIT_INTERRUPTED


def report_interruption(e: KeyboardInterrupt) -> int:
    """Print the command line's one line for a stop by a signal (``comet-sim: interrupted
    (SIGTERM)``) on stderr and return its exit code (:func:`exit_code`)."""
    import sys
    sig = getattr(e, "signum", None) or received()
    print(f"comet-sim: interrupted ({name(sig) if sig else 'SIGINT'})", file=sys.stderr)
    return exit_code(sig)


def received() -> int | None:
    """The first handled signal received since :func:`install` or :func:`reset` (None: none)."""
    return _received


def reset() -> None:
    global _received
    _received = None


def _note(signum: int) -> None:
    global _received
    if _received is None:
        _received = signum
    for g in _active:                 # every guard in force learns of it (nested ones included)
        g.hit = True
        if g.signum is None:
            g.signum = signum


def _raise(signum, frame):  # noqa: ARG001 - signal handler
    _note(signum)
    if _active:                       # a guard is in force (its handler was replaced meanwhile)
        return
    raise Interrupted(signum)


def _in_main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


def _set_handlers(handler) -> dict:
    """Install ``handler`` for every one of :data:`SIGNALS` (main thread only; else none);
    returns the handlers replaced, for :func:`_restore_handlers`. A signal the process was
    started with ignored stays ignored (``nohup comet-sim ...``: a hang-up does not stop it), as
    Python itself leaves an ignored SIGINT."""
    old: dict = {}
    if _in_main_thread():
        for s in SIGNALS:
            try:
                if signal.getsignal(s) == signal.SIG_IGN:
                    continue
                old[s] = signal.signal(s, handler)
            except (ValueError, OSError):
                pass
    return old


def interruption(exc: BaseException | None) -> KeyboardInterrupt | None:
    """The :class:`KeyboardInterrupt` (an :class:`Interrupted` included) that ``exc`` is or was
    raised from or during (its ``__cause__`` / ``__context__`` chain), else None: a signal that
    came during an import, say, reaches the caller wrapped in an ImportError."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return exc
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return None


def _restore_handlers(old: dict, none_is_default: bool = False) -> None:
    """Put back the handlers :func:`_set_handlers` replaced. ``none_is_default``: a handler not
    set from Python (``None``) is restored as ``SIG_DFL`` (otherwise it is left as is)."""
    for s, h in old.items():
        try:
            signal.signal(s, signal.SIG_DFL if h is None and none_is_default else h)
        except (ValueError, OSError, TypeError):
            pass


class install:
    """Context manager: SIGINT, SIGTERM and SIGHUP raise :class:`Interrupted` (the CLI's policy).

    Restores the previous handlers on exit. A no-op outside the main thread.
    """

    def __enter__(self):
        reset()
        self._old = _set_handlers(_raise)
        return self

    def __exit__(self, *exc):
        _restore_handlers(self._old)
        return False


class Guard:
    """While active, SIGINT/SIGTERM/SIGHUP only set :attr:`hit` (and :attr:`signum`).

    ``with Guard() as g: ... if g.hit: stop`` - the loop finishes its period and
    stops. ``g()`` returns ``g.hit`` (a ``stop`` callable for the gyroscope loop).
    Guards nest: a signal sets the flag of every guard in force. Outside the
    main thread (a Dask worker) the flag never fires.

    ``defer=True`` (see :func:`deferred`): when the outermost guard ends and a
    signal arrived, :class:`Interrupted` is raised then, after the block
    finished (so a block of file writing is never cut short).
    """

    def __init__(self, defer: bool = False):
        self.hit = False
        self.signum: int | None = None
        self.defer = defer
        self._old: dict = {}
        self._entered = False

    @property
    def name(self) -> str:
        """``SIGINT``, ``SIGTERM`` or ``SIGHUP`` (the first signal caught), ``signal`` before one."""
        return name(self.signum)

    def __call__(self) -> bool:
        return self.hit

    def _handler(self, signum, frame):  # noqa: ARG002
        _note(signum)

    def __enter__(self):
        if _in_main_thread():
            self._old = _set_handlers(self._handler)
            _active.append(self)
            self._entered = True
        return self

    def __exit__(self, exc_type, exc, tb):
        if not self._entered:
            return False
        _restore_handlers(self._old)
        self._old = {}
        if self in _active:
            _active.remove(self)
        self._entered = False
        if self.defer and self.hit and exc_type is None and not _active:
            raise Interrupted(self.signum)
        return False


def guard() -> Guard:
    """A loop's guard: signals set ``hit``; nothing is raised."""
    return Guard()


def deferred() -> Guard:
    """A block that must not be cut short (writing a run's files): signals wait until it ends."""
    return Guard(defer=True)


class Relay:
    """While active (main thread; a no-op elsewhere): the first SIGINT, SIGTERM or SIGHUP calls
    ``on_first()`` and is then handed to the handler in force before (the CLI's raises
    :class:`Interrupted`); later ones are noted only, so the clean-up the first one started is not
    cut short. ``defer=True``: the first one is held until :meth:`resume` instead.

    For the Dask-backed sweep (:mod:`comet_sim.experiments.sweep`), whose shutdown prints
    tracebacks unless it is silenced first and is not interrupted a second time.
    """

    def __init__(self, on_first=None, defer: bool = False) -> None:
        self.on_first = on_first
        self.defer = defer
        self.signum: int | None = None
        self._old: dict = {}

    def _handler(self, signum, frame) -> None:
        if self.on_first is not None:
            self.on_first()
        if self.signum is not None:
            return
        self.signum = signum
        if not self.defer:
            self._chain(signum, frame)

    def _chain(self, signum: int, frame) -> None:
        import os
        prev = self._old.get(signum, signal.SIG_DFL)
        if callable(prev):
            prev(signum, frame)
        elif prev != signal.SIG_IGN:         # SIG_DFL (or a handler not set from Python): its default
            signal.signal(signum, signal.SIG_DFL)
            os.kill(os.getpid(), signum)

    def resume(self) -> None:
        """The held signal, now (``defer``): the previous handler gets it (and raises)."""
        if self.signum is not None:
            self._chain(self.signum, None)

    def __enter__(self):
        self._old = _set_handlers(self._handler)
        return self

    def __exit__(self, *exc) -> None:
        _restore_handlers(self._old, none_is_default=True)     # kept: resume() hands the held signal to them


@contextlib.contextmanager
def hangup_ignored():
    """SIGHUP ignored meanwhile, so a process started here inherits it ignored (and blocked, so one
    that comes meanwhile is delivered after, not lost). A no-op outside the main thread."""
    hup = getattr(signal, "SIGHUP", None)
    if hup is None or not _in_main_thread():
        yield
        return
    signal.pthread_sigmask(signal.SIG_BLOCK, {hup})
    try:
        old = signal.signal(hup, signal.SIG_IGN)
        try:
            yield
        finally:
            signal.signal(hup, old if old is not None else signal.SIG_DFL)
    finally:
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {hup})

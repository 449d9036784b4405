"""The ``comet-sim`` command line.

Each subcommand lives in its own module listed in :data:`COMMAND_MODULES`;
a module exposes ``register(subparsers)`` which adds its parser and sets
``func`` (a callable taking the parsed namespace and returning an exit code).

Exit codes, for every subcommand (the README has the table per command):

* 0 - the run did what was asked (``comet-sim`` alone prints this help, exit 0),
* 1 - the simulated robot fell or the simulation diverged (files still written),
* 2 - bad input: a one-line message on stderr, nothing written,
* 70 - internal error (a bug): one line on stderr, the traceback in
  ``<out>/error.log`` (or on stderr with ``--debug``); nothing claims success,
* 74 - the output could not be written (disk full, I/O error, a directory in
  the way): one line on stderr; nothing claims success,
* 130 - interrupted by SIGINT (Ctrl-C) or SIGHUP, 143 - by SIGTERM: the
  current control period is finished and the files are written and closed.

A broken or full stdout (``comet-sim walk | head -0``, ``> /dev/full``) does
not change the exit code of a finished run.
"""
from __future__ import annotations

import argparse
import errno
import importlib
import os
import re
import sys
import traceback

from comet_sim.base.version import __version__

import comet_sim.base.signals as signals
from comet_sim.base.config import ConfigError
from comet_sim.base.status import (EXIT_BAD_INPUT, EXIT_FELL, EXIT_INTERNAL, EXIT_INTERRUPTED, EXIT_IO,
                                   EXIT_OK, EXIT_TERMINATED)
from comet_sim.output.outdir import IO_ERRNOS, OutputError, last_claimed, write_text_atomic

#: Subcommand modules, in the order they appear in ``--help``.
COMMAND_MODULES = (
    "comet_sim.cli.model",
    "comet_sim.cli.walk",
    "comet_sim.cli.gyro",
    "comet_sim.cli.sweep",
)

#: The exit codes (one table: :mod:`comet_sim.base.status`), re-exported for the subcommands.
__all__ = ["main", "build_parser", "EXIT_OK", "EXIT_FELL", "EXIT_BAD_INPUT", "EXIT_INTERRUPTED",
           "EXIT_INTERNAL", "EXIT_IO", "EXIT_TERMINATED"]


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors and exit code 2 (argparse's own default code); a value that
    reads as a negative number (``-inf``, ``-1e3``, ``-.5``) is taken as the option's value, so
    its own range is what refuses it (argparse alone knows only ``-1`` and ``-0.5``)."""

    def __init__(self, *a, **k):
        super().__init__(*a, **k)
        self._negative_number_matcher = re.compile(
            r"^-(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?$|^-(?:inf|infinity|nan)$", re.IGNORECASE)

    def error(self, message):  # noqa: D401 - argparse API
        self.exit(EXIT_BAD_INPUT, f"comet-sim: error: {' '.join(str(message).split())}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="comet-sim", description="comet-sim: the COMET-III hexapod and MEMS gyroscope "
                                                    "simulator (walk, compare, report, stand, identify, gyro, "
                                                    "sweep, bench)")
    parser.add_argument("--version", action="version", version=f"comet-sim {__version__}")
    parser.add_argument("--debug", action="store_true",
                        help="show the traceback of an internal error (exit 70) on stderr")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


class _SafeStream:
    """stdout that never raises: the first write/flush error is kept and later output dropped."""

    def __init__(self, stream):
        self._s = stream
        self.error: OSError | None = None

    def write(self, text):
        if self.error is None:
            try:
                return self._s.write(text)
            except (OSError, ValueError) as e:       # ValueError: a closed stream
                self.error = e if isinstance(e, OSError) else OSError(errno.EBADF, str(e))
        return len(text)

    def flush(self):
        if self.error is None:
            try:
                self._s.flush()
            except (OSError, ValueError) as e:
                self.error = e if isinstance(e, OSError) else OSError(errno.EBADF, str(e))

    def __getattr__(self, name):
        return getattr(self._s, name)


def _one_line(text: str) -> str:
    return " ".join(str(text).split())[:1200]          # an unknown key's message lists every allowed key


def _silence_fd(stream) -> None:
    """Point a failed stream's file descriptor at /dev/null (the exit-time flush then succeeds)."""
    try:
        fd = stream.fileno()
        null = os.open(os.devnull, os.O_WRONLY)
        os.dup2(null, fd)
        os.close(null)
    except (OSError, ValueError, AttributeError):
        pass


def _internal_error(e: BaseException, debug: bool) -> int:
    tb = "".join(traceback.format_exception(type(e), e, e.__traceback__))
    where = None
    d = last_claimed()
    if d is not None and d.is_dir():
        try:
            where = write_text_atomic(d / "error.log", tb)
        except OSError:
            where = None
    if debug:
        sys.stderr.write(tb)
    hint = (f"; traceback in {where}" if where is not None else "") + ("" if debug else
                                                                     "; run with --debug to see the traceback")
    print(f"comet-sim: internal error: {_one_line(f'{type(e).__name__}: {e}')}{hint}", file=sys.stderr)
    return EXIT_INTERNAL


def check_gl_env() -> None:
    """MUJOCO_GL, which ``import mujoco`` reads (and refuses with a RuntimeError, even for runs that
    never render): an unknown value is bad input (ConfigError naming it and the values MuJoCo takes
    on this system), found before anything is written."""
    import platform
    v = os.environ.get("MUJOCO_GL", "").lower().strip()
    off = ("disable", "disabled", "off", "false", "0")
    ok = off + ("enable", "enabled", "on", "true", "1", "glfw", "") + {
        "Linux": ("glx", "egl", "osmesa"), "Windows": ("wgl",), "Darwin": ("cgl",)}.get(platform.system(), ())
    if v not in ok:
        shown = ", ".join(x for x in ok if x and x not in off[1:] + ("enabled", "on", "true", "1"))
        raise ConfigError("MUJOCO_GL", f"{os.environ['MUJOCO_GL']!r} is not a rendering backend MuJoCo takes "
                                       f"here; allowed: {shown} (or unset it)")


def _run(args) -> int:
    try:
        check_gl_env()
        return int(args.func(args) or 0)
    except ConfigError as e:
        print(f"comet-sim: error: {_one_line(e)}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt as e:          # signals.Interrupted included
        return signals.report_interruption(e)
    except OutputError as e:
        print(f"comet-sim: I/O error: {_one_line(e.strerror or e)}", file=sys.stderr)
        return EXIT_IO
    except OSError as e:
        if e.errno in IO_ERRNOS and e.errno not in (errno.ENOENT, errno.EEXIST):
            where = f": {e.filename}" if e.filename else ""
            print(f"comet-sim: I/O error: {_one_line(e.strerror or e)}{where}", file=sys.stderr)
            return EXIT_IO
        return _internal_error(e, args.debug)
    except RecursionError as e:
        return _internal_error(e, args.debug)
    except Exception as e:  # noqa: BLE001 - the last resort: one line and exit 70
        stop = signals.interruption(e)
        if stop is not None:            # a signal that an import (or a library) re-raised as its own error
            return signals.report_interruption(stop)
        return _internal_error(e, args.debug)


def main(argv=None) -> int:
    """Run one command line (``argv`` without the program name; default ``sys.argv[1:]``) and
    return its exit code (:data:`comet_sim.base.status.EXIT_CODES`), bad options and ``--help``
    included (argparse's exit is caught)."""
    argv = sys.argv[1:] if argv is None else [str(a) for a in argv]
    out = _SafeStream(sys.stdout)
    old_stdout = sys.stdout
    try:
        with signals.install():         # first: a Ctrl-C while the commands' modules load is exit 130 too
            try:
                parser = build_parser()
                if not argv:
                    parser.print_help()
                    return EXIT_OK
                try:
                    args = parser.parse_args(argv)
                except SystemExit as e:     # --help, --version, or bad input (said on stderr): the code
                    return e.code if isinstance(e.code, int) else EXIT_BAD_INPUT
                sys.stdout = out
                rc = _run(args)
            except KeyboardInterrupt as e:   # a signal before the command ran, or while an error was reported
                rc = signals.report_interruption(e)
            out.flush()
    finally:
        sys.stdout = old_stdout
    if out.error is not None:
        _silence_fd(old_stdout)
        if not isinstance(out.error, BrokenPipeError):
            print(f"comet-sim: warning: stdout: {_one_line(out.error.strerror or out.error)} "
                  f"(any files of the command are written)", file=sys.stderr)
    return rc


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

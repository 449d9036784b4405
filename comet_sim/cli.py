"""The ``comet-sim`` command line.

Each subcommand lives in its own module listed in :data:`COMMAND_MODULES`;
a module exposes ``register(subparsers)`` which adds its parser and sets
``func`` (a callable taking the parsed namespace and returning an exit code).

Exit codes, for every subcommand:

* 0 - the run did what was asked,
* 1 - the simulated robot fell or the simulation diverged (files still written),
* 2 - bad input: a one-line message on stderr, nothing written,
* 130 - interrupted with Ctrl-C (files closed and written).
"""
from __future__ import annotations

import argparse
import importlib
import sys

from .config import ConfigError

#: Subcommand modules, in the order they appear in ``--help``.
COMMAND_MODULES = (
    "comet_sim.cmd_model",
    "comet_sim.cmd_walk",
    "comet_sim.cmd_gyro",
    "comet_sim.cmd_sweep",
)

EXIT_OK, EXIT_FELL, EXIT_BAD_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 130


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors and exit code 2 (argparse's own default code)."""

    def error(self, message):  # noqa: D401 - argparse API
        self.exit(EXIT_BAD_INPUT, f"comet-sim: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="comet-sim", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except ConfigError as e:
        print(f"comet-sim: error: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("comet-sim: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

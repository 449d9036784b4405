"""``python -m comet_sim`` and the ``comet-sim`` script: the command line.

:func:`entry` takes the signals (:func:`comet_sim.base.signals.install`) before it imports the
command line itself, so a Ctrl-C while Python loads it is exit 130 with one line, not a
traceback.
"""
import sys


def entry() -> int:
    """The ``comet-sim`` console script: :func:`comet_sim.cli.main` with the signals taken first."""
    from comet_sim.base import signals
    try:
        with signals.install():
            from comet_sim.cli import main
            return main()
    except KeyboardInterrupt as e:              # while the command line's modules were imported
        return signals.report_interruption(e)


if __name__ == "__main__":
    sys.exit(entry())

"""One status type for every run (walk, stand, identify, gyro, sweep rows) and the exit codes.

A run ends in one :class:`RunStatus`: ``ok``, ``fell`` (the robot fell), ``diverged``
(the simulation left its bounds or produced NaN) or ``interrupted`` (SIGINT, SIGTERM or
SIGHUP stopped it after the current period or step). It is a ``str`` enum: it compares
equal to, prints as and is written to JSON and CSV as the plain string (``"ok"``).

The process exit codes of the ``comet-sim`` commands, in one place:

====  ==============================================================
0     ok
1     the robot fell or the simulation diverged (files still written)
2     bad input (one line on stderr, nothing written)
70    internal error (a bug)
74    the output could not be written
130   interrupted by SIGINT or SIGHUP
143   interrupted by SIGTERM (128 + 15)
====  ==============================================================
"""
from __future__ import annotations

import enum

__all__ = ["RunStatus", "EXIT_CODES", "EXIT_OK", "EXIT_FELL", "EXIT_BAD_INPUT", "EXIT_INTERNAL",
           "EXIT_IO", "EXIT_INTERRUPTED", "EXIT_TERMINATED"]

EXIT_OK = 0
EXIT_FELL = 1            # fell or diverged
EXIT_BAD_INPUT = 2
EXIT_INTERNAL = 70
EXIT_IO = 74
EXIT_INTERRUPTED = 130   # SIGINT, SIGHUP
EXIT_TERMINATED = 143    # SIGTERM


class RunStatus(str, enum.Enum):
    """How a run ended; the value is the string written to metrics.json and results.csv."""

    OK = "ok"
    FELL = "fell"
    DIVERGED = "diverged"
    INTERRUPTED = "interrupted"

    # the plain string in str(), f-strings and format() on every Python version
    def __str__(self) -> str:
        return str(self.value)

    def __format__(self, spec: str) -> str:
        return format(str(self.value), spec)

    @property
    def exit_code(self) -> int:
        """0 ok, 1 fell or diverged, 130 interrupted (143 for SIGTERM: see
        :func:`comet_sim.base.signals.exit_code`, which knows the signal)."""
        return EXIT_CODES[self]

    @classmethod
    def of(cls, *, fell: bool = False, diverged: bool = False, interrupted: bool = False) -> "RunStatus":
        """The status of a run from its flags; a fall or a divergence outranks an interruption
        (the run failed before it was stopped), a divergence outranks a fall."""
        if diverged:
            return cls.DIVERGED
        if fell:
            return cls.FELL
        return cls.INTERRUPTED if interrupted else cls.OK


#: The exit code of each status.
EXIT_CODES: dict[RunStatus, int] = {RunStatus.OK: EXIT_OK, RunStatus.FELL: EXIT_FELL,
                                    RunStatus.DIVERGED: EXIT_FELL, RunStatus.INTERRUPTED: EXIT_INTERRUPTED}

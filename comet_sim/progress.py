"""A one-line progress bar on stderr, drawn only when stderr is a terminal."""
from __future__ import annotations

import sys
import time


class Progress:
    """``label [#####      ]  40% extra`` redrawn in place; silent when not a terminal.

    ``update(done, extra)`` redraws with ``done`` out of ``total``; ``close()``
    ends the line.
    """

    def __init__(self, total: int, label: str, enabled: bool = True):
        self.total, self.label = total, label
        self.enabled = enabled and sys.stderr.isatty()
        self.t0 = time.perf_counter()

    @property
    def elapsed(self) -> float:
        return time.perf_counter() - self.t0

    def update(self, done: int, extra: str = "") -> None:
        if not self.enabled:
            return
        frac = min(done / self.total, 1.0) if self.total else 1.0
        sys.stderr.write(f"\r{self.label} [{'#' * int(25 * frac):<25}] {int(100 * frac):3d}% {extra}")
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write("\n")

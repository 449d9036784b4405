"""A one-line progress bar on stderr, drawn only when stderr is a terminal."""
from __future__ import annotations

import sys
import time


def format_eta(seconds: float | None) -> str:
    """``m:ss`` (or ``h:mm:ss``) of a number of seconds; ``--:--`` when unknown."""
    if seconds is None or not seconds >= 0 or seconds == float("inf"):
        return "--:--"
    s = int(round(seconds))
    h, rem = divmod(s, 3600)
    m, s = divmod(rem, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m}:{s:02d}"


class Progress:
    """``label [#####      ]  40% ETA 0:12 extra`` redrawn in place; silent when not a terminal.

    ``update(done, extra)`` redraws with ``done`` out of ``total``; the ETA extrapolates the elapsed wall time. ``close()``
    draws the bar once more at its last count (100 % when the work finished)
    and then erases the line, so that the terminal is left as it was.
    ``stream`` and ``force`` are for tests (draw to a given stream, terminal or not).
    """

    MIN_INTERVAL_S = 0.0      # callers pace their updates (walk: every 25 ticks)

    def __init__(self, total: int, label: str, enabled: bool = True, stream=None, force: bool = False):
        self.total, self.label = total, label
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = enabled and (force or _isatty(self.stream))
        self.t0 = time.perf_counter()
        self.done = 0
        self.extra = ""
        self._last = -1.0
        self._width = 0
        self._closed = False

    @property
    def elapsed(self) -> float:
        return time.perf_counter() - self.t0

    def line(self, done: int | None = None, extra: str | None = None) -> str:
        """The text of the bar at ``done`` (default: the last count)."""
        done = self.done if done is None else done
        extra = self.extra if extra is None else extra
        frac = min(max(done / self.total, 0.0), 1.0) if self.total else 1.0
        el = self.elapsed
        if frac >= 1.0:
            tail = f"done in {format_eta(el)}"
        else:
            tail = f"ETA {format_eta(el * (1 - frac) / frac) if frac > 0 else format_eta(None)}"
        s = f"{self.label} [{'#' * int(25 * frac):<25}] {int(100 * frac):3d}% {tail}"
        return s + (f" {extra}" if extra else "")

    def _write(self, text: str) -> None:
        pad = max(self._width - len(text), 0)
        self._width = len(text)
        try:
            self.stream.write("\r" + text + " " * pad)
            self.stream.flush()
        except (OSError, ValueError):
            self.enabled = False

    def update(self, done: int, extra: str = "") -> None:
        self.done, self.extra = done, extra
        if not self.enabled or self._closed:
            return
        now = time.perf_counter()
        if now - self._last < self.MIN_INTERVAL_S and done < self.total:
            return
        self._last = now
        self._write(self.line())

    def finish(self, extra: str = "") -> None:
        """Mark the work complete (the bar reads 100 %)."""
        self.update(self.total, extra)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        if self.enabled:
            self._write(self.line())
            self._write("")                   # erase the line: the bar clears itself
            try:
                self.stream.write("\r")
                self.stream.flush()
            except (OSError, ValueError):
                pass


def _isatty(stream) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError, OSError):
        return False

"""What native code (C, C++, Rust) writes to the process's file descriptors 1 and 2."""
from __future__ import annotations

import contextlib
import os
import sys
import tempfile
from collections.abc import Iterator

__all__ = ["native_output_captured"]


@contextlib.contextmanager
def native_output_captured() -> Iterator[list[str]]:
    """File descriptors 1 and 2 (what C code prints, not only sys.stdout and sys.stderr) go to a
    temporary file while the block runs; yields a list that then holds the text written to fd 2."""
    captured: list[str] = []
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    try:
        saved = [os.dup(1), os.dup(2)]
    except OSError:                  # no such descriptors (an embedded interpreter): nothing to capture
        yield captured
        return
    with tempfile.TemporaryFile() as out, tempfile.TemporaryFile() as err:
        try:
            os.dup2(out.fileno(), 1)
            os.dup2(err.fileno(), 2)
            yield captured
        finally:
            for stream in (sys.stdout, sys.stderr):
                with contextlib.suppress(Exception):
                    stream.flush()
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            for fd in saved:
                os.close(fd)
            err.seek(0)
            captured.extend(err.read().decode("utf-8", "replace").splitlines())

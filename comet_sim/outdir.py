"""Output directories for runs: checked before anything is simulated or written."""
from __future__ import annotations

import datetime as _dt
import os
import tempfile
from pathlib import Path

from .config import ConfigError


def default_run_dir(root: str | Path = "runs") -> Path:
    """A new ``runs/<timestamp>`` path (not created)."""
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    p = Path(root) / stamp
    i = 1
    while p.exists():
        p = Path(root) / f"{stamp}-{i}"
        i += 1
    return p


def _can_write_in(d: Path) -> bool:
    """True if a directory can really be created in ``d`` (probed, then removed).

    ``os.access`` alone is not enough: it says yes to root for read-only
    mounts and pseudo file systems such as /proc.
    """
    if not os.access(d, os.W_OK | os.X_OK):
        return False
    try:
        probe = tempfile.mkdtemp(prefix=".comet-sim-probe-", dir=d)
    except OSError:
        return False
    os.rmdir(probe)
    return True


def check_out_dir(out: str | Path | None, overwrite: bool = False) -> Path:
    """Validate an output directory without creating it.

    Raises :class:`ConfigError` (field ``out``) if the directory exists and
    ``overwrite`` is false, if it is a file, or if it could not be created
    because the nearest existing parent is not a writable directory.
    """
    p = Path(out) if out is not None else default_run_dir()
    if p.exists():
        if not p.is_dir():
            raise ConfigError("out", f"{p} exists and is not a directory")
        if not overwrite and any(p.iterdir()):
            raise ConfigError("out", f"{p} already exists; pass --overwrite to reuse it")
        if not _can_write_in(p):
            raise ConfigError("out", f"{p} is not writable")
        return p
    parent = p.parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir() or not _can_write_in(parent):
        raise ConfigError("out", f"cannot create {p}: {parent} is not a writable directory")
    return p


def make_out_dir(p: Path) -> Path:
    """Create a directory checked by :func:`check_out_dir`."""
    p.mkdir(parents=True, exist_ok=True)
    return p

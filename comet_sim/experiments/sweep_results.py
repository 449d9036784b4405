"""The sweep's results file: DIR/results.csv, one flat row per run, streamed and resumable.

:class:`ResultsCSV` appends each row and flushes it (a header rewrite when a new column
appears), :func:`read_results` reads the file back (a torn last line repaired) and
:func:`check_results` refuses a tampered one before a resumed sweep runs.
"""
from __future__ import annotations

import csv
import math
import re
import errno
import io
import os
import stat
from pathlib import Path
from typing import Any, Mapping, Sequence

from comet_sim.base.config import ConfigError
from comet_sim.base.renames import column_before_units
from comet_sim.output.outdir import OutputError, io_error, write_text_atomic

RESULTS = "results.csv"
#: Columns every row has, first.
HEAD_COLUMNS = ("run_id", "status", "error", "kind")
#: How a unit is written at the end of a column name (``speed`` [m/s] -> ``speed_mps``); a unit
#: not listed is written as it is (``payload_kg``, ``duration_s``, ``stride_m``).
UNIT_SUFFIX = {"m/s": "mps", "rad/s": "rad_s", "1/s": "per_s", "1/s^2": "per_s2", "MPa": "mpa",
               "1/m^2": "per_m2"}


def unit_column(key: str, unit: str) -> str | None:
    """The results.csv column of scenario key ``key`` in ``unit``: the key with the unit's suffix
    (:data:`UNIT_SUFFIX`), or the key alone where it already ends with it (``slope_deg``); None
    for a unit that makes no name (not letters, digits and ``_``)."""
    suffix = UNIT_SUFFIX.get(unit, unit)
    if not re.fullmatch(r"[A-Za-z0-9_]+", suffix):
        return None
    return key if key.endswith(f"_{suffix}") else f"{key}_{suffix}"


def name_before_units(col: str) -> str:
    """A metric's column as results.csv named it before its key named the unit: a gyro metric's
    without its ``_nd`` (``rms_error_nd.x`` -> ``rms_error.x``;
    :func:`comet_sim.base.renames.column_before_units`); other columns as they are (the sweep's
    kinds are walk and gyro)."""
    return column_before_units(col)


# ----------------------------------------------------------------------------- results file

def _fmt(v) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v)
    return str(v)


def as_number(v) -> float | None:
    """A finite number of a parsed results row (ints and floats, not booleans), else None."""
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) else None


def parse_cell(s: str):
    """Inverse of the CSV formatting: '' -> None, True/False, ints, floats, else the text."""
    if s == "":
        return None
    if s == "True":
        return True
    if s == "False":
        return False
    try:
        return int(s)
    except ValueError:
        pass
    try:
        return float(s)
    except ValueError:
        return s


def _repair_tail(path: Path) -> None:
    """Drop a partial last line (a run killed mid-write)."""
    with open(path, "rb+") as fh:
        data = fh.read()
        if data and not data.endswith(b"\n"):
            cut = data.rfind(b"\n") + 1
            fh.truncate(cut)


def read_results(path: str | Path, parse: bool = True, keys: bool = True) -> list[dict]:
    """Rows of a results.csv (values parsed with :func:`parse_cell` unless ``parse`` is false).

    With ``keys`` (the default) each row is keyed by its scenario keys (the column ``payload_kg``
    as ``payload``, by the row's ``kind``: :func:`~comet_sim.experiments.sweep_spec.result_columns`),
    as the sweep's spec names them; a file written before the columns carried units reads the
    same. Without it, by the file's columns."""
    p = Path(path)
    if not p.is_file():
        return []
    with open(p, newline="", encoding="utf-8") as fh:
        text = fh.read()
    if text and not text.endswith("\n"):
        text = text[:text.rfind("\n") + 1]
    rows = list(csv.DictReader(io.StringIO(text)))
    if keys:
        from comet_sim.experiments.sweep_spec import KINDS, result_columns
        back = {kind: {c: k for k, c in result_columns(kind).items() if c != k} for kind in KINDS}
        rows = [{back.get(r.get("kind"), {}).get(c, c): v for c, v in r.items()} for r in rows]
    if parse:
        rows = [{k: parse_cell(v or "") for k, v in r.items()} for r in rows]
    return rows


def _open_nofollow(path: Path, append: bool):
    """Open results.csv for writing without following a symbolic link (ELOOP -> ConfigError)."""
    flags = os.O_WRONLY | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC | (os.O_APPEND if append else os.O_TRUNC)
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        st = None
    except OSError as e:
        raise io_error(e, path) from None
    if st is not None and not (stat.S_ISREG(st.st_mode) or stat.S_ISLNK(st.st_mode) or stat.S_ISDIR(st.st_mode)):
        # a FIFO would block the open forever, a device would take the rows
        raise ConfigError("out", f"{path} is not a regular file; the sweep writes a file of that name")
    try:
        fd = os.open(path, flags, 0o666)
    except OSError as e:
        if e.errno == errno.ELOOP:
            raise ConfigError("out", f"{path} is a symbolic link; refusing to write through it") from None
        if e.errno == errno.EISDIR:
            raise ConfigError("out", f"{path} is a directory; the sweep writes a file of that name") from None
        raise io_error(e, path) from None
    return open(fd, "a" if append else "w", newline="", encoding="utf-8")


def check_results(path: str | Path) -> tuple[list[str], int, set[str]]:
    """Header, row count and run ids of an existing results.csv, validated for ``--resume``.

    A file that was not written by ``comet-sim sweep`` (not a regular file, not
    UTF-8, a header without the head columns, a row with too many or too few
    cells, an empty run id) is a ConfigError (exit 2), found before anything runs.
    A partial last line (a killed sweep) is allowed: it is dropped on resume.
    """
    p = Path(path)
    bad = lambda why: ConfigError("resume", f"{p} is not a results.csv written by comet-sim sweep ({why})")
    if p.is_symlink():
        raise ConfigError("resume", f"{p} is a symbolic link; refusing to write through it")
    if not p.is_file():
        raise bad("not a regular file")
    try:
        with open(p, "rb") as fh:
            data = fh.read()
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise bad(f"not UTF-8 text at byte {e.start}") from None
    except OSError as e:
        raise ConfigError("resume", f"cannot read {p}: {e.strerror}") from None
    if text and not text.endswith("\n"):
        text = text[:text.rfind("\n") + 1]
    if not text:
        return [], 0, set()
    try:
        rd = csv.reader(io.StringIO(text))
        header = next(rd)
        rows = list(rd)
    except csv.Error as e:
        raise bad(" ".join(str(e).split())) from None
    if tuple(header[:len(HEAD_COLUMNS)]) != HEAD_COLUMNS or len(set(header)) != len(header):
        raise bad(f"header must start with {','.join(HEAD_COLUMNS)} and name each column once")
    ids = set()
    for i, r in enumerate(rows, start=2):
        if len(r) != len(header):
            raise bad(f"line {i} has {len(r)} cells, the header {len(header)}")
        if len(r[0]) != 16 or any(c not in "0123456789abcdef" for c in r[0]):
            raise bad(f"line {i}: run_id {r[0][:40]!r} is not 16 hex digits")
        ids.add(r[0])
    return header, len(rows), ids


class ResultsCSV:
    """results.csv, appended one row at a time (flushed), header once.

    A row bringing new columns (e.g. the first metric row after some error
    rows) rewrites the file once with the widened header (atomically). The
    file is never written through a symbolic link. ``columns`` maps a row's
    scenario keys to their columns, which name the keys' units
    (:func:`unit_column`); a resumed file that has a key's bare column (written
    before the units) keeps it.
    """

    def __init__(self, path: Path, fields: Sequence[str], resume: bool = False,
                 columns: Mapping[str, str] | None = None):
        self.path = Path(path)
        self.columns = dict(columns or {})
        self.n_rows = 0
        self.done: set[str] = set()
        resuming = resume and (self.path.is_file() or self.path.is_symlink())
        self.legacy: set[str] = set()      # a resumed file's columns of before the units were named
        if resuming:
            header, self.n_rows, self.done = check_results(self.path)
            self.columns = {k: c for k, c in self.columns.items() if k not in header}
            self.legacy = set(header)
        self.fields = [self.columns.get(f, f) for f in fields]
        if resuming:
            _repair_tail(self.path)
            self.fields = header + [f for f in self.fields if f not in header]
            if header and self.fields != header:
                self._rewrite()
            self._fh = _open_nofollow(self.path, append=True)
            self._header_written = bool(header)
        else:
            if self.path.is_symlink():
                self.path.unlink()                 # replace a link, never write through it
            self._fh = _open_nofollow(self.path, append=False)
            self._header_written = False
        self._writer = csv.DictWriter(self._fh, fieldnames=self.fields, restval="")

    def _rewrite(self) -> None:
        rows = read_results(self.path, parse=False, keys=False)
        text = io.StringIO(newline="")
        w = csv.DictWriter(text, fieldnames=self.fields, restval="")
        w.writeheader()
        w.writerows(rows)
        write_text_atomic(self.path, text.getvalue())

    def _old_name(self, col: str) -> str:
        """``col`` as a resumed older file names it (:func:`name_before_units`) where the file has only
        that column."""
        if not self.legacy or col in self.legacy:
            return col
        old = name_before_units(col)
        return old if old in self.legacy else col

    def append(self, row: Mapping[str, Any]) -> None:
        if self.columns:
            row = {self.columns.get(k, k): v for k, v in row.items()}
        if self.legacy:
            row = {self._old_name(k): v for k, v in row.items()}
        new = [k for k in row if k not in self.fields]
        try:
            if new:
                self.fields.extend(new)
                if self.n_rows:
                    self._fh.close()
                    self._rewrite()
                    self._fh = _open_nofollow(self.path, append=True)
                    self._header_written = True
                else:                    # a header of no rows (a resumed file): written anew, wider
                    self._header_written = False
                self._writer = csv.DictWriter(self._fh, fieldnames=self.fields, restval="")
            if not self._header_written:
                self._fh.seek(0)
                self._fh.truncate()
                self._writer.writeheader()
                self._header_written = True
            self._writer.writerow({k: _fmt(v) for k, v in row.items()})
            self._fh.flush()
        except OutputError:
            raise
        except OSError as e:
            raise io_error(e, self.path) from None
        self.n_rows += 1
        self.done.add(str(row["run_id"]))

    def close(self) -> None:
        try:
            if not self._header_written:          # no row yet (e.g. interrupted): a CSV of no rows, not 0 bytes
                self._fh.seek(0)
                self._fh.truncate()
                self._writer.writeheader()
                self._header_written = True
            self._fh.close()
        except OSError as e:
            raise io_error(e, self.path) from None

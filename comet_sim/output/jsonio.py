"""The one JSON writer of comet-sim (metrics.json, comparison.json, fit.json, bench JSON, ...).

Every JSON file the package writes goes through :func:`write_json`:

* strict JSON (RFC 8259): **a non-finite float (NaN, +inf, -inf) is written as
  ``null``** - a metric that could not be computed (an empty window, a run that
  diverged before it) reads back as ``None``; nothing else is ever ``null``
  except a value that is ``None`` already;
* NumPy scalars and arrays are written as the Python numbers and lists they hold,
  a :class:`pathlib.Path` as its string; any other type not JSON's own raises
  :class:`TypeError` (a bug, not data);
* keys sorted, two-space indent, one trailing newline: the same data give the same
  bytes (files are byte-deterministic apart from their wall-clock fields);
* atomically (:func:`comet_sim.output.outdir.write_text_atomic`: a temporary
  name, fsync, rename), so a reader never sees half a file.
"""
from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from comet_sim.output.outdir import write_text_atomic

__all__ = ["write_json", "dumps", "json_safe"]


def json_safe(v: Any) -> Any:
    """``v`` with non-finite floats replaced by None, NumPy values by Python ones, paths by strings."""
    if isinstance(v, float):                     # float, numpy.float64
        return v if math.isfinite(v) else None
    if isinstance(v, (str, int, bool)) or v is None:
        return v
    if isinstance(v, dict):
        return {k: json_safe(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [json_safe(x) for x in v]
    if isinstance(v, Path):
        return str(v)
    tolist = getattr(v, "tolist", None)          # numpy scalars (float32, int64, bool_) and arrays
    if tolist is not None and type(v).__module__ == "numpy":
        return json_safe(tolist())
    raise TypeError(f"not JSON serialisable: {type(v).__name__}")


def dumps(obj: Any, indent: int | None = 2) -> str:
    """The text :func:`write_json` writes (with its trailing newline)."""
    return json.dumps(json_safe(obj), indent=indent, sort_keys=True, allow_nan=False) + "\n"


def write_json(path: str | Path, obj: Any, indent: int | None = 2) -> Path:
    """Write ``obj`` to ``path`` as JSON, atomically, keys sorted, non-finite floats as null."""
    return write_text_atomic(path, dumps(obj, indent))

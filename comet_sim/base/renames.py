"""Keys of comet-sim's output files that were renamed to name their unit, and how an older file is read.

Every metric key names its unit by a suffix (``distance_m``, ``roll_deg``; ``_nd``: the gyroscope's
non-dimensional quantities, as eq. 2). Files written before some keys did are still read: each
reader maps an older file's key to its new name (:func:`renamed`) before it looks at it, and
:func:`column_before_units` gives the results.csv column an older sweep wrote for a metric column.
"""
from __future__ import annotations

from typing import Any, Mapping

__all__ = ["GYRO_METRIC_KEYS", "renamed", "gyro_metrics", "column_before_units"]

#: A gyroscope run's metrics.json (and gyro-compare's rows): old key -> new key ([nd], as eq. 2).
GYRO_METRIC_KEYS = {
    "rms_error": "rms_error_nd",
    "max_abs_error_window": "max_abs_error_window_nd",
    "window": "window_nd",
    "peak_input": "peak_input_nd",
    "input_total_variation": "input_total_variation_nd",
    "sliding_rms": "sliding_rms_nd",
    "theta_max_abs": "theta_max_abs_nd",
    "t_end": "t_end_nd",
}

#: new key -> old key, the metric columns of an older results.csv (``rms_error_nd.x`` was ``rms_error.x``)
_OLD_NAME = {new: old for old, new in GYRO_METRIC_KEYS.items()}


def renamed(doc: Any, table: Mapping[str, str]) -> Any:
    """``doc`` (a mapping; anything else as it is) with each old key of ``table`` under its new
    name, in order; where a file has both names, the new one's value is kept."""
    if not isinstance(doc, Mapping):
        return doc
    out: dict = {}
    for k, v in doc.items():
        new = table.get(k, k) if isinstance(k, str) else k
        if new != k and new in doc:
            continue
        out[new] = v
    return out


def gyro_metrics(m: Any) -> Any:
    """A gyroscope run's metrics.json as the current keys name it (its ``units_by_key`` too)."""
    m = renamed(m, GYRO_METRIC_KEYS)
    if isinstance(m, dict) and isinstance(m.get("units_by_key"), Mapping):
        m["units_by_key"] = renamed(m["units_by_key"], GYRO_METRIC_KEYS)
    return m


def column_before_units(col: str) -> str:
    """The results.csv column that an older sweep wrote for metric column ``col``: each dotted part
    by its name of before the units (``rms_error_nd.x`` -> ``rms_error.x``); other columns as they
    are."""
    return ".".join(_OLD_NAME.get(p, p) for p in col.split("."))

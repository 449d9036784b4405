"""The one JSON writer: strict JSON, non-finite floats as null, sorted keys, NumPy values as numbers."""
import json
import math
from pathlib import Path

import numpy as np
import pytest

from comet_sim.output.jsonio import dumps, write_json


def test_finite_data_written_as_json_dumps_sorted_would(tmp_path):
    doc = {"b": [1, 2.5, (3, 4)], "a": {"z": None, "y": True, "x": "s"}, "c": 1e-300}
    p = write_json(tmp_path / "m.json", doc)
    assert p.read_text() == json.dumps(doc, indent=2, sort_keys=True, allow_nan=False) + "\n"
    assert [f.name for f in tmp_path.iterdir()] == ["m.json"]          # no temporary left behind


def test_non_finite_floats_are_null_and_numpy_values_numbers(tmp_path):
    doc = {"nan": math.nan, "inf": [math.inf, -np.inf], "f64": np.float64(0.1), "f32": np.float32(0.5),
           "i64": np.int64(3), "b": np.bool_(True), "arr": np.array([[1.0, np.nan]]), "p": Path("a/b")}
    back = json.loads(write_json(tmp_path / "m.json", doc).read_text())
    assert back == {"nan": None, "inf": [None, None], "f64": 0.1, "f32": 0.5, "i64": 3, "b": True,
                    "arr": [[1.0, None]], "p": "a/b"}
    assert isinstance(back["i64"], int) and "NaN" not in dumps(doc) and "Infinity" not in dumps(doc)


def test_an_unknown_type_is_an_error_not_data(tmp_path):
    with pytest.raises(TypeError, match="object"):
        write_json(tmp_path / "m.json", {"x": object()})
    assert not list(tmp_path.iterdir())

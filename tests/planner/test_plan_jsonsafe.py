"""host.planner.jsonsafe.clean: the JSON-safe copy behind the experiment's report, the
tables' results and the study's stored results."""
from __future__ import annotations

import json
import math

import numpy as np

from host.planner.jsonsafe import clean


def test_numpy_values_become_python_and_non_finite_becomes_none():
    src = {1: np.float64(0.5), "a": np.array([[1, 2], [3, 4]], dtype=np.int32),
           "t": (np.int64(7), np.float32(math.nan)), "b": np.bool_(True),
           "f": [math.inf, -math.inf, 2.0], "s": "text", "n": None}
    out = clean(src)
    assert out == {"1": 0.5, "a": [[1, 2], [3, 4]], "t": [7, None], "b": True,
                   "f": [None, None, 2.0], "s": "text", "n": None}
    assert type(out["a"][0][0]) is int and type(out["t"][0]) is int and type(out["b"]) is bool
    json.dumps(out, allow_nan=False)            # raises on anything left unclean


def test_the_input_is_not_modified():
    src = {"x": [np.float64(math.nan)]}
    clean(src)
    assert math.isnan(src["x"][0])

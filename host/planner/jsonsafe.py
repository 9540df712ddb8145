"""JSON-safe copies of the planner's results (reports, tables, study results)."""
from __future__ import annotations

import math

import numpy as np


def clean(o):
    """JSON-safe copy: numpy scalars and arrays to Python, NaN/inf to None, keys to str."""
    if isinstance(o, dict):
        return {str(k): clean(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [clean(v) for v in o]
    if isinstance(o, np.ndarray):
        return clean(o.tolist())
    if isinstance(o, np.generic):
        o = o.item()
    if isinstance(o, float) and not math.isfinite(o):
        return None
    return o

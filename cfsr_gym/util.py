"""Small helpers shared by the core and its users (the planner and the training tools)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np


def jsonable(x: Any, nonfinite: Any = None) -> Any:
    """``x`` with numpy arrays and scalars turned into plain Python lists and numbers (recursively through
    dicts, lists and tuples), ready for :func:`json.dumps`; every non-finite float becomes ``nonfinite``
    (``None``, JSON's null, by default; pass ``math.nan`` to keep NaN)."""
    if isinstance(x, dict):
        return {k: jsonable(v, nonfinite) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v, nonfinite) for v in x]
    if isinstance(x, np.ndarray):
        if x.dtype.kind in "biu" or (x.dtype.kind == "f" and np.isfinite(x).all()):
            return x.tolist()
        return jsonable(x.tolist(), nonfinite)
    if isinstance(x, (np.floating, float)):
        return float(x) if math.isfinite(float(x)) else nonfinite
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


def row_norm(x: np.ndarray) -> np.ndarray:
    """Euclidean norm over the last axis: ``np.linalg.norm(x, axis=-1)``'s own sum of squares and root (the
    same bits), without its per-call argument handling (the planner's batches call it dozens of times a
    step)."""
    return np.sqrt(np.add.reduce(x * x, axis=-1))


__all__ = ["jsonable", "row_norm"]

"""Strict JSON for every file the suite writes: NaN and infinities (e.g. the mean error of a
method whose estimates are wild) become ``null``, never the ``NaN`` / ``Infinity`` tokens that
Python's json writes by default and no other JSON reader accepts."""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np

__all__ = ["strict", "dumps", "loads", "nan_for_null"]


def strict(obj: Any) -> Any:
    """``obj`` with every non-finite float replaced by None (numpy scalars and arrays become
    plain Python values)."""
    if isinstance(obj, dict):
        return {str(k): strict(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [strict(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return strict(obj.tolist())
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def dumps(obj: Any, **kwargs: Any) -> str:
    """``json.dumps`` of :func:`strict` ``(obj)``; refuses non-finite numbers left anywhere."""
    kwargs.setdefault("default", str)
    return json.dumps(strict(obj), allow_nan=False, **kwargs)


def loads(text: str, path: Any = "JSON") -> Any:
    """``json.loads``; malformed text raises an InputError naming ``path``."""
    from .errors import InputError

    try:
        return json.loads(text)
    except json.JSONDecodeError as e:
        raise InputError(path, f"not valid JSON ({e})") from None


def nan_for_null(obj: Any) -> Any:
    """The inverse of :func:`strict` for numbers: every None becomes NaN (in dicts and
    lists)."""
    if isinstance(obj, dict):
        return {k: nan_for_null(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [nan_for_null(v) for v in obj]
    return float("nan") if obj is None else obj

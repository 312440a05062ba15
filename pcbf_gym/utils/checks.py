"""Argument checks shared by the configuration dataclasses (errors name the argument)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["finite_vec3", "positive_finite"]


def positive_finite(name: str, value: Any) -> float:
    """``float(value)`` if it is a finite real number > 0.

    Raises:
        ValueError: Naming ``name`` otherwise (booleans are rejected too).
    """
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ValueError(f"{name} must be a real number, got {value!r}")
    if not math.isfinite(value) or value <= 0:
        raise ValueError(f"{name} must be finite and > 0, got {value!r}")
    return float(value)


def finite_vec3(name: str, value: Any, unit: str = "m") -> tuple[float, float, float]:
    """``value`` as a tuple of 3 finite floats.

    Raises:
        ValueError: Naming ``name`` (and ``unit``) if it is not 3 finite numbers.
    """
    try:
        v = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        v = np.full(0, np.nan)
    if v.shape != (3,) or not np.isfinite(v).all():
        raise ValueError(f"{name} must be 3 finite coordinates in {unit}, got {value!r}")
    return (float(v[0]), float(v[1]), float(v[2]))

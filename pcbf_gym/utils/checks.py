"""Argument checks shared by the configuration dataclasses (errors name the argument)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["positive_finite"]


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

"""Mariner's result types, status codes and error helpers (no Warp, no kernels).

The facade (:mod:`pcbf_gym.planning.mariner`) and the Warp runtime
(:mod:`pcbf_gym.planning.mariner_warp`) both build these results, so they live below
both: the runtime imports this module, never the facade.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "STATUS_NONFINITE_POINT",
    "STATUS_NONFINITE_TARGET",
    "STATUS_NO_VALID_NEEDLE",
    "STATUS_OK",
    "MarinerBatchResult",
    "MarinerResult",
    "raise_nonfinite",
    "raise_on_bad_status",
]

#: Status codes per environment (``MarinerBatchResult.status``).
STATUS_OK = 0
STATUS_NO_VALID_NEEDLE = 1
STATUS_NONFINITE_POINT = 2
STATUS_NONFINITE_TARGET = 3


@dataclass(frozen=True)
class MarinerResult:
    """Mariner on one cloud (float64 numpy arrays, body frame).

    Attributes:
        subgoal_b: ``(3,)`` tip of the chosen needle (m), or None if no needle is valid.
        index: Chosen needle, ``-1`` if none is valid.
        valid_any: Whether a needle was chosen (some needle has ``s >= s_min``).
        scales: ``(n,)`` needle scales ``s_i`` in ``(0, s_max]``.
        tips_b: ``(n, 3)`` needle tips ``2 a_n s_i (cos, sin, 0)`` (m).
        valid: ``(n,)`` bool, ``s_i >= s_min``.
        angles: ``(n,)`` needle yaws (rad), read-only, shared by all results.
    """

    subgoal_b: NDArray[np.float64] | None
    index: int
    valid_any: bool
    scales: NDArray[np.float64]
    tips_b: NDArray[np.float64]
    valid: NDArray[np.bool_]
    angles: NDArray[np.float64]


@dataclass(frozen=True)
class MarinerBatchResult:
    """Mariner on ``B`` masked clouds.

    Arrays are numpy, torch or Warp, matching the input. On the Warp backend they are
    float32 views of buffers that the next call of the same size overwrites: copy what
    you keep. The numpy backend returns float64.

    Attributes:
        subgoal_b: ``(B, 3)`` chosen tip; NaN rows where no needle was chosen.
        index: ``(B,)`` chosen needle, ``-1`` where none.
        valid_any: ``(B,)`` bool, ``index >= 0``.
        scales: ``(B, n)`` needle scales.
        tips_b: ``(B, n, 3)`` (Warp: ``(B, n)`` of ``wp.vec3``) needle tips.
        valid: ``(B, n)`` bool, ``scales >= s_min``.
        angles: ``(n,)`` needle yaws (rad, numpy).
        status: ``(B,)`` 0 ok, 1 no valid needle, 2 non-finite valid point, 3 non-finite
            target (2 and 3 only when not validated, i.e. device input by default).
    """

    subgoal_b: Any
    index: Any
    valid_any: Any
    scales: Any
    tips_b: Any
    valid: Any
    angles: Any
    status: Any


def raise_nonfinite(points_b: NDArray[Any]) -> None:
    """Raise ``ValueError`` naming the non-finite rows of an ``(N, 3)`` cloud, if any."""
    bad = np.flatnonzero(~np.isfinite(points_b).all(axis=1))
    if bad.size:
        raise ValueError(f"points_b has NaN or inf coordinates in rows {bad[:10].tolist()}")


def raise_on_bad_status(status: NDArray[np.integer]) -> None:
    """Raise ``ValueError`` naming the envs with non-finite valid points or targets.

    Args:
        status: ``(B,)`` status codes (host numpy).
    """
    bad = np.flatnonzero(status == STATUS_NONFINITE_POINT)
    if bad.size:
        raise ValueError(f"points_b has NaN or inf valid points in envs {bad[:10].tolist()}")
    bad = np.flatnonzero(status == STATUS_NONFINITE_TARGET)
    if bad.size:
        raise ValueError(f"target_b has NaN or inf entries in envs {bad[:10].tolist()}")

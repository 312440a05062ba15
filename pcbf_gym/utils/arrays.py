"""Array interop: numpy views or copies of numpy arrays and torch tensors on any device."""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["host_array", "is_tensor"]


def is_tensor(x: Any) -> bool:
    """Whether ``x`` is a torch tensor, recognised by its module (torch is not imported)."""
    return type(x).__module__.startswith("torch")


def host_array(x: Any, dtype: Any = None) -> np.ndarray:
    """``x`` as a numpy array: a view of a CPU torch tensor, a copy of a CUDA one.

    torch is not imported here: a tensor is recognised by its module, so numpy-only
    callers need no torch.

    Args:
        x: A numpy array, a torch tensor or anything ``np.asarray`` takes.
        dtype: Optional dtype of the result (None: keep).
    """
    if is_tensor(x):
        x = x.detach().cpu().numpy()
    return np.asarray(x, dtype=dtype)

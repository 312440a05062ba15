"""Masked row gathers on the device: ``dst[i] = src[rows[i]]`` where ``mask[i]``, in place.

A device-side reset copies the next episode's world into the envs that end, every step
and without reading the mask on the host. ``torch.where(mask, src[rows], dst)`` does that
by gathering and rewriting every row of the batch, every step: for the packed motion
plans (60 float64 per obstacle slot) that is most of a dynamic step's memory traffic,
when a step resets about one env in a hundred. One Warp launch instead writes only the
rows that the mask picks (a thread per row reads the mask; only those picked copy).

Rows are moved as raw 4- or 8-byte words, so any dtype of those sizes copies bit for bit.
"""

from __future__ import annotations

import math
from typing import Any

import torch
import warp as wp

from pcbf_gym.cbf.warp_interop import torch_stream
from pcbf_gym.utils.checks import require
from pcbf_gym.utils.warp_init import forward_only

forward_only(__name__)  # no kernel here is differentiated (see MODULE_OPTIONS)

__all__ = ["copy_rows_where"]

#: The word each element size is moved as.
_WORDS = {8: torch.int64, 4: torch.int32}


@wp.kernel
def _copy_rows_where_kernel(
    mask: wp.array(dtype=wp.bool),
    rows: wp.array(dtype=wp.int64),
    src: wp.array2d(dtype=Any),
    dst: wp.array2d(dtype=Any),
):
    i = wp.tid()
    if mask[i]:
        r = rows[i]
        for j in range(dst.shape[1]):
            dst[i, j] = src[r, j]


for _word in (wp.int64, wp.int32):
    wp.overload(_copy_rows_where_kernel, {"src": wp.array2d(dtype=_word),
                                          "dst": wp.array2d(dtype=_word)})  # fmt: skip


def _words(t: torch.Tensor, name: str) -> torch.Tensor:
    """``t`` as a ``(rows, words)`` view of raw words (no copy)."""
    require(t.is_contiguous(), name, "a non-contiguous tensor", "a contiguous tensor")
    word = _WORDS.get(t.element_size())
    require(word is not None, f"{name}.dtype", t.dtype, "a dtype of 4 or 8 bytes")
    return t.view(t.shape[0], math.prod(t.shape[1:])).view(word)


def copy_rows_where(mask: torch.Tensor, rows: torch.Tensor,
                    pairs: list[tuple[torch.Tensor, torch.Tensor]]) -> None:  # fmt: skip
    """For each ``(dst, src)``: ``dst[i] = src[rows[i]]`` where ``mask[i]``, in place.

    Queued on torch's current stream (a CUDA graph capture records it); nothing is read
    back to the host.

    Args:
        mask: ``(N,)`` bool, the rows of ``dst`` to overwrite.
        rows: ``(N,)`` int64 row of ``src`` for each row of ``dst``, each in ``[0, M)``
            where ``mask`` (rows are not range-checked: that would read them on the host).
        pairs: ``dst`` ``(N, ...)`` and ``src`` ``(M, ...)`` contiguous tensors of one
            dtype (4 or 8 bytes) and the same trailing shape, on ``mask``'s device.

    Raises:
        ValueError: On a mask or rows of the wrong dtype or length, or a pair whose
            dtypes, trailing shapes or devices differ.
    """
    n = mask.shape[0] if mask.dim() == 1 else -1
    require(mask.dtype == torch.bool and n >= 0, "mask", f"{mask.dtype} {tuple(mask.shape)}",
            "a (N,) bool tensor")  # fmt: skip
    require(rows.dtype == torch.int64 and tuple(rows.shape) == (n,), "rows",
            f"{rows.dtype} {tuple(rows.shape)}", f"a ({n},) int64 tensor")  # fmt: skip
    require(rows.device == mask.device, "rows.device", rows.device, f"{mask.device}, as mask")
    words = [_checked_pair(dst, src, n, mask.device) for dst, src in pairs]  # all, first
    device, stream = wp.device_from_torch(mask.device), torch_stream(mask.device)
    wmask, wrows = wp.from_torch(mask.contiguous()), wp.from_torch(rows.contiguous())
    for d, s in words:
        if n and d.shape[1]:
            wp.launch(_copy_rows_where_kernel, dim=n,
                      inputs=[wmask, wrows, wp.from_torch(s)], outputs=[wp.from_torch(d)],
                      device=device, stream=stream)  # fmt: skip


def _checked_pair(dst: torch.Tensor, src: torch.Tensor, n: int,
                  device: torch.device) -> tuple[torch.Tensor, torch.Tensor]:  # fmt: skip
    """``(dst, src)`` as word views, after checking them against each other and the mask."""
    require(dst.shape[0] == n, "dst", tuple(dst.shape), f"{n} rows, as mask")
    require(src.dtype == dst.dtype and src.shape[1:] == dst.shape[1:], "src",
            f"{src.dtype} {tuple(src.shape)}",
            f"{dst.dtype} rows of shape {tuple(dst.shape[1:])}, as dst")  # fmt: skip
    require(src.device == dst.device == device, "src.device", src.device,
            f"{device}, as mask and dst")  # fmt: skip
    return _words(dst, "dst"), _words(src, "src")

"""Masked row gathers on the device: ``dst[i] = src[rows[i]]`` where ``mask[i]``, in place.

A device-side reset copies the next episode's world into the envs that end, every step
and without reading the mask on the host. ``torch.where(mask, src[rows], dst)`` does that
by gathering and rewriting every row of the batch, every step: for the packed motion
plans (60 float64 per obstacle slot) that is most of a dynamic step's memory traffic,
when a step resets about one env in a hundred. One Warp launch instead writes only the
rows that the mask picks, replayed from launches recorded once (:class:`MaskedRowCopy`):
:data:`LANES` threads per row read the mask, and those of a picked row copy every
:data:`LANES`-th word of it. One thread per row made the launch as long as one thread's
serial copy of a whole row (thousands of words for a world's packed plans). One launch
moves up to :data:`PAIRS` tensors (a moving world's reset is seven): in a captured step
each launch is a graph node, and a node costs more than these copies' work.

Rows are moved as raw 4-byte words, so any dtype of 4 or 8 bytes copies bit for bit.
"""

from __future__ import annotations

import math

import torch
import warp as wp

from pcbf_gym.cbf.warp_interop import torch_stream
from pcbf_gym.utils.checks import require
from pcbf_gym.utils.warp_init import forward_only

forward_only(__name__)  # no kernel here is differentiated (see MODULE_OPTIONS)

__all__ = ["LANES", "PAIRS", "MaskedRowCopy"]

#: Element sizes (bytes) that move as whole 4-byte words.
_SIZES = (4, 8)
#: Threads per row: a picked row's words are split among them.
LANES = 32
#: ``(dst, src)`` pairs per launch (more take more launches).
PAIRS = 8


@wp.struct
class _Pairs:
    """Up to :data:`PAIRS` ``(dst, src)`` word arrays; an unset pair has no columns."""

    d0: wp.array2d(dtype=wp.int32)
    s0: wp.array2d(dtype=wp.int32)
    d1: wp.array2d(dtype=wp.int32)
    s1: wp.array2d(dtype=wp.int32)
    d2: wp.array2d(dtype=wp.int32)
    s2: wp.array2d(dtype=wp.int32)
    d3: wp.array2d(dtype=wp.int32)
    s3: wp.array2d(dtype=wp.int32)
    d4: wp.array2d(dtype=wp.int32)
    s4: wp.array2d(dtype=wp.int32)
    d5: wp.array2d(dtype=wp.int32)
    s5: wp.array2d(dtype=wp.int32)
    d6: wp.array2d(dtype=wp.int32)
    s6: wp.array2d(dtype=wp.int32)
    d7: wp.array2d(dtype=wp.int32)
    s7: wp.array2d(dtype=wp.int32)


@wp.func
def _copy_row(i: int, r: int, lane: int, dst: wp.array2d(dtype=wp.int32),
              src: wp.array2d(dtype=wp.int32)):  # fmt: skip
    for j in range(lane, dst.shape[1], wp.static(LANES)):
        dst[i, j] = src[r, j]


@wp.kernel
def _copy_rows_where_kernel(
    mask: wp.array(dtype=wp.bool),
    rows: wp.array(dtype=wp.int64),
    p: _Pairs,
):
    i, lane = wp.tid()
    if mask[i]:
        r = int(rows[i])
        _copy_row(i, r, lane, p.d0, p.s0)
        _copy_row(i, r, lane, p.d1, p.s1)
        _copy_row(i, r, lane, p.d2, p.s2)
        _copy_row(i, r, lane, p.d3, p.s3)
        _copy_row(i, r, lane, p.d4, p.s4)
        _copy_row(i, r, lane, p.d5, p.s5)
        _copy_row(i, r, lane, p.d6, p.s6)
        _copy_row(i, r, lane, p.d7, p.s7)


def _packed(words: list[tuple[torch.Tensor, torch.Tensor]]) -> _Pairs:
    """At most :data:`PAIRS` word views as the kernel's struct (the rest left unset)."""
    p = _Pairs()
    for k, (d, s) in enumerate(words):
        setattr(p, f"d{k}", wp.from_torch(d))
        setattr(p, f"s{k}", wp.from_torch(s))
    return p


def _words(t: torch.Tensor, name: str) -> torch.Tensor:
    """``t`` as a ``(rows, words)`` view of raw words (no copy)."""
    require(t.is_contiguous(), name, "a non-contiguous tensor", "a contiguous tensor")
    require(t.element_size() in _SIZES, f"{name}.dtype", t.dtype, "a dtype of 4 or 8 bytes")
    return t.view(t.shape[0], math.prod(t.shape[1:])).view(torch.int32)


class MaskedRowCopy:
    """For each fixed ``(dst, src)`` pair: ``dst[i] = src[rows[i]]`` where ``mask[i]``.

    Built once per set of pairs: the launches are recorded then, reading the copy's own
    mask and rows buffers, so a call copies those two in and replays the launches on
    torch's current stream (a CUDA graph capture records them); nothing is read back to
    the host and nothing is allocated.

    Args:
        pairs: ``dst`` ``(N, ...)`` and ``src`` ``(M, ...)`` contiguous tensors of one
            dtype (4 or 8 bytes) and the same trailing shape, all on one device, with
            one ``N`` for every pair.

    Raises:
        ValueError: On no pairs, or a pair whose dtypes, trailing shapes, row counts or
            devices differ.
    """

    def __init__(self, pairs: list[tuple[torch.Tensor, torch.Tensor]]) -> None:
        require(len(pairs) > 0, "pairs", "none", "at least one (dst, src) pair")
        n, device = pairs[0][0].shape[0], pairs[0][0].device
        words = [_checked_pair(dst, src, n, device) for dst, src in pairs]  # all, first
        self.num_rows, self.device = n, device
        self._pairs = [(dst, src) for dst, src in pairs]  # the recorded launches' memory
        self._mask = torch.zeros(n, dtype=torch.bool, device=device)
        self._rows = torch.zeros(n, dtype=torch.int64, device=device)
        wmask, wrows = wp.from_torch(self._mask), wp.from_torch(self._rows)
        dev = wp.device_from_torch(device)
        filled = [(d, s) for d, s in words if d.shape[1]] if n else []  # empty: no slot
        self._launches = [
            wp.launch(_copy_rows_where_kernel, dim=(n, LANES),
                      inputs=[wmask, wrows, _packed(filled[k:k + PAIRS])], device=dev,
                      record_cmd=True)
            for k in range(0, len(filled), PAIRS)
        ]

    def copies(self, pairs: list[tuple[torch.Tensor, torch.Tensor]]) -> bool:
        """Whether ``pairs`` are this copy's tensors (same memory, shapes and dtypes)."""
        return len(pairs) == len(self._pairs) and all(
            _same(a, b) and _same(c, d)
            for (a, c), (b, d) in zip(pairs, self._pairs, strict=True)
        )

    @classmethod
    def reuse(cls, previous: MaskedRowCopy | None,
              pairs: list[tuple[torch.Tensor, torch.Tensor]]) -> MaskedRowCopy:  # fmt: skip
        """``previous`` if it copies ``pairs``, else a new copy (a tensor was reallocated)."""
        return previous if previous is not None and previous.copies(pairs) else cls(pairs)

    def __call__(self, mask: torch.Tensor, rows: torch.Tensor) -> None:
        """Copy the rows of the envs where ``mask``.

        Args:
            mask: ``(N,)`` bool.
            rows: ``(N,)`` int64, each in ``[0, M)`` where ``mask`` (not range-checked:
                that would read them on the host).

        Raises:
            ValueError: On a mask or rows of the wrong dtype, length or device.
        """
        n, per_row = self.num_rows, f"one per row of dst ({self.num_rows})"
        require(mask.dtype == torch.bool and tuple(mask.shape) == (n,), "mask",
                f"{mask.dtype} {tuple(mask.shape)}", f"a (N,) bool tensor, {per_row}")  # fmt: skip
        require(rows.dtype == torch.int64 and tuple(rows.shape) == (n,), "rows",
                f"{rows.dtype} {tuple(rows.shape)}", f"a (N,) int64 tensor, {per_row}")  # fmt: skip
        for name, t in (("mask", mask), ("rows", rows)):
            require(t.device == self.device, f"{name}.device", t.device,
                    f"{self.device}, as the pairs")  # fmt: skip
        self._mask.copy_(mask)
        self._rows.copy_(rows)
        stream = torch_stream(self.device)
        for cmd in self._launches:
            cmd.launch(stream=stream)


def _same(a: torch.Tensor, b: torch.Tensor) -> bool:
    return a.data_ptr() == b.data_ptr() and a.shape == b.shape and a.dtype == b.dtype


def _checked_pair(dst: torch.Tensor, src: torch.Tensor, n: int,
                  device: torch.device) -> tuple[torch.Tensor, torch.Tensor]:  # fmt: skip
    """``(dst, src)`` as word views, after checking them against each other and ``n``."""
    require(dst.shape[0] == n, "dst", tuple(dst.shape), f"{n} rows, as the first dst")
    require(src.dtype == dst.dtype and src.shape[1:] == dst.shape[1:], "src",
            f"{src.dtype} {tuple(src.shape)}",
            f"{dst.dtype} rows of shape {tuple(dst.shape[1:])}, as dst")  # fmt: skip
    require(src.device == dst.device == device, "src.device", src.device,
            f"{device}, as the first dst")  # fmt: skip
    return _words(dst, "dst"), _words(src, "src")

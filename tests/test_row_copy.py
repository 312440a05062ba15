"""``copy_rows_where``: the device reset's masked row gather, against ``torch.where``."""

from __future__ import annotations

import pytest
import torch

from pcbf_gym.utils.host_sync import forbid_host_sync
from pcbf_gym.vector.row_copy import copy_rows_where

SHAPES_DTYPES = [((9, 60), torch.float64), ((9,), torch.int32), ((9, 2), torch.int64),
                 ((4,), torch.float32), ((), torch.float64)]  # fmt: skip


def _reference(mask, rows, dst, src):
    m = mask.view(-1, *([1] * (dst.dim() - 1)))
    return torch.where(m, src[rows], dst)


@pytest.mark.parametrize("share", [0.0, 0.1, 1.0])
def test_matches_torch_where_for_each_dtype_and_shape(device, share):
    g = torch.Generator().manual_seed(0)
    n, m = 37, 11
    mask = (torch.rand(n, generator=g) < share).to(device)
    rows = torch.randint(0, m, (n,), generator=g).to(device)
    pairs, expected = [], []
    for shape, dtype in SHAPES_DTYPES:
        dst = (torch.randn((n, *shape), generator=g) * 100).to(dtype).to(device)
        src = (torch.randn((m, *shape), generator=g) * 100).to(dtype).to(device)
        expected.append(_reference(mask, rows, dst.clone(), src))
        pairs.append((dst, src))
    with forbid_host_sync():
        copy_rows_where(mask, rows, pairs)
    for (dst, _), want in zip(pairs, expected, strict=True):
        assert torch.equal(dst, want)


def test_copies_bits_exactly_including_nan_and_negative_zero():
    src = torch.tensor([[float("nan"), -0.0, float("inf")]], dtype=torch.float64)
    dst = torch.zeros((2, 3), dtype=torch.float64)
    copy_rows_where(torch.tensor([False, True]), torch.tensor([0, 0]), [(dst, src)])
    assert torch.equal(dst[1].view(torch.int64), src[0].view(torch.int64))
    assert torch.equal(dst[0], torch.zeros(3, dtype=torch.float64))


def test_an_empty_batch_or_row_is_a_no_op():
    copy_rows_where(torch.zeros(0, dtype=torch.bool), torch.zeros(0, dtype=torch.int64),
                    [(torch.zeros((0, 3)), torch.zeros((2, 3)))])  # fmt: skip
    dst = torch.ones((2, 0))
    copy_rows_where(torch.ones(2, dtype=torch.bool), torch.zeros(2, dtype=torch.int64),
                    [(dst, torch.zeros((1, 0)))])  # fmt: skip
    assert dst.shape == (2, 0)


@pytest.mark.parametrize(
    ("mask", "rows", "dst", "src", "match"),
    [
        (torch.ones(2), torch.zeros(2, dtype=torch.int64), torch.zeros(2, 3), torch.zeros(1, 3),
         "mask"),
        (torch.ones((2, 1), dtype=torch.bool), torch.zeros(2, dtype=torch.int64),
         torch.zeros(2, 3), torch.zeros(1, 3), "mask"),
        (torch.ones(2, dtype=torch.bool), torch.zeros(2, dtype=torch.int32), torch.zeros(2, 3),
         torch.zeros(1, 3), "rows"),
        (torch.ones(2, dtype=torch.bool), torch.zeros(3, dtype=torch.int64), torch.zeros(2, 3),
         torch.zeros(1, 3), "rows"),
        (torch.ones(2, dtype=torch.bool), torch.zeros(2, dtype=torch.int64), torch.zeros(3, 3),
         torch.zeros(1, 3), "dst"),
        (torch.ones(2, dtype=torch.bool), torch.zeros(2, dtype=torch.int64), torch.zeros(2, 3),
         torch.zeros(1, 4), "src"),
        (torch.ones(2, dtype=torch.bool), torch.zeros(2, dtype=torch.int64), torch.zeros(2, 3),
         torch.zeros((1, 3), dtype=torch.float64), "src"),
        (torch.ones(2, dtype=torch.bool), torch.zeros(2, dtype=torch.int64),
         torch.zeros(3, 2).T, torch.zeros(1, 3), "contiguous"),
        (torch.ones(2, dtype=torch.bool), torch.zeros(2, dtype=torch.int64),
         torch.zeros((2, 3), dtype=torch.int16), torch.zeros((1, 3), dtype=torch.int16),
         "4 or 8 bytes"),
    ],
)  # fmt: skip
def test_bad_input_is_named(mask, rows, dst, src, match):
    before = dst.clone()
    with pytest.raises(ValueError, match=match):
        copy_rows_where(mask, rows, [(dst, src)])
    assert torch.equal(dst, before)

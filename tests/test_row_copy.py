"""``MaskedRowCopy``: the device reset's masked row gather, against ``torch.where``."""

from __future__ import annotations

import pytest
import torch

from pcbf_gym.utils.host_sync import forbid_host_sync
from pcbf_gym.vector.row_copy import PAIRS, MaskedRowCopy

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
    copy = MaskedRowCopy(pairs)
    with forbid_host_sync():
        copy(mask, rows)
    for (dst, _), want in zip(pairs, expected, strict=True):
        assert torch.equal(dst, want)


@pytest.mark.parametrize("count", [1, PAIRS, PAIRS + 3])
def test_pairs_share_launches_up_to_the_limit_and_all_are_copied(device, count):
    g = torch.Generator().manual_seed(count)
    n, m = 5, 3
    mask = torch.tensor([True, False, True, True, False], device=device)
    rows = torch.tensor([2, 0, 0, 1, 2], device=device)
    dtypes = (torch.float64, torch.int32, torch.int64, torch.float32)
    pairs, expected = [], []
    for k in range(count):
        dtype = dtypes[k % len(dtypes)]
        dst = (torch.randn((n, 1 + k), generator=g) * 100).to(dtype).to(device)
        src = (torch.randn((m, 1 + k), generator=g) * 100).to(dtype).to(device)
        expected.append(_reference(mask, rows, dst.clone(), src))
        pairs.append((dst, src))
    pairs.append((torch.zeros((n, 0), device=device), torch.zeros((m, 0), device=device)))
    copy = MaskedRowCopy(pairs)
    assert len(copy._launches) == -(-count // PAIRS)  # empty rows take no slot
    copy(mask, rows)
    for (dst, _), want in zip(pairs[:-1], expected, strict=True):
        assert torch.equal(dst, want)


def test_copies_bits_exactly_including_nan_and_negative_zero():
    src = torch.tensor([[float("nan"), -0.0, float("inf")]], dtype=torch.float64)
    dst = torch.zeros((2, 3), dtype=torch.float64)
    MaskedRowCopy([(dst, src)])(torch.tensor([False, True]), torch.tensor([0, 0]))
    assert torch.equal(dst[1].view(torch.int64), src[0].view(torch.int64))
    assert torch.equal(dst[0], torch.zeros(3, dtype=torch.float64))


def test_an_empty_batch_or_row_is_a_no_op():
    MaskedRowCopy([(torch.zeros((0, 3)), torch.zeros((2, 3)))])(
        torch.zeros(0, dtype=torch.bool), torch.zeros(0, dtype=torch.int64))
    dst = torch.ones((2, 0))
    MaskedRowCopy([(dst, torch.zeros((1, 0)))])(
        torch.ones(2, dtype=torch.bool), torch.zeros(2, dtype=torch.int64))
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
        MaskedRowCopy([(dst, src)])(mask, rows)
    assert torch.equal(dst, before)


def test_a_recorded_copy_replays_with_new_masks_and_is_reused_until_a_tensor_moves():
    dst, src = torch.zeros((3, 2)), torch.arange(8.0).view(4, 2)
    copy = MaskedRowCopy([(dst, src)])
    copy(torch.tensor([True, False, False]), torch.tensor([3, 0, 0]))
    copy(torch.tensor([False, False, True]), torch.tensor([0, 0, 1]))
    assert torch.equal(dst, torch.tensor([[6.0, 7.0], [0.0, 0.0], [2.0, 3.0]]))
    assert MaskedRowCopy.reuse(copy, [(dst, src)]) is copy
    moved = torch.zeros((3, 2))
    fresh = MaskedRowCopy.reuse(copy, [(moved, src)])
    assert fresh is not copy and fresh.copies([(moved, src)]) and not fresh.copies([(dst, src)])
    assert MaskedRowCopy.reuse(None, [(dst, src)]).copies([(dst, src)])
    with pytest.raises(ValueError, match="pairs"):
        MaskedRowCopy([])


def test_the_pairs_must_share_their_row_count():
    with pytest.raises(ValueError, match="dst"):
        MaskedRowCopy([(torch.zeros((2, 1)), torch.zeros((1, 1))),
                       (torch.zeros((3, 1)), torch.zeros((1, 1)))])  # fmt: skip

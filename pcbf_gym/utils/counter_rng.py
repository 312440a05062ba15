"""Counter-based random integers: the same draw from ``(seed, counter)`` on any device.

A stateful generator (numpy's, torch's) gives different streams on the CPU and on a
GPU, and advancing it per env needs a host loop. A counter-based draw is a pure
function of the env's seed and a counter (its episode number, say), so N envs draw in
one vectorised call on their device, the CPU and CUDA agree bit for bit, and anyone can
recompute a draw later (e.g. which world env ``i`` played in its episode ``e``).

The mixing function is Chris Wellons' "lowbias32" integer hash (two xor-shift-multiply
rounds on 32-bit words), applied to the seed, then to the seed's hash xor a stream
constant and the counter. The arithmetic stays in 32-bit words held in int64, so the
numpy and torch statements are the same expressions: a product of two 32-bit words
may wrap in int64, and its low 32 bits, all that is kept, are right either way.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["counter_index", "hash32", "index_from_key", "seed32", "stream_key"]

_M32 = 0xFFFFFFFF
#: Separate streams of draws from one seed (xor-ed into the seed's hash).
STREAMS = {"world": 0x3C6EF372}


def hash32(x: Any) -> Any:
    """lowbias32 of ``x``: int64 array (numpy or torch) of values in ``[0, 2**32)``."""
    x = x ^ (x >> 16)
    x = (x * 0x7FEB352D) & _M32
    x = x ^ (x >> 15)
    x = (x * 0x846CA68B) & _M32
    return x ^ (x >> 16)


def seed32(seed: int) -> int:
    """A non-negative integer seed folded into 32 bits (xor of its 32-bit words)."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    s, out = int(seed), 0
    while True:
        out ^= s & _M32
        s >>= 32
        if not s:
            return out


def stream_key(seed: Any, stream: str) -> Any:
    """The per-seed half of :func:`counter_index`: ``(...)`` int64 keys of ``seed`` in ``stream``.

    A caller that draws many counters from one seed hashes it once
    (:func:`index_from_key` then costs one hash per draw).

    Raises:
        ValueError: For a ``stream`` not in :data:`STREAMS`.
    """
    if stream not in STREAMS:
        raise ValueError(f"stream must be one of {sorted(STREAMS)}, got {stream!r}")
    return hash32(hash32(seed) ^ STREAMS[stream])


def index_from_key(key: Any, counter: Any, n: int) -> Any:
    """Draw ``k`` in ``[0, n)`` from a :func:`stream_key` and a counter (see :func:`counter_index`).

    Raises:
        ValueError: For ``n`` outside ``[1, 2**31]``.
    """
    if not (isinstance(n, int) and 1 <= n <= 2**31):
        raise ValueError(f"n must be an integer in [1, 2**31], got {n!r}")
    return hash32(key ^ (counter & _M32)) % n


def counter_index(seed: Any, counter: Any, n: int, stream: str) -> Any:
    """Draw ``k`` in ``[0, n)`` for each ``(seed, counter)`` pair (int64 numpy or torch arrays).

    Args:
        seed: ``(...)`` int64 seeds in ``[0, 2**32)`` (:func:`seed32` of the env's seed).
        counter: ``(...)`` int64 counters, ``>= 0`` (e.g. episodes since the seed).
        n: How many values to draw from, ``1 <= n <= 2**31``.
        stream: A name in :data:`STREAMS` (draws of different streams are independent).

    Returns:
        ``(...)`` int64 indices (the modulo bias is below ``n / 2**32``).

    Raises:
        ValueError: For a bad ``n`` or ``stream``.
    """
    if not (isinstance(n, int) and 1 <= n <= 2**31):
        raise ValueError(f"n must be an integer in [1, 2**31], got {n!r}")
    return index_from_key(stream_key(seed, stream), counter, n)

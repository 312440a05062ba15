"""A bounded least-recently-used map: what the library keeps per key, with a size limit.

The Warp runtimes keep their device buffers per input shape in one
(:class:`pcbf_gym.cbf.warp_interop.SizeCache`), and
:func:`~pcbf_gym.worlds.paper_world` the worlds it generated (a
:class:`~pcbf_gym.worlds.World` is immutable, so one object serves every reset that
draws it).
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable, Hashable
from typing import Generic, TypeVar

__all__ = ["LRUCache"]

V = TypeVar("V")


class LRUCache(Generic[V]):
    """At most ``capacity`` values by key; the least recently used goes first.

    Args:
        capacity: Entries kept, an integer >= 1.
        on_evict: Called with no argument before an entry is evicted (e.g. to drop what
            refers to the evicted value), or None.

    Raises:
        ValueError: On a bad capacity.
    """

    def __init__(self, capacity: int, on_evict: Callable[[], None] | None = None) -> None:
        if isinstance(capacity, bool) or not isinstance(capacity, int) or capacity < 1:
            raise ValueError(f"capacity must be an integer >= 1, got {capacity!r}")
        self.capacity = capacity
        self._on_evict = on_evict
        self._entries: OrderedDict[Hashable, V] = OrderedDict()

    def __len__(self) -> int:
        return len(self._entries)

    def __contains__(self, key: Hashable) -> bool:
        return key in self._entries

    def get(self, key: Hashable, build: Callable[[], V]) -> V:
        """The value of ``key``; on a miss ``build()``'s, kept (room made first)."""
        value = self._entries.get(key)
        if value is not None:
            self._entries.move_to_end(key)
            return value
        self._make_room()
        value = self._entries[key] = build()
        return value

    def put(self, key: Hashable, value: V) -> None:
        """Keep ``value`` under ``key`` as the most recently used."""
        if key not in self._entries:
            self._make_room()
        self._entries[key] = value
        self._entries.move_to_end(key)

    def clear(self) -> None:
        """Drop every entry."""
        self._entries.clear()

    def _make_room(self) -> None:
        if len(self._entries) >= self.capacity:
            if self._on_evict is not None:
                self._on_evict()
            self._entries.popitem(last=False)

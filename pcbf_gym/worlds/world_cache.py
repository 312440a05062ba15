"""A bounded least-recently-used map of generated worlds.

:func:`~pcbf_gym.worlds.paper_world` keeps the worlds it generates here: a
:class:`~pcbf_gym.worlds.World` is immutable, so the same object can serve every reset
of every env that draws it, and a batched env that resets dozens of envs per step from
a finite set of world ids generates each one once.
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

    Raises:
        ValueError: On a bad capacity.
    """

    def __init__(self, capacity: int) -> None:
        if isinstance(capacity, bool) or not isinstance(capacity, int) or capacity < 1:
            raise ValueError(f"capacity must be an integer >= 1, got {capacity!r}")
        self.capacity = capacity
        self._entries: OrderedDict[Hashable, V] = OrderedDict()

    def __len__(self) -> int:
        return len(self._entries)

    def __contains__(self, key: Hashable) -> bool:
        return key in self._entries

    def get(self, key: Hashable, build: Callable[[], V]) -> V:
        """The value of ``key``; on a miss ``build()``'s, kept."""
        value = self._entries.get(key)
        if value is None:
            value = build()
            self.put(key, value)
        else:
            self._entries.move_to_end(key)
        return value

    def put(self, key: Hashable, value: V) -> None:
        """Keep ``value`` under ``key`` (the most recently used), evicting the oldest."""
        self._entries[key] = value
        self._entries.move_to_end(key)
        while len(self._entries) > self.capacity:
            self._entries.popitem(last=False)

    def clear(self) -> None:
        """Drop every entry."""
        self._entries.clear()

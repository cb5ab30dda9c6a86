"""A bounded cache of built world objects (assets, scenes, surroundings), least recently used out.

Building an asset (a procedural mesh, or reading a mesh file) and a scene (placing its patch,
building its ray caster) costs milliseconds to seconds, so the world keeps what it built; a
mesh folder of thousands of objects would keep all of it in memory, so the cache holds at most
`capacity` entries and forgets the least recently used. A forgotten object is built again,
identical (everything is fixed by its seed), when it is asked for again; whoever still holds it
keeps it alive meanwhile.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable, Hashable
from typing import Generic, TypeVar

from reinead.errors import check_at_least

V = TypeVar("V")

CAPACITY = 4096
"""Entries each cache of a world keeps by default: every scene of the demo's world (900 objects,
clean and patched) fits, and a long run over a large mesh folder stays within about 1 GiB above
the process's base (`reinead bench memory` measures 0.26 MiB a patched scene of the demo world)."""


class BoundedCache(Generic[V]):
    """At most `capacity` values by key; `get` builds a missing one and forgets the least recently used."""

    def __init__(self, capacity: int = CAPACITY) -> None:
        check_at_least(1, cache_capacity=capacity)
        self.capacity = capacity
        self._values: OrderedDict[Hashable, V] = OrderedDict()

    def get(self, key: Hashable, build: Callable[[], V]) -> V:
        if key in self._values:
            self._values.move_to_end(key)
            return self._values[key]
        value = build()
        self._values[key] = value
        if len(self._values) > self.capacity:
            self._values.popitem(last=False)
        return value

    def __len__(self) -> int:
        return len(self._values)

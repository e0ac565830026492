"""Items held until their release time: the in-flight messages of a delayed link."""

from __future__ import annotations

import heapq
import itertools
from typing import Generic, TypeVar


__all__ = ['ReleaseQueue']

T = TypeVar('T')


class ReleaseQueue(Generic[T]):
    """A min-heap on release time (s); items with equal times leave in the order they came.

    Not thread-safe: a node guards it with its own lock. Used by delay_node and by the
    teleoperation bench's simulated links.
    """

    def __init__(self) -> None:
        self._heap: list[tuple[float, int, T]] = []
        self._arrival = itertools.count()

    def __len__(self) -> int:
        return len(self._heap)

    def push(self, release_s: float, item: T) -> None:
        """Hold ``item`` until ``release_s``."""
        heapq.heappush(self._heap, (float(release_s), next(self._arrival), item))

    def next_release_s(self) -> float | None:
        """Return the earliest release time held, or None when empty."""
        return self._heap[0][0] if self._heap else None

    def pop_due(self, now_s: float) -> list[tuple[float, T]]:
        """Remove and return every item due at ``now_s``, in release order.

        As ``(release_s, item)`` pairs.
        """
        out = []
        while self._heap and self._heap[0][0] <= now_s:
            release_s, _, item = heapq.heappop(self._heap)
            out.append((release_s, item))
        return out

    def count_due(self, now_s: float) -> int:
        """How many items are due at ``now_s`` (nothing is removed)."""
        return sum(1 for release_s, _, _ in self._heap if release_s <= now_s)

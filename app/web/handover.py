"""The control thread's hand-over to the telemetry thread: a FIFO bounded in bytes that drops its oldest.

Each tick appends a sample that holds the tick's `Terms` buffer (~6 KB in all). A count bound would not
say what a stall costs; this one does: if the consumer stalls, the queue stops at `max_bytes` and drops
the oldest items, counting them, instead of growing until the process runs out of memory.
"""

from __future__ import annotations

import collections
import threading
from typing import Callable, Generic, TypeVar

T = TypeVar("T")


class BoundedQueue(Generic[T]):
    """Any number of producers `put`, one consumer `take_all`; `size(item)` is an item's cost in bytes."""

    def __init__(self, max_bytes: int, size: Callable[[T], int]) -> None:
        if max_bytes <= 0:
            raise ValueError(f"max_bytes must be positive, got {max_bytes}")
        self.max_bytes = max_bytes
        self._size = size
        self._items: collections.deque[T] = collections.deque()
        self._bytes = 0
        self._lock = threading.Lock()
        self.dropped = 0  # items dropped, oldest first, since start

    def __len__(self) -> int:
        return len(self._items)

    @property
    def nbytes(self) -> int:
        """The queued items' cost, bytes (never above `max_bytes` after a `put` returns)."""
        return self._bytes

    def put(self, item: T) -> None:
        """Append `item`; drop the oldest items while the queue is over its budget."""
        size = self._size
        with self._lock:
            self._items.append(item)
            self._bytes += size(item)
            while self._bytes > self.max_bytes:
                self._bytes -= size(self._items.popleft())
                self.dropped += 1

    def take_all(self) -> collections.deque[T]:
        """Everything queued, oldest first, leaving the queue empty (O(1) under the lock)."""
        with self._lock:
            items, self._items, self._bytes = self._items, collections.deque(), 0
        return items

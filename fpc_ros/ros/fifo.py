"""The hand-off from the callbacks to the processing thread, one bounded FIFO mailbox for both
``node.queue`` modes: 'all' is a FifoSlot of ``node.queue_size`` (every pair processed, oldest first,
so a bag played faster than the pipeline loses nothing: it lags instead; past ``maxlen`` waiting
pairs the oldest is dropped and counted), 'newest' is a LatestSlot, the same mailbox holding one
pair (a new pair replaces one nobody took, counted as a drop). Plain Python, thread-safe."""
from __future__ import annotations

import threading
from collections import deque
from typing import Any

from fpc_ros.errors import InputError


class FifoSlot:
    """A bounded FIFO mailbox: ``put`` appends (dropping and counting the oldest when full),
    ``take`` blocks until an item or ``close`` and returns the oldest."""

    def __init__(self, maxlen: int):
        if int(maxlen) < 1:
            raise InputError(f"parameter 'node.queue_size': must be >= 1, got {maxlen}")
        self._cond = threading.Condition()
        self._items: deque = deque()
        self.maxlen = int(maxlen)
        self._closed = False
        self.put_count = 0
        self.dropped = 0
        self.taken = 0

    def put(self, item: Any) -> bool:
        """Append ``item``; True when the queue was full and its oldest item was dropped."""
        with self._cond:
            dropped = len(self._items) >= self.maxlen
            if dropped:
                self._items.popleft()
                self.dropped += 1
            self._items.append(item)
            self.put_count += 1
            self._cond.notify()
            return dropped

    def take(self, timeout_s: float | None = None) -> Any | None:
        """The oldest item, or None on timeout or after close."""
        with self._cond:
            if not self._cond.wait_for(lambda: self._items or self._closed, timeout=timeout_s):
                return None
            if not self._items:
                return None
            self.taken += 1
            return self._items.popleft()

    @property
    def full(self) -> bool:
        return len(self._items) >= self.maxlen

    def __len__(self) -> int:
        return len(self._items)

    def clear(self) -> bool:
        """Throw away every waiting item (each counted as dropped); True if there was any."""
        with self._cond:
            n = len(self._items)
            self.dropped += n
            self._items.clear()
            return n > 0

    def close(self) -> None:
        """Wake every ``take`` and make later ones return None once the queue is empty."""
        with self._cond:
            self._closed = True
            self._cond.notify_all()


class LatestSlot(FifoSlot):
    """A one-item mailbox: ``put`` overwrites (counting a drop), ``take`` blocks until an item or
    ``close`` and returns the newest."""

    def __init__(self):
        super().__init__(1)

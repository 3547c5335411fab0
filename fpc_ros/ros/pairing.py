"""Stereo pairing by stamp. Plain Python (no rclpy) so it is tested without DDS.

Pairing: a left and a right message pair when their stamps differ by at most ``tolerance_ns``
(0: exact, what a hardware-synchronised stereo driver or a bag gives). Messages wait in a bounded
buffer per side; when a pair forms, older waiting messages can no longer pair (streams arrive in
stamp order) and are counted as unpaired, as is the oldest message pushed out of a full buffer.

Stream discontinuities: each side's stamps must increase. A message whose stamp equals the last one
seen on its side is a duplicate: dropped and counted, nothing else changes. A stamp older than the
last one on its side (by more than ``tolerance_ns``: a restarted driver, a looped bag) or newer by
more than ``max_gap_ns`` (a jump forward; 0 disables the check) starts a new *epoch*: everything
waiting is dropped (counted unpaired), the stamps are forgotten and ``resets`` counts one. Every
pair carries the epoch it was formed in, so the consumer resets its odometry exactly once per
discontinuity (``take_reset`` gives the reason of the latest one, once).

The hand-off of pairs to the processing thread is fifo.py's (LatestSlot, FifoSlot).
"""
from __future__ import annotations

import threading
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Any

from fpc_ros.errors import InputError

SIDES = ("left", "right")


@dataclass
class PairingCounters:
    """What happened to every message pushed into a StereoPairer."""

    received: dict = field(default_factory=lambda: {"left": 0, "right": 0})
    paired: int = 0
    unpaired: dict = field(default_factory=lambda: {"left": 0, "right": 0})
    duplicates: dict = field(default_factory=lambda: {"left": 0, "right": 0})
    resets: int = 0


class StereoPairer:
    """Pairs left and right items by stamp (ns) within ``tolerance_ns``; at most ``max_pending``
    items wait per side; a stamp jump backwards, or forwards by more than ``max_gap_ns`` (> 0),
    starts a new epoch (see the module docstring). Thread-safe."""

    def __init__(self, tolerance_ns: int = 0, max_pending: int = 10, max_gap_ns: int = 0):
        if int(tolerance_ns) < 0:
            raise InputError(f"pairing tolerance: must be >= 0 ns, got {tolerance_ns}")
        if int(max_pending) < 1:
            raise InputError(f"pairing buffer: must hold >= 1 message per side, got {max_pending}")
        if int(max_gap_ns) < 0:
            raise InputError(f"pairing max gap: must be >= 0 ns (0: no check), got {max_gap_ns}")
        self.tolerance_ns = int(tolerance_ns)
        self.max_pending = int(max_pending)
        self.max_gap_ns = int(max_gap_ns)
        self.counters = PairingCounters()
        self.epoch = 0
        self._pending = {s: OrderedDict() for s in SIDES}
        self._last_seen: dict = {s: None for s in SIDES}
        self._reset_reason: str | None = None
        self._lock = threading.Lock()

    def pending(self, side: str) -> int:
        """How many items wait on ``side``."""
        return len(self._pending[side])

    def clear(self) -> None:
        """Forget waiting items (counted as unpaired) and the stamps seen (no epoch change)."""
        with self._lock:
            self._forget()

    def _forget(self) -> None:
        for s in SIDES:
            self.counters.unpaired[s] += len(self._pending[s])
            self._pending[s].clear()
            self._last_seen[s] = None

    def take_reset(self) -> str | None:
        """The reason of the latest epoch change not taken yet (one line), else None."""
        with self._lock:
            why, self._reset_reason = self._reset_reason, None
            return why

    def _discontinuity(self, side: str, stamp_ns: int) -> str | None:
        last = self._last_seen[side]
        if last is None:
            return None
        if stamp_ns < last - self.tolerance_ns:
            return f"{side} stamp went back {(last - stamp_ns) / 1e9:.3f} s ({last} -> {stamp_ns} ns): stream restarted"
        if self.max_gap_ns > 0 and stamp_ns - last > self.max_gap_ns:
            return (f"{side} stamp jumped forward {(stamp_ns - last) / 1e9:.3f} s ({last} -> {stamp_ns} ns), "
                    f"more than the {self.max_gap_ns / 1e9:g} s gap allowed")
        return None

    def push(self, side: str, stamp_ns: int, item: Any) -> tuple[int, Any, Any, int] | None:
        """Add one item; returns (left stamp ns, left item, right item, epoch) when it completes a pair."""
        if side not in SIDES:
            raise InputError(f"pairing side: '{side}' is not 'left' or 'right'")
        stamp_ns = int(stamp_ns)
        other = "right" if side == "left" else "left"
        c = self.counters
        with self._lock:
            c.received[side] += 1
            if stamp_ns == self._last_seen[side]:
                c.duplicates[side] += 1
                return None
            why = self._discontinuity(side, stamp_ns)
            if why is not None:
                self._forget()
                self.epoch += 1
                c.resets += 1
                self._reset_reason = why
            if self._last_seen[side] is None or stamp_ns > self._last_seen[side]:
                self._last_seen[side] = stamp_ns
            best = None
            for s in self._pending[other]:
                d = abs(s - stamp_ns)
                if d <= self.tolerance_ns and (best is None or d < abs(best - stamp_ns)):
                    best = s
            if best is None:
                mine = self._pending[side]
                if stamp_ns in mine:  # an out-of-order repeat within the tolerance window
                    c.duplicates[side] += 1
                    return None
                mine[stamp_ns] = item
                if len(mine) > 1 and next(reversed(mine)) != max(mine):  # keep stamp order
                    self._pending[side] = OrderedDict(sorted(mine.items()))
                while len(self._pending[side]) > self.max_pending:
                    self._pending[side].popitem(last=False)
                    c.unpaired[side] += 1
                return None
            other_item = self._pending[other].pop(best)
            self._discard_older(side, stamp_ns)
            self._discard_older(other, best)
            c.paired += 1
            left_ns = stamp_ns if side == "left" else best
            if side == "left":
                return left_ns, item, other_item, self.epoch
            return left_ns, other_item, item, self.epoch

    def _discard_older(self, side: str, stamp_ns: int) -> None:
        q = self._pending[side]
        for s in [s for s in q if s < stamp_ns]:
            del q[s]
            self.counters.unpaired[side] += 1

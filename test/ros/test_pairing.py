"""Stereo pairing by stamp and the latest-pair slot (no DDS)."""
import threading

import pytest

from fpc_ros.errors import InputError
from fpc_ros.ros.fifo import LatestSlot
from fpc_ros.ros.pairing import StereoPairer
from fpc_ros.ros.stats import RateMeter, WindowStats


def test_exact_pairing_in_either_order():
    p = StereoPairer()
    assert p.push("left", 100, "L1") is None
    assert p.push("right", 100, "R1") == (100, "L1", "R1", 0)
    assert p.push("right", 200, "R2") is None
    assert p.push("left", 200, "L2") == (200, "L2", "R2", 0)
    c = p.counters
    assert c.paired == 2 and c.unpaired == {"left": 0, "right": 0}
    assert p.pending("left") == p.pending("right") == 0


def test_exact_pairing_refuses_near_stamps_and_counts_them():
    p = StereoPairer(tolerance_ns=0)
    p.push("left", 100, "L1")
    assert p.push("right", 101, "R1") is None
    assert p.push("left", 200, "L2") is None
    assert p.push("right", 200, "R2") == (200, "L2", "R2", 0)
    # L1 and R1 can never pair now: counted, not kept
    assert p.counters.unpaired == {"left": 1, "right": 1}
    assert p.pending("left") == p.pending("right") == 0


def test_tolerance_pairs_the_closest():
    p = StereoPairer(tolerance_ns=5)
    p.push("right", 96, "Ra")
    p.push("right", 103, "Rb")
    assert p.push("left", 101, "L") == (101, "L", "Rb", 0)
    assert p.counters.unpaired["right"] == 1  # Ra is older than the pair: dropped


def test_lost_frames_on_one_side():
    p = StereoPairer()
    pairs = []
    for k in range(10):
        pl = p.push("left", k, f"L{k}")
        pr = None if k % 3 == 0 else p.push("right", k, f"R{k}")
        pairs += [x for x in (pl, pr) if x is not None]
    assert [s for s, _, _, _ in pairs] == [1, 2, 4, 5, 7, 8]
    assert p.counters.unpaired["left"] == 3 and p.counters.paired == 6


def test_buffer_is_bounded():
    p = StereoPairer(max_pending=4)
    for k in range(100):
        p.push("left", k, k)
    assert p.pending("left") == 4
    assert p.counters.unpaired["left"] == 96
    assert p.push("right", 99, "R") == (99, 99, "R", 0)


def test_duplicates_are_dropped_and_counted_never_a_reset():
    p = StereoPairer()
    assert p.push("left", 10, "a") is None
    assert p.push("right", 10, "b") == (10, "a", "b", 0)
    # the same pair sent again: both halves dropped, no second pair, no new epoch
    assert p.push("left", 10, "a2") is None
    assert p.push("right", 10, "b2") is None
    assert p.counters.duplicates == {"left": 1, "right": 1}
    assert p.counters.resets == 0 and p.epoch == 0 and p.take_reset() is None
    p.push("left", 20, "x")
    p.push("left", 20, "y")  # a repeat while waiting: the first one stays
    assert p.counters.duplicates["left"] == 2
    assert p.push("right", 20, "r") == (20, "x", "r", 0)


def test_out_of_order_within_tolerance_still_pairs():
    p = StereoPairer(tolerance_ns=20)
    p.push("left", 40, "L40")
    p.push("left", 30, "L30")
    assert p.push("right", 30, "R30") == (30, "L30", "R30", 0)
    assert p.push("right", 40, "R40") == (40, "L40", "R40", 0)
    assert p.counters.resets == 0


def _loop(p, stamps, loops):
    pairs = []
    for _ in range(loops):
        for k in stamps:
            for side in ("left", "right"):
                r = p.push(side, k, f"{side[0]}{k}")
                if r is not None:
                    pairs.append(r)
    return pairs


def test_stream_restart_starts_a_new_epoch_once_per_loop():
    p = StereoPairer()
    stamps = [1_000_000_000 + k * 100_000_000 for k in range(36)]
    pairs = _loop(p, stamps, 4)
    assert len(pairs) == 4 * 36
    assert [e for _, _, _, e in pairs] == [k // 36 for k in range(4 * 36)]
    assert p.counters.resets == 3 and p.epoch == 3
    assert p.counters.unpaired == {"left": 0, "right": 0}
    why = p.take_reset()
    assert why.startswith("left stamp went back 3.500 s (4500000000 -> 1000000000 ns): stream restarted")
    assert p.take_reset() is None


def test_forward_jump_beyond_the_gap_starts_a_new_epoch():
    p = StereoPairer(max_gap_ns=1_000_000_000)
    _loop(p, [0, 100_000_000], 1)
    assert p.push("left", 900_000_000, "L") is None  # 0.8 s: within the gap
    assert p.push("right", 900_000_000, "R")[3] == 0
    assert p.push("left", 5_000_000_000, "L") is None
    assert p.counters.resets == 1
    assert "jumped forward 4.100 s" in p.take_reset()
    assert p.push("right", 5_000_000_000, "R") == (5_000_000_000, "L", "R", 1)
    # a future-stamped pair followed by the normal stream: one reset each way, then pairs again
    q = StereoPairer(max_gap_ns=1_000_000_000)
    pairs = _loop(q, [0, 1, 2], 1) + _loop(q, [10**12], 1) + _loop(q, [3, 4, 5], 1)
    assert [s for s, _, _, _ in pairs] == [0, 1, 2, 10**12, 3, 4, 5]
    assert q.counters.resets == 2
    # without a gap limit a forward jump is just a gap
    r = StereoPairer()
    _loop(r, [0, 10**12], 1)
    assert r.counters.resets == 0


def test_restart_drops_what_was_waiting():
    p = StereoPairer()
    p.push("left", 100, "L100")
    p.push("left", 200, "L200")
    p.push("left", 50, "L50")  # restart on the left: L100 and L200 can never pair now
    assert p.counters.resets == 1 and p.counters.unpaired["left"] == 2
    assert p.push("right", 50, "R50") == (50, "L50", "R50", 1)


def test_bad_arguments():
    with pytest.raises(InputError, match="tolerance: must be >= 0 ns, got -1"):
        StereoPairer(tolerance_ns=-1)
    with pytest.raises(InputError, match="buffer: must hold >= 1"):
        StereoPairer(max_pending=0)
    with pytest.raises(InputError, match="max gap: must be >= 0 ns"):
        StereoPairer(max_gap_ns=-5)
    with pytest.raises(InputError, match="side: 'middle'"):
        StereoPairer().push("middle", 0, None)


def test_latest_slot_keeps_newest_and_counts_drops():
    s = LatestSlot()
    assert s.take(timeout_s=0.01) is None
    assert s.put(1) is False
    assert s.put(2) is True and s.put(3) is True
    assert s.take() == 3 and s.dropped == 2 and s.taken == 1
    assert s.take(timeout_s=0.01) is None
    assert s.put(4) is False


def test_latest_slot_wakes_a_waiting_thread_and_closes():
    s = LatestSlot()
    got = []
    t = threading.Thread(target=lambda: got.append(s.take(timeout_s=5)))
    t.start()
    s.put("x")
    t.join(5)
    assert got == ["x"]
    t = threading.Thread(target=lambda: got.append(s.take(timeout_s=5)))
    t.start()
    s.close()
    t.join(5)
    assert got == ["x", None] and not t.is_alive()


def test_rate_meter_and_window_stats():
    now = [0.0]
    r = RateMeter(window_s=2.0, clock=lambda: now[0])
    for _ in range(11):
        r.tick()
        now[0] += 0.1
    assert r.rate_hz() == pytest.approx(10.0)
    now[0] += 5
    assert r.rate_hz() == 0.0 and r.total == 11
    w = WindowStats(size=3)
    for v in (1, 2, 3, 10):
        w.add(v)
    assert w.summary() == {"mean": 5.0, "max": 10.0, "last": 10.0}

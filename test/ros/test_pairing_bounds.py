"""StereoPairer at its boundaries: exact counts, the smallest buffer, the stamp just inside and just outside
the tolerance and the gap, a tie between two partners, and the reset reasons' text."""
import pytest

from fpc_ros.errors import InputError
from fpc_ros.ros.pairing import StereoPairer

S = 10 * 10**9


def test_counts_are_exact():
    p = StereoPairer(tolerance_ns=0)
    for k in range(3):
        p.push("left", S + k, f"L{k}")
    p.push("left", S + 2, "again")                      # a duplicate of the last stamp
    p.push("left", S + 2, "again")
    p.push("right", S + 2, "R")
    c = p.counters
    assert c.received == {"left": 5, "right": 1} and c.duplicates == {"left": 2, "right": 0}
    assert c.paired == 1 and c.unpaired == {"left": 2, "right": 0}


def test_out_of_order_repeat_inside_the_window_counts_once_each():
    p = StereoPairer(tolerance_ns=10)
    for s in (S + 1, S + 3, S + 2, S + 1, S + 2):       # S + 1 and S + 2 come again, out of order
        p.push("left", s, "L")
    assert p.counters.duplicates == {"left": 2, "right": 0} and p.pending("left") == 3


def test_the_smallest_buffer_holds_one_message_per_side():
    p = StereoPairer(max_pending=1)
    assert p.max_pending == 1
    p.push("left", S, "L0")
    p.push("left", S + 1, "L1")                          # pushes L0 out
    assert p.pending("left") == 1 and p.counters.unpaired["left"] == 1
    assert p.push("right", S + 1, "R") == (S + 1, "L1", "R", 0)
    for bad in (0, -1):
        with pytest.raises(InputError, match=f"pairing buffer: must hold >= 1 message per side, got {bad}"):
            StereoPairer(max_pending=bad)


def test_a_tie_between_two_partners_goes_to_the_older():
    p = StereoPairer(tolerance_ns=5)
    p.push("right", S - 5, "R_old")
    p.push("right", S + 5, "R_new")
    assert p.push("left", S, "L") == (S, "L", "R_old", 0)
    assert p.pending("right") == 1 and p.counters.unpaired["right"] == 0   # R_new still waits


def test_going_back_by_exactly_the_tolerance_is_no_restart_and_one_ns_more_is():
    p = StereoPairer(tolerance_ns=100)
    p.push("left", S, "L0")
    p.push("left", S - 100, "L1")
    assert p.counters.resets == 0 and p.take_reset() is None
    p.push("left", S - 101, "L2")
    assert p.counters.resets == 1 and p.epoch == 1


def test_the_gap_check_is_exclusive_and_even_a_1_ns_gap_is_checked():
    p = StereoPairer(max_gap_ns=10**9)
    p.push("left", S, "L0")
    p.push("left", S + 10**9, "L1")                       # exactly the gap: no restart
    assert p.counters.resets == 0
    p.push("left", S + 2 * 10**9 + 1, "L2")               # 1 s + 1 ns: restart
    assert p.counters.resets == 1
    q = StereoPairer(max_gap_ns=1)
    q.push("right", S, "R0")
    q.push("right", S + 1, "R1")
    assert q.counters.resets == 0
    q.push("right", S + 3, "R2")
    assert q.counters.resets == 1


def test_reset_reasons_name_the_jump_in_seconds():
    p = StereoPairer(max_gap_ns=1_500_000_000)
    p.push("left", S, "L0")
    p.push("left", S + 2_000_500_001, "L1")
    assert p.take_reset() == (f"left stamp jumped forward 2.001 s ({S} -> {S + 2_000_500_001} ns), more than the "
                              f"1.5 s gap allowed")
    p.push("right", S, "R0")
    p.push("right", S - 2_000_500_001, "R1")
    assert p.take_reset() == (f"right stamp went back 2.001 s ({S} -> {S - 2_000_500_001} ns): stream restarted")


def test_unpaired_counts_add_up_over_resets():
    p = StereoPairer(max_gap_ns=10**9)
    p.push("left", S, "a")
    p.push("left", S + 1, "b")
    p.push("left", S + 5 * 10**9, "c")                   # restart: a and b dropped
    p.push("left", S + 10 * 10**9, "d")                  # restart: c dropped
    assert p.counters.resets == 2 and p.counters.unpaired["left"] == 3
    p.clear()                                             # d dropped too
    assert p.counters.unpaired["left"] == 4


def test_two_items_out_of_order_are_kept_in_stamp_order():
    p = StereoPairer(tolerance_ns=10, max_pending=2)
    p.push("left", S + 3, "L3")
    p.push("left", S + 2, "L2")                          # before L3 in time: sorted in
    p.push("left", S + 4, "L4")                          # full: the OLDEST stamp (L2) goes
    assert p.counters.unpaired["left"] == 1
    assert p.push("right", S + 3, "R") == (S + 3, "L3", "R", 0)


def test_defaults_and_the_gap_in_the_reason_to_six_digits():
    p = StereoPairer()
    assert (p.tolerance_ns, p.max_pending, p.max_gap_ns) == (0, 10, 0)
    q = StereoPairer(max_gap_ns=1_000_005_001)
    q.push("left", S, "L0")
    q.push("left", S + 3 * 10**9, "L1")
    assert q.take_reset().endswith("more than the 1.00001 s gap allowed")

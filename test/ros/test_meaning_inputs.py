"""ros.inputs.StereoInput on a stand-in node (no DDS): a pair reaches the mailbox as (stamp, left, right)
whichever side completes it, duplicates of both sides are counted together, and the 'dropped' counter
is the mailbox's own count (drops by clear() included)."""
import pytest

pytest.importorskip("rclpy")
from test_inputs_mutants import img, make  # noqa: E402


def _push(node, side, msg):
    sub = next(s for s in node.subs if s.topic_name == f"stereo/{side}/image_raw")
    sub.cb(msg)


def test_the_pair_is_left_then_right_whichever_side_completes_it():
    inp, node, _ = make(node__queue="all", node__queue_size=5)
    l1, r1 = img(1_000, "L"), img(1_000, "R")
    _push(node, "left", l1)
    _push(node, "right", r1)          # the right completes
    l2, r2 = img(2_000, "L"), img(2_000, "R")
    _push(node, "right", r2)
    _push(node, "left", l2)           # the left completes
    a, b = inp.slot.take(0.1), inp.slot.take(0.1)
    assert (a[0], a[1], a[2]) == (1_000, l1, r1) and a[4] == 0
    assert (b[0], b[1], b[2]) == (2_000, l2, r2)


def test_duplicates_of_both_sides_add_up():
    inp, node, c = make()
    _push(node, "left", img(5_000))
    _push(node, "left", img(5_000))
    _push(node, "right", img(7_000))
    _push(node, "right", img(7_000))
    _push(node, "right", img(7_000))
    assert c["duplicates"] == 3
    _push(node, "left", img(6_000))     # a new stamp on the other side: the count stays whole
    assert c["duplicates"] == 3


def test_dropped_is_the_mailbox_count_drops_by_clear_included():
    inp, node, c = make(node__queue="newest")
    for k in (1, 2):
        _push(node, "left", img(k * 1000))
        _push(node, "right", img(k * 1000))
    assert c["dropped"] == 1 == inp.slot.dropped
    inp.slot.clear()                  # the worker throws the waiting pair away (a reset): counted by the slot
    assert inp.slot.dropped == 2
    for k in (3, 4):
        _push(node, "left", img(k * 1000))
        _push(node, "right", img(k * 1000))
    assert c["dropped"] == inp.slot.dropped == 3

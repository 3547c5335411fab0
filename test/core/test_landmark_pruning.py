"""LandmarkMap.prune: landmarks missed too often go with their observations; a keyframe stays while it
observes any landmark still in the map (born there or elsewhere) and goes when it observes none."""
import numpy as np

from fpc_ros.core.landmarks import LandmarkMap


def _map():
    m = LandmarkMap()
    k1 = m.add_keyframe(np.eye(4), image=np.zeros((4, 4), np.uint8))
    a = m.add(k1, np.array([[0.0, 0, 5], [1, 0, 5]]), np.array([[10.0, 10], [20, 10]]), np.full(2, 0.1))
    k2 = m.add_keyframe(np.eye(4), image=np.zeros((4, 4), np.uint8))   # births nothing, observes k1's landmarks
    m.add_observations(k2, a, np.array([[11.0, 10], [21, 10]]))
    k3 = m.add_keyframe(np.eye(4))                                       # births nothing, observes nothing
    return m, (k1, k2, k3), a


def test_a_keyframe_observing_live_landmarks_born_elsewhere_is_kept():
    m, (k1, k2, k3), a = _map()
    m.prune(max_missed=3)
    assert m.keyframe_ids == [k1, k2]                 # k3 observes nothing: gone; k2 still observes a
    assert list(m.keyframe(k2).lm_ids) == list(a)
    assert m.keyframe(k1).image is not None            # landmarks born at k1 live: its image stays
    assert m.keyframe(k2).image is None                # none born at k2: its image goes


def test_pruned_landmarks_take_their_observations_and_then_the_keyframe():
    m, (k1, k2, _k3), a = _map()
    m.observe(np.array([0]), np.array([[12.0, 10]]))  # landmark a[0] seen, a[1] missed once
    m.prune(max_missed=0)                              # a[1] goes
    assert m.keyframe_ids == [k1, k2] and list(m.keyframe(k2).lm_ids) == [a[0]]
    np.testing.assert_array_equal(m.keyframe(k2).xy, [[11.0, 10]])
    m.observe(np.zeros(0, np.int64), np.zeros((0, 2)))  # a[0] missed
    m.prune(max_missed=0)                                # no landmark left: every keyframe goes
    assert m.keyframe_ids == []

"""What LandmarkMap's changes and views mean, on maps where a slip shows: several keyframes away from the
world origin, landmarks with distinct positions and pixels (x != y), rows observed out of order,
missed counts changed more than once, ids no longer contiguous after a prune."""
import numpy as np
import pytest

from fpc_ros.core.geometry import make_T
from fpc_ros.core.landmarks import LandmarkMap
from fpc_ros.errors import InputError


def _T(t):
    c, s = np.cos(0.4), np.sin(0.4)
    return make_T(np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]), np.asarray(t, np.float64))


def _three(lm, kf, z0=4.0, desc=None, x_right=None):
    xyz = np.array([[1.0, 2.0, z0], [-1.5, 0.5, z0 + 1], [0.3, -0.7, z0 + 3]])
    xy = np.array([[100.0, 40.0], [30.0, 90.0], [70.0, 10.0]])
    return lm.add(kf, xyz, xy, np.array([0.1, 0.2, 0.3]), desc, x_right), xyz, xy


def test_add_records_the_birth_and_counts_it_as_an_observation():
    lm = LandmarkMap()
    kf0 = lm.add_keyframe(_T([0.0, 0.0, 0.0]))
    kf = lm.add_keyframe(_T([2.0, -1.0, 3.0]))
    ids, xyz, xy = _three(lm, kf, x_right=np.array([90.0, np.nan, 61.0]))
    assert (kf0, kf) == (1, 2) and ids.tolist() == [0, 1, 2]
    np.testing.assert_allclose(lm.xyz_world, xyz)
    np.testing.assert_allclose(lm.last_xy, xy)
    np.testing.assert_allclose(lm.birth_xy, xy)
    assert lm.birth_kf.tolist() == [kf] * 3 and lm.missed.tolist() == [0, 0, 0]
    np.testing.assert_allclose(lm.birth_sigma_ray, [0.1, 0.2, 0.3])
    ray = xyz - [2.0, -1.0, 3.0]                       # from the birth keyframe's centre
    np.testing.assert_allclose(lm.birth_ray, ray / np.linalg.norm(ray, axis=1, keepdims=True))
    obs = lm.observations(int(ids[2]))
    assert list(obs) == [kf] and obs[kf] == (70.0, 10.0, 61.0)
    assert np.isnan(lm.observations(int(ids[1]))[kf][2])
    assert lm.observations(int(ids[0]))[kf] == (100.0, 40.0, 90.0)
    # a second birth appends after the first, ids go on
    xyz2, xy2 = xyz + [0.5, 0.0, 5.0], np.array([[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]])
    ids2 = lm.add(kf0, xyz2, xy2, np.array([0.4, 0.5, 0.6]))
    assert ids2.tolist() == [3, 4, 5]
    np.testing.assert_allclose(lm.xyz_world, np.r_[xyz, xyz2])
    np.testing.assert_allclose(lm.birth_xy, np.r_[xy, xy2])
    np.testing.assert_allclose(lm.last_xy, np.r_[xy, xy2])
    np.testing.assert_allclose(lm.birth_sigma_ray, [0.1, 0.2, 0.3, 0.4, 0.5, 0.6])
    assert lm.birth_kf.tolist() == [kf] * 3 + [kf0] * 3


def test_descriptors_follow_their_landmarks_through_add_observe_and_prune():
    lm = LandmarkMap()
    kf = lm.add_keyframe(np.eye(4))
    d1 = np.arange(12, dtype=np.uint8).reshape(3, 4)
    _three(lm, kf, desc=d1)
    d2 = np.arange(100, 112, dtype=np.uint8).reshape(3, 4)
    _three(lm, kf, desc=d2)
    np.testing.assert_array_equal(lm.desc, np.r_[d1, d2])
    new = np.array([[7, 7, 7, 7], [9, 9, 9, 9]], np.uint8)
    lm.observe(np.array([4, 1]), np.array([[1.0, 2.0], [3.0, 4.0]]), new)
    np.testing.assert_array_equal(lm.desc[[4, 1]], new)
    lm.prune(0)
    np.testing.assert_array_equal(lm.desc, new[::-1])
    assert lm.ids.tolist() == [1, 4]


def test_observe_updates_the_rows_seen_in_their_order_and_misses_the_others():
    lm = LandmarkMap()
    kf = lm.add_keyframe(np.eye(4))
    _three(lm, kf)
    _three(lm, kf)
    lm.observe(np.array([3, 0]), np.array([[11.0, 12.0], [13.0, 14.0]]))
    assert lm.missed.tolist() == [0, 1, 1, 0, 1, 1]
    np.testing.assert_allclose(lm.last_xy[[3, 0]], [[11.0, 12.0], [13.0, 14.0]])
    np.testing.assert_allclose(lm.last_xy[1], [30.0, 90.0])   # not seen: its last pixel stays
    lm.observe(np.array([1]), np.array([[5.0, 6.0]]))
    assert lm.missed.tolist() == [1, 0, 2, 1, 2, 2]
    lm.observe(np.array([], np.int64), np.zeros((0, 2)))
    assert lm.missed.tolist() == [2, 1, 3, 2, 3, 3]
    np.testing.assert_allclose(lm.birth_xy[[3, 0]], [[100.0, 40.0], [100.0, 40.0]])   # the birth stays


def test_prune_keeps_max_missed_drops_more_and_tidies_keyframes():
    lm = LandmarkMap()
    img = np.zeros((4, 6), np.uint8)
    k1 = lm.add_keyframe(_T([0.0, 0.0, 0.0]), img)
    k2 = lm.add_keyframe(_T([1.0, 0.0, 0.0]), img)
    k3 = lm.add_keyframe(_T([2.0, 0.0, 0.0]), img)
    a, _xyz, _xy = _three(lm, k1)              # born at k1
    lm.add_observations(k2, a[:1], np.array([[5.0, 6.0]]), np.array([1.0]))   # k2 also sees a[0]
    b, _xyz, _xy = _three(lm, k2, x_right=np.array([91.0, 21.0, 61.0]))       # born at k2
    lm.add_observations(k3, b[1:], np.array([[7.0, 8.0], [9.0, 10.0]]))      # k3 sees b[1], b[2], births none
    for _ in range(2):
        lm.observe(np.array([3, 4, 5]), lm.last_xy[[3, 4, 5]])   # a missed twice
    lm.prune(2)                                                   # missed == max_missed: kept
    assert len(lm) == 6
    assert lm.keyframe(k3).image is None                          # no landmark born there: image goes
    assert lm.keyframe(k1).image is not None and lm.keyframe(k2).image is not None
    lm.observe(np.array([3, 4, 5]), lm.last_xy[[3, 4, 5]])        # a missed 3 times
    lm.prune(2)
    assert lm.ids.tolist() == b.tolist()
    assert lm.keyframe_ids == [k2, k3]                            # k1 observes nothing now, births nothing
    assert lm.keyframe(k2).lm_ids.tolist() == b.tolist()          # its observation of a[0] went with a[0]
    assert lm.keyframe(k2).image is not None
    assert lm.keyframe(k3).lm_ids.tolist() == b[1:].tolist()
    assert lm.observations(int(b[0])) == {k2: (100.0, 40.0, 91.0)}
    assert lm.observations(int(b[2]))[k2] == (70.0, 10.0, 61.0)
    assert lm.observations(int(b[2]))[k3] == (9.0, 10.0, pytest.approx(np.nan, nan_ok=True))
    assert lm.observations(int(a[0])) == {}
    with pytest.raises(InputError, match=f"keyframe {k1}"):
        lm.keyframe(k1)


def test_prune_keeps_a_keyframe_that_still_observes_a_landmark_born_elsewhere():
    lm = LandmarkMap()
    k1 = lm.add_keyframe(np.eye(4), np.zeros((4, 6), np.uint8))
    k2 = lm.add_keyframe(np.eye(4), np.zeros((4, 6), np.uint8))
    ids, _xyz, _xy = _three(lm, k2)
    lm.add_observations(k1, ids[:2], np.array([[1.0, 2.0], [3.0, 4.0]]))
    lm.prune(0)
    assert lm.keyframe_ids == [k1, k2]
    assert lm.keyframe(k1).image is None and lm.keyframe(k2).image is not None
    lm.observe(np.array([0]), lm.last_xy[[0]])
    lm.prune(0)                                # ids[1], ids[2] go; k1 still sees ids[0]
    assert lm.keyframe_ids == [k1, k2] and lm.keyframe(k1).lm_ids.tolist() == [int(ids[0])]
    np.testing.assert_allclose(lm.keyframe(k1).xy, [[1.0, 2.0]])


def test_rows_after_a_prune_and_for_ids_not_in_the_map():
    lm = LandmarkMap()
    kf = lm.add_keyframe(np.eye(4))
    _three(lm, kf)
    _three(lm, kf)
    lm.add(kf, np.array([[0.0, 0.0, 2.0]]), np.array([[1.0, 3.0]]), np.array([0.7]))
    before = {k: np.array(getattr(lm, k)) for k in ("xyz_world", "last_xy", "birth_kf", "birth_xy", "birth_ray",
                                                    "birth_sigma_ray")}
    lm.observe(np.array([1, 4, 5]), lm.last_xy[[1, 4, 5]])
    lm.prune(0)                                # ids 1, 4, 5 left
    for k, v in before.items():
        np.testing.assert_allclose(getattr(lm, k), v[[1, 4, 5]], err_msg=k)
    assert lm.missed.tolist() == [0, 0, 0]
    assert lm.rows(np.array([5, 1, 4])).tolist() == [2, 0, 1]
    for bad in ([0], [2], [6], [7], [99], [1, 3]):
        with pytest.raises(InputError, match="not in the map"):
            lm.rows(np.array(bad))
    with pytest.raises(InputError, match="not in the map"):
        LandmarkMap().rows(np.array([0]))
    lm.set_positions(np.array([5, 1]), np.array([[1.0, 1.0, 1.0], [2.0, 2.0, 2.0]]))
    np.testing.assert_allclose(lm.xyz_world[[0, 2]], [[2.0, 2.0, 2.0], [1.0, 1.0, 1.0]])


def test_clear_forgets_everything_and_never_reuses_an_id():
    lm = LandmarkMap()
    kf = lm.add_keyframe(np.eye(4))
    _three(lm, kf)
    lm.clear()
    assert len(lm) == 0 and lm.keyframe_ids == [] and lm.desc is None
    kf2 = lm.add_keyframe(np.eye(4))
    ids, _xyz, _xy = _three(lm, kf2)
    assert kf2 == kf + 1 and ids.tolist() == [3, 4, 5]


def test_window_holds_the_last_n_keyframes_and_every_observation_they_made():
    lm = LandmarkMap()
    kfs = [lm.add_keyframe(_T([float(i), 0.0, 0.0])) for i in range(4)]
    per = [_three(lm, k, z0=4.0 + i)[0] for i, k in enumerate(kfs)]
    lm.add_observations(kfs[3], per[1][:2], np.array([[1.0, 2.0], [3.0, 4.0]]), np.array([0.5, np.nan]))
    lm.set_keyframe_pose(kfs[2], _T([7.0, 7.0, 7.0]))
    w = lm.window(2)
    assert w.kf_ids.tolist() == kfs[2:]
    np.testing.assert_allclose(w.T_world_rect[0], _T([7.0, 7.0, 7.0]))
    np.testing.assert_allclose(w.T_world_rect[1], _T([3.0, 0.0, 0.0]))
    assert w.lm_ids.tolist() == sorted(per[1][:2].tolist() + per[2].tolist() + per[3].tolist())
    np.testing.assert_allclose(w.xyz_world, lm.xyz_world[lm.rows(w.lm_ids)])
    # each observation row is the keyframe's own record of that landmark
    assert len(w.obs_kf) == 3 + 5
    for k, l, xy, xr in zip(w.obs_kf, w.obs_lm, w.obs_xy, w.obs_x_right):
        x, y, r = lm.observations(int(w.lm_ids[l]))[int(w.kf_ids[k])]
        assert (x, y) == tuple(xy) and (np.isnan(r) and np.isnan(xr) or r == xr)
    assert lm.window(10).kf_ids.tolist() == kfs
    assert lm.window(1).kf_ids.tolist() == kfs[3:]
    with pytest.raises(InputError, match="n must be >= 1"):
        lm.window(0)


def test_window_of_an_empty_map_and_the_unknown_keyframe():
    w = LandmarkMap().window(3)
    assert w.kf_ids.shape == (0,) and w.T_world_rect.shape == (0, 4, 4) and w.lm_ids.shape == (0,)
    assert w.xyz_world.shape == (0, 3) and w.obs_xy.shape == (0, 2) and w.obs_kf.shape == w.obs_lm.shape == (0,)
    lm = LandmarkMap()
    ks = [lm.add_keyframe(np.eye(4)) for _ in range(7)]
    with pytest.raises(InputError, match=r"keyframe 9: not in the map \(keyframes \[3, 4, 5, 6, 7\]"):
        lm.keyframe(9)
    with pytest.raises(InputError, match="keyframe 0"):
        lm.set_keyframe_pose(0, np.eye(4))
    assert lm.keyframe(ks[2]).id == 3

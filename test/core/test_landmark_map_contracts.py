"""LandmarkMap's documented contracts: ids and dtypes of every view (also on an empty or cleared map), the
birth ray, descriptors stacked, one landmark moved alone, the empty window's shapes, the errors' ids."""
import numpy as np
import pytest

from fpc_ros.core.landmarks import LandmarkMap
from fpc_ros.errors import InputError


def _check_dtypes(m):
    assert m.ids.dtype == np.int64 and m.missed.dtype == np.int64 and m.birth_kf.dtype == np.int64
    assert m.xyz_world.dtype == np.float64 and m.birth_xy.dtype == np.float64 and m.last_xy.dtype == np.float64


def test_ids_count_from_one_and_dtypes_hold_from_empty_through_clear():
    m = LandmarkMap()
    _check_dtypes(m)
    assert len(m) == 0
    k1 = m.add_keyframe(np.eye(4, dtype=int))                   # an integer pose is stored as float64
    k2 = m.add_keyframe(np.eye(4))
    assert (k1, k2) == (1, 2) and m.keyframe(k1).T_world_rect.dtype == np.float64
    m.set_keyframe_pose(k2, np.eye(4, dtype=int))
    assert m.keyframe(k2).T_world_rect.dtype == np.float64
    m.clear()
    _check_dtypes(m)
    k = m.add_keyframe(np.eye(4))
    ids = m.add(k, np.array([[0.0, 0, 5]]), np.array([[1, 2]], np.int32), np.array([0.1]))
    _check_dtypes(m)
    assert ids.dtype == np.int64 and k == 3                     # ids are never reused
    m.observe(np.zeros(0, np.int64), np.zeros((0, 2)))
    _check_dtypes(m)


def test_birth_ray_is_the_unit_direction_from_the_keyframe_even_near_it():
    m = LandmarkMap()
    T = np.eye(4)
    T[:3, 3] = [10.0, 0, 0]
    k = m.add_keyframe(T)
    m.add(k, np.array([[10.0, 0, 0.5], [13.0, 4, 0]]), np.zeros((2, 2)), np.full(2, 0.1))
    np.testing.assert_allclose(m.birth_ray, [[0, 0, 1.0], [0.6, 0.8, 0]], atol=1e-12)


def test_descriptors_are_stacked_after_a_single_one():
    m = LandmarkMap()
    k = m.add_keyframe(np.eye(4))
    m.add(k, np.array([[0.0, 0, 5]]), np.zeros((1, 2)), np.full(1, 0.1), desc=np.array([[1, 1]], np.uint8))
    m.add(k, np.array([[1.0, 0, 5], [2, 0, 5]]), np.zeros((2, 2)), np.full(2, 0.1),
          desc=np.array([[2, 2], [3, 3]], np.uint8))
    np.testing.assert_array_equal(m.desc, [[1, 1], [2, 2], [3, 3]])


def test_set_positions_moves_only_the_named_landmarks():
    m = LandmarkMap()
    k = m.add_keyframe(np.eye(4))
    ids = m.add(k, np.array([[0.0, 0, 5], [1, 0, 5], [2, 0, 5]]), np.zeros((3, 2)), np.full(3, 0.1))
    m.set_positions(ids[1:2], np.array([[9.0, 9, 9]]))
    np.testing.assert_array_equal(m.xyz_world, [[0, 0, 5], [9, 9, 9], [2, 0, 5]])


def test_an_empty_window_has_the_documented_shapes_and_dtypes():
    w = LandmarkMap().window(3)
    shapes = [(w.kf_ids, (0,), np.int64), (w.T_world_rect, (0, 4, 4), np.float64), (w.lm_ids, (0,), np.int64),
              (w.xyz_world, (0, 3), np.float64), (w.obs_kf, (0,), np.int64), (w.obs_lm, (0,), np.int64),
              (w.obs_xy, (0, 2), np.float64), (w.obs_x_right, (0,), np.float64)]
    for a, shape, dtype in shapes:
        assert isinstance(a, np.ndarray) and a.shape == shape and a.dtype == dtype, (a, shape, dtype)


def test_errors_name_the_unknown_ids_and_the_last_keyframes():
    m = LandmarkMap()
    with pytest.raises(InputError, match=r"landmark ids: \[3, 4\] are not in the map"):
        m.rows([3, 4])
    k = m.add_keyframe(np.eye(4))
    (known,) = m.add(k, np.array([[0.0, 0, 5]]), np.zeros((1, 2)), np.full(1, 0.1))
    with pytest.raises(InputError, match=r"landmark ids: \[7, 8, 9, 10, 11\] are not in the map"):
        m.rows([known, 7, 8, 9, 10, 11, 12])                  # the first five unknown ones
    for _ in range(6):
        m.add_keyframe(np.eye(4))
    with pytest.raises(InputError, match=r"keyframe 99: not in the map \(keyframes \[3, 4, 5, 6, 7\] ...\)"):
        m.keyframe(99)

"""core/stereo.py: a right-camera offset is added to the disparities (a positive offset: nearer points), the
row candidates stop at max_disparity_px, and match_keypoints keeps a match only where the right keypoint's
best left keypoint is the same one (mutual)."""
import cv2
import numpy as np

from fpc_ros.core.config import StereoConfig
from fpc_ros.core.stereo import StereoMatches, _row_candidates, match_keypoints, shift_disparities, triangulate

K = np.array([[500.0, 0, 320.0], [0, 420.0, 200.0], [0, 0, 1]])
B = 0.2


def test_an_offset_is_added_to_every_disparity_and_the_points_follow():
    xy = np.array([[100.0, 50.0], [400.0, 300.0], [250.0, 120.0]])
    d = np.array([10.0, 25.0, 1.2])
    m = StereoMatches(np.arange(3), d, triangulate(xy, d, K, B), np.array([0.9, 0.95, 0.85]))
    assert shift_disparities(m, 0.0, xy, K, B) is m
    up = shift_disparities(m, 0.5, xy, K, B)
    np.testing.assert_allclose(up.disparity_px, [10.5, 25.5, 1.7])
    np.testing.assert_allclose(up.points_cam[:, 2], 500.0 * B / np.array([10.5, 25.5, 1.7]))
    z = 500.0 * B / up.disparity_px                 # by hand: x = (u - cx) z / fx, y = (v - cy) z / fy
    np.testing.assert_allclose(up.points_cam, np.c_[(xy[:, 0] - 320.0) * z / 500.0, (xy[:, 1] - 200.0) * z / 420.0, z])
    down = shift_disparities(m, -0.5, xy, K, B)     # 1.2 - 0.5 falls under min_disparity_px 1: gated out
    np.testing.assert_array_equal(down.index, [0, 1])
    np.testing.assert_allclose(down.disparity_px, [9.5, 24.5])
    np.testing.assert_allclose(down.score, [0.9, 0.95])


def test_row_candidates_lie_within_the_row_tolerance_and_the_disparity_range():
    cfg = StereoConfig(min_disparity_px=2.0, max_disparity_px=60.0, row_tolerance_px=1.5)
    lxy = np.array([[200.0, 50.0]])
    rxy = np.array([[150.0, 50.0], [140.0, 50.0], [139.0, 50.0], [198.0, 51.5], [199.0, 50.0], [170.0, 51.6],
                    [210.0, 50.0]])
    np.testing.assert_array_equal(_row_candidates(lxy, rxy, cfg)[0], [True, True, False, True, False, False, False])


def test_a_right_keypoint_is_matched_to_its_best_left_keypoint_only():
    rng = np.random.default_rng(0)
    left = cv2.GaussianBlur((rng.random((120, 200)) * 255).astype(np.float32), (0, 0), 2.5)
    left = cv2.normalize(left, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    right = np.zeros_like(left)
    right[:, :-10] = left[:, 10:]                        # disparity 10 px everywhere
    xy = np.array([[100.0, 60.0], [101.0, 60.0]])        # the second is one pixel off the first
    right_xy = np.array([[90.0, 60.0]])                  # the match of the first only
    cfg = StereoConfig(subpixel="parabola", min_zncc=0.5, uniqueness=0.0)
    m = match_keypoints(left, right, xy, right_xy, K, B, cfg)
    np.testing.assert_array_equal(m.index, [0])
    np.testing.assert_allclose(m.disparity_px, [10.0])


def test_lk_refinement_refuses_a_left_patch_too_flat_to_correlate():
    from fpc_ros.core.stereo import refine_disparity
    rng = np.random.default_rng(1)
    right = cv2.GaussianBlur((rng.random((60, 120)) * 255).astype(np.float32), (0, 0), 2.0).astype(np.uint8)
    left = np.full((60, 120), 100, np.uint8)
    left[30, 60] = 101                          # centred norm sqrt(48 / 49) < 1: nothing to correlate
    left[30, 80:90] = right[30, 70:80]          # a textured patch beside it for contrast
    d, ok = refine_disparity(left, right, np.array([[60.0, 30.0]]), np.array([10.0]), StereoConfig())
    assert not ok[0]

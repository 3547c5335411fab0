"""Repeatability between images of different sizes: each image's keypoints count only where they land inside
the OTHER image (img1's warped into img2's size, img2's warped back into img1's size)."""
import numpy as np

from fpc_ros.train.repeatability import repeatability


def test_points_count_only_where_they_land_inside_the_other_image():
    H = np.eye(3)
    xy1 = np.array([[10.0, 10.0], [30.0, 20.0]])                  # img1 is 40 x 50 (H x W)
    xy2 = np.array([[10.5, 10.0], [30.0, 20.5], [70.0, 20.0]])    # img2 is 100 x 100; (70, 20) is outside img1
    # both of img1's points have a partner, and both of img2's that img1 can see: (2 + 2) / 4
    assert repeatability(xy1, xy2, H, (40, 50), (100, 100), eps_px=1.0) == 1.0
    # the other way round, img2's (70, 20) has no place in img1, so it is not counted against it
    assert repeatability(xy2, xy1, H, (100, 100), (40, 50), eps_px=1.0) == 1.0

"""ecc_refine's pyramid levels are widths: a tall, narrow pair of maps is refined at the resolution its width
calls for, and a shift between them is recovered as on a square or a landscape map."""
import cv2
import numpy as np
import pytest

from fpc_ros.eval.align import AlignConfig, ecc_refine, points_map


@pytest.mark.parametrize("shape", [(1200, 60), (900, 48), (300, 300), (480, 640)])
def test_ecc_recovers_a_shift_of_a_tall_map(shape):
    h, w = shape
    rng = np.random.default_rng(0)
    xy = rng.uniform([2, 2], [w - 3, h - 3], (h * w // 400, 2))
    dx, dy = 4.0, -3.0
    blur = lambda m: cv2.GaussianBlur(m, (0, 0), 2.0)
    m1, m2 = blur(points_map(xy, (h, w))), blur(points_map(xy + [dx, dy], (h, w)))
    H = ecc_refine(m1, m2, np.eye(3), AlignConfig())
    # measured: within 0.25 px per axis (impulses rounded to whole pixels); levels scaled by the height instead of
    # the width leave the tall maps' shift 4 to 7 px off
    assert abs(H[0, 2] - dx) < 0.5 and abs(H[1, 2] - dy) < 0.5, H
    assert np.abs(H[:2, :2] - np.eye(2)).max() < 0.02, H

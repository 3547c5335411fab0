"""core/keypoints.py: the absolute score floor (min_score) holds even where the quantile threshold is lower
(a heatmap that is zero almost everywhere)."""
import numpy as np

from fpc_ros.core.config import KeypointConfig
from fpc_ros.core.keypoints import detect_keypoints


def test_peaks_under_min_score_are_not_keypoints_whatever_the_quantile():
    hm = np.zeros((60, 90), np.float32)
    for x, y in ((20, 20), (50, 30), (70, 40)):
        hm[y, x] = 0.005
    cfg = KeypointConfig(quantile=0.9, min_score=0.01, subpixel=False)
    assert len(detect_keypoints(hm, cfg)) == 0
    hm[30, 50] = 0.02
    kp = detect_keypoints(hm, cfg)
    np.testing.assert_array_equal(kp.xy, [[50, 30]])
    low = np.where(hm > 0, 0.005, 0.0).astype(np.float32)        # the three peaks at 0.005, floor 0.001: all kept
    assert len(detect_keypoints(low, KeypointConfig(quantile=0.9, min_score=0.001, subpixel=False))) == 3

"""train/teacher.keypoints_from_response drops peaks under rel_floor of the response's 99th percentile:
a flat area's weak ripples are no keypoints, for either peak selection."""
import numpy as np
import pytest

pytest.importorskip("torch")
from fpc_ros.train.teacher import TeacherConfig, keypoints_from_response  # noqa: E402


def _response():
    """8 strong peaks (1.0 on a 5x5 plateau of 0.5: the 99th percentile is 0.5) and 40 weak ones (0.004 on
    0.002: under the 2 % floor, 0.01) on a 96x128 map."""
    r = np.zeros((96, 128), np.float32)
    ys, xs = np.mgrid[12:90:13, 10:122:14]
    pts = list(zip(xs.ravel(), ys.ravel()))[:48]
    for k, (x, y) in enumerate(pts):
        top = 1.0 if k < 8 else 0.004
        r[y - 2:y + 3, x - 2:x + 3] = 0.5 * top
        r[y, x] = top
    return r, pts


@pytest.mark.parametrize("selection", ["nms", "gftt"])
def test_peaks_under_the_relative_floor_are_dropped(selection):
    r, pts = _response()
    cfg = TeacherConfig(selection=selection, density=0.01)   # top-K 123: more than all the peaks
    assert cfg.rel_floor == 0.02 and 0.004 < cfg.rel_floor * np.percentile(r, 99) < 0.5
    xy, score = keypoints_from_response(r, cfg)
    assert len(xy) == 8, (len(xy), score)
    near = {tuple(p) for p in np.rint(xy).astype(int)}
    assert near == {tuple(map(int, p)) for p in pts[:8]}
    # with the floor at zero the weak ones come back: the gate, not the top-K, dropped them
    xy0, _ = keypoints_from_response(r, TeacherConfig(selection=selection, density=0.01, rel_floor=0.0))
    assert len(xy0) == 48

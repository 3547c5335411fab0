"""core/relocalise.py scaled_patch_ncc against a bilinear reference written here (OpenCV interpolates in
1/32 px steps: within 0.015): one patch, sub-pixel
positions, low-contrast patches."""
import numpy as np

from fpc_ros.core.relocalise import scaled_patch_ncc


def _bilinear(img, x, y):
    x0, y0 = int(np.floor(x)), int(np.floor(y))
    fx, fy = x - x0, y - y0
    return ((1 - fx) * (1 - fy) * img[y0, x0] + fx * (1 - fy) * img[y0, x0 + 1]
            + (1 - fx) * fy * img[y0 + 1, x0] + fx * fy * img[y0 + 1, x0 + 1])


def _ncc(img0, p0, img1, p1, s, r):
    o = np.arange(-r, r + 1)
    a = np.array([[_bilinear(img0, p0[0] + u, p0[1] + v) for u in o] for v in o]).ravel()
    b = np.array([[_bilinear(img1, p1[0] + s * u, p1[1] + s * v) for u in o] for v in o]).ravel()
    a, b = a - a.mean(), b - b.mean()
    return float((a * b).sum() / np.sqrt((a * a).sum() * (b * b).sum()))


def test_one_patch_at_sub_pixel_positions_against_bilinear_sampling():
    rng = np.random.default_rng(0)
    img0 = rng.uniform(0, 255, (40, 50)).astype(np.float32)
    img1 = rng.uniform(0, 255, (40, 50)).astype(np.float32)
    got = scaled_patch_ncc(img0, [[20.3, 18.6]], img1, [[25.7, 21.2]], [1.3], 3)
    assert got.shape == (1,)
    assert abs(got[0] - _ncc(img0, (20.3, 18.6), img1, (25.7, 21.2), 1.3, 3)) < 0.015


def test_a_low_contrast_patch_still_correlates():
    y, x = np.mgrid[0:30, 0:30]
    img = (100 + 0.01 * x + 0.02 * y).astype(np.float32)        # den well under 1
    got = scaled_patch_ncc(img, [[15.0, 15.0]], img, [[15.0, 15.0]], [1.0], 2)
    assert abs(got[0] - 1.0) < 1e-3


def test_one_unusable_patch_leaves_the_others_measured():
    """A NaN position and a patch over the top edge are NaN; the patches beside them are still measured."""
    rng = np.random.default_rng(1)
    img0 = rng.uniform(0, 255, (40, 50)).astype(np.float32)
    img1 = rng.uniform(0, 255, (40, 50)).astype(np.float32)
    xy0 = [[20.0, 20.0], [25.0, 22.0], [22.0, 2.0]]
    xy1 = [[21.0, 19.0], [np.nan, 20.0], [23.0, 1.0]]  # the third's patch starts above row 0 in img1
    got = scaled_patch_ncc(img0, xy0, img1, xy1, [1.0, 1.0, 1.0], 3)
    assert np.isnan(got[1]) and np.isnan(got[2])
    assert abs(got[0] - _ncc(img0, (20.0, 20.0), img1, (21.0, 19.0), 1.0, 3)) < 0.015


def test_an_arc_over_a_fraction_of_a_step_takes_that_fraction_of_the_turned_step():
    """1.05 s lost at 0.1 s steps: ten turned steps and half of one (scaled on the manifold), by hand."""
    import cv2
    from fpc_ros.core.geometry import make_T
    from fpc_ros.core.landmarks import LandmarkMap
    from fpc_ros.core.odometry import _scale_motion
    from fpc_ros.core.relocalise import KeptMap, RelocaliseOptions, candidate_poses
    step = make_T(np.eye(3), [0.0, 0.0, 1.0])
    kept = KeptMap(LandmarkMap(), np.eye(4), step, 100_000_000, None, 0, 0)
    cands = dict(candidate_poses(kept, 1_050_000_000, RelocaliseOptions(), _scale_motion))
    T = cands["motion model turned +10 deg"]
    yaw = np.radians(10.5) / 10.5  # per step
    h = yaw * np.arange(11)
    # ten steps along headings 0..9 steps of yaw, then half a step: the motion (1 m forward, turned by yaw)
    # scaled by 0.5 on the manifold, i.e. rotation vector and translation halved: 0.5 m along heading 10 yaw
    pos = np.array([np.sin(h[:10]).sum() + 0.5 * np.sin(h[10]), 0.0, np.cos(h[:10]).sum() + 0.5 * np.cos(h[10])])
    np.testing.assert_allclose(T[:3, 3], pos, atol=1e-9)
    R = cv2.Rodrigues(np.array([0.0, np.radians(10.5), 0.0]))[0]
    np.testing.assert_allclose(T[:3, :3], R, atol=1e-9)

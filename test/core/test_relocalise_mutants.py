"""core/relocalise.py scaled_patch_ncc against a bilinear reference written here (OpenCV interpolates in
1/32 px steps: within 0.015): one patch, sub-pixel positions, low-contrast patches, the scales' layouts,
patches at the image's edges; the arcs of candidate_poses by hand; shift_votes and voted_candidates at
the image's and the widest shift's bounds."""
import numpy as np
import pytest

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


def test_scales_given_as_a_column_or_a_number_are_read_as_the_patches_scales():
    """scale (K,), (K, 1) or, for one patch, a plain number: the same correlations."""
    rng = np.random.default_rng(2)
    img0 = rng.uniform(0, 255, (40, 50)).astype(np.float32)
    img1 = rng.uniform(0, 255, (40, 50)).astype(np.float32)
    xy0, xy1 = [[20.0, 20.0], [25.0, 18.0]], [[21.5, 19.0], [24.0, 20.5]]
    want = [_ncc(img0, p0, img1, p1, s, 3) for p0, p1, s in zip(xy0, xy1, (1.2, 0.8))]
    np.testing.assert_allclose(scaled_patch_ncc(img0, xy0, img1, xy1, [[1.2], [0.8]], 3), want, atol=0.015)
    got = scaled_patch_ncc(img0, xy0[:1], img1, xy1[:1], 1.2, 3)
    assert got.shape == (1,) and abs(got[0] - want[0]) < 0.015


K_V = np.array([[400.0, 0.0, 320.0], [0.0, 400.0, 240.0], [0.0, 0.0, 1.0]])
SIZE_V = (640, 480)


def test_keypoints_outside_the_image_do_not_vote():
    """Keypoints just above the image (x inside, y < 0), each a prediction shifted by (12, -20) px: no
    vote for any shift, whatever they line up with."""
    from fpc_ros.core.relocalise import shift_votes
    rng = np.random.default_rng(3)
    xy = np.c_[rng.uniform(10, 630, 60), rng.uniform(-7.5, -0.5, 60)]
    uv = xy - [12.0, -20.0]
    peaks = shift_votes(uv, xy, K_V, SIZE_V, 60.0, 8.0, 0.0, n_peaks=1)
    assert peaks and peaks[0][1] == 0 and peaks[0][0] == 0.0, peaks
    # the same keypoints moved into the image (y + 20) are found at their shift
    peaks = shift_votes(uv, xy + [0.0, 20.0], K_V, SIZE_V, 60.0, 8.0, 0.0, n_peaks=1)
    assert peaks[0][1] >= 50
    np.testing.assert_allclose(peaks[0][2:4], [12.0, 0.0], atol=1.0)


def test_a_prediction_far_below_the_image_is_left_out():
    """A prediction in the first row of bins past the widest shift below the image casts no vote and moves
    nothing: the peaks are those without it."""
    from fpc_ros.core.relocalise import shift_votes
    rng = np.random.default_rng(4)
    uv = np.c_[rng.uniform(20, 600, 80), rng.uniform(20, 440, 80)]
    xy = uv + [25.0, -10.0]
    nb = int(np.ceil(60.0 / 8.0))
    below = [[300.0, (SIZE_V[1] / 8.0 + nb + 0.5) * 8.0]]   # bin row hc + 2 nb of the widened grid
    want = shift_votes(uv, xy, K_V, SIZE_V, 60.0, 8.0, 0.0)
    assert shift_votes(np.r_[uv, below], xy, K_V, SIZE_V, 60.0, 8.0, 0.0) == want
    np.testing.assert_allclose(want[0][2:4], [25.0, -10.0], atol=1.0)


def _at_exactly(target, fx, c):
    """x (Z = 1) whose pinhole projection fx x + c is exactly target (nudged by ulps)."""
    x = (target - c) / fx
    for _ in range(64):
        u = fx * x / 1.0 + c
        if u == target:
            return x
        x = np.nextafter(x, np.inf if u < target else -np.inf)
    raise AssertionError("no exact abscissa")


@pytest.mark.parametrize("axis", [0, 1])
def test_a_landmark_predicted_exactly_at_the_widest_shift_does_not_vote(axis):
    """voted_candidates keeps the predictions strictly within the widest shift (fx tan(turn), the turn
    turn_deg_per_s x lost_s = 20 deg) off the image: one landmark predicted exactly at -max_shift, with
    keypoints at the image's edge beside it, gives no candidate; one a pixel inside gives one."""
    from fpc_ros.core.relocalise import RelocaliseOptions, voted_candidates
    opts = RelocaliseOptions()
    lost_s = 2.0
    max_shift = float(K_V[0, 0] * np.tan(np.radians(opts.turn_deg_per_s * lost_s)))
    other = 1 - axis
    p = np.zeros(3)
    p[2] = 1.0
    p[axis] = _at_exactly(-max_shift, K_V[axis, axis], K_V[axis, 2])
    p[other] = 0.0                                          # on the principal point's row / column
    kp = np.zeros((6, 2))
    kp[:, axis] = np.linspace(0.5, 3.0, 6)                  # at the image's edge, within the widest shift + a bin
    kp[:, other] = K_V[other, 2] + np.linspace(-1.0, 1.0, 6)
    assert voted_candidates(p[None], np.eye(4), K_V, SIZE_V, kp, lost_s, opts, 0.5, 1) == []
    q = p.copy()
    q[axis] += 1.0 / K_V[axis, axis]                        # one pixel inside the bound
    assert voted_candidates(q[None], np.eye(4), K_V, SIZE_V, kp, lost_s, opts, 0.5, 1) != []


def test_patches_reaching_the_images_last_row_and_column_are_measured():
    """Integer positions at scale 1: patches touching the edges (first and last column and row) are the
    pixels themselves, and their correlation is the plain one."""
    rng = np.random.default_rng(6)
    img0 = rng.uniform(0, 255, (30, 40)).astype(np.float32)
    img1 = rng.uniform(0, 255, (30, 40)).astype(np.float32)
    r = 2
    xy0, xy1 = [[r, r], [20, 12]], [[40 - 1 - r, 30 - 1 - r], [40 - 1 - r, 10]]
    got = scaled_patch_ncc(img0, xy0, img1, xy1, [1.0, 1.0], r)
    for k, ((x0, y0), (x1, y1)) in enumerate(zip(xy0, xy1)):
        a = img0[y0 - r:y0 + r + 1, x0 - r:x0 + r + 1].astype(np.float64).ravel()
        b = img1[y1 - r:y1 + r + 1, x1 - r:x1 + r + 1].astype(np.float64).ravel()
        a, b = a - a.mean(), b - b.mean()
        assert abs(got[k] - (a * b).sum() / np.sqrt((a * a).sum() * (b * b).sum())) < 1e-4, k
    # a pixel further is over the edge
    assert np.isnan(scaled_patch_ncc(img0, xy0[:1], img1, [[40 - r, 10]], [1.0], r)[0])

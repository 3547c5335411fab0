"""Repeatability and homography accuracy on constructed cases (oracle, chance level, overlap, corners)."""
import numpy as np
import pytest

from fpc_ros.errors import InputError
from fpc_ros.eval.repeatability import (corner_error, find_homography, homography_accuracy, inside,
                                        mean_repeatability, repeatability, warp_points)

W, H = 640, 480


def _homography(angle_deg=20.0, scale=1.1, t=(15.0, -10.0), persp=(2e-4, -1e-4)):
    a = np.deg2rad(angle_deg)
    c = np.array([W / 2, H / 2])
    R = scale * np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    A = np.eye(3)
    A[:2, :2] = R
    A[:2, 2] = c - R @ c + np.array(t)
    P = np.eye(3)
    P[2, :2] = persp
    return A @ P


def _uniform(rng, n, w=W, h=H):
    return np.stack([rng.uniform(-0.5, w - 0.5, n), rng.uniform(-0.5, h - 0.5, n)], axis=1)


def test_oracle_detector_scores_one():
    rng = np.random.default_rng(0)
    Hm = _homography()
    xy1 = _uniform(rng, 300)
    xy2 = warp_points(xy1, Hm)           # the oracle: image-1 points warped exactly ...
    xy2 = xy2[inside(xy2, (H, W))]       # ... as far as image 2 can see them
    r = repeatability(xy1, xy2, Hm, (H, W), (H, W))
    assert r.n_shared[0] == r.n_shared[1] > 100
    assert r.n_shared[0] < 300            # some points leave the view and are not counted
    for eps in (1.0, 3.0, 8.0):
        assert r.score(eps) == pytest.approx(1.0)


def test_oracle_with_different_image_sizes():
    rng = np.random.default_rng(1)
    Hm = np.diag([0.5, 0.5, 1.0])         # image 2 is image 1 at half size
    xy1 = _uniform(rng, 200)
    xy2 = warp_points(xy1, Hm)
    r = repeatability(xy1, xy2, Hm, (H, W), (H // 2, W // 2))
    assert r.n_shared == (200, 200)
    assert r.score(1.0) == pytest.approx(1.0)


def test_a_shifted_detector_is_repeated_only_beyond_its_shift():
    rng = np.random.default_rng(2)
    xy1 = _uniform(rng, 100, 600, 440) + 20
    xy2 = xy1 + np.array([2.0, 0.0])      # every point 2 px off
    r = repeatability(xy1, xy2, np.eye(3), (H, W), (H, W))
    assert r.score(1.0) == 0.0
    assert r.score(3.0) == pytest.approx(1.0)


def _expected_chance(n, eps, w=W, h=H):
    """P(some of n uniform points lies within eps of a uniform point) in a w x h rectangle.

    Mean area of the eps-disc inside the rectangle: pi r^2 minus, per edge of length L,
    L * 2 r^3 / 3 / (w h) (the circular segment cut off at distance d < r, integrated over d);
    the corners are second order. Then 1 - (1 - a / (w h))^n.
    """
    a = np.pi * eps ** 2 - 4.0 * eps ** 3 * (w + h) / (3.0 * w * h)
    return 1.0 - (1.0 - a / (w * h)) ** n


@pytest.mark.parametrize("eps", [3.0, 8.0])
def test_random_points_score_the_chance_level(eps):
    rng = np.random.default_rng(3)
    n, trials = 300, 40
    scores = [repeatability(_uniform(rng, n), _uniform(rng, n), np.eye(3), (H, W), (H, W), (eps,)).score(eps)
              for _ in range(trials)]
    expected = _expected_chance(n, eps)
    # std of the mean ~ sqrt(p (1 - p) / 600 / 40): 0.001 (eps 3), 0.0025 (eps 8)
    assert np.mean(scores) == pytest.approx(expected, abs=max(0.004, 4 * np.sqrt(expected * (1 - expected) / (2 * n * trials))))
    assert 0.02 < expected < 0.2


def test_chance_level_grows_with_density():
    rng = np.random.default_rng(4)
    lo = np.mean([repeatability(_uniform(rng, 100), _uniform(rng, 100), np.eye(3), (H, W), (H, W)).score(8.0)
                  for _ in range(20)])
    hi = np.mean([repeatability(_uniform(rng, 1000), _uniform(rng, 1000), np.eye(3), (H, W), (H, W)).score(8.0)
                  for _ in range(5)])
    assert lo == pytest.approx(_expected_chance(100, 8.0), abs=0.01)
    assert hi == pytest.approx(_expected_chance(1000, 8.0), abs=0.01)


def test_points_outside_the_shared_view_are_not_counted():
    T = np.array([[1.0, 0, 100.0], [0, 1.0, 0], [0, 0, 1.0]])   # image 2 = image 1 moved 100 px right
    rng = np.random.default_rng(5)
    shared = np.stack([rng.uniform(10, 500, 30), rng.uniform(10, 470, 30)], axis=1)  # x + 100 stays < 640
    lost1 = np.stack([rng.uniform(560, 630, 20), rng.uniform(10, 470, 20)], axis=1)   # warps to x > 640
    lost2 = np.stack([rng.uniform(0, 90, 25), rng.uniform(10, 470, 25)], axis=1)      # H^-1 gives x < 0
    xy1 = np.concatenate([shared, lost1])
    xy2 = np.concatenate([warp_points(shared, T), lost2])
    r = repeatability(xy1, xy2, T, (H, W), (H, W))
    assert r.n_shared == (30, 30)
    assert r.score(1.0) == pytest.approx(1.0)
    # Unrepeated points inside the shared view do count against the score.
    extra = np.array([[300.0, 240.0]])
    r2 = repeatability(np.concatenate([xy1, extra]), xy2, T, (H, W), (H, W))
    assert r2.n_shared == (31, 30)
    assert r2.score(3.0) == pytest.approx(60 / 61)


def test_no_shared_point_gives_none_and_is_left_out_of_the_mean():
    T = np.array([[1.0, 0, 1000.0], [0, 1.0, 0], [0, 0, 1.0]])
    r = repeatability(np.array([[10.0, 10.0]]), np.array([[5.0, 5.0]]), T, (H, W), (H, W))
    assert r.n_shared == (0, 0) and r.score(3.0) is None
    ok = repeatability(np.array([[10.0, 10.0]]), np.array([[10.0, 10.0]]), np.eye(3), (H, W), (H, W))
    assert mean_repeatability([r, ok], (3.0,)) == {3.0: 1.0}


def test_empty_detections():
    r = repeatability(np.zeros((0, 2)), np.array([[10.0, 10.0]]), np.eye(3), (H, W), (H, W))
    assert r.n_shared == (0, 1) and r.score(3.0) == 0.0


def test_corner_error_of_hand_made_homographies():
    shape = (H, W)
    T5 = np.array([[1.0, 0, 5.0], [0, 1.0, 0], [0, 0, 1.0]])
    T34 = np.array([[1.0, 0, 3.0], [0, 1.0, 4.0], [0, 0, 1.0]])
    assert corner_error(T5, T5, shape) == pytest.approx(0.0)
    assert corner_error(np.eye(3), T5, shape) == pytest.approx(5.0)
    assert corner_error(T34, np.eye(3), shape) == pytest.approx(5.0)
    # A rotation by theta about the image centre moves each corner by 2 R sin(theta / 2).
    th = np.deg2rad(10.0)
    c = np.array([(W - 1) / 2, (H - 1) / 2])
    Rm = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    Rot = np.eye(3)
    Rot[:2, :2], Rot[:2, 2] = Rm, c - Rm @ c
    assert corner_error(Rot, np.eye(3), shape) == pytest.approx(2 * np.hypot(*c) * np.sin(th / 2))
    # Scale and sign of H do not matter.
    assert corner_error(-3.0 * T5, T5, shape) == pytest.approx(0.0)
    assert corner_error(None, T5, shape) == float("inf")
    assert corner_error(np.full((3, 3), np.nan), T5, shape) == float("inf")


def test_homography_accuracy_counts_errors_at_or_below_eps():
    acc = homography_accuracy([0.5, 1.0, 2.9, 5.0, 8.0, 9.0, float("inf"), 3.0])
    assert acc == {1.0: 2 / 8, 3.0: 4 / 8, 8.0: 6 / 8}
    assert homography_accuracy([]) == {1.0: None, 3.0: None, 8.0: None}


def test_warp_points_and_inside():
    Hm = np.array([[1.0, 0, 0], [0, 1.0, 0], [1.0, 0, 0]])  # x = 0 maps to infinity
    w = warp_points(np.array([[0.0, 5.0], [2.0, 4.0]]), Hm)
    assert np.all(np.isnan(w[0])) and np.allclose(w[1], [1.0, 2.0])
    assert list(inside(np.array([[-0.5, 0], [639.5, 479.5], [639.6, 0], [np.nan, 1]]), (H, W))) == [True, True, False, False]


def test_find_homography_recovers_a_known_one_and_fails_on_too_few_points():
    rng = np.random.default_rng(6)
    Hm = _homography()
    src = _uniform(rng, 50)
    dst = warp_points(src, Hm)
    dst[:10] += rng.uniform(20, 40, (10, 2))     # outliers
    est, mask = find_homography(src, dst)
    assert corner_error(est, Hm, (H, W)) < 1e-3
    assert mask[10:].all() and not mask[:10].any()
    assert find_homography(src[:3], dst[:3])[0] is None


def test_bad_inputs_are_named():
    with pytest.raises(InputError, match=r"xy1: expected keypoints \(N, 2\), got shape \(4, 3\)"):
        repeatability(np.zeros((4, 3)), np.zeros((4, 2)), np.eye(3), (H, W), (H, W))
    with pytest.raises(InputError, match="H_1to2: expected a finite"):
        repeatability(np.zeros((4, 2)), np.zeros((4, 2)), np.eye(2), (H, W), (H, W))


def test_only_shared_view_points_can_repeat_a_point():
    """A shared-view point whose only neighbour lies just outside the shared view is not repeated:
    image 2 = image 1 moved 100 px right, so image-1 points right of x = 539.5 are not shared."""
    T = np.array([[1.0, 0, 100.0], [0, 1.0, 0], [0, 0, 1.0]])
    # image 1: one point just outside (x 540 -> 640 in image 2, past its last pixel centre 639.5 + 0)
    out1 = np.array([[540.0, 200.0]])
    # image 2: one point just inside whose H^-1 (x 539.4) is 0.6 px from out1 (within every eps)
    in2 = np.array([[639.4, 200.0]])
    r = repeatability(out1, in2, T, (H, W), (H, W))
    assert r.n_shared == (0, 1)
    assert r.repeated[1.0] == r.repeated[8.0] == (0, 0)
    # the same the other way round: an image-2 point just outside (H^-1 x < -0.5) cannot repeat
    out2 = np.array([[99.4, 50.0]])
    in1 = np.array([[0.0, 50.0]])       # warps to x 100, 0.6 px from out2
    r = repeatability(in1, out2, T, (H, W), (H, W))
    assert r.n_shared == (1, 0)
    assert r.repeated[8.0] == (0, 0)
    # just inside on both sides, they repeat each other
    r = repeatability(np.array([[539.4, 200.0]]), np.array([[639.0, 200.0]]), T, (H, W), (H, W))
    assert r.n_shared == (1, 1) and r.repeated[1.0] == (1, 1)


@pytest.mark.parametrize("eps", [1.0, 3.0, 5.0])
def test_a_point_exactly_eps_away_is_repeated(eps):
    rng = np.random.default_rng(6)
    xy1 = np.round(_uniform(rng, 50, 600, 440)) + 20
    off = np.array([3.0, 4.0]) * eps / 5.0 if eps == 5.0 else np.array([eps, 0.0])
    r = repeatability(xy1, xy1 + off, np.eye(3), (H, W), (H, W), eps_px=(eps, np.nextafter(eps, 0)))
    assert r.score(eps) == 1.0
    assert r.score(float(np.nextafter(eps, 0))) == 0.0


def test_inside_bounds_on_both_axes_and_colour_shapes():
    pts = np.array([[0, -0.5], [0, -0.6], [0, 479.5], [0, 479.6], [-0.6, 0], [639.5, 479.5]])
    expect = [True, False, True, False, False, True]
    assert list(inside(pts, (H, W))) == expect
    assert list(inside(pts, (H, W, 3))) == expect              # (H, W, channels) as image shapes come
    from fpc_ros.eval.repeatability import image_corners
    np.testing.assert_array_equal(image_corners((H, W, 3)), [[0, 0], [W - 1, 0], [W - 1, H - 1], [0, H - 1]])
    assert corner_error(np.eye(3)[:2], np.eye(3), (H, W)) == float("inf")       # not a (3, 3) estimate
    assert mean_repeatability([], (3.0,)) == {3.0: None}


def test_corner_error_of_an_estimate_sending_a_corner_to_infinity_is_inf():
    Hinf = np.array([[1.0, 0, 0], [0, 1.0, 0], [1.0, 0, 0]])   # x = 0 (two corners) maps to infinity
    assert corner_error(Hinf, np.eye(3), (H, W)) == float("inf")

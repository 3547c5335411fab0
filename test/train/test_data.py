"""Crops, targets, teacher, homographies and the validation repeatability."""
import numpy as np
import pytest

pytest.importorskip("torch")

from fpc_ros.errors import DatasetError, InputError  # noqa: E402
from fpc_ros.train.data import CropConfig, TeacherCrops, WarpedPairs, points_mask, random_crop  # noqa: E402
from fpc_ros.train.homography import random_homography, warp_points  # noqa: E402
from fpc_ros.train.repeatability import repeatability  # noqa: E402
from fpc_ros.train.teacher import (TeacherConfig, adapted_response, keypoints_from_response,  # noqa: E402
                                   load_labels, make_labels, save_labels)


def test_points_mask_peaks_at_one():
    m = points_mask(np.array([[10.0, 5.0], [30.2, 20.7]]), 32, 48, 1.0)
    assert m.shape == (32, 48) and m[5, 10] == pytest.approx(1.0) and m[21, 30] == pytest.approx(1.0)
    assert m[0, 40] == 0.0


@pytest.mark.parametrize("shape", [(120, 200), (200, 120)])
def test_random_crop_moves_points_with_pixels(shape):
    rng = np.random.default_rng(0)
    img = np.zeros(shape, np.uint8)
    xy = rng.uniform(20, np.array(shape[::-1]) - 20, (15, 2)).round()
    for x, y in xy.astype(int):
        img[y - 1:y + 2, x - 1:x + 2] = 255
    for seed in range(5):
        crop, pts = random_crop(img, xy.astype(np.float32), np.random.default_rng(seed), CropConfig(64, 96))
        assert crop.shape == (64, 96)
        for x, y in np.rint(pts).astype(int):
            assert crop[max(0, y - 1):y + 2, max(0, x - 1):x + 2].max() > 100


def test_datasets_shapes():
    rng = np.random.default_rng(1)
    imgs = [rng.integers(0, 255, (100, 140), dtype=np.uint8) for _ in range(3)]
    kps = [rng.uniform(5, 90, (20, 2)).astype(np.float32) for _ in range(3)]
    x, t = TeacherCrops(imgs, kps, CropConfig(64, 96))[0]
    assert x.shape == t.shape == (1, 64, 96) and 0 <= float(x.min()) and float(x.max()) <= 1
    x1, t1, x2, t2, v2, H = WarpedPairs(imgs, kps, CropConfig(64, 96))[1]
    assert x2.shape == v2.shape == (1, 64, 96) and H.shape == (3, 3)


def test_repeatability_protocol():
    rng = np.random.default_rng(2)
    H = random_homography(rng, 200, 150)
    gx, gy = np.meshgrid(np.arange(50, 150, 20.0), np.arange(40, 110, 20.0))
    xy1 = np.stack([gx.ravel(), gy.ravel()], 1)  # 20 px apart: a 5 px shift matches nothing
    xy2 = warp_points(xy1, H)
    assert repeatability(xy1, xy2, H, (150, 200), (150, 200)) == pytest.approx(1.0)
    assert repeatability(xy1, xy2 + 5.0, H, (150, 200), (150, 200)) == pytest.approx(0.0)
    # points that warp outside the other image do not count
    far = np.vstack([xy2, [[-50.0, -50.0]]])
    assert repeatability(xy1, far, H, (150, 200), (150, 200)) == pytest.approx(1.0)


def test_teacher_labels_round_trip(tmp_path):
    import cv2
    img = np.zeros((96, 128), np.uint8)
    cv2.rectangle(img, (30, 30), (90, 70), 255, -1)
    cfg = TeacherConfig(kind="shi", n_homographies=4)
    xy, s = keypoints_from_response(adapted_response(img, cfg, np.random.default_rng(0)), cfg)
    corners = np.array([[30, 30], [90, 30], [90, 70], [30, 70]], float)
    d = np.linalg.norm(xy[:4, None] - corners[None], axis=2).min(1)
    assert (d < 2.5).all(), xy[:4]
    p = tmp_path / "a.png"
    cv2.imwrite(str(p), img)
    path = tmp_path / "labels.npz"
    save_labels(path, make_labels([p], cfg, progress=False))
    lab = load_labels(path)
    assert list(lab) == ["a.png"] and len(lab["a.png"][0]) == len(xy)
    (tmp_path / "bad.npz").write_bytes(b"no")
    with pytest.raises(DatasetError, match="not a label cache written by fpc_make_labels"):
        load_labels(tmp_path / "bad.npz")
    with pytest.raises(InputError, match="n_homographies: must be >= 1"):
        TeacherConfig(n_homographies=0)


def test_soft_maps_follow_the_crop(tmp_path):
    import cv2
    from fpc_ros.train.teacher import load_soft_maps, soft_map
    resp = np.zeros((100, 140), np.float32)
    resp[40, 60] = 4.0
    resp[70, 100] = 1.0
    m = soft_map(resp, np.array([4.0, 1.0], np.float32))
    assert m[40, 60] == 204 and m[70, 100] == 128 and m[0, 0] == 0  # r / (r + r_K), r_K = 1
    img = np.zeros((100, 140), np.uint8)
    img[38:43, 58:63] = 255
    img[68:73, 98:103] = 255
    xy = np.array([[60.0, 40.0], [100.0, 70.0]], np.float32)
    soft = cv2.dilate(m, np.ones((5, 5), np.uint8))
    for seed in range(4):
        crop, pts, t = random_crop(img, xy, np.random.default_rng(seed), CropConfig(64, 96), soft)
        assert t.shape == crop.shape and t.dtype == np.float32 and t.max() <= 1.0
        # the soft target is high exactly where the bright squares went
        assert np.corrcoef((crop > 128).ravel(), (t > 0.3).ravel())[0, 1] > 0.8
    ds = WarpedPairs([img], [xy], CropConfig(64, 96), soft_maps=[soft])
    x1, t1, x2, t2, v2, H = ds[0]
    assert float(t1.max()) > 0.4 and t2.shape == (1, 64, 96)
    # A blurred target keeps its mass where the sharp one was, only spread out
    sharp = TeacherCrops([img], [xy], CropConfig(64, 96), augment=None, soft_maps=[m])[0][1][0].numpy()
    blurred = TeacherCrops([img], [xy], CropConfig(64, 96, soft_blur_px=1.5), augment=None,
                           soft_maps=[m])[0][1][0].numpy()
    assert blurred.max() < sharp.max() and (blurred > 0.01).sum() > (sharp > 0.01).sum()
    peak = np.unravel_index(np.argmax(sharp), sharp.shape)
    assert np.unravel_index(np.argmax(blurred), blurred.shape) == peak
    path = tmp_path / "old.npz"
    np.savez(path, names=np.array(["a.png"]), offsets=np.array([0, 0]), xy=np.zeros((0, 2)), score=np.zeros(0))
    with pytest.raises(DatasetError, match="no soft target maps"):
        load_soft_maps(path)


def test_crop_harris_targets_are_corners_of_the_crop_itself():
    """target_source 'crop_harris': the target's blobs sit on Harris corners of the crop as the network
    sees it (after the random scale), not on the native photo's labels."""
    import cv2
    from fpc_ros.train.data import CropConfig, TeacherCrops, crop_harris_points, synthetic_images
    imgs = synthetic_images(2, 256, 352, seed=4)
    cfg = CropConfig(height=96, width=128, target_sigma_px=1.5, target_source="crop_harris", crop_density=2e-3,
                     scale_range=(0.6, 0.6))
    no_labels = [np.zeros((0, 2), np.float32)] * 2
    ds = TeacherCrops(imgs, no_labels, cfg, augment=None, seed=1)
    x, t = ds[0]
    crop = np.rint(x[0].numpy() * 255).astype(np.uint8)
    pts = crop_harris_points(crop, cfg)
    assert 5 <= len(pts) <= round(2e-3 * 96 * 128)
    assert float(t.max()) == 1.0
    ix, iy = np.rint(pts[:, 0]).astype(int), np.rint(pts[:, 1]).astype(int)
    assert np.all(t[0].numpy()[iy, ix] > 0.99)            # a blob peak at every corner
    # and the corners are Harris maxima of this crop
    r = cv2.cornerHarris(crop.astype(np.float32) / 255, 3, 3, 0.04)
    assert np.all(r[iy, ix] >= cv2.dilate(r, np.ones((3, 3), np.uint8))[iy, ix] - 1e-9)
    with pytest.raises(ValueError, match="target_source: 'sift' is not one of labels, crop_harris"):
        CropConfig(target_source="sift")

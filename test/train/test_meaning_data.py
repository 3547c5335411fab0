"""fpc_ros.train.data: the target blobs and the crop datasets' seeding, on W != H and distinct points."""
import numpy as np
import pytest

from fpc_ros.train import data


def test_points_mask_puts_a_unit_gaussian_at_column_x_row_y():
    h, w, sigma = 21, 33, 1.5
    xy = np.array([[5.4, 14.6], [25.0, 3.2]])
    m = data.points_mask(xy, h, w, sigma)
    assert m.shape == (h, w) and m.dtype == np.float32
    assert m[15, 5] == pytest.approx(1.0, abs=1e-5) and m[3, 25] == pytest.approx(1.0, abs=1e-5)
    # one pixel off the centre along each axis: exp(-1 / (2 sigma^2)); two: exp(-4 / (2 sigma^2))
    g1, g2 = np.exp(-1 / (2 * sigma ** 2)), np.exp(-4 / (2 * sigma ** 2))
    for dy, dx, g in ((0, 1, g1), (1, 0, g1), (0, -2, g2), (-2, 0, g2), (1, 1, g1 * g1),
                      (0, 4, np.exp(-16 / (2 * sigma ** 2)))):
        assert m[15 + dy, 5 + dx] == pytest.approx(g, rel=1e-3), (dy, dx)
    assert m.max() <= 1.0 and m[10, 16] == pytest.approx(0.0, abs=1e-6)


def test_points_mask_without_blur_and_points_off_the_image_clip_to_its_edge():
    m = data.points_mask(np.array([[2.4, 1.6], [40.0, -3.0], [-1.0, 30.0]]), 10, 20, 0.0)
    assert m.sum() == 3 and m[2, 2] == 1 and m[0, 19] == 1 and m[9, 0] == 1
    assert data.points_mask(np.zeros((0, 2)), 10, 20, 2.0).sum() == 0


def test_crops_differ_by_epoch_and_index_and_repeat_with_both():
    imgs = data.synthetic_images(1, 96, 128, seed=1) * 2     # the same photo twice: only the index differs
    kps = [np.array([[30.0, 40.0], [60.0, 50.0]])] * 2
    crop = data.CropConfig(height=64, width=96)
    ds = data.TeacherCrops(imgs, kps, crop, augment=None, seed=3)
    a0 = ds[0][0]
    assert np.array_equal(a0, ds[0][0])
    ds.epoch = 1
    a1 = ds[0][0]
    assert not np.array_equal(a0, a1)
    ds.epoch = 0
    assert np.array_equal(a0, ds[0][0]) and not np.array_equal(a0, ds[1][0])
    other = data.TeacherCrops(imgs, kps, crop, augment=None, seed=4)
    assert not np.array_equal(a0, other[0][0])


def test_warped_pairs_target_two_is_target_one_moved_by_h():
    imgs = data.synthetic_images(1, 96, 128, seed=2)
    kps = [np.array([[40.0, 30.0], [70.0, 45.0], [55.0, 60.0]])]
    crop = data.CropConfig(height=64, width=96, target_sigma_px=0.0)
    ds = data.WarpedPairs(imgs, kps, crop, augment=None, seed=0)
    for i in range(3):
        ds.epoch = i
        img1, t1, img2, t2, valid2, H = (x.numpy() for x in ds[0])
        assert t1.shape == t2.shape == valid2.shape == (1, 64, 96)
        p1 = np.argwhere(t1[0] > 0.5)[:, ::-1].astype(float)      # (x, y)
        p2 = np.argwhere(t2[0] > 0.5)[:, ::-1].astype(float)
        q = np.c_[p1, np.ones(len(p1))] @ H.T
        q = q[:, :2] / q[:, 2:]
        for p in p2:                                               # every view-2 point is a warped view-1 one
            assert np.min(np.linalg.norm(q - p, axis=1)) <= 1.5      # both rounded to whole pixels
        assert np.all(valid2[0][np.rint(p2[:, 1]).astype(int), np.rint(p2[:, 0]).astype(int)] > 0)

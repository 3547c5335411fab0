"""fpc_ros.train.geometry: correspondence maps against a per-pixel pinhole reference, and their helpers.

Non-degenerate on purpose: W != H, fx != fy, cx != cy, a second camera with its own K, relative poses
with rotations about skew axes (not their own transposes) and non-zero offsets, a tilted plane.
"""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from fpc_ros.train import geometry as geo

W, H = 13, 8
K_A = np.array([[9.0, 0, 6.3], [0, 7.5, 3.2], [0, 0, 1]])
K_B = np.array([[8.2, 0, 5.6], [0, 9.1, 4.1], [0, 0, 1]])


def _T(rotvec, t):
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = Rotation.from_rotvec(rotvec).as_matrix(), t
    return T


def _plane_depth():
    ys, xs = np.mgrid[0:H, 0:W]
    return (6.0 + 0.05 * xs + 0.12 * ys).astype(np.float32)


def _reference(depth_a, K, T_wa, depth_b, T_wb, rel, Kb):
    out = np.full((H, W, 2), np.nan)
    T_ba = np.linalg.inv(T_wb) @ T_wa
    for y in range(H):
        for x in range(W):
            z = float(depth_a[y, x])
            if not np.isfinite(z):
                continue
            P = z * np.linalg.inv(K) @ np.array([x, y, 1.0])
            Q = T_ba[:3, :3] @ P + T_ba[:3, 3]
            if Q[2] <= 1e-3:
                continue
            u, v = (Kb @ (Q / Q[2]))[:2]
            if not (0 <= u <= W - 1 and 0 <= v <= H - 1):
                continue
            if depth_b[int(round(v)), int(round(u))] < Q[2] * (1 - rel):
                continue
            out[y, x] = (u, v)
    return out


POSES = [(_T([0.01, -0.02, 0.03], [0.4, -0.1, 0.2]), _T([-0.02, 0.05, 0.01], [0.7, 0.2, -0.1])),
         (_T([0.3, 0.2, -0.4], [1.0, 2.0, -1.0]), _T([0.32, 0.17, -0.35], [1.3, 2.1, -0.9]))]


@pytest.mark.parametrize("poses", POSES)
@pytest.mark.parametrize("two_k", [False, True])
def test_correspondence_is_the_pinhole_projection_of_each_pixel(poses, two_k):
    T_wa, T_wb = poses
    d = _plane_depth()
    Kb = K_B if two_k else None
    got = geo.correspondence(d, K_A, T_wa, np.full((H, W), np.inf, np.float32), T_wb, K_b=Kb)
    ref = _reference(d, K_A, T_wa, np.full((H, W), np.inf), T_wb, 0.03, K_B if two_k else K_A)
    assert got.shape == (H, W, 2) and got.dtype == np.float32
    assert np.array_equal(np.isnan(got[..., 0]), np.isnan(ref[..., 0]))
    assert np.isfinite(ref[..., 0]).sum() > 20 and np.isnan(ref[..., 0]).sum() > 3
    assert np.allclose(got, ref, atol=1e-4, equal_nan=True)


def test_occlusion_hides_only_points_clearly_behind_b_surface():
    T_wa, T_wb = POSES[0]
    d = _plane_depth()
    free = geo.correspondence(d, K_A, T_wa, np.full((H, W), np.inf, np.float32), T_wb)
    # b's surface at a depth between the nearest and the farthest projected point: part hidden
    zb = np.full((H, W), 6.6, np.float32)
    for rel in (0.03, 0.1):
        got = geo.correspondence(d, K_A, T_wa, zb, T_wb, occlusion_rel=rel)
        ref = _reference(d, K_A, T_wa, zb, T_wb, rel, K_A)
        assert np.array_equal(np.isnan(got[..., 0]), np.isnan(ref[..., 0])), rel
        hidden = np.isfinite(free[..., 0]) & np.isnan(got[..., 0])
        assert 0 < hidden.sum() < np.isfinite(free[..., 0]).sum()
    # b's surface near or far pixel by pixel: the test reads b's depth at the nearest pixel (row v, column u)
    zb = np.where(np.random.default_rng(0).random((H, W)) < 0.5, 1.0, np.inf).astype(np.float32)
    for poses in POSES:
        got = geo.correspondence(d, K_A, poses[0], zb, poses[1])
        ref = _reference(d, K_A, poses[0], zb, poses[1], 0.03, K_A)
        assert np.array_equal(np.isnan(got[..., 0]), np.isnan(ref[..., 0]))


def test_the_sky_and_points_behind_b_have_no_correspondence():
    K = np.array([[8.0, 0, 6.0], [0, 4.0, 4.0], [0, 0, 1]])   # exact in binary: pixels map onto themselves
    d = np.full((H, W), 4.0, np.float32)
    d[2, 3] = np.inf
    got = geo.correspondence(d, K, np.eye(4), np.full((H, W), np.inf, np.float32), _T([0, 0, 0], [0, 0, 50.0]))
    assert np.isnan(got).all()          # b is 50 m ahead: every point behind it
    got = geo.correspondence(d, K, np.eye(4), np.full((H, W), np.inf, np.float32), np.eye(4))
    ok = np.isfinite(got[..., 0])
    assert not ok[2, 3] and ok.sum() == H * W - 1     # the last row and column included
    ys, xs = np.mgrid[0:H, 0:W]
    assert np.array_equal(got[ok], np.stack([xs, ys], -1)[ok].astype(np.float32))


def test_a_window_is_that_part_of_the_whole_map():
    T_wa, T_wb = POSES[1]
    d = _plane_depth()
    zb = np.full((H, W), np.inf, np.float32)
    full = geo.correspondence(d, K_A, T_wa, zb, T_wb, K_b=K_B)
    part = geo.correspondence(d, K_A, T_wa, zb, T_wb, window=(3, 2, 7, 4), K_b=K_B)
    assert part.shape == (4, 7, 2)
    assert np.allclose(part, full[2:6, 3:10], equal_nan=True)


def test_invert_map_sends_each_pixel_back():
    # view 1 (6 x 10) shifted by (+2.6, -0.9) px, nearest (+3, -1) into view 2 (7 x 11)
    h1, w1 = 6, 10
    ys, xs = np.mgrid[0:h1, 0:w1].astype(np.float32)
    m12 = np.stack([xs + 2.6, ys - 0.9], -1)
    m12[0, 0] = np.nan
    inv = geo.invert_map(m12, (7, 11))
    assert inv.shape == (7, 11, 2)
    for v in range(7):
        for u in range(11):
            x, y = u - 3, v + 1
            if 0 <= x < w1 and 0 <= y < h1 and (x, y) != (0, 0):
                assert tuple(inv[v, u]) == (x, y), (u, v)
            else:
                assert np.isnan(inv[v, u]).all(), (u, v)


def test_lookup_takes_x_as_column_and_y_as_row_at_the_nearest_pixel():
    h, w = 5, 9
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
    m = np.stack([100 + xs, 200 + ys], -1)
    xy = np.array([[7.4, 1.6], [0.0, 4.0], [8.0, 0.0], [8.6, 1.0], [2.0, 4.6], [-0.6, 1.0], [3.0, -0.4]])
    got = geo.lookup(m, xy)
    assert np.allclose(got[:3], [[107, 202], [100, 204], [108, 200]])
    assert np.isnan(got[3:6]).all() and np.allclose(got[6], [103, 200])
    assert geo.lookup(m, np.zeros((0, 2))).shape == (0, 2)


def test_repeatable_is_within_eps_of_the_correspondence():
    h, w = 6, 12
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
    m = np.stack([xs + 3.0, ys + 1.0], -1)
    m[:, 10:] = np.nan
    xy1 = np.array([[1.0, 1.0], [4.0, 2.0], [6.0, 3.0], [10.0, 2.0]])
    xy2 = np.array([[4.0, 2.0 + 1.5], [7.0, 3.0 + 1.5001], [9.0, 4.0], [0.0, 5.0], [11.0, 0.0]])
    rep, has = geo.repeatable(xy1, xy2, m, eps_px=1.5)
    assert has.tolist() == [True, True, True, False]
    assert rep.tolist() == [True, False, True, False]
    rep, _ = geo.repeatable(xy1, np.zeros((0, 2)), m, 1.5)
    assert not rep.any()

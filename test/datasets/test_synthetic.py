"""Generated sequences: layouts round trip, determinism, exact ground truth, distortion, bad input."""
import cv2
import numpy as np
import pytest

from fpc_ros.core.calibration import Rectifier
from fpc_ros.core.geometry import rotation_angle, se3_inverse
from fpc_ros.datasets.euroc import read_euroc
from fpc_ros.datasets.kitti import read_kitti
from fpc_ros.datasets.synthetic import (SyntheticConfig, main, render_sequence, rectified_view, write_sequence)
from fpc_ros.datasets.raycast import RayGrid, render_view
from fpc_ros.errors import DatasetError, InputError

TINY = dict(n_frames=6, width=160, height=96)


def _frames(seq):
    return [(s, left.copy(), right.copy()) for s, left, right in seq.frames()]


def _same_calib(a, b, tol=1e-9):
    for ca, cb in ((a.left, b.left), (a.right, b.right)):
        assert (ca.width, ca.height) == (cb.width, cb.height)
        for f in ("K", "R", "P"):
            np.testing.assert_allclose(getattr(ca, f), getattr(cb, f), rtol=0, atol=tol, err_msg=f)
        np.testing.assert_allclose(ca.D[:4], cb.D[:4], rtol=0, atol=tol)
        assert not np.any(ca.D[4:]) and not np.any(cb.D[4:])


# --- layouts ------------------------------------------------------------------------------------
def test_car_kitti_round_trip(car_seq_small, write_cached):
    root = write_cached("car", "kitti", n_frames=40, width=620, height=188)
    back = read_kitti(root, "00")
    seq = car_seq_small
    _same_calib(seq.calib, back.calib)
    assert back.calib.is_rectified and abs(back.calib.baseline_m - 0.54) < 1e-9
    np.testing.assert_array_equal(back.stamps_ns, seq.stamps_ns)
    np.testing.assert_allclose(back.ground_truth.T_world_cam, seq.ground_truth.T_world_cam, rtol=0, atol=1e-9)
    for (s0, l0, r0), (s1, l1, r1) in zip(seq.frames(), back.frames()):
        assert s0 == s1
        np.testing.assert_array_equal(l0, l1)
        np.testing.assert_array_equal(r0, r1)


def test_drone_euroc_round_trip(drone_seq_small, write_cached):
    root = write_cached("drone", None, n_frames=40, width=376, height=240)
    assert (root / "mav0" / "state_groundtruth_estimate0" / "data.csv").is_file()
    back = read_euroc(root)
    seq = drone_seq_small
    assert back.skipped == []
    _same_calib(seq.calib, back.calib)
    assert back.calib.left.distortion_model == "plumb_bob" and not back.calib.is_rectified
    assert abs(back.calib.left.D[0] + 0.2834) < 1e-3
    np.testing.assert_array_equal(back.stamps_ns, seq.stamps_ns)
    np.testing.assert_allclose(back.ground_truth.T_world_cam, seq.ground_truth.T_world_cam, rtol=0, atol=1e-9)
    n = 0
    for (s0, l0, r0), (s1, l1, r1) in zip(seq.frames(), back.frames()):
        assert s0 == s1
        np.testing.assert_array_equal(l0, l1)
        np.testing.assert_array_equal(r0, r1)
        n += 1
    assert n == 40
    # the body ground truth is denser than the frames (200 Hz) and is T_world_cam0 inv(T_body_cam0)
    rows = (root / "mav0" / "state_groundtruth_estimate0" / "data.csv").read_text().splitlines()[1:]
    assert len(rows) == 39 * 10 + 1


def test_car_euroc_and_drone_kitti_layouts(tmp_path, render_cached):
    car = render_cached("car", **TINY)
    back = read_euroc(write_sequence(car, tmp_path / "car_euroc", "euroc"))
    np.testing.assert_allclose(back.ground_truth.T_world_cam, car.ground_truth.T_world_cam, rtol=0, atol=1e-9)
    assert abs(back.calib.baseline_m - 0.54) < 1e-9
    for (_, l0, r0), (_, l1, r1) in zip(car.frames(), back.frames()):
        np.testing.assert_array_equal(l0, l1)
        np.testing.assert_array_equal(r0, r1)
    # KITTI holds rectified images: a drone sequence is rectified, its GT is the rectified left camera's
    drone = render_cached("drone", **TINY)
    back = read_kitti(write_sequence(drone, tmp_path / "drone_kitti", "kitti"), "00")
    calib, gt, frames = rectified_view(drone)
    np.testing.assert_allclose(back.calib.K_rect, drone.calib.K_rect, rtol=0, atol=1e-9)
    np.testing.assert_allclose(back.ground_truth.T_world_cam, gt.T_world_cam, rtol=0, atol=1e-9)
    R_rect = gt.T_world_cam[0, :3, :3].T @ drone.ground_truth.T_world_cam[0, :3, :3]
    np.testing.assert_allclose(R_rect, drone.calib.left.R, atol=1e-9)
    for (_, l0, r0), (_, l1, r1) in zip(frames, back.frames()):
        np.testing.assert_array_equal(l0, l1)
        np.testing.assert_array_equal(r0, r1)


# --- determinism --------------------------------------------------------------------------------
@pytest.mark.parametrize("kind", ["car", "drone"])
def test_deterministic_by_seed(kind):
    cfg = SyntheticConfig(kind=kind, noise_sigma=2.0, brightness_jitter=0.1, **TINY)
    a, b = render_sequence(cfg), render_sequence(cfg)
    fa = _frames(a)
    # any order gives the same frames: noise and brightness are seeded per frame
    for i in (4, 1, 3):
        f = b.render(i)
        np.testing.assert_array_equal(f.left, fa[i][1])
        np.testing.assert_array_equal(f.right, fa[i][2])
    np.testing.assert_array_equal(a.ground_truth.T_world_cam, b.ground_truth.T_world_cam)
    # a longer sequence with the same seed starts with the same frames and poses
    longer = render_sequence(SyntheticConfig(kind=kind, noise_sigma=2.0, brightness_jitter=0.1,
                                             **dict(TINY, n_frames=30)))
    np.testing.assert_array_equal(longer.ground_truth.T_world_cam[:6], a.ground_truth.T_world_cam)
    np.testing.assert_array_equal(longer.render(2).left, fa[2][1])
    other = render_sequence(SyntheticConfig(kind=kind, seed=1, **TINY))
    assert np.abs(other.render(0).left.astype(int) - fa[0][1]).mean() > 10
    assert not np.allclose(other.ground_truth.T_world_cam, a.ground_truth.T_world_cam)


def test_culling_matches_brute_force(render_cached):
    for kind in ("car", "drone"):
        seq = render_cached(kind, **TINY)
        r = seq.renderer
        for i in (0, 5):
            T = r.T_world_cam0[i]
            fast, dfast = render_view(r.scene, T, r.grid_left)
            slow, dslow = render_view(r.scene, T, r.grid_left, cull=False)
            np.testing.assert_array_equal(fast, slow)
            np.testing.assert_array_equal(dfast, dslow)


def test_edge_antialiasing_converges():
    """Edge-adaptive supersampling: s = 2 is closer to s = 4 than no antialiasing is; depth is unchanged."""
    out = [render_sequence(SyntheticConfig(kind="car", supersample=s, blur_sigma_px=0, **TINY)).render(3)
           for s in (1, 2, 4)]
    d1 = np.abs(out[0].left.astype(float) - out[2].left).mean()
    d2 = np.abs(out[1].left.astype(float) - out[2].left).mean()
    assert d2 < 0.6 * d1 and d1 > 0.2
    np.testing.assert_array_equal(out[0].depth_left, out[2].depth_left)


# --- images and motion are plausible ------------------------------------------------------------
def test_images_textured_and_depth_in_range(car_seq_small, drone_seq_small):
    for seq, (zlo, zhi), sky_ok in ((car_seq_small, (1.0, 100.0), True), (drone_seq_small, (0.3, 16.0), False)):
        for i in (0, 20, 39):
            f = seq.render(i)
            for img, depth in ((f.left, f.depth_left), (f.right, f.depth_right)):
                finite = np.isfinite(depth)
                assert finite.all() or sky_ok
                assert finite.mean() > 0.75  # mostly scene, not sky
                d = depth[finite]
                assert zlo <= d.min() and d.max() <= zhi, (d.min(), d.max())
                assert 40 < img.mean() < 215 and img.std() > 20
                # no flat patch: every 16x16 block with scene in it has texture
                h, w = img.shape
                blocks = img[: h // 16 * 16, : w // 16 * 16].reshape(h // 16, 16, w // 16, 16).std(axis=(1, 3))
                assert np.quantile(blocks, 0.05) > 1.5


def test_motion_presets():
    car = render_sequence(SyntheticConfig(kind="car", n_frames=300, width=64, height=32))
    T = car.ground_truth.T_world_cam
    dt = 0.1
    v = np.linalg.norm(np.diff(T[:, :3, 3], axis=0), axis=1) / dt
    assert 8.0 < v.min() and v.max() < 12.5
    yaw = [rotation_angle(T[i, :3, :3].T @ T[i + 1, :3, :3]) for i in range(len(T) - 1)]
    assert max(yaw) < np.radians(4.0)  # per 0.1 s
    total_turn = rotation_angle(T[0, :3, :3].T @ T[-1, :3, :3])
    assert total_turn > np.radians(15)  # it does turn within 30 s
    # optical y axis stays close to world down: yaw-dominant, gentle slopes
    down = T[:, :3, 1] @ np.array([0, 0, -1.0])
    assert down.min() > np.cos(np.radians(5))

    drone = render_sequence(SyntheticConfig(kind="drone", n_frames=600, width=64, height=40))
    T = drone.ground_truth.T_world_cam
    v = np.linalg.norm(np.diff(T[:, :3, 3], axis=0), axis=1) * 20
    assert 0.5 < v.mean() < 1.5 and v.max() < 2.2
    w = np.array([rotation_angle(T[i, :3, :3].T @ T[i + 1, :3, :3]) for i in range(len(T) - 1)]) * 20
    assert np.degrees(w.max()) < 60 and np.degrees(w.mean()) > 5
    # 6-DoF: it moves along all three axes and rolls / pitches
    assert np.all(np.ptp(T[:, :3, 3], axis=0) > 0.5)


# --- exact ground truth -------------------------------------------------------------------------
def _backproject(K, D, uv, z):
    """Raw pixels (N, 2) with z-depth (N,) -> points (N, 3) in that camera."""
    xn = cv2.undistortPointsIter(uv.reshape(-1, 1, 2).astype(np.float64), K, D, None, None,
                                 (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)).reshape(-1, 2)
    return np.column_stack([xn * z[:, None], z])


def _smooth_interior(depth, tol=0.02):
    """Pixels whose 5x5 neighbourhood is one smooth surface (no depth edge)."""
    d = np.where(np.isfinite(depth), depth, 1e6).astype(np.float32)
    lo = cv2.erode(d, np.ones((5, 5), np.uint8))
    hi = cv2.dilate(d, np.ones((5, 5), np.uint8))
    return (hi - lo < tol * d) & np.isfinite(depth)


@pytest.mark.parametrize("kind", ["car", "drone"])
def test_ground_truth_projects_onto_the_rendered_surface(kind, car_seq_small, drone_seq_small):
    seq = car_seq_small if kind == "car" else drone_seq_small
    r = seq.renderer
    rng = np.random.default_rng(0)
    for i in (3, 30):
        f = seq.render(i)
        T_r_l = se3_inverse(seq.ground_truth.T_world_cam[i] @ r.T_left_right) @ seq.ground_truth.T_world_cam[i]
        np.testing.assert_allclose(f.T_world_left, seq.ground_truth.T_world_cam[i])
        ok = _smooth_interior(f.depth_left)
        ok[:8], ok[-8:], ok[:, :8], ok[:, -8:] = False, False, False, False
        vv, uu = np.nonzero(ok)
        pick = rng.choice(len(uu), 400, replace=False)
        uv = np.column_stack([uu[pick], vv[pick]]).astype(np.float64)
        z = f.depth_left[vv[pick], uu[pick]].astype(np.float64)
        X_l = _backproject(r.K0, r.D0, uv, z)
        X_r = X_l @ T_r_l[:3, :3].T + T_r_l[:3, 3]
        uv_r, _ = cv2.projectPoints(X_r, np.zeros(3), np.zeros(3), r.K1, r.D1)
        uv_r = uv_r.reshape(-1, 2)
        h, w = f.depth_right.shape
        inside = (uv_r[:, 0] > 3) & (uv_r[:, 0] < w - 4) & (uv_r[:, 1] > 3) & (uv_r[:, 1] < h - 4)
        ui, vi = np.rint(uv_r[inside]).astype(int).T
        zr = f.depth_right[vi, ui]
        visible = np.abs(zr - X_r[inside, 2]) < 0.02 * X_r[inside, 2]  # not occluded in the right view
        assert visible.mean() > 0.8
        # the world point lands on the surface the renderer drew (depth agrees to rounding of the pixel)
        err = np.abs(zr[visible] - X_r[inside][visible, 2]) / X_r[inside][visible, 2]
        assert np.median(err) < 2e-3
        # and it looks the same from both cameras (photometric consistency at sub-pixel positions)
        right = f.right.astype(np.float32)
        sampled = cv2.remap(right, uv_r[inside][visible, 0].astype(np.float32).reshape(-1, 1),
                            uv_r[inside][visible, 1].astype(np.float32).reshape(-1, 1), cv2.INTER_LINEAR).ravel()
        left = f.left[uv[inside][visible, 1].astype(int), uv[inside][visible, 0].astype(int)].astype(np.float32)
        assert np.median(np.abs(sampled - left)) < 4.0
        if kind == "car":  # rectified pinhole pair: disparity = fx b / Z on the same row
            disp = uv[inside][visible, 0] - uv_r[inside][visible, 0]
            np.testing.assert_allclose(disp, r.K0[0, 0] * 0.54 / z[inside][visible], rtol=1e-6, atol=1e-6)
            np.testing.assert_allclose(uv_r[inside][visible, 1], uv[inside][visible, 1], atol=1e-6)


def test_stereo_disparity_matches_depth(car_seq_small):
    """Block matching on the rendered pair finds the disparity fx b / Z the depth map predicts."""
    f = car_seq_small.render(10)
    fx = car_seq_small.calib.fx_px
    sgbm = cv2.StereoSGBM_create(minDisparity=0, numDisparities=64, blockSize=7, uniquenessRatio=10)
    disp = sgbm.compute(f.left, f.right).astype(np.float32) / 16.0
    ok = _smooth_interior(f.depth_left) & (disp > 0.5)
    ok[:, :70] = False  # beyond the right image's field of view
    pred = fx * 0.54 / f.depth_left[ok]
    err = np.abs(disp[ok] - pred)
    assert ok.sum() > 20000
    assert np.median(err) < 0.35 and np.mean(err < 1.0) > 0.85


@pytest.mark.parametrize("kind, max_t_m, max_r_deg", [("car", 0.05, 0.1), ("drone", 0.005, 0.05)])
def test_ground_truth_consistent_over_time(kind, max_t_m, max_r_deg, car_seq_small, drone_seq_small):
    """Features tracked (KLT) from frame i to i+1, lifted to 3D with frame i's depth, give i+1's GT pose by PnP."""
    seq = car_seq_small if kind == "car" else drone_seq_small
    r = seq.renderer
    K, D = r.K0, r.D0
    for i in (4, 27):
        f0, f1 = seq.render(i), seq.render(i + 1)
        pts = cv2.goodFeaturesToTrack(f0.left, 400, 0.01, 7)
        p1, st, _ = cv2.calcOpticalFlowPyrLK(f0.left, f1.left, pts, None, winSize=(21, 21), maxLevel=3)
        st = st.ravel() == 1
        uv0, uv1 = pts.reshape(-1, 2)[st], p1.reshape(-1, 2)[st]
        h, w = f0.left.shape
        z = f0.depth_left[np.rint(uv0[:, 1]).astype(int).clip(0, h - 1), np.rint(uv0[:, 0]).astype(int).clip(0, w - 1)]
        ok = np.isfinite(z)
        X = _backproject(K, D, uv0[ok].astype(np.float64), z[ok].astype(np.float64))
        xn1 = cv2.undistortPoints(uv1[ok].reshape(-1, 1, 2).astype(np.float64), K, D).reshape(-1, 2)
        found, rv, tv, inl = cv2.solvePnPRansac(X, xn1, np.eye(3), None, reprojectionError=1.0 / K[0, 0],
                                                 iterationsCount=300)
        assert found and len(inl) > 0.5 * ok.sum() > 50
        T_est = np.eye(4)
        T_est[:3, :3] = cv2.Rodrigues(rv)[0]
        T_est[:3, 3] = tv.ravel()
        E = se3_inverse(se3_inverse(f1.T_world_left) @ f0.T_world_left) @ T_est
        assert np.linalg.norm(E[:3, 3]) < max_t_m and np.degrees(rotation_angle(E[:3, :3])) < max_r_deg


# --- distortion ---------------------------------------------------------------------------------
def test_rectified_raw_images_match_a_pinhole_render(drone_seq_small):
    seq = drone_seq_small
    r = seq.renderer
    c = seq.calib
    w, h = c.image_size
    rect = Rectifier(c)
    for i in (5, 25):
        f = seq.render(i)
        left_rect, right_rect = rect(f.left, f.right)
        for cam, img, T_world_raw in ((c.left, left_rect, f.T_world_left), (c.right, right_rect, f.T_world_right)):
            grid = RayGrid(cam.P[:, :3], None, w, h, 1)
            T = T_world_raw @ np.block([[cam.R.T, np.zeros((3, 1))], [np.zeros((1, 3)), np.ones((1, 1))]])
            rad, _ = render_view(r.scene, T, grid)
            direct = np.clip(np.rint(cv2.GaussianBlur(rad, (0, 0), seq.config.blur_sigma_px) * 255), 0, 255)
            crop = (slice(h // 6, h - h // 6), slice(w // 6, w - w // 6))
            diff = np.abs(img[crop].astype(np.float32) - direct[crop])
            assert np.median(diff) < 3.0 and diff.mean() < 6.0
            # and the raw image really is distorted: without rectification it does not match
            raw = f.left if cam is c.left else f.right
            assert np.abs(raw[crop].astype(np.float32) - direct[crop]).mean() > 2 * diff.mean()
    # pinhole drone: D = 0 but the rig still needs rectifying (the cameras are not parallel)
    flat = render_sequence(SyntheticConfig(kind="drone", distort=False, **TINY))
    assert not np.any(flat.calib.left.D) and not flat.calib.is_rectified


# --- noise and brightness -----------------------------------------------------------------------
def test_noise_and_brightness(render_cached):
    clean = render_cached("drone", **TINY)
    noisy = render_sequence(SyntheticConfig(kind="drone", noise_sigma=3.0, **TINY))
    d = noisy.render(2).left.astype(np.float32) - clean.render(2).left
    assert abs(d.std() - 3.0) < 0.3 and abs(d.mean()) < 0.2
    jit = render_sequence(SyntheticConfig(kind="drone", brightness_jitter=0.2, **TINY))
    ratios = [jit.render(i).left.mean() / clean.render(i).left.mean() for i in range(6)]
    assert np.ptp(ratios) > 0.05
    f = jit.render(1)
    assert abs(f.left.mean() / clean.render(1).left.mean() - f.right.mean() / clean.render(1).right.mean()) < 0.01
    per = render_sequence(SyntheticConfig(kind="drone", brightness_jitter=0.2, brightness_per_camera=True, **TINY))
    gaps = [abs(per.render(i).left.mean() / clean.render(i).left.mean()
                - per.render(i).right.mean() / clean.render(i).right.mean()) for i in range(6)]
    assert max(gaps) > 0.03


# --- bad input and the command line ---------------------------------------------------------------
@pytest.mark.parametrize("kw, text", [
    (dict(kind="boat"), "kind: 'boat' is not one of"),
    (dict(n_frames=0), "n_frames: must be >= 1"),
    (dict(width=320), "width/height: give both or neither"),
    (dict(width=8, height=8), "width: must be >= 16"),
    (dict(noise_sigma=-1), "noise_sigma must be >= 0"),
    (dict(kind="car", distort=True), "car preset is a rectified pinhole pair"),
    (dict(supersample=0), "supersample: must be 1..4"),
    (dict(texture_size=100), "texture_size: must be a power of two"),
])
def test_bad_config(kw, text):
    with pytest.raises(InputError, match=text):
        SyntheticConfig(**kw)


def test_write_errors(tmp_path, render_cached):
    seq = render_cached("car", **TINY)
    with pytest.raises(InputError, match="layout: 'tum' is not one of"):
        write_sequence(seq, tmp_path / "x", "tum")
    (tmp_path / "exists").mkdir()
    with pytest.raises(DatasetError, match="output path exists"):
        write_sequence(seq, tmp_path / "exists")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["exists"]
    with pytest.raises(InputError, match="frame 6 is outside 0..5"):
        seq.render(6)


def test_write_from_config_and_rig_geometry(tmp_path):
    cfg = SyntheticConfig(kind="drone", **TINY)
    back = read_euroc(write_sequence(cfg, tmp_path / "d"))
    seq = render_sequence(cfg)
    np.testing.assert_array_equal(next(back.frames())[1], seq.render(0).left)
    for kind, baseline in (("car", 0.54), ("drone", 0.11)):
        f = render_sequence(SyntheticConfig(kind=kind, **TINY)).render(2)
        T_left_right = se3_inverse(f.T_world_left) @ f.T_world_right
        assert abs(np.linalg.norm(T_left_right[:3, 3]) - baseline) < 0.002
        assert T_left_right[0, 3] > 0  # the right camera is to the right (+x) of the left one


def test_cli(tmp_path, capsys):
    out = tmp_path / "car"
    assert main(["car", str(out), "--frames", "3", "--width", "64", "--height", "32", "--noise", "1"]) == 0
    assert len(read_kitti(out, "00")) == 3
    assert "3 frames 64x32" in capsys.readouterr().out
    assert main(["car", str(out), "--frames", "3"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "output path exists" in err
    with pytest.raises(SystemExit) as ei:  # refused at parse time, before any rendering
        main(["drone", str(tmp_path / "d"), "--frames", "0"])
    assert ei.value.code == 2 and "argument --frames: must be >= 1, got '0'" in capsys.readouterr().err
    out = tmp_path / "drone"
    assert main(["drone", str(out), "--frames", "2", "--width", "64", "--height", "40", "--no-distort",
                 "--no-progress"]) == 0
    back = read_euroc(out)
    assert len(back) == 2 and not np.any(back.calib.left.D)


def test_highway_preset():
    """Issue 15's highway: KITTI rig, 20-30 m/s, turns at 20-30 deg/s, structure far away.

    Seed 3 (the acceptance test's first); seeds 0, 4, 5 measured: peak yaw 23.1, 23.4, 27.6 deg/s."""
    seq = render_sequence(SyntheticConfig(kind="highway", n_frames=200, width=160, height=48, seed=3,
                                          texture_size=128))
    assert seq.calib.is_rectified and seq.calib.baseline_m == pytest.approx(0.54)
    T = seq.ground_truth.T_world_cam
    v = np.linalg.norm(np.diff(T[:, :3, 3], axis=0), axis=1) * 10
    assert 20.0 < v.min() and v.max() < 31.0
    w = np.degrees([rotation_angle(T[i, :3, :3].T @ T[i + 1, :3, :3]) for i in range(len(T) - 1)]) * 10
    assert 20.0 < w.max() < 30.0  # the turns' peak yaw rate
    assert (w > 15).sum() >= 20  # ... held for 2 s and more of the 20 s
    f = seq.render(100)
    sky = f.depth_left[:24]  # above the horizon: the far structure (and the sky)
    z = sky[np.isfinite(sky)]
    assert len(z) > 0.3 * sky.size
    assert np.percentile(z, 5) > 20.0 and np.median(z) > 40.0

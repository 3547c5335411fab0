"""LandmarkMap: add, observe, prune, clear, the read-only views and the bundle-adjustment window."""
import numpy as np
import pytest

from fpc_ros.core.landmarks import LandmarkMap
from fpc_ros.errors import InputError


def _pose(z: float) -> np.ndarray:
    T = np.eye(4)
    T[2, 3] = z
    return T


def _add(lm: LandmarkMap, kf: int, n: int, z0: float = 5.0, desc: bool = False):
    xyz = np.column_stack([np.arange(n, dtype=float), np.zeros(n), np.full(n, z0)])
    xy = np.column_stack([10.0 * np.arange(n), np.full(n, 20.0)]).astype(np.float32)
    d = np.arange(n * 4, dtype=np.uint8).reshape(n, 4) if desc else None
    return lm.add(kf, xyz, xy, np.full(n, 0.1), d, xy[:, 0] - 3.0)


def test_add_gives_unique_increasing_ids_and_birth_data():
    lm = LandmarkMap()
    k1 = lm.add_keyframe(_pose(0.0))
    a = _add(lm, k1, 3)
    k2 = lm.add_keyframe(_pose(1.0))
    b = _add(lm, k2, 2)
    assert len(lm) == 5 and a.tolist() == [0, 1, 2] and b.tolist() == [3, 4]
    assert lm.ids.tolist() == [0, 1, 2, 3, 4] and lm.birth_kf.tolist() == [k1] * 3 + [k2] * 2
    assert lm.last_xy.dtype == np.float64 and np.array_equal(lm.last_xy, lm.birth_xy)
    # rays from the keyframe's position, unit length
    assert np.allclose(np.linalg.norm(lm.birth_ray, axis=1), 1.0)
    assert np.allclose(lm.birth_ray[3], (lm.xyz_world[3] - [0, 0, 1.0]) / np.linalg.norm(lm.xyz_world[3] - [0, 0, 1.0]))
    assert lm.observations(4) == {k2: (10.0, 20.0, 7.0)}
    assert lm.desc is None
    # ids are never reused, even after clear()
    lm.clear()
    assert len(lm) == 0 and lm.keyframe_ids == []
    k3 = lm.add_keyframe(_pose(2.0))
    assert k3 > k2 and _add(lm, k3, 1).tolist() == [5]


def test_views_are_read_only():
    lm = LandmarkMap()
    _add(lm, lm.add_keyframe(np.eye(4)), 2, desc=True)
    for view in (lm.ids, lm.xyz_world, lm.last_xy, lm.missed, lm.desc, lm.birth_kf, lm.birth_xy):
        with pytest.raises(ValueError, match="read-only"):
            view[0] = 0


def test_observe_updates_the_seen_and_counts_the_missed():
    lm = LandmarkMap()
    _add(lm, lm.add_keyframe(np.eye(4)), 4, desc=True)
    lm.observe(np.array([1, 3]), np.array([[1.0, 2.0], [3.0, 4.0]]), np.full((2, 4), 200, np.uint8))
    assert lm.missed.tolist() == [1, 0, 1, 0]
    assert lm.last_xy[1].tolist() == [1.0, 2.0] and lm.last_xy[0].tolist() == [0.0, 20.0]
    assert (lm.desc[[1, 3]] == 200).all() and (lm.desc[0] != 200).all()
    lm.observe(np.array([3]), np.array([[5.0, 6.0]]))
    assert lm.missed.tolist() == [2, 1, 2, 0]


def test_prune_keeps_ids_rows_and_observations_consistent():
    lm = LandmarkMap()
    k1 = lm.add_keyframe(_pose(0.0), image=np.zeros((4, 4), np.uint8))
    _add(lm, k1, 3, desc=True)                     # ids 0, 1, 2
    k2 = lm.add_keyframe(_pose(1.0), image=np.ones((4, 4), np.uint8))
    lm.add_observations(k2, np.array([0, 2]), np.array([[1.0, 1.0], [2.0, 2.0]]))
    _add(lm, k2, 2, desc=True)                     # ids 3, 4
    lm.observe(np.array([0, 3, 4]), lm.last_xy[[0, 3, 4]], lm.desc[[0, 3, 4]])
    lm.observe(np.array([0, 3]), lm.last_xy[[0, 3]], lm.desc[[0, 3]])
    lm.prune(max_missed=1)                         # 1 and 2 (missed twice) go; 4 (once) stays
    assert lm.ids.tolist() == [0, 3, 4]
    n = len(lm)
    for view in (lm.xyz_world, lm.last_xy, lm.missed, lm.desc, lm.birth_kf, lm.birth_xy, lm.birth_ray,
                 lm.birth_sigma_ray):
        assert len(view) == n
    assert lm.rows(np.array([4, 0])).tolist() == [2, 0]
    assert lm.xyz_world[lm.rows([3])[0]].tolist() == [0.0, 0.0, 5.0]
    # observations of pruned landmarks are gone from every keyframe
    assert lm.keyframe(k1).lm_ids.tolist() == [0] and lm.keyframe(k2).lm_ids.tolist() == [0, 3, 4]
    assert lm.observations(0) == {k1: (0.0, 20.0, -3.0), k2: (1.0, 1.0, pytest.approx(np.nan, nan_ok=True))}
    assert lm.observations(2) == {}
    # a keyframe keeps its image while a landmark born there lives
    assert lm.keyframe(k1).image is not None
    lm.observe(np.array([1, 2]), lm.last_xy[[1, 2]])  # 0 missed once
    lm.observe(np.array([1, 2]), lm.last_xy[[1, 2]])  # ... twice
    lm.prune(max_missed=1)
    assert lm.ids.tolist() == [3, 4]
    assert lm.keyframe_ids == [k2]                    # k1 observes nothing now: dropped
    with pytest.raises(InputError, match=rf"keyframe {k1}: not in the map"):
        lm.keyframe(k1)
    with pytest.raises(InputError, match=r"landmark ids: \[0\] are not in the map"):
        lm.rows([0])


def test_window_gives_the_last_keyframes_landmarks_and_observations():
    lm = LandmarkMap()
    kfs = []
    for k in range(4):
        kfs.append(lm.add_keyframe(_pose(float(k))))
        if k:
            prev = lm.ids[-2:]
            lm.add_observations(kfs[-1], prev, np.full((2, 2), float(k)))
        _add(lm, kfs[-1], 2, z0=5.0 + k)
    w = lm.window(2)
    assert w.kf_ids.tolist() == kfs[-2:]
    assert np.allclose(w.T_world_rect[:, 2, 3], [2.0, 3.0])
    # keyframe 3 sees its own 2 and the 2 born at keyframe 2; keyframe 4 its own and keyframe 3's
    assert w.lm_ids.tolist() == [2, 3, 4, 5, 6, 7]
    assert len(w.obs_kf) == len(w.obs_lm) == len(w.obs_xy) == len(w.obs_x_right) == 8
    for i, j, xy in zip(w.obs_kf, w.obs_lm, w.obs_xy):
        obs = lm.observations(int(w.lm_ids[j]))[int(w.kf_ids[i])]
        assert obs[:2] == tuple(xy)
    assert np.allclose(w.xyz_world, lm.xyz_world[lm.rows(w.lm_ids)])
    # write back what an adjustment found
    lm.set_positions(w.lm_ids[:1], np.array([[9.0, 9.0, 9.0]]))
    lm.set_keyframe_pose(int(w.kf_ids[0]), _pose(7.0))
    assert lm.xyz_world[lm.rows([2])[0]].tolist() == [9.0, 9.0, 9.0]
    assert lm.window(1).kf_ids.tolist() == kfs[-1:] and lm.window(2).T_world_rect[0, 2, 3] == 7.0
    with pytest.raises(InputError, match=r"window: n must be >= 1, got 0"):
        lm.window(0)
    empty = LandmarkMap().window(3)
    assert empty.kf_ids.shape == (0,) and empty.T_world_rect.shape == (0, 4, 4) and empty.obs_xy.shape == (0, 2)


def test_the_odometry_map_stays_consistent_along_a_run():
    """After each step of StereoOdometry on the box scene: every landmark is observed at its birth
    keyframe, every keyframe observation names a landmark in the map, and window() agrees."""
    from fpc_ros.core.calibration import StereoCalibration
    from fpc_ros.core.config import OdometryConfig
    from fpc_ros.core.odometry import StereoOdometry

    import vo_scene as scene  # test/core is on sys.path (pytest prepend import mode)

    W, H, FX, B = 480, 300, 340.0, 0.12
    cal = StereoCalibration.rectified(W, H, FX, FX, W / 2, H / 2, B)
    tex = scene.textures(0)
    vo = StereoOdometry(cal, OdometryConfig(frontend="classical"))
    n_kf = 0
    for k, T in enumerate(scene.trajectory(12, speed_m=0.25)):
        r = vo.step(k * 50_000_000, *scene.stereo_pair(T, cal.K_rect, (W, H), B, tex))
        n_kf += r.is_keyframe
        lm = vo.map
        assert len(lm) > 0 and np.all(np.diff(lm.ids) > 0)
        live = set(lm.ids.tolist())
        for kf_id in lm.keyframe_ids:
            kf = lm.keyframe(kf_id)
            assert set(kf.lm_ids.tolist()) <= live and len(kf.lm_ids) == len(set(kf.lm_ids.tolist()))
            assert kf.xy.shape == (len(kf.lm_ids), 2) and kf.x_right.shape == (len(kf.lm_ids),)
        for i in (0, len(lm) // 2, len(lm) - 1):
            obs = lm.observations(int(lm.ids[i]))
            birth = int(lm.birth_kf[i])
            assert np.allclose(obs[birth][:2], lm.birth_xy[i])
            assert obs[birth][2] < obs[birth][0]  # right x from a positive disparity
        # the newest keyframe is the pose it was made at: the current one when this step made it
        if r.is_keyframe:
            assert np.allclose(lm.keyframe(lm.keyframe_ids[-1]).T_world_rect, vo._T_world_rect)
        w = lm.window(3)
        assert set(w.lm_ids.tolist()) <= live and len(w.obs_xy) == sum(
            len(lm.keyframe(int(k)).lm_ids) for k in w.kf_ids)
    assert n_kf >= 2  # the run made keyframes beyond the first

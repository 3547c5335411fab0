"""shift_votes / shifted_pose: the relocaliser's candidates for a turn the motion model does not know.

References are written here: projections by hand (pinhole, K), rotations from cv2.Rodrigues."""
import cv2
import numpy as np
import pytest

from fpc_ros.core.geometry import se3_inverse
from fpc_ros.core.odometry import VOTE_MIN_Z
from fpc_ros.core.relocalise import pose_distance, shift_votes, shifted_pose

K = np.array([[450.0, 0.0, 376.0], [0.0, 450.0, 240.0], [0.0, 0.0, 1.0]])
SIZE = (752, 480)


def _pixel(T_world_cam, X):
    """Pinhole projection of world points X (N, 3) seen from T_world_cam, written out."""
    Xc = (se3_inverse(T_world_cam) @ np.c_[X, np.ones(len(X))].T).T[:, :3]
    return np.c_[K[0, 0] * Xc[:, 0] / Xc[:, 2] + K[0, 2], K[1, 1] * Xc[:, 1] / Xc[:, 2] + K[1, 2]]


def _pose(rvec, t):
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(np.asarray(rvec, np.float64))[0]
    T[:3, 3] = t
    return T


@pytest.mark.parametrize("du,dv", [(37.0, 0.0), (-64.0, 0.0), (0.0, 25.0), (0.0, -41.0)])
def test_a_shift_moves_what_the_principal_point_sees_by_it(du, dv):
    T = _pose([0.1, -0.3, 0.05], [1.0, 2.0, -3.0])
    X_axis = (T @ np.array([0.0, 0.0, 12.0, 1.0]))[:3]  # on the optical axis, 12 m ahead
    Ts = shifted_pose(T, du, dv, 0.0, K)
    np.testing.assert_allclose(_pixel(Ts, X_axis[None])[0], [K[0, 2] + du, K[1, 2] + dv], atol=1e-6)
    np.testing.assert_allclose(Ts[:3, 3], T[:3, 3])  # turned about its own centre
    np.testing.assert_allclose(Ts[:3, :3] @ Ts[:3, :3].T, np.eye(3), atol=1e-12)


@pytest.mark.parametrize("roll", [6.0, -9.5])
def test_a_roll_turns_the_view_about_the_principal_point(roll):
    T = _pose([0.0, 0.2, 0.0], [0.0, 0.0, 0.0])
    X = (T @ np.array([100.0 / 450.0 * 8.0, 0.0, 8.0, 1.0]))[:3]  # seen 100 px right of the principal point
    np.testing.assert_allclose(_pixel(T, X[None])[0], [K[0, 2] + 100.0, K[1, 2]], atol=1e-9)
    a = np.radians(roll)
    got = _pixel(shifted_pose(T, 0.0, 0.0, roll, K), X[None])[0]
    np.testing.assert_allclose(got, [K[0, 2] + 100.0 * np.cos(a), K[1, 2] + 100.0 * np.sin(a)], atol=1e-6)


def _scene(seed, n=600):
    rng = np.random.default_rng(seed)
    return np.c_[rng.uniform(-8, 8, n), rng.uniform(-4, 4, n), rng.uniform(6, 30, n)]


def _in_image(uv):
    return (uv[:, 0] >= 0) & (uv[:, 0] < SIZE[0]) & (uv[:, 1] >= 0) & (uv[:, 1] < SIZE[1])


@pytest.mark.parametrize("rvec", [[0.0, 0.12, 0.0], [-0.08, 0.05, 0.06], [0.1, -0.1, -0.04]])
def test_the_peak_turns_the_prediction_onto_the_view(rvec):
    """The camera turned while lost (7-8 deg, no translation): half of the landmarks are seen again, among as
    many chance keypoints. The voted pose is under a third as far from the truth as the prediction was (a
    shift and a roll of the image stand for a turn exactly only at the principal point; the association
    radius and P3P take the rest), and its z is far above VOTE_MIN_Z."""
    rng = np.random.default_rng(7)
    X = _scene(1)
    T_pred = np.eye(4)
    T_true = _pose(rvec, [0.0, 0.0, 0.0])
    uv_pred, uv_true = _pixel(T_pred, X), _pixel(T_true, X)
    seen = _in_image(uv_true) & (rng.random(len(X)) < 0.5)
    xy = np.r_[uv_true[seen] + rng.normal(0, 0.5, (seen.sum(), 2)), rng.uniform((0, 0), SIZE, (seen.sum(), 2))]
    peaks = shift_votes(uv_pred, xy, K, SIZE, 100.0, 8.0, 10.0)
    z, votes, du, dv, roll = peaks[0]
    assert z > 2 * VOTE_MIN_Z
    before = pose_distance(T_pred, T_true)[1]
    after = pose_distance(shifted_pose(T_pred, du, dv, roll, K), T_true)[1]
    assert before > 4.0 and after < before / 3, (before, after, peaks[0])


@pytest.mark.parametrize("seed", range(10))
def test_chance_alone_stays_under_the_candidate_threshold(seed):
    """Predictions and keypoints that have nothing to do with each other (uniform, as many as a frame has)."""
    rng = np.random.default_rng(seed)
    uv = rng.uniform((-100, -100), (SIZE[0] + 100, SIZE[1] + 100), (400, 2))
    xy = rng.uniform((0, 0), SIZE, (1000, 2))
    peaks = shift_votes(uv, xy, K, SIZE, 164.0, 8.0, 10.0)
    assert peaks and peaks[0][0] < VOTE_MIN_Z


def test_peaks_are_distinct_and_ordered():
    X = _scene(2)
    uv_pred = _pixel(np.eye(4), X)
    # two views mixed: the pattern shifted by (+40, 0) and by (-60, +30) px
    xy = np.r_[uv_pred + [40.0, 0.0], uv_pred[::2] + [-60.0, 30.0]]
    xy = xy[_in_image(xy)]
    peaks = shift_votes(uv_pred, xy, K, SIZE, 100.0, 8.0, 0.0, n_peaks=2)
    assert [round(p[2]) for p in peaks] == [40, -60] and [round(p[3]) for p in peaks] == [0, 30]
    assert peaks[0][0] > peaks[1][0]
    assert all(p[4] == 0.0 for p in peaks)  # max_roll_deg 0: no roll tried


def test_nothing_to_vote_gives_no_peak():
    assert shift_votes(np.zeros((0, 2)), np.ones((5, 2)), K, SIZE, 50.0, 8.0, 5.0) == []
    assert shift_votes(np.ones((5, 2)), np.zeros((0, 2)), K, SIZE, 50.0, 8.0, 5.0) == []
    assert shift_votes(np.ones((5, 2)), np.ones((5, 2)), K, SIZE, 0.0, 8.0, 5.0) == []


def test_the_votes_turn_only_the_motion_model_and_need_a_peak():
    """voted_candidates: the motion model's position kept, its view turned onto the keypoints; nothing from
    keypoints that chance alone placed."""
    from fpc_ros.core.relocalise import RelocaliseOptions, voted_candidates
    X = _scene(4)
    T_motion = _pose([0.0, 0.0, 0.0], [0.5, 0.0, 2.0])
    T_true = _pose([0.09, 0.0, 0.0], [0.5, 0.0, 2.0])  # nodded 5 deg while lost
    uv = _pixel(T_true, X)
    xy = uv[_in_image(uv)]
    cands = voted_candidates(X, T_motion, K, SIZE, xy, 1.0, RelocaliseOptions(), VOTE_MIN_Z, 12)
    assert cands and cands[0][0].startswith("motion model turned (")
    T = cands[0][1]
    np.testing.assert_allclose(T[:3, 3], T_motion[:3, 3])
    assert pose_distance(T, T_true)[1] < 1.0 < pose_distance(T_motion, T_true)[1]
    rng = np.random.default_rng(0)
    assert voted_candidates(X, T_motion, K, SIZE, rng.uniform((0, 0), SIZE, (len(xy), 2)), 1.0,
                            RelocaliseOptions(), VOTE_MIN_Z, 12) == []


def test_a_view_turned_while_lost_is_relocalised_from_the_votes():
    """The box scene at 1 m/s: tracked, 1.5 s black, then the camera nodded by 14 deg (85 px at fx 340),
    which no fixed candidate reaches (their turns are about the vertical axis; the widest radius 32 px; LK
    from the last good image does not follow it): relocalised from a voted candidate on the first frame
    back, in the same odometry frame, within 5 cm and 0.5 deg."""
    from fpc_ros.core.calibration import StereoCalibration
    from fpc_ros.core.config import OdometryConfig
    from fpc_ros.core.geometry import make_T
    from fpc_ros.core.odometry import StereoOdometry, TrackingStatus
    import vo_scene as scene  # test/core is on sys.path (pytest prepend import mode)
    W, H, FX, B, DT = 480, 300, 340.0, 0.12, 50_000_000
    cal = StereoCalibration.rectified(W, H, FX, FX, W / 2, H / 2, B)
    Ts = scene.trajectory(37, speed_m=0.05)
    nod = make_T(cv2.Rodrigues(np.array([np.radians(14.0), 0.0, 0.0]))[0], np.zeros(3))
    tex = scene.textures(0)
    vo = StereoOdometry(cal, OdometryConfig(frontend="classical"))
    black = np.zeros((H, W), np.uint8)
    res = [vo.step(k * DT, *scene.stereo_pair(Ts[k], cal.K_rect, (W, H), B, tex)) for k in range(6)]
    res += [vo.step(k * DT, black, black) for k in range(6, 36)]
    T_back = Ts[36] @ nod
    res.append(vo.step(36 * DT, *scene.stereo_pair(T_back, cal.K_rect, (W, H), B, tex)))
    r = res[-1]
    assert r.status == TrackingStatus.TRACKING and r.relocalised and "motion model turned (" in r.reason, r.reason
    gt = np.linalg.inv(Ts[0]) @ T_back
    assert np.linalg.norm(r.T_world_cam[:3, 3] - gt[:3, 3]) < 0.05
    assert pose_distance(r.T_world_cam, gt)[1] < 0.5


def test_keypoints_in_the_first_row_of_bins_vote():
    """A pattern seen only in the image's top 8 px (the first row of bins), shifted sideways: found."""
    rng = np.random.default_rng(5)
    uv = np.c_[rng.uniform(20, 700, 150), rng.uniform(0.5, 7.5, 150)]
    xy = uv + [30.0, 0.0]
    xy = xy[_in_image(xy)]
    peaks = shift_votes(uv, xy, K, SIZE, 60.0, 8.0, 0.0, n_peaks=1)
    assert peaks and peaks[0][0] > VOTE_MIN_Z, peaks
    np.testing.assert_allclose(peaks[0][2:4], [30.0, 0.0], atol=1.0)

"""datasets/scenes.py against the geometry its docstrings state, on non-degenerate inputs: the camera pose from
yaw / pitch (nose down +) / roll of a forward-left-up body, the road's centre line, heading and grade, the car's
speed and lateral place, and the drone's offset-plus-sinusoids flight."""
import numpy as np
import pytest

from fpc_ros.datasets.scenes import R_FLU_CAM, CarPath, DronePath, Road, make_road, pose_from_ypr


def test_the_optical_axes_in_a_level_body():
    T = pose_from_ypr([1.0, -2.0, 3.0], 0.0, 0.0, 0.0)
    np.testing.assert_allclose(T[:3, 2], [1, 0, 0], atol=1e-12)  # z forward
    np.testing.assert_allclose(T[:3, 0], [0, -1, 0], atol=1e-12)  # x right = -left
    np.testing.assert_allclose(T[:3, 1], [0, 0, -1], atol=1e-12)  # y down
    np.testing.assert_allclose(T[:3, 3], [1.0, -2.0, 3.0])
    assert np.allclose(T[3], [0, 0, 0, 1]) and np.array_equal(R_FLU_CAM @ [0, 0, 1.0], [1.0, 0, 0])


def test_yaw_pitch_and_roll_turn_the_camera_the_documented_way():
    yaw, pitch, roll = 0.7, 0.3, -0.4
    R = pose_from_ypr(np.zeros(3), yaw, pitch, roll)[:3, :3]
    # forward: yaw turns left (counter-clockwise seen from above), pitch > 0 puts the nose down
    fwd = [np.cos(yaw) * np.cos(pitch), np.sin(yaw) * np.cos(pitch), -np.sin(pitch)]
    np.testing.assert_allclose(R[:, 2], fwd, atol=1e-12)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    # roll about the forward axis (right-handed): roll > 0 lifts the left side, so the right (x) axis goes down
    Rr = pose_from_ypr(np.zeros(3), 0.0, 0.0, 0.25)[:3, :3]
    assert Rr[2, 0] == pytest.approx(-np.sin(0.25))
    np.testing.assert_allclose(Rr[:, 2], [1, 0, 0], atol=1e-12)
    # yaw is applied last (about the world's vertical): a pitched camera yawed keeps its down-tilt
    Rp = pose_from_ypr(np.zeros(3), 1.2, 0.3, 0.0)[:3, :3]
    assert Rp[2, 2] == pytest.approx(-np.sin(0.3))


def test_road_at_interpolates_and_gives_the_left_normal():
    s = np.array([0.0, 1.0, 2.0])
    road = Road(s=s, xyz=np.array([[0.0, 0, 0], [1.0, 2, 0.5], [3.0, 2, 1.0]]),
                heading=np.array([0.0, 0.5, 1.0]), pitch=np.array([0.0, 0.1, 0.2]))
    xyz, h, p, left = road.at([0.5, 1.75])
    np.testing.assert_allclose(xyz, [[0.5, 1.0, 0.25], [2.5, 2.0, 0.875]])
    np.testing.assert_allclose(h, [0.25, 0.875])
    np.testing.assert_allclose(p, [0.05, 0.175])
    np.testing.assert_allclose(left, [[-np.sin(0.25), np.cos(0.25), 0], [-np.sin(0.875), np.cos(0.875), 0]])
    xyz1, *_ = road.at(1.0)
    assert xyz1.shape == (1, 3)


def test_make_road_heading_grade_and_turns_agree_with_its_centre_line():
    ds = 0.5
    road = make_road(np.random.default_rng(5), 900.0, s0=-80.0, ds=ds)
    assert road.s[0] == -80.0 and road.s[-1] >= 900.0 and np.allclose(np.diff(road.s), ds)
    np.testing.assert_allclose(road.xyz[0, :2], [-80.0, 0.0])
    assert road.heading[0] == 0.0
    # the first 120 m are straight: heading 0 along +x
    first = road.s < road.s[0] + 100.0
    assert np.abs(road.heading[first]).max() < 1e-6
    # the centre line moves along the heading, climbs at the grade
    step = np.diff(road.xyz, axis=0)
    mid_h = 0.5 * (road.heading[1:] + road.heading[:-1])
    np.testing.assert_allclose(step[:, 0], ds * np.cos(mid_h), atol=1e-4)
    np.testing.assert_allclose(step[:, 1], ds * np.sin(mid_h), atol=1e-4)
    np.testing.assert_allclose(step[:, 2] / ds, np.tan(0.5 * (road.pitch[1:] + road.pitch[:-1])), atol=2e-4)
    assert np.abs(np.tan(road.pitch)).max() < 0.05  # grade < 5 %
    assert np.abs(road.heading).max() <= np.radians(80) + 1e-6  # never folds back
    # it turns both ways at least once on 900 m, at radii of 30..70 m (curvature at most 1/30)
    k = np.diff(road.heading) / ds
    assert k.max() > 1 / 80 and k.min() < -1 / 80 and np.abs(k).max() <= 1 / 30 + 1e-9


def test_car_path_speed_and_lateral_offset():
    s = np.arange(0.0, 400.0, 0.5)
    h = np.full_like(s, 0.3)
    g = 0.04  # uphill grade angle
    xyz = np.stack([s * np.cos(0.3), s * np.sin(0.3), s * np.tan(g)], 1)
    road = Road(s=s, xyz=xyz, heading=h, pitch=np.full_like(s, g))
    dv = np.array([[1.0, 0.2, 0.4], [0.3, 0.5, 1.1]])
    path = CarPath(road=road, v0=10.0, dv=dv, wobble=np.zeros((4, 3)), lateral_m=-1.8, height_m=1.65)
    t = np.array([0.0, 1.3, 4.0])
    assert path.arc_length(0.0) == pytest.approx(0.0)
    # speed v(t) = v0 + sum a sin(w t + phase): the derivative of the arc length
    eps = 1e-5
    v = (path.arc_length(t + eps) - path.arc_length(t - eps)) / (2 * eps)
    np.testing.assert_allclose(v, 10.0 + sum(a * np.sin(w * t + ph) for a, w, ph in dv), rtol=1e-6)
    T = path.T_world_cam(t)
    left = np.array([-np.sin(0.3), np.cos(0.3), 0.0])
    for k, tk in enumerate(t):
        sk = path.arc_length(tk)
        on_road = np.array([sk * np.cos(0.3), sk * np.sin(0.3), sk * np.tan(g)])
        # 1.8 m right of the centre line (lateral -1.8 along the left normal), 1.65 m up, looking up the road
        np.testing.assert_allclose(T[k, :3, 3], on_road - 1.8 * left + [0, 0, 1.65], atol=1e-9)
        np.testing.assert_allclose(T[k, :3, 2], [np.cos(0.3) * np.cos(g), np.sin(0.3) * np.cos(g), np.sin(g)],
                                   atol=1e-12)


def test_drone_path_is_offset_plus_two_sinusoids_per_axis():
    rng = np.random.default_rng(2)
    terms = np.stack([rng.uniform([0.1, 0.2, 0.0], [1.0, 1.5, 6.0], (2, 3)) for _ in range(6)])
    offset = np.array([0.5, -0.3, 1.6, 0.4, 0.1, -0.05])
    path = DronePath(terms=terms, offset=offset)
    t = np.array([0.0, 0.7, 3.1])
    q = offset[:, None] + sum(terms[:, k, 0, None] * np.sin(terms[:, k, 1, None] * t + terms[:, k, 2, None])
                              for k in range(2))
    T = path.T_world_cam(t)
    for i in range(len(t)):
        np.testing.assert_allclose(T[i], pose_from_ypr(q[:3, i], q[3, i], q[4, i], q[5, i]), atol=1e-12)


@pytest.mark.parametrize("seed", [1, 2, 4])
def test_a_long_road_never_turns_more_than_80_degrees_from_its_start(seed):
    road = make_road(np.random.default_rng(seed), 2000.0)
    h = np.degrees(road.heading)
    assert np.abs(h).max() <= 80.0 + 1e-6
    assert np.ptp(h) > 60.0  # it does turn, both ways

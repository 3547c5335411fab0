"""core/calibration.py: the plausibility checks at their exact bounds and the fields their errors name."""
import cv2
import numpy as np
import pytest

from fpc_ros.core.calibration import (FOCAL_PER_SIDE_RANGE, CameraCalibration, check_intrinsics_plausible)
from fpc_ros.errors import CalibrationError

W, H = 640, 480


def _K(fx, fy, cx=320.0, cy=240.0):
    return np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]])


def test_the_focal_length_bound_is_inclusive():
    flo, _ = FOCAL_PER_SIDE_RANGE
    f = flo * W                                  # fx exactly at its lower bound (fy within its own)
    check_intrinsics_plausible("left.K", _K(f, f), W, H)
    with pytest.raises(CalibrationError, match=r"^right\.P: fx = "):
        check_intrinsics_plausible("right.P", _K(f * 0.999, f * 0.999), W, H)


def test_an_image_size_error_names_the_camera():
    with pytest.raises(CalibrationError, match=r"^right\.width/height: 4x4 px is outside "):
        check_intrinsics_plausible("right.K", _K(4, 4, 2, 2), 4, 4)


@pytest.mark.parametrize("K", [_K(500, 0), _K(0, 500), np.array([[500, 0, 320], [0, 500, 240], [0, 0, 1.5]])])
def test_a_k_without_positive_focal_lengths_or_unit_corner_is_refused(K):
    with pytest.raises(CalibrationError, match=r"^left\.K: fx, fy must be > 0 and K\[2,2\] = 1"):
        CameraCalibration(W, H, K, np.zeros(5), "plumb_bob", np.eye(3), np.hstack([K, np.zeros((3, 1))]), "left")


def test_a_distortion_that_folds_the_image_is_named():
    K = _K(500, 500)
    with pytest.raises(CalibrationError, match=r"^left\.D: the distortion coefficients \[-1\.5, 0\.0, 0\.0, 0\.0, "
                                               r"0\.0\] fold the image: going out from the principal point, the lens "
                                               r"model turns back at raw pixel \(\d+, \d+\), inside the ellipse "
                                               r"inscribed in the 640x480 image"):
        CameraCalibration(W, H, K, np.array([-1.5, 0, 0, 0, 0]), "plumb_bob", np.eye(3),
                          np.hstack([K, np.zeros((3, 1))]), "left")


# --- the full text of every refusal, built here from the rule it states --------------------------------
def _cam(K=None, D=np.zeros(5), model="plumb_bob", R=np.eye(3), P=None, w=W, h=H, name="left"):
    K = _K(500, 500) if K is None else K
    P = np.hstack([K, np.zeros((3, 1))]) if P is None else P
    return CameraCalibration(w, h, K, D, model, R, P, name)


def _refused(fn, text):
    with pytest.raises(CalibrationError) as e:
        fn()
    assert str(e.value) == text


def test_camera_refusals_name_the_field_and_the_rule():
    K = _K(500, 500)
    for P00, P11 in ((0.0, 500.0), (500.0, 0.0)):
        P = np.hstack([_K(P00, P11), np.zeros((3, 1))])
        _refused(lambda: _cam(P=P), f"left.P: fx', fy' must be > 0, got {P.ravel().tolist()}")
    # fx' or fy' = 1 px is positive: refused by the plausibility bound, not by the sign rule
    for axis, P in (("fx", _K(1.0, 500)), ("fy", _K(500, 1.0))):
        side, name = (W, "width") if axis == "fx" else (H, "height")
        _refused(lambda: _cam(P=np.hstack([P, np.zeros((3, 1))])),
                 f"left.P: {axis} = 1 px is outside {0.02 * side:.6g}..{100 * side:.6g} px (0.02..100 x the image "
                 f"{name} {side} px: a field of view between 0.6 and 175 deg)")
        _refused(lambda: _cam(K=P), f"left.K: {axis} = 1 px is outside {0.02 * side:.6g}..{100 * side:.6g} px "
                                   f"(0.02..100 x the image {name} {side} px: a field of view between 0.6 and 175 deg)")
    for w, h in ((0, H), (W, 0)):
        _refused(lambda: _cam(w=w, h=h), f"left.width/height: must be positive, got {w}x{h}")
    for w, h in ((1, H), (W, 1)):
        _refused(lambda: _cam(w=w, h=h), f"left.width/height: {w}x{h} px is outside 8..32768 px per side "
                                         "(real camera sensors)")
    D = np.array([0.0, np.nan, 0, 0, 0])
    _refused(lambda: _cam(D=D), f"left.D: holds NaN or inf: {D.tolist()}")
    _refused(lambda: _cam(R=np.full((3, 3), np.inf)), f"left.R: holds NaN or inf: {[np.inf] * 9}")
    _refused(lambda: _cam(R=np.eye(3) * 1.01), f"left.R: not a rotation matrix: {(np.eye(3) * 1.01).ravel().tolist()}")
    _refused(lambda: _cam(D=[0.0]), "left.D: model 'plumb_bob' takes (4, 5, 8) coefficients, got 1")
    assert _cam(K=K).name == "left"


@pytest.mark.parametrize("model, n", [("plumb_bob", 5), ("rational_polynomial", 8), ("equidistant", 4)])
def test_an_empty_d_is_the_models_zero_distortion(model, n):
    cam = _cam(D=[], model=model)
    assert cam.D.shape == (n,) and not cam.D.any() and cam.is_rectified


def test_inputs_are_read_as_float_arrays_of_their_shapes_and_frozen():
    K = [500, 0, 320, 0, 500, 240, 0, 0, 1]                       # ints, flat
    cam = CameraCalibration(W, H, K, [[0, 0, 0, 0, 0]], "plumb_bob", np.eye(3, dtype=int),
                            np.hstack([np.reshape(K, (3, 3)), np.zeros((3, 1), int)]), "left")
    for a, shape in ((cam.K, (3, 3)), (cam.D, (5,)), (cam.R, (3, 3)), (cam.P, (3, 4))):
        assert a.shape == shape and a.dtype == np.float64 and not a.flags.writeable
        with pytest.raises(ValueError):
            a[0] = 1.0


def test_intrinsics_bounds_are_inclusive_and_each_axis_is_judged_on_its_own():
    ok = lambda M, w=W, h=H: check_intrinsics_plausible("left.K", M, w, h)
    for w, h in ((8, 8), (32768, 32768)):
        ok(_K(w, h, w / 2, h / 2), w, h)
    for w, h in ((7, H), (W, 7), (32769, H), (W, 32769)):
        with pytest.raises(CalibrationError, match=r"^left\.width/height: "):
            ok(_K(500, 500), w, h)
    ok(_K(100 * W, 100 * H))                        # fx and fy at their upper bounds
    ok(_K(500, 250)), ok(_K(500, 1000))            # aspect at 0.5 and 2
    for fy in (249.0, 1001.0):
        _refused(lambda: ok(_K(500, fy)), f"left.K: fy / fx = {fy:.6g} / 500 = {fy / 500:.3g} is outside 0.5..2 "
                                          "(the pixel aspect ratio of real sensors)")
    ok(_K(500, 500, -0.5 * W, -0.5 * H)), ok(_K(500, 500, 1.5 * W, 1.5 * H))     # principal point at its bounds
    for axis, cx, cy, c, side in (("cx", -321.0, 240.0, -321.0, W), ("cx", 961.0, 240.0, 961.0, W),
                                  ("cy", 320.0, -241.0, -241.0, H), ("cy", 320.0, 721.0, 721.0, H)):
        _refused(lambda: ok(_K(500, 500, cx, cy)),
                 f"left.K: principal point {axis} = {c:.6g} px is outside {-0.5 * side:g}..{1.5 * side:g} px "
                 f"(the {W}x{H} image grown by 0.5 of its size on each side)")
    _refused(lambda: ok(_K(100 * W + 1, 100 * W + 1)), f"left.K: fx = {100 * W + 1} px is outside 12.8..64000 px (0.02..100 "
                                                       "x the image width 640 px: a field of view between 0.6 and 175 deg)")
    # a camera's P is judged with its own name
    P = np.hstack([_K(500, 500, 320, 800), np.zeros((3, 1))])
    _refused(lambda: _cam(K=_K(500, 500), P=P), "left.P: principal point cy = 800 px is outside -240..720 px (the 640x480 "
                                                "image grown by 0.5 of its size on each side)")


def _P(K, tx=0.0, ty=0.0, tz=0.0):
    return np.hstack([K, [[tx], [ty], [tz]]])


def test_stereo_refusals_and_inclusive_tolerances():
    from fpc_ros.core.calibration import StereoCalibration
    K = _K(500, 500)
    left = _cam(K=K)
    right = lambda P: _cam(K=K, P=P, name="right")
    # the tolerance is inclusive: exactly tol_px apart is accepted (0.5 is exact in binary)
    StereoCalibration(left, right(_P(_K(500, 500, 320.5), -50.0)), tol_px=0.5)
    StereoCalibration(_cam(K=K, P=_P(K, 0.5)), right(_P(K, -50.0, 0.5, 0.5)), tol_px=0.5)
    P2 = _P(_K(500, 500, 322), -50.0)
    _refused(lambda: StereoCalibration(left, right(P2)),
             "right.P: its 3x3 part must equal left.P's for a rectified pair, got "
             f"left {K.ravel().tolist()} right {P2[:, :3].ravel().tolist()}")
    _refused(lambda: StereoCalibration(_cam(K=K, P=_P(K, 2.0)), right(_P(K, -50.0))),
             "left.P: last column must be zero, got [2.0, 0.0, 0.0]")
    for ty, tz in ((2.0, 0.0), (0.0, 2.0)):
        _refused(lambda: StereoCalibration(left, right(_P(K, -50.0, ty, tz))),
                 f"right.P: only horizontal stereo is supported (P[1,3] = P[2,3] = 0), got {[-50.0, ty, tz]}")
    _refused(lambda: StereoCalibration(left, right(_P(K, -0.0))), "right.P: baseline -P[0,3]/P[0,0] must be > 0 m, got 0 m")
    for b in (1e-3, 10.0):                       # both ends of the baseline range are accepted
        assert StereoCalibration(left, right(_P(K, -500.0 * b))).baseline_m == b
    _refused(lambda: StereoCalibration(left, right(_P(K, -500.0 * 11))),
             "right.P: baseline -P[0,3]/P[0,0] = 11 m is outside 0.001..10 m, the range of real stereo rigs (a "
             "baseline in mm, or P[0,3] not -fx' * baseline?)")


def test_a_raw_cameras_p_is_judged_against_its_k_and_the_ratio_bounds_are_inclusive():
    from fpc_ros.core.calibration import StereoCalibration
    K = _K(500, 500)
    for s in (0.25, 4.0):                        # rectified fx' at 0.25x and 4x the raw fx: accepted
        Kp = _K(500 * s, 500 * s)
        StereoCalibration(_cam(K=K, P=_P(Kp)), _cam(K=K, P=_P(Kp, -500 * s * 0.1), name="right"))
    Kp = _K(5000, 5000)
    fov = np.degrees(2 * np.arctan(W / (2 * 5000.0)))
    for bad in ("left", "right"):
        cams = {n: _cam(K=K if n == bad else Kp, P=_P(Kp, -500.0 if n == "right" else 0.0), name=n)
                for n in ("left", "right")}
        _refused(lambda: StereoCalibration(cams["left"], cams["right"]),
                 f"{bad}.P: rectified focal length fx' = 5000 px is 10x the raw fx 500 px (sane 0.25x..4x; horizontal "
                 f"field of view {fov:.1f} deg): R, P and K do not describe one rectification of this camera")


def test_rectified_pair_holds_exactly_the_intrinsics_given():
    from fpc_ros.core.calibration import StereoCalibration
    c = StereoCalibration.rectified(W, H, 500.0, 510.0, 321.0, 239.0, 0.2)
    K = np.array([[500.0, 0, 321.0], [0, 510.0, 239.0], [0, 0, 1]])
    assert np.array_equal(c.left.K, K) and np.array_equal(c.right.K, K) and np.array_equal(c.K_rect, K)
    assert (c.left.name, c.right.name) == ("left", "right") and c.fx_px == 500.0


# --- from_raw ---------------------------------------------------------------------------------------
def _T(t, R=np.eye(3)):
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


def test_from_raw_refusals():
    from fpc_ros.core.calibration import StereoCalibration
    K, Z = _K(500, 500), np.zeros(5)
    raw = lambda **kw: StereoCalibration.from_raw(**{**dict(width=W, height=H, K_left=K, D_left=Z, K_right=K,
                                                            D_right=Z, T_right_left=_T([-0.1, 0, 0])), **kw})
    _refused(lambda: raw(T_right_left=np.full((4, 4), np.nan)), f"T_right_left: holds NaN or inf: {[np.nan] * 16}")
    for side in ("left", "right"):
        _refused(lambda: raw(**{f"K_{side}": np.full((3, 3), np.inf)}), f"{side}.K: holds NaN or inf: {[np.inf] * 9}")
        for Kb in (_K(0, 500), _K(500, 0)):
            _refused(lambda: raw(**{f"K_{side}": Kb}), f"{side}.K: fx, fy must be > 0, got {Kb.ravel().tolist()}")
        for axis, Kb in (("fx", _K(1, 500)), ("fy", _K(500, 1))):
            with pytest.raises(CalibrationError, match=rf"^{side}\.K: {axis} = 1 px is outside "):
                raw(**{f"K_{side}": Kb})
        with pytest.raises(CalibrationError, match=rf"^{side}\.K: principal point cx = 2000 px is outside "):
            raw(**{f"K_{side}": _K(500, 500, 2000)})
    Rb = np.eye(3) * 1.01
    _refused(lambda: raw(T_right_left=_T([-0.1, 0, 0], Rb)),
             f"T_right_left: rotation part is not a rotation matrix: {Rb.ravel().tolist()}")
    _refused(lambda: raw(T_right_left=_T([0, 0, 0])), "T_right_left: the two cameras are at the same position (baseline "
                                                       "0 m); a stereo pair needs a baseline > 0")
    # 1e-6 m apart is not the same position: refused by the rectified baseline's range instead
    with pytest.raises(CalibrationError, match=r"^right\.P: baseline -P\[0,3\]/P\[0,0\] = 1e-06 m is outside"):
        raw(T_right_left=_T([-1e-6, 0, 0]))
    _refused(lambda: raw(T_right_left=_T([0, -0.1, 0])),
             "T_right_left: the cameras are stacked vertically; only horizontal stereo is supported")
    # OpenCV's own refusal: its message's last line
    Dbad = np.array([0.1, 0.0, 0.0])
    with pytest.raises(cv2.error) as ref:
        cv2.stereoRectify(K, Dbad, K, Z, (W, H), np.eye(3), np.array([[-0.1], [0], [0]]),
                          flags=cv2.CALIB_ZERO_DISPARITY, alpha=0)
    _refused(lambda: raw(D_left=Dbad), "T_right_left / D: OpenCV cannot rectify this pair: "
                                       + str(ref.value).strip().splitlines()[-1])


@pytest.mark.parametrize("form", ["array", "ints", "row"])
@pytest.mark.parametrize("bad", ["left", "right"])
def test_from_raw_names_the_camera_whose_distortion_breaks_the_rectified_focal_length(bad, form):
    """Given as a float array, a list of ints or a (1, 5) row, the coefficients are shown as one list of floats."""
    from fpc_ros.core.calibration import StereoCalibration
    K, Z = _K(500, 500), np.zeros(5)
    Dbad = np.array([50.0, 0, 0, 0, 3e-7])          # 3e-7: shown as 0.0, rounded to 6 decimals
    given = {"array": Dbad, "ints": [50, 0, 0, 0, 0], "row": Dbad[None, :]}[form]
    Dl, Dr = (given, Z) if bad == "left" else (Z, given)
    t = np.array([[-0.1], [0.0], [0.0]])
    P1 = cv2.stereoRectify(K, np.ravel(Dl).astype(float), K, np.ravel(Dr).astype(float), (W, H), np.eye(3), t,
                           flags=cv2.CALIB_ZERO_DISPARITY, alpha=0)[2]
    f = float(P1[0, 0])
    assert not 0.25 <= f / 500 <= 4
    fov = np.degrees(2 * np.arctan(W / (2 * f)))
    _refused(lambda: StereoCalibration.from_raw(W, H, K, Dl, K, Dr, _T(t.ravel())),
             f"{bad}.D: rectified focal length fx' = {f:.0f} px is {f / 500:.3g}x the raw fx 500 px (sane 0.25x..4x; "
             f"horizontal field of view {fov:.1f} deg): the distortion coefficients [50.0, 0.0, 0.0, 0.0, 0.0] do not "
             "describe this lens")


@pytest.mark.parametrize("model, D", [("plumb_bob", [-0.28, 0.074, 0.0002, 1.8e-5]), ("equidistant", [0.01, -0.005, 0.001, 0])])
def test_from_raw_rectifies_rows_and_keeps_only_valid_pixels(model, D):
    """A point lands on one rectified row in both cameras at the disparity fx' b / z, through the maps; every
    rectified pixel comes from inside the raw image and the valid area reaches its border (alpha / balance 0)."""
    from fpc_ros.core.calibration import StereoCalibration
    from fpc_ros.core.geometry import R_from_quat
    Kl, Kr = _K(458.0, 457.0, 367.0, 248.0), _K(460.0, 459.0, 360.0, 250.0)
    R = R_from_quat([1, 0.002, -0.003, 0.001])
    c = StereoCalibration.from_raw(752, 480, Kl, np.array(D), Kr, np.array(D), _T([-0.11, 0.001, -0.0005], R),
                                   distortion_model=model)
    assert (c.left.name, c.right.name) == ("left", "right") and not c.is_rectified
    maps = c.rectification_maps()
    proj = cv2.fisheye.projectPoints if model == "equidistant" else cv2.projectPoints
    Dc = np.array(D, float).reshape(-1, 1)
    rng = np.random.default_rng(0)
    X = np.c_[rng.uniform(-1, 1, 20), rng.uniform(-0.6, 0.6, 20), rng.uniform(3, 8, 20)]
    rect = {}
    for k, (cam, Tc) in enumerate(((c.left, np.eye(4)), (c.right, _T([-0.11, 0.001, -0.0005], R)))):
        Xc = X @ Tc[:3, :3].T + Tc[:3, 3]
        Xr = Xc @ cam.R.T                                 # this camera's rectified frame
        uv = Xr[:, :2] / Xr[:, 2:] * [cam.P[0, 0], cam.P[1, 1]] + [cam.P[0, 2], cam.P[1, 2]]
        raw = proj(Xc.reshape(-1, 1, 3), np.zeros((3, 1)), np.zeros((3, 1)), cam.K, Dc)[0].reshape(-1, 2)
        mx, my = maps[2 * k], maps[2 * k + 1]
        at = np.rint(uv).astype(int)
        inside = (at[:, 0] >= 0) & (at[:, 0] < 752) & (at[:, 1] >= 0) & (at[:, 1] < 480)
        got = np.c_[mx[at[inside, 1], at[inside, 0]], my[at[inside, 1], at[inside, 0]]]
        # the map at the rounded rectified pixel is within the pixel's half-diagonal of the raw projection
        assert inside.sum() >= 15 and np.abs(got - raw[inside]).max() < 1.0
        rect[cam.name] = Xr
        lo, hi = (-2.0, 2.0) if model == "equidistant" else (-0.5, 0.5)
        assert mx.min() >= lo and my.min() >= lo and mx.max() <= 751 + hi and my.max() <= 479 + hi
        assert min(mx.min(), my.min(), 751 - mx.max(), 479 - my.max()) < 3.0
    # one row: the two rectified frames differ by the baseline along x only
    d = rect["left"] - rect["right"]
    assert np.allclose(d, [c.baseline_m, 0, 0], atol=1e-9)


def test_rectifier_remaps_raw_pairs_bilinearly_and_passes_colour():
    from fpc_ros.core.calibration import Rectifier, StereoCalibration
    K = _K(500.0, 500.0)
    c = StereoCalibration.from_raw(W, H, K, [-0.2, 0.05, 0, 0], K, [-0.2, 0.05, 0, 0], _T([-0.1, 0, 0.002]))
    rng = np.random.default_rng(1)
    img = rng.integers(0, 256, (H, W), dtype=np.uint8)
    out_l, out_r = Rectifier(c)(img, img[::-1].copy())
    maps = c.rectification_maps()
    f = img.astype(float)
    for out, src, mx, my in ((out_l, f, maps[0], maps[1]), (out_r, f[::-1], maps[2], maps[3])):
        # bilinear interpolation at the maps, in numpy
        x0, y0 = np.floor(mx).astype(int), np.floor(my).astype(int)
        ax, ay = mx - x0, my - y0
        x0, y0 = np.clip(x0, 0, W - 2), np.clip(y0, 0, H - 2)
        ref = (src[y0, x0] * (1 - ax) * (1 - ay) + src[y0, x0 + 1] * ax * (1 - ay) + src[y0 + 1, x0] * (1 - ax) * ay
               + src[y0 + 1, x0 + 1] * ax * ay)
        # OpenCV's bilinear weights are fixed-point (1/32): a few grey levels on a random texture, where
        # nearest-pixel sampling or no remapping is off by tens
        assert np.abs(out.astype(float) - ref)[5:-5, 5:-5].mean() < 1.5
    colour = np.dstack([img, img, img])
    cl, _ = Rectifier(c)(colour, colour)
    assert cl.shape == (H, W, 3) and np.array_equal(cl[..., 1], out_l)


# --- distortion: the undistorted focal length and the fold --------------------------------------------
@pytest.mark.parametrize("model, D", [("plumb_bob", [50.0, 0, 0, 0, 3e-7]), ("equidistant", [-0.5, 0, 0, 3e-7])])
def test_a_distortion_that_zooms_out_of_range_is_named_with_its_undistorted_focal_length(model, D):
    K, D = _K(500, 500), np.array(D)
    if model == "equidistant":
        f = cv2.fisheye.estimateNewCameraMatrixForUndistortRectify(K, D.reshape(4, 1), (W, H), np.eye(3), balance=0.0)[0, 0]
    else:
        f = cv2.getOptimalNewCameraMatrix(K, D, (W, H), 0.0)[0][0, 0]
    fov = np.degrees(2 * np.arctan(W / (2 * f))) if f > 0 else float("nan")
    shown = np.round(D, 6).tolist()
    assert shown[-1] == 0.0
    _refused(lambda: _cam(K=K, D=D, model=model),
             f"left.D: undistorted focal length fx' = {f:.0f} px is {f / 500:.3g}x the raw fx 500 px (sane 0.25x..4x; "
             f"horizontal field of view {fov:.1f} deg): the distortion coefficients {shown} do not describe this lens")


def _fold_radius_px(f, k1):
    """Radial k1 < 0: r_d = r (1 + k1 r^2) turns back at r = 1 / sqrt(-3 k1), where r_d = 2 r / 3."""
    return f * 2.0 / 3.0 / np.sqrt(-3.0 * k1)


def _k1_for_fold(f, rho):
    return -(2.0 * f / (3.0 * rho)) ** 2 / 3.0


def _fold_at(e):
    import re
    m = re.search(r"turns back at raw pixel \((-?\d+), (-?\d+)\)", str(e))
    return float(m.group(1)), float(m.group(2))


@pytest.mark.parametrize("w, h, cx, cy, fx, fy, rho, where", [
    (640, 480, 320, 240, 500, 500, 300, "x"),      # beyond the ellipse's vertical half-axis (240), inside its horizontal (320)
    (480, 640, 240, 320, 500, 500, 300, "y"),      # portrait: only along y
    (640, 480, 200, 240, 500, 500, 220, "y"),      # principal point off centre: the horizontal half-axis is 200
    (640, 480, 320, 240, 400, 500, 290, "x"),      # fx != fy: the fold's pixel radius along x is fx r_d
    (640, 480, 320, 240, 500, 500, 200, "x"),      # inside the ellipse everywhere: found on the first ray (+x)
    (640, 480, 440, 240, 500, 500, 220, "y"),      # principal point right of centre: the horizontal half-axis is 200
    (480, 640, 240, 320, 500, 500, 316, "y only"),  # inside only near the vertical axis: found on the ray along +y
])
def test_a_fold_inside_the_inscribed_ellipse_is_found_where_it_is(w, h, cx, cy, fx, fy, rho, where):
    f = fx if where == "x" else fy
    k1 = _k1_for_fold(f, rho)
    assert _fold_radius_px(f, k1) == pytest.approx(rho)
    K = _K(fx, fy, cx, cy)
    with pytest.raises(CalibrationError, match=r"fold the image") as e:
        CameraCalibration(w, h, K, [k1, 0, 0, 0, 0], "plumb_bob", np.eye(3), np.hstack([K, np.zeros((3, 1))]), "left")
    u, v = _fold_at(e.value)
    # on the fold's circle (in the undistorted image's normalised units; the sampled maximum, printed to whole
    # pixels) and inside the inscribed ellipse
    assert np.hypot((u - cx) / fx, (v - cy) / fy) * f == pytest.approx(rho, abs=1.0)
    assert ((u - cx) / min(cx, w - cx)) ** 2 + ((v - cy) / min(cy, h - cy)) ** 2 <= 1.02
    if where == "x":              # the rays are searched from +x on: a fold inside along x is reported there
        assert abs(v - cy) <= 1 and u > cx
    elif where == "y":            # outside the ellipse along x: reported off the x axis
        assert abs(v - cy) > rho / 2
    else:
        assert (u, v) == (cx, cy + rho)


@pytest.mark.parametrize("w, h, cx, cy, rho", [(640, 480, 320, 240, 330), (480, 640, 240, 320, 330),
                                               (640, 480, 200, 240, 250), (640, 480, 150, 300, 200)])
def test_a_fold_outside_the_inscribed_ellipse_is_accepted(w, h, cx, cy, rho):
    K = _K(500, 500, cx, cy)
    k1 = _k1_for_fold(500, rho)
    cam = CameraCalibration(w, h, K, [k1, 0, 0, 0, 0], "plumb_bob", np.eye(3), np.hstack([K, np.zeros((3, 1))]), "left")
    assert not cam.is_rectified


def test_from_raw_judges_a_fisheye_pair_with_the_fisheye_model():
    """Both cameras distorted, the right one beyond any lens (fisheye k1 = -0.5 folds its field of view to a
    point): named, with the rectified focal length of the fisheye rectification."""
    from fpc_ros.core.calibration import StereoCalibration
    K = _K(500, 500)
    Dl, Dr = np.array([0.05, 0, 0, 0]), np.array([-0.5, 0, 0, 0])
    t = np.array([[-0.1], [0.0], [0.0]])
    P1 = cv2.fisheye.stereoRectify(K, Dl.reshape(4, 1), K, Dr.reshape(4, 1), (W, H), np.eye(3), t,
                                   flags=cv2.CALIB_ZERO_DISPARITY, balance=0.0, fov_scale=1.0)[2]
    f = float(P1[0, 0])
    assert f / 500 < 0.25
    _refused(lambda: StereoCalibration.from_raw(W, H, K, Dl, K, Dr, _T(t.ravel()), distortion_model="equidistant"),
             f"right.D: rectified focal length fx' = {f:.0f} px is {f / 500:.3g}x the raw fx 500 px (sane 0.25x..4x; "
             f"horizontal field of view {np.degrees(2 * np.arctan(W / (2 * f))):.1f} deg): the distortion coefficients "
             "[-0.5, 0.0, 0.0, 0.0] do not describe this lens")


def test_a_fisheye_fold_is_found_with_the_fisheye_projection():
    """theta_d = theta (1 + k1 theta^2) turns back at theta = 1 / sqrt(-3 k1) (k1 = -0.38: 312 px at f 500). No
    fisheye camera with such a fold gets past the undistorted-focal check, so the search is asked directly."""
    from types import SimpleNamespace

    from fpc_ros.core.calibration import _fold_pixel
    k1 = -0.38
    th = 1 / np.sqrt(-3 * k1)
    rho = 500 * th * (1 + k1 * th * th)
    cam = SimpleNamespace(K=_K(500, 500), width=W, height=H, D=np.array([k1, 0, 0, 0]), distortion_model="equidistant")
    u, v = _fold_pixel(cam)
    assert abs(v - 240) < 1e-6 and u - 320 == pytest.approx(rho, abs=1.0)
    cam.D = np.array([-0.3, 0, 0, 0])                   # turns back at 337 px, outside the ellipse
    assert _fold_pixel(cam) is None

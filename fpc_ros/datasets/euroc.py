"""EuRoC MAV (ASL layout): reader and writer of ROOT/mav0/{cam0,cam1,state_groundtruth_estimate0}.

Each camera folder holds data.csv (``#timestamp [ns],filename``), data/*.png and sensor.yaml
(OpenCV-style ``%YAML:1.0``: T_BS, resolution, intrinsics fu fv cu cv, radial-tangential
distortion). The calibration is camera_info-style: raw K, D (plumb_bob, 4 coefficients) and
R, P from stereo rectification with T_right_left = inv(T_B_cam1) @ T_B_cam0.

Frames are cam0/cam1 rows paired by stamp (within ``pair_tol_ns``); the frame stamp is
cam0's. Rows naming a missing image and unpaired stamps are skipped and reported (one
entry each in ``skipped``, plus a warning log), never fatal. Ground truth is the body pose
(state_groundtruth_estimate0, either the original ``#timestamp, p_RS_R_x [m], ...`` header or
the ``#time(ns),px,py,pz,qw,qx,qy,qz,...`` form) times T_B_cam0, taken at the frame stamp:
a GT row within ``gt_tol_ns`` is used as is, otherwise poses are interpolated (lerp +
slerp). Frames outside the GT time range keep their images but get no ground truth; they
are reported in ``skipped``.
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from fpc_ros.core.calibration import StereoCalibration
from fpc_ros.core.geometry import (R_from_quat, Trajectory, interpolate_poses, make_T, quat_from_R, quat_problem,
                                   se3_inverse)
from fpc_ros.datasets.base import (StereoSequence, as_frame_triples, atomic_dir, check_increasing, log,
                                   parse_float, parse_int, read_gray, read_text, write_png)
from fpc_ros.errors import CalibrationError, DatasetError, InputError

#: default stamp tolerances (ns): stereo pairing and ground-truth lookup (shared data: 256 ns jitter)
PAIR_TOL_NS = 1000
GT_TOL_NS = 1000
GT_HEADER = ("#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z [], "
             "v_RS_R_x [m s^-1], v_RS_R_y [m s^-1], v_RS_R_z [m s^-1], b_w_RS_S_x [rad s^-1], "
             "b_w_RS_S_y [rad s^-1], b_w_RS_S_z [rad s^-1], b_a_RS_S_x [m s^-2], b_a_RS_S_y [m s^-2], "
             "b_a_RS_S_z [m s^-2]")
RADTAN_NAMES = ("radial-tangential", "radtan", "plumb_bob")


@dataclass(frozen=True)
class EurocCamera:
    """One EuRoC camera: size (px), K (3, 3), D (4,) radial-tangential k1 k2 p1 p2, T_body_cam (4, 4), rate_hz."""

    width: int
    height: int
    K: np.ndarray
    D: np.ndarray
    T_body_cam: np.ndarray
    rate_hz: float = 20.0


# --- sensor.yaml --------------------------------------------------------------------------------
class _TolerantLoader(yaml.SafeLoader):
    """SafeLoader that reads OpenCV tags (!!opencv-matrix and friends) as plain mappings."""


def _construct_any(loader, _suffix, node):
    if isinstance(node, yaml.MappingNode):
        return loader.construct_mapping(node, deep=True)
    if isinstance(node, yaml.SequenceNode):
        return loader.construct_sequence(node, deep=True)
    return loader.construct_scalar(node)


_TolerantLoader.add_multi_constructor("tag:yaml.org,2002:opencv", _construct_any)
_TolerantLoader.add_multi_constructor("!", _construct_any)


def load_opencv_yaml(path: Path) -> tuple[dict, list[str]]:
    """(mapping, lines) of an OpenCV-style YAML file; the %YAML:1.0 directive is blanked (line numbers kept)."""
    if not path.is_file():
        raise DatasetError(f"{path}: file not found")
    lines = read_text(path, "an OpenCV YAML file").splitlines()
    text = "\n".join("#" + t if t.lstrip().startswith("%YAML") else t for t in lines)
    try:
        doc = yaml.load(text, Loader=_TolerantLoader)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f" line {mark.line + 1}" if mark is not None else ""
        raise DatasetError(f"{path}{where}: not valid YAML ({getattr(e, 'problem', None) or e}); "
                           f"expected 'key: value' lines") from None
    if not isinstance(doc, dict):
        raise DatasetError(f"{path}: expected a YAML mapping of 'key: value' lines, got {type(doc).__name__}")
    return doc, lines


def _key_line(lines: list[str], key: str) -> str:
    rx = re.compile(rf"^\s*{re.escape(key)}\s*:")
    for n, t in enumerate(lines, 1):
        if rx.match(t):
            return f" line {n}"
    return ""


def _numbers(doc: dict, lines: list[str], key: str, n: int, path: Path, what: str) -> np.ndarray:
    """doc[key] as n floats (a list, or an OpenCV matrix mapping with 'data')."""
    if key not in doc:
        raise DatasetError(f"{path}: no '{key}:' line (expected {what})")
    v = doc[key]
    if isinstance(v, dict):
        if "data" not in v:
            raise DatasetError(f"{path}{_key_line(lines, key)}: '{key}' has no 'data:' list (expected {what})")
        v = v["data"]
    if not isinstance(v, (list, tuple)):
        raise DatasetError(f"{path}{_key_line(lines, key)}: '{key}' is '{v}', expected a list of {n} numbers ({what})")
    if len(v) != n:
        raise DatasetError(f"{path}{_key_line(lines, key)}: '{key}' holds {len(v)} values, expected {n} ({what})")
    try:
        a = np.array([float(x) for x in v])
    except (TypeError, ValueError):
        raise DatasetError(f"{path}{_key_line(lines, key)}: '{key}' holds a non-number, expected {n} numbers "
                           f"({what}): {v}") from None
    if not np.all(np.isfinite(a)):
        raise DatasetError(f"{path}{_key_line(lines, key)}: '{key}' holds NaN or inf ({what})")
    return a


def read_euroc_camera(path: str | Path) -> EurocCamera:
    """A camera's sensor.yaml -> EurocCamera."""
    path = Path(path)
    doc, lines = load_opencv_yaml(path)
    T = _numbers(doc, lines, "T_BS", 16, path, "the 4x4 row-major body-from-sensor transform").reshape(4, 4)
    if np.abs(T[3] - [0, 0, 0, 1]).max() > 1e-9 or np.abs(T[:3, :3] @ T[:3, :3].T - np.eye(3)).max() > 1e-6:
        raise DatasetError(f"{path}{_key_line(lines, 'T_BS')}: T_BS is not a rigid transform: {T.ravel().tolist()}")
    w, h = _numbers(doc, lines, "resolution", 2, path, "[width, height] in pixels")
    if w <= 0 or h <= 0 or w != int(w) or h != int(h):
        raise DatasetError(f"{path}{_key_line(lines, 'resolution')}: resolution [{w}, {h}] must be positive integers")
    fu, fv, cu, cv = _numbers(doc, lines, "intrinsics", 4, path, "[fu, fv, cu, cv] in pixels")
    if fu <= 0 or fv <= 0:
        raise DatasetError(f"{path}{_key_line(lines, 'intrinsics')}: intrinsics fu = {fu:g}, fv = {fv:g}: "
                           "focal lengths must be > 0 px")
    model = str(doc.get("camera_model", "pinhole"))
    if model != "pinhole":
        raise DatasetError(f"{path}{_key_line(lines, 'camera_model')}: camera_model '{model}', expected 'pinhole'")
    dm = str(doc.get("distortion_model", "radial-tangential"))
    if dm not in RADTAN_NAMES:
        raise DatasetError(f"{path}{_key_line(lines, 'distortion_model')}: distortion_model '{dm}', expected "
                           f"'radial-tangential'")
    D = _numbers(doc, lines, "distortion_coefficients", 4, path, "[k1, k2, p1, p2]")
    rate = doc.get("rate_hz", 20.0)
    try:
        rate = float(rate)
    except (TypeError, ValueError):
        raise DatasetError(f"{path}{_key_line(lines, 'rate_hz')}: rate_hz '{rate}' is not a number") from None
    K = np.array([[fu, 0.0, cu], [0.0, fv, cv], [0.0, 0.0, 1.0]])
    return EurocCamera(int(w), int(h), K, D, T, rate)


def euroc_calibration(cam0: EurocCamera, cam1: EurocCamera, where: str = "mav0") -> StereoCalibration:
    """camera_info-style stereo calibration: raw K, D + R, P from rectification."""
    if (cam0.width, cam0.height) != (cam1.width, cam1.height):
        raise DatasetError(f"{where}: cameras of different sizes: cam1 is {cam1.width}x{cam1.height}, "
                           f"cam0 is {cam0.width}x{cam0.height} (expected equal resolutions)")
    T_right_left = se3_inverse(cam1.T_body_cam) @ cam0.T_body_cam
    try:
        return StereoCalibration.from_raw(cam0.width, cam0.height, cam0.K, cam0.D, cam1.K, cam1.D,
                                          T_right_left, "plumb_bob")
    except CalibrationError as e:
        raise DatasetError(f"{where}: cam0/cam1 sensor.yaml do not form a usable stereo pair: {e}") from None


# --- csv files ----------------------------------------------------------------------------------
def _csv_rows(path: Path) -> list[tuple[int, list[str]]]:
    """(1-based line, comma-separated fields) of the non-comment, non-empty lines."""
    if not path.is_file():
        raise DatasetError(f"{path}: file not found")
    out = []
    for n, t in enumerate(read_text(path, "comma-separated values").splitlines(), 1):
        t = t.strip()
        if t and not t.startswith("#"):
            out.append((n, [f.strip() for f in t.split(",")]))
    return out


def read_image_csv(path: str | Path) -> list[tuple[int, int, str]]:
    """cam data.csv -> [(line, stamp_ns, filename)], stamps strictly increasing."""
    path = Path(path)
    rows = []
    for n, f in _csv_rows(path):
        if len(f) != 2:
            raise DatasetError(f"{path} line {n}: expected 2 fields 'timestamp [ns],filename', got {len(f)}")
        name = Path(f[1])
        if name.is_absolute() or ".." in name.parts or not name.parts or "\\" in f[1]:
            raise DatasetError(f"{path} line {n}: file name '{f[1]}' must be a relative path inside the camera's "
                               "data/ folder (no leading '/', no '..', no '\\')")
        rows.append((n, parse_int(f[0], path, n, "a timestamp in ns"), f[1]))
    check_increasing(np.array([r[1] for r in rows], dtype=np.int64), str(path), [r[0] for r in rows])
    return rows


def read_groundtruth_csv(path: str | Path) -> Trajectory:
    """state_groundtruth_estimate0/data.csv -> Trajectory of T_R_S (timestamp, p xyz, q wxyz, ...)."""
    path = Path(path)
    stamps, T = [], []
    lines = []
    for n, f in _csv_rows(path):
        if len(f) < 8:
            raise DatasetError(f"{path} line {n}: expected at least 8 fields (timestamp, p x y z, q w x y z), "
                               f"got {len(f)}")
        stamps.append(parse_int(f[0], path, n, "a timestamp in ns"))
        v = [parse_float(x, path, n, "a position or quaternion component") for x in f[1:8]]
        why = quat_problem(v[3:7])
        if why:
            raise DatasetError(f"{path} line {n}: {why} (expected q_RS w x y z of unit norm)")
        try:
            T.append(make_T(R_from_quat(v[3:7]), v[0:3]))
        except InputError as e:
            raise DatasetError(f"{path} line {n}: {e}") from None
        lines.append(n)
    if not stamps:
        raise DatasetError(f"{path}: no ground-truth rows")
    stamps = np.array(stamps, dtype=np.int64)
    check_increasing(stamps, str(path), lines)
    return Trajectory(stamps, np.array(T))


def poses_at(gt: Trajectory, query_ns: np.ndarray, tol_ns: int) -> tuple[np.ndarray, np.ndarray]:
    """(mask (M,), poses (K, 4, 4)) of ground truth at query stamps: the nearest row within tol_ns, else
    interpolated inside the GT range; queries outside the range (beyond tol) get none (mask False)."""
    q = np.asarray(query_ns, dtype=np.int64)
    s = gt.stamps_ns
    j = np.clip(np.searchsorted(s, q), 1, max(len(s) - 1, 1))
    lo, hi = s[j - 1], s[np.minimum(j, len(s) - 1)]
    near = np.where(np.abs(q - lo) <= np.abs(hi - q), j - 1, np.minimum(j, len(s) - 1))
    snap = np.abs(s[near] - q) <= tol_ns
    inside = (q >= s[0]) & (q <= s[-1])
    mask = snap | inside
    out = np.empty((int(mask.sum()), 4, 4))
    k = 0
    for i in np.nonzero(mask)[0]:
        out[k] = gt.T_world_cam[near[i]] if snap[i] else interpolate_poses(s, gt.T_world_cam, q[i:i + 1])[0]
        k += 1
    return mask, out


# --- reader -------------------------------------------------------------------------------------
def _mav0(root: Path) -> Path:
    if (root / "mav0").is_dir():
        return root / "mav0"
    if root.name == "mav0" and (root / "cam0").is_dir():
        return root
    raise DatasetError(f"{root / 'mav0'}: EuRoC folder not found (expected ROOT/mav0/ with cam0/, cam1/)")


def read_euroc(root: str | Path, pair_tol_ns: int = PAIR_TOL_NS, gt_tol_ns: int = GT_TOL_NS) -> StereoSequence:
    """Read an EuRoC ASL folder (ROOT holds mav0/) into a StereoSequence of the paired stereo frames."""
    root = Path(root)
    mav = _mav0(root)
    cams, rows, names = [], [], []
    for c in ("cam0", "cam1"):
        d = mav / c
        if not d.is_dir():
            raise DatasetError(f"{d}: camera folder not found (expected data.csv, data/, sensor.yaml)")
        if not (d / "data").is_dir():
            raise DatasetError(f"{d / 'data'}: image folder not found")
        cams.append(read_euroc_camera(d / "sensor.yaml"))
        rows.append(read_image_csv(d / "data.csv"))
        names.append(set(p.name for p in (d / "data").iterdir()))
    cam1_yaml = mav / "cam1" / "sensor.yaml"
    yamls = {"cam0": mav / "cam0" / "sensor.yaml", "cam1": cam1_yaml}
    at = lambda c, key: f"{yamls[c]}{_key_line(read_text(yamls[c]).splitlines(), key)}"
    baseline = float(np.linalg.norm((se3_inverse(cams[1].T_body_cam) @ cams[0].T_body_cam)[:3, 3]))
    if baseline < 1e-6:
        raise DatasetError(f"{at('cam1', 'T_BS')}: T_BS puts cam1 at cam0's position (baseline {baseline:.3g} m, "
                           f"cam0 in {yamls['cam0']}); a stereo pair needs two positions")
    try:
        calib = euroc_calibration(cams[0], cams[1], at("cam1", "resolution"))
    except DatasetError as e:  # name the camera and the line whose values are implausible
        b = re.search(r"stereo pair: (right\.P: baseline .*)", str(e))
        if b is not None:
            raise DatasetError(f"{at('cam1', 'T_BS')}: T_BS (cam0 in {yamls['cam0']}): {b.group(1)}") from None
        m = re.search(r"stereo pair: (left|right)\.(D|K|width/height): (.*)", str(e))
        if m is None:
            raise
        cam = "cam0" if m.group(1) == "left" else "cam1"
        key = {"D": "distortion_coefficients", "K": "intrinsics", "width/height": "resolution"}[m.group(2)]
        raise DatasetError(f"{at(cam, key)}: {key}: {m.group(3)}") from None

    skipped: list[str] = []
    counts = {"cam0 missing": 0, "cam1 missing": 0, "unpaired": 0}

    def missing(c: int, row) -> bool:
        return Path(row[2]).name not in names[c] and not (mav / f"cam{c}" / "data" / row[2]).is_file()

    def report_missing(c: int, row):
        counts[f"cam{c} missing"] += 1
        skipped.append(f"{mav / f'cam{c}' / 'data.csv'} line {row[0]}: image {row[2]} is missing; frame "
                       f"{row[1]} skipped")

    pairs = []
    i = j = 0
    r0, r1 = rows
    while i < len(r0) or j < len(r1):
        a = r0[i] if i < len(r0) else None
        b = r1[j] if j < len(r1) else None
        if a is not None and b is not None and abs(a[1] - b[1]) <= pair_tol_ns:
            m0, m1 = missing(0, a), missing(1, b)
            if m0:
                report_missing(0, a)
            if m1:
                report_missing(1, b)
            if not (m0 or m1):
                pairs.append((a, b))
            i, j = i + 1, j + 1
            continue
        c, row = (0, a) if b is None or (a is not None and a[1] < b[1]) else (1, b)
        other = "cam1" if c == 0 else "cam0"
        counts["unpaired"] += 1
        note = " (its image is missing too)" if missing(c, row) else ""
        skipped.append(f"{mav / f'cam{c}' / 'data.csv'} line {row[0]}: stamp {row[1]} has no {other} row within "
                       f"{pair_tol_ns} ns; frame skipped{note}")
        i, j = (i + 1, j) if c == 0 else (i, j + 1)
    if counts["cam0 missing"] or counts["cam1 missing"] or counts["unpaired"]:
        log.warning("%s: skipped rows: %d cam0 rows with missing images (of %d), %d cam1 (of %d), %d unpaired "
                    "stamps; %d stereo frames remain (details in StereoSequence.skipped)", mav,
                    counts["cam0 missing"], len(r0), counts["cam1 missing"], len(r1), counts["unpaired"], len(pairs))
    if not pairs:
        raise DatasetError(f"{mav}: no cam0/cam1 row pair (stamps within {pair_tol_ns} ns) has both images")

    paths = [(mav / "cam0" / "data" / a[2], mav / "cam1" / "data" / b[2]) for a, b in pairs]
    stamps = np.array([a[1] for a, _ in pairs], dtype=np.int64)
    w, h = calib.image_size
    for p in paths[0]:
        img = read_gray(p)
        if img.shape != (h, w):
            raise DatasetError(f"{p}: image is {img.shape[1]}x{img.shape[0]}, sensor.yaml resolution says {w}x{h}")

    gt = None
    gt_path = mav / "state_groundtruth_estimate0" / "data.csv"
    if gt_path.is_file():
        T_R_S = read_groundtruth_csv(gt_path)
        gt_yaml = gt_path.parent / "sensor.yaml"
        T_B_S = np.eye(4)
        if gt_yaml.is_file():
            doc, lines = load_opencv_yaml(gt_yaml)
            if "T_BS" in doc:
                T_B_S = _numbers(doc, lines, "T_BS", 16, gt_yaml, "the 4x4 body-from-sensor transform").reshape(4, 4)
        T_W_B = Trajectory(T_R_S.stamps_ns, T_R_S.T_world_cam @ se3_inverse(T_B_S))
        mask, T_WB = poses_at(T_W_B, stamps, gt_tol_ns)
        gt = Trajectory(stamps[mask], T_WB @ cams[0].T_body_cam)
        if not mask.all():
            out = stamps[~mask]
            msg = (f"{gt_path}: {len(out)} of {len(stamps)} frames (stamps {int(out[0])}..{int(out[-1])}) lie "
                   f"outside the ground truth's range [{int(T_W_B.stamps_ns[0])}, {int(T_W_B.stamps_ns[-1])}] ns "
                   f"(+-{gt_tol_ns} ns) and have no ground truth")
            skipped.append(msg)
            log.warning(msg)
    else:
        log.info("%s: no ground truth (state_groundtruth_estimate0/data.csv absent)", mav)

    def load(k: int) -> tuple[np.ndarray, np.ndarray]:
        pl, pr = paths[k]
        left, right = read_gray(pl), read_gray(pr)
        for img, p in ((left, pl), (right, pr)):
            if img.shape != (h, w):
                raise DatasetError(f"{p}: image is {img.shape[1]}x{img.shape[0]}, sensor.yaml resolution says {w}x{h}")
        return left, right

    name = root.name if root.name != "mav0" else root.parent.name
    return StereoSequence(f"euroc_{name}", calib, stamps, gt, skipped, load_pair=load)


# --- writer -------------------------------------------------------------------------------------
def _r(x) -> str:
    return repr(float(x))


def _sensor_yaml(cam: EurocCamera, name: str) -> str:
    T = np.asarray(cam.T_body_cam, dtype=float).reshape(-1)
    rows = ",\n         ".join(", ".join(_r(v) for v in T[4 * k:4 * k + 4]) for k in range(4))
    K = np.asarray(cam.K, dtype=float)
    rate = int(cam.rate_hz) if float(cam.rate_hz).is_integer() else _r(cam.rate_hz)
    return ("%YAML:1.0\n# General sensor definitions.\nsensor_type: camera\n"
            f"comment: {name} written by fpc_ros\n\n# Sensor extrinsics wrt. the body-frame.\n"
            f"T_BS:\n  cols: 4\n  rows: 4\n  data: [{rows}]\n\n# Camera specific definitions.\n"
            f"rate_hz: {rate}\nresolution: [{int(cam.width)}, {int(cam.height)}]\ncamera_model: pinhole\n"
            f"intrinsics: [{_r(K[0, 0])}, {_r(K[1, 1])}, {_r(K[0, 2])}, {_r(K[1, 2])}] #fu, fv, cu, cv\n"
            "distortion_model: radial-tangential\n"
            f"distortion_coefficients: [{', '.join(_r(v) for v in np.asarray(cam.D).reshape(-1))}]\n")


def _check_camera(cam: EurocCamera, name: str) -> None:
    K = np.asarray(cam.K, dtype=float)
    if K.shape != (3, 3) or K[0, 1] != 0 or K[1, 0] != 0 or K[2, 0] != 0 or K[2, 1] != 0 or K[2, 2] != 1:
        raise DatasetError(f"{name}: EuRoC intrinsics hold fu fv cu cv only; K must be [[fu,0,cu],[0,fv,cv],[0,0,1]], "
                           f"got {K.ravel().tolist()}")
    if np.asarray(cam.D).size != 4:
        raise DatasetError(f"{name}: EuRoC radial-tangential distortion takes 4 coefficients, got {np.asarray(cam.D).size}")
    if np.asarray(cam.T_body_cam).shape != (4, 4):
        raise DatasetError(f"{name}: T_body_cam must be (4, 4), got {np.asarray(cam.T_body_cam).shape}")


def write_euroc(root: str | Path, cam0: EurocCamera, cam1: EurocCamera, frames,
                ground_truth_body: Trajectory | None = None, overwrite: bool = False) -> Path:
    """Write a stereo sequence in the EuRoC ASL layout ROOT/mav0/... (created atomically). Returns ``root``.

    frames: (stamp_ns, left, right) triples or a StereoSequence; images (H, W) uint8 raw (distorted)
    of the cameras' resolution. ground_truth_body: T_world_body (the GT file's p_RS_R, q_RS with
    R = world, S = body); velocities are finite differences, biases zero. Numbers use repr().
    """
    root = Path(root)
    for cam, name in ((cam0, "cam0"), (cam1, "cam1")):
        _check_camera(cam, name)
    if (cam0.width, cam0.height) != (cam1.width, cam1.height):
        raise DatasetError(f"cam1: cameras of different sizes: {cam1.width}x{cam1.height} vs cam0 "
                           f"{cam0.width}x{cam0.height} (expected equal)")
    w, h = int(cam0.width), int(cam0.height)
    with atomic_dir(root, overwrite) as tmp:
        mav = tmp / "mav0"
        for c, cam in (("cam0", cam0), ("cam1", cam1)):
            (mav / c / "data").mkdir(parents=True)
            (mav / c / "sensor.yaml").write_text(_sensor_yaml(cam, c))
        (mav / "body.yaml").write_text("%YAML:1.0\ncomment: body frame of a sequence written by fpc_ros\n")
        csv = ["#timestamp [ns],filename\n"]
        prev = None
        for i, (s, left, right) in enumerate(as_frame_triples(frames)):
            if prev is not None and s <= prev:
                raise DatasetError(f"frame {i}: stamp {s} ns is not greater than the previous {prev} ns")
            for side, img in (("left", left), ("right", right)):
                if np.asarray(img).shape != (h, w):
                    raise DatasetError(f"frame {i}: {side} image is {np.asarray(img).shape}, expected ({h}, {w})")
            write_png(mav / "cam0" / "data" / f"{s}.png", left)
            write_png(mav / "cam1" / "data" / f"{s}.png", right)
            csv.append(f"{s},{s}.png\n")
            prev = s
        for c in ("cam0", "cam1"):
            (mav / c / "data.csv").write_text("".join(csv))
        if ground_truth_body is not None:
            g = ground_truth_body
            d = mav / "state_groundtruth_estimate0"
            d.mkdir()
            (d / "sensor.yaml").write_text(
                "%YAML:1.0\nsensor_type: visual-inertial\ncomment: exact ground truth written by fpc_ros\n\n"
                "T_BS:\n  cols: 4\n  rows: 4\n  data: [1.0, 0.0, 0.0, 0.0,\n         0.0, 1.0, 0.0, 0.0,\n"
                "         0.0, 0.0, 1.0, 0.0,\n         0.0, 0.0, 0.0, 1.0]\n")
            p = g.positions
            v = (np.gradient(p, (g.stamps_ns - g.stamps_ns[0]).astype(np.float64) * 1e-9, axis=0) if len(g) >= 2
                 else np.zeros_like(p))
            out = [GT_HEADER + "\n"]
            for k in range(len(g)):
                q = quat_from_R(g.T_world_cam[k, :3, :3])
                vals = list(p[k]) + list(q) + list(v[k]) + [0.0] * 6
                out.append(f"{int(g.stamps_ns[k])}," + ",".join(_r(x) for x in vals) + "\n")
            (d / "data.csv").write_text("".join(out))
    return root


def euroc_cameras_from_calib(calib: StereoCalibration, T_body_cam0: np.ndarray, T_right_left: np.ndarray,
                             rate_hz: float = 20.0) -> tuple[EurocCamera, EurocCamera]:
    """EurocCameras from raw intrinsics (calib's K, D) and the rig extrinsics; T_body_cam1 = T_body_cam0 @ inv(T_right_left)."""
    L, R = calib.left, calib.right
    T_b0 = np.asarray(T_body_cam0, dtype=float)
    T_b1 = T_b0 @ se3_inverse(np.asarray(T_right_left, dtype=float))
    return (EurocCamera(L.width, L.height, L.K.copy(), L.D[:4].copy(), T_b0, rate_hz),
            EurocCamera(R.width, R.height, R.K.copy(), R.D[:4].copy(), T_b1, rate_hz))

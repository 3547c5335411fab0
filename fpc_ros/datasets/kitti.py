"""KITTI odometry: reader and writer of ROOT/sequences/NN/{image_0,image_1,calib.txt,times.txt} + ROOT/poses/NN.txt.

Images are already rectified, so the calibration is camera_info-style with D = 0, R = I and
P0 (left), P1 (right) from calib.txt. Ground truth (poses/NN.txt, 3x4 row-major T_world_cam0,
one line per times.txt line) is optional: sequences 11-21 have none.

Sequence length: the frames of times.txt whose image_0 AND image_1 files both exist (the
shared snippet of sequence 06 has times/poses for 1101 frames but images for 36). Frames
without their pair are left out and reported in ``skipped`` as one summary line.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from fpc_ros.core.calibration import CameraCalibration, StereoCalibration
from fpc_ros.core.geometry import Trajectory, rotation_problem
from fpc_ros.datasets.base import (StereoSequence, as_frame_triples, atomic_dir, check_increasing,
                                   log, ns_to_seconds, parse_floats, read_gray, read_text, seconds_to_ns,
                                   write_png)
from fpc_ros.errors import CalibrationError, DatasetError

#: the order of the unlabeled calib.txt form (lines of 12 numbers, as the KITTI devkit's own files)
CALIB_LABELS = ("P0", "P1", "P2", "P3", "Tr")
#: zero distortion published with rectified images (plumb_bob's 5 coefficients, as ROS drivers do)
ZERO_D = np.zeros(5)


def sequence_name(sequence) -> str:
    """'06' for 6, '6' or '06'."""
    s = str(sequence)
    return f"{int(s):02d}" if s.isdigit() else s


def _lines(path: Path) -> list[tuple[int, str]]:
    """(1-based line number, stripped text) of the non-empty lines; the final newline is optional."""
    if not path.is_file():
        raise DatasetError(f"{path}: file not found")
    return [(n, t.strip()) for n, t in enumerate(read_text(path).splitlines(), 1) if t.strip()]


def read_kitti_calib(path: str | Path) -> dict[str, np.ndarray]:
    """calib.txt -> {'P0': (3, 4), 'P1': (3, 4), ... 'Tr': (3, 4)}; labeled ('P0: ...') or unlabeled form.

    P0 and P1 are required; P2, P3 and Tr are optional.
    """
    path = Path(path)
    lines = _lines(path)
    out: dict[str, np.ndarray] = {}
    labeled = bool(lines) and lines[0][1].split()[0].endswith(":")
    for k, (n, text) in enumerate(lines):
        tokens = text.split()
        if labeled:
            if not tokens[0].endswith(":"):
                raise DatasetError(f"{path} line {n}: expected a label such as 'P1:' before the numbers "
                                   f"(the file's first line is labeled), got '{tokens[0]}'")
            label, tokens = tokens[0][:-1], tokens[1:]
            if label in out:
                raise DatasetError(f"{path} line {n}: label '{label}:' appears twice")
        else:
            if tokens[0].endswith(":"):
                raise DatasetError(f"{path} line {n}: unexpected label '{tokens[0]}' in an unlabeled calib file")
            if k >= len(CALIB_LABELS):
                raise DatasetError(f"{path} line {n}: unlabeled calib files hold at most {len(CALIB_LABELS)} "
                                   f"lines ({', '.join(CALIB_LABELS)})")
            label = CALIB_LABELS[k]
        out[label] = parse_floats(tokens, 12, path, n, f"the 3x4 matrix '{label}'").reshape(3, 4)
    for need in ("P0", "P1"):
        if need not in out:
            raise DatasetError(f"{path}: no '{need}' line (expected 'P0:' and 'P1:' lines of 12 numbers, "
                               f"or the unlabeled form)")
    return out


def read_kitti_times(path: str | Path) -> np.ndarray:
    """times.txt (one time in seconds a line) -> stamps (N,) int64 ns, strictly increasing."""
    path = Path(path)
    lines = _lines(path)
    stamps = []
    for n, text in lines:
        if len(text.split()) != 1:
            raise DatasetError(f"{path} line {n}: expected one time in seconds, got '{text}'")
        stamps.append(seconds_to_ns(text, path, n))
    stamps = np.array(stamps, dtype=np.int64)
    check_increasing(stamps, str(path), [n for n, _ in lines])
    return stamps


def read_kitti_poses(path: str | Path) -> np.ndarray:
    """poses/NN.txt (one 3x4 row-major T_world_cam0 a line) -> (N, 4, 4)."""
    path = Path(path)
    T = []
    for n, text in _lines(path):
        M = np.eye(4)
        M[:3] = parse_floats(text.split(), 12, path, n, "a 3x4 row-major pose").reshape(3, 4)
        why = rotation_problem(M[:3, :3])
        if why:
            raise DatasetError(f"{path} line {n}: {why} (expected a 3x4 row-major rigid pose [R | t])")
        T.append(M)
    return np.array(T).reshape(-1, 4, 4)


def kitti_calibration(P: dict[str, np.ndarray], width: int, height: int, where: str) -> StereoCalibration:
    """Rectified camera_info-style calibration from P0 (left) and P1 (right): D = 0, R = I, K = P[:, :3]."""
    try:
        cam = lambda Pm, name: CameraCalibration(width, height, Pm[:, :3], ZERO_D, "plumb_bob", np.eye(3), Pm, name)
        return StereoCalibration(cam(P["P0"], "left"), cam(P["P1"], "right"))
    except CalibrationError as e:
        raise DatasetError(f"{where}: P0/P1 do not form a rectified stereo pair: {e}") from None


def _ranges(idx: list[int]) -> str:
    """[3,4,5,9] -> '3-5, 9'."""
    out, i = [], 0
    while i < len(idx):
        j = i
        while j + 1 < len(idx) and idx[j + 1] == idx[j] + 1:
            j += 1
        out.append(str(idx[i]) if i == j else f"{idx[i]}-{idx[j]}")
        i = j + 1
    return ", ".join(out)


def read_kitti(root: str | Path, sequence="06", calib_name: str = "calib.txt") -> StereoSequence:
    """Read ROOT/sequences/NN (+ ROOT/poses/NN.txt when present) into a StereoSequence."""
    root = Path(root)
    seq = sequence_name(sequence)
    sdir = root / "sequences" / seq
    if not sdir.is_dir():
        raise DatasetError(f"{sdir}: KITTI sequence folder not found (expected ROOT/sequences/{seq}/ with "
                           f"image_0/, image_1/, calib.txt, times.txt)")
    dirs = (sdir / "image_0", sdir / "image_1")
    for d in dirs:
        if not d.is_dir():
            raise DatasetError(f"{d}: image folder not found (expected NNNNNN.png files)")
    P = read_kitti_calib(sdir / calib_name)
    stamps_all = read_kitti_times(sdir / "times.txt")
    n_all = len(stamps_all)

    pose_path = root / "poses" / f"{seq}.txt"
    T_all = None
    if pose_path.is_file():
        T_all = read_kitti_poses(pose_path)
        if len(T_all) != n_all:
            raise DatasetError(f"{pose_path}: {len(T_all)} poses but {sdir / 'times.txt'} has {n_all} lines "
                               f"(expected one pose per frame)")

    names = [set(p.name for p in d.glob("*.png")) for d in dirs]
    keep = [i for i in range(n_all) if f"{i:06d}.png" in names[0] and f"{i:06d}.png" in names[1]]
    skipped = []
    kept = set(keep)
    missing = [i for i in range(n_all) if i not in kept]
    if missing:
        skipped.append(f"{sdir}: {len(missing)} of {n_all} frames in times.txt lack image_0 or image_1 "
                       f"(frames {_ranges(missing)}); the sequence is the {len(keep)} frames with both images")
    extra = sorted(n for n in names[0] | names[1] if not (n[:-4].isdigit() and int(n[:-4]) < n_all))
    if extra:
        skipped.append(f"{sdir}: {len(extra)} images have no line in times.txt and are ignored "
                       f"(first {extra[0]})")
    for s in skipped:
        log.warning(s)
    if not keep:
        raise DatasetError(f"{sdir}: no frame has both image_0/NNNNNN.png and image_1/NNNNNN.png "
                           f"for the {n_all} lines of times.txt")

    first = f"{keep[0]:06d}.png"
    left0, right0 = read_gray(dirs[0] / first), read_gray(dirs[1] / first)
    if left0.shape != right0.shape:
        raise DatasetError(f"{dirs[1] / first}: cameras of different sizes: image_1 is "
                           f"{right0.shape[1]}x{right0.shape[0]}, image_0 is {left0.shape[1]}x{left0.shape[0]} "
                           f"(expected equal sizes)")
    calib = kitti_calibration(P, left0.shape[1], left0.shape[0], str(sdir / calib_name))

    keep_a = np.array(keep)
    stamps = stamps_all[keep_a]
    gt = None if T_all is None else Trajectory(stamps, T_all[keep_a])

    def load(i: int) -> tuple[np.ndarray, np.ndarray]:
        name = f"{keep[i]:06d}.png"
        left, right = read_gray(dirs[0] / name), read_gray(dirs[1] / name)
        for img, d in ((left, dirs[0]), (right, dirs[1])):
            if img.shape != left0.shape:
                raise DatasetError(f"{d / name}: image is {img.shape[1]}x{img.shape[0]}, expected "
                                   f"{left0.shape[1]}x{left0.shape[0]} like frame {first}")
        return left, right

    return StereoSequence(f"kitti_{seq}", calib, stamps, gt, skipped, load_pair=load)


def _fmt(values) -> str:
    return " ".join(f"{float(v):.12e}" for v in np.asarray(values).reshape(-1))


def write_kitti(root: str | Path, sequence, calib: StereoCalibration, frames, ground_truth: Trajectory | None = None,
                stamps_ns=None, overwrite: bool = False) -> Path:
    """Write a rectified stereo sequence in the KITTI odometry layout under ``root`` (created atomically).

    frames: (stamp_ns, left, right) triples, a StereoSequence, or (left, right) pairs with
    stamps_ns; images (H, W) uint8 of the calibration's size. ground_truth, when given, must
    hold a pose (T_world_cam0) for every frame stamp. Numbers are written as '%.12e'
    (read back to ~1e-12 relative); times as exact decimal seconds. Returns ``root``.
    """
    root = Path(root)
    seq = sequence_name(sequence)
    for cam in (calib.left, calib.right):
        if np.any(cam.D) or not np.allclose(cam.R, np.eye(3), rtol=0, atol=1e-12) or not np.array_equal(cam.K, cam.P[:, :3]):
            raise DatasetError(f"{root}: the KITTI layout holds rectified images only (D = 0, R = I, K = P[:, :3]); "
                               f"{cam.name} camera is not (write raw cameras with write_euroc)")
    w, h = calib.image_size
    with atomic_dir(root, overwrite) as tmp:
        sdir = tmp / "sequences" / seq
        d0, d1 = sdir / "image_0", sdir / "image_1"
        d0.mkdir(parents=True)
        d1.mkdir()
        (sdir / "calib.txt").write_text(f"P0: {_fmt(calib.left.P)}\nP1: {_fmt(calib.right.P)}\n")
        stamps = []
        for i, (s, left, right) in enumerate(as_frame_triples(frames, stamps_ns)):
            for side, img in (("left", left), ("right", right)):
                if np.asarray(img).shape != (h, w):
                    raise DatasetError(f"frame {i}: {side} image is {np.asarray(img).shape}, expected ({h}, {w})")
            if stamps and s <= stamps[-1]:
                raise DatasetError(f"frame {i}: stamp {s} ns is not greater than the previous {stamps[-1]} ns")
            write_png(d0 / f"{i:06d}.png", left)
            write_png(d1 / f"{i:06d}.png", right)
            stamps.append(s)
        (sdir / "times.txt").write_text("".join(ns_to_seconds(s) + "\n" for s in stamps))
        if ground_truth is not None:
            if not np.array_equal(ground_truth.stamps_ns, np.array(stamps, dtype=np.int64)):
                raise DatasetError(f"{root}: KITTI poses/{seq}.txt needs one pose per frame; ground truth has "
                                   f"{len(ground_truth)} poses at other stamps than the {len(stamps)} frames")
            (tmp / "poses").mkdir()
            (tmp / "poses" / f"{seq}.txt").write_text(
                "".join(_fmt(T[:3]) + "\n" for T in ground_truth.T_world_cam))
    return root

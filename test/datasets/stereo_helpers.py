"""Small generated stereo data for the dataset tests (seeded numpy; no renderer needed)."""
from __future__ import annotations

import numpy as np

from fpc_ros.core.calibration import StereoCalibration
from fpc_ros.core.geometry import R_from_quat, Trajectory, make_T
from fpc_ros.datasets.euroc import EurocCamera

W, H = 64, 48
#: EuRoC-like absolute stamps: 19 digits, beyond float64's exact range
T0_NS = 1403715273262142976


def rectified_calib(w: int = W, h: int = H) -> StereoCalibration:
    """A KITTI-like rectified pair with awkward (non-round) numbers."""
    return StereoCalibration.rectified(w, h, 50.123456789012, 50.987654321098, 31.7071067811, 23.3141592653,
                                       0.537150653268)


def random_poses(n: int, seed: int = 0) -> np.ndarray:
    """(n, 4, 4) poses with random rotations and translations of metres."""
    rng = np.random.default_rng(seed)
    return np.stack([make_T(R_from_quat(rng.normal(size=4)), rng.normal(scale=20.0, size=3)) for _ in range(n)])


def random_frames(stamps_ns, w: int = W, h: int = H, seed: int = 0) -> list[tuple[int, np.ndarray, np.ndarray]]:
    """(stamp_ns, left, right) triples of random uint8 images (every grey level exercised)."""
    rng = np.random.default_rng(seed)
    return [(int(s), rng.integers(0, 256, (h, w), dtype=np.uint8), rng.integers(0, 256, (h, w), dtype=np.uint8))
            for s in stamps_ns]


def euroc_cameras(w: int = W, h: int = H) -> tuple[EurocCamera, EurocCamera]:
    """EuRoC-like cameras: radtan distortion, cam1 11 cm to the right of cam0, both rotated into the body."""
    R_b_c = np.array([[0.0148655429818, -0.999880929698, 0.00414029679422],
                      [0.999557249008, 0.0149672133247, 0.025715529948],
                      [-0.0257744366974, 0.00375618835797, 0.999660727178]])
    U, _, Vt = np.linalg.svd(R_b_c)
    R_b_c = U @ Vt  # exactly orthonormal
    T_b0 = make_T(R_b_c, [-0.0216401454975, -0.064676986768, 0.00981073058949])
    T_b1 = T_b0 @ make_T(np.eye(3), [0.110073808127, 0.000399121547014, -0.000853702503])
    K0 = np.array([[45.8654, 0, 36.7215], [0, 45.7296, 24.8375], [0, 0, 1.0]]) * [[w / 75.2], [h / 48.0], [1]]
    K1 = np.array([[45.7587, 0, 37.9999], [0, 45.6134, 25.5238], [0, 0, 1.0]]) * [[w / 75.2], [h / 48.0], [1]]
    D0 = np.array([-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05])
    D1 = np.array([-0.28368365, 0.07451284, -0.00010473, -3.55590700e-05])
    return EurocCamera(w, h, K0, D0, T_b0, 20.0), EurocCamera(w, h, K1, D1, T_b1, 20.0)


def trajectory(stamps_ns, seed: int = 0) -> Trajectory:
    return Trajectory(np.asarray(stamps_ns, dtype=np.int64), random_poses(len(stamps_ns), seed))


def rewrite_bag(good, out, edit):
    """A copy ``out`` of the rosbag2 bag ``good`` whose messages pass through ``edit(topic, k, msg)`` (k: the
    message's index on its topic; the message's d / k / p arrays are writable copies): the message it returns
    is written, None drops it. Returns ``out``."""
    from rosbags.highlevel import AnyReader
    from rosbags.rosbag2 import Writer

    from fpc_ros.datasets.bag import TYPESTORE
    with AnyReader([good], default_typestore=TYPESTORE) as r, Writer(out, version=8) as w:
        conns, seen = {}, {}
        for conn, t, raw in r.messages():
            if conn.topic not in conns:
                conns[conn.topic] = w.add_connection(conn.topic, conn.msgtype, typestore=TYPESTORE)
            m = r.deserialize(raw, conn.msgtype)
            for f in ("d", "k", "p"):  # deserialised arrays are read-only views of the message bytes
                if hasattr(m, f) and isinstance(getattr(m, f), np.ndarray):
                    setattr(m, f, getattr(m, f).copy())
            k = seen[conn.topic] = seen.get(conn.topic, -1) + 1
            m = edit(conn.topic, k, m)
            if m is not None:
                w.write(conns[conn.topic], t, TYPESTORE.serialize_cdr(m, conn.msgtype))
    return out

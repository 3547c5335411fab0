"""fpc_ros.eval.gaps: where each gap goes and what it does to the frames, on small hand-made sequences."""
import numpy as np
from scipy.spatial.transform import Rotation

from fpc_ros.eval import gaps


def _gt(yaws):
    """Poses from per-step rotations about the camera's y (yaw), with a small roll each step too."""
    out = [np.eye(4)]
    for k, a in enumerate(yaws):
        step = np.eye(4)
        step[:3, :3] = Rotation.from_rotvec([0.0, a, 0.004 * ((k % 3) - 1)]).as_matrix()
        step[:3, 3] = [0.1, 0.0, 1.0]
        out.append(out[-1] @ step)
    return np.array(out)


def _frames(n, h=12, w=20):
    rng = np.random.default_rng(0)
    return [(rng.integers(0, 255, (h, w), dtype=np.uint8), rng.integers(0, 255, (h, w), dtype=np.uint8))
            for _ in range(n)]


def test_turn_index_is_the_sharpest_yaw_in_the_middle_half():
    yaws = np.full(39, 0.01)
    yaws[3] = 0.5          # outside the middle half (frames 10..29): ignored
    yaws[33] = -0.6        # outside too
    yaws[22] = -0.2        # the sharpest inside, a right turn (sign ignored)
    yaws[15] = 0.15
    assert gaps._turn_index(_gt(yaws)) == 22


def test_drop10_removes_ten_frames_centred_on_the_turn():
    n = 40
    yaws = np.full(n - 1, 0.01)
    yaws[21] = 0.3
    gt, frames = _gt(yaws), _frames(n)
    stamps = np.arange(n, dtype=np.int64) * 100_000_000
    s, g, f, ret, idx = gaps.make_gap("drop10", stamps, gt, frames)
    k = 21 - gaps.DROP_FRAMES // 2
    assert ret == k and idx == [] and len(s) == len(g) == len(f) == n - gaps.DROP_FRAMES
    assert np.array_equal(s, np.r_[stamps[:k], stamps[k + gaps.DROP_FRAMES:]])
    assert np.array_equal(g[k], gt[k + gaps.DROP_FRAMES]) and f[k][0] is frames[k + gaps.DROP_FRAMES][0]


def test_black_gap_lasts_its_seconds_at_the_sequence_rate():
    n = 40
    gt, frames = _gt(np.full(n - 1, 0.01)), _frames(n)
    stamps = np.arange(n, dtype=np.int64) * 100_000_000           # 10 Hz
    s, g, f, ret, idx = gaps.make_gap("black_0.5s", stamps, gt, frames)
    g0 = int(gaps.GAP_AT * n)
    assert idx == list(range(g0, g0 + 5)) and ret == g0 + 5
    for i in range(n):
        black = not f[i][0].any() and not f[i][1].any()
        assert black == (i in idx), i
    stamps20 = np.arange(n, dtype=np.int64) * 50_000_000          # 20 Hz: twice the frames
    assert len(gaps.make_gap("black_0.5s", stamps20, gt, frames)[4]) == 10


def test_covered_darkens_only_the_left_image_and_blur_smears_rows():
    n = 40
    gt, frames = _gt(np.full(n - 1, 0.01)), _frames(n)
    stamps = np.arange(n, dtype=np.int64) * 100_000_000
    _s, _g, f, _ret, idx = gaps.make_gap("covered", stamps, gt, frames, seed=2)
    assert idx and all(f[i][1] is frames[i][1] for i in idx)
    assert all(f[i][0].mean() < 40 for i in idx) and f[idx[-1] + 1][0] is frames[idx[-1] + 1][0]
    cols = np.tile(np.r_[np.zeros(10), np.full(10, 200)].astype(np.uint8), (12, 1))   # a vertical edge
    rows = np.tile(np.r_[np.zeros(6), np.full(6, 200)].astype(np.uint8)[:, None], (1, 20))  # a horizontal edge
    _s, _g, f, _ret, idx = gaps.make_gap("blur", stamps, gt, [(cols, rows)] * n)
    assert len(idx) == gaps.BLUR_FRAMES
    left, right = f[idx[0]]
    assert np.array_equal(right, rows)                 # the kernel is one row: a horizontal edge stays
    assert np.ptp(left[0].astype(int)) < 100           # the vertical edge is smeared along the row

"""read_bag_sequence takes each side's calibration from its FIRST camera_info: when a later one differs, the
sequence keeps the first calibration and ends where the change is (never the last one's values)."""
import numpy as np

from fpc_ros.core.calibration import StereoCalibration
from fpc_ros.datasets.bag import TOPIC_LEFT_INFO, TOPIC_RIGHT_INFO, read_bag_sequence, write_bag
from fpc_ros.datasets.base import in_memory_sequence
from stereo_helpers import rewrite_bag

STAMPS = 2_000_000_000 + 100_000_000 * np.arange(6)
FX = 60.0


def _bag(tmp_path, fx_from_frame: dict):
    """A 6-frame rectified bag; camera_info k (both sides) from frame k on gets fx_from_frame's fx."""
    cal = StereoCalibration.rectified(64, 48, FX, FX, 32.0, 24.0, 0.1)
    rng = np.random.default_rng(5)
    imgs = [rng.integers(0, 255, (48, 64), dtype=np.uint8) for _ in STAMPS]
    good = write_bag(in_memory_sequence("s", cal, STAMPS, imgs, imgs), tmp_path / "good")

    def edit(topic, k, m):
        fx = next((f for f0, f in sorted(fx_from_frame.items(), reverse=True) if k >= f0), None)
        if topic in (TOPIC_LEFT_INFO, TOPIC_RIGHT_INFO) and fx is not None:
            m.k[0], m.p[0] = fx, fx
            if topic == TOPIC_RIGHT_INFO:
                m.p[3] = -fx * 0.1
        return m
    return rewrite_bag(good, tmp_path / "edited", edit)


def test_a_later_camera_info_never_replaces_the_first(tmp_path):
    seq = read_bag_sequence(_bag(tmp_path, {4: 66.0}))
    assert seq.calib.left.K[0, 0] == FX and seq.calib.right.P[0, 0] == FX
    assert seq.stamps_ns.tolist() == STAMPS[:4].tolist()         # the change at frame 4 ends the sequence
    assert any("changes at stamp" in s for s in seq.skipped), seq.skipped


def test_a_first_camera_info_unlike_the_rest_is_still_the_calibration(tmp_path):
    seq = read_bag_sequence(_bag(tmp_path, {0: 66.0, 1: FX}))
    assert seq.calib.left.K[0, 0] == 66.0 and seq.calib.right.P[0, 0] == 66.0
    assert len(seq) == 1

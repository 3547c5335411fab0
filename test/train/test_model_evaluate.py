"""Model-card evaluator: HPatches pairs at 640x480 keep their homographies exact."""
import cv2
import numpy as np

from fpc_ros.train.evaluate import hpatches_pairs, main
from fpc_ros.train.homography import warp_image


def test_hpatches_pairs_resized_homographies(shared_data):
    seqs = hpatches_pairs(shared_data / "hpatches")
    assert len(seqs) >= 1
    for name, pairs in seqs.items():
        assert len(pairs) == 5
        p = pairs[0]
        assert sorted(p.img1.shape) == [480, 640]
        h, w = p.img2.shape
        warped = warp_image(p.img1, p.H, w, h).astype(np.float32)
        valid = warp_image(np.ones_like(p.img1), p.H, w, h, cv2.INTER_NEAREST) > 0
        r = np.corrcoef(warped[valid], p.img2.astype(np.float32)[valid])[0, 1]
        assert r > 0.5, (name, r)


def test_evaluate_errors(tmp_path, capsys):
    assert main(["--model", str(tmp_path / "none.onnx"), "--data", str(tmp_path)]) == 2
    assert "error:" in capsys.readouterr().err

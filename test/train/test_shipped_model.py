"""The shipped model is what the committed checkpoint exports: fpc_export_onnx reproduces it bit for bit."""
import hashlib

import pytest

pytest.importorskip("torch")

from fpc_ros.core.heatmap import default_model_path  # noqa: E402
from fpc_ros.train import export, train  # noqa: E402

CHECKPOINT = default_model_path().parent / "train_state" / "last.ckpt"


def test_the_committed_checkpoint_exports_the_shipped_model(tmp_path):
    out = tmp_path / "m.onnx"
    assert export.main([str(CHECKPOINT), str(out)]) == 0
    sha = lambda p: hashlib.sha256(p.read_bytes()).hexdigest()  # noqa: E731
    assert sha(out) == sha(default_model_path())
    ck = train.load_checkpoint(CHECKPOINT)
    assert ck["net"]["levels"] == 3 and ck["phase"] == 3   # FPC-Net lite, trained on geometry
    assert CHECKPOINT.stat().st_size <= 15 * 2 ** 20

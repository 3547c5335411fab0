"""python -m fpc_ros.train.average: weight averaging of checkpoints with BatchNorm statistics recomputed."""
import cv2
import pytest

torch = pytest.importorskip("torch")

from fpc_ros.datasets.photos import is_validation  # noqa: E402
from fpc_ros.train import average, train  # noqa: E402
from fpc_ros.train.data import synthetic_images  # noqa: E402
from fpc_ros.train.network import PLUS, FPCNet  # noqa: E402


def _ckpt(path, seed):
    torch.manual_seed(seed)
    m = FPCNet(PLUS)
    opt = torch.optim.Adam(m.parameters())
    train.save_checkpoint(path, m, opt, {"epoch": seed, "net": {"fpn_channels": 64, "upsample": "bilinear",
                                                                  "variant": "plus", "head_channels": 32}})
    return m


def test_average_is_the_mean_and_batchnorm_is_recomputed(tmp_path, capsys):
    photos = tmp_path / "photos"
    photos.mkdir()
    names = [n for n in (f"img{i:03d}.png" for i in range(100)) if not is_validation(n)][:4]
    for n, img in zip(names, synthetic_images(4, 160, 224, seed=2)):
        cv2.imwrite(str(photos / n), img)
    a, b = _ckpt(tmp_path / "a.ckpt", 1), _ckpt(tmp_path / "b.ckpt", 2)
    out = tmp_path / "swa.ckpt"
    assert average.main(["--data", str(photos), "--out", str(out), "--bn-batches", "3", "--batch", "2",
                         "--crop", "64x96", "--threads", "1", str(tmp_path / "a.ckpt"), str(tmp_path / "b.ckpt")]) == 0
    assert "mean of 2 checkpoints" in capsys.readouterr().out
    ck = train.load_checkpoint(out)
    m = train.model_from_checkpoint(ck)
    w = "backbone.features.3.block.0.0.weight"
    torch.testing.assert_close(m.state_dict()[w], (a.state_dict()[w] + b.state_dict()[w]) / 2)
    bn = "backbone.features.0.1.running_var"
    assert not torch.allclose(m.state_dict()[bn], torch.ones_like(m.state_dict()[bn]))   # re-estimated
    assert ck["averaged_from"] == [str(tmp_path / "a.ckpt"), str(tmp_path / "b.ckpt")]
    # errors: another network, a missing file
    torch.manual_seed(0)
    p = FPCNet()
    train.save_checkpoint(tmp_path / "p.ckpt", p, torch.optim.Adam(p.parameters()), {"epoch": 0, "net": {}})
    assert average.main(["--data", str(photos), "--out", str(tmp_path / "x.ckpt"), str(tmp_path / "a.ckpt"),
                         str(tmp_path / "p.ckpt")]) == 2
    assert "not all the same network" in capsys.readouterr().err
    assert average.main(["--data", str(photos), "--out", str(tmp_path / "x.ckpt"), str(tmp_path / "none.ckpt")]) == 2
    assert "checkpoint not found" in capsys.readouterr().err and not (tmp_path / "x.ckpt").exists()

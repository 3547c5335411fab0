"""Supervision from geometry: exact correspondences from depth and poses, repeatable targets, phase 3."""
import pickle

import numpy as np
import pytest

torch = pytest.importorskip("torch")
cv2 = pytest.importorskip("cv2")

from fpc_ros.errors import InputError  # noqa: E402
from fpc_ros.train import export, geometry, teacher, train  # noqa: E402
from fpc_ros.train.data import CropConfig  # noqa: E402
from fpc_ros.train.losses import geometry_loss, self_repeatable_targets  # noqa: E402
from fpc_ros.train.network import LITE, PLUS, FPCNet  # noqa: E402

K = np.array([[100.0, 0, 64.0], [0, 100.0, 48.0], [0, 0, 1]])


def _T(t=(0, 0, 0), yaw=0.0):
    c, s = np.cos(yaw), np.sin(yaw)
    T = np.eye(4)
    T[:3, :3] = [[c, 0, s], [0, 1, 0], [-s, 0, c]]
    T[:3, 3] = t
    return T


def test_correspondence_of_a_plane_is_its_homography():
    """A fronto-parallel plane at 5 m seen after a sideways step of 0.5 m: every pixel moves by fx * 0.5 / 5."""
    depth = np.full((96, 128), 5.0, np.float32)
    m = geometry.correspondence(depth, K, _T(), depth, _T((0.5, 0, 0)))
    ok = np.isfinite(m[..., 0])
    xs = np.arange(128)[None].repeat(96, 0)
    assert np.allclose(m[..., 0][ok], xs[ok] - 10.0, atol=1e-4)
    assert np.allclose(m[..., 1][ok], np.arange(96)[:, None].repeat(128, 1)[ok], atol=1e-4)
    assert not ok[:, :10].any() and ok[:, 10:].all()         # what leaves view b has no correspondence


def test_correspondence_marks_occlusion_and_sky():
    """A near box in view b hides the far wall behind it; the sky (inf depth) has no correspondence."""
    da = np.full((96, 128), 10.0, np.float32)
    da[:10] = np.inf
    db = da.copy()
    db[40:60, 60:80] = 2.0                                   # something near in front of the wall in b
    m = geometry.correspondence(da, K, _T(), db, _T())
    assert np.isnan(m[:10]).all()
    assert np.isnan(m[45, 70]).all() and np.isfinite(m[45, 20]).all()
    # without the occlusion test the hidden pixel would map
    m0 = geometry.correspondence(da, K, _T(), db, _T(), occlusion_rel=10.0)
    assert np.isfinite(m0[45, 70]).all()


def test_repeatable_keeps_only_points_with_a_partner():
    map12 = np.stack(np.meshgrid(np.arange(50.0), np.arange(40.0)), -1).astype(np.float32) + np.float32([3, 0])
    map12[:, 30:] = np.nan
    xy1 = np.array([[5.0, 5.0], [10.0, 10.0], [35.0, 8.0]])
    xy2 = np.array([[8.5, 5.0], [20.0, 10.0]])
    rep, has = geometry.repeatable(xy1, xy2, map12, eps_px=2.0)
    assert rep.tolist() == [True, False, False] and has.tolist() == [True, True, False]


def test_self_repeatable_targets_need_mutual_partners():
    p1 = torch.zeros(1, 1, 32, 32)
    p2 = torch.zeros(1, 1, 32, 32)
    p1[0, 0, 10, 10] = p1[0, 0, 20, 5] = 0.9
    p2[0, 0, 10, 13] = p2[0, 0, 25, 25] = 0.9                # the first moved by +3 in x, the second is new
    ys, xs = torch.meshgrid(torch.arange(32.0), torch.arange(32.0), indexing="ij")
    map12 = torch.stack([xs + 3, ys], -1)[None]
    t1, t2, n = self_repeatable_targets(p1, p2, map12, k=4, nms=3, eps_px=1.0, sigma_px=1.0)
    assert float(n) == 1.0
    assert t1[0, 0, 10, 10] == 1.0 and t1[0, 0, 20, 5] == 0.0 and t2[0, 0, 10, 13] == 1.0
    assert t2[0, 0, 25, 25] == 0.0
    map12[..., 0] = float("nan")                            # no correspondence: nothing is repeatable
    assert float(self_repeatable_targets(p1, p2, map12, 4, 3, 1.0, 1.0)[2]) == 0.0


def test_geometry_loss_ignores_pixels_without_correspondence():
    torch.manual_seed(0)
    l1, l2 = torch.randn(1, 1, 16, 16), torch.randn(1, 1, 16, 16)
    t = torch.zeros(1, 1, 16, 16)
    t[0, 0, 4, 4] = 1.0
    m = torch.ones(1, 1, 16, 16)
    m[..., 8:] = 0
    map12 = torch.zeros(1, 16, 16, 2)
    base = geometry_loss(l1, l2, t, m, t, m, map12)["loss"]
    l1b = l1.clone()
    l1b[..., 8:] += 50.0                                    # masked pixels may say anything
    assert torch.isclose(geometry_loss(l1b, l2, t, m, t, m, map12)["loss"], base)
    l1c = l1.clone()
    l1c[..., 2, 2] += 50.0                                  # a false peak inside the mask costs
    assert geometry_loss(l1c, l2, t, m, t, m, map12)["loss"] > base


def test_lite_network_is_plus_without_its_coarse_level():
    lite, plus = FPCNet(LITE), FPCNet(PLUS)
    assert len(lite.backbone.features) == 5 and len(lite.lateral) == 3
    y = lite(torch.zeros(1, 1, 64, 96))
    assert y.shape == (1, 1, 64, 96)
    copied, fresh = train.load_matching(lite, plus.state_dict())
    assert fresh == 0 and copied == len(lite.state_dict())
    with pytest.raises(InputError, match="no tensor"):
        train.load_matching(lite, {"x": torch.zeros(1)})


def test_load_checkpoint_refuses_code(tmp_path):
    """A checkpoint that would run code when unpickled is refused, and the code does not run."""
    flag = tmp_path / "ran"

    class Payload:
        def __reduce__(self):
            return (open, (str(flag), "w"))

    bad = tmp_path / "evil.ckpt"
    torch.save({"model": {}, "x": Payload()}, bad, pickle_module=pickle)
    with pytest.raises(InputError, match="not a torch checkpoint"):
        train.load_checkpoint(bad)
    assert not flag.exists()
    assert export.main([str(bad), str(tmp_path / "m.onnx")]) != 0
    assert not flag.exists() and not (tmp_path / "m.onnx").exists()


def test_rendered_pairs_and_phase3_training(photo_dir, tmp_path, capsys):
    """Render a textured sequence, draw pairs with exact correspondences, train phase 3 a few steps."""
    geo = tmp_path / "geo"
    assert geometry.main(["render", "--photos", str(photo_dir), "--out", str(geo), "--kinds", "drone",
                          "--seeds", "7", "--frames", "3"]) == 0
    files = sorted(geo.glob("*.npz"))
    assert len(files) == 1
    z = np.load(files[0])
    assert z["left"].shape == (3, 224, 320) and z["depth_left"].dtype == np.float16
    crop = CropConfig(height=64, width=96, target_source="crop_harris", target_sigma_px=1.5)
    ds = geometry.GeoPairs(files, 6, crop)
    for i in range(6):
        x1, t1, m1, x2, t2, m2, map12 = ds[i]
        assert x1.shape == (1, 64, 96) and map12.shape == (64, 96, 2)
        ok = torch.isfinite(map12[..., 0])
        assert ok.any() and (map12[ok] >= 0).all() and (map12[ok][:, 0] <= 95).all()
        assert float((t1 * (1 - m1)).max()) <= 1.0 and float(m1.max()) == 1.0
    # the map is right: view 2 sampled at it looks like view 1 (no augmentation), better than 2 px off
    plain = geometry.GeoPairs(files, 6, crop, augment=None)
    for i in range(3):
        x1, _, _, x2, _, _, map12 = plain[i]
        ok = torch.isfinite(map12[..., 0]).numpy()
        corr = []
        for dx in (0.0, 2.0):
            w = cv2.remap(x2[0].numpy(), np.nan_to_num(map12[..., 0].numpy()) + dx,
                          np.nan_to_num(map12[..., 1].numpy()), cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
            corr.append(np.corrcoef(x1[0].numpy()[ok], w[ok])[0, 1])
        assert corr[0] > 0.8 and corr[0] > corr[1] + 0.05, corr
    labels = tmp_path / "labels.npz"
    assert teacher.main(["--data", str(photo_dir), "--out", str(labels), "-n", "1"]) == 0
    out = tmp_path / "p3"
    common = ["--data", str(photo_dir), "--labels", str(labels), "--epochs", "1", "--iters-per-epoch", "2",
              "--batch", "2", "--crop", "64x96", "--val-pairs", "2", "--val-size", "96x128"]
    assert train.main(common + ["--out", str(out / "a"), "--phase", "1", "--variant", "plus"]) == 0
    assert train.main(common + ["--out", str(out / "b"), "--phase", "3", "--variant", "lite", "--self-k", "8",
                                "--geo-data", str(geo), "--init", str(out / "a" / "last.ckpt"),
                                "--target", "crop-harris"]) == 0
    log = (out / "b" / "train.log").read_text()
    assert "n_self" in log and "variant plus, levels 3" in log
    ck = train.load_checkpoint(out / "b" / "last.ckpt")
    assert ck["net"]["levels"] == 3
    assert train.main(common + ["--out", str(out / "c"), "--phase", "3"]) == 0   # photo pairs alone
    assert "geo data none" in (out / "c" / "train.log").read_text()
    # a folder whose .npz is not a rendered sequence (the label file) is refused, naming it
    assert train.main(common + ["--out", str(out / "d"), "--phase", "3", "--geo-data", str(tmp_path)]) == 2
    assert "labels.npz: not a rendered sequence" in capsys.readouterr().err

"""CI smoke test: labels -> phase 1 -> phase 2 -> export -> onnxruntime on tiny generated photos (< 60 s)."""
import copy

import numpy as np
import pytest

torch = pytest.importorskip("torch")
ort = pytest.importorskip("onnxruntime")
cv2 = pytest.importorskip("cv2")

from fpc_ros.core.heatmap import OnnxHeatmapModel  # noqa: E402
from fpc_ros.errors import InputError  # noqa: E402
from fpc_ros.train import export, teacher, train  # noqa: E402
from fpc_ros.train.data import synthetic_images  # noqa: E402
from fpc_ros.train.network import FPCNet, upsample_logits  # noqa: E402


@pytest.fixture(scope="module")
def labels(photo_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("labels") / "labels_gftt.npz"
    assert teacher.main(["--data", str(photo_dir), "--out", str(out), "--kind", "harris", "-n", "1",
                         "--selection", "gftt", "--density", "2e-3"]) == 0
    return out


def test_gftt_selection_matches_opencv(photo_dir):
    """The teacher's 'gftt' selection on a plain Harris response picks what cv2.goodFeaturesToTrack picks."""
    img = cv2.imread(str(sorted(photo_dir.iterdir())[0]), cv2.IMREAD_GRAYSCALE)
    cfg = teacher.TeacherConfig(kind="harris", n_homographies=1, selection="gftt", density=2e-3, rel_floor=0.0)
    resp = teacher.adapted_response(img, cfg, np.random.default_rng(0))
    xy, score = teacher.keypoints_from_response(resp, cfg)
    k = max(16, round(2e-3 * img.size))
    ref = cv2.goodFeaturesToTrack(img, k, 1e-6, cfg.nms_radius_px, blockSize=3, useHarrisDetector=True,
                                  k=0.04)[:, 0]
    assert 0 < len(xy) <= k and np.all(np.diff(score) <= 0)
    d = np.linalg.norm(xy[:, None] - ref[None], axis=2)
    assert np.mean(d.min(axis=1) < 0.5) > 0.9      # the same points, up to OpenCV's border and ties
    # every kept pair is at least the minimum distance apart
    dd = np.linalg.norm(xy[:, None] - xy[None], axis=2) + np.eye(len(xy)) * 1e9
    assert dd.min() >= cfg.nms_radius_px


def test_labels_train_export_onnx(photo_dir, tmp_path):
    torch.manual_seed(0)
    labels = tmp_path / "labels.npz"
    assert teacher.main(["--data", str(photo_dir), "--out", str(labels), "-n", "2"]) == 0
    lab = teacher.load_labels(labels)
    assert len(lab) == 10 and all(len(xy) > 0 for xy, _ in lab.values())
    common = ["--data", str(photo_dir), "--labels", str(labels), "--epochs", "1", "--iters-per-epoch", "2",
              "--batch", "2", "--crop", "64x96", "--val-pairs", "2", "--val-size", "96x128"]
    p1, p2 = tmp_path / "p1", tmp_path / "p2"
    assert train.main(common + ["--out", str(p1), "--phase", "1"]) == 0
    assert (p1 / "last.ckpt").is_file() and (p1 / "best.ckpt").is_file()
    log = (p1 / "train.log").read_text()
    assert "val_rep" in log and "baseline repeatability" in log and "shi" in log
    assert train.main(common + ["--out", str(p2), "--phase", "2", "--init", str(p1 / "last.ckpt"),
                                "--scale-range", "1.0,2.0", "--val-input-scale", "1.5"]) == 0
    log2 = (p2 / "train.log").read_text()
    assert "huber" in log2 and "scale range (1.0, 2.0), val input scale 1.5" in log2
    # resume continues at the next epoch
    assert train.main(common[:4] + ["--epochs", "2"] + common[6:] + ["--out", str(p1), "--phase", "1",
                                                                     "--resume", str(p1 / "last.ckpt")]) == 0
    assert "epoch 1 " in (p1 / "train.log").read_text()

    onnx_path = tmp_path / "m.onnx"
    assert export.main([str(p2 / "last.ckpt"), str(onnx_path)]) == 0
    model = train.model_from_checkpoint(train.load_checkpoint(p2 / "last.ckpt")).eval()
    sess = ort.InferenceSession(str(onnx_path), providers=["CPUExecutionProvider"])
    for h, w in ((64, 96), (160, 224)):
        x = np.random.default_rng(1).random((1, 1, h, w), dtype=np.float32)
        with torch.no_grad():
            ref = model(torch.from_numpy(x)).numpy()
        got = sess.run(["heatmap"], {"image": x})[0]
        assert got.shape == (1, 1, h // 4, w // 4)
        np.testing.assert_allclose(got, ref, atol=1e-4)
    # module-for-module export (--no-fold): the same function as the default folded graph, a bigger file
    nofold = tmp_path / "nofold.onnx"
    assert export.main([str(p2 / "last.ckpt"), str(nofold), "--no-fold"]) == 0
    x0 = np.random.default_rng(3).random((1, 1, 64, 96), dtype=np.float32)
    got_nf = ort.InferenceSession(str(nofold), providers=["CPUExecutionProvider"]).run(["heatmap"], {"image": x0})[0]
    np.testing.assert_allclose(got_nf, sess.run(["heatmap"], {"image": x0})[0], atol=1e-4)
    assert nofold.stat().st_size > onnx_path.stat().st_size
    # the same weights exported with the bilinear FPN match that torch model
    bil = tmp_path / "bilinear.onnx"
    assert export.main([str(p2 / "last.ckpt"), str(bil), "--fpn-upsample", "bilinear"]) == 0
    mb = train.model_from_checkpoint(train.load_checkpoint(p2 / "last.ckpt"), upsample="bilinear").eval()
    x = np.random.default_rng(2).random((1, 1, 96, 128), dtype=np.float32)
    with torch.no_grad():
        ref_b = mb(torch.from_numpy(x)).numpy()
    got_b = ort.InferenceSession(str(bil), providers=["CPUExecutionProvider"]).run(["heatmap"], {"image": x})[0]
    np.testing.assert_allclose(got_b, ref_b, atol=1e-4)
    assert np.abs(got_b - sess.run(["heatmap"], {"image": x})[0]).max() > 1e-6  # a different graph
    # the core wrapper on this model equals torch: bicubic x4 (cell-centre aligned) + sigmoid
    img = synthetic_images(1, 128, 160, seed=9)[0]
    hm = OnnxHeatmapModel(onnx_path)(img)
    with torch.no_grad():
        ref = torch.sigmoid(upsample_logits(model(torch.from_numpy(img / np.float32(255))[None, None])))[0, 0]
    np.testing.assert_allclose(hm, ref.numpy(), atol=1e-4)
    # self-distillation targets (torch) equal the core wrapper's enlarged-input heatmap
    img2 = synthetic_images(1, 128, 192, seed=10)[0]
    t = train.distill_targets(model, torch.from_numpy(img2 / np.float32(255))[None, None], 1.5)[0, 0].numpy()
    np.testing.assert_allclose(t, OnnxHeatmapModel(onnx_path, input_scale=1.5)(img2), atol=1e-4)
    with pytest.raises(InputError, match="--distill-scale 1.25: the crop 64x96 enlarged is 80x120"):
        train.distill_targets(model, torch.zeros(1, 1, 64, 96), 1.25)
    # fpc_train's validation heatmap equals the core wrapper's, with and without input scaling
    for scale in (1.0, 1.5):
        np.testing.assert_allclose(train.heatmap_fn(model, scale)(img),
                                   OnnxHeatmapModel(onnx_path, input_scale=scale)(img), atol=1e-4)


def test_train_errors(photo_dir, tmp_path, capsys):
    assert train.main(["--data", str(photo_dir), "--out", str(tmp_path), "--phase", "1",
                       "--labels", str(tmp_path / "none.npz")]) == 2
    assert "label cache not found" in capsys.readouterr().err
    assert train.main(["--data", str(photo_dir), "--out", str(tmp_path), "--phase", "1", "--crop", "50x64"]) == 2
    assert "multiples of 32" in capsys.readouterr().err
    assert train.main(["--data", str(photo_dir), "--out", str(tmp_path), "--phase", "1", "--scale-range", "2"]) == 2
    assert "--scale-range: expected LO,HI such as 1.0,2.2, got '2'" in capsys.readouterr().err
    assert train.main(["--data", str(photo_dir), "--out", str(tmp_path), "--phase", "1", "--scale-range", "2,1"]) == 2
    assert "--scale-range: need 0.1 <= LO <= HI <= 4, got 2.0,1.0" in capsys.readouterr().err
    assert train.main(["--data", str(photo_dir), "--out", str(tmp_path), "--phase", "1",
                       "--val-input-scale", "9"]) == 2
    assert "--val-input-scale: must be in [0.25, 4.0], got 9.0" in capsys.readouterr().err
    assert train.main(["--data", str(photo_dir), "--out", str(tmp_path), "--phase", "1",
                       "--distill-scale", "1.5"]) == 2
    assert "--distill-scale needs --init" in capsys.readouterr().err
    assert export.main([str(tmp_path / "missing.ckpt"), str(tmp_path / "x.onnx")]) == 2
    assert "checkpoint not found" in capsys.readouterr().err
    assert not (tmp_path / "x.onnx").exists()
    assert teacher.main(["--data", str(photo_dir), "--out", str(tmp_path / "l.npz"), "--kind", "sift"]) == 2
    assert "'sift' is not 'shi' or 'harris'" in capsys.readouterr().err
    assert teacher.main(["--data", str(tmp_path / "nope"), "--out", str(tmp_path / "l.npz")]) == 2
    assert "photo folder not found" in capsys.readouterr().err


def test_int8_quantize_measures_against_fp32(photo_dir, tmp_path, capsys):
    from fpc_ros.train import quantize
    torch.manual_seed(0)
    fp32 = tmp_path / "m.onnx"
    export.export_onnx(FPCNet().eval(), fp32, check_sizes=((64, 96),))
    out = tmp_path / "m_int8.onnx"
    assert quantize.main([str(fp32), str(out), "--data", str(photo_dir), "--calibration", "2", "--val-pairs", "2"]) == 0
    text = capsys.readouterr().out
    assert out.is_file() and "validation repeatability (2 pairs): fp32" in text and "of fp32; ship only if >= 97 %" in text
    hm = OnnxHeatmapModel(out)(synthetic_images(1, 64, 96, seed=4)[0])
    assert hm.shape == (64, 96) and np.isfinite(hm).all()
    assert quantize.main([str(tmp_path / "none.onnx"), str(tmp_path / "x.onnx"), "--data", str(photo_dir)]) == 2
    assert "model file not found" in capsys.readouterr().err and not (tmp_path / "x.onnx").exists()


def test_plus_variant_exports_and_runs_in_the_core(tmp_path):
    """FPC-Net+ (stride-1 output via DepthToSpace) exports at opset 17 and the core reads its stride from
    the shapes: the heatmap equals torch's sigmoid map on an image that needs padding."""
    import onnx
    from fpc_ros.train.network import PLUS
    torch.manual_seed(0)
    net = FPCNet(PLUS)
    net.train()
    with torch.no_grad():
        net(torch.rand(2, 1, 64, 96))  # non-trivial BatchNorm statistics
        net.head[3].weight.mul_(30.0)  # an untrained head is flat at the prior; give the map a real range
    net.eval()
    out = tmp_path / "plus.onnx"
    err = export.export_onnx(net, out, check_sizes=((64, 96), (96, 128)))
    assert err < 1e-4
    m = onnx.load(str(out))
    assert m.opset_import[0].version == 17
    assert any(n.op_type == "DepthToSpace" for n in m.graph.node)
    img = synthetic_images(1, 70, 100, seed=3)[0]          # 70x100: padded to 96x128
    model = OnnxHeatmapModel(out)
    lg, stride = model.logits(img)
    assert stride == 1 and lg.shape == (96, 128)
    hm = model(img)
    pad = np.pad(img, ((0, 26), (0, 28)), mode="reflect")
    with torch.no_grad():
        ref = torch.sigmoid(net(torch.from_numpy(pad / np.float32(255))[None, None]))[0, 0, :70, :100].numpy()
    assert hm.shape == (70, 100)
    assert float(ref.max() - ref.min()) > 0.01            # a map with a real range, not a flat one
    np.testing.assert_allclose(hm, ref, atol=2e-5)


def test_train_plus_variant_and_resume_continues_the_count(photo_dir, labels, tmp_path):
    state = tmp_path / "state" / "last.ckpt"
    args = ["--data", str(photo_dir), "--labels", str(labels), "--phase", "1", "--variant", "plus",
            "--crop", "64x96", "--batch", "2", "--iters-per-epoch", "2", "--val-pairs", "2",
            "--val-size", "64x96", "--threads", "1", "--target", "points", "--target-sigma", "1.5"]
    assert train.main(args + ["--out", str(tmp_path / "a"), "--epochs", "1", "--state", str(state)]) == 0
    ck = train.load_checkpoint(state)
    assert ck["net"]["variant"] == "plus" and ck["iters_total"] == 2 and ck["epoch"] == 0
    assert train.main(args + ["--out", str(tmp_path / "a"), "--epochs", "2", "--resume", str(state),
                              "--state", str(state)]) == 0
    ck = train.load_checkpoint(state)
    assert ck["epoch"] == 1 and ck["iters_total"] == 4
    assert train.model_from_checkpoint(ck).output_stride == 1
    assert train.main(args + ["--out", str(tmp_path / "b"), "--device", "nodevice"]) == 2
    # real-pair validation (HPatches layout) is logged beside the synthetic one
    seq = tmp_path / "hp" / "v_tiny"
    seq.mkdir(parents=True)
    img = synthetic_images(1, 128, 160, seed=9)[0]
    cv2.imwrite(str(seq / "1.ppm"), cv2.cvtColor(img, cv2.COLOR_GRAY2BGR))
    for n in range(2, 7):
        H = np.array([[1.0, 0.01 * n, 2.0 + n], [-0.01, 1.0, 2.0], [0.0, 0.0, 1.0]])
        cv2.imwrite(str(seq / f"{n}.ppm"), cv2.cvtColor(cv2.warpPerspective(img, H, (160, 128)), cv2.COLOR_GRAY2BGR))
        np.savetxt(seq / f"H_1_{n}", H)
    assert train.main(args + ["--out", str(tmp_path / "c"), "--epochs", "1", "--val-real", str(tmp_path / "hp")]) == 0
    log = (tmp_path / "c" / "train.log").read_text()
    assert "real_rep 0." in log or "real_rep 1.0000" in log
    assert 0.0 <= train.load_checkpoint(tmp_path / "c" / "last.ckpt")["real_rep"] <= 1.0


def test_ema_weights_are_validated_kept_and_resumed(photo_dir, labels, tmp_path):
    """--ema: best.ckpt holds the average (what is validated and exported), last.ckpt the live weights
    and the average (float16), and a resume continues the average instead of restarting it."""
    state = tmp_path / "state.ckpt"
    args = ["--data", str(photo_dir), "--labels", str(labels), "--phase", "1", "--variant", "plus",
            "--crop", "64x96", "--batch", "2", "--iters-per-epoch", "3", "--val-pairs", "2", "--lr", "1e-2",
            "--val-size", "64x96", "--threads", "1", "--target", "points", "--target-sigma", "1.5",
            "--out", str(tmp_path / "a"), "--ema", "0.5", "--state", str(state)]
    assert train.main(args + ["--epochs", "1"]) == 0
    ck = train.load_checkpoint(state)
    live, avg = ck["model"], ck["ema_model"]
    assert ck["ema_decay"] == 0.5 and set(live) == set(avg)
    w = "fpn.lateral.0.weight" if "fpn.lateral.0.weight" in live else next(k for k in live if k.endswith("weight"))
    assert avg[w].dtype == torch.float16 and not torch.allclose(avg[w].float(), live[w], atol=1e-4)
    best = train.load_checkpoint(tmp_path / "a" / "best.ckpt")
    torch.testing.assert_close(best["model"][w].half(), avg[w])        # best.ckpt's model is the average
    assert train.main(args + ["--epochs", "2", "--resume", str(state)]) == 0
    ck2 = train.load_checkpoint(state)
    assert ck2["epoch"] == 1 and not torch.equal(ck2["ema_model"][w], avg[w])
    assert train.main(args + ["--epochs", "1", "--ema", "1.0"]) == 2     # a decay of 1 never moves: refused


def test_update_ema_with_pairs_built_once_follows_the_model_through_optimiser_steps():
    """The pairs of ema_pairs are built once per run: after optimiser steps and BatchNorm updates (both in
    place), updating through them gives exactly the state_dict arithmetic, step by step."""
    torch.manual_seed(0)
    model = torch.nn.Sequential(torch.nn.Conv2d(1, 4, 3), torch.nn.BatchNorm2d(4), torch.nn.ReLU(),
                                torch.nn.Conv2d(4, 1, 1))
    ema = copy.deepcopy(model)
    ref = {k: v.clone() for k, v in ema.state_dict().items()}
    pairs = train.ema_pairs(ema, model)
    opt = torch.optim.SGD(model.parameters(), lr=0.5)
    for step in range(4):
        loss = model(torch.randn(2, 1, 8, 8)).square().mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        train.update_ema(pairs, None, 0.75)
        for k, m in model.state_dict().items():
            ref[k] = 0.75 * ref[k] + 0.25 * m if torch.is_floating_point(m) else m.clone()
        for k, v in ema.state_dict().items():
            torch.testing.assert_close(v, ref[k], rtol=0, atol=1e-6, msg=f"step {step} {k}")
    assert int(ema.state_dict()["1.num_batches_tracked"]) == 4
    # the module form is the same function
    e2 = copy.deepcopy(ema)
    train.update_ema(e2, model, 0.5)
    for (k, v), m in zip(e2.state_dict().items(), model.state_dict().values()):
        if torch.is_floating_point(v):
            torch.testing.assert_close(v, 0.5 * ema.state_dict()[k] + 0.5 * m)


def test_max_minutes_stops_after_the_epoch_it_ran_out_in(photo_dir, labels, tmp_path, monkeypatch):
    """When the time runs out during an epoch's validation, the run stops there: no 1-iteration epoch
    is started and saved after it."""
    args = ["--data", str(photo_dir), "--labels", str(labels), "--phase", "1", "--variant", "plus",
            "--crop", "64x96", "--batch", "2", "--iters-per-epoch", "3", "--val-pairs", "2", "--lr", "1e-2",
            "--val-size", "64x96", "--threads", "1", "--target", "points", "--target-sigma", "1.5",
            "--out", str(tmp_path / "a"), "--epochs", "5", "--max-minutes", "0.02"]
    real_validate = train.validate

    def slow_validate(*a, **k):   # the validation takes longer than the whole budget
        import time as _t
        _t.sleep(1.5)
        return real_validate(*a, **k)

    monkeypatch.setattr(train, "validate", slow_validate)
    assert train.main(args) == 0
    ck = train.load_checkpoint(tmp_path / "a" / "last.ckpt")
    log = (tmp_path / "a" / "train.log").read_text()
    assert "stopped: --max-minutes" in log
    assert ck["epoch"] == 0 and ck["iters_total"] == 3, (ck["epoch"], ck["iters_total"])

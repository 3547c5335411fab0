"""FPC-Net shape, torchvision module names and parameter counts."""
import pytest

torch = pytest.importorskip("torch")

from fpc_ros.train.network import (FPCNet, MobileNetV3SmallFeatures, NetConfig, TAP_CHANNELS,  # noqa: E402
                                   _make_divisible, count_parameters, upsample_logits)


def test_backbone_matches_torchvision_mobilenet_v3_small():
    b = MobileNetV3SmallFeatures()
    assert len(b.features) == 13
    # torchvision.models.mobilenet_v3_small().features has 927,008 parameters.
    assert count_parameters(b) == 927_008
    names = dict(b.named_parameters())
    for n in ("features.0.0.weight", "features.1.block.1.fc1.weight", "features.1.block.1.fc2.bias",
              "features.5.block.2.fc1.weight", "features.12.0.weight"):
        assert n in names, n
    assert names["features.5.block.2.fc1.weight"].shape[0] == _make_divisible(240 // 4, 8) == 64


def test_taps_and_output_stride():
    b = MobileNetV3SmallFeatures().eval()
    with torch.no_grad():
        taps = b(torch.zeros(1, 3, 64, 96))
    assert [t.shape[1] for t in taps] == list(TAP_CHANNELS)
    assert [t.shape[2] for t in taps] == [16, 8, 4, 2]
    net = FPCNet().eval()
    with torch.no_grad():
        y = net(torch.zeros(2, 1, 96, 128))
    assert y.shape == (2, 1, 24, 32)
    assert upsample_logits(y).shape == (2, 1, 96, 128)


@pytest.mark.parametrize("mode", ["bilinear", "bicubic"])
def test_smooth_upsampling_variants_and_bad_config(mode):
    net = FPCNet(NetConfig(upsample=mode)).eval()
    with torch.no_grad():
        assert net(torch.zeros(1, 1, 64, 64)).shape == (1, 1, 16, 16)
    with pytest.raises(ValueError, match="'lanczos' is not 'nearest', 'bilinear' or 'bicubic'"):
        FPCNet(NetConfig(upsample="lanczos"))


def test_upsample_is_cell_centre_aligned():
    # A constant map stays constant; a ramp over cells stays a ramp centred on cell centres.
    x = torch.arange(8, dtype=torch.float32).reshape(1, 1, 1, 8).expand(1, 1, 4, 8).contiguous()
    up = upsample_logits(x)[0, 0, 5]
    # pixel 4 * i + 1.5 is the centre of cell i; away from the border bicubic keeps a ramp exact
    assert abs(float((up[13] + up[14]) / 2) - 3.0) < 1e-5


@pytest.mark.parametrize("mode", ["nearest", "bilinear", "bicubic"])
def test_folded_fpn_is_the_same_function(mode):
    """FoldedFPCNet (one-channel maps per level, all biases in one constant) equals FPCNet in eval mode."""
    from fpc_ros.train.network import FoldedFPCNet
    torch.manual_seed(0)
    net = FPCNet(NetConfig(upsample=mode))
    net.train()
    with torch.no_grad():
        for _ in range(2):  # non-trivial BatchNorm statistics, the head's included
            net(torch.rand(2, 1, 64, 96))
        net.head[1].weight.fill_(1.7)
    net.eval()
    folded = FoldedFPCNet(net).eval()
    assert sum(p.numel() for p in folded.levels.parameters()) == sum(TAP_CHANNELS)
    x = torch.rand(1, 1, 96, 160)
    with torch.no_grad():
        ref, got = net(x), folded(x)
    assert got.shape == ref.shape == (1, 1, 24, 40)
    assert float((got - ref).abs().max()) < 1e-4 * max(1.0, float(ref.abs().max()))


def test_plus_variant_full_resolution_nonlinear_head():
    from fpc_ros.train.network import PLUS
    torch.manual_seed(0)
    net = FPCNet(PLUS).eval()
    assert net.output_stride == 1 and FPCNet().output_stride == 4
    x = torch.rand(2, 1, 96, 128)
    with torch.no_grad():
        y = net(x)
    assert y.shape == (2, 1, 96, 128)
    assert upsample_logits(y, net.output_stride) is y
    # starts at the keypoint prior
    assert abs(float(y.mean()) + 4.6) < 1.0
    # depth-to-space: pixel (4i + a, 4j + b) is channel 4a + b of cell (i, j) of the last 1x1 conv
    with torch.no_grad():
        pre = net.head[:4](__import__("fpc_ros.train.network", fromlist=["top_down"]).top_down(
            net.backbone(net.stem(x)), net.lateral, net.cfg.upsample))
    assert pre.shape == (2, 16, 24, 32)
    assert torch.allclose(y[0, 0, 4 * 3 + 2, 4 * 5 + 1], pre[0, 4 * 2 + 1, 3, 5])
    # nonlinear: the response to a sum is not the sum of the responses
    with torch.no_grad():
        a, b = torch.rand(1, 1, 64, 64), torch.rand(1, 1, 64, 64)
        lin_err = (net(a + b) - net(a) - net(b) + net(torch.zeros_like(a))).abs().max()
    assert float(lin_err) > 1e-3


def test_plus_variant_does_not_fold_and_bad_variant():
    from fpc_ros.train.network import PLUS, FoldedFPCNet
    with pytest.raises(ValueError, match="only the linear 'paper' head folds"):
        FoldedFPCNet(FPCNet(PLUS))
    with pytest.raises(ValueError, match="'tiny' is not one of paper, plus"):
        NetConfig(variant="tiny")

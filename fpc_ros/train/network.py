"""FPC-Net: gray image -> 1x1 conv to 3 channels -> MobileNetV3-Small features -> FPN -> one logit map.

The backbone is written out here module for module as torchvision names it
(``features.0`` .. ``features.12``), so a torchvision state dict would load into ``backbone``;
none is used: there are no pretrained weights on this machine and the network trains from scratch.

Two variants (``NetConfig.variant``):

- ``paper``: the network as the paper builds it, linear after the backbone taps: lateral 1x1 convs
  to 128 channels, top-down sums, 1x1 conv + BatchNorm -> one logit at stride 4, upsampled outside.
- ``plus`` (FPC-Net+): the same backbone and FPN (64 channels) with a nonlinear head at stride 4
  (depthwise 3x3 + BN + ReLU, 1x1 + BN + ReLU, depthwise 3x3 + BN + ReLU, 1x1 to 16 logits) and
  depth-to-space x4, so every full-resolution pixel gets its own logit from a nonlinear function of
  the fine FPN level instead of a bicubic blend of a linear readout.

Input  (B, 1, H, W) float32, gray / 255, H and W multiples of 32.
Output (B, 1, H/s, W/s) float32 logits, s = ``output_stride`` (4 for ``paper``, 1 for ``plus``); see
:func:`upsample_logits` for the full-resolution map the losses and the core wrapper use.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

#: torchvision's mobilenet_v3_small config: (in, kernel, expanded, out, use_se, activation, stride)
MOBILENET_V3_SMALL = (
    (16, 3, 16, 16, True, "RE", 2),
    (16, 3, 72, 24, False, "RE", 2),
    (24, 3, 88, 24, False, "RE", 1),
    (24, 5, 96, 40, True, "HS", 2),
    (40, 5, 240, 40, True, "HS", 1),
    (40, 5, 240, 40, True, "HS", 1),
    (40, 5, 120, 48, True, "HS", 1),
    (48, 5, 144, 48, True, "HS", 1),
    (48, 5, 288, 96, True, "HS", 2),
    (96, 5, 576, 96, True, "HS", 1),
    (96, 5, 576, 96, True, "HS", 1),
)
#: feature indices tapped by the FPN, their channels and strides
TAPS = (1, 2, 4, 12)
TAP_CHANNELS = (16, 24, 40, 576)
TAP_STRIDES = (4, 8, 16, 32)
HEAD_STRIDE = 4
#: FPN top-down upsampling modes (NetConfig.upsample)
UPSAMPLE_MODES = ("nearest", "bilinear", "bicubic")
#: network variants (NetConfig.variant): the paper's linear head, FPC-Net+'s nonlinear full-resolution head
VARIANTS = ("paper", "plus")
#: the keypoint prior the last layer's bias starts at (logit of ~1% positives)
PRIOR_LOGIT = -4.6


def _make_divisible(v: float, divisor: int = 8, min_value: int | None = None) -> int:
    """torchvision's channel rounding (from the original TensorFlow MobileNet code)."""
    min_value = divisor if min_value is None else min_value
    new_v = max(min_value, int(v + divisor / 2) // divisor * divisor)
    if new_v < 0.9 * v:
        new_v += divisor
    return new_v


class Conv2dNormActivation(nn.Sequential):
    """Conv2d (no bias) -> BatchNorm2d -> activation, indexed 0, 1, 2 as in torchvision."""

    def __init__(self, cin: int, cout: int, kernel: int = 3, stride: int = 1, groups: int = 1,
                 activation: type[nn.Module] | None = nn.ReLU):
        layers: list[nn.Module] = [
            nn.Conv2d(cin, cout, kernel, stride, (kernel - 1) // 2, groups=groups, bias=False),
            # torchvision uses momentum 0.01; 0.1 lets the running statistics settle within our short runs.
            nn.BatchNorm2d(cout, eps=0.001, momentum=0.1),
        ]
        if activation is not None:
            layers.append(activation(inplace=True))
        super().__init__(*layers)


class SqueezeExcitation(nn.Module):
    """Channel attention: avgpool -> fc1 (1x1) -> ReLU -> fc2 (1x1) -> hardsigmoid -> scale."""

    def __init__(self, channels: int, squeeze: int):
        super().__init__()
        self.avgpool = nn.AdaptiveAvgPool2d(1)
        self.fc1 = nn.Conv2d(channels, squeeze, 1)
        self.fc2 = nn.Conv2d(squeeze, channels, 1)
        self.activation = nn.ReLU()
        self.scale_activation = nn.Hardsigmoid()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        s = self.scale_activation(self.fc2(self.activation(self.fc1(self.avgpool(x)))))
        return x * s


class InvertedResidual(nn.Module):
    """MobileNetV3 block: [expand 1x1] -> depthwise kxk -> [SE] -> project 1x1, residual if shapes match."""

    def __init__(self, cin: int, kernel: int, expanded: int, cout: int, use_se: bool, act: str, stride: int):
        super().__init__()
        self.use_res_connect = stride == 1 and cin == cout
        activation = nn.Hardswish if act == "HS" else nn.ReLU
        layers: list[nn.Module] = []
        if expanded != cin:
            layers.append(Conv2dNormActivation(cin, expanded, 1, activation=activation))
        layers.append(Conv2dNormActivation(expanded, expanded, kernel, stride, groups=expanded,
                                           activation=activation))
        if use_se:
            layers.append(SqueezeExcitation(expanded, _make_divisible(expanded // 4, 8)))
        layers.append(Conv2dNormActivation(expanded, cout, 1, activation=None))
        self.block = nn.Sequential(*layers)
        self.out_channels = cout

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.block(x)
        return x + y if self.use_res_connect else y


class MobileNetV3SmallFeatures(nn.Module):
    """torchvision ``mobilenet_v3_small().features`` (13 modules), returning the tapped maps."""

    def __init__(self, levels: int = 4):
        super().__init__()
        layers: list[nn.Module] = [Conv2dNormActivation(3, 16, 3, 2, activation=nn.Hardswish)]
        layers += [InvertedResidual(*cfg) for cfg in MOBILENET_V3_SMALL]
        layers.append(Conv2dNormActivation(96, 576, 1, activation=nn.Hardswish))
        # levels < 4 ends the backbone at its last tap: the stride-32 stages are never computed
        self.features = nn.Sequential(*layers[:TAPS[levels - 1] + 1])

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        taps = []
        for i, m in enumerate(self.features):
            x = m(x)
            if i in TAPS:
                taps.append(x)
        return taps


@dataclass(frozen=True)
class NetConfig:
    """FPC-Net shape knobs."""

    #: FPN channels
    fpn_channels: int = 128
    #: top-down upsampling: 'nearest' (exact and cheapest in onnxruntime), 'bilinear', or
    #: 'bicubic' (the paper's; smooth coarse-level terms)
    upsample: str = "nearest"
    #: 'paper' (linear head, one logit at stride 4) or 'plus' (nonlinear head, depth-to-space to stride 1)
    variant: str = "paper"
    #: 'plus' only: channels of the head's middle 1x1 conv
    head_channels: int = 32
    #: FPN levels: 4 (strides 4-32, the paper's) or 3 (strides 4-16: the backbone ends at features.4,
    #: which drops the stride-16 and stride-32 stages that cost about 40 % of the network)
    levels: int = 4

    def __post_init__(self):
        if self.variant not in VARIANTS:
            raise ValueError(f"NetConfig.variant: '{self.variant}' is not one of {', '.join(VARIANTS)}")
        if self.upsample not in UPSAMPLE_MODES:
            raise ValueError(f"NetConfig.upsample: '{self.upsample}' is not 'nearest', 'bilinear' or 'bicubic'")
        if self.levels not in (3, 4):
            raise ValueError(f"NetConfig.levels: must be 3 or 4, got {self.levels}")
        if self.fpn_channels < 1 or self.head_channels < 1:
            raise ValueError(f"NetConfig: fpn_channels ({self.fpn_channels}) and head_channels "
                             f"({self.head_channels}) must be >= 1")

    @property
    def output_stride(self) -> int:
        """Pixels per output logit: 4 for 'paper', 1 for 'plus'."""
        return HEAD_STRIDE if self.variant == "paper" else 1


#: FPC-Net+ as shipped: FPN at 64 channels, bilinear top-down, nonlinear full-resolution head
PLUS = NetConfig(fpn_channels=64, upsample="bilinear", variant="plus")
#: FPC-Net lite: FPC-Net+ without the stride-32 level (backbone up to features.4, three FPN levels)
LITE = NetConfig(fpn_channels=64, upsample="bilinear", variant="plus", levels=3)


def plus_head(cin: int, mid: int, stride: int = HEAD_STRIDE) -> nn.Sequential:
    """FPC-Net+ head on the stride-``stride`` FPN map: dw 3x3 + BN + ReLU, 1x1 -> mid + BN + ReLU,
    dw 3x3 + BN + ReLU, 1x1 -> stride^2 logits, depth-to-space -> (B, 1, stride*h, stride*w)."""
    last = nn.Conv2d(mid, stride * stride, 1)
    return nn.Sequential(
        Conv2dNormActivation(cin, cin, 3, groups=cin),
        Conv2dNormActivation(cin, mid, 1),
        Conv2dNormActivation(mid, mid, 3, groups=mid),
        last,
        nn.PixelShuffle(stride),
    )


class FPCNet(nn.Module):
    """FPC-Net: stem 1x1 conv (gray -> 3) -> MobileNetV3-Small -> FPN -> 1x1 conv + BN -> logits at stride 4."""

    def __init__(self, cfg: NetConfig = NetConfig()):
        super().__init__()
        self.cfg = cfg
        self.stem = nn.Conv2d(1, 3, 1)
        self.backbone = MobileNetV3SmallFeatures(cfg.levels)
        c = cfg.fpn_channels
        self.lateral = nn.ModuleList(nn.Conv2d(ci, c, 1) for ci in TAP_CHANNELS[:cfg.levels])
        if cfg.variant == "paper":
            self.head = nn.Sequential(nn.Conv2d(c, 1, 1, bias=False), nn.BatchNorm2d(1))
        else:
            self.head = plus_head(c, cfg.head_channels)
        self._init_weights()

    @property
    def output_stride(self) -> int:
        return self.cfg.output_stride

    def _init_weights(self) -> None:
        # torchvision's MobileNetV3 initialisation.
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out")
                if m.bias is not None:
                    nn.init.zeros_(m.bias)
            elif isinstance(m, nn.BatchNorm2d):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)
        # Start the head near the keypoint prior (~1% positives) so the focal loss does not explode.
        last = self.head[1] if self.cfg.variant == "paper" else self.head[3]
        nn.init.constant_(last.bias, PRIOR_LOGIT)

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        """image (B, 1, H, W) gray / 255 -> logits (B, 1, H/s, W/s), s = output_stride."""
        return self.head(top_down(self.backbone(self.stem(image)), self.lateral, self.cfg.upsample))


def upsample2(x: torch.Tensor, mode: str) -> torch.Tensor:
    """x2 upsampling of the FPN's top-down path (NetConfig.upsample)."""
    if mode == "nearest":
        return F.interpolate(x, scale_factor=2.0, mode="nearest")
    return F.interpolate(x, scale_factor=2.0, mode=mode, align_corners=False)


def top_down(taps: list[torch.Tensor], lateral: nn.ModuleList, mode: str) -> torch.Tensor:
    """FPN top-down path: lateral[-1](the coarsest tap), then for each finer level i: upsample x2 and add
    lateral[i](tap i)."""
    y = lateral[len(taps) - 1](taps[-1])
    for i in range(len(taps) - 2, -1, -1):
        y = upsample2(y, mode) + lateral[i](taps[i])
    return y


def upsample_logits(logits: torch.Tensor, stride: int = HEAD_STRIDE) -> torch.Tensor:
    """Stride-s logits (B, 1, h, w) -> full resolution (B, 1, s*h, s*w), bicubic, cell-centre aligned.

    The same interpolation as the core wrapper's cv2 bicubic warp; stride 1 returns the logits as they are.
    """
    if stride == 1:
        return logits
    return F.interpolate(logits, scale_factor=float(stride), mode="bicubic", align_corners=False)


def count_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())


class FoldedFPCNet(nn.Module):
    """The same function as an FPCNet, with its linear FPN + head folded into one-channel maps.

    Everything after the backbone taps is linear (lateral 1x1 convs, linear x2 upsampling, sums,
    1x1 head conv, BatchNorm in eval mode), and a channel-mixing 1x1 conv commutes with a per-channel
    spatial resampling. So logits = sum_i up^(3-i)(w_i . tap_i) + b with w_i = g * W_head @ W_lateral_i
    (one output channel per level) and all biases in one constant: the 128-channel FPN maps are never
    formed. Exact up to float rounding; fpc_export_onnx (which folds by default) checks it against
    the FPCNet.
    """

    def __init__(self, net: FPCNet):
        super().__init__()
        if net.cfg.variant != "paper":
            raise ValueError(f"FoldedFPCNet: only the linear 'paper' head folds, not '{net.cfg.variant}'")
        net = net.eval()
        self.cfg = net.cfg
        self.stem, self.backbone = net.stem, net.backbone
        conv, bn = net.head
        g = (bn.weight / torch.sqrt(bn.running_var + bn.eps)).detach()          # (1,)
        w_head = conv.weight.detach()[:, :, 0, 0] * g[:, None]                     # (1, C)
        self.levels = nn.ModuleList()
        bias = bn.bias.detach() - g * bn.running_mean.detach()
        for lat in net.lateral:
            c = nn.Conv2d(lat.in_channels, 1, 1, bias=False)
            c.weight.data = (w_head @ lat.weight.detach()[:, :, 0, 0])[:, :, None, None]
            bias = bias + w_head @ lat.bias.detach()
            self.levels.append(c)
        self.register_buffer("bias", bias.reshape(1, 1, 1, 1))

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        """image (B, 1, H, W) gray / 255 -> logits (B, 1, H/4, W/4), as FPCNet.forward."""
        return top_down(self.backbone(self.stem(image)), self.levels, self.cfg.upsample) + self.bias

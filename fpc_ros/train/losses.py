"""Losses of both phases, on full-resolution logits (B, 1, H, W) (bicubic x4 of the stride-4 head).

Phase 1: sigmoid focal loss (gamma 2, alpha 0.25) on soft teacher masks.
Phase 2: focal + consistency between an image and its warp by a known H (and back by H^-1):
Huber on the sigmoid maps and KL between spatial softmaxes, both inside a validity mask, plus
focal loss on label-smoothed (0.1..0.9) Gaussian masks of the keypoints found in both views and
consistent under H.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F


@dataclass(frozen=True)
class LossConfig:
    """Loss weights and shapes."""

    gamma: float = 2.0
    alpha: float = 0.25
    #: loss on the teacher's map: 'focal' (the paper's), 'bce' (plain binary cross-entropy with
    #: the same normalisation, a dense regression of the soft map) or 'cell' (SuperPoint-style:
    #: per cell_px x cell_px cell, a softmax over its pixels' logits and a fixed 0 "no point" logit,
    #: cross-entropy against the target's strongest pixel in the cell, or "no point" where the
    #: target is below 0.5 everywhere in it; needs point targets, e.g. --target points --target-sigma 0)
    teacher_loss: str = "focal"
    cell_px: int = 8
    #: weights below balance the terms at the start of phase 2 (measured: focal ~0.7, Huber ~6e-4,
    #: KL ~0.4, consistent focal ~3 on a phase-1 model, 128x192 crops)
    #: weight of the teacher term in phase 2 (1: the paper's sum; lower lets consistency lead)
    w_teacher: float = 1.0
    #: weight of the Huber consistency term (masked mean over pixels, maps in [0, 1])
    w_huber: float = 500.0
    huber_delta: float = 0.1
    #: weight of the KL consistency term (per image, between spatial softmaxes)
    w_kl: float = 1.0
    #: temperature of the spatial softmax (logits / T)
    kl_temperature: float = 1.0
    #: weight of the focal loss on the consistent-keypoint masks
    w_consistent: float = 0.1
    #: keypoints per view taken for the consistency targets, NMS window and match radius
    consistent_top_k: int = 200
    consistent_nms: int = 9
    consistent_eps_px: float = 3.0
    consistent_sigma_px: float = 1.0
    label_low: float = 0.1
    label_high: float = 0.9


def focal_loss(logits: torch.Tensor, target: torch.Tensor, cfg: LossConfig = LossConfig(),
               mask: torch.Tensor | None = None, floor: float = 0.0) -> torch.Tensor:
    """Sigmoid focal loss with soft targets in [0, 1], summed and divided by the target mass above ``floor``."""
    p = torch.sigmoid(logits)
    ce = F.binary_cross_entropy_with_logits(logits, target, reduction="none")
    p_t = p * target + (1 - p) * (1 - target)
    a_t = cfg.alpha * target + (1 - cfg.alpha) * (1 - target)
    loss = a_t * (1 - p_t).pow(cfg.gamma) * ce
    if mask is not None:
        loss = loss * mask
    mass = (target - floor).clamp(min=0)
    mass = mass * mask if mask is not None else mass
    return loss.sum() / mass.sum().clamp(min=1.0)


def bce_loss(logits: torch.Tensor, target: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
    """Binary cross-entropy with soft targets, summed and divided by the target mass (as focal_loss)."""
    loss = F.binary_cross_entropy_with_logits(logits, target, reduction="none")
    # BCE is not zero at a soft target; subtract its minimum (the target's entropy) so 0 is a perfect fit.
    t = target.clamp(1e-6, 1 - 1e-6)
    loss = loss + (t * t.log() + (1 - t) * (1 - t).log())
    mass = target * mask if mask is not None else target
    if mask is not None:
        loss = loss * mask
    return loss.sum() / mass.sum().clamp(min=1.0)


def cell_loss(logits: torch.Tensor, target: torch.Tensor, cell: int = 8,
              mask: torch.Tensor | None = None) -> torch.Tensor:
    """SuperPoint-style cell classification on full-resolution logits (B, 1, H, W), H, W multiples of cell.

    Each cell's cell*cell logits plus a constant 0 "no point" logit go through a softmax; the label
    is the pixel of the cell where the target peaks (if >= 0.5) or "no point". Cells that are not
    entirely inside ``mask`` are left out. Mean over the cells counted.
    """
    x = F.pixel_unshuffle(logits, cell)                       # (B, c*c, h, w)
    t = F.pixel_unshuffle(target, cell)
    dust = torch.zeros_like(x[:, :1])
    tmax, idx = t.max(1)
    label = torch.where(tmax >= 0.5, idx, torch.full_like(idx, cell * cell))
    ce = F.cross_entropy(torch.cat([x, dust], 1), label, reduction="none")  # (B, h, w)
    if mask is not None:
        keep = (F.pixel_unshuffle(mask, cell).min(1).values > 0.5).float()
        return (ce * keep).sum() / keep.sum().clamp(min=1.0)
    return ce.mean()


def teacher_loss(logits: torch.Tensor, target: torch.Tensor, cfg: LossConfig,
                 mask: torch.Tensor | None = None) -> torch.Tensor:
    """The loss against the teacher's map chosen by cfg.teacher_loss."""
    if cfg.teacher_loss == "focal":
        return focal_loss(logits, target, cfg, mask=mask)
    if cfg.teacher_loss == "bce":
        return bce_loss(logits, target, mask=mask)
    if cfg.teacher_loss == "cell":
        return cell_loss(logits, target, cfg.cell_px, mask=mask)
    raise ValueError(f"LossConfig.teacher_loss: '{cfg.teacher_loss}' is not 'focal', 'bce' or 'cell'")


def _grid_for(H: torch.Tensor, height: int, width: int) -> torch.Tensor:
    """Sampling grid (B, H, W, 2) in grid_sample units: output pixel p reads the source at H p."""
    dev = H.device
    ys, xs = torch.meshgrid(torch.arange(height, device=dev, dtype=torch.float32),
                            torch.arange(width, device=dev, dtype=torch.float32), indexing="ij")
    p = torch.stack([xs, ys, torch.ones_like(xs)], -1).reshape(-1, 3)  # (HW, 3)
    q = p @ H.transpose(1, 2)  # (B, HW, 3)
    q = q[..., :2] / q[..., 2:3].clamp(min=1e-6)
    gx = (2 * q[..., 0] + 1) / width - 1
    gy = (2 * q[..., 1] + 1) / height - 1
    return torch.stack([gx, gy], -1).reshape(-1, height, width, 2)


def warp_map(x: torch.Tensor, H: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Resample a map of view 2 into view 1 when H maps view-1 pixels to view 2.

    Returns (warped (B, C, H, W), valid (B, 1, H, W) float: the sample fell inside view 2).
    """
    b, _, h, w = x.shape
    grid = _grid_for(H, h, w)
    out = F.grid_sample(x, grid, mode="bilinear", padding_mode="zeros", align_corners=False)
    valid = ((grid[..., 0].abs() <= 1) & (grid[..., 1].abs() <= 1)).float()[:, None]
    return out, valid


def huber_consistency(l1: torch.Tensor, l2_in_1: torch.Tensor, valid: torch.Tensor, cfg: LossConfig) -> torch.Tensor:
    """Huber between sigmoid maps of view 1 and view 2 resampled into view 1, masked mean."""
    d = F.huber_loss(torch.sigmoid(l1), torch.sigmoid(l2_in_1), reduction="none", delta=cfg.huber_delta)
    return (d * valid).sum() / valid.sum().clamp(min=1.0)


def kl_consistency(l1: torch.Tensor, l2_in_1: torch.Tensor, valid: torch.Tensor, cfg: LossConfig) -> torch.Tensor:
    """KL(softmax(view 1) || softmax(view 2 in 1)) over the valid pixels of each image, mean over the batch."""
    b = l1.shape[0]
    neg = torch.finfo(l1.dtype).min / 4
    v = valid.reshape(b, -1) > 0.5
    a = torch.where(v, l1.reshape(b, -1) / cfg.kl_temperature, neg)
    c = torch.where(v, l2_in_1.reshape(b, -1) / cfg.kl_temperature, neg)
    la, lc = F.log_softmax(a, 1), F.log_softmax(c, 1)
    kl = (la.exp() * (la - lc) * v).sum(1)
    return kl.mean()


def _peaks(prob: torch.Tensor, k: int, nms: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Top-k NMS peaks of prob (B, 1, H, W): (xy (B, k, 2) float, score (B, k))."""
    b, _, h, w = prob.shape
    mx = F.max_pool2d(prob, nms, 1, nms // 2)
    # Plateaus are not peaks: a peak must also stand above the image's mean.
    peak = (prob >= mx) & (prob > prob.mean(dim=(2, 3), keepdim=True))
    s = torch.where(peak, prob, torch.zeros_like(prob)).reshape(b, -1)
    score, idx = s.topk(min(k, h * w), dim=1)
    xy = torch.stack([(idx % w).float(), (idx // w).float()], -1)
    return xy, score


def consistent_targets(p1: torch.Tensor, p2: torch.Tensor, H: torch.Tensor, valid2: torch.Tensor,
                       cfg: LossConfig) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Keypoints found in both views and consistent under H -> label-smoothed Gaussian masks.

    p1, p2 (B, 1, H, W) detached probabilities. Returns (t1, t2 (B, 1, H, W) in [low, high],
    mean number of consistent points per image).
    """
    b, _, h, w = p1.shape
    xy1, s1 = _peaks(p1, cfg.consistent_top_k, cfg.consistent_nms)
    xy2, s2 = _peaks(p2, cfg.consistent_top_k, cfg.consistent_nms)
    q = torch.cat([xy1, torch.ones_like(xy1[..., :1])], -1) @ H.transpose(1, 2)
    w12 = q[..., :2] / q[..., 2:3].clamp(min=1e-6)
    d = torch.cdist(w12, xy2)  # (B, k, k)
    nn12 = d.argmin(2)
    nn21 = d.argmin(1)
    mutual = nn21.gather(1, nn12) == torch.arange(d.shape[1], device=d.device)[None]
    ok = (mutual & (d.gather(2, nn12[..., None])[..., 0] <= cfg.consistent_eps_px) & (s1 > 0)
          & (s2.gather(1, nn12) > 0))
    m1 = torch.zeros(b, h * w, device=p1.device)
    m2 = torch.zeros(b, h * w, device=p1.device)
    i1 = (xy1[..., 1] * w + xy1[..., 0]).long()
    x2 = xy2.gather(1, nn12[..., None].expand(-1, -1, 2))
    i2 = (x2[..., 1] * w + x2[..., 0]).long()
    # amax: a view-1 peak that is not consistent (or a zero-score fill of the top-k) whose nearest view-2
    # peak is a consistent one's must not erase that one's mark
    m1.scatter_reduce_(1, i1, ok.float(), reduce="amax")
    m2.scatter_reduce_(1, i2, ok.float(), reduce="amax")
    r = int(round(3 * cfg.consistent_sigma_px))
    g = torch.exp(-torch.arange(-r, r + 1, dtype=torch.float32, device=p1.device) ** 2
                  / (2 * cfg.consistent_sigma_px ** 2))
    ker = (g[:, None] * g[None, :])[None, None]  # peak 1
    blur = lambda m: F.conv2d(m.reshape(b, 1, h, w), ker, padding=r).clamp(max=1.0)
    lo, hi = cfg.label_low, cfg.label_high
    t1, t2 = lo + (hi - lo) * blur(m1), lo + (hi - lo) * blur(m2)
    return t1, t2 * valid2 + lo * (1 - valid2), ok.float().sum(1).mean()


def phase2_loss(l1: torch.Tensor, l2: torch.Tensor, teacher1: torch.Tensor, teacher2: torch.Tensor,
                valid2: torch.Tensor, H: torch.Tensor, cfg: LossConfig = LossConfig()) -> dict[str, torch.Tensor]:
    """All phase-2 terms for full-res logits l1 (view 1), l2 (view 2 = view 1 warped by H)."""
    Hinv = torch.linalg.inv(H)
    l2_in_1, v1 = warp_map(l2, H)       # view-1 pixel p reads view 2 at H p
    l1_in_2, v2 = warp_map(l1, Hinv)    # view-2 pixel q reads view 1 at H^-1 q
    v2 = v2 * valid2
    huber = huber_consistency(l1, l2_in_1, v1, cfg) + huber_consistency(l2, l1_in_2, v2, cfg)
    kl = kl_consistency(l1, l2_in_1, v1, cfg) + kl_consistency(l2, l1_in_2, v2, cfg)
    with torch.no_grad():
        t1, t2, n_cons = consistent_targets(torch.sigmoid(l1), torch.sigmoid(l2), H, valid2, cfg)
    focal_t = teacher_loss(l1, teacher1, cfg) + teacher_loss(l2, teacher2, cfg, mask=valid2)
    lo = cfg.label_low
    focal_c = focal_loss(l1, t1, cfg, floor=lo) + focal_loss(l2, t2, cfg, mask=valid2, floor=lo)
    total = cfg.w_teacher * focal_t + cfg.w_huber * huber + cfg.w_kl * kl + cfg.w_consistent * focal_c
    return {"loss": total, "focal": focal_t.detach(), "huber": huber.detach(), "kl": kl.detach(),
            "focal_consistent": focal_c.detach(), "n_consistent": n_cons}


def self_repeatable_targets(p1: torch.Tensor, p2: torch.Tensor, map12: torch.Tensor, k: int, nms: int,
                            eps_px: float, sigma_px: float) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The network's own peaks that are repeatable under a known correspondence, as Gaussian blobs (peak 1).

    p1, p2 (B, 1, H, W) detached probabilities; map12 (B, H, W, 2) pixels of view 2 shown by each pixel of
    view 1 (NaN: none). A top-k NMS peak of view 1 counts when its correspondence's nearest view-2 peak
    is within eps_px and has it as its own nearest (mutual). Returns (t1, t2, mean count per image).
    """
    b, _, h, w = p1.shape
    xy1, s1 = _peaks(p1, k, nms)
    xy2, s2 = _peaks(p2, k, nms)
    i1 = (xy1[..., 1] * w + xy1[..., 0]).long()
    w12 = map12.reshape(b, -1, 2).gather(1, i1[..., None].expand(-1, -1, 2))
    has = torch.isfinite(w12[..., 0])
    w12 = torch.where(has[..., None], w12, torch.full_like(w12, -1e6))
    d = torch.cdist(w12, xy2)
    nn12, nn21 = d.argmin(2), d.argmin(1)
    mutual = nn21.gather(1, nn12) == torch.arange(d.shape[1], device=d.device)[None]
    ok = mutual & has & (d.gather(2, nn12[..., None])[..., 0] <= eps_px) & (s1 > 0) & (s2.gather(1, nn12) > 0)
    x2 = xy2.gather(1, nn12[..., None].expand(-1, -1, 2))
    i2 = (x2[..., 1] * w + x2[..., 0]).long()
    # amax: a peak that is not repeatable must not erase one that is at the same pixel
    m1 = torch.zeros(b, h * w, device=p1.device).scatter_reduce_(1, i1, ok.float(), reduce="amax")
    m2 = torch.zeros(b, h * w, device=p1.device).scatter_reduce_(1, i2, ok.float(), reduce="amax")
    r = max(1, int(round(3 * sigma_px)))
    g = torch.exp(-torch.arange(-r, r + 1, dtype=torch.float32, device=p1.device) ** 2 / (2 * sigma_px ** 2))
    ker = (g[:, None] * g[None, :])[None, None]
    blur = lambda m: F.conv2d(m.reshape(b, 1, h, w), ker, padding=r).clamp(max=1.0)
    return blur(m1), blur(m2), ok.float().sum(1).mean()


def geometry_loss(l1: torch.Tensor, l2: torch.Tensor, t1: torch.Tensor, m1: torch.Tensor, t2: torch.Tensor,
                  m2: torch.Tensor, map12: torch.Tensor, cfg: LossConfig = LossConfig(), self_k: int = 0,
                  eps_px: float = 2.0, sigma_px: float = 1.5, nms: int = 9) -> dict[str, torch.Tensor]:
    """Focal loss of both views against repeatable targets, inside the masks of pixels with a known
    correspondence (fpc_ros.train.geometry). With self_k > 0 the targets also hold the network's own
    top-self_k peaks that are repeatable under map12 (self_repeatable_targets)."""
    n_self = torch.zeros(())
    if self_k > 0:
        with torch.no_grad():
            s1, s2, n_self = self_repeatable_targets(torch.sigmoid(l1), torch.sigmoid(l2), map12, self_k, nms,
                                                     eps_px, sigma_px)
        t1, t2 = torch.maximum(t1, s1), torch.maximum(t2, s2)
    f1 = focal_loss(l1, t1, cfg, mask=m1)
    f2 = focal_loss(l2, t2, cfg, mask=m2)
    return {"loss": f1 + f2, "focal": (f1 + f2).detach(), "n_self": n_self}

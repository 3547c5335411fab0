"""train/losses.py: the KL temperature against a hand-computed KL, phase 2's total as the weighted sum of its
parts, geometry_loss's self targets (off by default, on with self_k), the self targets' Gaussian blob."""
import dataclasses
import math

import pytest

torch = pytest.importorskip("torch")

from fpc_ros.train.losses import (LossConfig, focal_loss, geometry_loss, kl_consistency,  # noqa: E402
                                  phase2_loss, self_repeatable_targets)


def test_kl_divides_both_views_by_the_temperature():
    l1 = torch.tensor([[[[0.0, 1.0], [2.0, 0.5]]]])
    l2 = torch.tensor([[[[1.0, 0.0], [0.5, 2.0]]]])
    v = torch.ones(1, 1, 2, 2)
    T = 2.0
    a = [x / T for x in (0.0, 1.0, 2.0, 0.5)]
    c = [x / T for x in (1.0, 0.0, 0.5, 2.0)]
    pa = [math.exp(x) / sum(math.exp(y) for y in a) for x in a]
    pc = [math.exp(x) / sum(math.exp(y) for y in c) for x in c]
    want = sum(p * math.log(p / q) for p, q in zip(pa, pc))
    got = kl_consistency(l1, l2, v, dataclasses.replace(LossConfig(), kl_temperature=T))
    assert float(got) == pytest.approx(want, rel=1e-5)


def test_phase2_total_is_the_weighted_sum_of_its_parts():
    torch.manual_seed(0)
    l1, l2 = torch.randn(1, 1, 24, 24), torch.randn(1, 1, 24, 24)
    t1, t2 = torch.rand(1, 1, 24, 24), torch.rand(1, 1, 24, 24)
    H = torch.tensor([[[1.0, 0.02, 1.0], [0.0, 1.0, -0.5], [0.0, 0.0, 1.0]]])
    cfg = dataclasses.replace(LossConfig(), w_teacher=0.7, w_huber=3.0, w_kl=0.3, w_consistent=0.4)
    out = phase2_loss(l1, l2, t1, t2, torch.ones(1, 1, 24, 24), H, cfg)
    want = 0.7 * out["focal"] + 3.0 * out["huber"] + 0.3 * out["kl"] + 0.4 * out["focal_consistent"]
    assert float(out["focal_consistent"]) > 0 and float(out["loss"]) == pytest.approx(float(want), rel=1e-5)


def _pair():
    """Logits with one strong peak in each view, at pixels the correspondence maps onto each other."""
    h = w = 16
    l1, l2 = torch.full((1, 1, h, w), -6.0), torch.full((1, 1, h, w), -6.0)
    l1[0, 0, 5, 5], l2[0, 0, 6, 7] = 6.0, 6.0
    ys, xs = torch.meshgrid(torch.arange(h, dtype=torch.float32), torch.arange(w, dtype=torch.float32), indexing="ij")
    map12 = torch.stack([xs + 2, ys + 1], -1)[None]            # view-1 pixel (x, y) shows view-2 (x + 2, y + 1)
    t = torch.zeros(1, 1, h, w)
    m = torch.ones(1, 1, h, w)
    return l1, l2, t, m, map12


def test_self_targets_are_off_by_default_and_on_with_self_k():
    l1, l2, t, m, map12 = _pair()
    t = t.clone()
    t[0, 0, 10, 10] = 1.0
    plain = geometry_loss(l1, l2, t, m, t, m, map12)
    assert float(plain["n_self"]) == 0.0
    assert float(plain["loss"]) == pytest.approx(float(focal_loss(l1, t, mask=m) + focal_loss(l2, t, mask=m)))
    own = geometry_loss(l1, l2, t, m, t, m, map12, self_k=1)
    assert float(own["n_self"]) == 1.0
    s1, s2, _ = self_repeatable_targets(torch.sigmoid(l1), torch.sigmoid(l2), map12, 1, 9, 2.0, 1.5)
    want = focal_loss(l1, torch.maximum(t, s1), mask=m) + focal_loss(l2, torch.maximum(t, s2), mask=m)
    assert float(own["loss"]) == pytest.approx(float(want), rel=1e-6)
    assert float(own["loss"]) != pytest.approx(float(plain["loss"]))


def test_self_targets_are_gaussian_blobs_of_peak_one():
    l1, l2, _, _, map12 = _pair()
    s1, s2, n = self_repeatable_targets(torch.sigmoid(l1), torch.sigmoid(l2), map12, 1, 9, 2.0, 1.5)
    assert float(n) == 1.0
    assert float(s1[0, 0, 5, 5]) == pytest.approx(1.0) and float(s2[0, 0, 6, 7]) == pytest.approx(1.0)
    assert float(s1[0, 0, 5, 6]) == pytest.approx(math.exp(-1 / (2 * 1.5 ** 2)), rel=1e-5)
    assert float(s2[0, 0, 8, 7]) == pytest.approx(math.exp(-4 / (2 * 1.5 ** 2)), rel=1e-5)


def test_self_targets_of_a_batch_are_each_images_own():
    """Two images in one batch (the second's peaks elsewhere) give what each gives alone."""
    l1, l2, _, _, map12 = _pair()
    l1b, l2b = torch.roll(l1, (3, -2), (2, 3)), torch.roll(l2, (3, -2), (2, 3))
    p1, p2 = torch.sigmoid(torch.cat([l1, l1b])), torch.sigmoid(torch.cat([l2, l2b]))
    s1, s2, n = self_repeatable_targets(p1, p2, torch.cat([map12, map12]), 1, 9, 2.0, 1.5)
    for k in range(2):
        a1, a2, na = self_repeatable_targets(p1[k:k + 1], p2[k:k + 1], map12, 1, 9, 2.0, 1.5)
        assert float(na) == 1.0
        assert torch.equal(s1[k:k + 1], a1) and torch.equal(s2[k:k + 1], a2)
    assert float(n) == 1.0


def test_peaks_stand_above_their_own_images_mean():
    """A faint image's peak counts even when the other image of the batch is bright everywhere."""
    from fpc_ros.train.losses import _peaks
    prob = torch.full((2, 1, 8, 8), 0.1)
    prob[0, 0, 2, 3] = 0.3
    prob[1] = 0.9
    prob[1, 0, 5, 6] = 0.95
    xy, score = _peaks(prob, 1, 3)
    assert xy.tolist() == [[[3.0, 2.0]], [[6.0, 5.0]]]
    assert score.tolist() == [[pytest.approx(0.3)], [pytest.approx(0.95)]]


def test_kl_counts_only_pixels_valid_above_one_half():
    torch.manual_seed(1)
    l1, l2 = torch.randn(1, 1, 4, 4), torch.randn(1, 1, 4, 4)
    cfg = LossConfig()
    v = torch.ones(1, 1, 4, 4)
    half, off, most = v.clone(), v.clone(), v.clone()
    half[0, 0, 1, 2], off[0, 0, 1, 2], most[0, 0, 1, 2] = 0.5, 0.0, 0.51
    assert float(kl_consistency(l1, l2, half, cfg)) == pytest.approx(float(kl_consistency(l1, l2, off, cfg)))
    assert float(kl_consistency(l1, l2, most, cfg)) == pytest.approx(float(kl_consistency(l1, l2, v, cfg)))
    assert float(kl_consistency(l1, l2, half, cfg)) != pytest.approx(float(kl_consistency(l1, l2, v, cfg)))


def test_the_focal_teacher_loss_uses_the_mask():
    from fpc_ros.train.losses import teacher_loss
    torch.manual_seed(2)
    logits, target = torch.randn(1, 1, 8, 8), torch.rand(1, 1, 8, 8)
    mask = torch.zeros(1, 1, 8, 8)
    mask[..., :4, :] = 1.0
    cfg = dataclasses.replace(LossConfig(), teacher_loss="focal")
    got = float(teacher_loss(logits, target, cfg, mask=mask))
    assert got == pytest.approx(float(focal_loss(logits, target, cfg, mask=mask)))
    assert got != pytest.approx(float(focal_loss(logits, target, cfg)))


def _phase2_inputs(seed: int, valid_rows: int):
    """Seeded 16 x 16 logits and targets of both views, view 2 valid on its first valid_rows rows, and a
    sub-pixel shift between the views."""
    torch.manual_seed(seed)
    l1, l2 = torch.randn(1, 1, 16, 16), torch.randn(1, 1, 16, 16)
    t1, t2 = torch.rand(1, 1, 16, 16), torch.rand(1, 1, 16, 16)
    valid2 = torch.ones(1, 1, 16, 16)
    valid2[..., valid_rows:, :] = 0.0
    H = torch.tensor([[[1.0, 0.0, 0.5], [0.0, 1.0, 0.25], [0.0, 0.0, 1.0]]])
    return l1, l2, t1, t2, valid2, H


def test_phase2_teacher_term_ignores_view_2_outside_valid2():
    l1, l2, t1, t2, valid2, H = _phase2_inputs(3, valid_rows=10)
    cfg = dataclasses.replace(LossConfig(), teacher_loss="focal")
    base = phase2_loss(l1, l2, t1, t2, valid2, H, cfg)["focal"]
    out_t2, in_t2 = t2.clone(), t2.clone()
    out_t2[..., 12, 3] = 1.0 - out_t2[..., 12, 3]        # a pixel valid2 leaves out
    in_t2[..., 2, 3] = 1.0 - in_t2[..., 2, 3]            # a pixel it keeps
    assert float(phase2_loss(l1, l2, t1, out_t2, valid2, H, cfg)["focal"]) == pytest.approx(float(base))
    assert float(phase2_loss(l1, l2, t1, in_t2, valid2, H, cfg)["focal"]) != pytest.approx(float(base))


def test_a_zero_score_slot_of_the_top_k_is_no_consistent_point():
    """View 1 has one peak but k = 2: the second top-k slot is a zero-score pixel, which must not pair with a
    real view-2 peak next to it."""
    from fpc_ros.train.losses import consistent_targets
    p1, p2 = torch.full((1, 1, 16, 16), 0.1), torch.full((1, 1, 16, 16), 0.1)
    p1[0, 0, 5, 5] = p2[0, 0, 5, 5] = p2[0, 0, 1, 1] = 0.9
    cfg = dataclasses.replace(LossConfig(), consistent_top_k=2, consistent_nms=3)
    t1, t2, n = consistent_targets(p1, p2, torch.eye(3)[None], torch.ones(1, 1, 16, 16), cfg)
    assert float(n) == 1.0
    assert float(t2[0, 0, 5, 5]) == pytest.approx(cfg.label_high) and float(t2[0, 0, 1, 1]) == pytest.approx(cfg.label_low)


@pytest.mark.parametrize("kind", ["bce", "cell"])
def test_the_bce_and_cell_teacher_losses_use_the_mask(kind):
    from fpc_ros.train.losses import bce_loss, cell_loss, teacher_loss
    torch.manual_seed(4)
    logits, target = torch.randn(1, 1, 16, 16), (torch.rand(1, 1, 16, 16) > 0.9).float()
    mask = torch.zeros(1, 1, 16, 16)
    mask[..., :8, :] = 1.0
    cfg = dataclasses.replace(LossConfig(), teacher_loss=kind)
    want = (bce_loss(logits, target, mask=mask) if kind == "bce" else cell_loss(logits, target, cfg.cell_px, mask=mask))
    unmasked = bce_loss(logits, target) if kind == "bce" else cell_loss(logits, target, cfg.cell_px)
    got = float(teacher_loss(logits, target, cfg, mask=mask))
    assert got == pytest.approx(float(want)) and got != pytest.approx(float(unmasked))


def test_geometry_loss_reports_its_focal_sum():
    l1, l2, t, m, map12 = _pair()
    t2 = t.clone()
    t2[0, 0, 3, 3] = 1.0
    out = geometry_loss(l1, l2, t, m, t2, m, map12)
    assert float(out["focal"]) == pytest.approx(float(focal_loss(l1, t, mask=m) + focal_loss(l2, t2, mask=m)))


def test_a_flat_image_has_no_peaks():
    from fpc_ros.train.losses import _peaks
    _, score = _peaks(torch.full((1, 1, 8, 8), 0.5), 3, 3)           # 0.5: its mean is exactly 0.5
    assert score.tolist() == [[0.0, 0.0, 0.0]]


def test_consistent_points_at_exactly_eps_count_and_their_blobs_end_at_three_sigma():
    from fpc_ros.train.losses import consistent_targets
    p1, p2 = torch.full((1, 1, 20, 20), 0.1), torch.full((1, 1, 20, 20), 0.1)
    p1[0, 0, 8, 5] = p2[0, 0, 8, 8] = 0.9                  # 3 px apart: eps_px 3.0
    cfg = dataclasses.replace(LossConfig(), consistent_top_k=1, consistent_nms=3)
    t1, _, n = consistent_targets(p1, p2, torch.eye(3)[None], torch.ones(1, 1, 20, 20), cfg)
    assert float(n) == 1.0
    lo, hi = cfg.label_low, cfg.label_high
    assert float(t1[0, 0, 8, 8]) == pytest.approx(lo + (hi - lo) * math.exp(-9 / 2), rel=1e-5)   # 3 sigma
    assert float(t1[0, 0, 8, 9]) == pytest.approx(lo, abs=1e-6)                                  # 4 sigma: none


def test_self_target_blobs_reach_three_sigma_and_overlaps_stay_at_one():
    h = w = 16
    l1, l2 = torch.full((1, 1, h, w), -6.0), torch.full((1, 1, h, w), -6.0)
    l1[0, 0, 5, 5] = l1[0, 0, 5, 7] = l2[0, 0, 6, 7] = l2[0, 0, 6, 9] = 6.0
    ys, xs = torch.meshgrid(torch.arange(h, dtype=torch.float32), torch.arange(w, dtype=torch.float32), indexing="ij")
    map12 = torch.stack([xs + 2, ys + 1], -1)[None]
    s1, _, n = self_repeatable_targets(torch.sigmoid(l1), torch.sigmoid(l2), map12, 2, 3, 2.0, 1.5)
    assert float(n) == 2.0
    assert float(s1.max()) == 1.0 and float(s1[0, 0, 5, 5]) == 1.0          # two blobs 2 px apart: clamped
    one, _, _ = self_repeatable_targets(*(torch.sigmoid(x) for x in _pair()[:2]), _pair()[4], 1, 9, 2.0, 1.5)
    assert float(one[0, 0, 5, 9]) == pytest.approx(math.exp(-16 / (2 * 1.5 ** 2)), rel=1e-5)   # r = round(4.5) = 4


def test_huber_over_a_single_valid_pixel_is_that_pixels_huber():
    import torch.nn.functional as F

    from fpc_ros.train.losses import huber_consistency
    l1, l2 = torch.zeros(1, 1, 4, 4), torch.zeros(1, 1, 4, 4)
    l1[0, 0, 1, 2], l2[0, 0, 1, 2] = 3.0, -3.0
    valid = torch.zeros(1, 1, 4, 4)
    valid[0, 0, 1, 2] = 1.0
    cfg = LossConfig()
    want = F.huber_loss(torch.sigmoid(torch.tensor(3.0)), torch.sigmoid(torch.tensor(-3.0)), delta=cfg.huber_delta)
    assert float(huber_consistency(l1, l2, valid, cfg)) == pytest.approx(float(want), rel=1e-6)


def test_phase2_consistent_term_uses_the_config_and_a_partial_valid2_stays_finite():
    from fpc_ros.train.losses import consistent_targets
    l1, l2, t1, t2, valid2, H = _phase2_inputs(5, valid_rows=12)
    cfg = dataclasses.replace(LossConfig(), gamma=1.0, alpha=0.6)
    out = phase2_loss(l1, l2, t1, t2, valid2, H, cfg)
    assert all(bool(torch.isfinite(v).all()) for v in out.values())
    c1, c2, _ = consistent_targets(torch.sigmoid(l1), torch.sigmoid(l2), H, valid2, cfg)
    lo = cfg.label_low
    want = focal_loss(l1, c1, cfg, floor=lo) + focal_loss(l2, c2, cfg, mask=valid2, floor=lo)
    assert float(out["focal_consistent"]) == pytest.approx(float(want), rel=1e-6)


def test_warp_map_divides_by_the_projective_coordinate():
    """A projective H (last row not 0 0 1): view 2 holds its own x coordinate (a ramp, which bilinear sampling
    reproduces exactly), so the warped map at view-1 pixel p is (H p)_x / (H p)_z wherever that falls inside."""
    from fpc_ros.train.losses import warp_map
    h, w = 12, 16
    ramp = torch.arange(w, dtype=torch.float32).repeat(h, 1)[None, None]
    H = torch.tensor([[[0.9, 0.05, 1.5], [0.02, 1.1, 0.5], [0.004, -0.006, 1.0]]])
    out, valid = warp_map(ramp, H)
    n_inside = 0
    for y in range(h):
        for x in range(w):
            qx, qy, qz = (sum(float(H[0, i, j]) * c for j, c in enumerate((x, y, 1.0))) for i in range(3))
            u, v = qx / qz, qy / qz
            if 0.0 <= u <= w - 1 and 0.0 <= v <= h - 1:
                n_inside += 1
                assert float(valid[0, 0, y, x]) == 1.0
                assert float(out[0, 0, y, x]) == pytest.approx(u, abs=1e-3), (x, y)
    assert n_inside > h * w // 2


def test_a_peak_over_a_view_without_peaks_is_not_consistent():
    """View 2 flat (no pixel above its mean: no peak), every pixel a candidate (top-k = all): the view-1 peak's
    nearest view-2 candidate is its own pixel, mutual, at 0 px, but of score 0, so it is not a consistent point."""
    from fpc_ros.train.losses import consistent_targets
    h = w = 12
    p1 = torch.full((1, 1, h, w), 0.1)
    p1[0, 0, 5, 5] = 0.9
    p2 = torch.full((1, 1, h, w), 0.5)                     # its mean exactly 0.5: no pixel above it
    cfg = dataclasses.replace(LossConfig(), consistent_top_k=h * w)
    t1, t2, n = consistent_targets(p1, p2, torch.eye(3)[None], torch.ones(1, 1, h, w), cfg)
    assert float(n) == 0.0
    assert torch.all(t1 == cfg.label_low) and torch.all(t2 == cfg.label_low)
    p2[0, 0, 5, 5] = 0.8                                     # with a view-2 peak there: one consistent point
    t1, t2, n = consistent_targets(p1, p2, torch.eye(3)[None], torch.ones(1, 1, h, w), cfg)
    assert float(n) == 1.0 and float(t1[0, 0, 5, 5]) == pytest.approx(cfg.label_high)


def test_geometry_loss_uses_the_configured_focal_shape_in_both_views():
    """gamma 1 and alpha 0.6 (not the defaults): each view's term is the focal sum written out here,
    sum a_t (1 - p_t)^gamma ce / target mass inside its mask."""
    from fpc_ros.train.losses import geometry_loss
    torch.manual_seed(3)
    l1, l2 = torch.randn(1, 1, 8, 8), torch.randn(1, 1, 8, 8)
    t1, t2 = torch.rand(1, 1, 8, 8), torch.rand(1, 1, 8, 8)
    m1, m2 = (torch.rand(1, 1, 8, 8) > 0.3).float(), (torch.rand(1, 1, 8, 8) > 0.3).float()
    gamma, alpha = 1.0, 0.6

    def focal(lg, t, m):
        total = mass = 0.0
        for z, y, k in zip(lg.reshape(-1).tolist(), t.reshape(-1).tolist(), m.reshape(-1).tolist()):
            p = 1 / (1 + math.exp(-z))
            ce = -(y * math.log(p) + (1 - y) * math.log(1 - p))
            p_t, a_t = p * y + (1 - p) * (1 - y), alpha * y + (1 - alpha) * (1 - y)
            total += k * a_t * (1 - p_t) ** gamma * ce
            mass += k * y
        return total / max(mass, 1.0)
    map12 = torch.zeros(1, 8, 8, 2)
    out = geometry_loss(l1, l2, t1, m1, t2, m2, map12, dataclasses.replace(LossConfig(), gamma=gamma, alpha=alpha))
    assert float(out["loss"]) == pytest.approx(focal(l1, t1, m1) + focal(l2, t2, m2), rel=1e-5)


def test_the_losses_keep_every_tensor_on_the_inputs_device():
    """On the meta device (shapes only, no data): every tensor the losses make is made where the inputs are, so
    nothing mixes devices (a tensor left on the CPU meets the meta inputs and torch refuses, or comes back on
    the CPU)."""
    from fpc_ros.train.losses import consistent_targets, warp_map
    dev = "meta"
    p = torch.rand(2, 1, 16, 16, device=dev)
    H = torch.eye(3, device=dev).expand(2, 3, 3)
    v = torch.ones(2, 1, 16, 16, device=dev)
    cfg = dataclasses.replace(LossConfig(), consistent_top_k=20)
    outs = list(consistent_targets(p, p, H, v, cfg))
    outs += list(self_repeatable_targets(p, p, torch.zeros(2, 16, 16, 2, device=dev), 10, 3, 2.0, 1.0))
    outs += list(warp_map(p, H))
    outs += list(phase2_loss(p, p, p, p, v, H, cfg).values())
    assert [str(t.device) for t in outs] == [dev] * len(outs)


@pytest.mark.parametrize("dx, dy", [(0.5, 0.0), (0.0, 0.5), (-0.5, 0.0), (0.0, -0.5)])
def test_a_pixel_read_at_view_2s_outer_edge_is_valid(dx, dy):
    """H shifts by half a pixel: the last (or first) row or column of view 1 reads view 2 exactly on its outer
    pixel edge (grid coordinate +-1), still inside; a shift a little past that leaves it out."""
    from fpc_ros.train.losses import warp_map
    h, w = 6, 8
    x = torch.ones(1, 1, h, w)
    shift = lambda s: torch.tensor([[[1.0, 0.0, dx * s], [0.0, 1.0, dy * s], [0.0, 0.0, 1.0]]])
    _, valid = warp_map(x, shift(1.0))
    assert torch.all(valid == 1.0)
    _, valid = warp_map(x, shift(1.1))
    edge = (valid[0, 0, -1] if dy > 0 else valid[0, 0, 0]) if dy else \
        (valid[0, 0, :, -1] if dx > 0 else valid[0, 0, :, 0])
    assert torch.all(edge == 0.0) and float(valid.sum()) == h * w - len(edge)


def test_bce_loss_divides_by_the_target_mass_inside_the_mask():
    """Masked BCE: sum over the mask of (BCE - the target's entropy) over the target mass inside the mask, by hand;
    target mass outside the mask does not count."""
    from fpc_ros.train.losses import bce_loss
    logits = torch.tensor([[[[0.5, -1.0], [2.0, 0.0]]]])
    target = torch.tensor([[[[0.9, 0.2], [0.7, 0.8]]]])
    mask = torch.tensor([[[[1.0, 1.0], [0.0, 0.0]]]])
    total = mass = 0.0
    for z, y, k in zip(logits.reshape(-1).tolist(), target.reshape(-1).tolist(), mask.reshape(-1).tolist()):
        p = 1 / (1 + math.exp(-z))
        bce = -(y * math.log(p) + (1 - y) * math.log(1 - p))
        total += k * (bce + y * math.log(y) + (1 - y) * math.log(1 - y))
        mass += k * y
    assert mass == pytest.approx(1.1) and float(bce_loss(logits, target, mask=mask)) == pytest.approx(total / mass,
                                                                                                       rel=1e-5)


def test_the_consistent_count_is_the_mean_per_image_of_a_batch():
    """Two images, one consistent point in the first, two in the second: 1.5 per image."""
    from fpc_ros.train.losses import consistent_targets
    p = torch.full((2, 1, 16, 16), 0.1)
    p[0, 0, 4, 4] = p[1, 0, 4, 4] = p[1, 0, 11, 10] = 0.9
    _, _, n = consistent_targets(p, p.clone(), torch.eye(3).expand(2, 3, 3), torch.ones(2, 1, 16, 16), LossConfig())
    assert float(n) == 1.5

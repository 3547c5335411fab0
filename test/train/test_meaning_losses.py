"""fpc_ros.train.losses: the focal floor, the cell label threshold, the configured cell size and the
consistent-keypoint targets, each on a small hand-made case whose answer is known."""
import dataclasses

import pytest
import torch

from fpc_ros.train import losses as L

torch.set_num_threads(1)


def test_focal_floor_only_changes_the_normaliser():
    g = torch.Generator().manual_seed(0)
    logits = torch.randn(1, 1, 6, 6, generator=g)
    t = torch.full((1, 1, 6, 6), 0.3)
    plain = L.focal_loss(logits, t)                   # mass 36 * 0.3 = 10.8
    floored = L.focal_loss(logits, t, floor=0.1)      # mass 36 * 0.2 = 7.2
    assert float(floored) * 7.2 == pytest.approx(float(plain) * 10.8, rel=1e-5)
    assert float(L.focal_loss(logits, t, floor=0.5)) == pytest.approx(float(plain) * 10.8, rel=1e-5)  # mass 0 -> 1


def test_a_cell_whose_target_peaks_at_exactly_one_half_is_a_point():
    t = torch.zeros(1, 1, 4, 4)
    t[0, 0, 1, 2] = 0.5
    logits = torch.full((1, 1, 4, 4), -20.0)
    logits[0, 0, 1, 2] = 20.0                         # the network says: a point there
    assert float(L.cell_loss(logits, t, cell=4)) < 1e-6
    assert float(L.cell_loss(logits, t * 0.98, cell=4)) > 10.0    # below one half: "no point"


def test_teacher_loss_uses_the_configured_cell_size():
    g = torch.Generator().manual_seed(1)
    logits = torch.randn(1, 1, 8, 8, generator=g)
    t = (torch.rand(1, 1, 8, 8, generator=g) > 0.9).float()
    cfg = dataclasses.replace(L.LossConfig(), teacher_loss="cell", cell_px=4)
    assert float(L.teacher_loss(logits, t, cfg)) == pytest.approx(float(L.cell_loss(logits, t, 4)))
    assert float(L.cell_loss(logits, t, 4)) != pytest.approx(float(L.cell_loss(logits, t, 8)))


def _maps():
    """View 2 = view 1 moved by (+5, +2). A is seen in both; B's partner is 4 px off; C and D both lie
    near one view-2 point, C nearer (only C is mutual)."""
    h, w = 24, 32
    p1, p2 = torch.zeros(1, 1, h, w), torch.zeros(1, 1, h, w)
    for x, y, v in ((5, 5, 1.0), (20, 10, 1.0), (8, 18, 1.0), (11, 18, 0.6)):
        p1[0, 0, y, x] = v                            # D weaker: it comes after C in the top-k
    for x, y in ((10, 7), (25, 16), (14, 20)):
        p2[0, 0, y, x] = 1.0
    H = torch.tensor([[[1.0, 0, 5.0], [0, 1.0, 2.0], [0, 0, 1.0]]])
    return p1, p2, H


def test_consistent_targets_are_mutual_partners_within_eps_under_h():
    p1, p2, H = _maps()
    valid2 = torch.ones(1, 1, 24, 32)
    valid2[0, 0, :10, 8:13] = 0.0                    # view 2's point (10, 7) is outside the valid part
    cfg = dataclasses.replace(L.LossConfig(), consistent_top_k=10, consistent_nms=3, consistent_eps_px=3.0,
                              consistent_sigma_px=1.0, label_low=0.1, label_high=0.9)
    t1, t2, n = L.consistent_targets(p1, p2, H, valid2, cfg)
    assert float(n) == 2.0                            # A and C
    assert float(t1[0, 0, 5, 5]) == pytest.approx(0.9) and float(t1[0, 0, 18, 8]) == pytest.approx(0.9)
    assert float(t1[0, 0, 10, 20]) == pytest.approx(0.1) and float(t1[0, 0, 18, 11]) < 0.9 * 0.9
    assert float(t2[0, 0, 20, 14]) == pytest.approx(0.9)
    assert float(t2[0, 0, 16, 25]) == pytest.approx(0.1)
    assert float(t2[0, 0, 7, 10]) == pytest.approx(0.1)      # consistent, but outside valid2: low
    assert float(t2.min()) == pytest.approx(0.1) and float(t1.max()) <= 0.9 + 1e-6


def test_self_repeatable_targets_keep_a_mutual_peak_that_another_peak_points_at():
    p1, p2, _ = _maps()
    h, w = 24, 32
    ys, xs = torch.meshgrid(torch.arange(h, dtype=torch.float32), torch.arange(w, dtype=torch.float32), indexing="ij")
    map12 = torch.stack([xs + 5.0, ys + 2.0], -1)[None]        # the same (+5, +2) as a correspondence map
    map12[0, :3, :3] = float("nan")
    t1, t2, n = L.self_repeatable_targets(p1, p2, map12, k=10, nms=3, eps_px=3.0, sigma_px=1.0)
    assert float(n) == 2.0                                      # A and C (D points at C's partner too)
    assert float(t1[0, 0, 5, 5]) == pytest.approx(1.0) and float(t1[0, 0, 18, 8]) == pytest.approx(1.0)
    assert float(t2[0, 0, 7, 10]) == pytest.approx(1.0) and float(t2[0, 0, 20, 14]) == pytest.approx(1.0)
    assert float(t2[0, 0, 16, 25]) == pytest.approx(0.0, abs=1e-6)


def test_phase2_terms_add_both_directions_and_the_weights():
    """phase2_loss's consistency terms are the sum of view 1 against view 2 resampled into it (by H) and view 2
    against view 1 resampled into it (by H^-1, masked by valid2), and its loss the weighted sum of its terms: on two
    unrelated maps under a shift each direction is positive on its own."""
    g = torch.Generator().manual_seed(3)
    l1, l2 = torch.randn(1, 1, 24, 32, generator=g) * 3, torch.randn(1, 1, 24, 32, generator=g) * 3
    t1, t2 = torch.rand(1, 1, 24, 32, generator=g), torch.rand(1, 1, 24, 32, generator=g)
    H = torch.tensor([[1.0, 0.0, 3.0], [0.0, 1.0, -2.0], [0.0, 0.0, 1.0]])[None]
    valid2 = torch.ones_like(l2)
    valid2[..., :, :5] = 0.0
    cfg = L.LossConfig()
    terms = L.phase2_loss(l1, l2, t1, t2, valid2, H, cfg)
    l2_in_1, v1 = L.warp_map(l2, H)
    l1_in_2, v2 = L.warp_map(l1, torch.linalg.inv(H))
    v2 = v2 * valid2
    a, b = L.huber_consistency(l1, l2_in_1, v1, cfg), L.huber_consistency(l2, l1_in_2, v2, cfg)
    assert float(a) > 1e-3 and float(b) > 1e-3
    assert float(terms["huber"]) == pytest.approx(float(a + b), rel=1e-6)
    kl = L.kl_consistency(l1, l2_in_1, v1, cfg) + L.kl_consistency(l2, l1_in_2, v2, cfg)
    assert float(terms["kl"]) == pytest.approx(float(kl), rel=1e-6)
    total = cfg.w_teacher * terms["focal"] + cfg.w_huber * terms["huber"] + cfg.w_kl * terms["kl"] + \
        cfg.w_consistent * terms["focal_consistent"]
    assert float(terms["loss"]) == pytest.approx(float(total), rel=1e-6)

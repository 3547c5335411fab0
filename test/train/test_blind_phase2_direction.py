"""phase2_loss resamples each view into the other in its own direction: view 2 into view 1 by H, view 1 into
view 2 by H^-1 (a pair related by a shift has no consistency loss; the same pair against the wrong
direction has)."""
import pytest

torch = pytest.importorskip("torch")

from fpc_ros.train.losses import LossConfig, phase2_loss, warp_map  # noqa: E402


def _pair(dx: float, dy: float):
    """A smooth random view-1 map and view 2 = view 1 shifted by whole pixels (H maps view-1 pixels to view 2)."""
    g = torch.Generator().manual_seed(5)
    l1 = torch.nn.functional.avg_pool2d(torch.randn(1, 1, 48, 64, generator=g) * 6.0, 3, 1, 1)
    H = torch.tensor([[1.0, 0.0, dx], [0.0, 1.0, dy], [0.0, 0.0, 1.0]])[None]
    l2, _ = warp_map(l1, torch.linalg.inv(H))  # view-2 pixel q shows view 1 at H^-1 q
    return l1, l2, H


def test_a_shifted_pair_is_consistent_both_ways():
    l1, l2, H = _pair(4.0, -3.0)
    cfg = LossConfig()
    terms = phase2_loss(l1, l2, torch.zeros_like(l1), torch.zeros_like(l2), torch.ones_like(l2), H, cfg)
    assert float(terms["huber"]) < 1e-9 and float(terms["kl"]) < 1e-5
    # the same pair judged with view 1 taken into view 2 by H (the other direction) is not consistent
    wrong, v = warp_map(l1, H)
    d = ((torch.sigmoid(l2) - torch.sigmoid(wrong)).abs() * v).sum() / v.sum()
    assert float(d) > 0.02

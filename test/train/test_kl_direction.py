"""train/losses.kl_consistency is KL(softmax(view 1) || softmax(view 2 in 1)): the first map's distribution
weights the log ratio (KL is not symmetric; the reverse direction gives another value)."""
import math

import pytest

torch = pytest.importorskip("torch")
from fpc_ros.train.losses import LossConfig, kl_consistency  # noqa: E402


def test_kl_direction_and_value_on_two_pixels():
    # two valid pixels: p = softmax([log 0.9, log 0.1]) = (0.9, 0.1), q = (0.5, 0.5)
    l1 = torch.tensor([[[[math.log(0.9), math.log(0.1)]]]], dtype=torch.float64)
    l2 = torch.zeros_like(l1)
    valid = torch.ones_like(l1)
    kl_pq = 0.9 * math.log(0.9 / 0.5) + 0.1 * math.log(0.1 / 0.5)   # 0.368
    kl_qp = 0.5 * math.log(0.5 / 0.9) + 0.5 * math.log(0.5 / 0.1)   # 0.511
    got = float(kl_consistency(l1, l2, valid, LossConfig()))
    assert got == pytest.approx(kl_pq, rel=1e-9) and abs(kl_pq - kl_qp) > 0.1
    assert float(kl_consistency(l2, l1, valid, LossConfig())) == pytest.approx(kl_qp, rel=1e-9)


def test_invalid_pixels_take_no_part():
    l1 = torch.tensor([[[[math.log(0.9), math.log(0.1), 5.0]]]], dtype=torch.float64)
    l2 = torch.tensor([[[[0.0, 0.0, -5.0]]]], dtype=torch.float64)
    valid = torch.tensor([[[[1.0, 1.0, 0.0]]]], dtype=torch.float64)
    kl_pq = 0.9 * math.log(0.9 / 0.5) + 0.1 * math.log(0.1 / 0.5)
    assert float(kl_consistency(l1, l2, valid, LossConfig())) == pytest.approx(kl_pq, rel=1e-9)

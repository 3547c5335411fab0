"""warp_map's valid mask: a view-1 pixel is valid only when H sends it inside view 2 in BOTH x and y."""
import torch

from fpc_ros.train.losses import warp_map


def _shift(dx, dy):
    return torch.tensor([[[1.0, 0.0, dx], [0.0, 1.0, dy], [0.0, 0.0, 1.0]]])


def test_valid_follows_the_vertical_and_the_horizontal_bounds():
    h, w = 8, 12
    x = torch.ones(1, 1, h, w)
    _, valid = warp_map(x, _shift(0.0, 3.0))          # rows 5..7 of view 1 read below view 2's last row
    assert valid.shape == (1, 1, h, w)
    assert torch.equal(valid[0, 0, :5], torch.ones(5, w)) and torch.equal(valid[0, 0, 5:], torch.zeros(3, w))
    _, valid = warp_map(x, _shift(-4.0, 0.0))         # columns 0..3 read left of view 2's first column
    assert torch.equal(valid[0, 0, :, :4], torch.zeros(h, 4)) and torch.equal(valid[0, 0, :, 4:], torch.ones(h, w - 4))

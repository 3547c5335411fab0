"""cell_loss with a mask: a cell only partly inside the mask is left out of the mean (the docstring's rule)."""
import math

import torch

from fpc_ros.train.losses import cell_loss


def test_a_cell_partly_outside_the_mask_is_left_out():
    cell = 8
    logits = torch.zeros(1, 1, cell, 2 * cell)
    target = torch.zeros(1, 1, cell, 2 * cell)
    target[0, 0, 3, 2] = 1.0                    # cell 0: a point, logits flat -> CE log(65)
    target[0, 0, 4, cell + 5] = 1.0             # cell 1: a point the logits find -> CE near 0
    logits[0, 0, 4, cell + 5] = 20.0
    mask = torch.ones(1, 1, cell, 2 * cell)
    mask[0, 0, :, cell + cell // 2:] = 0.0      # cell 1 half outside
    full = cell_loss(logits, target, cell, mask=torch.ones_like(mask))
    assert math.isclose(float(full), (math.log(cell * cell + 1) + float(cell_loss(logits[..., cell:], target[..., cell:], cell))) / 2,
                        rel_tol=1e-5)
    assert math.isclose(float(cell_loss(logits, target, cell, mask=mask)), math.log(cell * cell + 1), rel_tol=1e-5)

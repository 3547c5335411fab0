"""bundle.RightCxEstimate: the scatter of the windows' measurements widens the fused sigma by the Birge
ratio chi^2 / (n - 1) (n measurements, one degree of freedom taken by the mean), never narrows it."""
import numpy as np
import pytest

from fpc_ros.core.bundle import RightCxEstimate


def _fused(values, info, **kw):
    e = RightCxEstimate(**kw)
    for v in values:
        e.add(v, info)
    return e


def test_scatter_beyond_the_measurements_own_sigma_widens_the_fused_sigma():
    # four windows at 0.1 and 0.3 px, each 0.1 px sigma (information 100): chi^2 = 4 * 100 * 0.1^2 = 4
    e = _fused([0.1, 0.3, 0.1, 0.3], 100.0, prior_sigma_px=0.5, overlap=3)
    birge = 4.0 / (4 - 1)
    data_info = 4 * 100.0 / (birge * 3)
    info_post = data_info + 0.5 ** -2
    assert e.n == 4
    assert e.sigma_px == pytest.approx(np.sqrt(1 / info_post), rel=1e-12)
    assert e.mean_px == pytest.approx(data_info * 0.2 / info_post, rel=1e-12)


def test_scatter_within_the_sigmas_does_not_narrow_it_and_two_windows_take_none():
    tight = _fused([0.2, 0.21, 0.2, 0.19], 100.0, prior_sigma_px=0.5, overlap=3)   # chi^2 = 0.02: ratio < 1
    assert tight.sigma_px == pytest.approx(np.sqrt(1 / (400.0 / 3 + 4.0)), rel=1e-12)
    two = _fused([0.1, 0.5], 100.0, prior_sigma_px=0.5, overlap=3)                  # n < 3: no ratio
    assert two.sigma_px == pytest.approx(np.sqrt(1 / (200.0 / 3 + 4.0)), rel=1e-12)

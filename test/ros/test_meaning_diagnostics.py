"""ros.diagnostics.RightCxLog's hold: timed again after stamps go back (a restarted stream), restarted
after every logged line; the line quotes the estimate, not the offset in use."""
from types import SimpleNamespace

from fpc_ros.ros import diagnostics as dg

S = 1_000_000_000


def _res(offset, estimate=None, sigma=0.03):
    return SimpleNamespace(right_cx_offset_px=offset, right_cx_estimate_px=offset if estimate is None else estimate,
                           right_cx_sigma_px=sigma)


def test_a_change_is_timed_again_when_the_stamps_go_back():
    log = dg.RightCxLog(hold_s=2.0)
    assert log.update(100 * S, _res(0.5)) is None          # the change begins at 100 s
    assert log.update(1 * S, _res(0.5)) is None            # the stream restarted at 1 s
    assert log.update(2 * S, _res(0.5)) is None
    assert log.update(3 * S, _res(0.5)) is not None        # held 2 s since the restart


def test_the_hold_starts_again_after_each_logged_line():
    log = dg.RightCxLog(hold_s=2.0)
    assert log.update(10 * S, _res(0.5)) is None
    assert log.update(12 * S, _res(0.5)) is not None and log.logged_px == 0.5
    # a move 1 s later must hold 2 s of its own
    assert log.update(13 * S, _res(0.8)) is None
    assert log.update(14 * S, _res(0.8)) is None
    assert log.update(15 * S, _res(0.8)) is not None and log.logged_px == 0.8
    # and back to the calibration's
    assert log.update(15 * S + 1, _res(0.0, 0.01)) is None
    assert "back to the calibration" in log.update(17 * S + 1, _res(0.0, 0.01))


def test_the_line_quotes_the_estimate_and_its_sigma():
    line = dg.right_cx_change(0.0, _res(0.5, estimate=0.537, sigma=0.041))
    assert "+0.500 px" in line and "estimate +0.537 +- 0.041 px" in line
    vals = dg.result_values(SimpleNamespace(n_keypoints=1, n_stereo=2, n_candidates=3, n_inliers=4, reproj_error_px=0.5,
                                            right_cx_offset_px=0.5, right_cx_estimate_px=0.537, right_cx_sigma_px=0.041,
                                            timings_ms={}))
    assert vals["right_cx_offset_px"] == "0.500" and vals["right_cx_estimate_px"] == "0.537 +- 0.041"

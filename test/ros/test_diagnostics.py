"""The diagnostics' pure parts: the last result's values and the right-camera offset's log lines."""
from types import SimpleNamespace

from fpc_ros.ros import diagnostics as dg


def _res(offset, estimate=0.0, sigma=0.02):
    return SimpleNamespace(n_keypoints=10, n_stereo=5, n_candidates=4, n_inliers=3, reproj_error_px=0.5,
                           timings_ms={"bundle": 7.0}, right_cx_offset_px=offset, right_cx_estimate_px=estimate,
                           right_cx_sigma_px=sigma)


def test_result_values_report_the_right_camera_offset():
    v = dg.result_values(_res(0.125, 0.128, 0.025))
    assert v["right_cx_offset_px"] == "0.125" and v["right_cx_estimate_px"] == "0.128 +- 0.025"
    assert v["core_bundle_ms"] == "7.00"


def test_right_cx_change_logs_switching_on_moving_and_off_only():
    assert dg.right_cx_change(0.0, _res(0.0, 0.03)) is None          # estimating, nothing applied
    on = dg.right_cx_change(0.0, _res(0.13, 0.13))
    assert on is not None and "+0.130 px" in on and "bundle.estimate_right_cx" in on
    assert dg.right_cx_change(0.13, _res(0.14, 0.14)) is None         # within the log step
    moved = dg.right_cx_change(0.13, _res(0.16, 0.16))
    assert moved == "right camera offset now +0.160 px (estimate +0.160 +- 0.020 px)"   # the why only once
    off = dg.right_cx_change(0.16, _res(0.0, 0.02))
    assert off is not None and "back to the calibration" in off
    assert dg.right_cx_change(0.0, _res(-0.011, -0.011)) is not None  # a small offset switched on is news


def test_right_cx_log_waits_for_a_change_to_hold_before_logging():
    """An estimate at its dead band's edge switching on and off every frame gives no line; a state that
    holds RIGHT_CX_HOLD_S of stamps gives one (not a '+0.149 px' / 'back to 0' line per flip)."""
    log, ms = dg.RightCxLog(hold_s=2.0), 1_000_000
    flicker = [log.update(k * 100 * ms, _res(0.149 if k % 2 else 0.0, 0.149)) for k in range(30)]
    assert flicker == [None] * 30
    lines = [log.update(k * 100 * ms, _res(0.149, 0.149)) for k in range(30, 60)]
    # on since frame 29 (the last flicker): logged at frame 49, 2.0 s of stamps later
    assert [k for k, x in enumerate(lines) if x] == [19] and "+0.149 px" in lines[19]
    back = [log.update(k * 100 * ms, _res(0.0 if k % 3 else 0.149, 0.06)) for k in range(60, 90)]
    assert back == [None] * 30                                     # a brief return is no news
    off = [log.update(k * 100 * ms, _res(0.0, 0.05)) for k in range(90, 120)]
    assert sum(x is not None for x in off) == 1 and "back to the calibration" in next(x for x in off if x)

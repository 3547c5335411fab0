"""The fpc_vo node's diagnostics: which counters it keeps, and how they, the rates, the timings and
the last FrameResult become one diagnostic_msgs/DiagnosticStatus."""
from __future__ import annotations

import time

from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

#: counters reported in diagnostics, in this order
COUNTERS = ("processed", "dropped", "unpaired_left", "unpaired_right", "bad_encoding", "bad_image",
            "size_mismatch", "no_camera_info", "bad_calibration", "calibration_changes", "step_errors",
            "lost", "resets", "reinitialisations", "dds_lost_left", "dds_lost_right", "stream_resets",
            "duplicates")
#: counters whose increase since the previous report makes the status WARN
PROBLEM_COUNTERS = ("dropped", "unpaired_left", "unpaired_right", "bad_encoding", "bad_image", "size_mismatch",
                    "no_camera_info", "bad_calibration", "step_errors", "stream_resets", "duplicates")


def level_and_message(status: str, reason: str, new_problems: dict) -> tuple[bytes, str]:
    """ERROR on 'ERROR'; WARN when LOST, WAITING or input problems were counted; else OK."""
    if status == "ERROR":
        level = DiagnosticStatus.ERROR
    elif status in ("LOST", "WAITING") or new_problems:
        level = DiagnosticStatus.WARN
    else:
        level = DiagnosticStatus.OK
    msg = f"{status}: {reason}" if reason else status
    if new_problems:
        msg += "; since last report: " + ", ".join(f"{k} +{n}" for k, n in new_problems.items())
    return level, msg[:500]


def timing_values(rates: dict, stats: dict) -> dict:
    """{'rate_<k>_hz'} from RateMeters and {'<name>_mean', '<name>_max'} from WindowStats, as text."""
    vals = {f"rate_{k}_hz": f"{m.rate_hz():.2f}" for k, m in rates.items()}
    for name, st in stats.items():
        sm = st.summary()
        vals[f"{name}_mean"], vals[f"{name}_max"] = f"{sm['mean']:.2f}", f"{sm['max']:.2f}"
    return vals


def result_values(res) -> dict:
    """The last FrameResult's counts, reprojection error and per-stage timings ('core_<stage>_ms')."""
    if res is None:
        return {}
    vals = {k: str(getattr(res, k)) for k in ("n_keypoints", "n_stereo", "n_candidates", "n_inliers")}
    vals["reproj_error_px"] = f"{float(res.reproj_error_px):.3f}"
    # the right camera's self-calibrated offset (bundle.estimate_right_cx): in use, and its estimate
    vals["right_cx_offset_px"] = f"{float(res.right_cx_offset_px):.3f}"
    vals["right_cx_estimate_px"] = f"{float(res.right_cx_estimate_px):.3f} +- {float(res.right_cx_sigma_px):.3f}"
    vals.update({f"core_{k}_ms": f"{float(v):.2f}" for k, v in dict(res.timings_ms).items()})
    return vals


#: a change of the right camera's offset in use larger than this (px) is logged again
RIGHT_CX_LOG_STEP_PX = 0.02


def right_cx_change(logged_px: float, res) -> str | None:
    """The log line for the right camera's self-calibrated offset of FrameResult ``res`` when it differs
    from the one last logged (``logged_px``): switched on or off, or moved by more than RIGHT_CX_LOG_STEP_PX.
    None when there is nothing new to say."""
    c = float(res.right_cx_offset_px)
    if (c == 0.0) == (logged_px == 0.0) and abs(c - logged_px) <= RIGHT_CX_LOG_STEP_PX:
        return None
    est = f"estimate {float(res.right_cx_estimate_px):+.3f} +- {float(res.right_cx_sigma_px):.3f} px"
    if c == 0.0:
        return f"right camera offset: back to the calibration's (0 px; {est}): the estimate fell inside its dead band"
    if logged_px != 0.0:
        return f"right camera offset now {c:+.3f} px ({est})"
    return (f"right camera offset self-calibrated: {c:+.3f} px ({est}). The calibration's rectification leaves every "
            f"disparity off by that much, which would make the scale wrong; new landmarks and the bundle adjustment "
            f"now correct it (bundle.estimate_right_cx; docs/vo.md). A recalibration of the rig would remove it.")


#: a switch of that offset on or off (or a move) is logged only once it has held this long, s of stamps:
#: an estimate near its dead band toggles frame by frame and would flood the log
RIGHT_CX_HOLD_S = 2.0


class RightCxLog:
    """When to log the right camera's self-calibrated offset, with hysteresis: a new value (switched on,
    off, or moved by more than RIGHT_CX_LOG_STEP_PX from the one last logged) is logged once it has
    held for ``hold_s`` of stamps; a return to the logged state meanwhile cancels it silently."""

    def __init__(self, hold_s: float = RIGHT_CX_HOLD_S):
        self.hold_ns = int(round(hold_s * 1e9))
        self.logged_px = 0.0          # the value last logged (0: the calibration's)
        self._since_ns = None         # stamp at which the present, not yet logged, change began

    def update(self, stamp_ns: int, res) -> str | None:
        """The log line for FrameResult ``res`` at ``stamp_ns``, or None."""
        line = right_cx_change(self.logged_px, res)
        if line is None:
            self._since_ns = None
            return None
        if self._since_ns is None or stamp_ns < self._since_ns:
            self._since_ns = int(stamp_ns)
        if stamp_ns - self._since_ns < self.hold_ns:
            return None
        self.logged_px, self._since_ns = float(res.right_cx_offset_px), None
        return line


def make_status(name: str, hardware_id: str, level, message: str, values: dict) -> DiagnosticStatus:
    return DiagnosticStatus(level=level, name=name, message=message, hardware_id=hardware_id,
                            values=[KeyValue(key=k, value=str(v)) for k, v in values.items()])


def node_status(node) -> DiagnosticStatus:
    """The fpc_vo node's one DiagnosticStatus: rates, latencies, counts, status and reason. WARN when
    lost, waiting (also when no image came for two periods), or when input problems were counted
    since the previous call; ERROR on a bad calibration or a failed step."""
    c = dict(node.counters)
    new = {k: c[k] - node.diag_prev.get(k, 0) for k in PROBLEM_COUNTERS if c[k] > node.diag_prev.get(k, 0)}
    node.diag_prev = c
    status, reason = node.status_text, node.reason
    last = node.inputs.last_image_t
    idle = None if last is None else time.monotonic() - last
    if idle is not None and idle > max(2.0, 2 * float(node.params["node.diagnostics_period_s"])):
        status, reason = "WAITING", f"no images for {idle:.1f} s (last status {node.status_text}: {node.reason})"
    level, msg = level_and_message(status, reason, new)
    pc = node.inputs.pairer.counters
    vals = {"status": status, "reason": reason, "last_problem": node.last_problem}
    vals.update(timing_values({**node.inputs.rates, "processed": node.rate_processed}, {
        "processing_ms": node.t_process_ms, "step_ms": node.t_step_ms,
        "latency_stamp_to_publish_ms": node.t_stamp_latency_ms, "latency_receive_to_publish_ms": node.t_recv_latency_ms}))
    vals.update(received_left=pc.received["left"], received_right=pc.received["right"], paired=pc.paired)
    vals.update({k: c[k] for k in COUNTERS})
    vals.update(result_values(node.last_result))
    vals["frontend"] = node.config.frontend
    return make_status(f"{node.get_name()}: stereo odometry", node.get_fully_qualified_name(), level, msg, vals)

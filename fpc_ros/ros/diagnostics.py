"""The fpc_vo node's diagnostics: which counters it keeps, and how they, the rates, the timings and
the last FrameResult become one diagnostic_msgs/DiagnosticStatus."""
from __future__ import annotations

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
    vals.update({f"core_{k}_ms": f"{float(v):.2f}" for k, v in dict(res.timings_ms).items()})
    return vals


def make_status(name: str, hardware_id: str, level, message: str, values: dict) -> DiagnosticStatus:
    return DiagnosticStatus(level=level, name=name, message=message, hardware_id=hardware_id,
                            values=[KeyValue(key=k, value=str(v)) for k, v in values.items()])

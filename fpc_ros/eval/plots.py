"""PNG plots of evaluation results (matplotlib, Agg backend; written atomically)."""
from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from fpc_ros.core.fileio import write_bytes_atomic
from fpc_ros.core.geometry import Trajectory
from fpc_ros.eval.metrics import align_trajectory, associate

COLORS = {"fpc_net": "tab:red", "sift": "tab:blue", "orb": "tab:green", "classical": "tab:purple"}


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _save(fig, path: Path) -> Path:
    """The figure as a PNG at ``path``, atomically, with the mode the umask gives (0666 & ~umask)."""
    buf = io.BytesIO()
    try:
        fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    finally:
        _plt().close(fig)
    return write_bytes_atomic(path, buf.getvalue())


def top_view_axes(T_world_cam: np.ndarray) -> tuple[int, int]:
    """The two world axes of a top view: all but the one the cameras' 'down' (optical y) follows most.

    Works for KITTI (world = first camera, y down) and EuRoC-like worlds (z up) alike.
    """
    down = np.abs(np.asarray(T_world_cam)[:, :3, 1].mean(axis=0))
    a, b = sorted(set(range(3)) - {int(np.argmax(down))})
    return a, b


def plot_trajectories(path, gt: Trajectory | None, estimates: dict[str, Trajectory], title: str,
                      max_dt_ns: int = 1_000_000) -> Path:
    """Top view of the ground truth and each estimate (SE(3)-aligned to the ground truth when possible)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.4, 5.2))
    axes = (0, 2)
    if gt is not None and len(gt):
        axes = top_view_axes(gt.T_world_cam)
        ax.plot(gt.positions[:, axes[0]], gt.positions[:, axes[1]], "k-", lw=2, label="ground truth")
    for label, est in estimates.items():
        pos = est.positions
        if gt is not None:
            try:
                e, g = associate(est, gt, max_dt_ns)
                pos = align_trajectory(e, g, "se3")[0].positions if len(e) >= 3 else e.positions
            except Exception:  # noqa: BLE001 - a degenerate estimate is still worth drawing unaligned
                pass
        color = next((c for k, c in COLORS.items() if k in label), None)
        style = "--" if "live" in label else "-"
        ax.plot(pos[:, axes[0]], pos[:, axes[1]], style, color=color, lw=1.3, label=label)
    names = "xyz"
    ax.set_xlabel(f"{names[axes[0]]} (m)")
    ax.set_ylabel(f"{names[axes[1]]} (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title, fontsize=10)
    return _save(fig, path)


def plot_error_vs_matches(path, series: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]], title: str) -> Path:
    """Rotation (deg) and translation (m) error against the number of inlier matches (log x).

    series: label -> (n_matches (N,), rot_err_deg (N,), trans_err_m (N,)).
    """
    plt = _plt()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4))
    for label, (n, r, t) in series.items():
        n = np.asarray(n, float)
        ok = n > 0
        color = next((c for k, c in COLORS.items() if k in label), None)
        r, t = np.maximum(np.asarray(r, float), 1e-6), np.maximum(np.asarray(t, float), 1e-6)  # log axes
        a1.scatter(n[ok], r[ok], s=10, alpha=0.6, color=color, label=f"{label} ({ok.sum()})")
        a2.scatter(n[ok], t[ok], s=10, alpha=0.6, color=color, label=label)
    from matplotlib.ticker import LogLocator, NullFormatter, ScalarFormatter
    for a, yl in ((a1, "rotation error (deg)"), (a2, "translation error (m)")):
        a.set_xscale("log")
        # inlier counts often span less than a decade: label 1-2-5 ticks, not only powers of ten
        a.xaxis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
        a.xaxis.set_major_formatter(ScalarFormatter())
        a.xaxis.set_minor_formatter(NullFormatter())
        a.set_yscale("log")
        a.set_xlabel("inlier matches")
        a.set_ylabel(yl)
        a.grid(alpha=0.3, which="both")
    a1.legend(fontsize=8)
    fig.suptitle(title, fontsize=10)
    return _save(fig, path)

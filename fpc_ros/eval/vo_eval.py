"""Odometry evaluation without middleware: run StereoOdometry over a sequence, score trajectories
(ATE, RPE per frame and per distance, KITTI devkit), compare two runs frame by frame, and write
the Markdown table, JSON and plots. ``fpc_eval`` (fpc_ros/tools/evaluate.py) adds the live mode.
"""
from __future__ import annotations

import dataclasses
import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from fpc_ros.core.config import OdometryConfig, load_config
from fpc_ros.core.fileio import write_text_atomic
from fpc_ros.core.geometry import Trajectory, rotation_angle, se3_inverse
from fpc_ros.errors import FpcError, InputError
from fpc_ros.eval import metrics as M

#: stamps of estimate and ground truth match within this (EuRoC GT differs by 256 ns on some frames)
MAX_DT_NS = 1_000_000
#: RPE distance candidates (m): the largest that fits three times into the path is used
RPE_DISTANCES_M = (100.0, 10.0, 1.0, 0.1, 0.01)


@dataclass
class Run:
    """One odometry run: mode ('offline'/'live'), front end, the trajectory, per-frame counts and notes."""

    mode: str
    frontend: str
    est: Trajectory | None
    n_input: int                                    # frames in the bag
    n_inliers: dict[int, int] = field(default_factory=dict)   # stamp -> inliers (offline)
    status: dict[int, str] = field(default_factory=dict)      # stamp -> TRACKING / LOST / ...
    wall_s: float = 0.0
    notes: list[str] = field(default_factory=list)
    counters: dict[str, int] = field(default_factory=dict)
    #: the right camera's self-calibrated offset in use at the last frame (px; offline runs)
    right_cx_offset_px: float | None = None

    @property
    def n_frames(self) -> int:
        return 0 if self.est is None else len(self.est)

    @property
    def label(self) -> str:
        return f"{self.frontend} {self.mode}"


def load_odometry_config(path, frontend: str | None = None) -> tuple[OdometryConfig, str]:
    """The YAML config (or the defaults when ``path`` is None or absent), with ``frontend`` replaced."""
    if path is not None and Path(path).is_file():
        cfg, where = load_config(path), str(path)
    elif path is not None and str(path) != "config/fpc_vo.yaml":
        raise InputError(f"{path}: config file not found")
    else:
        cfg, where = OdometryConfig(), "built-in defaults (config/fpc_vo.yaml absent)"
    if frontend:
        cfg = dataclasses.replace(cfg, frontend=frontend)
    return cfg, where


def right_cx_note(offset_px: float | None, estimate: str | None = None) -> str | None:
    """The report's note on the right camera's self-calibrated offset at the end of a run, when one was in use."""
    if offset_px is None or not np.isfinite(offset_px) or offset_px == 0.0:
        return None
    return (f"right camera offset self-calibrated: {offset_px:+.3f} px at the last frame"
            + (f" (estimate {estimate} px)" if estimate else "")
            + ": the calibration leaves a disparity bias of that size (bundle.estimate_right_cx)")


def run_offline(seq, cfg: OdometryConfig, progress: bool = True, frontend=None) -> Run:
    """StereoOdometry over every frame of ``seq`` (a StereoSequence); deterministic."""
    from tqdm import tqdm

    from fpc_ros.core.odometry import StereoOdometry
    run = Run("offline", cfg.frontend, None, len(seq))
    vo = StereoOdometry(seq.calib, cfg, frontend)
    stamps, Ts = [], []
    t0 = time.perf_counter()
    for s, left, right in tqdm(seq.frames(), total=len(seq), disable=not progress, unit="frame",
                               desc=f"offline {cfg.frontend}"):
        try:
            r = vo.step(int(s), left, right)
        except InputError as e:
            run.notes.append(f"frame {s}: refused: {e}")
            continue
        stamps.append(int(s))
        Ts.append(np.asarray(r.T_world_cam, np.float64))
        run.n_inliers[int(s)] = int(r.n_inliers)
        run.status[int(s)] = r.status.name
        run.right_cx_offset_px = float(r.right_cx_offset_px)
    run.wall_s = time.perf_counter() - t0
    if stamps:
        run.est = Trajectory(np.array(stamps, np.int64), np.array(Ts))
    run.counters = {"processed": len(stamps), "lost": sum(v == "LOST" for v in run.status.values())}
    note = right_cx_note(run.right_cx_offset_px)
    if note:
        run.notes.append(note)
    return run


def run_failure(run: Run) -> str | None:
    """Why ``run`` failed (no pose at all, or not one frame TRACKING while others were processed), or None.
    A run whose frames are all INITIALIZING or LOST holds the start pose or an extrapolation: its
    trajectory scores like a stationary estimate and says nothing about the odometry."""
    if run.est is None or run.n_frames == 0:
        return f"no pose produced ({run.n_input} frames in the input)"
    if run.status and not any(v == "TRACKING" for v in run.status.values()):
        counts = {k: sum(v == k for v in run.status.values()) for k in sorted(set(run.status.values()))}
        return (f"no frame tracked: {len(run.status)} of {run.n_input} frames processed, none TRACKING ("
                + ", ".join(f"{n} {k}" for k, n in counts.items()) + ")")
    return None


def rpe_distance(gt: Trajectory) -> float | None:
    """The RPE distance (m) used for a ground truth: the largest candidate fitting 3 times in its path."""
    length = gt.path_length_m()
    for d in RPE_DISTANCES_M:
        if length >= 3 * d:
            return d
    return None


def score(est: Trajectory, gt: Trajectory, rpe_m: float | None = None) -> dict:
    """ATE (SE3 and Sim3), RPE per frame and per distance, KITTI devkit; each None with a reason when undefined."""
    e, g = M.associate(est, gt, MAX_DT_NS)
    out: dict = {"n_matched": len(e), "path_length_m": g.path_length_m()}
    for align in ("se3", "sim3"):
        try:
            out[f"ate_{align}"] = M.ate(e, g, align)
        except InputError as err:
            out[f"ate_{align}"] = None
            out.setdefault("why", []).append(f"ATE {align}: {err}")
    try:
        out["rpe_frame"] = M.rpe(e, g, 1, "frames")
    except InputError as err:
        out["rpe_frame"] = None
        out.setdefault("why", []).append(f"RPE 1 frame: {err}")
    d = rpe_m if rpe_m is not None else rpe_distance(g)
    out["rpe_dist"] = None
    if d is None:
        out.setdefault("why", []).append(f"RPE per distance: path {g.path_length_m():.3f} m is too short")
    else:
        try:
            out["rpe_dist"] = M.rpe(e, g, d, "m", all_pairs=True, pairs_from_gt=True)
        except InputError as err:
            out.setdefault("why", []).append(f"RPE {d} m: {err}")
    out["kitti"] = M.kitti_devkit(e, g)
    if out["kitti"] is None:
        out.setdefault("why", []).append(f"KITTI devkit: path {g.path_length_m():.1f} m < 100 m, no segment")
    return out


def per_frame_errors(run: Run, gt: Trajectory) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(inliers, rotation error deg, translation error m) of each frame-to-frame step of an offline run."""
    e, g = M.associate(run.est, gt, MAX_DT_NS)
    n, r, t = [], [], []
    for k in range(1, len(e)):
        d_est = se3_inverse(e.T_world_cam[k - 1]) @ e.T_world_cam[k]
        d_gt = se3_inverse(g.T_world_cam[k - 1]) @ g.T_world_cam[k]
        err = se3_inverse(d_gt) @ d_est
        n.append(run.n_inliers.get(int(e.stamps_ns[k]), 0))
        r.append(np.degrees(rotation_angle(err[:3, :3])))
        t.append(float(np.linalg.norm(err[:3, 3])))
    return np.array(n), np.array(r), np.array(t)


def compare_runs(a: Run, b: Run) -> dict:
    """Frame-by-frame difference of two runs on common stamps: position (mm) and rotation (deg)."""
    if a.est is None or b.est is None:
        return {"n_common": 0, "why": "a run produced no poses"}
    sa, sb = a.est.stamps_ns, b.est.stamps_ns
    common = np.intersect1d(sa, sb)
    ia, ib = np.searchsorted(sa, common), np.searchsorted(sb, common)
    Ta, Tb = a.est.T_world_cam[ia], b.est.T_world_cam[ib]
    dp = np.linalg.norm(Ta[:, :3, 3] - Tb[:, :3, 3], axis=1) * 1e3
    dr = np.array([np.degrees(rotation_angle(x[:3, :3].T @ y[:3, :3])) for x, y in zip(Ta, Tb)])
    return {"a": a.label, "b": b.label, "n_common": int(len(common)),
            "only_a": int(len(sa) - len(common)), "only_b": int(len(sb) - len(common)),
            "max_pos_diff_mm": float(dp.max()) if len(dp) else None,
            "median_pos_diff_mm": float(np.median(dp)) if len(dp) else None,
            "max_rot_diff_deg": float(dr.max()) if len(dr) else None}


def _f(x, fmt="{:.4f}"):
    return "n/a" if x is None else fmt.format(x)


def markdown_table(rows: list[tuple[Run, dict | None]], title: str) -> str:
    """One row per run: frames, ATE, RPE per frame and per distance, KITTI devkit, speed."""
    lines = [f"### {title}", "",
             "| front end | mode | frames (processed/in bag) | ATE SE3 RMSE (m) | ATE Sim3 RMSE (m) | "
             "RPE 1 frame trans (m) / rot (deg) | RPE per distance trans (m) / rot (deg) | "
             "KITTI trans (%) / rot (deg/100 m) | wall ms/frame |",
             "|---|---|---|---|---|---|---|---|---|"]
    for run, s in rows:
        ms = 1e3 * run.wall_s / max(run.n_frames, 1)
        if s is None:
            lines.append(f"| {run.frontend} | {run.mode} | {run.n_frames}/{run.n_input} | n/a | n/a | n/a | n/a | n/a "
                         f"| {ms:.0f} |")
            continue
        a3, a7, rf, rd, k = s["ate_se3"], s["ate_sim3"], s["rpe_frame"], s["rpe_dist"], s["kitti"]
        rpe_f = "n/a" if rf is None else f"{rf['trans_rmse_m']:.4f} / {rf['rot_rmse_deg']:.3f}"
        rpe_d = "n/a" if rd is None else \
            f"{rd['trans_rmse_m']:.4f} / {rd['rot_rmse_deg']:.3f} (Δ {rd['delta']:g} m, {rd['n']} pairs)"
        kit = "n/a" if k is None else f"{k['trans_pct']:.2f} / {k['rot_deg_per_100m']:.2f}"
        lines.append(f"| {run.frontend} | {run.mode} | {run.n_frames}/{run.n_input} | "
                     f"{_f(a3 and a3['rmse_m'])} | {_f(a7 and a7['rmse_m'])} | {rpe_f} | {rpe_d} | {kit} | {ms:.0f} |")
    return "\n".join(lines) + "\n"


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (np.floating,)):
        return float(x)
    return x


def write_report(out_dir, name: str, seq, runs: list[Run], comparisons: list[dict], extra_md: str = "",
                 plots: bool = True, command: str = "", pairs: dict | None = None) -> dict:
    """Trajectory files of every run, results.json, results.md and the PNG plots in ``out_dir``; then an
    FpcError naming every run that failed (run_failure), so the command exits non-zero.

    ``pairs``: the output of fpc_ros.eval.pairs.evaluate_pairs (table, JSON rows and its plot).
    """
    from fpc_ros.eval import plots as P
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    gt = seq.ground_truth
    rows, doc = [], {"sequence": name, "frames": len(seq), "command": command, "runs": [], "comparisons": comparisons}
    files = []
    failures = [f"{run.label}: {why}" for run in runs for why in [run_failure(run)] if why]
    doc["failures"] = failures
    for run in runs:
        s = None
        if run.est is not None:
            stem = f"{run.mode}_{run.frontend}"
            files += [str(M.write_tum(out / f"{stem}.tum", run.est)), str(M.write_kitti_poses(out / f"{stem}.kitti",
                                                                                               run.est))]
            if gt is not None:
                try:
                    s = score(run.est, gt)
                except FpcError as e:
                    run.notes.append(f"not scored: {e}")
        rows.append((run, s))
        doc["runs"].append({"mode": run.mode, "frontend": run.frontend, "frames": run.n_frames, "in_bag": run.n_input,
                            "wall_s": run.wall_s, "counters": run.counters, "notes": run.notes, "metrics": s})
    if gt is not None:
        files.append(str(M.write_tum(out / "ground_truth.tum", gt)))
    md = [f"## {name}", ""] + [f"**FAILED** {f}" for f in failures] + [""] * bool(failures) + [markdown_table(rows, f"{name}: {len(seq)} frames, ground-truth path "
                                           f"{gt.path_length_m() if gt is not None else float('nan'):.3f} m")]
    if comparisons:
        md += ["| compared | common frames | only in first / second | max position diff (mm) | "
               "median (mm) | max rotation diff (deg) |", "|---|---|---|---|---|---|"]
        for c in comparisons:
            if c.get("n_common"):
                md.append(f"| {c['a']} vs {c['b']} | {c['n_common']} | {c['only_a']} / {c['only_b']} | "
                          f"{c['max_pos_diff_mm']:.4f} | {c['median_pos_diff_mm']:.4f} | {c['max_rot_diff_deg']:.5f} |")
            else:
                md.append(f"| {c.get('a', '?')} vs {c.get('b', '?')} | 0 | - | - | - | - |")
        md.append("")
    notes = [f"- {r.label}: {n}" for r, s in rows for n in r.notes]
    why = list(dict.fromkeys(w for _, s in rows for w in (s or {}).get("why", [])))  # same for every run
    if notes or why:
        md += ["Notes:", ""] + notes + [f"- not computed: {w}" for w in why] + [""]
    if plots and gt is not None:
        est = {r.label: r.est for r in runs if r.est is not None}
        if est:
            files.append(str(P.plot_trajectories(out / "trajectory_top.png", gt, est, f"{name}: top view")))
        series = {r.label: per_frame_errors(r, gt) for r in runs if r.est is not None and r.n_inliers}
        if series:
            files.append(str(P.plot_error_vs_matches(out / "frame_error_vs_matches.png", series,
                                                     f"{name}: frame-to-frame error vs inliers")))
    if pairs is not None:
        from fpc_ros.eval import pairs as PR
        md.append(PR.markdown(pairs, f"{name}: pair protocol (relative pose vs inlier matches)"))
        doc["pairs"] = {"summary": pairs["summary"], "n_pairs": len(pairs["pairs"]),
                        "results": [dataclasses.asdict(r) for r in pairs["results"]]}
        if plots and pairs["results"]:
            files.append(str(P.plot_error_vs_matches(out / "pairs_error_vs_matches.png", PR.series(pairs),
                                                     f"{name}: pair protocol, error vs inlier matches")))
    md.append(extra_md)
    doc["files"] = files
    write_text_atomic(out / "results.md", "\n".join(md) + "\n")
    write_text_atomic(out / "results.json", json.dumps(_jsonable(doc), indent=1) + "\n")
    doc["markdown"] = "\n".join(md)
    if failures:  # the report is written, and the run is not counted a success (non-zero exit)
        raise FpcError(f"{'; '.join(failures)} (report: {out / 'results.md'})")
    return doc

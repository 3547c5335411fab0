"""Position NEES of the accumulated pose covariance (core/covariance.py) on KITTI and the generated sequences,
and where the end error comes from.

One run is captured once (pose, the core's frame covariance, keyframe flag, the right camera's offset
estimate and the inlier landmarks' depths per frame) and then scored offline, so the covariance models
can be compared on the same frames:

- NEES per frame e^T P^-1 e (e the position error against the ground truth, P the accumulated position
  covariance in the world): the share of frames inside the 95 % chi-square(3) band and the mean; with
  ``--gt-sigma`` also against a ground truth with its own stated error band (P + P_gt, ``gt_covariance``).
- The end error split exactly into what the rotation error does over the path and the rest
  (``decompose``): p_est - p_gt = sum_k (R_est,k - R_gt,k) t_gt,k + sum_k R_est,k (t_est,k - t_gt,k), the
  second split again into scale (along the step) and the rest.

    python -m fpc_ros.eval.nees --sequence kitti --frontends fpc_net,classical,sift,orb
    python -m fpc_ros.eval.nees --sequence car --seeds 3,4 --frontends fpc_net,classical
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fpc_ros.core.covariance import CovarianceConfig, DriftCovariance, frame_inputs, position_nees
from fpc_ros.core.fileio import write_text_atomic
from fpc_ros.core.geometry import rotation_angle, se3_inverse
from fpc_ros.errors import InputError, cli_main

#: chi-square with 3 degrees of freedom: the 2.5 % and 97.5 % quantiles (95 % two-sided band)
CHI2_3_LO, CHI2_3_HI = 0.2158, 9.3484
#: the generated sequences this command renders (fpc_ros.eval.sequence_drift.render)
GENERATED = ("car", "drone", "highway")
KITTI_ROOT = "../shared/data/kitti"


@dataclass
class Capture:
    """One run, per frame k of N: T_est (N, 4, 4) raw left camera in the odometry world (frame 0 = I),
    T_gt (N, 4, 4) the ground truth relative to its frame 0, frame_cov (N, 6, 6) the core's covariance
    (NaN without one), keyframe (N,) bool, has_estimate (N,) bool, right_cx (N, 3) offset applied /
    estimate / sigma (px), scale_per_px (N,) how much one pixel of right-camera offset scales this
    frame's motion (1/px, core.covariance.offset_scale_sensitivity), fb_px_m the rig's fx * baseline
    (px m), focal_px (fx, fy) of the rectified left camera, config_sha the settings it ran with
    (``config_sha``; --captures reuses a capture only with the same)."""

    name: str
    frontend: str
    T_est: np.ndarray
    T_gt: np.ndarray
    frame_cov: np.ndarray
    keyframe: np.ndarray
    has_estimate: np.ndarray
    right_cx: np.ndarray
    scale_per_px: np.ndarray
    fb_px_m: float
    focal_px: tuple
    config_sha: str = ""

    def save(self, path) -> Path:
        """Write the capture as an .npz (atomic)."""
        import io

        from fpc_ros.core.fileio import write_bytes_atomic
        buf = io.BytesIO()
        np.savez(buf, **{k: np.asarray(v) for k, v in dataclasses.asdict(self).items()})
        return write_bytes_atomic(path, buf.getvalue())

    @staticmethod
    def load(path) -> "Capture":
        """Read a capture written by save."""
        try:
            z = np.load(path, allow_pickle=False)
        except (OSError, ValueError) as e:
            raise InputError(f"{path}: not a NEES capture (.npz): {e}") from None
        names = [f.name for f in dataclasses.fields(Capture)]
        missing = [n for n in names if n not in z.files]
        if missing:
            raise InputError(f"{path}: NEES capture lacks {', '.join(missing)}")
        d = {n: z[n] for n in names}
        d["name"], d["frontend"], d["fb_px_m"] = str(d["name"]), str(d["frontend"]), float(d["fb_px_m"])
        d["focal_px"] = tuple(float(f) for f in d["focal_px"])
        d["config_sha"] = str(d["config_sha"])
        return Capture(**d)


def capture_run(name: str, calib, stamps, T_gt, frames, cfg, progress: bool = True) -> Capture:
    """Run StereoOdometry (config ``cfg``) over ``frames`` [(left, right)] and record what NEES needs."""
    from tqdm import tqdm

    from fpc_ros.core.odometry import StereoOdometry, TrackingStatus
    vo = StereoOdometry(calib, cfg)
    fb = float(vo.K[0, 0] * vo.baseline_m)
    R_rect = vo.calib.left.R
    T_gt = np.asarray(T_gt, np.float64)
    T_gt = se3_inverse(T_gt[0]) @ T_gt
    rows = {k: [] for k in ("T", "C", "kf", "ok", "cx", "sp")}
    for s, (lf, rf) in tqdm(zip(stamps, frames), total=len(stamps), disable=not progress, unit="frame",
                            desc=f"{name} {cfg.frontend}"):
        r = vo.step(int(s), lf, rf)
        extra = frame_inputs(r, vo.K, vo.baseline_m, R_rect)
        rows["T"].append(np.asarray(r.T_world_cam, np.float64))
        rows["C"].append(np.asarray(r.covariance, np.float64))
        rows["kf"].append(bool(r.is_keyframe))
        rows["ok"].append(r.status != TrackingStatus.LOST)
        rows["cx"].append(extra["right_cx"])
        rows["sp"].append(extra["scale_per_px"])
    return Capture(name, cfg.frontend, np.array(rows["T"]), T_gt[:len(rows["T"])], np.array(rows["C"]),
                   np.array(rows["kf"]), np.array(rows["ok"]), np.array(rows["cx"], np.float64),
                   np.array(rows["sp"], np.float64), fb, (float(vo.K[0, 0]), float(vo.K[1, 1])), config_sha(cfg))


def accumulate(cap: Capture, cov: CovarianceConfig | None = None) -> np.ndarray:
    """Accumulated pose covariance (N, 6, 6) of every frame (DriftCovariance over the captured run, given
    the offset and its scale sensitivity as the node gives them)."""
    dc = DriftCovariance(cov, cap.focal_px)
    out = []
    for k in range(len(cap.T_est)):
        S, _m = dc.update(cap.T_est[k], cap.frame_cov[k], bool(cap.keyframe[k]), bool(cap.has_estimate[k]),
                          right_cx=tuple(cap.right_cx[k]), scale_per_px=float(cap.scale_per_px[k]))
        out.append(S)
    return np.array(out)


def gt_covariance(T_gt: np.ndarray, pos_sigma_m: float, heading_sigma_rad: float,
                  tilt_sigma_rad: float) -> np.ndarray:
    """Position covariance (N, 3, 3), in the ground truth's frame 0, of a ground truth given as poses
    relative to its first one: each absolute position has an error of ``pos_sigma_m`` (so the relative
    one twice the variance), and the first pose's orientation an error of ``heading_sigma_rad`` about
    the vertical (camera y) and ``tilt_sigma_rad`` about the other two axes, which turns every later
    relative position about frame 0: cov = 2 s_p^2 I + [p]x D [p]x^T."""
    D = np.diag([tilt_sigma_rad ** 2, heading_sigma_rad ** 2, tilt_sigma_rad ** 2])
    out = []
    for T in T_gt:
        p = T[:3, 3]
        px = np.array([[0, -p[2], p[1]], [p[2], 0, -p[0]], [-p[1], p[0], 0]])
        out.append(2 * pos_sigma_m ** 2 * np.eye(3) + px @ D @ px.T)
    return np.array(out)


def nees_series(cap: Capture, S: np.ndarray, P_gt: np.ndarray | None = None) -> np.ndarray:
    """Position NEES of frames 1..N-1 (N-1,); with ``P_gt`` (N, 3, 3) against a ground truth with that
    error covariance (world frame)."""
    out = []
    for k in range(1, len(cap.T_est)):
        if P_gt is None:
            out.append(position_nees(cap.T_est[k], S[k], cap.T_gt[k][:3, 3]))
            continue
        R = cap.T_est[k][:3, :3]
        P = R @ S[k][:3, :3] @ R.T + P_gt[k]
        e = cap.T_est[k][:3, 3] - cap.T_gt[k][:3, 3]
        out.append(float(e @ np.linalg.solve(P, e)))
    return np.array(out)


def rotation_nees_series(cap: Capture, S: np.ndarray) -> np.ndarray:
    """Rotation NEES of frames 1..N-1 (N-1,): w^T S_rr^-1 w, w the rotation error log(R_gt^T R_est) in the
    camera (the right perturbation S is written for)."""
    out = []
    for k in range(1, len(cap.T_est)):
        w = _log(cap.T_gt[k][:3, :3].T @ cap.T_est[k][:3, :3])
        try:
            out.append(float(w @ np.linalg.solve(S[k][3:, 3:], w)))
        except np.linalg.LinAlgError:
            out.append(float("inf"))
    return np.array(out)


def summary(ne: np.ndarray) -> dict:
    """Share of frames inside the 95 % chi-square(3) band, mean and median NEES."""
    ne = np.asarray(ne, np.float64)
    return {"n": int(len(ne)), "inside": float(np.mean((ne > CHI2_3_LO) & (ne < CHI2_3_HI))),
            "mean": float(np.mean(ne)), "median": float(np.median(ne))}


def decompose(cap: Capture) -> dict:
    """The end position error (m, world = estimate's frame 0) split exactly into the part the rotation
    error makes of the true steps, sum (R_est,k - R_gt,k) t_gt,k, and the part of the steps themselves,
    sum R_est,k (t_est,k - t_gt,k), the latter again into scale (along each true step) and the rest;
    with the end rotation error (deg) and its axes in the camera frame (mrad)."""
    Te, Tg = cap.T_est, cap.T_gt
    rot, step, along = np.zeros(3), np.zeros(3), np.zeros(3)
    for k in range(len(Te) - 1):
        te = (se3_inverse(Te[k]) @ Te[k + 1])[:3, 3]
        tg = (se3_inverse(Tg[k]) @ Tg[k + 1])[:3, 3]
        Re, Rg = Te[k][:3, :3], Tg[k][:3, :3]
        rot += (Re - Rg) @ tg
        d = te - tg
        u = tg / max(np.linalg.norm(tg), 1e-12)
        step += Re @ d
        along += Re @ (u * (u @ d))
    err = Te[-1][:3, 3] - Tg[-1][:3, 3]
    dR = Tg[-1][:3, :3].T @ Te[-1][:3, :3]
    w = _log(dR)
    path = float(np.sum(np.linalg.norm(np.diff(Tg[:, :3, 3], axis=0), axis=1)))
    return {"path_m": path, "end_error_m": float(np.linalg.norm(err)), "end_error_xyz_m": err.tolist(),
            "rotation_part_m": float(np.linalg.norm(rot)), "rotation_part_xyz_m": rot.tolist(),
            "step_part_m": float(np.linalg.norm(step)), "scale_part_m": float(np.linalg.norm(along)),
            "step_rest_m": float(np.linalg.norm(step - along)),
            "end_rotation_deg": float(np.degrees(rotation_angle(dR))),
            "end_rotation_cam_mrad": (1e3 * w).tolist()}


def per_frame(cap: Capture, S: np.ndarray) -> list[dict]:
    """Per step k-1 -> k: the rotation (mrad, about the camera's x / y / z) of the estimate and of the
    ground truth, the step's direction in its own camera (mrad: heading atan(x / z), pitch atan(y / z))
    for both, and the frame's position NEES. A camera fixed to a car sees its steps in a nearly constant
    direction (the mount; a car's side slip is a few mrad at most on a gentle curve), so a drift of the
    ground truth's direction against its own camera is the ground truth's."""
    out = []
    for k in range(1, len(cap.T_est)):
        de, dg = se3_inverse(cap.T_est[k - 1]) @ cap.T_est[k], se3_inverse(cap.T_gt[k - 1]) @ cap.T_gt[k]
        row = {"frame": k, "nees": position_nees(cap.T_est[k], S[k], cap.T_gt[k][:3, 3])}
        for who, d in (("est", de), ("gt", dg)):
            t = d[:3, 3]
            row[f"rot_{who}_mrad"] = (1e3 * _log(d[:3, :3])).tolist()
            row[f"heading_{who}_mrad"] = 1e3 * float(np.arctan2(t[0], t[2]))
            row[f"pitch_{who}_mrad"] = 1e3 * float(np.arctan2(t[1], t[2]))
        out.append(row)
    return out


def _per_frame_table(name: str, rows: list[dict]) -> str:
    lines = [f"{name}: per step (mrad; rotation about camera x / y / z, step direction heading / pitch)", "",
             "| frame | rotation est | rotation GT | direction est | direction GT | NEES |", "|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['frame']} | " + " / ".join(f"{v:+.2f}" for v in r["rot_est_mrad"]) + " | "
                     + " / ".join(f"{v:+.2f}" for v in r["rot_gt_mrad"])
                     + f" | {r['heading_est_mrad']:+.1f} / {r['pitch_est_mrad']:+.1f} | "
                     f"{r['heading_gt_mrad']:+.1f} / {r['pitch_gt_mrad']:+.1f} | {r['nees']:.1f} |")
    return "\n".join(lines) + "\n"


def _log(R: np.ndarray) -> np.ndarray:
    """Rotation vector (3,) of a rotation matrix (3, 3)."""
    a = rotation_angle(R)
    v = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    return v * (0.5 if a < 1e-9 else a / (2 * np.sin(a)))


def from_frame(cap: Capture, k0: int) -> Capture:
    """The capture restarted at frame k0: both trajectories relative to their pose there (a diagnostic:
    the covariance then starts at zero at k0)."""
    if not 0 <= k0 < len(cap.T_est) - 1:
        raise InputError(f"--start-frame: {k0} is not in 0..{len(cap.T_est) - 2} (the run has {len(cap.T_est)} frames)")
    cut = {f.name: getattr(cap, f.name)[k0:] for f in dataclasses.fields(Capture)
           if isinstance(getattr(cap, f.name), np.ndarray)}
    cut["T_est"] = se3_inverse(cap.T_est[k0]) @ cap.T_est[k0:]
    cut["T_gt"] = se3_inverse(cap.T_gt[k0]) @ cap.T_gt[k0:]
    return dataclasses.replace(cap, **cut)


def score_capture(cap: Capture, cov: CovarianceConfig, gt_sigma: tuple[float, float] | None = None) -> dict:
    """NEES summary (against the ground truth; with ``gt_sigma`` (m, deg) also against it with that
    error band), the end error's decomposition and the end position sigma (m, camera x / y / z)."""
    S = accumulate(cap, cov)
    steps = per_frame(cap, S)
    out = {"run": cap.name, "frontend": cap.frontend, "nees": summary(nees_series(cap, S)),
           "rotation_nees": summary(rotation_nees_series(cap, S)),
           "mean_direction_mrad": {w: [float(np.mean([r[f"{a}_{w}_mrad"] for r in steps])) for a in ("heading", "pitch")]
                                   for w in ("est", "gt")},
           "per_frame": steps,
           "end_sigma_m": np.sqrt(np.diag(S[-1][:3, :3])).tolist(), "decomposition": decompose(cap),
           "right_cx_end_px": cap.right_cx[-1].tolist()}
    if gt_sigma is not None:
        a = np.radians(gt_sigma[1])
        out["nees_gt_band"] = summary(nees_series(cap, S, gt_covariance(cap.T_gt, gt_sigma[0], a, a)))
    return out


def config_sha(cfg) -> str:
    """First 16 hex digits of the sha256 of an OdometryConfig's settings (threads left out: speed only)."""
    import hashlib

    from fpc_ros.core.config import config_to_params
    params = {k: v for k, v in config_to_params(cfg).items() if k != "threads"}
    return hashlib.sha256(json.dumps(params, sort_keys=True, default=str).encode()).hexdigest()[:16]


def _stored(path: Path, sha: str) -> Capture | None:
    """The capture at ``path`` when it was made with the settings ``sha``, else None (with a note why)."""
    if not path.is_file():
        return None
    try:
        cap = Capture.load(path)
    except InputError as e:
        print(f"note: {e}; capturing again", file=sys.stderr)
        return None
    if cap.config_sha != sha:
        print(f"note: {path}: made with other settings ({cap.config_sha or 'unknown'}, now {sha}); capturing again",
              file=sys.stderr)
        return None
    return cap


def _captures(args) -> list[Capture]:
    """Capture (or reuse from --captures, when made with the same settings) every run the arguments name."""
    from fpc_ros.core.config import OdometryConfig
    from fpc_ros.eval.vo_eval import load_odometry_config
    caps, folder = [], Path(args.captures) if args.captures else None
    runs = [(args.sequence, seed) for seed in (args.seeds if args.sequence in GENERATED else [None])]
    for seq_name, seed in runs:
        name = f"{seq_name}{seed}" if seed is not None else "kitti06"
        cfgs = {fe: (load_odometry_config(args.config, fe)[0] if seq_name == "kitti" else
                     OdometryConfig(frontend=fe, threads=args.threads)) for fe in args.frontends}
        loaded = {fe: _stored(folder / f"{name}_{fe}.npz", config_sha(cfgs[fe])) if folder else None
                  for fe in args.frontends}
        todo = [fe for fe, cap in loaded.items() if cap is None]
        if todo:
            if seq_name == "kitti":
                from fpc_ros.datasets.kitti import read_kitti
                seq = read_kitti(args.kitti_root, "06")
                if seq.ground_truth is None:
                    raise InputError(f"{args.kitti_root}: KITTI 06 has no poses/06.txt (the NEES needs a ground truth)")
                calib, stamps, gt = seq.calib, seq.stamps_ns, seq.ground_truth.T_world_cam
                frames = [(lf, rf) for _s, lf, rf in seq.frames()]
            else:
                from fpc_ros.eval.sequence_drift import render
                calib, stamps, gt, frames = render(seq_name, "clean", seed)
            for fe in todo:
                loaded[fe] = capture_run(name, calib, stamps, gt, frames, cfgs[fe], progress=not args.quiet)
                if folder:
                    folder.mkdir(parents=True, exist_ok=True)
                    loaded[fe].save(folder / f"{name}_{fe}.npz")
        caps += [loaded[fe] for fe in args.frontends]
    return caps


def _table(rows: list[dict], with_band: bool) -> str:
    head = "| run | front end | inside 95 % band | mean NEES | median | end error (m) | of it rotation / steps (m) | end sigma x/y/z (m) |"
    lines = [head + (" inside, GT band | mean, GT band |" if with_band else ""),
             "|---|---|---|---|---|---|---|---|" + ("---|---|" if with_band else "")]
    for r in rows:
        n, d = r["nees"], r["decomposition"]
        line = (f"| {r['run']} | {r['frontend']} | {100 * n['inside']:.0f} % of {n['n']} | {n['mean']:.2f} | "
                f"{n['median']:.2f} | {d['end_error_m']:.3f} | {d['rotation_part_m']:.3f} / {d['step_part_m']:.3f} | "
                + " / ".join(f"{v:.3f}" for v in r["end_sigma_m"]) + " |")
        if with_band:
            b = r["nees_gt_band"]
            line += f" {100 * b['inside']:.0f} % | {b['mean']:.2f} |"
        lines.append(line)
    return "\n".join(lines) + "\n"


def _parse(argv):
    p = argparse.ArgumentParser(
        prog="python -m fpc_ros.eval.nees", description=__doc__.split("\n")[0],
        epilog="example: python -m fpc_ros.eval.nees --sequence kitti --frontends fpc_net,classical "
               "--gt-sigma 0.02,0.1 --out out/nees/kitti.json")
    p.add_argument("--sequence", default="kitti", help="kitti (KITTI 06 with --config) or a generated one: "
                   + ", ".join(GENERATED))
    p.add_argument("--seeds", default="3,4", help="renderer seeds of a generated sequence (comma list)")
    p.add_argument("--frontends", default="fpc_net,classical", help="comma list: fpc_net, classical, sift, orb")
    p.add_argument("--kitti-root", default=KITTI_ROOT, help="folder with sequences/06 and poses/06.txt")
    p.add_argument("--config", default="config/kitti.yaml", help="odometry config for KITTI")
    p.add_argument("--threads", type=int, default=2, help="threads of the generated runs (speed only)")
    p.add_argument("--principal-point-sigma-px", type=float, default=0.0,
                   help="covariance.principal_point_sigma_px (px): the calibration's principal-point sigma")
    p.add_argument("--no-offset-scale", action="store_true", help="leave out the offset's scale term (the model "
                   "before it)")
    p.add_argument("--gt-sigma", default=None, help="'METRES,DEGREES': also score against a ground truth with this "
                   "position and orientation error (KITTI's OXTS: 0.02,0.1)")
    p.add_argument("--start-frame", type=int, default=0, help="score from this frame on, both trajectories and the "
                   "covariance restarted there (a diagnostic)")
    p.add_argument("--captures", default=None, help="folder to keep captures in and reuse them from (NAME_FRONTEND.npz)")
    p.add_argument("--out", default=None, help="write the figures as JSON here")
    p.add_argument("--per-frame", action="store_true", help="also print each step's rotation and direction, "
                   "estimate and ground truth")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    args = p.parse_args(argv)
    if args.sequence != "kitti" and args.sequence not in GENERATED:
        raise InputError(f"--sequence: '{args.sequence}' is not kitti or one of {', '.join(GENERATED)}")
    try:
        args.seeds = [int(s) for s in args.seeds.split(",") if s.strip()]
    except ValueError:
        raise InputError(f"--seeds: '{args.seeds}' is not a comma list of integers") from None
    args.frontends = [f.strip() for f in args.frontends.split(",") if f.strip()]
    bad = [f for f in args.frontends if f not in ("fpc_net", "classical", "sift", "orb")]
    if bad or not args.frontends:
        raise InputError(f"--frontends: '{','.join(bad)}' is not among fpc_net, classical, sift, orb")
    if args.gt_sigma is not None:
        try:
            m, deg = (float(v) for v in args.gt_sigma.split(","))
        except ValueError:
            raise InputError(f"--gt-sigma: '{args.gt_sigma}' is not 'METRES,DEGREES'") from None
        if not (np.isfinite(m) and np.isfinite(deg) and m >= 0 and deg >= 0 and m + deg > 0):
            raise InputError(f"--gt-sigma: '{args.gt_sigma}': both must be finite, >= 0 and not both 0")
        args.gt_sigma = (m, deg)
    return args


@cli_main
def main(argv=None) -> int:
    args = _parse(argv)
    cov = CovarianceConfig(principal_point_sigma_px=args.principal_point_sigma_px,
                           offset_scale=not args.no_offset_scale)
    caps = _captures(args)
    rows = [score_capture(from_frame(c, args.start_frame) if args.start_frame else c, cov, args.gt_sigma)
            for c in caps]
    print(_table(rows, args.gt_sigma is not None), end="")
    for r in rows:
        m = r["mean_direction_mrad"]
        print(f"{r['run']} {r['frontend']}: mean step direction in the camera (heading / pitch, mrad): estimate "
              f"{m['est'][0]:+.2f} / {m['est'][1]:+.2f}, ground truth {m['gt'][0]:+.2f} / {m['gt'][1]:+.2f}; "
              f"end rotation error about camera x / y / z "
              + " / ".join(f"{v:+.2f}" for v in r["decomposition"]["end_rotation_cam_mrad"]) + " mrad; rotation NEES "
              f"inside {100 * r['rotation_nees']['inside']:.0f} %, median {r['rotation_nees']['median']:.1f}")
        if args.per_frame:
            print(_per_frame_table(f"{r['run']} {r['frontend']}", r["per_frame"]))
    if args.out:
        doc = {"command": "python -m fpc_ros.eval.nees " + " ".join(sys.argv[1:] if argv is None else argv),
               "covariance": dataclasses.asdict(cov), "runs": rows}
        write_text_atomic(args.out, json.dumps(doc, indent=1, default=float) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())

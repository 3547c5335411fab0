"""Drift of StereoOdometry on the generated 200-frame sequences, over several renderer seeds.

``trajectory_errors`` judges a whole trajectory (the translation error against the path travelled so
far at every frame, the scale error over all frames, RPE, ATE) beside the endpoint figures of
``drift``; ``judge`` checks SEQUENCE_BOUNDS. The acceptance test (test/core/test_odometry_sequences.py)
runs seed 3 only, and a single seed is one draw. This command repeats a case on more seeds, with any
configuration overrides, and prints one row per run and the mean. docs/vo.md quotes its tables.

    python -m fpc_ros.eval.sequence_drift --kind drone --seeds 3,4,5 --set input_scale=1.5
"""
from __future__ import annotations

import argparse
import json
import sys

import numpy as np
import yaml
from tqdm import tqdm

from fpc_ros.core.config import OdometryConfig, config_to_params, load_config, params_to_config
from fpc_ros.core.fileio import write_text_atomic
from fpc_ros.core.geometry import rotation_angle, se3_inverse
from fpc_ros.core.odometry import StereoOdometry, TrackingStatus
from fpc_ros.datasets import synthetic
from fpc_ros.errors import InputError, cli_main

N_FRAMES = 200
#: image sizes of the acceptance sequences: the car at half KITTI resolution, the drone at EuRoC's
#: the highway (far-field stereo at 20-30 m/s, issue 15) at the car's half resolution
SIZES = {"car": (620, 188), "drone": (752, 480), "highway": (620, 188)}
#: clean, and noise + brightness changes within 2 %, independent per camera
CASES = {
    "clean": dict(),
    "noisy": dict(noise_sigma=2.0, brightness_jitter=0.02, brightness_per_camera=True),
}


def render(kind: str, case: str, seed: int = 3, n_frames: int = N_FRAMES):
    """(calib, stamps_ns, gt T_world_cam (N, 4, 4), [(left, right)]) of one generated sequence."""
    if kind not in SIZES:
        raise InputError(f"kind: '{kind}' is not one of {sorted(SIZES)}")
    if case not in CASES:
        raise InputError(f"case: '{case}' is not one of {sorted(CASES)}")
    w, h = SIZES[kind]
    cfg = synthetic.SyntheticConfig(kind=kind, n_frames=n_frames, width=w, height=h, seed=seed, supersample=1,
                                    **CASES[case])
    seq = synthetic.render_sequence(cfg)
    return seq.calib, seq.stamps_ns, seq.ground_truth.T_world_cam, [(l, r) for _s, l, r in seq.frames()]


def _from_first(T: np.ndarray) -> np.ndarray:
    T = np.asarray(T, dtype=float)
    return se3_inverse(T[0]) @ T


def _path_so_far(g: np.ndarray) -> np.ndarray:
    """(N,) length of the ground-truth path from frame 0 to each frame, metres."""
    return np.concatenate(([0.0], np.cumsum(np.linalg.norm(np.diff(g[:, :3, 3], axis=0), axis=1))))


def ground_truth(kind: str, seed: int = 3, n_frames: int = N_FRAMES) -> np.ndarray:
    """The ground truth T_world_cam (N, 4, 4) of ``render(kind, ..., seed, n_frames)`` without rendering a frame
    (the path does not depend on the case)."""
    if kind not in SIZES:
        raise InputError(f"kind: '{kind}' is not one of {sorted(SIZES)}")
    w, h = SIZES[kind]
    cfg = synthetic.SyntheticConfig(kind=kind, n_frames=n_frames, width=w, height=h, seed=seed, supersample=1)
    return synthetic.render_sequence(cfg).ground_truth.T_world_cam


def drift(est: np.ndarray, gt: np.ndarray) -> tuple[float, float, float]:
    """Endpoint figures: (final translation error / path length, final rotation error deg / path m, path m).

    est, gt (N, 4, 4) T_world_cam, each taken from its own first pose. One pose says little about a
    trajectory (an estimate one frame late scores 0.5 % on 200 frames; one wrong everywhere but at the
    last frame scores 0): judge a run with ``trajectory_errors`` and ``violations``."""
    g, e = _from_first(gt), _from_first(est)
    err = se3_inverse(g[-1]) @ e[-1]
    path = float(_path_so_far(g)[-1])
    return (float(np.linalg.norm(err[:3, 3])) / path, float(np.degrees(rotation_angle(err[:3, :3]))) / path, path)


def scale_error(est: np.ndarray, gt: np.ndarray) -> float:
    """Scale error at the last frame: |estimated start-to-end distance / true one - 1| (fraction).

    est, gt (N, 4, 4) T_world_cam; a VO whose landmarks are triangulated too far (or too close)
    makes every step too long (or short) by the same factor, which this shows apart from heading."""
    d_est = np.linalg.norm(est[-1][:3, 3] - est[0][:3, 3])
    d_gt = np.linalg.norm(gt[-1][:3, 3] - gt[0][:3, 3])
    return float(abs(d_est / d_gt - 1.0))


#: frames judged by trajectory_errors' per-distance figures: those past this fraction of the whole path
#: (before it, a few centimetres of error divided by a few centimetres of path says nothing)
MIN_PATH_FRACTION = 0.1


def trajectory_errors(est: np.ndarray, gt: np.ndarray, min_path_fraction: float = MIN_PATH_FRACTION) -> dict:
    """Figures of a whole trajectory against the ground truth, both (N, 4, 4) T_world_cam from their first poses.

    Over every frame k whose ground-truth path so far, L_k, is at least ``min_path_fraction`` of the whole:
      trans_max_pct, trans_mean_pct   max / mean of |position error_k| / L_k, percent
      rot_max_deg_per_m               max of rotation error_k (deg) / L_k
      scale_max_pct, scale_mean_pct   max / mean of |d_est,k / d_gt,k - 1|, percent, d = distance from the
                                      first position, on frames with d_gt,k >= min_path_fraction * max d_gt
    and over all frames: rpe_trans_m, rpe_rot_deg (RMSE of the one-frame relative pose error), ate_m (RMSE
    position error from the first pose, no alignment); plus the endpoint figures of ``drift`` (trans_pct,
    rot_deg_per_m, path_m) and scale_pct (``scale_error``)."""
    e, g = _from_first(est), _from_first(gt)
    if e.shape != g.shape or len(g) < 2:
        raise InputError(f"trajectory_errors: estimate {e.shape} and ground truth {g.shape} must be the same "
                         f"(N >= 2, 4, 4)")
    L = _path_so_far(g)
    if not L[-1] > 0:
        raise InputError("trajectory_errors: the ground truth does not move (path length 0)")
    E = se3_inverse(g) @ e
    t_err = np.linalg.norm(E[:, :3, 3], axis=1)
    r_err = np.degrees([rotation_angle(R) for R in E[:, :3, :3]])
    k = L >= min_path_fraction * L[-1]
    k[0] = False
    d_gt = np.linalg.norm(g[:, :3, 3], axis=1)
    d_est = np.linalg.norm(e[:, :3, 3], axis=1)
    ks = d_gt >= min_path_fraction * d_gt.max()
    ks[0] = False
    sc = np.abs(d_est[ks] / d_gt[ks] - 1.0)
    S = se3_inverse(g[:-1]) @ g[1:]
    P = se3_inverse(e[:-1]) @ e[1:]
    R = se3_inverse(S) @ P
    t_frac, r_deg_m, path = drift(est, gt)
    return {"trans_max_pct": float(100 * np.max(t_err[k] / L[k])),
            "trans_mean_pct": float(100 * np.mean(t_err[k] / L[k])),
            "rot_max_deg_per_m": float(np.max(r_err[k] / L[k])),
            "scale_max_pct": float(100 * np.max(sc)), "scale_mean_pct": float(100 * np.mean(sc)),
            "rpe_trans_m": float(np.sqrt(np.mean(np.sum(R[:, :3, 3] ** 2, axis=1)))),
            "rpe_rot_deg": float(np.sqrt(np.mean(np.degrees([rotation_angle(r) for r in R[:, :3, :3]]) ** 2))),
            "ate_m": float(np.sqrt(np.mean(t_err ** 2))),
            "trans_pct": 100 * t_frac, "rot_deg_per_m": r_deg_m, "path_m": path,
            "scale_pct": 100 * scale_error(est, gt)}


#: the generated sequences' acceptance bounds (issue 5), judged on the whole trajectory: translation error
#: under 1 % of the path travelled so far at every frame past MIN_PATH_FRACTION of the path, the mean scale
#: error under 1 %, the endpoint rotation drift under 0.01 deg/m. Each trivial estimate of fpc_ros.eval.trivial
#: misses at least one (test/core/test_odometry_sequences.py shows it on every case).
SEQUENCE_BOUNDS = {"trans_max_pct": 1.0, "scale_mean_pct": 1.0, "rot_deg_per_m": 0.01}


def violations(figures: dict, bounds: dict) -> list[str]:
    """'name value >= bound' for every bound the figures miss (each bound is an exclusive maximum)."""
    return [f"{name} {figures[name]:.4g} >= {bound}" for name, bound in bounds.items()
            if not figures[name] < bound]


def judge(est: np.ndarray, gt: np.ndarray, bounds: dict = SEQUENCE_BOUNDS) -> tuple[dict, list[str]]:
    """(trajectory_errors(est, gt), the bounds it misses)."""
    fig = trajectory_errors(est, gt)
    return fig, violations(fig, bounds)


def run(calib, stamps, gt, frames, cfg: OdometryConfig) -> dict:
    """One StereoOdometry run -> drift figures, keyframes and frames not TRACKING."""
    vo = StereoOdometry(calib, cfg)
    res = [vo.step(int(s), l, r) for s, (l, r) in zip(stamps, frames)]
    est = np.array([r.T_world_cam for r in res])
    fig = trajectory_errors(est, gt)
    return {**{k: fig[k] for k in ("trans_pct", "rot_deg_per_m", "path_m", "scale_pct", "trans_max_pct",
                                   "scale_mean_pct", "rpe_trans_m", "rpe_rot_deg")},
            "keyframes": sum(r.is_keyframe for r in res),
            "not_tracking": sum(r.status != TrackingStatus.TRACKING for r in res[1:]),
            "inliers_mean": float(np.mean([r.n_inliers for r in res[1:]]))}


def apply_overrides(cfg: OdometryConfig, items: list[str]) -> OdometryConfig:
    """'input_scale=1.5', 'tracking.radius_px=10' (values parsed as YAML) -> a new OdometryConfig."""
    flat = config_to_params(cfg)
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or key not in flat:
            raise InputError(f"--set: '{item}' is not KEY=VALUE with KEY one of the dotted config names "
                             f"(e.g. input_scale, tracking.radius_px)")
        flat[key] = yaml.safe_load(text)
    return params_to_config(flat, "--set")


@cli_main
def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m fpc_ros.eval.sequence_drift",
        description="Endpoint drift of the VO on generated sequences over several renderer seeds.",
        epilog="example: python -m fpc_ros.eval.sequence_drift --kind drone --seeds 3,4,5 --set input_scale=1.5")
    ap.add_argument("--kind", default="drone",
                    help="car (KITTI-like), drone (EuRoC-like; default) or highway (far field, 20-30 m/s)")
    ap.add_argument("--cases", default="clean,noisy", help="comma list of clean, noisy (default both)")
    ap.add_argument("--seeds", default="3,4,5", help="renderer seeds (default 3,4,5; the test uses 3)")
    ap.add_argument("--frames", type=int, default=N_FRAMES, help=f"frames per sequence (default {N_FRAMES})")
    ap.add_argument("--config", help="fpc_vo.yaml-style file (default: the defaults)")
    ap.add_argument("--frontend", help="override the config's front end (fpc_net, classical, sift, orb)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="config override by dotted name, repeatable (e.g. input_scale=1.5)")
    ap.add_argument("--threads", type=int, default=1, help="onnxruntime / OpenCV threads (default 1)")
    ap.add_argument("--json", help="also write the rows to this JSON file")
    args = ap.parse_args(argv)
    cfg = load_config(args.config) if args.config else OdometryConfig()
    items = list(args.set) + [f"threads={args.threads}"]
    if args.frontend:
        items.append(f"frontend={args.frontend}")
    cfg = apply_overrides(cfg, items)
    try:
        seeds = [int(s) for s in args.seeds.split(",")]
    except ValueError:
        raise InputError(f"--seeds: expected a comma list of integers, got '{args.seeds}'") from None
    cases = args.cases.split(",")
    if args.frames < 2:
        raise InputError(f"--frames: must be >= 2, got {args.frames}")
    if args.kind not in SIZES:
        raise InputError(f"kind: '{args.kind}' is not one of {sorted(SIZES)}")
    bad = [c for c in cases if c not in CASES]
    if bad:
        raise InputError(f"case: '{bad[0]}' is not one of {sorted(CASES)}")
    rows = []
    for seed in tqdm(seeds, desc="seeds"):
        for case in cases:
            r = run(*render(args.kind, case, seed, args.frames), cfg)
            rows.append({"kind": args.kind, "case": case, "seed": seed, **r})
            tqdm.write(f"{args.kind} {case} seed {seed}: translation {r['trans_pct']:.3f} % (max over the run "
                       f"{r['trans_max_pct']:.3f} %), rotation "
                       f"{r['rot_deg_per_m']:.4f} deg/m, scale {r['scale_pct']:.3f} % (mean over the run "
                       f"{r['scale_mean_pct']:.3f} %), keyframes {r['keyframes']}, "
                       f"not tracking {r['not_tracking']}")
    rot = [r["rot_deg_per_m"] for r in rows]
    print(f"{cfg.frontend} {' '.join(args.set) or '(defaults)'}: rotation drift mean {np.mean(rot):.4f} deg/m, "
          f"max {max(rot):.4f}, {sum(v < 0.01 for v in rot)}/{len(rot)} below 0.01; translation mean "
          f"{np.mean([r['trans_pct'] for r in rows]):.3f} %, max {max(r['trans_pct'] for r in rows):.3f} %; "
          f"scale error "
          f"mean {np.mean([r['scale_pct'] for r in rows]):.3f} %, max {max(r['scale_pct'] for r in rows):.3f} %")
    if args.json:
        write_text_atomic(args.json, json.dumps({"config_overrides": args.set, "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Stereo disparity error against the renderer's exact depth, as a function of disparity.

Generated car frames (rectified pinhole pair, exact z-depth per pixel centre) are matched by
each stereo mode of fpc_ros.core.stereo; the error of a match is its disparity minus the true
disparity fx * b / z at the left point. Only points whose true disparity over the matching patch
is a plane (no depth edge, residual < ``plane_tol_px``) and that are visible in the right image
(right depth agrees within 1 %) count, so the figures measure the matcher, not occlusions.

    python -m fpc_ros.eval.disparity_bias --set stereo.subpixel=lk
"""
from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass

import numpy as np

from fpc_ros.core.config import OdometryConfig
from fpc_ros.core.fileio import write_text_atomic
from fpc_ros.core.frontends import make_frontend
from fpc_ros.core.stereo import match_descriptors, match_epipolar, match_keypoints
from fpc_ros.datasets import synthetic
from fpc_ros.errors import InputError, cli_main

#: disparity bins (px): lower edges, the last edge closes the range
BINS = (1, 2, 3, 4, 5, 6, 7, 8, 10, 15, 20, 30, 40)
#: sizes measured: half KITTI resolution reaches 2-20 px inside the car world's 100 m, full 4-40 px
SIZES = ((620, 188), (1241, 376))
#: errors this large are mismatches (another texture element), not sub-pixel error
OUTLIER_PX = 1.0


@dataclass
class Errors:
    """True disparity (N,) px, signed error (N,) px of the matches that passed the checks."""

    true_px: np.ndarray
    err_px: np.ndarray


def true_disparity(depth: np.ndarray, fb: float, xy: np.ndarray, r: int, plane_tol_px: float = 0.05):
    """Exact disparity at sub-pixel xy (N, 2) from a z-depth map, with a mask of usable points.

    The disparity fx b / z over the (2r+1)^2 patch around the nearest pixel is fitted by a plane;
    points with a residual above plane_tol_px (a depth edge) or sky are masked out. Returns
    (disparity (N,) px at xy, ok (N,) bool).
    """
    h, w = depth.shape
    xi, yi = np.rint(xy[:, 0]).astype(int), np.rint(xy[:, 1]).astype(int)
    ok = (xi >= r) & (xi < w - r) & (yi >= r) & (yi < h - r)
    xi, yi = np.clip(xi, r, w - r - 1), np.clip(yi, r, h - r - 1)
    o = np.arange(-r, r + 1)
    with np.errstate(divide="ignore"):
        disp = fb / depth.astype(np.float64)
    patch = disp[(yi[:, None] + o)[:, :, None], (xi[:, None] + o)[:, None, :]].reshape(len(xi), -1)
    gy, gx = np.meshgrid(o, o, indexing="ij")
    A = np.stack([np.ones(gx.size), gx.ravel(), gy.ravel()], axis=1)
    finite = np.all(np.isfinite(patch), axis=1)
    patch = np.where(np.isfinite(patch), patch, 0.0)
    coef = patch @ np.linalg.pinv(A).T  # (N, 3)
    resid = np.abs(patch - coef @ A.T).max(axis=1)
    ok &= finite & (resid < plane_tol_px)
    d = coef[:, 0] + coef[:, 1] * (xy[:, 0] - xi) + coef[:, 2] * (xy[:, 1] - yi)
    return d, ok


def _visible_right(depth_right: np.ndarray, depth_left_z: np.ndarray, xy: np.ndarray, d: np.ndarray) -> np.ndarray:
    h, w = depth_right.shape
    xr = np.rint(xy[:, 0] - d).astype(int)
    yr = np.rint(xy[:, 1]).astype(int)
    inside = (xr >= 0) & (xr < w) & (yr >= 0) & (yr < h)
    zr = depth_right[np.clip(yr, 0, h - 1), np.clip(xr, 0, w - 1)]
    with np.errstate(invalid="ignore"):  # sky: inf - inf
        return inside & np.isfinite(zr) & (np.abs(zr - depth_left_z) < 0.01 * depth_left_z)


def measure(mode: str, cfg: OdometryConfig, size=(620, 188), seeds=(0, 1, 2), frames=(0, 10, 20, 30),
            noise_sigma: float = 0.0) -> Errors:
    """Disparity errors of one stereo mode ('epipolar', 'keypoints' or 'descriptors': the front end's
    own matcher, cfg.frontend sift/orb) on generated car frames."""
    if mode not in ("epipolar", "keypoints", "descriptors"):
        raise InputError(f"mode: '{mode}' is not one of epipolar, keypoints, descriptors")
    fe = make_frontend(cfg)
    if (mode == "descriptors") != fe.uses_descriptors:
        raise InputError(f"mode '{mode}' does not go with frontend '{cfg.frontend}'")
    w, h = size
    true_all, err_all = [], []
    for seed in seeds:
        scfg = synthetic.SyntheticConfig(kind="car", n_frames=max(frames) + 1, width=w, height=h, seed=seed,
                                         supersample=1, noise_sigma=noise_sigma)
        r = synthetic.SyntheticRenderer(scfg)
        K, b = r.calib.K_rect, r.calib.baseline_m
        fb = K[0, 0] * b
        for i in frames:
            f = r.render(i)
            lf = fe(f.left)
            if mode == "epipolar":
                m = match_epipolar(f.left, f.right, lf.xy, K, b, cfg.stereo)
                xy_eval = np.rint(lf.xy[m.index]).astype(np.float64)  # the disparity is the integer pixel's
            else:
                rf = fe(f.right)
                if mode == "keypoints":
                    m = match_keypoints(f.left, f.right, lf.xy, rf.xy, K, b, cfg.stereo)
                else:
                    m = match_descriptors(lf.xy, lf.desc, rf.xy, rf.desc, fe.norm, K, b, cfg.stereo,
                                          left=f.left, right=f.right)
                xy_eval = lf.xy[m.index].astype(np.float64)
            d_true, ok = true_disparity(f.depth_left, fb, xy_eval, cfg.stereo.patch_radius_px)
            zi = f.depth_left[np.clip(np.rint(xy_eval[:, 1]).astype(int), 0, h - 1),
                              np.clip(np.rint(xy_eval[:, 0]).astype(int), 0, w - 1)]
            ok &= _visible_right(f.depth_right, zi, xy_eval, d_true)
            true_all.append(d_true[ok])
            err_all.append(m.disparity_px[ok] - d_true[ok])
    return Errors(np.concatenate(true_all), np.concatenate(err_all))


def table(e: Errors, bins=BINS) -> list[dict]:
    """Rows per disparity bin: lo, hi, n, mean, median (px) of all matches; outlier_pct (|error| >=
    OUTLIER_PX, mismatches); mean_in, rms_in (px) of the others; and the locking measure
    'lock' = mean of the error along the direction of the nearest integer disparity: > 0 when
    estimates lean towards integers (pixel locking), whatever the mean."""
    rows = []
    frac = e.true_px - np.floor(e.true_px)
    toward = np.where(frac < 0.5, -1.0, 1.0)  # direction of the nearest integer
    for lo, hi in zip(bins[:-1], bins[1:]):
        s = (e.true_px >= lo) & (e.true_px < hi)
        n = int(s.sum())
        if n == 0:
            rows.append(dict(lo=lo, hi=hi, n=0, mean=np.nan, median=np.nan, outlier_pct=np.nan, mean_in=np.nan,
                             rms_in=np.nan, lock=np.nan))
            continue
        x = e.err_px[s]
        good = np.abs(x) < OUTLIER_PX
        xg = x[good]
        rows.append(dict(lo=lo, hi=hi, n=n, mean=float(x.mean()), median=float(np.median(x)),
                         outlier_pct=100.0 * float(1 - good.mean()),
                         mean_in=float(xg.mean()) if len(xg) else np.nan,
                         rms_in=float(np.sqrt(np.mean(xg * xg))) if len(xg) else np.nan,
                         lock=float(np.mean(xg * toward[s][good])) if len(xg) else np.nan))
    return rows


def summary(e: Errors, lo: float = 2.0, hi: float = 10.0) -> dict:
    s = (e.true_px >= lo) & (e.true_px < hi)
    x = e.err_px[s]
    xg = x[np.abs(x) < OUTLIER_PX]
    return dict(n=int(s.sum()), mean=float(x.mean()) if len(x) else np.nan,
                outlier_pct=100.0 * (1 - len(xg) / max(len(x), 1)),
                mean_in=float(xg.mean()) if len(xg) else np.nan,
                rms_in=float(np.sqrt(np.mean(xg * xg))) if len(xg) else np.nan)


@cli_main
def main(argv: list[str] | None = None) -> int:
    from fpc_ros.eval.sequence_drift import apply_overrides

    ap = argparse.ArgumentParser(
        prog="python -m fpc_ros.eval.disparity_bias",
        description="Disparity error vs the renderer's exact depth, per disparity bin (generated car frames).",
        epilog="example: python -m fpc_ros.eval.disparity_bias --frontend classical --mode epipolar "
               "--set stereo.subpixel=parabola")
    ap.add_argument("--frontend", default="classical", help="fpc_net, classical (default), sift, orb")
    ap.add_argument("--mode", default="epipolar", help="epipolar (default), keypoints, descriptors")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="config override")
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--noise", type=float, default=0.0, help="Gaussian noise sigma, grey levels")
    ap.add_argument("--json", help="also write the rows to this JSON file")
    a = ap.parse_args(argv)
    cfg = apply_overrides(OdometryConfig(), [f"frontend={a.frontend}", "threads=1", *a.set])
    seeds = tuple(int(s) for s in a.seeds.split(","))
    parts = [measure(a.mode, cfg, size, seeds, noise_sigma=a.noise) for size in SIZES]
    e = Errors(np.concatenate([p.true_px for p in parts]), np.concatenate([p.err_px for p in parts]))
    rows = table(e)
    print(f"{a.frontend} {a.mode} {' '.join(a.set)} noise {a.noise}: disparity error (px) vs exact depth")
    print(f"| disparity px | n | mean | median | outliers % | mean, abs < {OUTLIER_PX} | rms, abs < {OUTLIER_PX} "
          "| towards integer |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['lo']}-{r['hi']} | {r['n']} | {r['mean']:+.3f} | {r['median']:+.3f} | {r['outlier_pct']:.1f} | "
              f"{r['mean_in']:+.3f} | {r['rms_in']:.3f} | {r['lock']:+.3f} |")
    s = summary(e)
    print(f"2-10 px: n {s['n']}, mean {s['mean']:+.4f}, outliers {s['outlier_pct']:.1f} %, mean of the others "
          f"{s['mean_in']:+.4f}, rms {s['rms_in']:.4f}")
    if a.json:
        write_text_atomic(a.json, json.dumps({"frontend": a.frontend, "mode": a.mode, "set": a.set,
                                              "rows": rows, "summary_2_10": s}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())

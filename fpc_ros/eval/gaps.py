"""Gaps in generated sequences, and how the odometry comes back after them (relocalisation, issue 28).

A gap is made by post-processing a rendered sequence (fpc_ros.eval.sequence_drift.render), never by
rendering anew, so the run without the gap is the same images:

    black_0.5s / black_2s  both cameras black for 0.5 s / 2 s
    blur                   a burst of 5 frames of heavy horizontal motion blur (a 41 px line kernel)
    drop10                 10 frames dropped (images, stamps and ground truth) during the sharpest turn
    covered                the left camera covered (a dark, blurred, noisy hand) for 1 s while moving

``run_case`` runs one (scene, front end, seed, gap) with and without the gap and reports: how many
frames after the images' return TRACKING came back, whether in the same odometry frame (relocalised,
not re-initialised), the ATE of both runs, and the largest Mahalanobis distance of a published position
from the ground truth after the return, under the accumulated covariance (core/covariance.py).

    python -m fpc_ros.eval.gaps --kinds car --frontends classical --seeds 3 --gaps black_0.5s,drop10
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import cv2
import numpy as np

from fpc_ros.core.config import OdometryConfig
from fpc_ros.core.covariance import CovarianceConfig, DriftCovariance, position_nees
from fpc_ros.core.fileio import write_text_atomic
from fpc_ros.core.geometry import Trajectory, se3_inverse
from fpc_ros.core.odometry import StereoOdometry, TrackingStatus
from fpc_ros.errors import InputError, cli_main

#: where a gap starts, as a fraction of the sequence (drop10: the sharpest turn in the middle half)
GAP_AT = 0.4
BLUR_FRAMES, BLUR_PX = 5, 41
COVER_S = 1.0
DROP_FRAMES = 10
GAPS = ("black_0.5s", "black_2s", "blur", "drop10", "covered")
#: the acceptance (issue 28): TRACKING again within this many frames of the images' return ...
RETURN_FRAMES = 3
#: ... the whole run's ATE at most this times the run without the gap, positions within this many sigma
ATE_RATIO = 1.5
MAX_SIGMA = 3.0
#: a relocalised position further than this from the run without the gap (same frame) is counted as wrong
WRONG_JUMP_M = 1.0


def _turn_index(gt: np.ndarray) -> int:
    """Index (in the middle half) of the frame whose yaw change to the next frame is largest."""
    n = len(gt)
    lo, hi = n // 4, (3 * n) // 4
    rates = []
    for k in range(lo, hi):
        d = se3_inverse(gt[k]) @ gt[k + 1]
        rates.append(abs(float(cv2.Rodrigues(np.ascontiguousarray(d[:3, :3]))[0][1, 0])))
    return lo + int(np.argmax(rates))


def make_gap(gap: str, stamps: np.ndarray, gt: np.ndarray, frames: list, seed: int = 0):
    """(stamps (M,), gt (M, 4, 4), frames [(left, right)], return index, gap indices) with ``gap`` applied.

    The return index is the first frame of the result whose images are whole again."""
    if gap not in GAPS:
        raise InputError(f"gap: '{gap}' is not one of {list(GAPS)}")
    n = len(frames)
    dt_s = float(np.median(np.diff(stamps))) * 1e-9
    frames = list(frames)
    if gap == "drop10":
        k = _turn_index(gt) - DROP_FRAMES // 2
        keep = np.r_[0:k, k + DROP_FRAMES:n]
        return (np.asarray(stamps)[keep], np.asarray(gt)[keep], [frames[i] for i in keep], k, [])
    g0 = int(GAP_AT * n)
    length = {"blur": BLUR_FRAMES, "covered": int(round(COVER_S / dt_s))}.get(gap)
    if length is None:
        length = int(round(float(gap[len("black_"):-1]) / dt_s))
    idx = list(range(g0, g0 + length))
    if idx[-1] >= n - RETURN_FRAMES:
        raise InputError(f"gap '{gap}': {n} frames are too few for a gap at frame {g0} of {len(idx)} frames")
    if gap.startswith("black_"):
        for i in idx:
            z = np.zeros_like(frames[i][0])
            frames[i] = (z, z.copy())
    elif gap == "blur":
        kernel = np.full((1, BLUR_PX), 1.0 / BLUR_PX, np.float32)
        for i in idx:
            frames[i] = tuple(cv2.filter2D(im, -1, kernel, borderType=cv2.BORDER_REFLECT) for im in frames[i])
    else:  # covered: a hand over the left lens (dark, blurred noise), the right camera sees on
        rng = np.random.default_rng(seed)
        for i in idx:
            h, w = frames[i][0].shape
            hand = cv2.GaussianBlur(rng.normal(18, 6, (h, w)).astype(np.float32), (0, 0), 3)
            frames[i] = (np.clip(hand, 0, 255).astype(np.uint8), frames[i][1])
    return np.asarray(stamps), np.asarray(gt), frames, idx[-1] + 1, idx


def _run(calib, stamps, frames, cfg: OdometryConfig) -> list:
    vo = StereoOdometry(calib, cfg)
    return [vo.step(int(s), left, right) for s, (left, right) in zip(stamps, frames)]


def _ate(res: list, stamps, gt) -> float:
    """ATE (m, SE3-aligned RMSE) of results ``res`` against ground truth gt (N, 4, 4) (the run's first frame
    is the origin of both)."""
    from fpc_ros.eval.metrics import ate  # eval.metrics imports datasets: import late, only when measuring
    est = Trajectory(np.asarray(stamps, np.int64), np.array([r.T_world_cam for r in res]))
    g = Trajectory(np.asarray(stamps, np.int64), np.asarray(gt))
    return float(ate(est, g)["rmse_m"])


def _max_sigma(res: list, gt: np.ndarray, start: int, bundle: bool) -> float:
    """Largest sqrt(position NEES) from ``start`` on (TRACKING frames), the covariance accumulated over the run."""
    dc = DriftCovariance(CovarianceConfig.for_bundle(bundle))
    g = np.asarray(gt)
    worst = 0.0
    for k, r in enumerate(res):
        S, _m = dc.update(r.T_world_cam, r.covariance, r.is_keyframe, r.status == TrackingStatus.TRACKING,
                          relocalised=bool(r.relocalised))
        if k >= start and k > 0 and r.status == TrackingStatus.TRACKING:
            worst = max(worst, float(np.sqrt(max(position_nees(r.T_world_cam, S, g[k, :3, 3]), 0.0))))
    return worst


def score(res: list, ret: int) -> dict:
    """What a run with a gap did around the images' return at index ``ret``."""
    back = next((k - ret for k in range(ret, len(res)) if res[k].status == TrackingStatus.TRACKING), None)
    after = res[ret - 1:]
    reinit = [r for r in after if r.status == TrackingStatus.INITIALIZING or r.n_relocalise_given_up
              or "re-initialised" in r.reason]
    return {"frames_to_tracking": back, "relocalised": int(res[-1].n_relocalised),
            "given_up": int(res[-1].n_relocalise_given_up), "same_frame": not reinit,
            "lost_frames": int(sum(r.status == TrackingStatus.LOST for r in res))}


def config(frontend: str, overrides=()) -> OdometryConfig:
    """The odometry's defaults with ``frontend`` and the dotted KEY=VALUE ``overrides`` (``--set``)."""
    cfg = OdometryConfig(frontend=frontend)
    if not overrides:
        return cfg
    from fpc_ros.eval.sequence_drift import apply_overrides  # imports the renderer: late, only when asked
    return apply_overrides(cfg, list(overrides))


def run_case(seq, gap: str, frontend: str, baseline: dict | None = None, seed: int = 0, overrides=()) -> dict:
    """One gap on one rendered sequence ``seq`` = (calib, stamps, gt, frames): figures and pass/fail, the
    odometry configured by config(frontend, overrides)."""
    calib, stamps, gt, frames = seq
    gt = se3_inverse(gt[0]) @ np.asarray(gt)
    cfg = config(frontend, overrides)
    if baseline is None:
        res0 = _run(calib, stamps, frames, cfg)
        baseline = {"res": res0}
    res0 = baseline["res"]
    s2, g2, f2, ret, _idx = make_gap(gap, stamps, gt, frames, seed)
    t = time.perf_counter()
    res = _run(calib, s2, f2, cfg)
    wall = time.perf_counter() - t
    keep = np.isin(np.asarray(stamps), s2)
    res0_kept = [r for r, k in zip(res0, keep) if k]
    # the poses published as TRACKING (a LOST frame's pose is the motion model's extrapolation)
    tracked = np.array([r.status == TrackingStatus.TRACKING for r in res])
    tracked[0] = True
    out = score(res, ret)
    # how far each relocalised pose lies from the run without the gap at the same frame: a wrong relocalisation
    # is metres (so is one against a map re-initialised at a coasting pose after a give-up: it carries that error)
    rel = [np.linalg.norm(r.T_world_cam[:3, 3] - r0.T_world_cam[:3, 3]) for r, r0 in zip(res, res0_kept)
           if r.relocalised]
    out["reloc_jump_m"] = float(max(rel)) if rel else 0.0
    out.update(gap=gap, frontend=frontend, return_index=int(ret), frames=len(res),
               ate_m=_ate(res, s2, g2), ate_nogap_m=_ate(res0_kept, s2, g2),
               ate_tracked_m=_ate([r for r, t in zip(res, tracked) if t], s2[tracked], g2[tracked]),
               ate_nogap_tracked_m=_ate([r for r, t in zip(res0_kept, tracked) if t], s2[tracked], g2[tracked]),
               max_sigma_after=_max_sigma(res, g2, ret, cfg.bundle.enabled),
               # the same figure of the run without the gap from the same image on: how often the covariance
               # alone, with no gap, leaves a position past MAX_SIGMA
               max_sigma_nogap=_max_sigma(res0, gt, int(np.searchsorted(np.asarray(stamps), s2[ret])),
                                          cfg.bundle.enabled),
               lost_ms_mean=float(np.mean([r.timings_ms["total"] for r in res if r.status == TrackingStatus.LOST]))
               if out["lost_frames"] else 0.0, wall_s=wall)
    out["ate_ratio_all"] = out["ate_m"] / max(out["ate_nogap_m"], 1e-9)
    out["ate_ratio"] = out["ate_tracked_m"] / max(out["ate_nogap_tracked_m"], 1e-9)
    out["back_in_time"] = out["frames_to_tracking"] is not None and out["frames_to_tracking"] < RETURN_FRAMES \
        and out["same_frame"]
    out["ok"] = bool(out["back_in_time"] and out["ate_ratio"] <= ATE_RATIO and out["max_sigma_after"] <= MAX_SIGMA)
    return out


def run_grid(kinds, frontends, seeds, gaps, n_frames: int, progress=None, overrides=()) -> list[dict]:
    """Every (scene, seed, front end, gap): rendered once per (scene, seed), one run without gaps per front end."""
    from fpc_ros.eval.sequence_drift import render  # renders with fpc_ros.datasets.synthetic
    rows = []
    for kind in kinds:
        for seed in seeds:
            seq = render(kind, "clean", seed=seed, n_frames=n_frames)
            for fe in frontends:
                base = {"res": _run(seq[0], seq[1], seq[3], config(fe, overrides))}
                for gap in gaps:
                    row = run_case(seq, gap, fe, base, seed, overrides)
                    row.update(kind=kind, seed=seed)
                    rows.append(row)
                    if progress:
                        progress(row)
    return rows


def _line(r: dict) -> str:
    back = "-" if r["frames_to_tracking"] is None else str(r["frames_to_tracking"] + 1)
    return (f"{r['kind']:8s} {r['seed']:4d} {r['frontend']:10s} {r['gap']:11s} {back:>5s} {str(r['same_frame']):>6s} "
            f"{r['relocalised']:3d} {r['ate_m']:7.3f} {r['ate_nogap_m']:7.3f} {r['ate_ratio_all']:6.2f} "
            f"{r['ate_tracked_m']:7.3f} {r['ate_nogap_tracked_m']:7.3f} {r['ate_ratio']:6.2f} "
            f"{r['max_sigma_after']:6.2f} {r['max_sigma_nogap']:6.2f} {r['lost_ms_mean']:7.1f} {r['reloc_jump_m']:6.2f} "
            f"{'ok' if r['ok'] else 'MISS'}")


HEADER = ("scene    seed frontend   gap         back   same rel   ate_m nogap_m  ratio ate_trk nogap_t  ratio  sigma sig_ng "
          "lost_ms  jump result\n"
          "(back: the frame after the images' return that is TRACKING again, 1 = the first; same: in the same "
          "odometry frame; rel: relocalisations; ate_m / nogap_m: ATE (SE3-aligned RMSE, m) of all frames with / "
          "without the gap; ate_trk / nogap_t: of the frames TRACKING with the gap (the acceptance's ratio); "
          "sigma: the largest Mahalanobis distance of a position after the return; sig_ng: the same of the run without "
          "the gap from the same image on; lost_ms: mean step while LOST; "
          "jump: the largest distance (m) of a relocalised position from the run without the gap at that frame)")


def summary(rows: list[dict]) -> str:
    n = len(rows)
    back = sum(r["back_in_time"] for r in rows)
    return (f"{back}/{n} TRACKING again within {RETURN_FRAMES} frames in the same frame "
            f"({100 * back / max(n, 1):.0f} %); ATE ratio <= {ATE_RATIO}: {sum(r['ate_ratio'] <= ATE_RATIO for r in rows)}"
            f"/{n}; max sigma after <= {MAX_SIGMA}: {sum(r['max_sigma_after'] <= MAX_SIGMA for r in rows)}/{n} "
            f"(without the gap, over the same frames: {sum(r['max_sigma_nogap'] <= MAX_SIGMA for r in rows)}"
            f"/{n}); "
            f"all three: {sum(r['ok'] for r in rows)}/{n}; relocalised > {WRONG_JUMP_M} m from the run without "
            f"the gap: {sum(r.get('reloc_jump_m', 0.0) > WRONG_JUMP_M for r in rows)}/{n}")


def _list(text: str, name: str, allowed=None, cast=str) -> list:
    items = [t.strip() for t in text.split(",") if t.strip()]
    if not items:
        raise InputError(f"--{name}: empty")
    try:
        items = [cast(t) for t in items]
    except ValueError:
        raise InputError(f"--{name}: '{text}' is not a comma-separated list of {cast.__name__}") from None
    if allowed is not None:
        bad = [t for t in items if t not in allowed]
        if bad:
            raise InputError(f"--{name}: {bad} not in {list(allowed)}")
    return items


@cli_main
def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m fpc_ros.eval.gaps", description=__doc__.split("\n\n")[0],
                                epilog="example: python -m fpc_ros.eval.gaps --kinds car --frontends classical "
                                       "--seeds 3 --gaps black_0.5s")
    p.add_argument("--kinds", default="car,drone,highway")
    p.add_argument("--frontends", default="fpc_net,classical")
    p.add_argument("--seeds", default="3,4,5")
    p.add_argument("--gaps", default=",".join(GAPS))
    p.add_argument("--frames", type=int, default=120, help="frames rendered per sequence (default 120)")
    p.add_argument("--json", default="", help="write the rows to this JSON file")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="config override for every run, with and without the gap (e.g. "
                        "relocalise.patch_max_lost_s=1.5); repeatable")
    a = p.parse_args(argv)
    from fpc_ros.eval.sequence_drift import SIZES
    kinds = _list(a.kinds, "kinds", SIZES)
    frontends = _list(a.frontends, "frontends", ("fpc_net", "classical", "sift", "orb"))
    seeds = _list(a.seeds, "seeds", cast=int)
    gaps = _list(a.gaps, "gaps", GAPS)
    for fe in frontends:
        config(fe, a.set)  # a bad --set is refused before any render
    if not 40 <= a.frames <= 2000:
        raise InputError(f"--frames: must be in [40, 2000], got {a.frames}")
    if a.json:
        out = Path(a.json)
        if out.is_dir() or not out.parent.is_dir():
            raise InputError(f"--json: '{a.json}' must be a file in an existing folder")
    print(HEADER, flush=True)
    rows = run_grid(kinds, frontends, seeds, gaps, a.frames, progress=lambda r: print(_line(r), flush=True),
                    overrides=a.set)
    print(summary(rows))
    if a.json:
        write_text_atomic(a.json, json.dumps(rows, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())

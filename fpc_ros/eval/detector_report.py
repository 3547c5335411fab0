"""fpc_bench_detectors' summaries, Markdown tables (the paper's Tables 1 and 2 shape) and figure."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from fpc_ros.core.fileio import write_bytes_atomic
from fpc_ros.eval.hpatches import HomographyPair

SPLITS = ("i", "v", "all")
BEGIN = "<!-- fpc_bench_detectors:begin (generated; do not edit by hand) -->"
END = "<!-- fpc_bench_detectors:end -->"
MATCHER_TEXT = {"descriptors": "descriptors (ratio 0.8 / cross-check) + RANSAC",
                "proximity": "proximity (no descriptors) + RANSAC",
                "proximity+align": "proximity after heatmap alignment + RANSAC"}
BLOCK_TITLE = {"hpatches": "HPatches", "oxford": "Oxford affine", "synthetic": "Synthetic pairs"}


atomic_write = write_bytes_atomic  # bytes -> path, atomically (fpc_ros.core.fileio)


def _in_split(split: str, rec_split: str) -> bool:
    return split == "all" or rec_split == split


def summarize_block(name: str, pairs: list[HomographyPair], methods: list[str], records: list[dict],
                    eps: tuple[float, ...], all_eps: tuple[float, ...]) -> dict:
    """Per-pair records -> means per split and eps, accuracy per split and eps, median costs."""
    n_pairs = {s: sum(_in_split(s, p.split) for p in pairs) for s in SPLITS}
    rep, homog = {}, []
    for m in methods:
        recs = [r for r in records if r["method"] == m]
        rep[m] = {"mean": {}, "n_scored": {},
                  "median_detect_ms_per_pair": float(np.median([r["detect_ms"] for r in recs])) if recs else None,
                  "mean_keypoints": float(np.mean([sum(r["n_keypoints"]) / 2 for r in recs])) if recs else None}
        for s in SPLITS:
            rs = [r for r in recs if _in_split(s, r["split"])]
            rep[m]["mean"][s] = {}
            for e in all_eps:
                vals = [r["repeatability"][str(e)] for r in rs if r["repeatability"][str(e)] is not None]
                rep[m]["mean"][s][str(e)] = float(np.mean(vals)) if vals else None
            rep[m]["n_scored"][s] = sum(r["repeatability"][str(eps[0])] is not None for r in rs)
        matchers = []
        for r in recs:
            for k in r["homography"]:
                if k not in matchers:
                    matchers.append(k)
        for k in matchers:
            row = {"method": m, "matcher": k, "accuracy": {}, "median_corner_error_px": {}}
            for s in SPLITS:
                rs = [r for r in recs if _in_split(s, r["split"]) and k in r["homography"]]
                errs = np.array([np.inf if r["homography"][k]["corner_error_px"] is None
                                 else r["homography"][k]["corner_error_px"] for r in rs])
                row["accuracy"][s] = {str(e): (float(np.mean(errs <= e)) if len(errs) else None) for e in all_eps}
                row["median_corner_error_px"][s] = float(np.median(errs)) if len(errs) else None
            hr = [r for r in recs if k in r["homography"]]
            row["median_pair_ms"] = float(np.median([r["homography"][k]["pair_ms"] for r in hr]))
            row["desc_bytes_per_pair"] = float(np.median([r["desc_bytes"] for r in hr]))
            row["median_inliers"] = float(np.median([r["homography"][k]["n_inliers"] for r in hr]))
            homog.append(row)
    return {"name": name, "n_pairs": n_pairs, "eps_px": list(eps), "curve_eps_px": list(all_eps),
            "repeatability": rep, "homography": homog, "pairs": records}


def _f(v: float | None, digits: int = 3) -> str:
    return "—" if v is None or (isinstance(v, float) and not np.isfinite(v)) else f"{v:.{digits}f}"


def _block_markdown(block: dict, threads: int, top_k: int) -> list[str]:
    eps = [str(float(e)) for e in block["eps_px"]]
    n = block["n_pairs"]
    title = BLOCK_TITLE.get(block["name"], block["name"])
    out = [f"### {title} — `{block.get('source', '')}`", "",
           f"Pairs: i {n['i']}, v {n['v']}, all {n['all']}."]
    if n["i"] == 0:
        out[-1] += " No illumination (i) pairs in this set: its i columns are empty (—) and all = v."
    if n["v"] == 0:
        out[-1] += " No viewpoint (v) pairs in this set: its v columns are empty (—) and all = i."
    head = " | ".join(f"{s} ε={float(e):g}" for s in SPLITS for e in eps)
    out += ["", f"**Table 1 — repeatability** ({top_k} keypoints per image, symmetric, shared view only; "
                "mean over pairs)", "",
            f"| method | {head} | keypoints/image | detect ms/pair |",
            "|---|" + "---:|" * (len(SPLITS) * len(eps) + 2)]
    for m, r in block["repeatability"].items():
        cells = " | ".join(_f(r["mean"][s][e]) for s in SPLITS for e in eps)
        out.append(f"| {m} | {cells} | {_f(r['mean_keypoints'], 0)} | {_f(r['median_detect_ms_per_pair'], 1)} |")
    if block["homography"]:
        out += ["", f"**Table 2 — homography accuracy and cost** (mean corner error ≤ ε; cost per pair: median "
                    f"of detection + description + matching + RANSAC, {threads} thread(s); descriptor bytes per "
                    "pair, both images)", "",
                f"| method | matching | {head} | median inliers | ms/pair | ms ÷ ORB's | descriptor bytes/pair |",
                "|---|---|" + "---:|" * (len(SPLITS) * len(eps) + 4)]
        # Timings as ratios to ORB's, measured in the same run, stay comparable on a loaded machine.
        base = [r["median_pair_ms"] for r in block["homography"] if r["method"] == "orb"]
        for row in block["homography"]:
            cells = " | ".join(_f(row["accuracy"][s][e]) for s in SPLITS for e in eps)
            ratio = _f(row["median_pair_ms"] / base[0], 2) if base and base[0] > 0 else "—"
            out.append(f"| {row['method']} | {MATCHER_TEXT.get(row['matcher'], row['matcher'])} | {cells} | "
                       f"{_f(row['median_inliers'], 0)} | {_f(row['median_pair_ms'], 1)} | {ratio} | "
                       f"{int(row['desc_bytes_per_pair'])} |")
    return out


NOTES = """Protocol. Images are gray, resized to 640x480 (portrait images to 480x640, aspect not kept) with
the homographies adjusted (H' = S2 H S1^-1 on pixel centres). Every method keeps its best 300 points,
none within 8 px of the border; heatmap methods (fpc_net, fpc_net_paper, classical, teacher) use
detect_keypoints with a 4 px minimum distance (the protocol's `selection`: greedy = goodFeaturesToTrack's
selection, the one OpenCV gives the harris and shi_tomasi rows; nms = a 9x9 max filter) and sub-pixel
refinement. fpc_net_paper is the paper's network (linear head at stride 4) as this project trained it. A point is repeated when a point of the other image lies within
ε of its warp by the true H; only points whose warp lands inside the other image count; the score is
(repeated in 1 + repeated in 2) / (counted in 1 + counted in 2), averaged over pairs. ORB and BRISK
keep OpenCV's multi-scale output (one corner may fire on several pyramid levels, which helps their
repeatability); SIFT's same-location orientation duplicates are merged.

Homography accuracy: the four corners of image 1 warped by the estimate and by the truth, mean
distance ≤ ε; a failed estimate (fewer than {min_inliers} RANSAC inliers) is wrong. Matchers never see
the true H. *proximity*: mutual nearest neighbours within {radius_px:g} px of the identity, RANSAC
({ransac_px:g} px), then {refine_rounds} rounds of re-association within {refine_radius_px:g} px of the
estimate and refit. *proximity after heatmap alignment*: the same, also started from descriptor-free
alignments of the two heatmaps (keypoint maps for detectors without one; fpc_ros/eval/align.py): a
global search over rotations ({angle_step_deg:g}° steps, ±{max_angle_deg:g}°), scales ({scales}) and
foreshortening (x or y by {stretches}) of the blurred maps shrunk to {coarse_width} px wide, the
translation by normalised cross-correlation; the {n_candidates} best refined coarse-to-fine by ECC
(cv2.findTransformECC, homography, widths {ecc_widths}); the fit with the most inliers wins (the
identity included). *descriptors*: SIFT with Lowe's ratio test {ratio:g}, ORB / BRISK with
cross-checked Hamming matches, then the same RANSAC. Descriptor bytes: SIFT 128 float32, ORB 32 B,
BRISK 64 B per point.

teacher = the training teacher's label source (homographic adaptation of the {teacher_kind} response,
{teacher_n} homographies, as fpc_ros/train/teacher.py; a label source, not a run-time method: its time
is {teacher_n} warped responses per image). Synthetic pairs come only from the validation photos (never trained on):
i = photometric change only (gamma, contrast, brightness, illumination ramp, blur, noise; H = I),
v = geometric only (both images random quadrilaterals of the photo: rotation ≤ 30°, zoom to 0.5,
perspective)."""


def markdown(result: dict, figure: str | None = None, details: bool = True) -> str:
    """The whole report as Markdown: header (command, model, machine), then each block's two tables."""
    mach, prot = result["machine"], result["protocol"]
    lines = [BEGIN, "## Detector benchmark (fpc_bench_detectors)", "",
             "Produced by (from the repository root):", "", "```", result["command"], "```", "",
             f"{result['date_utc']}, git `{result.get('git_head')}`, {mach['cpu_count']} CPUs, "
             f"{mach['threads']} OpenCV/onnxruntime thread(s), OpenCV {mach['opencv']}, "
             f"{result.get('seconds', 0):.0f} s in all; load average (1 min) {result['load_average_start'][0]:.1f} "
             f"at the start, {result['load_average_end'][0]:.1f} at the end (other jobs on the machine slow the "
             "timings; compare ms/pair within one run)."]
    if result.get("model"):
        mdl = result["model"]
        lines += ["", f"FPC-Net model: `{Path(mdl['path']).name}` ({mdl['bytes']} bytes, sha256 {mdl['sha256']}, "
                      f"last commit: {mdl.get('git_commit') or 'not committed'})."]
    if result.get("paper_model"):
        mdl = result["paper_model"]
        lines += ["", f"Paper reference model (fpc_net_paper): `{Path(mdl['path']).name}` ({mdl['bytes']} bytes, "
                      f"sha256 {mdl['sha256']})."]
    if prot.get("selection"):
        lines += ["", f"Keypoint selection of the heatmap methods: {prot['selection']}."]
    for block in result["blocks"]:
        lines += [""] + _block_markdown(block, mach["threads"], prot["top_k"])
    if figure:
        lines += ["", f"![repeatability and homography accuracy against ε]({figure})"]
    if details:
        t = prot.get("teacher") or {"kind": "shi", "n_homographies": 24}
        kind = {"shi": "Shi-Tomasi", "harris": "Harris"}.get(t["kind"], t["kind"])
        fmt = dict(prot["match"])
        al = fmt.pop("align")
        fmt.update(al, scales="..".join(f"{v:g}" for v in (min(al["scales"]), max(al["scales"]))),
                   stretches=", ".join(f"{v:g}" for v in al["stretches"]) or "none",
                   ecc_widths=", ".join(str(v) for v in al["ecc_widths"]))
        lines += ["", NOTES.format(teacher_kind=kind, teacher_n=t["n_homographies"], **fmt)]
    lines += [END, ""]
    return "\n".join(lines)


def update_section(path: Path, section: str) -> None:
    """Replace this tool's marked section of a Markdown file (create the file, or append, if absent)."""
    path = Path(path)
    text = path.read_text() if path.is_file() else "# Benchmarks\n\nTables written by the project's own commands.\n"
    if BEGIN in text and END in text:
        a, b = text.index(BEGIN), text.index(END) + len(END)
        text = text[:a] + section.rstrip("\n") + text[b:]
    else:
        text = text.rstrip("\n") + "\n\n" + section
    atomic_write(path, text.encode())


def write_figure(result: dict, path: Path) -> None:
    """PNG: per block, repeatability (all) and homography accuracy (all) against ε, one line per method."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    blocks = result["blocks"]
    fig, axes = plt.subplots(max(1, len(blocks)), 2, figsize=(11, 3.6 * max(1, len(blocks))), squeeze=False)
    for row, block in zip(axes, blocks):
        eps = [float(e) for e in block["curve_eps_px"]]
        title = BLOCK_TITLE.get(block["name"], block["name"])
        colour = {m: plt.cm.tab10(k % 10) for k, m in enumerate(block["repeatability"])}
        for m, r in block["repeatability"].items():
            y = [r["mean"]["all"][str(e)] for e in eps]
            row[0].plot(eps, [np.nan if v is None else v for v in y], marker=".", color=colour[m], label=m)
        style = {"proximity": ":", "proximity+align": "-", "descriptors": "--"}
        for h in block["homography"]:
            y = [h["accuracy"]["all"][str(e)] for e in eps]
            row[1].plot(eps, [np.nan if v is None else v for v in y], marker=".", linestyle=style.get(h["matcher"], "-"),
                        color=colour.get(h["method"]), label=f"{h['method']} {h['matcher']}")
        row[0].set_title(f"{title}: repeatability (all, {block['n_pairs']['all']} pairs)")
        row[1].set_title(f"{title}: homography accuracy (all)")
        for ax in row:
            ax.set_xlabel("ε (px)")
            ax.set_ylim(0, 1)
            ax.grid(alpha=0.3)
            if ax.get_lines():
                ax.legend(fontsize=7)
    fig.tight_layout()
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.tmp{os.getpid()}.png")
    try:
        fig.savefig(tmp, dpi=90)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    finally:
        plt.close(fig)

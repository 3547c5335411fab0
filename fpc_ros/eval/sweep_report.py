"""A sweep's merged table (sweep.md, sweep.csv, sweep.json) and one plot per metric across the grid.

One row per cell, in grid order (input, front end, settings). The figures are those of the cell's
fpc_eval offline report (cells/<key>/results.json): frames, ATE, RPE, the KITTI devkit metric where
the path has a 100 m segment, and the step time (ms per frame, fpc_eval's 'wall ms/frame').
"""
from __future__ import annotations

import csv
import io
import json
from pathlib import Path

from fpc_ros.core.fileio import write_bytes_atomic, write_text_atomic
from fpc_ros.eval.plots import COLORS

#: (column, heading, unit, format) of each plotted metric
METRICS = (
    ("ate_se3_rmse_m", "ATE SE3 RMSE", "m", "{:.4f}"),
    ("ate_sim3_rmse_m", "ATE Sim3 RMSE", "m", "{:.4f}"),
    ("rpe_frame_trans_m", "RPE 1 frame trans RMSE", "m", "{:.4f}"),
    ("rpe_frame_rot_deg", "RPE 1 frame rot RMSE", "deg", "{:.3f}"),
    ("rpe_dist_trans_m", "RPE per distance trans RMSE", "m", "{:.4f}"),
    ("rpe_dist_rot_deg", "RPE per distance rot RMSE", "deg", "{:.3f}"),
    ("kitti_trans_pct", "KITTI trans", "%", "{:.2f}"),
    ("kitti_rot_deg_per_100m", "KITTI rot", "deg/100 m", "{:.2f}"),
    ("tracked_frac", "frames tracked", "fraction", "{:.3f}"),
    ("ms_per_frame", "step time", "ms/frame", "{:.1f}"),
)
COLUMNS = ("input", "frontend", "settings", "status", "frames", "in_input", "lost", "tracked") + \
    tuple(m[0] for m in METRICS) + ("rpe_dist_delta_m", "cell_s", "cached", "key", "error")


def _get(d, *path):
    for p in path:
        if not isinstance(d, dict) or d.get(p) is None:
            return None
        d = d[p]
    return d


def row(cell, rec: dict) -> dict:
    """The table row of one cell (metrics None where undefined or the cell failed)."""
    r = {"input": cell.input.label, "frontend": cell.frontend, "settings": cell.settings_label,
         "status": rec.get("status", "missing"), "cached": bool(rec.get("cached")), "key": cell.key,
         "cell_s": rec.get("cell_s"), "error": rec.get("error")}
    run = rec.get("run") or {}
    m = run.get("metrics") or {}
    frames, in_input = run.get("frames"), run.get("in_bag")
    lost = _get(run, "counters", "lost")
    tracked = None if frames is None else frames - (lost or 0)
    r.update(frames=frames, in_input=in_input, lost=lost, tracked=tracked,
             tracked_frac=None if tracked is None or not in_input else tracked / in_input,
             ate_se3_rmse_m=_get(m, "ate_se3", "rmse_m"), ate_sim3_rmse_m=_get(m, "ate_sim3", "rmse_m"),
             rpe_frame_trans_m=_get(m, "rpe_frame", "trans_rmse_m"), rpe_frame_rot_deg=_get(m, "rpe_frame", "rot_rmse_deg"),
             rpe_dist_trans_m=_get(m, "rpe_dist", "trans_rmse_m"), rpe_dist_rot_deg=_get(m, "rpe_dist", "rot_rmse_deg"),
             rpe_dist_delta_m=_get(m, "rpe_dist", "delta"),
             kitti_trans_pct=_get(m, "kitti", "trans_pct"), kitti_rot_deg_per_100m=_get(m, "kitti", "rot_deg_per_100m"),
             ms_per_frame=None if frames is None else 1e3 * run.get("wall_s", 0.0) / max(frames, 1))
    r["_why"] = m.get("why", [])
    return r


def _f(v, fmt):
    return "n/a" if v is None else fmt.format(v)


def markdown(rows: list[dict], title: str, header: list[str]) -> str:
    """The merged table: one row per cell; failed cells keep their row with the error below."""
    fmt = {m[0]: m[3] for m in METRICS}
    lines = [f"## {title}", ""] + header + [
        "", "| input | front end | settings | frames tracked / in input | ATE SE3 RMSE (m) | ATE Sim3 RMSE (m) | "
        "RPE 1 frame trans (m) / rot (deg) | RPE per distance trans (m) / rot (deg) | "
        "KITTI trans (%) / rot (deg/100 m) | step ms/frame | cell s |",
        "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if r["status"] != "ok":
            lines.append(f"| {r['input']} | {r['frontend']} | {r['settings']} | **{r['status']}** | | | | | | | "
                         f"{_f(r['cell_s'], '{:.1f}')} |")
            continue
        rd = "n/a" if r["rpe_dist_trans_m"] is None else \
            f"{r['rpe_dist_trans_m']:.4f} / {r['rpe_dist_rot_deg']:.3f} (Δ {r['rpe_dist_delta_m']:g} m)"
        kit = "n/a" if r["kitti_trans_pct"] is None else \
            f"{r['kitti_trans_pct']:.2f} / {r['kitti_rot_deg_per_100m']:.2f}"
        lines.append(
            f"| {r['input']} | {r['frontend']} | {r['settings']} | {r['tracked']}/{r['in_input']} | "
            f"{_f(r['ate_se3_rmse_m'], fmt['ate_se3_rmse_m'])} | {_f(r['ate_sim3_rmse_m'], fmt['ate_sim3_rmse_m'])} | "
            f"{_f(r['rpe_frame_trans_m'], '{:.4f}')} / {_f(r['rpe_frame_rot_deg'], '{:.3f}')} | {rd} | {kit} | "
            f"{_f(r['ms_per_frame'], '{:.1f}')} | {_f(r['cell_s'], '{:.1f}')}{'' if not r['cached'] else ' (cached)'} |")
    failed = [r for r in rows if r["status"] != "ok"]
    if failed:
        lines += ["", "Failed cells:", ""] + [f"- {r['input']} / {r['frontend']} / {r['settings']}: {r['error']}"
                                              for r in failed]
    why = list(dict.fromkeys(f"{r['input']}: {w}" for r in rows for w in r["_why"]))
    if why:
        lines += ["", "Not computed:", ""] + [f"- {w}" for w in why]
    return "\n".join(lines) + "\n"


def plot_metric(path, rows: list[dict], column: str, heading: str, unit: str) -> Path:
    """Bars of one metric: a group per (input, settings), a bar per front end; 'n/a' where undefined."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    groups = list(dict.fromkeys((r["input"], r["settings"]) for r in rows))
    fes = list(dict.fromkeys(r["frontend"] for r in rows))
    at = {(r["input"], r["settings"], r["frontend"]): r[column] for r in rows}
    width = 0.8 / len(fes)
    fig, ax = plt.subplots(figsize=(max(6.0, 0.35 * len(groups) * len(fes) + 2.5), 4.2), layout="constrained")
    for j, fe in enumerate(fes):
        x0 = [i + (j - (len(fes) - 1) / 2) * width for i in range(len(groups))]
        vals = [at.get((g[0], g[1], fe)) for g in groups]
        ax.bar([x for x, v in zip(x0, vals) if v is not None], [v for v in vals if v is not None], width,
               color=COLORS.get(fe), label=fe)
        for x, v in zip(x0, vals):
            if v is None and (groups[int(round(x))][0], groups[int(round(x))][1], fe) in at:
                ax.text(x, 0, "n/a", rotation=90, ha="center", va="bottom", fontsize=7)
    ax.set_xticks(range(len(groups)))
    ax.set_xticklabels([f"{i}\n{s}" for i, s in groups], rotation=30, ha="right", fontsize=7)
    ax.set_ylabel(f"{heading} ({unit})")
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=8)
    ax.set_title(f"{heading} across the grid", fontsize=10)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    return write_bytes_atomic(path, buf.getvalue())


def _workers(n) -> str:
    return "as many workers as the cluster has CPUs" if n is None else f"{n} worker{'s' if n > 1 else ''}"


def write_sweep_report(out_dir, grid, cells, records: dict, timing: dict, command: str = "",
                       plots: bool = True) -> dict:
    """sweep.md, sweep.csv, sweep.json and plots/<metric>.png in ``out_dir``; returns the JSON document
    (with 'markdown' and 'rows' added)."""
    out = Path(out_dir)
    rows = [row(c, records.get(c.key, {"status": "missing"})) for c in cells]
    shas = sorted({c.model_sha256 for c in cells if c.model_sha256})
    ratio = timing["wall_s"] / timing["sum_cell_s"] if timing.get("sum_cell_s") else None
    busy = timing.get("sum_cell_cpu_s", 0.0) < 0.8 * timing.get("sum_cell_s", 0.0)
    header = [f"Grid {grid.path} ({len(grid.inputs)} inputs x {len(grid.frontends)} front ends x "
              f"{len(cells) // max(len(grid.inputs) * len(grid.frontends), 1)} settings = {len(cells)} cells); "
              f"base settings: {grid.config_where}.",
              f"Code version {cells[0].code_version if cells else '-'}"
              + (f", model SHA-256 {', '.join(s[:12] for s in shas)}" if shas else "") + ".",
              f"This run: {timing['ran']} cells run, {timing['cached']} from the cache, on {timing['backend']} "
              f"({_workers(timing['workers'])}); wall {timing['wall_s']:.1f} s, the run cells' own times add up to "
              f"{timing['sum_cell_s']:.1f} s" + (f" (wall / sum {ratio:.2f})" if ratio else "")
              + f"; their CPU time {timing.get('sum_cell_cpu_s', 0.0):.1f} s"
              + (" (much less: other processes had the cores)" if busy else "") + "."]
    if command:
        header.insert(0, f"Command: `{command}`")
    md = markdown(rows, f"Sweep {grid.name}", header)
    files = {"md": out / "sweep.md", "csv": out / "sweep.csv", "json": out / "sweep.json"}
    buf = io.StringIO()
    w = csv.DictWriter(buf, COLUMNS, extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    doc = {"grid": str(grid.path), "name": grid.name, "command": command, "config": grid.config_where,
           "code_version": cells[0].code_version if cells else None, "model_sha256": shas, "timing": timing,
           "cells": [{**{k: v for k, v in r.items() if not k.startswith("_")},
                      "overrides": dict(c.overrides), "metrics": _get(records.get(c.key, {}), "run", "metrics"),
                      "notes": _get(records.get(c.key, {}), "run", "notes") or []}
                     for r, c in zip(rows, cells)]}
    pngs = []
    if plots and rows:
        for col, heading, unit, _ in METRICS:
            if any(r[col] is not None for r in rows):
                pngs.append(str(plot_metric(out / "plots" / f"{col}.png", rows, col, heading, unit)))
    doc["plots"] = pngs
    write_text_atomic(files["csv"], buf.getvalue())
    write_text_atomic(files["json"], json.dumps(doc, indent=1, default=str) + "\n")
    write_text_atomic(files["md"], md)
    return {**doc, "markdown": md, "rows": rows}

"""Running a sweep's cells: in a local process pool or as Ray tasks, each finished cell cached in
``OUT/cells/<key>/`` (cell.json last, atomically: a cell is there whole or not at all), then the
merged table (fpc_ros/eval/sweep_report.py). What a cell computes is injected (``cell_fn``, run on
the worker: fpc_ros/tools/sweep.py's ``run_cell``)."""
from __future__ import annotations

import itertools
import json
import os
from pathlib import Path

from fpc_ros.core.fileio import check_output_dir, write_text_atomic
from fpc_ros.errors import InputError
from fpc_ros.eval.sweep import Cell, Grid, expand, failed_record, one_line

#: thread-pool sizes a process-pool worker gets (unless already set): one core per worker
THREAD_ENV = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
#: Ray's single-machine switch: "0" makes every Ray process listen on 127.0.0.1 only (also on Linux)
RAY_LOOPBACK_ENV = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"


def cell_dir(out_dir, key: str) -> Path:
    return Path(out_dir) / "cells" / key


def load_cached(out_dir, cell: Cell) -> dict | None:
    """The finished record of ``cell`` in ``out_dir`` (cell.json is written last), or None."""
    p = cell_dir(out_dir, cell.key) / "cell.json"
    try:
        rec = json.loads(p.read_text())
    except (OSError, ValueError):
        return None
    return rec if rec.get("key") == cell.key else None


def store(out_dir, cell: Cell, rec: dict) -> dict:
    """Write a finished cell: its fpc_eval files, then cell.json (so a cell is cached whole or not at all)."""
    d = cell_dir(out_dir, cell.key)
    files = rec.pop("files", {}) or {}
    for name, text in files.items():
        write_text_atomic(d / name, text)
    rec = {**rec, "files": sorted(files), "input": cell.input.label, "frontend": cell.frontend,
           "overrides": [list(o) for o in cell.overrides], "settings": cell.settings_label}
    if rec.get("cache", True):
        write_text_atomic(d / "cell.json", json.dumps(rec, indent=1, default=str) + "\n")
    return rec


class _Queue:
    """The cells still to start. Next is a cell whose input is ready (a bag, or one a finished cell has
    prepared), else one whose input no running cell is preparing (its conversion starts), else the first:
    a worker then waits for a conversion only when nothing else is left to do."""

    def __init__(self, tasks: list[dict]):
        self.pending = list(tasks)
        self.ready = {t["input_key"] for t in tasks if t["input"]["kind"] == "bag"}
        self.preparing: set[str] = set()

    def __bool__(self) -> bool:
        return bool(self.pending)

    def pop(self) -> dict:
        for rule in (lambda k: k in self.ready, lambda k: k not in self.preparing, lambda k: True):
            for i, t in enumerate(self.pending):
                if rule(t["input_key"]):
                    self.preparing.add(t["input_key"])
                    return self.pending.pop(i)
        raise IndexError("no cell left")

    def finished(self, task: dict) -> None:
        self.ready.add(task["input_key"])


def _run_local(tasks: list[dict], cell_fn, workers: int, on_done) -> None:
    if workers == 1:  # in this process: nothing to start, the sequential reference
        for t in tasks:
            on_done(t, cell_fn(t))
        return
    import multiprocessing
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    # spawn: a worker must not inherit this process's onnxruntime or OpenCV thread pools; and one BLAS
    # thread per worker (what Ray gives a one-CPU task), or the workers' thread pools fight over the cores
    saved = {k: os.environ.get(k) for k in THREAD_ENV}
    os.environ.update({k: "1" for k, v in saved.items() if v is None})
    ex = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"))
    queue, running = _Queue(tasks), {}
    try:
        while queue or running:
            while queue and len(running) < workers:  # one cell per free worker, chosen when it frees
                t = queue.pop()
                running[ex.submit(cell_fn, t)] = t
            done, _ = wait(running, return_when=FIRST_COMPLETED)
            for f in done:
                t = running.pop(f)
                try:
                    rec = f.result()
                except Exception as e:  # noqa: BLE001 - a dead worker fails its cells, not the sweep
                    rec = failed_record(t, f"worker process died: {one_line(e)}", cache=False)
                queue.finished(t)
                on_done(t, rec)
    finally:  # on Ctrl-C too: the cells not started are dropped, not run before the pool closes
        ex.shutdown(wait=True, cancel_futures=True)
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)


def ray_available() -> bool:
    import importlib.util
    return importlib.util.find_spec("ray") is not None


def _run_ray(tasks: list[dict], cell_fn, workers: int, address: str | None, on_done) -> None:
    if not address:  # Ray reads this knob when it is imported: a local instance listens on 127.0.0.1 only
        os.environ.setdefault(RAY_LOOPBACK_ENV, "0")
    import ray
    if address:
        ray.init(address=address, log_to_driver=False)
        slots = max(1, int(ray.cluster_resources().get("CPU", 1)))
    else:  # a private local instance, one worker per core, no dashboard
        ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False, _node_ip_address="127.0.0.1")
        slots = workers
    try:
        remote = ray.remote(num_cpus=1, max_retries=0)(cell_fn)
        queue, running = _Queue(tasks), {}
        while queue or running:
            while queue and len(running) < slots:
                t = queue.pop()
                running[remote.remote(t)] = t
            done, _ = ray.wait(list(running), num_returns=1)
            t = running.pop(done[0])
            try:
                rec = ray.get(done[0])
            except Exception as e:  # noqa: BLE001 - a lost worker or node fails its cell, not the sweep
                rec = failed_record(t, f"Ray task failed: {one_line(e)}", cache=False)
            queue.finished(t)
            on_done(t, rec)
    finally:
        ray.shutdown()


def _interleave(cells: list[Cell]) -> list[Cell]:
    """Cells ordered input-round-robin, so parallel workers start on different inputs (each converted once)."""
    by_input: dict[str, list[Cell]] = {}
    for c in cells:
        by_input.setdefault(c.input_key, []).append(c)
    return [c for group in itertools.zip_longest(*by_input.values()) for c in group if c is not None]


def run_sweep(grid: Grid, out_dir, cell_fn, backend: str = "auto", workers: int | None = None,
              address: str | None = None, progress: bool = True, retry_failed: bool = False,
              command: str = "") -> dict:
    """Run the grid's cells that ``out_dir`` has not cached, then write the merged table and plots.

    backend: 'ray', 'local' (process pool) or 'auto' (Ray when it is installed). ``workers``: parallel
    cells (default: one per core); with ``address``, the cluster's CPUs decide. Returns the sweep's JSON
    document (see sweep_report.write_sweep_report)."""
    import time

    from tqdm import tqdm

    from fpc_ros.eval import sweep_report
    if backend not in ("auto", "ray", "local"):
        raise InputError(f"backend must be auto, ray or local, got {backend!r}")
    if address and backend == "local":
        raise InputError("--address needs the Ray backend (drop --backend local)")
    use_ray = backend == "ray" or bool(address) or (backend == "auto" and ray_available())
    if use_ray and not ray_available():
        raise InputError("Ray is not installed: pip install -e .[sweep] (or run with --backend local)")
    workers = int(workers or os.cpu_count() or 1)
    if workers < 1:
        raise InputError(f"--workers must be >= 1, got {workers}")
    out = Path(out_dir)
    check_output_dir(out / "cells", f"--out {out}")
    cells = expand(grid, out)
    records: dict[str, dict] = {}
    for c in cells:
        rec = load_cached(out, c)
        if rec is not None and not (retry_failed and rec.get("status") != "ok"):
            records[c.key] = {**rec, "cached": True}
    todo = _interleave([c for c in cells if c.key not in records])
    by_key = {c.key: c for c in cells}
    bar = tqdm(total=len(cells), initial=len(cells) - len(todo), unit="cell", desc=f"sweep {grid.name}",
               disable=not progress)
    t0 = time.perf_counter()

    def on_done(task, rec):
        records[task["key"]] = {**store(out, by_key[task["key"]], rec), "cached": False}
        bar.set_postfix_str(f"{sum(r['status'] != 'ok' for r in records.values())} failed", refresh=False)
        bar.update(1)

    try:
        if todo:
            tasks = [c.task() for c in todo]
            if use_ray:
                _run_ray(tasks, cell_fn, workers, address, on_done)
            else:
                _run_local(tasks, cell_fn, min(workers, len(tasks)), on_done)
    finally:
        bar.close()
    wall = time.perf_counter() - t0
    ran = [r for r in records.values() if not r["cached"]]
    timing = {"backend": f"Ray ({address or 'a local instance'})" if use_ray else
              ("a local process pool" if workers > 1 and len(todo) > 1 else "this process"),
              "workers": None if address else workers, "cells": len(cells), "ran": len(ran), "cached": len(cells) - len(ran),
              "wall_s": wall, "sum_cell_s": sum(r.get("cell_s", 0.0) for r in ran),
              "sum_cell_cpu_s": sum(r.get("cpu_s", 0.0) for r in ran)}
    return sweep_report.write_sweep_report(out, grid, cells, records, timing, command=command)

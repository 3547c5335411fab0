"""fpc_sweep: evaluate a grid of inputs x front ends x settings, each cell what fpc_eval offline computes.

Cells run as Ray tasks (a local instance with one worker per core, or an existing cluster with
--address) when Ray is installed (pip install -e .[sweep]), else in a local process pool. Finished
cells are cached in OUT/cells/: an interrupted sweep resumes where it stopped. docs/evaluation.md
describes the grid file, the cache and the table.
"""
from __future__ import annotations

import argparse
import importlib
import shlex
import signal
import sys
import threading
from pathlib import Path

from fpc_ros.errors import cli_main, number_arg
from fpc_ros.eval import sweep as S
from fpc_ros.eval import sweep_run

EXAMPLE = """example:
  fpc_sweep config/sweeps/generated.yaml --out out/sweep_generated
  fpc_sweep config/sweeps/kitti06_snippet.yaml --out out/sweep_kitti --backend local --workers 2
  ray start --head --node-ip-address 127.0.0.1 --port 6380
  fpc_sweep config/sweeps/generated.yaml --out out/sweep_generated --address 127.0.0.1:6380
"""


def evaluate_offline(bag, report_dir, frontend: str, config_path) -> dict:
    """The cell: fpc_eval offline's own library call on one bag and one front end (no plots, no bars)."""
    from fpc_ros.tools import evaluate
    cmd = f"fpc_eval offline {shlex.quote(str(bag))} --out REPORT --frontend {frontend} --config config.yaml"
    return evaluate.evaluate("offline", bag, report_dir, [frontend], config_path, progress=False, plots=False,
                             command=cmd)


def run_cell(task: dict) -> dict:
    """A worker's entry point (a process-pool or Ray task): one cell, its record back."""
    return S.run_task(task, evaluate_offline)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="fpc_sweep", description=__doc__.splitlines()[0], epilog=EXAMPLE,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("grid", help="grid YAML: inputs, frontends, settings (see config/sweeps/)")
    p.add_argument("--out", required=True, help="folder for the cell cache, sweep.md/csv/json and plots/")
    p.add_argument("--backend", choices=("auto", "ray", "local"), default="auto",
                   help="auto (default): Ray when installed, else a local process pool")
    p.add_argument("--address", default=None,
                   help="an existing Ray cluster (HOST:PORT of `ray start --head`); default: a local instance")
    p.add_argument("--workers", type=number_arg(int, 1), default=None,
                   help="cells in parallel on this machine (default: one per core; 1 runs them in this process)")
    p.add_argument("--retry-failed", action="store_true", help="run cached failed cells again")
    p.add_argument("--no-progress", action="store_true")
    return p


@cli_main
def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    if threading.current_thread() is threading.main_thread() and signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        # a background job of a shell without job control inherits SIGINT ignored: Ctrl-C / SIGINT must still stop
        # the sweep (and keep the finished cells)
        signal.signal(signal.SIGINT, signal.default_int_handler)
    cmd = "fpc_sweep " + shlex.join(sys.argv[1:] if argv is None else list(argv))
    grid = S.load_grid(args.grid)
    # by its module's name, also under `python -m`: workers import it rather than unpickle a copy of __main__
    cell_fn = importlib.import_module("fpc_ros.tools.sweep").run_cell
    try:
        doc = sweep_run.run_sweep(grid, args.out, cell_fn, backend=args.backend, workers=args.workers, address=args.address,
                          progress=not args.no_progress, retry_failed=args.retry_failed, command=cmd)
    except KeyboardInterrupt:
        done = len(list(Path(args.out).glob("cells/*/cell.json")))
        print(f"interrupted: {done} finished cells are cached in {args.out}/cells; the same command resumes",
              file=sys.stderr)
        return 130
    print(doc["markdown"])
    failed = sum(r["status"] != "ok" for r in doc["rows"])
    print(f"wrote {args.out}/sweep.md, sweep.csv, sweep.json and {len(doc['plots'])} plots"
          + (f"; {failed} cell(s) failed" if failed else ""))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())

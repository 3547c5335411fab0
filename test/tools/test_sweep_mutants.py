"""fpc_sweep's shell (fpc_ros/tools/sweep.py) with the grid loader and the runner stood in (no cells run):
the cell's fpc_eval call (no plots, no progress bars), the worker entry point, the parser's defaults,
and main's exit codes and last lines for success, failed cells and an interrupt."""
import signal
from pathlib import Path

import pytest

from fpc_ros.eval import sweep as S
from fpc_ros.eval import sweep_run
from fpc_ros.tools import evaluate
from fpc_ros.tools import sweep


def test_the_cell_is_fpc_eval_offline_without_plots_or_bars(tmp_path, monkeypatch):
    calls = []
    monkeypatch.setattr(evaluate, "evaluate", lambda *a, **kw: calls.append((a, kw)) or {"ok": 1})
    assert sweep.evaluate_offline(tmp_path / "my bag", tmp_path / "rep", "sift", tmp_path / "c.yaml") == {"ok": 1}
    (a, kw), = calls
    assert a == ("offline", tmp_path / "my bag", tmp_path / "rep", ["sift"], tmp_path / "c.yaml")
    assert kw == {"progress": False, "plots": False,
                  "command": f"fpc_eval offline '{tmp_path / 'my bag'}' --out REPORT --frontend sift "
                             "--config config.yaml"}


def test_run_cell_runs_the_task_with_the_offline_cell(monkeypatch):
    seen = []
    monkeypatch.setattr(S, "run_task", lambda task, fn: seen.append((task, fn)) or {"status": "ok"})
    assert sweep.run_cell({"id": 3}) == {"status": "ok"} and seen == [({"id": 3}, sweep.evaluate_offline)]


def test_parser_defaults():
    a = sweep.build_parser().parse_args(["g.yaml", "--out", "o"])
    assert (a.grid, a.out, a.backend, a.address, a.workers, a.retry_failed, a.no_progress) == \
        ("g.yaml", "o", "auto", None, None, False, False)
    with pytest.raises(SystemExit):
        sweep.build_parser().parse_args(["g.yaml"])          # --out is required
    with pytest.raises(SystemExit):
        sweep.build_parser().parse_args(["g.yaml", "--out", "o", "--workers", "0"])


@pytest.fixture
def stood_in(monkeypatch):
    got = {}
    monkeypatch.setattr(S, "load_grid", lambda path: got.setdefault("grid", f"grid of {path}"))

    def run(grid, out, cell_fn, **kw):
        got.update(grid_seen=grid, out=out, cell_fn=cell_fn, **kw)
        return got["doc"]
    monkeypatch.setattr(sweep_run, "run_sweep", run)
    return got


def test_main_prints_the_table_and_exits_0_or_1_with_the_failed_count(stood_in, capsys, tmp_path):
    stood_in["doc"] = {"markdown": "| table |", "rows": [{"status": "ok"}] * 2, "plots": ["a.png"]}
    out = str(tmp_path / "o")
    assert sweep.main(["g.yaml", "--out", out, "--backend", "local", "--workers", "2", "--retry-failed",
                       "--no-progress"]) == 0
    assert stood_in["cell_fn"] is sweep.run_cell and stood_in["grid_seen"] == "grid of g.yaml"
    assert {k: stood_in[k] for k in ("backend", "workers", "address", "progress", "retry_failed", "command")} == \
        {"backend": "local", "workers": 2, "address": None, "progress": False, "retry_failed": True,
         "command": f"fpc_sweep g.yaml --out {out} --backend local --workers 2 --retry-failed --no-progress"}
    assert capsys.readouterr().out.splitlines() == ["| table |", f"wrote {out}/sweep.md, sweep.csv, sweep.json and "
                                                                 "1 plots"]
    stood_in["doc"] = {"markdown": "t", "rows": [{"status": "ok"}, {"status": "failed"}, {"status": "error"}],
                       "plots": []}
    assert sweep.main(["g.yaml", "--out", out]) == 1
    assert stood_in["progress"] is True
    assert capsys.readouterr().out.splitlines()[-1] == f"wrote {out}/sweep.md, sweep.csv, sweep.json and 0 plots; " \
                                                       "2 cell(s) failed"


def test_an_interrupt_is_exit_130_with_the_cached_count(monkeypatch, capsys, tmp_path):
    monkeypatch.setattr(S, "load_grid", lambda path: None)

    def interrupted(*a, **kw):
        raise KeyboardInterrupt
    monkeypatch.setattr(sweep_run, "run_sweep", interrupted)
    out = tmp_path / "o"
    for k in range(3):
        (out / "cells" / f"c{k}").mkdir(parents=True)
        (out / "cells" / f"c{k}" / "cell.json").write_text("{}")
    (out / "cells" / "unfinished").mkdir()
    assert sweep.main(["g.yaml", "--out", str(out)]) == 130
    assert capsys.readouterr().err.strip() == (f"interrupted: 3 finished cells are cached in {out}/cells; the same "
                                               "command resumes")


def test_sigint_ignored_at_start_is_restored(monkeypatch, stood_in):
    stood_in["doc"] = {"markdown": "", "rows": [], "plots": []}
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        sweep.main(["g.yaml", "--out", str(Path("unused"))])
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    finally:
        signal.signal(signal.SIGINT, old)


def test_help_has_the_description_the_arguments_and_the_examples():
    text = " ".join(sweep.build_parser().format_help().split())
    assert text.startswith("usage: fpc_sweep ")
    assert "fpc_sweep: evaluate a grid of inputs x front ends x settings" in text
    assert "grid YAML: inputs, frontends, settings (see config/sweeps/)" in text
    assert "example: fpc_sweep config/sweeps/generated.yaml --out out/sweep_generated" in text


def test_help_keeps_the_examples_lines_and_says_what_each_option_does():
    text = sweep.build_parser().format_help()
    assert "\nexample:\n  fpc_sweep config/sweeps/generated.yaml --out out/sweep_generated\n  fpc_sweep " \
           "config/sweeps/kitti06_snippet.yaml --out out/sweep_kitti --backend local --workers 2\n  ray start" in text
    flat = " ".join(text.split())
    for phrase in ("folder for the cell cache, sweep.md/csv/json and plots/",
                   "auto (default): Ray when installed, else a local process pool",
                   "an existing Ray cluster (HOST:PORT of `ray start --head`); default: a local instance",
                   "cells in parallel on this machine (default: one per core; 1 runs them in this process)",
                   "run cached failed cells again", "--out OUT", "--backend {auto,ray,local}", "--address ADDRESS",
                   "--workers WORKERS", "[--retry-failed] [--no-progress] grid"):
        assert phrase in flat, phrase

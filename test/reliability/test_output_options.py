"""Output options are checked before the work starts (an empty path, a folder where a file is meant and
the reverse, a read-only folder), a write that fails at the end (a full disk) is one line and no
traceback, nonsense table thresholds are refused, and plots get the mode the umask gives. Faults are
injected without root: RLIMIT_FSIZE in-process, or a patched probe that answers EROFS."""
import errno
import os
import resource
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest

from fpc_ros.core import fileio
from fpc_ros.core.geometry import Trajectory, make_T
from fpc_ros.eval import bench_detectors, bench_model, bench_vo, plots

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture
def small_bag(car_seq_small, tmp_path):
    from fpc_ros.datasets.bag import write_bag
    return write_bag(car_seq_small, tmp_path / "bag", count=8)


def _eval(bag, out, *extra):
    from fpc_ros.tools import evaluate
    return evaluate.main(["offline", str(bag), "--out", out, "--frontend", "classical", "--no-plots",
                          "--no-progress", *extra])


def test_fpc_eval_out_empty_is_refused_and_the_cwd_stays_empty(small_bag, tmp_path, capsys, monkeypatch):
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    monkeypatch.chdir(cwd)
    with pytest.raises(SystemExit) as ei:
        _eval(small_bag, "")
    assert ei.value.code == 2
    assert "argument --out: expected a path, got an empty value ''" in capsys.readouterr().err
    assert list(cwd.iterdir()) == []


def test_fpc_eval_out_on_a_full_disk_is_one_line(small_bag, tmp_path, capsys):
    out = tmp_path / "ev"
    soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
    resource.setrlimit(resource.RLIMIT_FSIZE, (2048, hard))  # any file past 2 kB: EFBIG (Python ignores SIGXFSZ)
    try:
        rc = _eval(small_bag, str(out))
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and err[-1].startswith(f"error: --out {out}: cannot write the report: File too large"), err
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # no temporary left behind


def test_bench_model_json_folder_is_refused_before_the_run(tmp_path, capsys):
    args = ["--repeats", "1", "--width", "64", "--height", "64", "--json", str(tmp_path)]
    assert bench_model.main(args) == 2
    cap = capsys.readouterr()
    assert cap.err.strip() == f"error: --json {tmp_path}: {tmp_path} is a folder, expected a file path"
    assert cap.out == ""  # nothing was timed


def test_bench_vo_out_file_is_refused_before_the_run(tmp_path, capsys):
    f = tmp_path / "report.txt"
    f.write_text("keep")
    assert bench_vo.main(["--euroc", "none", "--kitti", "none", "--out", str(f)]) == 2
    cap = capsys.readouterr()
    assert cap.err.strip() == f"error: --out {f}: {f} exists and is not a folder" and cap.out == ""
    assert f.read_text() == "keep"


@pytest.mark.parametrize("module, args", [
    ("fpc_ros.eval.bench_model", ["--json", ""]),
    ("fpc_ros.eval.bench_vo", ["--out", ""]),
    ("fpc_ros.eval.bench_detectors", ["--out", ""]),
    ("fpc_ros.tools.record", ["bag", "--tum", ""]),
    ("fpc_ros.tools.record", [""]),
])
def test_empty_output_paths_are_refused_at_parse_time(tmp_path, module, args):
    r = subprocess.run([sys.executable, "-m", module, *args], capture_output=True, text=True, timeout=120,
                       cwd=tmp_path, env=dict(os.environ, PYTHONPATH=str(REPO)))
    assert r.returncode == 2 and "expected a path, got an empty value ''" in r.stderr.strip().splitlines()[-1]
    assert "Traceback" not in r.stderr and list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("eps, bad", [("nan", "nan"), ("-3,inf", "-3"), ("1,inf", "inf"), ("0", "0"), ("1,x", "x")])
def test_bench_detectors_eps_must_be_finite_and_positive(tmp_path, capsys, eps, bad):
    args = ["--photos", str(tmp_path / "photos"), "--out", str(tmp_path / "out"), f"--eps={eps}"]
    assert bench_detectors.main(args) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"error: --eps: '{bad}' ") and err.count("\n") == 0, err
    assert not (tmp_path / "out").exists()


@pytest.fixture
def read_only(monkeypatch):
    """Folders registered here answer EROFS to the write probe, as a read-only mount does (even for root)."""
    folders = set()
    real = tempfile.mkstemp

    def mkstemp(*a, dir=None, **kw):
        if dir is not None and os.path.realpath(dir) in folders:
            raise OSError(errno.EROFS, "Read-only file system")
        return real(*a, dir=dir, **kw)
    monkeypatch.setattr(fileio.tempfile, "mkstemp", mkstemp)
    return lambda p: folders.add(os.path.realpath(p))


def test_record_trajectory_outputs_are_checked_before_recording(tmp_path, capsys, read_only):
    pytest.importorskip("rclpy")
    from fpc_ros.tools import record
    bag = tmp_path / "bag"
    assert record.main([str(bag), "--tum", str(tmp_path), "--duration", "30"]) == 2
    assert capsys.readouterr().err.strip() == f"error: --tum {tmp_path}: {tmp_path} is a folder, expected a file path"
    ro = tmp_path / "ro"
    ro.mkdir()
    read_only(ro)
    assert record.main([str(bag), "--kitti", str(ro / "t.kitti"), "--duration", "30"]) == 2
    assert capsys.readouterr().err.strip() == (f"error: --kitti {ro / 't.kitti'}: folder {ro} is not writable "
                                               "(read-only file system)")
    assert record.main([str(ro / "bag"), "--duration", "30"]) == 2  # the bag's own folder
    assert "is not writable (read-only file system)" in capsys.readouterr().err
    assert not bag.exists() and list(ro.iterdir()) == []


@pytest.mark.parametrize("umask", [0o022, 0o027])
def test_plots_get_the_mode_the_umask_gives(tmp_path, umask):
    T = np.array([make_T(np.eye(3), [k, 0.0, 0.0]) for k in range(5)])
    traj = Trajectory(np.arange(5, dtype=np.int64) * 10**8, T)
    old = os.umask(umask)
    try:
        p = plots.plot_trajectories(tmp_path / "t.png", traj, {"classical": traj}, "t")
    finally:
        os.umask(old)
    assert Path(p).stat().st_mode & 0o777 == 0o666 & ~umask
    assert [q.name for q in tmp_path.iterdir()] == ["t.png"]

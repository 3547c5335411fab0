"""A test whose real data or dependency is missing fails, unless the user opts out (test/conftest.py)."""
import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
#: a test that needs the real data (the shared_data fixture) and nothing else heavy
NEEDS_DATA = "test/eval/test_real_accuracy.py::test_kitti06_bounds_reject_a_reversed_estimate"


def _pytest(tmp_path, *args, **env) -> subprocess.CompletedProcess:
    e = {k: v for k, v in os.environ.items() if k not in ("FPC_ALLOW_MISSING_DATA", "PYTEST_ADDOPTS")}
    e.update(FPC_SHARED_DATA=str(tmp_path / "no_data_here"), **env)
    return subprocess.run([sys.executable, "-m", "pytest", "-q", "-rs", "-p", "no:cacheprovider", *args],
                          cwd=REPO, env=e, capture_output=True, text=True, timeout=300)


def test_missing_real_data_fails_and_names_the_folder(tmp_path):
    r = _pytest(tmp_path, NEEDS_DATA)
    assert r.returncode == 1, r.stdout[-2000:]
    assert r.stdout.splitlines()[-1].startswith("2 errors"), r.stdout[-2000:]   # at setup: errors, no skips
    assert f"skipped without an opt-out: real data folder {tmp_path / 'no_data_here'} is absent" in r.stdout
    assert "FPC_ALLOW_MISSING_DATA=1" in r.stdout


def test_opting_out_skips_with_the_reason_in_the_summary(tmp_path):
    for how in (dict(FPC_ALLOW_MISSING_DATA="1"), {}):
        r = _pytest(tmp_path, NEEDS_DATA, *([] if how else ["--allow-missing"]), **how)
        assert r.returncode == 0, r.stdout[-2000:]
        assert "2 skipped" in r.stdout and "SKIPPED" in r.stdout and "no_data_here is absent" in r.stdout, r.stdout


def test_a_missing_module_at_import_fails_too(tmp_path):
    t = tmp_path / "test_needs_a_module.py"
    t.write_text("import pytest\npytest.importorskip('no_such_module_fpc')\n\ndef test_x():\n    pass\n")
    r = _pytest(tmp_path, "-p", "conftest", "--rootdir", str(tmp_path), str(t), PYTHONPATH=str(REPO / "test"))
    # a collection error: pytest stops (exit 2) before running anything
    assert r.returncode == 2 and "skipped without an opt-out: could not import 'no_such_module_fpc'" in r.stdout, \
        r.stdout[-2000:]

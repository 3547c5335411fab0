"""launch_scripts/env.sh sourced in a user's shell: no shell option changed, extras only from its own
argument, a failure returns (the shell stays open) while a `set -e` script sourcing it stops. Run on a
copy of the script beside a stand-in venv (a python that answers pip and `import fpc_ros` as told),
so nothing is installed."""
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def _checkout(tmp_path: Path, import_ok: bool) -> Path:
    root = tmp_path / "checkout"
    (root / "launch_scripts").mkdir(parents=True)
    (root / "config").mkdir()
    (root / "launch_scripts" / "env.sh").write_text((REPO / "launch_scripts" / "env.sh").read_text())
    (root / "launch_scripts" / "build_tf2_msgs.sh").write_text("exit 0\n")
    (root / "setup.py").write_text("# stand-in\n")
    py = root / ".venv" / "bin" / "python"
    py.parent.mkdir(parents=True)
    # pip succeeds; `-c "import fpc_ros"` succeeds only when import_ok
    py.write_text(f"#!/bin/bash\nif [ \"$1\" = -c ]; then exit {0 if import_ok else 1}; fi\nexit 0\n")
    py.chmod(0o755)
    return root


def _bash(script: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(["bash", "-c", script], cwd=cwd, capture_output=True, text=True, timeout=60,
                          env={"PATH": "/usr/bin:/bin", "HOME": str(cwd)})


SHOW = 'echo "opts=$- $(shopt -po pipefail) extras=${FPC_EXTRAS:-none}"'


@pytest.mark.parametrize("opts", ["set +e +o pipefail", "set -u"])
def test_sourcing_changes_no_shell_option_and_ignores_the_callers_arguments(tmp_path, opts):
    root = _checkout(tmp_path, import_ok=True)
    before = _bash(f"{opts}; {SHOW}", root).stdout.split(" extras=")[0]
    r = _bash(f"{opts}; set -- foo bar; source launch_scripts/env.sh; echo rc=$?; {SHOW}", root)
    assert "rc=0" in r.stdout, r.stderr
    assert r.stdout.strip().endswith(f"{before} extras=ros"), (before, r.stdout)   # the caller's $1 is not taken
    assert "'foo' is not a list of extras" in r.stderr
    assert (root / ".venv" / ".fpc_installed_ros").is_file()
    r = _bash(f"{opts}; set -- foo; source launch_scripts/env.sh train,dev; {SHOW}", root)
    assert r.stdout.strip() == f"{before} extras=train,dev", r.stderr
    assert (root / ".venv" / ".fpc_installed_train_dev").is_file() and "not a list" not in r.stderr


def test_a_failure_returns_to_an_interactive_shell_and_stops_a_set_e_script(tmp_path):
    root = _checkout(tmp_path, import_ok=False)
    r = _bash(f"set +e; source launch_scripts/env.sh ros; echo rc=$?; {SHOW}", root)
    assert "rc=1" in r.stdout and "[fpc_ros] install failed" in r.stderr, (r.stdout, r.stderr)
    assert "opts=hBc set +o pipefail" in r.stdout          # still the caller's options
    r = _bash("set -eo pipefail; source launch_scripts/env.sh ros; echo reached", root)
    assert r.returncode != 0 and "reached" not in r.stdout
    r = _bash("bash launch_scripts/env.sh ros; echo rc=$?", root)     # run as a program: exits 1
    assert "rc=1" in r.stdout


def test_scripts_that_source_it_keep_failing_on_errors():
    for name in ("test.sh", "demo.sh"):
        text = (REPO / "launch_scripts" / name).read_text()
        head = text.split("source ", 1)[0]
        assert "set -eo pipefail" in head, name

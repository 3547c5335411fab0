"""python -m fpc_ros.eval.sequence_drift: multi-seed endpoint drift on generated sequences."""
import json

import pytest

from fpc_ros.core.config import OdometryConfig
from fpc_ros.errors import InputError
from fpc_ros.eval.sequence_drift import apply_overrides, main

pytest.importorskip("fpc_ros.datasets.synthetic")


def test_overrides_by_dotted_name():
    cfg = apply_overrides(OdometryConfig(), ["input_scale=1.5", "tracking.radius_px=10", "frontend=classical"])
    assert cfg.input_scale == 1.5 and cfg.tracking.radius_px == 10.0 and cfg.frontend == "classical"
    with pytest.raises(InputError, match="--set: 'radius=3' is not KEY=VALUE"):
        apply_overrides(OdometryConfig(), ["radius=3"])
    with pytest.raises(InputError, match="input_scale: must be in"):
        apply_overrides(OdometryConfig(), ["input_scale=9"])


def test_short_run_writes_rows(tmp_path, capsys):
    out = tmp_path / "rows.json"
    assert main(["--kind", "car", "--cases", "clean", "--seeds", "1,2", "--frames", "5", "--frontend", "classical",
                 "--json", str(out)]) == 0
    rows = json.loads(out.read_text())["rows"]
    assert [(r["seed"], r["case"]) for r in rows] == [(1, "clean"), (2, "clean")]
    assert all(r["not_tracking"] == 0 and r["trans_pct"] < 5 for r in rows), rows
    assert "classical (defaults): rotation drift mean" in capsys.readouterr().out


@pytest.mark.parametrize("args, message", [
    (["--kind", "boat"], "error: kind: 'boat' is not one of"),
    (["--cases", "foggy", "--seeds", "1", "--frames", "3"], "error: case: 'foggy' is not one of"),
    (["--seeds", "a,b"], "error: --seeds: expected a comma list of integers, got 'a,b'"),
    (["--frames", "1"], "error: --frames: must be >= 2, got 1"),
    (["--set", "nope"], "error: --set: 'nope' is not KEY=VALUE"),
])
def test_bad_arguments_exit_2(capsys, args, message):
    assert main(args) == 2
    assert capsys.readouterr().err.startswith(message)

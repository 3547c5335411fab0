"""fpc_sweep: every cell equals a separate fpc_eval offline run; a killed sweep resumes without re-running
finished cells; failing cells are recorded and the sweep goes on; the grid file is checked; the same
sweep through a Ray cluster (``ray start --head`` on 127.0.0.1, then ``--address``).

The Ray test is opt-in, because it ends with ``ray stop`` (which stops every Ray process on the machine):
FPC_TEST_RAY=1 runs it, and fails it where Ray is not importable. Without that, a warning in the summary
says it was not run (docs/evaluation.md).
"""
from __future__ import annotations

import json
import os
import re
import secrets
import signal
import socket
import subprocess
import sys
import time
import warnings
from pathlib import Path

import pytest
import yaml

from fpc_ros.datasets import convert
from fpc_ros.datasets.bag import write_bag
from fpc_ros.errors import InputError
from fpc_ros.eval import sweep as S
from fpc_ros.eval import sweep_run as R
from fpc_ros.tools import evaluate
from fpc_ros.tools import sweep as T

REPO = Path(__file__).resolve().parents[2]
BASE_CONFIG = REPO / "config" / "fpc_vo.yaml"
SMALL = dict(n_frames=10, width=310, height=94)
#: two keypoint budgets that give different trajectories on the small car sequences
TOP_K = [40, 1000]
RAY_ENV = "FPC_TEST_RAY"


@pytest.fixture(autouse=True)
def pinned_code_version(monkeypatch):
    """Driver and workers agree on the code version even while the working tree is being edited."""
    monkeypatch.setenv(S.CODE_ENV, "test-pinned")


def _grid(path: Path, inputs, frontends=("fpc_net", "classical"), settings=None) -> Path:
    doc = {"name": path.stem, "config": str(BASE_CONFIG), "inputs": inputs, "frontends": list(frontends),
           "settings": {"keypoints.top_k": TOP_K} if settings is None else settings}
    path.write_text(yaml.safe_dump(doc))
    return path


def _config_with(path: Path, overrides: dict) -> Path:
    """config/fpc_vo.yaml with ``overrides`` (dotted names) set: what a user would write for fpc_eval."""
    doc = yaml.safe_load(BASE_CONFIG.read_text())
    for name, value in overrides.items():
        *parents, leaf = name.split(".")
        d = next(iter(doc.values()))["ros__parameters"]  # under the file's node key ('/**' or 'fpc_vo')
        for p in parents:
            d = d[p]
        d[leaf] = value
    path.write_text(yaml.safe_dump(doc))
    return path


def _fpc_eval_offline(bag: Path, out: Path, frontend: str, config: Path) -> tuple[dict, str]:
    rc = evaluate.main(["offline", str(bag), "--out", str(out), "--frontend", frontend, "--config", str(config),
                        "--no-plots", "--no-progress"])
    assert rc == 0
    return json.loads((out / "results.json").read_text())["runs"][0], (out / f"offline_{frontend}.tum").read_text()


def _assert_cells_are_fpc_eval_offline(out: Path, bags: dict[str, Path], work: Path) -> list[dict]:
    doc = json.loads((out / "sweep.json").read_text())
    runs = []
    for c in doc["cells"]:
        d = out / "cells" / c["key"]
        rec = json.loads((d / "cell.json").read_text())
        assert rec["status"] == "ok", rec
        cfg = _config_with(work / f"{c['key']}.yaml", c["overrides"])
        run, tum = _fpc_eval_offline(bags[c["input"]], work / c["key"], c["frontend"], cfg)
        for k in ("metrics", "frames", "in_bag", "counters"):
            assert rec["run"][k] == run[k], f"{c['input']} {c['frontend']} {c['settings']}: {k} differs"
        assert (d / f"offline_{c['frontend']}.tum").read_text() == tum  # the trajectory, digit for digit
        assert c["ate_se3_rmse_m"] == run["metrics"]["ate_se3"]["rmse_m"]  # and the merged table has it
        runs.append(rec)
    return runs


@pytest.fixture(scope="module")
def bags(render_cached, tmp_path_factory):
    """Bags of two small generated car sequences (seeds 0 and 1)."""
    root = tmp_path_factory.mktemp("sweep_bags")
    return [write_bag(render_cached("car", seed=s, **SMALL), root / f"car_s{s}") for s in (0, 1)]


def test_every_cell_equals_a_separate_fpc_eval_offline_run(write_cached, render_cached, tmp_path):
    kitti = write_cached("car", "kitti", **SMALL)  # a KITTI folder, converted as fpc_convert does
    gen = {"kind": "car", "seed": 1, **SMALL}      # a generated sequence, rendered by the worker
    grid = _grid(tmp_path / "grid.yaml", [{"kitti": str(kitti), "name": "kitti_car"}, {"generated": gen}])
    out = tmp_path / "sweep"
    assert T.main([str(grid), "--out", str(out), "--backend", "local", "--workers", "2", "--no-progress"]) == 0
    kitti_bag = tmp_path / "kitti_bag"
    assert convert.main(["kitti", str(kitti), str(kitti_bag), "--no-progress"]) == 0
    gen_bag = write_bag(render_cached("car", seed=1, **SMALL), tmp_path / "gen_bag")
    label = S.InputSpec("generated", generated=tuple(sorted(gen.items()))).label
    recs = _assert_cells_are_fpc_eval_offline(out, {"kitti_car": kitti_bag, label: gen_bag}, tmp_path)
    assert len(recs) == 8 and len({r["pid"] for r in recs}) >= 1
    # the overrides reach the cells: the two keypoint budgets give different figures
    doc = json.loads((out / "sweep.json").read_text())
    by = {(c["input"], c["frontend"], c["overrides"]["keypoints.top_k"]): c["ate_se3_rmse_m"] for c in doc["cells"]}
    assert any(by[(i, f, TOP_K[0])] != by[(i, f, TOP_K[1])] for i, f, _ in by)
    # one table in three forms, one plot per metric
    md = (out / "sweep.md").read_text()
    assert md.count("| kitti_car |") == 4 and md.count(f"| {label} |") == 4
    assert "KITTI devkit: path" in md  # why the devkit metric is n/a on a 7 m path
    assert len((out / "sweep.csv").read_text().splitlines()) == 9
    assert {Path(p).name for p in doc["plots"]} >= {"ate_se3_rmse_m.png", "ms_per_frame.png", "tracked_frac.png"}
    assert doc["timing"]["ran"] == 8 and doc["timing"]["cached"] == 0


def test_a_sweep_killed_half_way_resumes_without_rerunning_finished_cells(bags, tmp_path):
    grid = _grid(tmp_path / "grid.yaml", [{"bag": str(b)} for b in bags])
    out = tmp_path / "sweep"
    args = [str(grid), "--out", str(out), "--backend", "local", "--workers", "1", "--no-progress"]
    proc = subprocess.Popen([sys.executable, "-m", "fpc_ros.tools.sweep", *args], cwd=REPO, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        end = time.monotonic() + 300
        while len(list(out.glob("cells/*/cell.json"))) < 2 and proc.poll() is None and time.monotonic() < end:
            time.sleep(0.02)
        assert proc.poll() is None, "the sweep ended before it could be killed half-way"
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    before = {p.parent.name: p.read_bytes() for p in out.glob("cells/*/cell.json")}
    assert 2 <= len(before) < 8
    assert T.main(args) == 0
    doc = json.loads((out / "sweep.json").read_text())
    assert doc["timing"]["cached"] == len(before) and doc["timing"]["ran"] == 8 - len(before)
    assert all(c["status"] == "ok" for c in doc["cells"])
    assert {c["key"] for c in doc["cells"] if c["cached"]} == set(before)
    for key, data in before.items():  # a finished cell is not touched again
        assert (out / "cells" / key / "cell.json").read_bytes() == data
    # and once more: nothing left to run
    assert T.main(args) == 0
    assert json.loads((out / "sweep.json").read_text())["timing"]["ran"] == 0


def test_ctrl_c_stops_the_sweep_with_one_line_and_keeps_the_finished_cells(bags, tmp_path):
    grid = _grid(tmp_path / "grid.yaml", [{"bag": str(b)} for b in bags])
    out = tmp_path / "sweep"
    args = [str(grid), "--out", str(out), "--backend", "local", "--workers", "2", "--no-progress"]
    proc = subprocess.Popen([sys.executable, "-m", "fpc_ros.tools.sweep", *args], cwd=REPO, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        end = time.monotonic() + 300
        while not list(out.glob("cells/*/cell.json")) and proc.poll() is None and time.monotonic() < end:
            time.sleep(0.02)
        assert proc.poll() is None, "the sweep ended before it could be interrupted"
        proc.send_signal(signal.SIGINT)  # the driver only: its pool must drop the cells not started
        _, err = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 130, err[-2000:]
    assert "interrupted: " in err and "the same command resumes" in err
    done = len(list(out.glob("cells/*/cell.json")))
    assert 1 <= done < 8
    assert T.main(args) == 0
    assert json.loads((out / "sweep.json").read_text())["timing"]["ran"] == 8 - done


def test_failing_cells_are_recorded_with_one_line_and_the_sweep_goes_on(bags, tmp_path, capsys):
    not_a_bag = tmp_path / "empty_folder"
    not_a_bag.mkdir()
    grid = _grid(tmp_path / "grid.yaml", [{"bag": str(bags[0])}, {"bag": str(tmp_path / "missing")},
                                          {"bag": str(not_a_bag)}], frontends=["classical"], settings={})
    out = tmp_path / "sweep"
    args = [str(grid), "--out", str(out), "--backend", "local", "--workers", "1", "--no-progress"]
    assert T.main(args) == 1  # some cells failed
    doc = json.loads((out / "sweep.json").read_text())
    ok, missing, bad = doc["cells"]
    assert ok["status"] == "ok" and ok["ate_se3_rmse_m"] is not None
    assert missing["status"] == bad["status"] == "failed"
    assert missing["error"] == f"bag {tmp_path / 'missing'}: not found"
    assert "\n" not in bad["error"] and str(not_a_bag) in bad["error"]
    md = (out / "sweep.md").read_text()
    assert f"- bag:missing / classical / (base): bag {tmp_path / 'missing'}: not found" in md
    assert "; 2 cell(s) failed" in capsys.readouterr().out
    # the worker's missing data is not cached (tried again); the cell's own failure is
    assert not (out / "cells" / missing["key"] / "cell.json").exists()
    assert (out / "cells" / bad["key"] / "cell.json").exists()
    assert T.main(args) == 1
    t = json.loads((out / "sweep.json").read_text())["timing"]
    assert (t["ran"], t["cached"]) == (1, 2)
    assert T.main(args + ["--retry-failed"]) == 1
    assert json.loads((out / "sweep.json").read_text())["timing"]["ran"] == 2


def test_a_free_worker_takes_a_cell_whose_input_is_ready_before_one_that_would_wait():
    def task(name, key, kind):
        return {"name": name, "input_key": key, "input": {"kind": kind}}
    q = R._Queue([task("g1", "A", "generated"), task("g2", "A", "generated"), task("k1", "B", "kitti"),
                  task("k2", "B", "kitti"), task("b1", "C", "bag")])
    assert [q.pop()["name"] for _ in range(3)] == ["b1", "g1", "k1"]  # a bag; then each conversion starts once
    q.finished({"input_key": "B"})
    assert q.pop()["name"] == "k2"  # B's bag is there: no waiting for A's
    assert q.pop()["name"] == "g2" and not q


@pytest.mark.parametrize("doc, message", [
    ("inputs: []", "inputs: expected a non-empty list"),
    ("inputs: [{bag: a, kitti: b}]", "inputs[0]: give exactly one of"),
    ("inputs: [{bag: a, sequence: '06'}]", "inputs[0]: unknown key(s) ['sequence'] for a bag input"),
    ("inputs: [{kitti: a, count: 0}]", "inputs[0].count: expected an integer >= 1, got 0"),
    ("inputs: [{generated: {kind: boat}}]", "inputs[0].generated: SyntheticConfig.kind: 'boat' is not one of"),
    ("inputs: [{generated: {frames: 3}}]", "inputs[0].generated: unknown field(s) ['frames']"),
    ("inputs: [{bag: a}, {bag: a}]", "appear more than once"),
    ("inputs: [{bag: a}]\nfrontends: [fpc_net, superpoint]", "frontends: expected a list of distinct names"),
    ("inputs: [{bag: a}]\nsettings: {keypoints.topk: [1]}", "unknown setting 'keypoints.topk'"),
    ("inputs: [{bag: a}]\nsettings: {keypoints.top_k: [100, -1]}", "settings: keypoints.top_k: must be >= 1, got -1"),
    ("inputs: [{bag: a}]\nsettings: {keypoints.top_k: []}", "settings.keypoints.top_k: expected at least one value"),
    ("inputs: [{bag: a}]\nsettings: {frontend: [orb]}", "list the front ends under 'frontends:'"),
    ("inputs: [{bag: a}]\ngird: 1", "unknown key(s) ['gird']"),
    ("inputs: [{bag: a}]\nconfig: nowhere.yaml", "nowhere.yaml: config file not found"),
    ("inputs: [{bag: a}\n", "not valid YAML"),
])
def test_a_bad_grid_file_gets_one_line_naming_the_key(tmp_path, doc, message):
    p = tmp_path / "grid.yaml"
    p.write_text(doc)
    with pytest.raises(InputError) as e:
        S.load_grid(p)
    assert message in str(e.value) and str(p) in str(e.value)
    assert T.main([str(p), "--out", str(tmp_path / "out")]) == 2  # the CLI: one line, exit 2


def test_a_worker_with_other_code_or_another_model_fails_its_cell_uncached(bags, tmp_path, monkeypatch):
    grid = S.load_grid(_grid(tmp_path / "grid.yaml", [{"bag": str(bags[0])}], frontends=["fpc_net"], settings={}))
    task = S.expand(grid, tmp_path / "out")[0].task()
    rec = S.run_task({**task, "code_version": "other"}, T.evaluate_offline)
    assert rec["status"] == "failed" and not rec["cache"]
    assert rec["error"] == "code version on this worker test-pinned differs from the driver's other " \
                           "(install the same fpc_ros and libraries on every node)"
    rec = S.run_task({**task, "model_sha256": "0" * 64}, T.evaluate_offline)
    assert "SHA-256" in rec["error"] and "differs from the driver's 000000000000" in rec["error"] and not rec["cache"]
    # data resolved on the worker: FPC_SWEEP_DATA replaces the driver's data root there
    rel = S.load_grid(_grid(tmp_path / "rel.yaml", [{"bag": bags[0].name}], frontends=["classical"], settings={}))
    monkeypatch.setenv(S.DATA_ENV, str(bags[0].parent))
    rec = S.run_task(S.expand(rel, tmp_path / "out")[0].task(), T.evaluate_offline)
    assert rec["status"] == "ok" and rec["bag"] == str(bags[0])


def _ray_or_fail():
    try:
        import ray  # noqa: F401
    except ImportError:
        pytest.fail(f"{RAY_ENV}=1 but Ray is not importable here: pip install -e .[sweep] (docs/evaluation.md)")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _ray_listen_addresses() -> set[str]:
    import psutil  # a dependency of ray[default]
    names = ("raylet", "gcs_server", "ray::")
    pids = {p.pid for p in psutil.process_iter(["name", "cmdline"])
            if (p.info["name"] or "").startswith(names) or "ray/_private" in " ".join(p.info["cmdline"] or [])
            or "ray/dashboard" in " ".join(p.info["cmdline"] or [])}
    return {c.laddr.ip for c in psutil.net_connections("inet") if c.status == psutil.CONN_LISTEN and c.pid in pids}


def _the_sweep_runs_on_a_ray_cluster_started_with_ray_start(bags, render_cached, tmp_path, monkeypatch):
    assert "ray" not in sys.modules, "Ray was imported before the test could keep it on 127.0.0.1"
    monkeypatch.setenv(R.RAY_LOOPBACK_ENV, "0")  # read at `import ray`: every Ray process on 127.0.0.1
    ray_bin = str(Path(sys.executable).parent / "ray")
    port = _free_port()
    monkeypatch.setenv("RAY_USAGE_STATS_ENABLED", "0")
    token = tmp_path / "ray_token"  # the cluster's own token: ray start, the driver and the workers share it
    token.write_text(secrets.token_hex(32))
    monkeypatch.setenv("RAY_AUTH_MODE", "token")
    monkeypatch.setenv("RAY_AUTH_TOKEN_PATH", str(token))
    _ray_or_fail()  # imports Ray: after every variable it reads at import
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(REPO)] + ([os.environ["PYTHONPATH"]]
                                                                     if os.environ.get("PYTHONPATH") else [])))
    gen = {"kind": "car", "seed": 1, **SMALL}
    grid = _grid(tmp_path / "grid.yaml", [{"bag": str(bags[0])}, {"generated": gen}])
    out = tmp_path / "sweep"
    start = subprocess.run([ray_bin, "start", "--head", "--node-ip-address", "127.0.0.1", "--port", str(port),
                            "--num-cpus", "2", "--include-dashboard", "false", "--disable-usage-stats"],
                           capture_output=True, text=True, timeout=300)
    try:
        assert start.returncode == 0, start.stderr[-2000:]
        assert "Local node IP: 127.0.0.1" in re.sub(r"\x1b\[[0-9;]*m", "", start.stdout + start.stderr)
        listening = _ray_listen_addresses()
        assert listening and listening <= {"127.0.0.1", "::ffff:127.0.0.1"}, listening
        assert T.main([str(grid), "--out", str(out), "--address", f"127.0.0.1:{port}", "--no-progress"]) == 0
    finally:
        stop = subprocess.run([ray_bin, "stop"], capture_output=True, text=True, timeout=300)
    assert stop.returncode == 0, stop.stderr[-2000:]
    doc = json.loads((out / "sweep.json").read_text())
    assert doc["timing"]["backend"] == f"Ray (127.0.0.1:{port})" and doc["timing"]["ran"] == 8
    gen_bag = write_bag(render_cached("car", seed=1, **SMALL), tmp_path / "gen_bag")
    label = S.InputSpec("generated", generated=tuple(sorted(gen.items()))).label
    recs = _assert_cells_are_fpc_eval_offline(out, {f"bag:{bags[0].name}": bags[0], label: gen_bag}, tmp_path)
    assert os.getpid() not in {r["pid"] for r in recs}  # the cells ran in Ray's workers


# Opt-in: `ray stop` ends every Ray process on the machine, a cluster of the user's own too.
if os.environ.get(RAY_ENV) == "1":
    test_the_sweep_runs_on_a_ray_cluster_started_with_ray_start = _the_sweep_runs_on_a_ray_cluster_started_with_ray_start
else:
    warnings.warn(f"the sweep-on-Ray test was not run: it is opt-in, {RAY_ENV}=1 with Ray installed "
                  "(pip install -e .[sweep]; docs/evaluation.md)", pytest.PytestWarning, stacklevel=1)

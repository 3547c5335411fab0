"""Sweeps: a grid of inputs x front ends x setting overrides, each cell one offline evaluation.

The grid is a YAML file (``load_grid``); ``expand`` makes its cells, each with a cache key: a hash of
the input (its spec and a fingerprint of its files), the front end, every setting, the model's SHA-256
(FPC-Net cells) and the code version. ``run_task`` is one cell on a worker: it checks the worker's
code and model against the driver's (``check_worker``), prepares the cell's bag there
(``prepare_input``) and runs the injected ``evaluate_fn`` on it: fpc_sweep passes the function
fpc_eval offline runs (fpc_ros/tools/sweep.py), so a cell's figures are fpc_eval offline's.
Running the cells and caching them: fpc_ros/eval/sweep_run.py; the table: sweep_report.py.
"""
from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import io
import itertools
import json
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path

from fpc_ros.core.config import FRONTENDS, OdometryConfig, config_to_params, params_to_config
from fpc_ros.core.fileio import check_output_dir, write_text_atomic
from fpc_ros.errors import DatasetError, FpcError, InputError

INPUT_KINDS = ("bag", "kitti", "euroc", "generated")
GRID_KEYS = ("name", "config", "data_root", "inputs", "frontends", "settings")
INPUT_KEYS = {"bag": ("bag", "name"), "kitti": ("kitti", "sequence", "start", "count", "name"),
              "euroc": ("euroc", "start", "count", "name"), "generated": ("generated", "name")}
#: environment variable that overrides the grid's data_root on a worker (data kept elsewhere there)
DATA_ENV = "FPC_SWEEP_DATA"
#: environment variable that moves a worker's cache of converted bags (default OUT/inputs)
INPUT_CACHE_ENV = "FPC_SWEEP_INPUT_CACHE"
#: environment variable that pins the code version (see code_version)
CODE_ENV = "FPC_SWEEP_CODE_VERSION"
#: source folders whose code decides a cell's numbers (ros/, train/ and the other tools do not)
CODE_PARTS = ("core", "datasets", "eval", "errors.py", "__init__.py", "tools/evaluate.py", "tools/sweep.py")


@dataclass(frozen=True)
class InputSpec:
    """One input of the grid: a bag, a KITTI or EuRoC folder (converted as fpc_convert does), or a
    generated sequence (SyntheticConfig fields, written with write_bag)."""

    kind: str
    path: str = ""                     # as written in the grid; relative: to the data root
    sequence: str | None = None        # kitti
    start: int = 0
    count: int | None = None
    generated: tuple = ()              # sorted (field, value) pairs of SyntheticConfig
    name: str = ""

    @property
    def label(self) -> str:
        if self.name:
            return self.name
        if self.kind == "generated":
            from fpc_ros.datasets.synthetic import SyntheticConfig
            return SyntheticConfig(**dict(self.generated)).label
        stem = Path(self.path).name or self.path
        rng = f"[{self.start}:{'' if self.count is None else self.start + self.count}]" \
            if self.start or self.count is not None else ""
        return f"{self.kind}:{stem}{'/' + self.sequence if self.sequence else ''}{rng}"

    def spec(self) -> dict:
        return {k: v for k, v in dataclasses.asdict(self).items() if k != "name"}


@dataclass
class Grid:
    """A parsed grid file: inputs, front ends, setting overrides (dotted name -> values), base settings."""

    path: Path
    name: str
    inputs: list[InputSpec]
    frontends: list[str]
    settings: dict[str, list]
    base_params: dict
    config_where: str
    data_root: Path


@dataclass
class Cell:
    """One cell of the grid. ``task()`` is what a worker receives (plain data, picklable anywhere)."""

    index: int
    input: InputSpec
    frontend: str
    overrides: tuple                   # (dotted name, value) pairs this cell sets
    params: dict                       # every setting (config_to_params form), frontend included
    key: str
    model_sha256: str | None
    code_version: str
    data_root: str
    input_key: str
    input_cache: str
    extra: dict = field(default_factory=dict)

    @property
    def settings_label(self) -> str:
        return ", ".join(f"{k}={v}" for k, v in self.overrides) or "(base)"

    def task(self) -> dict:
        return {"key": self.key, "index": self.index, "input": dataclasses.asdict(self.input),
                "input_label": self.input.label, "frontend": self.frontend, "params": dict(self.params),
                "model_sha256": self.model_sha256, "code_version": self.code_version,
                "data_root": self.data_root, "input_key": self.input_key, "input_cache": self.input_cache}


def _sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _hash(obj) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()


def code_version() -> str:
    """Hash of the sources that decide a cell's numbers and of the numeric libraries' versions; the
    value of $FPC_SWEEP_CODE_VERSION instead where that is set (nodes whose code is known to be the same,
    e.g. one container image; the tests, in a working tree that others edit)."""
    if os.environ.get(CODE_ENV):
        return os.environ[CODE_ENV]
    import cv2
    import numpy
    import onnxruntime
    pkg = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for part in CODE_PARTS:
        p = pkg / part
        for f in sorted(p.rglob("*.py")) if p.is_dir() else [p]:
            h.update(str(f.relative_to(pkg)).encode() + b"\0" + f.read_bytes() + b"\0")
    h.update(f"{numpy.__version__} {cv2.__version__} {onnxruntime.__version__} "
             f"{sys.version_info[:2]}".encode())
    return h.hexdigest()[:16]


def resolve_data(path: str, data_root) -> Path:
    """An input or model path as seen here: ``~`` expanded; relative ones joined to ``data_root``."""
    p = Path(os.path.expanduser(path))
    return p if p.is_absolute() else Path(data_root) / p


def model_file(params: dict, data_root) -> Path:
    """The ONNX file an FPC-Net cell loads: model_path resolved against the data root, or the shipped model."""
    from fpc_ros.core.heatmap import default_model_path
    return resolve_data(params["model_path"], data_root) if params.get("model_path") else default_model_path()


def fingerprint(path: Path) -> str:
    """Hash of the names, sizes and modification times of the files under ``path`` ('absent' when missing):
    cheap, and it changes when the data does."""
    if not path.exists():
        return "absent"
    files = [path] if path.is_file() else sorted(p for p in path.rglob("*") if p.is_file())
    return _hash([(str(f.relative_to(path)) if f != path else f.name, f.stat().st_size, f.stat().st_mtime_ns)
                  for f in files])


# --- the grid file -------------------------------------------------------------------------------
def _parse_input(item, where: str) -> InputSpec:
    if not isinstance(item, dict):
        raise InputError(f"{where}: expected a mapping with one of {INPUT_KINDS}, got {item!r}")
    kinds = [k for k in INPUT_KINDS if k in item]
    if len(kinds) != 1:
        raise InputError(f"{where}: give exactly one of {INPUT_KINDS}, got keys {sorted(item)}")
    kind = kinds[0]
    unknown = sorted(set(item) - set(INPUT_KEYS[kind]))
    if unknown:
        raise InputError(f"{where}: unknown key(s) {unknown} for a {kind} input (known: {list(INPUT_KEYS[kind])})")
    name = item.get("name", "")
    if not isinstance(name, str):
        raise InputError(f"{where}.name: expected a string, got {name!r}")
    for k in ("start", "count"):
        v = item.get(k)
        if v is not None and (isinstance(v, bool) or not isinstance(v, int) or v < (0 if k == "start" else 1)):
            raise InputError(f"{where}.{k}: expected an integer >= {0 if k == 'start' else 1}, got {v!r}")
    if kind == "generated":
        from fpc_ros.datasets.synthetic import SyntheticConfig
        gen = item["generated"] or {}
        if not isinstance(gen, dict):
            raise InputError(f"{where}.generated: expected a mapping of SyntheticConfig fields, got {gen!r}")
        known = [f.name for f in dataclasses.fields(SyntheticConfig)]
        bad = sorted(set(gen) - set(known))
        if bad:
            raise InputError(f"{where}.generated: unknown field(s) {bad} (known: {known})")
        try:
            SyntheticConfig(**gen)
        except (TypeError, InputError) as e:
            raise InputError(f"{where}.generated: {e}") from None
        return InputSpec("generated", generated=tuple(sorted(gen.items())), name=name)
    path = item[kind]
    if not isinstance(path, str) or not path:
        raise InputError(f"{where}.{kind}: expected a path, got {path!r}")
    seq = item.get("sequence")
    if seq is not None:
        from fpc_ros.datasets.kitti import sequence_name
        seq = sequence_name(seq)
    return InputSpec(kind, path, seq, int(item.get("start") or 0), item.get("count"), name=name)


def _base_params(grid_path: Path, config) -> tuple[dict, str]:
    if config is None:
        return config_to_params(OdometryConfig()), "built-in defaults"
    from fpc_ros.core.config import load_config
    p = resolve_data(str(config), grid_path.parent)
    return config_to_params(load_config(p)), str(p)


def load_grid(path) -> Grid:
    """Read and check a grid file; an InputError names the file and the key at fault."""
    import yaml
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: grid file not found")
    try:
        doc = yaml.safe_load(path.read_text())
    except yaml.YAMLError as e:
        raise InputError(f"{path}: not valid YAML: {str(e).splitlines()[0]}") from None
    if not isinstance(doc, dict):
        raise InputError(f"{path}: expected a mapping with keys {list(GRID_KEYS)}")
    unknown = sorted(set(doc) - set(GRID_KEYS))
    if unknown:
        raise InputError(f"{path}: unknown key(s) {unknown} (known: {list(GRID_KEYS)})")
    inputs = doc.get("inputs")
    if not isinstance(inputs, list) or not inputs:
        raise InputError(f"{path}: inputs: expected a non-empty list")
    specs = [_parse_input(it, f"{path}: inputs[{i}]") for i, it in enumerate(inputs)]
    labels = [s.label for s in specs]
    dup = sorted({x for x in labels if labels.count(x) > 1})
    if dup:
        raise InputError(f"{path}: inputs: {dup} appear more than once (give each a distinct 'name')")
    fes = doc.get("frontends", ["fpc_net"])
    fes = [fes] if isinstance(fes, str) else fes
    if not isinstance(fes, list) or not fes or any(f not in FRONTENDS for f in fes) or len(set(fes)) < len(fes):
        raise InputError(f"{path}: frontends: expected a list of distinct names from {FRONTENDS}, got {fes!r}")
    try:
        base, where = _base_params(path, doc.get("config"))
    except InputError as e:
        raise InputError(f"{path}: config: {e}") from None
    settings = doc.get("settings") or {}
    if not isinstance(settings, dict):
        raise InputError(f"{path}: settings: expected a mapping of dotted names to lists of values")
    grid_settings = {}
    for name, values in settings.items():
        if name == "frontend":
            raise InputError(f"{path}: settings.frontend: list the front ends under 'frontends:'")
        if name not in base:
            raise InputError(f"{path}: settings: unknown setting '{name}' (dotted names such as "
                             f"'keypoints.top_k'; see config/fpc_vo.yaml)")
        values = values if isinstance(values, list) else [values]
        if not values:
            raise InputError(f"{path}: settings.{name}: expected at least one value")
        for v in values:  # each value checked alone, so the error names it
            params_to_config({**base, name: v}, f"{path}: settings")
        grid_settings[name] = values
    data_root = resolve_data(str(doc.get("data_root", ".")), path.parent).resolve()
    gname = doc.get("name") or path.stem
    return Grid(path, str(gname), specs, list(fes), grid_settings, base, where, data_root)


def expand(grid: Grid, out_dir) -> list[Cell]:
    """Every cell of the grid (inputs x front ends x settings product) with its cache key."""
    version = code_version()
    input_cache = str(Path(out_dir).resolve() / "inputs")
    shas: dict[str, str] = {}
    cells = []
    names = list(grid.settings)
    for spec in grid.inputs:
        ident = {**spec.spec(), "fingerprint": "generated" if spec.kind == "generated"
                 else fingerprint(resolve_data(spec.path, grid.data_root))}
        input_key = _hash(ident)[:16]
        for fe in grid.frontends:
            for values in itertools.product(*(grid.settings[n] for n in names)):
                overrides = tuple(zip(names, values))
                cfg = params_to_config({**grid.base_params, **dict(overrides), "frontend": fe}, str(grid.path))
                params = config_to_params(cfg)
                sha = None
                if fe == "fpc_net":
                    mf = model_file(params, grid.data_root)
                    if str(mf) not in shas:
                        if not mf.is_file():
                            raise InputError(f"{grid.path}: model_path {params['model_path']!r}: {mf} not found")
                        shas[str(mf)] = _sha256_file(mf)
                    sha = shas[str(mf)]
                key = _hash({"input": ident, "frontend": fe, "params": params, "model_sha256": sha,
                             "code_version": version})[:20]
                cells.append(Cell(len(cells), spec, fe, overrides, params, key, sha, version, str(grid.data_root),
                                  input_key, input_cache))
    return cells


# --- on the worker -------------------------------------------------------------------------------
def check_worker(task: dict) -> Path:
    """The worker's data root, after checking its code and (FPC-Net) model are the driver's."""
    mine = code_version()
    if mine != task["code_version"]:
        raise InputError(f"code version on this worker {mine} differs from the driver's {task['code_version']} "
                         "(install the same fpc_ros and libraries on every node)")
    root = Path(os.environ.get(DATA_ENV) or task["data_root"])
    if task["model_sha256"]:
        mf = model_file(task["params"], root)
        if not mf.is_file():
            raise InputError(f"model {mf}: not found on this worker")
        sha = _sha256_file(mf)
        if sha != task["model_sha256"]:
            raise InputError(f"model {mf}: SHA-256 {sha[:12]} differs from the driver's {task['model_sha256'][:12]}")
    return root


def _convert(spec: InputSpec, src: Path, out: Path) -> None:
    """fpc_convert's own main, so the bag is the one `fpc_convert KIND SRC OUT` writes."""
    from fpc_ros.datasets import convert
    argv = [spec.kind, str(src), str(out), "--no-progress", "--start", str(spec.start)]
    argv += ["--count", str(spec.count)] if spec.count is not None else []
    argv += ["--sequence", spec.sequence] if spec.sequence else []
    err = io.StringIO()
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
        rc = convert.main(argv)
    if rc != 0:
        lines = err.getvalue().strip().splitlines()
        raise DatasetError((lines[-1].removeprefix("error: ") if lines else f"fpc_convert exited with {rc}"))


def prepare_input(task: dict, data_root: Path) -> Path:
    """The bag a cell evaluates: a bag input as it is; a folder or generated sequence converted once per
    machine into the input cache (locked, so workers sharing a machine convert it once)."""
    import fcntl
    spec = InputSpec(**{**task["input"], "generated": tuple(tuple(x) for x in task["input"]["generated"])})
    if spec.kind == "bag":
        bag = resolve_data(spec.path, data_root)
        if not bag.exists():
            raise DatasetError(f"bag {bag}: not found")
        return bag
    if spec.kind != "generated":
        src = resolve_data(spec.path, data_root)
        if not src.is_dir():
            raise DatasetError(f"{spec.kind} folder {src}: not found")
    cache = Path(os.environ.get(INPUT_CACHE_ENV) or task["input_cache"])
    check_output_dir(cache, "sweep input cache")
    bag = cache / task["input_key"] / "bag"
    with open(cache / f"{task['input_key']}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not bag.exists():  # write_bag renames a finished bag into place: present means whole
            bag.parent.mkdir(exist_ok=True)
            if spec.kind == "generated":
                from fpc_ros.datasets.bag import write_bag
                from fpc_ros.datasets.synthetic import SyntheticConfig, render_sequence
                write_bag(render_sequence(SyntheticConfig(**dict(spec.generated))), bag)
            else:
                _convert(spec, src, bag)
    return bag


def one_line(e: BaseException) -> str:
    """An exception as the one line a table cell holds."""
    text = " ".join(str(e).split()) or "(no message)"
    return text if isinstance(e, FpcError) else f"{type(e).__name__}: {text}"


def cell_yaml(params: dict) -> str:
    """The cell's settings as an fpc_vo params file: ``fpc_eval offline BAG --config`` it to rerun the cell."""
    import yaml
    nested: dict = {}
    for name, value in params.items():
        *parents, leaf = name.split(".")
        d = nested
        for p in parents:
            d = d.setdefault(p, {})
        d[leaf] = value
    return yaml.safe_dump({"fpc_vo": {"ros__parameters": nested}}, sort_keys=False)


def run_task(task: dict, evaluate_fn) -> dict:
    """One cell on a worker: check it, get its bag, write its params file and run
    ``evaluate_fn(bag, report_dir, frontend, config_path)`` (fpc_eval offline's report in report_dir).
    Any error becomes the cell's one-line error: the sweep goes on."""
    import tempfile
    import time
    import traceback
    t0, c0 = time.perf_counter(), time.process_time()
    on_worker = True  # until the bag is there, an error is this worker's (code, model, data), not the cell's
    try:
        root = check_worker(task)
        bag = prepare_input(task, root)
        on_worker = False
        t1 = time.perf_counter()
        params = dict(task["params"])
        if params.get("model_path"):
            params["model_path"] = str(model_file(params, root))
        with tempfile.TemporaryDirectory(prefix="fpc_sweep_") as tmp:
            cfg = write_text_atomic(Path(tmp) / "config.yaml", cell_yaml(params))
            report = Path(tmp) / "report"
            evaluate_fn(bag, report, task["frontend"], cfg)
            names = ["results.json", "results.md", f"offline_{task['frontend']}.tum"]
            files = {n: (report / n).read_text() for n in names if (report / n).is_file()}
            files["config.yaml"] = cfg.read_text()
        doc = json.loads(files["results.json"])
        run = doc["runs"][0]
        t2 = time.perf_counter()
        return {"key": task["key"], "status": "ok", "error": None, "sequence": doc["sequence"], "bag": str(bag),
                "run": {k: run.get(k) for k in ("frames", "in_bag", "wall_s", "counters", "notes", "metrics")},
                "prepare_s": t1 - t0, "eval_s": t2 - t1, "cell_s": t2 - t0, "cpu_s": time.process_time() - c0,
                "cache": True,
                "host": os.uname().nodename, "pid": os.getpid(), "files": files}
    except Exception as e:  # noqa: BLE001 - recorded with its one line; the traceback kept for a bug
        rec = failed_record(task, one_line(e), time.perf_counter() - t0, cache=not on_worker)
        if not isinstance(e, FpcError):
            rec["traceback"] = traceback.format_exc()
        return rec


def failed_record(task: dict, error: str, cell_s: float = 0.0, cache: bool = True) -> dict:
    """The record of a cell that did not finish. ``cache`` False: the worker, not the cell, failed (it died, or
    lacks the data, model or code), so the record is not cached and the next run tries the cell again."""
    return {"key": task["key"], "status": "failed", "error": error, "cell_s": cell_s, "cache": cache,
            "host": os.uname().nodename, "pid": os.getpid()}

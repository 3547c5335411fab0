"""Shared fixtures, and the rule that a test never skips silently.

Real data lives in ../shared/data (read-only; $FPC_SHARED_DATA overrides). A test that cannot run
because its data or a dependency (rclpy, torch, onnx, the shipped model, root-free fault injection ...)
is missing FAILS, naming what is missing: a suite that passes has run every test. To let such tests
skip instead, opt out explicitly: FPC_ALLOW_MISSING_DATA=1 in the environment, or pytest's
--allow-missing option; the skip reasons are then listed in the summary (launch_scripts/test.sh
passes -rsxX) and the report header says that skips are allowed.

Generated sequences (fpc_ros.datasets.synthetic), rendered once per session and shared:
  car_seq_small / drone_seq_small   40 frames, car 620x188 (KITTI aspect), drone 376x240 (raw, distorted)
  render_cached(kind, **cfg)        any SyntheticConfig; the same parameters give the same object
  write_cached(kind, layout=None, **cfg) -> Path of the sequence written in the KITTI / EuRoC layout
Sequences keep their rendered frames in memory, so iterating them again costs nothing.
"""
import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


#: set to 1 to let tests whose data or dependency is missing skip instead of fail
ALLOW_MISSING_ENV = "FPC_ALLOW_MISSING_DATA"
ALLOW_MISSING_OPTION = "--allow-missing"


def pytest_addoption(parser):
    parser.addoption(ALLOW_MISSING_OPTION, action="store_true", default=False,
                     help=f"let a test whose real data or dependency is missing skip instead of fail "
                          f"(same as {ALLOW_MISSING_ENV}=1)")


def missing_allowed(config) -> bool:
    """True when the user opted out of failing on missing data or dependencies."""
    return os.environ.get(ALLOW_MISSING_ENV, "") == "1" or bool(config.getoption(ALLOW_MISSING_OPTION, False))


def pytest_report_header(config):
    if missing_allowed(config):
        return f"missing data or dependencies: tests SKIP ({ALLOW_MISSING_ENV}=1 or {ALLOW_MISSING_OPTION})"
    return f"missing data or dependencies: tests FAIL (opt out: {ALLOW_MISSING_ENV}=1 or {ALLOW_MISSING_OPTION})"


def _skip_reason(longrepr) -> str:
    if isinstance(longrepr, tuple) and len(longrepr) == 3:
        return str(longrepr[2]).removeprefix("Skipped: ")
    return str(longrepr)


def _fail_instead(rep) -> None:
    rep.outcome = "failed"
    rep.longrepr = (f"skipped without an opt-out: {_skip_reason(rep.longrepr)}. Provide the missing data or "
                    f"dependency, or set {ALLOW_MISSING_ENV}=1 (or pass {ALLOW_MISSING_OPTION}) to let it skip")


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    """A skip (skip(), skipif, importorskip) is a failure unless the user opted out; xfail is untouched."""
    outcome = yield
    rep = outcome.get_result()
    if rep.skipped and not hasattr(rep, "wasxfail") and not missing_allowed(item.config):
        _fail_instead(rep)


@pytest.hookimpl(hookwrapper=True)
def pytest_make_collect_report(collector):
    """... and so is a whole module skipped at import (a module-level importorskip)."""
    outcome = yield
    rep = outcome.get_result()
    if rep.skipped and not missing_allowed(collector.config):
        _fail_instead(rep)


def shared_data_dir() -> Path:
    """../shared/data beside the repository, or $FPC_SHARED_DATA."""
    return Path(os.environ.get("FPC_SHARED_DATA", REPO.parent / "shared" / "data"))


@pytest.fixture(scope="session")
def shared_data() -> Path:
    d = shared_data_dir()
    if not d.is_dir():
        pytest.skip(f"real data folder {d} is absent (FPC_SHARED_DATA names another)")
    return d


#: default sizes of the small generated sequences
SMALL = {"car": dict(n_frames=40, width=620, height=188), "drone": dict(n_frames=40, width=376, height=240)}


def _key(kind, kw):
    return (kind,) + tuple(sorted(kw.items()))


@pytest.fixture(scope="session")
def render_cached():
    """Factory: render_cached(kind, **SyntheticConfig fields) -> SyntheticSequence, cached per session."""
    from fpc_ros.datasets.synthetic import SyntheticConfig, render_sequence

    cache = {}

    def get(kind: str, **kw):
        k = _key(kind, kw)
        if k not in cache:
            cache[k] = render_sequence(SyntheticConfig(kind=kind, **kw))
        return cache[k]

    return get


@pytest.fixture(scope="session")
def write_cached(render_cached, tmp_path_factory):
    """Factory: write_cached(kind, layout=None, **cfg) -> folder with the sequence in that layout (cached)."""
    from fpc_ros.datasets.synthetic import write_sequence

    root = tmp_path_factory.mktemp("synthetic")
    cache = {}

    def get(kind: str, layout: str | None = None, **kw):
        k = _key(kind, dict(kw, _layout=layout))
        if k not in cache:
            out = root / f"{kind}_{layout or 'default'}_{len(cache)}"
            cache[k] = write_sequence(render_cached(kind, **kw), out, layout)
        return cache[k]

    return get


@pytest.fixture(scope="session")
def car_seq_small(render_cached):
    """40 frames of the car preset at 620x188, seed 0, no noise."""
    return render_cached("car", **SMALL["car"])


@pytest.fixture(scope="session")
def drone_seq_small(render_cached):
    """40 frames of the drone preset at 376x240 (raw, radtan distortion), seed 0, no noise."""
    return render_cached("drone", **SMALL["drone"])

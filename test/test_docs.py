"""The documents a user works from: the commands they name exist and answer --help, and no document,
comment or test name speaks of the order in which the work was done or of files outside the repository.

Commands are read from README.md and docs/**/*.md: console scripts (a code span or code-block line that
starts with an ``fpc_*`` name) must be entry points in setup.py, and every ``python -m fpc_ros.*`` module
must exist; each is run once with --help in a subprocess of this interpreter and must exit 0. Relative
Markdown links in README.md and docs/ must point to files that exist.

Paths outside the repository: the real data is not redistributed, so ``../shared/data`` (the default of
``$FPC_SHARED_DATA``, see test/conftest.py) is the one outside location the project may name, in code
and in commands. Every other one is refused: ``/tmp/``, absolute ``/work/`` or ``/home/`` paths, and
anything under ``../shared/`` other than ``data``.
"""
from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
#: folders that are not the project's text (virtual environment, outputs, builds, caches)
SKIP_DIRS = {".git", ".venv", "out", "build", "install", "log", "cache", "runs", "__pycache__", ".pytest_cache",
             ".ruff_cache", "node_modules", "shared"}
SCANNED_SUFFIXES = {".md", ".py", ".yaml", ".sh"}

#: identifiers that start like a console script but are not one (models, the package)
NOT_COMMANDS = {"fpc_net", "fpc_net_paper", "fpc_ros"}

_ORDINAL = r"(?:first|second|third|fourth|fifth|sixth|seventh|eighth|ninth|tenth|next|last|previous|this|that|earlier|later)"
#: run-order words: "the fifth session", "fifth-session model", "the session's run", "issue 15 item 4"
RUN_ORDER = [re.compile(rf"\b{_ORDINAL}[- ]sessions?\b", re.I),
             re.compile(r"\bsession(?:'s|s')", re.I),
             re.compile(r"\bissue \d+,? items? \d+", re.I)]
#: paths outside the repository
OUTSIDE = [re.compile(r"/tmp/"),
           re.compile(r"(?<![\w.~])/(?:work|home)/"),
           re.compile(r"\.\./shared/(?!data\b)")]


def _project_files() -> list[Path]:
    out = []
    for p in REPO.rglob("*"):
        rel = p.relative_to(REPO)
        if any(part in SKIP_DIRS or part.endswith(".egg-info") for part in rel.parts[:-1]):
            continue
        if p.is_file() and p.suffix in SCANNED_SUFFIXES and p != Path(__file__).resolve():
            out.append(p)
    return sorted(out)


def _docs() -> list[Path]:
    return [REPO / "README.md"] + sorted((REPO / "docs").rglob("*.md"))


def _console_scripts() -> dict[str, str]:
    """setup.py's console scripts: name -> 'module:function'."""
    text = (REPO / "setup.py").read_text()
    return dict(re.findall(r'"(fpc_\w+)\s*=\s*([\w.]+:\w+)"', text))


def _named_commands() -> tuple[set[str], set[str]]:
    """(console script names, python -m modules) named in README.md and docs/."""
    scripts, modules = set(), set()
    for doc in _docs():
        text = doc.read_text()
        spans = re.findall(r"`([^`\n]+)`", text)
        block_lines = [ln for block in re.findall(r"```[^\n]*\n(.*?)```", text, re.S) for ln in block.splitlines()]
        for piece in spans + block_lines:
            m = re.match(r"\s*(fpc_[a-z_]+)(?=\s|$)", piece)
            if m and m.group(1) not in NOT_COMMANDS:
                scripts.add(m.group(1))
        modules.update(re.findall(r"python -m (fpc_ros(?:\.\w+)+)", text))
    return scripts, modules


SCRIPTS, MODULES = _named_commands()


def test_the_docs_name_commands():
    assert {"fpc_vo", "fpc_eval", "fpc_bench_vo"} <= SCRIPTS, SCRIPTS
    assert "fpc_ros.eval.sequence_drift" in MODULES, MODULES


@pytest.mark.parametrize("name", sorted(SCRIPTS))
def test_a_named_console_script_exists_and_answers_help(name):
    entry = _console_scripts().get(name)
    assert entry, f"{name}: named in the docs but not a console script in setup.py"
    module, func = entry.split(":")
    code = f"import sys; from {module} import {func}; sys.exit({func}(['--help']))"
    r = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, f"{name} --help: exit {r.returncode}: {r.stderr[-500:]}"
    assert "usage" in r.stdout.lower(), f"{name} --help printed no usage: {r.stdout[:200]}"


@pytest.mark.parametrize("module", sorted(MODULES))
def test_a_named_module_exists_and_answers_help(module):
    path = REPO / Path(*module.split("."))
    assert path.with_suffix(".py").is_file() or (path / "__main__.py").is_file(), \
        f"python -m {module}: named in the docs, no such module in the repository"
    r = subprocess.run([sys.executable, "-m", module, "--help"], cwd=REPO, capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, f"python -m {module} --help: exit {r.returncode}: {r.stderr[-500:]}"


def test_the_docs_link_to_files_that_exist():
    bad = []
    for doc in _docs():
        for target in re.findall(r"\]\(([^)\s]+)\)", doc.read_text()):
            path = target.split("#")[0]
            if not path or re.match(r"[a-z]+:", path):
                continue
            if not (doc.parent / path).exists():
                bad.append(f"{doc.relative_to(REPO)}: ({target})")
    assert not bad, "links to missing files:\n" + "\n".join(bad)


def _offences(patterns) -> list[str]:
    bad = []
    for p in _project_files():
        for i, line in enumerate(p.read_text(errors="replace").splitlines(), 1):
            for pat in patterns:
                m = pat.search(line)
                if m:
                    bad.append(f"{p.relative_to(REPO)}:{i}: '{m.group(0)}': {line.strip()[:120]}")
    return bad


def test_no_text_speaks_of_the_order_the_work_was_done_in():
    bad = _offences(RUN_ORDER)
    assert not bad, f"{len(bad)} run-order references (say what the code does and why; history goes to " \
                    "git messages):\n" + "\n".join(bad)


def test_no_text_names_a_path_outside_the_repository():
    bad = _offences(OUTSIDE)
    assert not bad, f"{len(bad)} paths outside the repository (real data: ../shared/data only):\n" + "\n".join(bad)


@pytest.mark.parametrize("text, rule", [
    ("as in the fifth session", RUN_ORDER), ("the sixth-session model", RUN_ORDER),
    ("this session's run", RUN_ORDER), ("issue 15 item 4", RUN_ORDER), ("Seventh session: KITTI", RUN_ORDER),
    ("scripts in /tmp/w/", OUTSIDE), ("see ../shared/STYLE.md", OUTSIDE), ("/work/main/cache", OUTSIDE),
])
def test_the_rules_catch_what_they_are_for(text, rule):
    assert any(p.search(text) for p in rule)


@pytest.mark.parametrize("text, rule", [
    ("rendered once per session and shared", RUN_ORDER), ("ort.InferenceSession(path)", RUN_ORDER),
    ("the first frame after a reset", RUN_ORDER), ("issue 15's bound", RUN_ORDER),
    ("--data ../shared/data/kitti", OUTSIDE), ('mktemp -d "${TMPDIR:-/tmp}/fpc.XXXX"', OUTSIDE),
    ("cd ~/ros2_ws/src", OUTSIDE),
])
def test_the_rules_leave_ordinary_text_alone(text, rule):
    assert not any(p.search(text) for p in rule)

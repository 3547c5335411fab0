"""Atomic file writes: through a temp file in the target's folder, renamed over it, so a reader
never sees a half-written file and a failed write leaves nothing behind. Files get the mode the
umask gives (like open()), not mkstemp's 0600. ``check_output_dir`` / ``check_output_file`` check
an output location before any work starts."""
from __future__ import annotations

import errno
import os
import tempfile
from pathlib import Path

from fpc_ros.errors import DatasetError


def current_umask() -> int:
    """The process umask (read without changing it where /proc allows)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    m = os.umask(0o022)
    os.umask(m)
    return m


def check_output_dir(folder: str | os.PathLike, what: str) -> Path:
    """Create ``folder`` (parents too, umask modes) and check it is writable; DatasetError naming
    ``what`` (the output it is for) otherwise."""
    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise DatasetError(f"{what}: {folder} exists and is not a folder") from None
    except OSError as e:
        raise DatasetError(f"{what}: cannot create folder {folder}: {e.strerror or e}") from None
    if not folder.is_dir():
        raise DatasetError(f"{what}: {folder} exists and is not a folder")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise DatasetError(f"{what}: folder {folder} is not writable (read-only file system or permissions)")
    try:  # os.access does not see a read-only mount for root: try for real
        fd, probe = tempfile.mkstemp(prefix=".fpc-write-check-", dir=folder)
        os.close(fd)
        os.unlink(probe)
    except OSError as e:
        kind = "read-only file system" if e.errno == errno.EROFS else (e.strerror or str(e))
        raise DatasetError(f"{what}: folder {folder} is not writable ({kind})") from None
    return folder


def check_output_file(path: str | os.PathLike, what: str, overwrite: bool = True) -> Path:
    """Check that ``path`` can be written (its folder writable, not an existing folder, and absent
    unless ``overwrite``) before the work that produces it starts."""
    path = Path(path)
    if path.is_dir():
        raise DatasetError(f"{what}: {path} is a folder, expected a file path")
    if path.exists() and not overwrite:
        raise DatasetError(f"{what}: {path} exists (give a new path)")
    check_output_dir(path.parent, what)
    return path


def write_bytes_atomic(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` (parents created) atomically; returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.fchmod(fd, 0o666 & ~current_umask())
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def write_text_atomic(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically; returns the path."""
    return write_bytes_atomic(path, text.encode("utf-8"))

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


#: the file a folder output of this project carries (a rendered dataset): ``--overwrite`` replaces a
#: folder only when it holds this file or is a rosbag2 bag (metadata.yaml and its storage files)
OUTPUT_MARKER = ".fpc_output"
#: storage files of a rosbag2 bag
BAG_STORAGE_SUFFIXES = (".mcap", ".db3")


def check_not_overlapping(out: str | os.PathLike, sources, what: str) -> None:
    """DatasetError when ``out`` (symlinks resolved) is one of ``sources``, holds one, or lies inside one."""
    o = Path(os.path.realpath(out))
    for src in sources:
        s = Path(os.path.realpath(src))
        rel = ("is" if o == s else "contains" if o in s.parents else "lies inside" if s in o.parents else None)
        if rel:
            raise DatasetError(f"{what}: the output {out} {rel} the source {src}; give an output path outside it")


def _bag_files(folder: Path) -> set[str] | None:
    """The names a rosbag2 bag folder may hold (metadata.yaml and its storage files), None if not a bag."""
    if not (folder / "metadata.yaml").is_file():
        return None
    names = {"metadata.yaml"}
    try:
        import yaml
        info = (yaml.safe_load((folder / "metadata.yaml").read_text()) or {}).get("rosbag2_bagfile_information") or {}
        names.update(str(p) for p in info.get("relative_file_paths") or ())
    except Exception:  # noqa: BLE001 - an unreadable metadata.yaml: the storage suffixes still tell
        pass
    return names


def check_replaceable(out: str | os.PathLike, what: str) -> None:
    """Before ``--overwrite`` deletes ``out``: DatasetError unless it is a folder this project wrote: a
    rosbag2 bag (only metadata.yaml and its storage files, or storage files alone as a killed recorder
    leaves them; no sub-folder), a folder holding OUTPUT_MARKER, or an empty folder. A file or a
    symbolic link is never replaced."""
    out = Path(out)
    if not (out.exists() or out.is_symlink()):
        return
    why = None
    if out.is_symlink():
        why = "it is a symbolic link"
    elif not out.is_dir():
        why = "it is a file, not a folder"
    elif not (out / OUTPUT_MARKER).is_file():
        entries = sorted(out.iterdir())
        allowed = _bag_files(out) or set()  # no metadata.yaml: a recording cut off by a kill is storage files only
        other = [e.name for e in entries if e.is_symlink() or not e.is_file()
                 or not (e.name in allowed or e.name.endswith(BAG_STORAGE_SUFFIXES))]
        if other and len(other) == len(entries) and "metadata.yaml" not in allowed:
            why = f"it holds no metadata.yaml and no {OUTPUT_MARKER}"
        elif other:
            why = f"it holds {other[0]!r}, which is not a file of the bag" + (
                f" (and {len(other) - 1} more)" if len(other) > 1 else "")
    if why:
        raise DatasetError(f"{what}: --overwrite replaces only a folder this tool wrote (a rosbag2 bag, or one "
                           f"holding {OUTPUT_MARKER}), and {out} is not one: {why}; remove it yourself or give a new path")


def write_marker(folder: str | os.PathLike, tool: str) -> None:
    """Leave OUTPUT_MARKER in ``folder``: ``tool`` wrote it, so a later ``--overwrite`` may replace it."""
    write_text_atomic(Path(folder) / OUTPUT_MARKER, f"written by {tool}; --overwrite may replace this folder\n")

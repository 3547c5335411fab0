"""The stereo sequence every reader returns, and the small I/O helpers readers and writers share.

A ``StereoSequence`` is a calibration, N strictly increasing stamps, an optional ground
truth for some or all of those stamps, and a way to load the images of frame i. Images are
loaded lazily: a KITTI sequence of 1000 frames costs nothing until it is iterated.
"""
from __future__ import annotations

import logging
import os
import shutil
import tempfile
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from decimal import ROUND_HALF_EVEN, Decimal, InvalidOperation
from pathlib import Path

import cv2
import numpy as np

from fpc_ros.core.calibration import StereoCalibration
from fpc_ros.core.geometry import Trajectory
from fpc_ros.errors import DatasetError

log = logging.getLogger("fpc_ros.datasets")

#: largest int64: stamps in ns are int64 (numpy, ROS time)
INT64_MAX = 2 ** 63 - 1
#: PNG compression used by the writers: lossless at any level; 1 is the fastest
PNG_COMPRESSION = 1

LoadPair = Callable[[int], tuple[np.ndarray, np.ndarray]]
IterPairs = Callable[[int, int], Iterator[tuple[np.ndarray, np.ndarray]]]


@dataclass
class StereoSequence:
    """A stereo sequence: calibration, stamps, optional ground truth, lazily loaded frames.

    stamps_ns (N,) int64, strictly increasing. ground_truth holds T_world_cam of the LEFT
    camera optical frame (raw cam0) at a subset of stamps_ns (all of them, unless the reader
    reported in ``skipped`` why some frames have none). Images are (H, W) uint8 grey.
    Frame access: ``load_pair(i) -> (left, right)`` (random access) and/or
    ``iter_pairs(start, stop)`` (sequential, e.g. a bag); at least one must be given.
    """

    name: str
    calib: StereoCalibration
    stamps_ns: np.ndarray
    ground_truth: Trajectory | None = None
    skipped: list[str] = field(default_factory=list)
    load_pair: LoadPair | None = field(default=None, repr=False)
    iter_pairs: IterPairs | None = field(default=None, repr=False)

    def __post_init__(self):
        s = np.asarray(self.stamps_ns)
        if s.ndim != 1 or (s.size and not np.issubdtype(s.dtype, np.integer)):
            raise DatasetError(f"{self.name}: stamps_ns must be a 1-D integer array (ns), got {s.dtype} {s.shape}")
        s = s.astype(np.int64)
        check_increasing(s, f"{self.name}: stamps_ns")
        self.stamps_ns = s
        if self.ground_truth is not None:
            missing = np.setdiff1d(self.ground_truth.stamps_ns, s)
            if missing.size:
                raise DatasetError(
                    f"{self.name}: {missing.size} ground-truth stamps are not frame stamps "
                    f"(first {int(missing[0])} ns); ground truth must be given at frame stamps")
        if self.load_pair is None and self.iter_pairs is None:
            raise DatasetError(f"{self.name}: a StereoSequence needs load_pair or iter_pairs to load images")

    def __len__(self) -> int:
        return int(self.stamps_ns.shape[0])

    def frames(self, start: int = 0, count: int | None = None) -> Iterator[tuple[int, np.ndarray, np.ndarray]]:
        """Yield (stamp_ns, left, right) for frames start .. start+count-1; images (H, W) uint8."""
        start, stop = self.index_range(start, count)
        pairs = (self.iter_pairs(start, stop) if self.iter_pairs is not None
                 else (self.load_pair(i) for i in range(start, stop)))
        w, h = self.calib.image_size
        i = start
        for left, right in pairs:
            if i >= stop:
                break
            for side, img in (("left", left), ("right", right)):
                if not isinstance(img, np.ndarray) or img.dtype != np.uint8 or img.shape != (h, w):
                    got = f"{img.dtype} {img.shape}" if isinstance(img, np.ndarray) else type(img).__name__
                    raise DatasetError(f"{self.name} frame {i} (stamp {int(self.stamps_ns[i])} ns): {side} "
                                       f"image is {got}, expected uint8 ({h}, {w}) from the calibration")
            yield int(self.stamps_ns[i]), left, right
            i += 1
        if i < stop:
            raise DatasetError(f"{self.name}: image source ended at frame {i}, expected {stop} frames")

    def index_range(self, start: int = 0, count: int | None = None) -> tuple[int, int]:
        """(start, stop) frame indices of frames start .. start+count-1, clipped to the sequence."""
        n = len(self)
        if not 0 <= int(start) <= n:
            raise DatasetError(f"{self.name}: start={start} is outside the sequence's 0..{n} frames")
        if count is not None and int(count) < 0:
            raise DatasetError(f"{self.name}: count={count} must be >= 0")
        stop = n if count is None else min(n, int(start) + int(count))
        return int(start), stop

    def ground_truth_range(self, start: int = 0, count: int | None = None) -> Trajectory | None:
        """The ground-truth poses whose stamps fall in frames start .. start+count-1 (None without GT)."""
        if self.ground_truth is None:
            return None
        a, b = self.index_range(start, count)
        if a == b:
            return Trajectory(np.zeros(0, np.int64), np.zeros((0, 4, 4)))
        g = self.ground_truth
        keep = (g.stamps_ns >= self.stamps_ns[a]) & (g.stamps_ns <= self.stamps_ns[b - 1])
        return Trajectory(g.stamps_ns[keep], g.T_world_cam[keep])


def in_memory_sequence(name: str, calib: StereoCalibration, stamps_ns, lefts, rights,
                       ground_truth: Trajectory | None = None, skipped: list[str] | None = None) -> StereoSequence:
    """A StereoSequence over images held in lists (N of (H, W) uint8 each)."""
    lefts, rights = list(lefts), list(rights)
    if not len(lefts) == len(rights) == len(stamps_ns):
        raise DatasetError(f"{name}: {len(stamps_ns)} stamps but {len(lefts)} left and {len(rights)} right images")
    return StereoSequence(name, calib, np.asarray(stamps_ns, dtype=np.int64), ground_truth, list(skipped or []),
                          load_pair=lambda i: (lefts[i], rights[i]))


# --- checks and parsing ---------------------------------------------------------------------
def check_increasing(stamps_ns: np.ndarray, where: str, lines: Iterable[int] | None = None) -> None:
    """Raise DatasetError at the first stamp that is not greater than the one before it."""
    s = np.asarray(stamps_ns, dtype=np.int64)
    bad = np.nonzero(np.diff(s) <= 0)[0]
    if bad.size:
        k = int(bad[0]) + 1
        line = list(lines)[k] if lines is not None else None
        at = f" line {line}" if line is not None else f" entry {k}"
        raise DatasetError(f"{where}{at}: timestamp {int(s[k])} is not greater than the previous "
                           f"{int(s[k - 1])}; timestamps must be strictly increasing")


def parse_float(text: str, path: Path, line: int, what: str) -> float:
    """float(text), or a DatasetError naming the file, line and the field expected."""
    try:
        v = float(text)
    except ValueError:
        raise DatasetError(f"{path} line {line}: '{text}' is not a number (expected {what})") from None
    if not np.isfinite(v):
        raise DatasetError(f"{path} line {line}: '{text}' is not finite (expected {what})")
    return v


def parse_floats(tokens: list[str], n: int, path: Path, line: int, what: str) -> np.ndarray:
    """Exactly n numbers from tokens, else a DatasetError naming file, line and what was expected."""
    if len(tokens) != n:
        raise DatasetError(f"{path} line {line}: expected {n} numbers for {what}, got {len(tokens)}")
    return np.array([parse_float(t, path, line, what) for t in tokens])


def seconds_to_ns(text: str, path: Path, line: int) -> int:
    """A decimal number of seconds ('1.044989e-01') -> integer ns, rounded half-even exactly (no float)."""
    try:
        d = Decimal(text.strip())
    except InvalidOperation:
        raise DatasetError(f"{path} line {line}: '{text.strip()}' is not a number (expected a time in seconds)") from None
    if not d.is_finite():
        raise DatasetError(f"{path} line {line}: '{text.strip()}' is not finite (expected a time in seconds)")
    if abs(d) > Decimal(INT64_MAX) / 1_000_000_000:
        raise DatasetError(f"{path} line {line}: time {text.strip()} s is beyond the int64 nanosecond range "
                           f"(+-{INT64_MAX // 1_000_000_000} s, the year 2262)")
    return int((d * 1_000_000_000).quantize(Decimal(1), rounding=ROUND_HALF_EVEN))


def ns_to_seconds(stamp_ns: int) -> str:
    """Integer ns -> an exact decimal string of seconds ('0.104498900'), which seconds_to_ns inverts."""
    s = int(stamp_ns)
    sign = "-" if s < 0 else ""
    s = abs(s)
    return f"{sign}{s // 1_000_000_000}.{s % 1_000_000_000:09d}"


def parse_int(text: str, path: Path, line: int, what: str) -> int:
    """int(text), or a DatasetError naming the file, line and the field expected."""
    try:
        v = int(text.strip())
    except ValueError:
        raise DatasetError(f"{path} line {line}: '{text.strip()}' is not an integer (expected {what})") from None
    if not -INT64_MAX - 1 <= v <= INT64_MAX:
        raise DatasetError(f"{path} line {line}: {text.strip()} is outside the int64 range (expected {what}; "
                           f"at most {INT64_MAX})")
    return v


def read_text(path: Path, what: str = "text") -> str:
    """A text file as str; bytes that are not UTF-8 (a damaged or binary file) become a DatasetError
    naming the line, column and byte instead of a UnicodeDecodeError."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as e:
        raise DatasetError(f"{path}: cannot read: {e.strerror or e}") from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        line = data.count(b"\n", 0, e.start) + 1
        col = e.start - (data.rfind(b"\n", 0, e.start) + 1) + 1
        raise DatasetError(f"{path} line {line}: byte 0x{data[e.start]:02x} at column {col} is not UTF-8 text "
                           f"(expected {what}); the file is damaged or not a text file") from None
    if "\x00" in text:
        line = text.count("\n", 0, text.index("\x00")) + 1
        raise DatasetError(f"{path} line {line}: holds a NUL byte (expected {what}); the file is damaged "
                           f"or not a text file")
    return text


# --- images ---------------------------------------------------------------------------------
def read_gray(path: Path) -> np.ndarray:
    """Read an 8-bit image as (H, W) uint8 grey (3-channel images are converted)."""
    if not path.is_file():
        raise DatasetError(f"{path}: image file not found")
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise DatasetError(f"{path}: cannot decode image (expected an 8-bit grey PNG)")
    if img.dtype != np.uint8:
        raise DatasetError(f"{path}: image is {img.dtype}, expected 8-bit grey")
    if img.ndim == 3 and img.shape[2] in (3, 4):
        img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY if img.shape[2] == 3 else cv2.COLOR_BGRA2GRAY)
    if img.ndim != 2:
        raise DatasetError(f"{path}: image has shape {img.shape}, expected (H, W) grey")
    return img


def image_size(path: Path) -> tuple[int, int]:
    """(width, height) of an image file."""
    img = read_gray(path)
    return img.shape[1], img.shape[0]


def write_png(path: Path, img: np.ndarray) -> None:
    """Write (H, W) uint8 as a lossless PNG."""
    img = np.asarray(img)
    if img.dtype != np.uint8 or img.ndim != 2:
        raise DatasetError(f"{path}: can only write (H, W) uint8 grey images, got {img.dtype} {img.shape}")
    ok, buf = cv2.imencode(".png", img, [cv2.IMWRITE_PNG_COMPRESSION, PNG_COMPRESSION])
    if not ok:
        raise DatasetError(f"{path}: PNG encoding failed")
    Path(path).write_bytes(buf.tobytes())  # an OSError (full disk) reaches the caller, cv2.imwrite would only say False


# --- atomic outputs -------------------------------------------------------------------------
@contextmanager
def atomic_dir(out: str | Path, overwrite: bool = False) -> Iterator[Path]:
    """Yield a fresh temporary folder OUT.tmp-xxxx beside ``out``; rename it to ``out`` on success.

    An existing ``out`` is a DatasetError unless overwrite=True, and then unless this project wrote
    it (``fpc_ros.core.fileio.check_replaceable``: the marker file every such folder gets); it is
    replaced only once the new output is complete. On any failure the temporary folder is removed.
    """
    from fpc_ros.core.fileio import check_output_dir, check_replaceable, current_umask, write_marker
    out = Path(out)
    if (out.exists() or out.is_symlink()) and not overwrite:
        raise DatasetError(f"{out}: output path exists (expected a new path; pass overwrite=True or --overwrite)")
    check_replaceable(out, str(out))  # overwrite: only a folder this project wrote (its marker) goes
    check_output_dir(out.parent, str(out))
    tmp = Path(tempfile.mkdtemp(prefix=f"{out.name}.tmp-", dir=out.parent))
    os.chmod(tmp, 0o777 & ~current_umask())  # the folder becomes OUT: the umask's mode, not mkdtemp's 0700
    try:
        try:
            yield tmp
            write_marker(tmp, "fpc_ros")  # a later overwrite may replace this folder
        except OSError as e:  # a full or failing disk while writing: nothing half-written stays
            raise DatasetError(f"{out}: cannot write: {e.strerror or e} (nothing was left at {out})") from None
        if out.exists() or out.is_symlink():
            if out.is_dir() and not out.is_symlink():
                shutil.rmtree(out)
            else:
                out.unlink()
        os.rename(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def as_frame_triples(frames, stamps_ns=None) -> Iterator[tuple[int, np.ndarray, np.ndarray]]:
    """Normalise writer input: (stamp_ns, left, right) triples, or (left, right) pairs plus stamps_ns."""
    if isinstance(frames, StereoSequence):
        yield from frames.frames()
        return
    stamps = None if stamps_ns is None else [int(s) for s in np.asarray(stamps_ns).reshape(-1)]
    k = -1
    for k, item in enumerate(frames):
        if len(item) == 3:
            s, left, right = item
            if stamps is not None and int(s) != stamps[k]:
                raise DatasetError(f"frame {k}: stamp {int(s)} differs from stamps_ns[{k}] = {stamps[k]}")
            yield int(s), left, right
        elif len(item) == 2:
            if stamps is None or k >= len(stamps):
                raise DatasetError(f"frame {k}: (left, right) pairs need stamps_ns with one stamp per frame")
            yield stamps[k], item[0], item[1]
        else:
            raise DatasetError(f"frame {k}: expected (stamp_ns, left, right) or (left, right), got {len(item)} items")
    if stamps is not None and k + 1 != len(stamps):
        raise DatasetError(f"{len(stamps)} stamps_ns given but {k + 1} frames")

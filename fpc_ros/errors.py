"""Errors raised by fpc_ros. Every message names the file, line, field or topic at fault."""


class FpcError(Exception):
    """Base class of every error fpc_ros raises on purpose."""


class DatasetError(FpcError):
    """A dataset folder, file or line is missing or malformed."""


class CalibrationError(FpcError):
    """A calibration is inconsistent (baseline, sizes, R/P pair, NaN...)."""


class InputError(FpcError):
    """An image, stamp or argument handed to the pipeline is unusable."""


class ModelError(FpcError):
    """A model file is missing, unreadable or has the wrong inputs/outputs."""


def number_arg(kind=float, lo=None, hi=None, *, lo_open: bool = False):
    """An argparse ``type=`` that accepts only finite numbers of ``kind`` in [lo, hi] (lo excluded when
    ``lo_open``): 'nan', 'inf' and out-of-range values stop the command at parse time (exit 2, one line)."""
    import argparse
    import math

    def parse(text: str):
        try:
            v = kind(text)
        except (TypeError, ValueError):
            raise argparse.ArgumentTypeError(
                f"expected {'an integer' if kind is int else 'a number'}, got {text!r}") from None
        if not math.isfinite(v):
            raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
        if lo is not None and (v < lo or (lo_open and v == lo)):
            raise argparse.ArgumentTypeError(f"must be {'>' if lo_open else '>='} {lo}, got {text!r}")
        if hi is not None and v > hi:
            raise argparse.ArgumentTypeError(f"must be <= {hi}, got {text!r}")
        return v

    parse.__name__ = kind.__name__
    return parse


def run_cli(body, argv=None) -> int:
    """The one runner of every console program's main (evo's entry_points): ``body(argv)`` returns the
    exit code; an FpcError it raises becomes one line ``error: <message>`` on stderr and exit code 2.
    Anything else is a bug and keeps its traceback."""
    import sys

    try:
        return body(argv)
    except FpcError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2


def cli_main(body):
    """``run_cli`` as a decorator: ``@cli_main`` over ``def main(argv=None) -> int`` makes it the
    console script's entry point (FpcError -> one line on stderr, exit code 2)."""
    import functools

    @functools.wraps(body)
    def main(argv=None) -> int:
        return run_cli(body, argv)

    return main


def path_arg(text: str):
    """An argparse ``type=`` for a path: an empty (or blank) value stops the command at parse time
    (``Path('')`` is the current folder, which no output or input option means)."""
    import argparse
    from pathlib import Path

    if not text.strip():
        raise argparse.ArgumentTypeError(f"expected a path, got an empty value {text!r}")
    return Path(text)


path_arg.__name__ = "path"


def name_arg(text: str) -> str:
    """An argparse ``type=`` for a name that becomes one path component (a sequence): letters, digits,
    '_', '-' and '.', 1-64 characters, not '.' or '..': it cannot lead out of the folder it names into."""
    import argparse
    import re

    if not re.fullmatch(r"[A-Za-z0-9_.-]{1,64}", text) or set(text) == {"."}:
        raise argparse.ArgumentTypeError(f"expected a plain name (letters, digits, '_', '-', '.'; no '/', "
                                         f"not '.' or '..'), got {text!r}")
    return text


name_arg.__name__ = "name"

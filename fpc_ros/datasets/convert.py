"""fpc_convert: KITTI, EuRoC or generated sequences -> a rosbag2 bag the node and the evaluator read.

Example:
  fpc_convert kitti ../shared/data/kitti kitti06 --sequence 06
  fpc_convert euroc ../shared/data/euroc/V1_01_easy v101 --storage sqlite3 --start 2 --count 10
  fpc_convert synthetic out/drone_seq drone_bag       # a folder written by fpc_render (either layout)
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from fpc_ros.datasets.bag import STORAGES, write_bag
from fpc_ros.datasets.base import StereoSequence
from fpc_ros.datasets.euroc import read_euroc
from fpc_ros.datasets.kitti import read_kitti, sequence_name
from fpc_ros.errors import DatasetError, cli_main, name_arg, number_arg, path_arg

#: how many skip reports the summary prints before it only counts
SHOW_SKIPPED = 5


def detect_layout(src: Path) -> str:
    """'euroc' when src holds mav0/, 'kitti' when it holds sequences/; else a DatasetError."""
    if (src / "mav0").is_dir() or (src.name == "mav0" and (src / "cam0").is_dir()):
        return "euroc"
    if (src / "sequences").is_dir():
        return "kitti"
    raise DatasetError(f"{src}: cannot tell the layout (expected mav0/ for EuRoC or sequences/ for KITTI)")


def default_sequence(src: Path) -> str:
    """The sequence to convert when --sequence is not given: the only one in SRC/sequences/, else '06'."""
    d = src / "sequences"
    seqs = sorted(p.name for p in d.iterdir() if p.is_dir()) if d.is_dir() else []
    if len(seqs) == 1:
        return seqs[0]
    if "06" in seqs:
        return "06"
    raise DatasetError(f"{d}: holds {len(seqs)} sequences ({', '.join(seqs) or 'none'}); pick one with --sequence")


def load_source(kind: str, src: Path, sequence: str | None) -> StereoSequence:
    """Read the source folder of the given kind ('kitti', 'euroc' or 'synthetic': auto-detected layout)."""
    if not src.is_dir():
        raise DatasetError(f"{src}: source folder not found")
    layout = detect_layout(src) if kind == "synthetic" else kind
    if layout == "euroc":
        return read_euroc(src)
    return read_kitti(src, sequence_name(sequence) if sequence is not None else default_sequence(src))


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="fpc_convert", description=__doc__.split("\n")[0],
                                epilog="\n".join(__doc__.split("\n")[2:]),
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("kind", choices=["kitti", "euroc", "synthetic"], help="source layout")
    p.add_argument("src", type=path_arg, help="KITTI root (holds sequences/), EuRoC root (holds mav0/), or a rendered folder")
    p.add_argument("out", type=path_arg, help="bag folder to create (must not exist unless --overwrite; never SRC, "
                                              "inside it or holding it)")
    p.add_argument("--storage", choices=sorted(STORAGES), default="mcap", help="rosbag2 storage (default mcap)")
    p.add_argument("--start", type=number_arg(int, 0), default=0, help="first frame index (default 0)")
    p.add_argument("--count", type=number_arg(int, 1), default=None, help="number of frames (default: all)")
    p.add_argument("--sequence", type=name_arg, default=None,
                   help="KITTI sequence (default: the only one in SRC/sequences/, else 06)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace an existing OUT when it is a rosbag2 bag (metadata.yaml and its storage files only)")
    p.add_argument("--compressed", nargs="?", const="jpeg", choices=("jpeg", "png"), default=None,
                   help="images as sensor_msgs/CompressedImage on <topic>/compressed (default format jpeg); "
                        "fpc_vo reads them with -p node.image_transport:=compressed")
    p.add_argument("--jpeg-quality", type=number_arg(int, 1, 100), default=95, help="--compressed jpeg quality (default 95)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


@cli_main
def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    t0 = time.perf_counter()
    if (args.out.exists() or args.out.is_symlink()) and not args.overwrite:
        raise DatasetError(f"{args.out}: output path exists (expected a new path; pass --overwrite to replace it)")
    from fpc_ros.core.fileio import check_not_overlapping, check_output_dir, check_replaceable
    check_not_overlapping(args.out, [args.src], str(args.out))  # before reading or deleting anything
    if args.overwrite:
        check_replaceable(args.out, str(args.out))
    check_output_dir(args.out.parent, str(args.out))
    seq = load_source(args.kind, args.src, args.sequence)
    a, b = seq.index_range(args.start, args.count)
    from fpc_ros.datasets.bag import stamp_notes
    seq.skipped.extend(stamp_notes(seq.stamps_ns[a:b], f"{seq.name} stamps")[0])
    write_bag(seq, args.out, storage=args.storage, start=a, count=b - a, overwrite=args.overwrite,
              progress=not args.no_progress, compressed=args.compressed, jpeg_quality=args.jpeg_quality)
    wall = time.perf_counter() - t0
    n_gt = 0 if seq.ground_truth is None else len(seq.ground_truth_range(a, b - a))
    span = (seq.stamps_ns[b - 1] - seq.stamps_ns[a]) * 1e-9 if b > a else 0.0
    print(f"{args.out}: {b - a} stereo frames ({a}..{b - 1} of {len(seq)}) from {seq.name}, "
          f"{n_gt} ground-truth poses, {span:.3f} s of data, {args.storage}"
          + (f", {args.compressed} CompressedImage" if args.compressed else "") + f", written in {wall:.2f} s")
    if seq.skipped:
        print(f"skipped while reading: {len(seq.skipped)} report(s)")
        for s in seq.skipped[:SHOW_SKIPPED]:
            print(f"  {s}")
        if len(seq.skipped) > SHOW_SKIPPED:
            print(f"  ... and {len(seq.skipped) - SHOW_SKIPPED} more")
    return 0


if __name__ == "__main__":
    sys.exit(main())

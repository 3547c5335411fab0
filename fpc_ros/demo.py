"""fpc_demo: the whole loop on data the project makes itself, in a few minutes on a laptop.

render a stereo sequence (fpc_render) -> convert it to a rosbag2 bag (fpc_convert) -> replay it
into a live fpc_vo node and record the odometry (fpc_eval live), run the same bag offline, and
print the error table (ATE, RPE, pair protocol); trajectories, JSON and plots land in --out.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from fpc_ros.errors import cli_main

EXAMPLE = """example:
  fpc_demo                                   # car sequence, FPC-Net, into ./out/demo
  fpc_demo --out out/demo_drone --kind drone --frames 80 --frontend fpc_net sift
"""
SIZES = {"car": (620, 188), "drone": (376, 240)}


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="fpc_demo", description=__doc__.splitlines()[0], epilog=EXAMPLE,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", type=Path, default=Path("out/demo"), help="output folder (default out/demo)")
    p.add_argument("--kind", choices=tuple(SIZES), default="car", help="car (KITTI-like) or drone (EuRoC-like)")
    p.add_argument("--frames", type=int, default=60, help="frames to render (default 60)")
    p.add_argument("--width", type=int, default=None, help="image width (default: half the preset's)")
    p.add_argument("--height", type=int, default=None)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--noise", type=float, default=1.0, help="image noise sigma, grey levels (default 1)")
    p.add_argument("--frontend", nargs="+", default=["fpc_net"], help="front ends (fpc_net classical sift orb)")
    p.add_argument("--config", default="config/fpc_vo.yaml", help="the node's YAML (defaults when absent)")
    p.add_argument("--rate", type=float, default=1.0, help="replay speed factor (default 1)")
    p.add_argument("--mode", choices=("live", "both"), default="both",
                   help="both (default): live and offline, and how far apart they are; live: only the node")
    p.add_argument("--no-pairs", action="store_true", help="skip the pair protocol")
    p.add_argument("--no-progress", action="store_true")
    return p


@cli_main
def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    from fpc_ros.datasets import convert, synthetic
    from fpc_ros.tools import evaluate
    t_all = time.perf_counter()
    w, h = (args.width, args.height) if args.width else SIZES[args.kind]
    out = Path(args.out)
    seq_dir, bag, ev = out / "sequence", out / f"synthetic_{args.kind}", out / "eval"
    timings = {}
    out.mkdir(parents=True, exist_ok=True)
    t = time.perf_counter()
    render = [args.kind, str(seq_dir), "--frames", str(args.frames), "--width", str(w), "--height", str(h),
              "--seed", str(args.seed), "--noise", str(args.noise), "--overwrite"]
    print(f"[1/3] fpc_render {' '.join(render)}", flush=True)
    if synthetic.main(render) != 0:
        return 2
    timings["render"] = time.perf_counter() - t
    t = time.perf_counter()
    conv = ["synthetic", str(seq_dir), str(bag), "--overwrite"] + (["--no-progress"] if args.no_progress else [])
    print(f"[2/3] fpc_convert {' '.join(conv)}", flush=True)
    if convert.main(conv) != 0:
        return 2
    timings["convert"] = time.perf_counter() - t
    t = time.perf_counter()
    ev_args = [args.mode, str(bag), "--out", str(ev), "--frontend", *args.frontend, "--config", args.config,
               "--rate", str(args.rate)] + ([] if args.no_pairs else ["--pairs"]) + \
              (["--no-progress"] if args.no_progress else [])
    print(f"[3/3] fpc_eval {' '.join(ev_args)}", flush=True)
    doc = evaluate.evaluate(args.mode, bag, ev, args.frontend, args.config, rate=args.rate,
                            progress=not args.no_progress, pairs=not args.no_pairs,
                            command="fpc_eval " + " ".join(ev_args))
    timings["evaluate"] = time.perf_counter() - t
    print()
    print(doc["markdown"])
    total = time.perf_counter() - t_all
    print(f"demo done in {total:.0f} s (render {timings['render']:.0f} s, convert {timings['convert']:.0f} s, "
          f"replay/node/record/evaluate {timings['evaluate']:.0f} s)")
    print(f"results: {ev / 'results.md'}, {ev / 'results.json'}; plots: "
          + ", ".join(str(Path(f)) for f in doc["files"] if f.endswith(".png")))
    return 0


if __name__ == "__main__":
    sys.exit(main())

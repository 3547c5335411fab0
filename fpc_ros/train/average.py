"""Weight averaging (SWA) of fpc_train checkpoints of one run, with BatchNorm statistics recomputed.

Late in a run at a constant or slowly decaying learning rate the weights of consecutive epochs
scatter around a minimum: single checkpoints of the shipped FPC-Net+ run differed by up to 0.08 in
HPatches repeatability from one epoch to the next. Their average (stochastic weight averaging,
Izmailov et al. 2018) sits nearer the centre. Averaged weights change every layer's activation
statistics, so the BatchNorm running means and variances are recomputed afterwards: a pass in train
mode, no gradients, cumulative averages (momentum None) over fixed training crops.

CLI: python -m fpc_ros.train.average --data ../shared/data/train --out runs/swa.ckpt A.ckpt B.ckpt ...
The output is an fpc_train checkpoint (the last input's optimiser and state, the averaged model), so
fpc_export_onnx exports it as it is.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

from fpc_ros.datasets.photos import split_photos
from fpc_ros.errors import DatasetError, InputError, cli_main
from fpc_ros.train.data import CropConfig, TeacherCrops
from fpc_ros.train.train import load_checkpoint, model_from_checkpoint, read_photo, save_checkpoint


def average_state_dicts(states: list[dict]) -> dict:
    """Element-wise mean of floating-point tensors; integer buffers (BatchNorm's counters) from the last."""
    if not states:
        raise InputError("average: no checkpoints given")
    keys = set(states[0])
    for i, s in enumerate(states[1:], 1):
        if set(s) != keys:
            raise InputError(f"average: checkpoint {i} has other parameters than checkpoint 0 (not one network)")
    out = {}
    for k, v in states[-1].items():
        if torch.is_floating_point(v):
            out[k] = torch.stack([s[k].float() for s in states]).mean(0).to(v.dtype)
        else:
            out[k] = v.clone()
    return out


@torch.no_grad()
def recompute_batchnorm(model: torch.nn.Module, batches) -> int:
    """Reset every BatchNorm2d's running statistics and re-estimate them as cumulative averages over
    ``batches`` (iterable of (B, 1, H, W) tensors). Returns the number of batches seen."""
    bns = [m for m in model.modules() if isinstance(m, torch.nn.BatchNorm2d)]
    saved = [m.momentum for m in bns]
    for m in bns:
        m.reset_running_stats()
        m.momentum = None
    was = model.training
    model.train()
    n = 0
    for x in batches:
        model(x)
        n += 1
    for m, mom in zip(bns, saved):
        m.momentum = mom
    model.train(was)
    return n


def crop_batches(photo_dir: Path, n_batches: int, batch: int, crop: CropConfig, seed: int = 0,
                 max_photos: int = 300):
    """Fixed (seeded) training crops of the train split, gray / 255, (batch, 1, H, W) each."""
    train, _ = split_photos(photo_dir)
    images = [read_photo(p) for p in train[:max_photos]]
    if not images:
        raise DatasetError(f"{photo_dir}: no training photos")
    ds = TeacherCrops(images, [np.zeros((0, 2), np.float32)] * len(images), crop, seed=seed)
    for b in range(n_batches):
        yield torch.stack([ds[(b * batch + i) % len(ds)][0] for i in range(batch)])


@cli_main
def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m fpc_ros.train.average",
        description="Average the weights of fpc_train checkpoints (SWA) and recompute BatchNorm statistics.",
        epilog="example: python -m fpc_ros.train.average --data ../shared/data/train --out runs/swa.ckpt "
               "runs/p/snap_e130.ckpt runs/p/snap_e140.ckpt runs/p/last.ckpt")
    ap.add_argument("checkpoints", nargs="+")
    ap.add_argument("--out", required=True, help="output checkpoint")
    ap.add_argument("--data", required=True, help="photo folder (its train split gives the BatchNorm crops)")
    ap.add_argument("--bn-batches", type=int, default=64, help="batches for the BatchNorm statistics (default 64)")
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--crop", default="128x192", help="crop HxW (default 128x192, the training crop)")
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args(argv)
    if args.bn_batches < 1 or args.batch < 1 or args.threads < 1:
        raise InputError("--bn-batches, --batch and --threads must be >= 1")
    try:
        ch, cw = (int(v) for v in args.crop.lower().split("x"))
    except ValueError:
        raise InputError(f"--crop: expected HxW such as 128x192, got '{args.crop}'") from None
    torch.set_num_threads(args.threads)
    cks = [load_checkpoint(p) for p in args.checkpoints]
    nets = {repr(sorted(c.get("net", {}).items())) for c in cks}
    if len(nets) != 1:
        raise InputError("average: the checkpoints are not all the same network configuration")
    model = model_from_checkpoint(cks[-1])
    model.load_state_dict(average_state_dicts([c["model"] for c in cks]))
    trained = cks[-1].get("args", {}).get("scale_range")       # the run's --scale-range, if it set one
    scale_range = tuple(float(v) for v in trained.split(",")) if trained else CropConfig.scale_range
    crop = CropConfig(height=ch, width=cw, scale_range=scale_range)
    n = recompute_batchnorm(model, crop_batches(Path(args.data), args.bn_batches, args.batch, crop))
    state = {k: v for k, v in cks[-1].items() if k not in ("model", "optimizer")}
    state["averaged_from"] = [str(p) for p in args.checkpoints]
    opt = torch.optim.Adam(model.parameters())
    opt.load_state_dict(cks[-1]["optimizer"])
    save_checkpoint(Path(args.out), model, opt, state)
    print(f"{args.out}: mean of {len(cks)} checkpoints (epochs {[c.get('epoch') for c in cks]}), "
          f"BatchNorm statistics from {n} batches of {args.batch} crops {ch}x{cw}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

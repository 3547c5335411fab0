"""fpc_train: train FPC-Net from scratch on teacher labels (phase 1) and with warp consistency (phase 2).

Every epoch: a checkpoint (last.ckpt, and best.ckpt when the validation repeatability improves),
one line in OUT/train.log. Validation: symmetric repeatability (eps 3 px, top 300) on held-out
photos warped by fixed random homographies, beside Shi-Tomasi, Harris, FAST and the teacher on
the same pairs (computed once, kept in OUT/baselines.json).
"""
from __future__ import annotations

import argparse
import ast
import copy
import io
import json
import math
import sys
import time
from dataclasses import asdict
from pathlib import Path

import cv2
import numpy as np
import torch
from torch.utils.data import DataLoader
from tqdm import tqdm

from fpc_ros.core.config import INPUT_SCALE_RANGE
from fpc_ros.core.fileio import write_bytes_atomic, write_text_atomic
from fpc_ros.core.heatmap import PAD_MULTIPLE, network_input, resample_logits, scale_for_network, sigmoid
from fpc_ros.core.keypoints import detect_keypoints
from fpc_ros.datasets.photos import split_photos
from fpc_ros.errors import DatasetError, InputError, cli_main
from fpc_ros.eval.detectors import BENCH_KEYPOINTS
from fpc_ros.eval.hpatches import read_benchmark
from fpc_ros.eval.repeatability import mean_repeatability as pooled_repeatability
from fpc_ros.eval.repeatability import repeatability as pair_repeatability
from fpc_ros.train.data import CropConfig, TeacherCrops, WarpedPairs
from fpc_ros.train.losses import LossConfig, phase2_loss, teacher_loss
from fpc_ros.train.geometry import GeoConfig, GeoPairs, PhotoRepeatPairs
from fpc_ros.train.losses import geometry_loss
from fpc_ros.train.network import LITE, PLUS, UPSAMPLE_MODES, FPCNet, NetConfig, upsample_logits
from fpc_ros.train.repeatability import (classical_detectors, heatmap_detector, make_val_pairs,
                                         mean_repeatability)
from fpc_ros.train.teacher import TeacherConfig, TeacherDetector, load_labels, load_soft_maps

DEFAULT_LABELS = "cache/labels_harris24.npz"


def heatmap_fn(model: FPCNet, input_scale: float = 1.0):
    """Torch model -> gray uint8 (H, W) -> probability (H, W), exactly what the ONNX wrapper computes
    (the same resizing and logit resampling, fpc_ros.core.heatmap)."""

    device = next(model.parameters()).device

    @torch.no_grad()
    def run(img: np.ndarray) -> np.ndarray:
        net_img = scale_for_network(img, input_scale)
        x = network_input(net_img)
        lg = model(torch.from_numpy(x).to(device))[0, 0].cpu().numpy()
        return sigmoid(resample_logits(lg, x.shape[2] // lg.shape[0], net_img.shape, img.shape))

    return run


@torch.no_grad()
def distill_targets(teacher: FPCNet, x: torch.Tensor, scale: float) -> torch.Tensor:
    """Images (B, 1, h, w) -> probabilities (B, 1, h, w) of the frozen ``teacher`` run on them enlarged
    ``scale`` times (bilinear), its stride-4 logits resampled bicubically to (h, w): the same as the
    core's OnnxHeatmapModel(input_scale=scale). h * scale and w * scale must be multiples of 32."""
    h, w = x.shape[-2:]
    H, W = h * scale, w * scale
    if H != round(H) or W != round(W) or round(H) % PAD_MULTIPLE or round(W) % PAD_MULTIPLE:
        raise InputError(f"--distill-scale {scale:g}: the crop {h}x{w} enlarged is {H:g}x{W:g}, "
                         f"not multiples of {PAD_MULTIPLE}")
    big = torch.nn.functional.interpolate(x, size=(round(H), round(W)), mode="bilinear", align_corners=False)
    lg = teacher(big)
    lg = torch.nn.functional.interpolate(lg, size=(h, w), mode="bilinear" if lg.shape[-1] == big.shape[-1]
                                         else "bicubic", align_corners=False)
    return torch.sigmoid(lg)


def validate(model: FPCNet, pairs, input_scale: float = 1.0) -> float:
    was = model.training
    model.eval()
    rep = mean_repeatability(heatmap_detector(heatmap_fn(model, input_scale)), pairs)
    model.train(was)
    return rep


def validate_real(model: FPCNet, pairs, input_scale: float = 1.0, eps_px: float = 3.0) -> float:
    """Repeatability at eps_px on real homography pairs (HPatches / Oxford, fpc_bench_detectors' protocol and
    keypoint selection: 300 points, symmetric, shared view), logged beside the synthetic validation."""
    was = model.training
    model.eval()
    fn, maps = heatmap_fn(model, input_scale), {}
    kp = lambda img: detect_keypoints(maps.setdefault(id(img), fn(img)), BENCH_KEYPOINTS).xy
    reps = [pair_repeatability(kp(p.image1), kp(p.image2), p.H_1to2, p.image1.shape, p.image2.shape, (eps_px,))
            for p in pairs]
    model.train(was)
    v = pooled_repeatability(reps, (eps_px,))[eps_px]
    return float("nan") if v is None else float(v)


def baselines(pairs, out: Path, key: str, teacher: TeacherConfig) -> dict[str, float]:
    """Repeatability of the classical detectors and the teacher on the validation pairs (cached)."""
    path = out / "baselines.json"
    if path.is_file():
        d = json.loads(path.read_text())
        if d.get("key") == key:
            return d["rep"]
    dets = classical_detectors()
    dets[f"teacher_ha_{teacher.kind}{teacher.n_homographies}"] = heatmap_detector(TeacherDetector(teacher))
    rep = {k: mean_repeatability(d, pairs) for k, d in tqdm(dets.items(), desc="baselines")}
    write_text_atomic(path, json.dumps({"key": key, "rep": rep}, indent=1))
    return rep


class EpochConcat(torch.utils.data.ConcatDataset):
    """A ConcatDataset whose ``epoch`` reaches every part (their samples are seeded by epoch)."""

    @property
    def epoch(self) -> int:
        return self.datasets[0].epoch

    @epoch.setter
    def epoch(self, value: int) -> None:
        for d in self.datasets:
            d.epoch = value


@torch.no_grad()
def ema_pairs(ema: torch.nn.Module, model: torch.nn.Module) -> list[tuple[torch.Tensor, torch.Tensor]]:
    """(average, model) tensor pairs for update_ema, built once per run: state_dict() values share
    storage with the parameters and buffers, which the optimiser and BatchNorm update in place."""
    return list(zip(ema.state_dict().values(), model.state_dict().values()))


def update_ema(ema: torch.nn.Module | list, model: torch.nn.Module | None, decay: float) -> None:
    """ema <- decay * ema + (1 - decay) * model for every floating-point parameter and buffer (BatchNorm's
    running statistics too, so the average is a usable model as it is); integer buffers are copied.
    ``ema`` may be the pairs of ``ema_pairs`` (then ``model`` is unused), which saves building two
    state_dicts per iteration."""
    pairs = ema if isinstance(ema, list) else ema_pairs(ema, model)
    with torch.no_grad():
        for e, m in pairs:
            if torch.is_floating_point(e):
                e.mul_(decay).add_(m, alpha=1.0 - decay)
            else:
                e.copy_(m)


def save_checkpoint(path: Path, model, opt, state: dict) -> None:
    buf = io.BytesIO()
    torch.save({"model": model.state_dict(), "optimizer": opt.state_dict(), **state}, buf)
    write_bytes_atomic(path, buf.getvalue())


def load_checkpoint(path: str | Path) -> dict:
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: checkpoint not found")
    try:
        # weights_only: a checkpoint is data (tensors, numbers, strings); loading one never runs its code
        ck = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:
        raise InputError(f"{path}: not a torch checkpoint ({e})") from e
    if not isinstance(ck, dict) or "model" not in ck:
        raise InputError(f"{path}: not an fpc_train checkpoint (no 'model' entry)")
    return ck


#: the networks a new model can be: the paper's, FPC-Net+ and FPC-Net lite (network.py)
PRESETS = {"paper": NetConfig(), "plus": PLUS, "lite": LITE}


def net_config(variant: str, **overrides) -> NetConfig:
    """The NetConfig a new model of ``variant`` gets (PRESETS: 'paper', 'plus', 'lite')."""
    if variant not in PRESETS:
        raise InputError(f"--variant: '{variant}' is not one of {', '.join(PRESETS)}")
    return NetConfig(**{**asdict(PRESETS[variant]), **overrides})


def load_matching(model: FPCNet, state: dict) -> tuple[int, int]:
    """Copy the tensors of ``state`` whose name and shape match into ``model`` (a warm start of another
    network from a trained one); returns (tensors copied, tensors of the model left as initialised)."""
    own = model.state_dict()
    take = {k: v for k, v in state.items() if k in own and own[k].shape == v.shape}
    if not take:
        raise InputError("--init: no tensor of the checkpoint fits the new network")
    model.load_state_dict(take, strict=False)
    return len(take), len(own) - len(take)


def model_from_checkpoint(ck: dict, **net_overrides) -> FPCNet:
    """The FPCNet of a checkpoint; ``net_overrides`` replace NetConfig fields (weights must still fit)."""
    try:
        cfg = NetConfig(**{**ck.get("net", {}), **net_overrides})
    except (TypeError, ValueError) as e:
        raise InputError(f"checkpoint network config: {e}") from e
    model = FPCNet(cfg)
    try:
        model.load_state_dict(ck["model"])
    except RuntimeError as e:
        raise InputError(f"checkpoint does not fit FPCNet: {str(e).splitlines()[0]}") from e
    return model


def _parse_size(text: str, name: str) -> tuple[int, int]:
    try:
        h, w = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise InputError(f"{name}: expected HxW such as 224x320, got '{text}'") from None
    if h % 32 or w % 32 or h < 32 or w < 32:
        raise InputError(f"{name}: {h}x{w} must be multiples of 32")
    return h, w


def _parse_scale_range(text: str) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in text.split(","))
    except ValueError:
        raise InputError(f"--scale-range: expected LO,HI such as 1.0,2.2, got '{text}'") from None
    if not 0.1 <= lo <= hi <= 4.0:
        raise InputError(f"--scale-range: need 0.1 <= LO <= HI <= 4, got {lo},{hi}")
    return lo, hi


def read_photo(path: Path) -> np.ndarray:
    """A training photo as gray uint8 (H, W); DatasetError naming it when it cannot be read."""
    img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise DatasetError(f"{path}: cannot be read as an image")
    return img


def load_training_set(data: Path, labels_path: Path, max_photos: int | None = None, soft_targets: bool = False):
    """Train-split photos (gray uint8, native size), teacher keypoints, validation photos, soft maps or None."""
    train, val = split_photos(data)
    labels = load_labels(labels_path)
    images, kps = [], []
    missing = [p.name for p in train if p.name not in labels]
    if missing:
        raise DatasetError(f"{labels_path}: no labels for {len(missing)} training photos "
                           f"(first: {missing[0]}); rerun fpc_make_labels on {data}")
    soft = load_soft_maps(labels_path) if soft_targets else None
    maps = []
    for p in train[:max_photos]:
        img = read_photo(p)
        images.append(img)
        kps.append(labels[p.name][0])
        if soft is not None:
            if soft[p.name].shape != img.shape:
                raise DatasetError(f"{labels_path}: soft map of {p.name} is {soft[p.name].shape}, photo {img.shape}")
            maps.append(soft[p.name])
    return images, kps, val, (maps if soft is not None else None)


@cli_main
def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="fpc_train", description="Train FPC-Net (phase 1: teacher focal loss; phase 2: + warp consistency).",
        epilog="example: fpc_train --data ../shared/data/train --labels cache/labels_harris24.npz "
               "--out runs/p1 --phase 1 --epochs 30 --max-minutes 40")
    ap.add_argument("--data", required=True, help="photo folder (train split trains, val split validates)")
    ap.add_argument("--out", required=True, help="output folder (checkpoints, train.log)")
    ap.add_argument("--phase", type=int, choices=(1, 2, 3), required=True,
                    help="1: teacher targets; 2: + homography consistency; 3: geometry (repeatable corners on "
                         "rendered pairs with exact depth and poses and on photo pairs under homographies)")
    ap.add_argument("--variant", choices=tuple(PRESETS), default=None,
                    help="network: 'paper' (the reference: linear head at stride 4), 'plus' (FPC-Net+: nonlinear "
                         "full-resolution head) or 'lite' (plus without the stride-32 level); default 'paper', or "
                         "the --init checkpoint's. With --init and another variant, the tensors that fit are copied")
    ap.add_argument("--geo-data", action="append", default=[],
                    help="phase 3: a folder of rendered sequences (python -m fpc_ros.train.geometry render)")
    ap.add_argument("--self-k", type=int, default=0,
                    help="phase 3: also take the network's own top-K repeatable peaks per crop as targets")
    ap.add_argument("--labels", default=DEFAULT_LABELS, help=f"teacher label cache (default {DEFAULT_LABELS})")
    ap.add_argument("--resume", help="continue a run: model, optimiser and epoch from this checkpoint")
    ap.add_argument("--init", help="start from these model weights (e.g. phase 1's best.ckpt for phase 2)")
    ap.add_argument("--epochs", type=int, default=30)
    ap.add_argument("--max-minutes", type=float, default=None, help="stop (validate, save) after this wall time")
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--crop", default="224x320", help="training crop HxW, multiples of 32 (default 224x320)")
    ap.add_argument("--target", choices=("soft", "points", "crop-harris"), default="soft",
                    help="teacher target: its soft response map (default), Gaussian blobs at its keypoints, or "
                         "Gaussian blobs at Harris corners found on each crop itself (goodFeaturesToTrack's "
                         "selection, --crop-density per pixel; corners at the scale the network sees)")
    ap.add_argument("--crop-density", type=float, default=CropConfig.crop_density,
                    help=f"--target crop-harris: corners per pixel of the crop (default {CropConfig.crop_density:g})")
    ap.add_argument("--target-sigma", type=float, default=CropConfig.target_sigma_px,
                    help=f"Gaussian sigma of the target blobs, px (default {CropConfig.target_sigma_px})")
    ap.add_argument("--soft-blur", type=float, default=CropConfig.soft_blur_px,
                    help="Gaussian blur sigma (px) of the teacher's soft map (default 0: sharp)")
    ap.add_argument("--loss", choices=("focal", "bce", "cell"), default="focal",
                    help="loss against the teacher's map: sigmoid focal (default, the paper's), BCE, or "
                         "'cell' (SuperPoint-style softmax per 8x8 cell; use --target points --target-sigma 0)")
    ap.add_argument("--w-teacher", type=float, default=LossConfig.w_teacher,
                    help="phase 2: weight of the teacher term against the consistency terms (default 1)")
    ap.add_argument("--schedule", choices=("constant", "cosine"), default="constant",
                    help="learning rate: constant, or cosine decay to 1%% over --epochs (per iteration)")
    ap.add_argument("--fpn-upsample", choices=UPSAMPLE_MODES, default=None,
                    help="top-down upsampling in the FPN for a new or --init model (default: nearest, "
                         "or the --init checkpoint's)")
    ap.add_argument("--scale-range", default=None,
                    help=f"random photo scale of the crops, LO,HI (default {CropConfig.scale_range[0]},"
                         f"{CropConfig.scale_range[1]}); e.g. 1.0,2.2 to train for --val-input-scale 1.5")
    ap.add_argument("--val-input-scale", type=float, default=1.0,
                    help="validate with the network on the images enlarged this much (the core's input_scale)")
    ap.add_argument("--distill-scale", type=float, default=None,
                    help="self-distillation: the teacher targets are the --init model's own heatmaps with the "
                         "network on the crops enlarged this much (frozen copy), instead of the label cache's")
    ap.add_argument("--iters-per-epoch", type=int, default=None, help="cap on iterations per epoch")
    ap.add_argument("--val-pairs", type=int, default=48)
    ap.add_argument("--val-real", action="append", default=[],
                    help="also log repeatability (eps 3, fpc_bench_detectors' protocol) on the viewpoint (v_) pairs "
                         "of this HPatches / Oxford folder every epoch (repeatable; logged only: the best "
                         "checkpoint is still chosen on the held-out photos)")
    ap.add_argument("--val-size", default="480x640", help="validation image HxW (default 480x640)")
    ap.add_argument("--max-photos", type=int, default=None, help="use only the first N training photos")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--workers", type=int, default=0, help="data-loading worker processes (default 0: in the main one)")
    ap.add_argument("--device", default="cpu", help="torch device: cpu (default) or cuda")
    ap.add_argument("--state", default=None,
                    help="also write last.ckpt here, replaced in place (e.g. fpc_ros/models/train_state/last.ckpt, "
                         "the one resumable checkpoint kept in git)")
    ap.add_argument("--ema", type=float, default=0.0,
                    help="keep an exponential moving average of the weights (and BatchNorm statistics) with this "
                         "decay per iteration, e.g. 0.999; validation, best.ckpt and the export use the average "
                         "(default 0: off)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    return _train(args)


def _train(args) -> int:
    if args.threads < 1 or args.workers < 0 or args.batch < 1 or args.epochs < 1:
        raise InputError(f"--threads ({args.threads}) and --batch ({args.batch}) and --epochs ({args.epochs}) "
                         f"must be >= 1, --workers ({args.workers}) >= 0")
    if not (math.isfinite(args.lr) and args.lr > 0):
        raise InputError(f"--lr: must be a positive number, got {args.lr}")
    if not (math.isfinite(args.ema) and 0.0 <= args.ema < 1.0):
        raise InputError(f"--ema: the decay must be in [0, 1), got {args.ema}")
    if args.max_minutes is not None and not (math.isfinite(args.max_minutes) and args.max_minutes > 0):
        raise InputError(f"--max-minutes: must be a positive number, got {args.max_minutes}")
    try:
        device = torch.device(args.device)
        torch.zeros(1, device=device)
    except (RuntimeError, AssertionError) as e:
        raise InputError(f"--device {args.device}: not usable here ({str(e).splitlines()[0]})") from None
    torch.set_num_threads(args.threads)
    cv2.setNumThreads(1)
    torch.manual_seed(args.seed)
    ch, cw = _parse_size(args.crop, "--crop")
    vh, vw = _parse_size(args.val_size, "--val-size")
    scale_range = _parse_scale_range(args.scale_range) if args.scale_range else CropConfig.scale_range
    lo, hi = INPUT_SCALE_RANGE
    if not lo <= args.val_input_scale <= hi:
        raise InputError(f"--val-input-scale: must be in [{lo}, {hi}], got {args.val_input_scale}")
    if args.self_k < 0:
        raise InputError(f"--self-k: must be >= 0, got {args.self_k}")
    if args.distill_scale is not None and not args.init:
        raise InputError("--distill-scale needs --init (the model whose enlarged-input heatmaps are the targets)")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    log_path = out / "train.log"

    def log(msg: str) -> None:
        line = f"{time.strftime('%Y-%m-%d %H:%M:%S', time.gmtime())} {msg}"
        tqdm.write(line)
        with open(log_path, "a") as f:
            f.write(line + "\n")

    images, kps, val, soft = load_training_set(Path(args.data), Path(args.labels), args.max_photos,
                                               soft_targets=args.target == "soft")
    if not val:
        raise DatasetError(f"{args.data}: the validation split is empty (need more photos)")
    pairs = make_val_pairs(val, args.val_pairs, seed=1234, size=(vw, vh))
    real_pairs = [p for root in args.val_real for p in read_benchmark(root, size=(vw, vh)) if p.split == "v"]
    labels_cfg = str(np.load(args.labels)["config"])
    teacher = TeacherConfig(**ast.literal_eval(labels_cfg))  # written as repr(asdict(cfg))
    base = baselines(pairs, out, f"{len(pairs)}:{vw}x{vh}:{labels_cfg}", teacher)

    if not (math.isfinite(args.crop_density) and 0 < args.crop_density < 0.1):
        raise InputError(f"--crop-density: must be in (0, 0.1) corners per pixel, got {args.crop_density}")
    crop = CropConfig(height=ch, width=cw, target_sigma_px=args.target_sigma, soft_blur_px=args.soft_blur,
                      scale_range=scale_range, crop_density=args.crop_density,
                      target_source="crop_harris" if args.target == "crop-harris" else "labels")
    if args.phase == 3:
        parts = [PhotoRepeatPairs(images, crop, GeoConfig(), seed=args.seed)]
        if args.geo_data:  # without rendered pairs: the photo pairs alone (an ablation)
            geo_files = sorted(f for d in args.geo_data for f in Path(d).glob("*.npz"))
            if not geo_files:
                raise DatasetError(f"--geo-data {', '.join(args.geo_data)}: no rendered sequences (*.npz)")
            parts.insert(0, GeoPairs(geo_files, len(images), crop, GeoConfig(), seed=args.seed))
        ds = EpochConcat(parts)
    else:
        ds_cls = TeacherCrops if args.phase == 1 else WarpedPairs
        ds = ds_cls(images, kps, crop, seed=args.seed, soft_maps=soft)
    # The shuffle is re-seeded from (seed, epoch) every epoch, so a resumed run sees the order it would have.
    shuffle_gen = torch.Generator()
    loader = DataLoader(ds, batch_size=args.batch, shuffle=True, drop_last=True, num_workers=args.workers,
                        generator=shuffle_gen, persistent_workers=False)
    net_over = {"upsample": args.fpn_upsample} if args.fpn_upsample else {}
    model = FPCNet(net_config(args.variant or "paper", **net_over))
    opt = torch.optim.Adam(model.parameters(), lr=args.lr)
    loss_cfg = LossConfig(teacher_loss=args.loss, w_teacher=args.w_teacher)
    start_epoch, best, elapsed0 = 0, -1.0, 0.0
    init_ck = load_checkpoint(args.init) if args.init else None  # read once: also --distill-scale's teacher
    if args.resume:
        ck = load_checkpoint(args.resume)
        model = model_from_checkpoint(ck)
        opt = torch.optim.Adam(model.parameters(), lr=args.lr)
        opt.load_state_dict(ck["optimizer"])
        for g in opt.param_groups:  # --lr applies to the continued run (cosine sets it per iteration anyway)
            g["lr"] = args.lr
        start_epoch, best, elapsed0 = ck["epoch"] + 1, ck.get("best_rep", -1.0), ck.get("wall_s", 0.0)
        iters_done = ck.get("iters_total", 0)
    elif args.init:
        if args.variant is not None and asdict(net_config(args.variant, **net_over)) != \
                asdict(NetConfig(**{**init_ck.get("net", {}), **net_over})):
            copied, fresh = load_matching(model, init_ck["model"])
            print(f"--init {args.init}: {copied} tensors copied into the '{args.variant}' network, {fresh} initialised",
                  file=sys.stderr)
        else:
            model = model_from_checkpoint(init_ck, **net_over)
        opt = torch.optim.Adam(model.parameters(), lr=args.lr)
    if not args.resume:
        iters_done = 0
    model = model.to(device)
    for st in opt.state.values():  # a resumed optimiser's moments follow the model to the device
        for k, v in st.items():
            if torch.is_tensor(v) and k != "step":
                st[k] = v.to(device)
    ema = None
    if args.ema > 0:
        ema = copy.deepcopy(model).eval()
        if args.resume and "ema_model" in ck:
            ema.load_state_dict(ck["ema_model"])
        for p in ema.parameters():
            p.requires_grad_(False)
    teacher_net = None
    if args.distill_scale is not None:
        teacher_net = model_from_checkpoint(init_ck, **net_over).eval().to(device)
        for p in teacher_net.parameters():
            p.requires_grad_(False)
        distill_targets(teacher_net, torch.zeros(1, 1, ch, cw, device=device), args.distill_scale)  # sizes
    log(f"phase {args.phase}: {len(images)} train photos, {len(pairs)} val pairs {vw}x{vh}, crop {ch}x{cw}, "
        f"target {args.target} (sigma {args.target_sigma} px, soft blur {args.soft_blur} px), loss {args.loss}, "
        f"w_teacher {args.w_teacher}, distill scale {args.distill_scale}, scale range {crop.scale_range}, val input scale {args.val_input_scale}, schedule {args.schedule}, variant {model.cfg.variant}, levels {model.cfg.levels}, fpn {model.cfg.fpn_channels} ch {model.cfg.upsample}, geo data {args.geo_data or 'none'}, self-k {args.self_k}, device {device}, workers {args.workers}, batch {args.batch}, lr {args.lr}, threads {args.threads}, labels {args.labels}, "
        f"resume={args.resume} init={args.init}")
    log("baseline repeatability: " + ", ".join(f"{k} {v:.4f}" for k, v in base.items()))
    if start_epoch == 0 and (args.init or args.phase == 1):
        rep0 = validate(model, pairs, args.val_input_scale)
        log(f"epoch -1 (start) val_rep {rep0:.4f}")
        if args.init:
            best = rep0
    iters_per_epoch = len(loader) if args.iters_per_epoch is None else min(len(loader), args.iters_per_epoch)
    total_iters = max(1, args.epochs * iters_per_epoch)

    def set_lr(step: int) -> None:
        if args.schedule == "cosine":
            f = 0.01 + 0.99 * 0.5 * (1 + math.cos(math.pi * min(step, total_iters) / total_iters))
            for g in opt.param_groups:
                g["lr"] = args.lr * f

    ema_tensors = ema_pairs(ema, model) if ema is not None else None
    t0 = time.time()
    deadline = t0 + args.max_minutes * 60 if args.max_minutes else math.inf
    stop = False
    stride = model.output_stride
    for epoch in range(start_epoch, args.epochs):
        ds.epoch = epoch
        shuffle_gen.manual_seed(args.seed * 100003 + epoch)
        model.train()
        sums: dict[str, float] = {}
        n = 0
        bar = tqdm(loader, total=iters_per_epoch, desc=f"phase {args.phase} epoch {epoch}", leave=False)
        for it, batch in enumerate(bar):
            if it >= iters_per_epoch:
                break
            set_lr(epoch * iters_per_epoch + it)
            if args.phase == 3:
                x1, t1, m1, x2, t2, m2, map12 = (b.to(device, non_blocking=True) for b in batch)
                lg = upsample_logits(model(torch.cat([x1, x2])), stride)
                terms = geometry_loss(lg[:len(x1)], lg[len(x1):], t1, m1, t2, m2, map12, loss_cfg,
                                      self_k=args.self_k, sigma_px=args.target_sigma)
            elif args.phase == 1:
                x, t = (b.to(device, non_blocking=True) for b in batch)
                if teacher_net is not None:
                    t = distill_targets(teacher_net, x, args.distill_scale)
                terms = {"loss": teacher_loss(upsample_logits(model(x), stride), t, loss_cfg)}
            else:
                x1, t1, x2, t2, v2, H = (b.to(device, non_blocking=True) for b in batch)
                if teacher_net is not None:
                    t1, t2 = (distill_targets(teacher_net, v, args.distill_scale) for v in (x1, x2))
                lg = upsample_logits(model(torch.cat([x1, x2])), stride)
                terms = phase2_loss(lg[:len(x1)], lg[len(x1):], t1, t2, v2, H, loss_cfg)
            opt.zero_grad(set_to_none=True)
            terms["loss"].backward()
            opt.step()
            if ema is not None:
                update_ema(ema_tensors, None, args.ema)
            for k, v in terms.items():
                sums[k] = sums.get(k, 0.0) + float(v.detach())
            n += 1
            bar.set_postfix(loss=f"{sums['loss'] / n:.4f}")
            if time.time() > deadline:
                stop = True
                break
        judged = ema if ema is not None else model   # the weights that are validated, kept best and exported
        rep = validate(judged, pairs, args.val_input_scale)
        real = validate_real(judged, real_pairs, args.val_input_scale) if real_pairs else None
        wall = elapsed0 + time.time() - t0
        is_best = rep > best
        best = max(best, rep)
        iters_done += n
        state = {"epoch": epoch, "phase": args.phase, "val_rep": rep, "best_rep": best, "wall_s": wall,
                 "iters_total": iters_done, "real_rep": real,
                 # float16 keeps the one checkpoint in git under its 15 MB (an average of 1,000+ steps)
                 **({"ema_model": {k: v.half() if torch.is_floating_point(v) else v
                                   for k, v in ema.state_dict().items()}, "ema_decay": args.ema}
                    if ema is not None else {}),
                 "net": asdict(model.cfg), "crop": [ch, cw], "args": vars(args), "baselines": base}
        save_checkpoint(out / "last.ckpt", model, opt, state)
        if args.state:
            save_checkpoint(Path(args.state), model, opt, state)
        if is_best:
            save_checkpoint(out / "best.ckpt", judged, opt, state)
        terms_txt = " ".join(f"{k} {v / max(n, 1):.4f}" for k, v in sums.items())
        log(f"epoch {epoch} iters {n} total {iters_done} lr {opt.param_groups[0]['lr']:.2e} {terms_txt} val_rep {rep:.4f}{f' real_rep {real:.4f}' if real is not None else ''} best {best:.4f}"
            f"{' *' if is_best else ''} wall {wall / 60:.1f} min")
        if stop or time.time() > deadline:  # also after the validation: no 1-iteration epoch next
            log(f"stopped: --max-minutes {args.max_minutes} reached")
            break
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Generated stereo sequences with exact ground truth, and the ``fpc_render`` command.

Two presets (see scenes.py for the worlds):

car    KITTI-like: 1241x376, fx = fy = 718.856 px, baseline 0.54 m, 10 Hz, rectified pinhole
       pair, forward motion at 8..12 m/s along a road with turns and slopes. Written in the
       KITTI odometry layout by default.
highway  the car's rig and rate on a wide road at 20-30 m/s with turns at 20-30 deg/s and its
       structure 20-150 m away (far-field stereo: median disparity a few pixels).
drone  EuRoC-like: 752x480, cam0/cam1 intrinsics, radial-tangential distortion and T_BS of
       EuRoC MH_01 (baseline 0.11 m, cameras not parallel), 20 Hz, a smooth 6-DoF flight at
       0.5..1.5 m/s in a hall. The raw images are rendered *with* the distortion (every raw
       pixel's ray is undistorted exactly), so the calibration is raw K, D (plumb_bob) plus
       R, P from StereoCalibration.from_raw. Written in the EuRoC ASL layout by default, with
       the body ground truth T_world_body = T_world_cam0 @ inv(T_body_cam0) at 200 Hz.

Other resolutions scale the intrinsics (fx, cx with the width, fy, cy with the height).
Ground truth is exact: the images are rendered from the very poses given as T_world_cam of
the left camera optical frame. Everything is deterministic by seed: the world, the path, and
per-frame noise / brightness (seeded by (seed, frame)), so frames can be rendered in any order.

Measured render time per stereo frame (both images; numpy, one thread, the project's 2-core
machine at load 5-6, 2026-12-15; default supersample 2, in brackets supersample 1):
    car   1241x376  0.46-0.52 s  (0.30-0.39 s)     drone 752x480  0.23-0.30 s  (0.21-0.27 s)
    car    620x188  0.07 s       (0.06 s)          drone 376x240  0.045 s      (0.03 s)
    320x240: 0.05 s car, 0.04 s drone: a 40-frame test sequence in about 2 s.
World setup (textures, geometry) takes 2-4 s once per (kind, seed) and process.
"""
from __future__ import annotations

import argparse
import functools
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from fpc_ros.core.calibration import StereoCalibration
from fpc_ros.core.fileio import OUTPUT_MARKER
from fpc_ros.core.geometry import Trajectory, make_T, se3_inverse
from fpc_ros.datasets.base import StereoSequence
from fpc_ros.datasets.scenes import HIGHWAY_SPEED_MPS, make_car_world, make_drone_world, make_highway_world
from fpc_ros.datasets.raycast import RayGrid, render_view
from fpc_ros.errors import DatasetError, InputError, cli_main, name_arg, number_arg, path_arg

KINDS = ("car", "drone", "highway")
#: fastest speed of each kind's path, m/s (sizes the road)
MAX_SPEED_MPS = {"car": 13.0, "drone": 13.0, "highway": HIGHWAY_SPEED_MPS[1] + 2.0}
LAYOUTS = ("kitti", "euroc")

# EuRoC MH_01 cam0 / cam1 sensor.yaml
EUROC_K0 = (458.654, 457.296, 367.215, 248.375)
EUROC_D0 = (-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05)
EUROC_K1 = (457.587, 456.134, 379.999, 255.238)
EUROC_D1 = (-0.28368365, 0.07451284, -0.00010473, -3.55590700e-05)
EUROC_T_BS0 = np.array([[0.0148655429818, -0.999880929698, 0.00414029679422, -0.0216401454975],
                        [0.999557249008, 0.0149672133247, 0.025715529948, -0.064676986768],
                        [-0.0257744366974, 0.00375618835797, 0.999660727178, 0.00981073058949],
                        [0.0, 0.0, 0.0, 1.0]])
EUROC_T_BS1 = np.array([[0.0125552670891, -0.999755099723, 0.0182237714554, -0.0198435579556],
                        [0.999598781151, 0.0130119051815, 0.0251588363115, 0.0453689425024],
                        [-0.0253898008918, 0.0179005838253, 0.999517347078, 0.00786212447038],
                        [0.0, 0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class Preset:
    width: int
    height: int
    K0: tuple  # fx, fy, cx, cy at (width, height)
    K1: tuple
    D0: tuple
    D1: tuple
    T_body_cam0: np.ndarray
    T_body_cam1: np.ndarray
    rate_hz: float
    start_ns: int


PRESETS = {
    "car": Preset(1241, 376, (718.856, 718.856, 607.1928, 185.2157), (718.856, 718.856, 607.1928, 185.2157),
                  (0.0,) * 4, (0.0,) * 4, np.eye(4), make_T(np.eye(3), (0.54, 0.0, 0.0)), 10.0, 0),
    # the car's KITTI rig on the highway world (scenes.make_highway_world)
    "highway": Preset(1241, 376, (718.856, 718.856, 607.1928, 185.2157), (718.856, 718.856, 607.1928, 185.2157),
                      (0.0,) * 4, (0.0,) * 4, np.eye(4), make_T(np.eye(3), (0.54, 0.0, 0.0)), 10.0, 0),
    "drone": Preset(752, 480, EUROC_K0, EUROC_K1, EUROC_D0, EUROC_D1, EUROC_T_BS0, EUROC_T_BS1, 20.0,
                    1_403_636_579_763_555_584),
}


@dataclass(frozen=True)
class SyntheticConfig:
    """What to render. width/height None: the preset's; distort None: True for drone (car is always pinhole)."""

    kind: str = "car"
    n_frames: int = 100
    width: int | None = None
    height: int | None = None
    seed: int = 0
    noise_sigma: float = 0.0  # Gaussian noise, grey levels
    brightness_jitter: float = 0.0  # per-frame gain in 1 +- J, offset in +- 40 J grey levels
    brightness_per_camera: bool = False  # independent jitter for the right camera
    distort: bool | None = None
    supersample: int = 2  # s x s sub-rays in pixels on surface boundaries (edge antialiasing); 1: none
    blur_sigma_px: float = 0.5  # Gaussian optical blur (point spread) before noise, pixels; 0: none
    texture_size: int = 512  # texels per texture side (power of two)
    gt_rate_hz: float = 200.0  # body ground truth rate written to EuRoC layouts
    name: str | None = None

    def __post_init__(self):
        if self.kind not in KINDS:
            raise InputError(f"SyntheticConfig.kind: '{self.kind}' is not one of {KINDS}")
        if int(self.n_frames) < 1:
            raise InputError(f"SyntheticConfig.n_frames: must be >= 1, got {self.n_frames}")
        for f in ("width", "height"):
            v = getattr(self, f)
            if v is not None and int(v) < 16:
                raise InputError(f"SyntheticConfig.{f}: must be >= 16 px, got {v}")
        if (self.width is None) != (self.height is None):
            raise InputError("SyntheticConfig.width/height: give both or neither")
        if not 0 <= self.blur_sigma_px <= 5:
            raise InputError(f"SyntheticConfig.blur_sigma_px: must be in [0, 5] px, got {self.blur_sigma_px}")
        if self.noise_sigma < 0 or self.brightness_jitter < 0 or self.brightness_jitter >= 1:
            raise InputError(f"SyntheticConfig.noise_sigma must be >= 0 and brightness_jitter in [0, 1), got "
                             f"{self.noise_sigma}, {self.brightness_jitter}")
        if self.distort and self.kind != "drone":
            raise InputError(f"SyntheticConfig.distort: the {self.kind} preset is a rectified pinhole pair; "
                             "use kind='drone'")
        if int(self.supersample) not in (1, 2, 3, 4):
            raise InputError(f"SyntheticConfig.supersample: must be 1..4, got {self.supersample}")
        ts = int(self.texture_size)
        if ts < 64 or ts & (ts - 1):
            raise InputError(f"SyntheticConfig.texture_size: must be a power of two >= 64, got {ts}")

    @property
    def preset(self) -> Preset:
        return PRESETS[self.kind]

    @property
    def size(self) -> tuple[int, int]:
        p = self.preset
        return (int(self.width), int(self.height)) if self.width is not None else (p.width, p.height)

    @property
    def distorted(self) -> bool:
        return self.kind == "drone" and self.distort is not False

    @property
    def period_ns(self) -> int:
        return int(round(1e9 / self.preset.rate_hz))

    @property
    def label(self) -> str:
        if self.name:
            return self.name
        w, h = self.size
        return f"synthetic_{self.kind}_s{self.seed}_{w}x{h}_n{self.n_frames}"


@dataclass
class RenderedFrame:
    """One stereo frame with what the renderer knows: images (H, W) uint8, z-depth (H, W) float32 m (inf: sky)."""

    stamp_ns: int
    left: np.ndarray
    right: np.ndarray
    depth_left: np.ndarray
    depth_right: np.ndarray
    T_world_left: np.ndarray
    T_world_right: np.ndarray


def _K(k, sx: float, sy: float) -> np.ndarray:
    fx, fy, cx, cy = k
    # pixel centres scale about the image corner: (c + 0.5) * s - 0.5
    return np.array([[fx * sx, 0.0, (cx + 0.5) * sx - 0.5], [0.0, fy * sy, (cy + 0.5) * sy - 0.5], [0.0, 0.0, 1.0]])


@functools.lru_cache(maxsize=4)
def _world(kind: str, seed: int, length_m: float, tex_size: int):
    if kind == "car":
        return make_car_world(seed, length_m, tex_size)
    if kind == "highway":
        return make_highway_world(seed, length_m, tex_size)
    return make_drone_world(seed, tex_size)


class SyntheticRenderer:
    """Renders frame i of a SyntheticConfig: the rig, its calibration, its path and the world."""

    def __init__(self, cfg: SyntheticConfig):
        self.cfg = cfg
        p = cfg.preset
        w, h = cfg.size
        sx, sy = w / p.width, h / p.height
        self.K0, self.K1 = _K(p.K0, sx, sy), _K(p.K1, sx, sy)
        self.D0 = np.array(p.D0 if cfg.distorted else (0.0,) * 4)
        self.D1 = np.array(p.D1 if cfg.distorted else (0.0,) * 4)
        self.T_body_cam0, self.T_body_cam1 = p.T_body_cam0.copy(), p.T_body_cam1.copy()
        self.T_left_right = se3_inverse(self.T_body_cam0) @ self.T_body_cam1  # pose of cam1 in cam0
        self.T_right_left = se3_inverse(self.T_left_right)
        if cfg.kind != "drone":
            K = self.K0
            self.calib = StereoCalibration.rectified(w, h, K[0, 0], K[1, 1], K[0, 2], K[1, 2],
                                                     float(self.T_left_right[0, 3]))
            self.grid_left = RayGrid(K, None, w, h, cfg.supersample)
            self.grid_right = self.grid_left
        else:
            self.calib = StereoCalibration.from_raw(w, h, self.K0, self.D0, self.K1, self.D1, self.T_right_left)
            self.grid_left = RayGrid(self.K0, self.D0, w, h, cfg.supersample)
            self.grid_right = RayGrid(self.K1, self.D1, w, h, cfg.supersample)
        duration = cfg.n_frames / p.rate_hz
        v_max = MAX_SPEED_MPS[cfg.kind]
        length = 500.0 * np.ceil((duration * v_max + 1.0) / 500.0)  # road long enough at the top speed
        self.scene, self.path = _world(cfg.kind, int(cfg.seed), float(length), int(cfg.texture_size))
        self.stamps_ns = p.start_ns + np.arange(cfg.n_frames, dtype=np.int64) * cfg.period_ns
        self.T_world_cam0 = self.poses_at(self.stamps_ns)

    def poses_at(self, stamps_ns) -> np.ndarray:
        """T_world_cam0 (M, 4, 4) at any stamps (ns) of the path."""
        t = (np.asarray(stamps_ns, dtype=np.int64) - self.cfg.preset.start_ns).astype(np.float64) * 1e-9
        return self.path.T_world_cam(t)

    def render(self, i: int) -> RenderedFrame:
        """Frame i: both images with noise and brightness changes, and their depth maps."""
        cfg = self.cfg
        T_l = self.T_world_cam0[i]
        T_r = T_l @ self.T_left_right
        rad_l, dep_l = render_view(self.scene, T_l, self.grid_left)
        rad_r, dep_r = render_view(self.scene, T_r, self.grid_right)
        rng = np.random.default_rng([int(cfg.seed), int(i), 1])
        J = cfg.brightness_jitter
        g_l, o_l = 1 + J * rng.uniform(-1, 1), 40 * J * rng.uniform(-1, 1)
        g_r, o_r = (1 + J * rng.uniform(-1, 1), 40 * J * rng.uniform(-1, 1)) if cfg.brightness_per_camera else (g_l, o_l)
        out = []
        for rad, g, o in ((rad_l, g_l, o_l), (rad_r, g_r, o_r)):
            if cfg.blur_sigma_px > 0:
                rad = cv2.GaussianBlur(rad, (0, 0), cfg.blur_sigma_px, borderType=cv2.BORDER_REPLICATE)
            img = rad * np.float32(255.0 * g) + np.float32(o)
            if cfg.noise_sigma > 0:
                img += rng.standard_normal(img.shape, dtype=np.float32) * np.float32(cfg.noise_sigma)
            out.append(np.clip(np.rint(img), 0, 255).astype(np.uint8))
        return RenderedFrame(int(self.stamps_ns[i]), out[0], out[1], dep_l, dep_r, T_l, T_r)


@dataclass
class SyntheticSequence(StereoSequence):
    """A StereoSequence whose frames are rendered on demand (and kept, up to ``cache_bytes``)."""

    renderer: SyntheticRenderer | None = field(default=None, repr=False)
    cache_bytes: int = 512 * 2 ** 20
    _cache: dict = field(default_factory=dict, repr=False)

    @property
    def config(self) -> SyntheticConfig:
        return self.renderer.cfg

    def render(self, i: int) -> RenderedFrame:
        """Frame i with depth maps and both camera poses (always rendered afresh)."""
        if not 0 <= int(i) < len(self):
            raise InputError(f"{self.name}: frame {i} is outside 0..{len(self) - 1}")
        return self.renderer.render(int(i))

    def pair(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        if i in self._cache:
            return self._cache[i]
        f = self.render(i)
        w, h = self.calib.image_size
        if (len(self._cache) + 1) * 2 * w * h <= self.cache_bytes:
            self._cache[i] = (f.left, f.right)
        return f.left, f.right


def render_sequence(cfg: SyntheticConfig) -> SyntheticSequence:
    """A generated sequence: calibration, stamps, exact ground truth (left camera), frames rendered lazily."""
    r = SyntheticRenderer(cfg)
    gt = Trajectory(r.stamps_ns, r.T_world_cam0)
    seq = SyntheticSequence(cfg.label, r.calib, r.stamps_ns, gt, [], load_pair=lambda i: (0, 0), renderer=r)
    seq.load_pair = seq.pair
    return seq


# --- writing ------------------------------------------------------------------------------------
def _progress(frames, total: int, desc: str, show: bool):
    if not show:
        return frames
    from tqdm import tqdm
    return tqdm(frames, total=total, desc=desc, unit="frame")


def rectified_view(seq: SyntheticSequence) -> tuple[StereoCalibration, Trajectory, object]:
    """(rectified calibration, GT of the rectified left camera, generator of rectified frames) of a raw sequence."""
    from fpc_ros.core.calibration import Rectifier

    c = seq.calib
    K = c.K_rect
    w, h = c.image_size
    calib = StereoCalibration.rectified(w, h, K[0, 0], K[1, 1], K[0, 2], K[1, 2], c.baseline_m)
    T_cam0_rect = make_T(c.left.R.T, np.zeros(3))  # x_rect = R1 x_cam0
    gt = Trajectory(seq.ground_truth.stamps_ns, seq.ground_truth.T_world_cam @ T_cam0_rect)
    rect = Rectifier(c)
    frames = ((s, *rect(left, right)) for s, left, right in seq.frames())
    return calib, gt, frames


def write_sequence(seq_or_cfg: SyntheticSequence | SyntheticConfig, out_dir: str | Path, layout: str | None = None,
                   sequence: str = "00", overwrite: bool = False, progress: bool = False) -> Path:
    """Write a generated sequence in the KITTI (default for car) or EuRoC (default for drone) layout.

    KITTI holds rectified images only: a raw (drone) sequence is rectified with its own
    calibration first and its ground truth becomes the rectified left camera's. EuRoC gets
    the raw images, sensor.yaml per camera and T_world_body at ``gt_rate_hz`` (the car rig's
    body frame is cam0). Returns out_dir (the folder holding sequences/ or mav0/).
    """
    from fpc_ros.datasets.euroc import EurocCamera, write_euroc
    from fpc_ros.datasets.kitti import write_kitti

    seq = render_sequence(seq_or_cfg) if isinstance(seq_or_cfg, SyntheticConfig) else seq_or_cfg
    cfg, r = seq.config, seq.renderer
    layout = layout or ("euroc" if cfg.kind == "drone" else "kitti")
    if layout not in LAYOUTS:
        raise InputError(f"layout: '{layout}' is not one of {LAYOUTS}")
    out = Path(out_dir)
    if (out.exists() or out.is_symlink()) and not overwrite:  # fail before rendering anything
        raise DatasetError(f"{out}: output path exists (expected a new path; pass overwrite=True or --overwrite)")
    n = len(seq)
    if layout == "kitti":
        if seq.calib.is_rectified:
            calib, gt, frames = seq.calib, seq.ground_truth, seq.frames()
        else:
            calib, gt, frames = rectified_view(seq)
        return write_kitti(out, sequence, calib, _progress(frames, n, "kitti", progress), ground_truth=gt,
                           overwrite=overwrite)
    w, h = cfg.size
    rate = cfg.preset.rate_hz
    cam0 = EurocCamera(w, h, r.K0, r.D0, r.T_body_cam0, rate)
    cam1 = EurocCamera(w, h, r.K1, r.D1, r.T_body_cam1, rate)
    step = int(round(1e9 / cfg.gt_rate_hz))
    gt_ns = np.arange(int(seq.stamps_ns[0]), int(seq.stamps_ns[-1]) + 1, step, dtype=np.int64)
    gt_ns = np.union1d(gt_ns, seq.stamps_ns)  # every frame stamp has its exact row
    T_world_body = r.poses_at(gt_ns) @ se3_inverse(r.T_body_cam0)
    return write_euroc(out, cam0, cam1, _progress(seq.frames(), n, "euroc", progress),
                       ground_truth_body=Trajectory(gt_ns, T_world_body), overwrite=overwrite)


# --- command line -------------------------------------------------------------------------------
#: most frames fpc_render renders in one call (KITTI's longest sequence has 4661)
MAX_FRAMES = 100_000


@cli_main
def main(argv=None) -> int:
    """fpc_render: render a generated stereo sequence to a KITTI or EuRoC folder."""
    ap = argparse.ArgumentParser(
        prog="fpc_render", description=__doc__.split("\n\n")[0],
        epilog="example: fpc_render drone out/drone --frames 200 --width 376 --height 240 --noise 2 --brightness 0.1",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("kind", choices=KINDS)
    ap.add_argument("out", type=path_arg, help="output folder (must not exist unless --overwrite)")
    ap.add_argument("--frames", type=number_arg(int, 1, MAX_FRAMES), default=100,
                    help=f"number of frames (default 100, at most {MAX_FRAMES})")
    ap.add_argument("--width", type=number_arg(int, 16, 8192))
    ap.add_argument("--height", type=number_arg(int, 16, 8192))
    ap.add_argument("--seed", type=number_arg(int, 0), default=0)
    ap.add_argument("--noise", type=number_arg(float, 0, 255), default=0.0, help="Gaussian noise sigma, grey levels")
    ap.add_argument("--brightness", type=number_arg(float, 0, 1), default=0.0,
                    help="per-frame brightness jitter J: gain 1 +- J, offset +- 40 J grey levels")
    ap.add_argument("--brightness-per-camera", action="store_true", help="jitter the two cameras independently")
    ap.add_argument("--no-distort", action="store_true", help="drone: render pinhole raw images (D = 0)")
    ap.add_argument("--supersample", type=number_arg(int, 1, 8), default=2,
                    help="s x s sub-rays in pixels on surface boundaries (default 2; 1: no antialiasing)")
    ap.add_argument("--layout", choices=LAYOUTS, help="default: kitti for car, euroc for drone")
    ap.add_argument("--sequence", type=name_arg, default="00", help="KITTI sequence number (default 00)")
    ap.add_argument("--overwrite", action="store_true",
                    help=f"replace OUT if an earlier fpc_render wrote it (it holds {OUTPUT_MARKER})")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    a = ap.parse_args(argv)
    from fpc_ros.core.fileio import check_output_dir, check_replaceable
    if a.overwrite:  # before rendering: only a folder fpc_render wrote is replaced
        check_replaceable(a.out, str(a.out))
    elif a.out.exists() or a.out.is_symlink():
        raise DatasetError(f"{a.out}: output path exists (expected a new path; pass --overwrite to replace it)")
    check_output_dir(a.out.parent, str(a.out))
    cfg = SyntheticConfig(kind=a.kind, n_frames=a.frames, width=a.width, height=a.height, seed=a.seed,
                          noise_sigma=a.noise, brightness_jitter=a.brightness,
                          brightness_per_camera=a.brightness_per_camera,
                          distort=False if a.no_distort else None, supersample=a.supersample)
    t0 = time.perf_counter()
    seq = render_sequence(cfg)
    out = write_sequence(seq, a.out, a.layout, a.sequence, overwrite=a.overwrite, progress=not a.no_progress)
    dt = time.perf_counter() - t0
    w, h = cfg.size
    print(f"{out}: {len(seq)} frames {w}x{h} ({a.kind}, seed {a.seed}), {seq.ground_truth.path_length_m():.1f} m, "
          f"{dt / len(seq):.3f} s/frame including writing")
    return 0


if __name__ == "__main__":
    sys.exit(main())

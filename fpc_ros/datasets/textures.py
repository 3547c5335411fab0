"""Procedural gray textures for the generated sequences, and their mip pyramid.

Every texture is periodic (it wraps at its size, a power of two) and holds structure at
several scales: band-limited noise, random rectangles from a few texels to a quarter of the
texture, Gaussian blobs, irregular brick courses and window-like frames. Nothing is
perfectly periodic inside one tile, so proximity matching between frames is not aliased, and
no region is flat. Values are float32 in [0, 1]. Deterministic by the numpy Generator given.

``TextureBank`` stacks the textures and all their mip levels (2x2 box averages) in one flat
float32 buffer, so a trilinear lookup of many pixels at different levels and in different
textures is a handful of vectorised gathers.
"""
from __future__ import annotations

import numpy as np

#: texture styles understood by ``make_texture``
STYLES = ("rects", "blobs", "bricks", "facade", "asphalt", "panels")


def band_noise(rng: np.random.Generator, size: int, lo: float, hi: float) -> np.ndarray:
    """Periodic noise (size, size) with energy between lo and hi cycles per texel; zero mean, unit std."""
    white = rng.standard_normal((size, size))
    f = np.fft.fftfreq(size)
    fr = np.sqrt(f[:, None] ** 2 + f[None, :] ** 2)
    # 1/f amplitude inside the band, smooth edges: natural-looking, no dominant period
    band = np.exp(-0.5 * (np.log(np.maximum(fr, 1e-6) / np.sqrt(lo * hi)) / np.log(hi / lo)) ** 2 * 4)
    band /= np.maximum(fr, 1.0 / size)
    band[0, 0] = 0.0
    out = np.real(np.fft.ifft2(np.fft.fft2(white) * band))
    return out / (out.std() + 1e-12)


def _wrap_block(tex: np.ndarray, y0: int, x0: int, h: int, w: int):
    s = tex.shape[0]
    return np.ix_(np.arange(y0, y0 + min(h, s)) % s, np.arange(x0, x0 + min(w, s)) % s)


def add_rects(tex: np.ndarray, rng: np.random.Generator, n: int, min_px: float, max_px: float,
              contrast: float, alpha_range=(0.6, 1.0)) -> None:
    """Blend n axis-aligned rectangles of log-uniform sizes into tex (in place), wrapping at the edges."""
    s = tex.shape[0]
    for _ in range(n):
        # max_px below min_px (a small texture: size / 24 < 3 at size 64): every rectangle is min_px
        h, w = np.exp(rng.uniform(np.log(min_px), np.log(max(max_px, min_px)), 2)).astype(int) + 1
        y0, x0 = rng.integers(0, s, 2)
        idx = _wrap_block(tex, y0, x0, h, w)
        a = rng.uniform(*alpha_range)
        tex[idx] = (1 - a) * tex[idx] + a * (0.5 + contrast * rng.uniform(-0.5, 0.5))


def add_blobs(tex: np.ndarray, rng: np.random.Generator, n: int, min_sigma: float, max_sigma: float,
              contrast: float) -> None:
    """Add n Gaussian blobs (bright or dark, log-uniform sigmas) to tex (in place), wrapping."""
    s = tex.shape[0]
    for _ in range(n):
        sig = float(np.exp(rng.uniform(np.log(min_sigma), np.log(max_sigma))))
        r = int(min(3 * sig + 1, s // 2 - 1))
        cy, cx = rng.uniform(0, s, 2)
        iy, ix = int(cy), int(cx)
        g = np.arange(-r, r + 1)
        gy = np.exp(-0.5 * ((g + iy - cy) / sig) ** 2)
        gx = np.exp(-0.5 * ((g + ix - cx) / sig) ** 2)
        idx = _wrap_block(tex, iy - r, ix - r, 2 * r + 1, 2 * r + 1)
        tex[idx] += contrast * rng.uniform(-0.5, 0.5) * np.outer(gy, gx)


def add_bricks(tex: np.ndarray, rng: np.random.Generator, row_px=(10, 28), len_px=(18, 70),
               contrast: float = 0.35, mortar: float = 0.15) -> None:
    """Irregular brick courses: rows of random height, bricks of random length and tone, mortar joints."""
    s = tex.shape[0]
    y = 0
    while y < s:
        h = int(rng.integers(*row_px))
        x = int(rng.integers(0, s))
        x_end = x + s
        while x < x_end:
            w = int(rng.integers(*len_px))
            idx = _wrap_block(tex, y, x, h, w)
            tex[idx] = 0.55 * tex[idx] + 0.45 * (0.5 + contrast * rng.uniform(-0.5, 0.5))
            tex[_wrap_block(tex, y, x, h, 2)] -= mortar  # vertical joint
            x += w
        tex[_wrap_block(tex, y, 0, 2, s)] -= mortar  # horizontal joint
        y += h


def add_windows(tex: np.ndarray, rng: np.random.Generator, n: int, contrast: float) -> None:
    """Window-like frames at jittered, non-periodic places: a frame, a dark pane with reflections, a bar."""
    s = tex.shape[0]
    for _ in range(n):
        h, w = int(rng.uniform(0.06, 0.2) * s), int(rng.uniform(0.05, 0.15) * s)
        y0, x0 = rng.integers(0, s, 2)
        f = max(2, int(rng.uniform(0.06, 0.15) * min(h, w)))
        tex[_wrap_block(tex, y0, x0, h, w)] = 0.5 + contrast * rng.uniform(0.1, 0.5)  # frame
        pane = _wrap_block(tex, y0 + f, x0 + f, h - 2 * f, w - 2 * f)
        ph, pw = max(h - 2 * f, 1), max(w - 2 * f, 1)
        refl = band_noise(rng, 64, 1 / 32, 1 / 4)
        val = 0.5 - contrast * rng.uniform(0.2, 0.5)
        reps = (min(ph, s) // 64 + 1, min(pw, s) // 64 + 1)
        block = val + 0.08 * np.tile(refl, reps)[: min(ph, s), : min(pw, s)]
        tex[pane] = block
        if rng.random() < 0.7:  # glazing bar
            tex[_wrap_block(tex, y0 + h // 2, x0, max(f // 2, 1), w)] = 0.5 + contrast * 0.3


def make_texture(style: str, rng: np.random.Generator, size: int = 512) -> np.ndarray:
    """One periodic texture (size, size) float32 in [0, 1] of the given style (see STYLES)."""
    if style not in STYLES:
        raise ValueError(f"texture style '{style}' is not one of {STYLES}")
    contrast = rng.uniform(0.55, 1.0)
    tex = 0.5 + 0.06 * contrast * band_noise(rng, size, 1 / 256, 1 / 8)
    k = size / 512.0
    if style == "rects":
        add_rects(tex, rng, int(60 * k * k), size / 40, size / 4, contrast)
        add_rects(tex, rng, int(500 * k * k), 3, size / 24, contrast)
        add_blobs(tex, rng, int(120 * k * k), 2, 12, contrast * 0.6)
    elif style == "blobs":
        add_blobs(tex, rng, int(60 * k * k), size / 40, size / 10, contrast)
        add_blobs(tex, rng, int(700 * k * k), 1.5, 8, contrast)
        add_rects(tex, rng, int(120 * k * k), 3, 14, contrast * 0.8)
    elif style == "bricks":
        add_bricks(tex, rng, contrast=0.4 * contrast)
        add_blobs(tex, rng, int(200 * k * k), 2, 10, contrast * 0.5)
        add_rects(tex, rng, int(40 * k * k), 6, size / 10, contrast * 0.8)
    elif style == "facade":
        add_rects(tex, rng, int(20 * k * k), size / 16, size / 4, contrast * 0.5)
        add_windows(tex, rng, int(14 * k * k), contrast)
        add_rects(tex, rng, int(250 * k * k), 3, 16, contrast * 0.7)
        add_blobs(tex, rng, int(150 * k * k), 2, 10, contrast * 0.5)
    elif style == "asphalt":
        tex += 0.05 * contrast * band_noise(rng, size, 1 / 8, 1 / 2.5)
        add_blobs(tex, rng, int(900 * k * k), 1.2, 6, contrast * 0.8)
        add_rects(tex, rng, int(60 * k * k), 8, size / 6, contrast * 0.4, alpha_range=(0.3, 0.6))
        add_rects(tex, rng, int(200 * k * k), 2, 8, contrast)
    elif style == "panels":
        add_rects(tex, rng, int(30 * k * k), size / 10, size / 3, contrast * 0.6, alpha_range=(0.9, 1.0))
        add_rects(tex, rng, int(300 * k * k), 4, size / 16, contrast, alpha_range=(0.9, 1.0))
        add_blobs(tex, rng, int(250 * k * k), 1.5, 10, contrast * 0.7)
    tex += 0.025 * band_noise(rng, size, 1 / 16, 1 / 2.5)  # fine grain everywhere: no flat patch
    lo, hi = np.percentile(tex, [0.5, 99.5])
    tex = 0.08 + 0.84 * (tex - lo) / max(hi - lo, 1e-6)
    return np.clip(tex, 0.0, 1.0).astype(np.float32)


class TextureBank:
    """N textures of one power-of-two size with all mip levels in one flat buffer.

    ``sample(tex_id, u, v, level)`` does trilinear lookups: tex_id (K,) int, u, v (K,) in texels
    of level 0 (wrapping), level (K,) float (0 = full resolution). Texels are stored as 8-bit
    grey with each texel's 2x2 bilinear neighbourhood packed in one uint32, so a bilinear tap
    is a single gather (lookups are memory bound).
    """

    def __init__(self, textures: list[np.ndarray]):
        size = textures[0].shape[0]
        if size & (size - 1) or any(t.shape != (size, size) for t in textures):
            raise ValueError("textures must all be square with the same power-of-two size")
        self.size = size
        self.n_levels = int(np.log2(size)) - 1  # down to 4x4
        chunks, offsets = [], np.zeros((len(textures), self.n_levels), dtype=np.int64)
        pos = 0
        for i, t in enumerate(textures):
            lvl = np.clip(t.astype(np.float64), 0.0, 1.0)
            for lv in range(self.n_levels):
                offsets[i, lv] = pos
                q = np.rint(lvl * 255.0).astype(np.uint32)
                right = np.roll(q, -1, axis=1)
                packed = q | (right << 8) | (np.roll(q, -1, axis=0) << 16) | (np.roll(right, -1, axis=0) << 24)
                chunks.append(packed.ravel())
                pos += q.size
                s = lvl.shape[0] // 2
                lvl = lvl.reshape(s, 2, s, 2).mean(axis=(1, 3))
        self.packed = np.concatenate(chunks)
        self.offsets = offsets

    def _bilinear(self, tex_id, u, v, lvl):
        s = np.int64(self.size) >> lvl
        scale = np.ldexp(np.float32(1.0), -lvl.astype(np.int32))
        x = u * scale - np.float32(0.5)
        y = v * scale - np.float32(0.5)
        x0f, y0f = np.floor(x), np.floor(y)
        fx, fy = x - x0f, y - y0f
        m = s - 1
        i = np.take(self.offsets.ravel(), tex_id * self.n_levels + lvl) + (y0f.astype(np.int64) & m) * s + (
            x0f.astype(np.int64) & m)
        taps = np.take(self.packed, i).view(np.uint8).reshape(-1, 4).astype(np.float32)  # (K, 4): t00 t01 t10 t11
        top = taps[:, 0] + (taps[:, 1] - taps[:, 0]) * fx
        bot = taps[:, 2] + (taps[:, 3] - taps[:, 2]) * fx
        return (top + (bot - top) * fy) * np.float32(1 / 255)

    def sample(self, tex_id: np.ndarray, u: np.ndarray, v: np.ndarray, level: np.ndarray) -> np.ndarray:
        """Trilinear lookup; returns (K,) values in [0, 1]."""
        level = np.clip(level, 0.0, self.n_levels - 1.0).astype(np.float32)
        l0 = np.minimum(level.astype(np.int64), self.n_levels - 2)
        fl = level - l0
        # keep texel coordinates small before the float32 maths
        span = float(self.size)  # (np.mod is slow; floor is not)
        u = (u - np.floor(u * (1.0 / span)) * span).astype(np.float32)
        v = (v - np.floor(v * (1.0 / span)) * span).astype(np.float32)
        a = self._bilinear(tex_id, u, v, l0)
        b = self._bilinear(tex_id, u, v, l0 + 1)
        return a + (b - a) * fl

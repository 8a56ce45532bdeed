"""Procedural textures (numpy/OpenCV), seeded, so that photos carry SIFT features."""

from __future__ import annotations

import cv2
import numpy as np


def fbm(shape: tuple[int, int], rng: np.random.Generator, base_cells: int = 4,
        octaves: int = 6, persistence: float = 0.55) -> np.ndarray:
    """Fractal value noise in [0, 1], float32, of the given (rows, cols)."""
    h, w = shape
    out = np.zeros((h, w), np.float32)
    amp, total = 1.0, 0.0
    cells = base_cells
    for _ in range(octaves):
        ch, cw = max(2, int(cells * h / max(h, w))), max(2, int(cells * w / max(h, w)))
        grid = rng.random((ch, cw), dtype=np.float32)
        out += amp * cv2.resize(grid, (w, h), interpolation=cv2.INTER_CUBIC)
        total += amp
        amp *= persistence
        cells *= 2
        if cells > max(h, w):
            break
    out /= total
    lo, hi = np.percentile(out, (1, 99))
    return np.clip((out - lo) / max(hi - lo, 1e-6), 0, 1)


def periodic_fbm(size: int, rng: np.random.Generator, beta: float = 2.0,
                 low_cut: float = 2.0) -> np.ndarray:
    """Tileable fractal noise in [0, 1] (float32): a 1/f^beta spectrum with random phases.

    It wraps seamlessly, so a texture sampled with BORDER_WRAP shows no seam.
    """
    fy = np.fft.fftfreq(size)[:, None] * size
    fx = np.fft.rfftfreq(size)[None, :] * size
    f = np.hypot(fx, fy)
    amp = np.where(f >= low_cut, 1.0 / np.maximum(f, 1e-9) ** (beta / 2), 0.0)
    phase = rng.uniform(0, 2 * np.pi, amp.shape)
    noise = np.fft.irfft2(amp * np.exp(1j * phase), s=(size, size)).astype(np.float32)
    lo, hi = np.percentile(noise, (1, 99))
    return np.clip((noise - lo) / max(hi - lo, 1e-9), 0, 1)


def speckles(shape: tuple[int, int], rng: np.random.Generator, count: int,
             radius: tuple[float, float]) -> np.ndarray:
    """Random blobs (stones, tufts) in [-1, 1]: the corner-like features SIFT likes."""
    h, w = shape
    out = np.zeros((h, w), np.float32)
    xs = rng.integers(0, w, count)
    ys = rng.integers(0, h, count)
    rs = rng.uniform(*radius, count)
    vs = rng.choice([-1.0, 1.0], count) * rng.uniform(0.4, 1.0, count)
    for x, y, r, v in zip(xs, ys, rs, vs):
        cv2.circle(out, (int(x), int(y)), max(1, int(r)), float(v), -1, cv2.LINE_AA)
    return cv2.GaussianBlur(out, (0, 0), 0.8)


def detail_tile(kind: str, size: int, rng: np.random.Generator) -> np.ndarray:
    """A seamless-enough detail layer around 1.0 (multiplies the ground colour)."""
    base = periodic_fbm(size, rng, beta=1.6, low_cut=4.0)
    spots = speckles((size, size), rng, count=size * size // 180, radius=(1.5, 6.0))
    if kind == "meadow":
        streak = cv2.blur(rng.random((size, size), dtype=np.float32), (1, 9))
        layer = 0.55 * base + 0.25 * streak + 0.35 * spots
    elif kind == "scrub":
        layer = 0.5 * base + 0.6 * spots
    else:
        layer = 0.6 * base + 0.45 * spots
    layer = layer - layer.mean()
    return (1.0 + layer / (3 * layer.std() + 1e-6)).astype(np.float32)


def facade(rng: np.random.Generator, width_m: float, height_m: float,
           px_per_m: int = 20) -> np.ndarray:
    """A building facade with windows, doors and weathering (BGR uint8)."""
    w, h = max(8, int(width_m * px_per_m)), max(8, int(height_m * px_per_m))
    wall = np.array(rng.choice([[170, 180, 195], [150, 160, 170], [120, 140, 175],
                                [200, 205, 210]]), np.float32)
    img = np.ones((h, w, 3), np.float32) * wall
    img *= (0.8 + 0.4 * fbm((h, w), rng, base_cells=6))[:, :, None]
    floor_h = 3.0 * px_per_m
    win_w = int(rng.uniform(0.9, 1.6) * px_per_m)
    pitch = int(rng.uniform(2.4, 3.6) * px_per_m)
    for top in np.arange(0.8 * px_per_m, h - floor_h * 0.6, floor_h):
        for left in np.arange(0.6 * px_per_m, w - win_w, pitch):
            glass = rng.uniform(40, 110)
            cv2.rectangle(img, (int(left), int(top)), (int(left + win_w), int(top + 1.3 * px_per_m)),
                          (glass, glass * 1.05, glass * 0.95), -1)
            cv2.rectangle(img, (int(left), int(top)), (int(left + win_w), int(top + 1.3 * px_per_m)),
                          (230, 230, 230), max(1, px_per_m // 10))
    return np.clip(img, 0, 255).astype(np.uint8)


def foliage(rng: np.random.Generator, size: int = 256) -> np.ndarray:
    """A tree crown as BGRA: leafy texture inside a ragged ellipse."""
    g = fbm((size, size), rng, base_cells=6, octaves=6)
    spots = speckles((size, size), rng, count=size * 3, radius=(1.0, 4.0))
    tone = np.clip(0.35 + 0.5 * g + 0.25 * spots, 0, 1.2)
    green = np.array(rng.choice([[40, 95, 55], [35, 80, 45], [50, 110, 75]]), np.float32)
    rgb = tone[:, :, None] * green[None, None, :] * 1.6
    yy, xx = np.mgrid[0:size, 0:size].astype(np.float32)
    r = np.hypot((xx - size / 2) / (size / 2), (yy - size / 2) / (size / 2))
    ragged = 0.78 + 0.22 * fbm((size, size), rng, base_cells=5, octaves=3)
    alpha = np.clip((ragged - r) * 12, 0, 1)
    out = np.dstack([np.clip(rgb, 0, 255), alpha * 255]).astype(np.uint8)
    return out

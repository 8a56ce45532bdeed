"""What the camera's sensor and encoder do to a rendered photo."""

from __future__ import annotations

import cv2
import numpy as np

from .scene import CameraSpec


def expose(img: np.ndarray, spec: CameraSpec, rng: np.random.Generator,
           blur_dir_px: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """Exposure change, vignetting, motion blur and sensor noise; uint8 BGR out."""
    out = img.astype(np.float32)
    gain = 1.0 + rng.normal(0, spec.exposure_jitter) if spec.exposure_jitter > 0 else 1.0
    gain *= 1.0 + spec.exposure_bias
    h, w = out.shape[:2]
    yy = (np.arange(h, dtype=np.float32) - h / 2) / (h / 2)
    xx = (np.arange(w, dtype=np.float32) - w / 2) / (w / 2)
    vignette = 1.0 - spec.vignetting * (yy[:, None] ** 2 + xx[None, :] ** 2) / 2
    out *= (gain * vignette)[:, :, None]
    length = float(np.hypot(*blur_dir_px)) + spec.motion_blur_px
    if length >= 1.0:
        k = int(np.ceil(length)) | 1
        kernel = np.zeros((k, k), np.float32)
        dx, dy = blur_dir_px if np.hypot(*blur_dir_px) > 0 else (1.0, 0.0)
        n = np.hypot(dx, dy)
        c = k // 2
        cv2.line(kernel, (int(round(c - dx / n * c)), int(round(c - dy / n * c))),
                 (int(round(c + dx / n * c)), int(round(c + dy / n * c))), 1.0, 1)
        out = cv2.filter2D(out, -1, kernel / kernel.sum())
    if spec.noise_sigma > 0:
        shot = np.sqrt(np.clip(out, 0, 255) / 255.0)
        out += rng.normal(0, 1, out.shape).astype(np.float32) * spec.noise_sigma * (0.5 + shot)
    return np.clip(out, 0, 255).astype(np.uint8)


def encode_jpeg(img: np.ndarray, quality: int) -> bytes:
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise RuntimeError("JPEG encoding failed")
    return buf.tobytes()

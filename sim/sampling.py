"""Sampling an image (texture, height field) at arbitrary float coordinates."""

from __future__ import annotations

import cv2
import numpy as np

_ROW = 4096  # cv2.remap wants maps narrower than 32767


def sample(img: np.ndarray, x: np.ndarray, y: np.ndarray, *, wrap: bool = False,
           interpolation: int = cv2.INTER_LINEAR) -> np.ndarray:
    """``img`` at column ``x``, row ``y`` (any shape, texel units); bilinear.

    Returns the shape of ``x`` (plus the channels of ``img``). Outside the image
    it repeats the border, or wraps with ``wrap``.
    """
    shape = np.shape(x)
    n = int(np.prod(shape)) if shape else 1
    rows = max(1, -(-n // _ROW))
    mx = np.zeros(rows * _ROW, np.float32)
    my = np.zeros(rows * _ROW, np.float32)
    mx[:n] = np.ravel(x)
    my[:n] = np.ravel(y)
    border = cv2.BORDER_WRAP if wrap else cv2.BORDER_REPLICATE
    out = cv2.remap(img, mx.reshape(rows, _ROW), my.reshape(rows, _ROW), interpolation,
                    borderMode=border)
    channels = out.shape[2:] if out.ndim == 3 else ()
    return out.reshape(rows * _ROW, *channels)[:n].reshape(tuple(shape) + tuple(channels))

"""Segmentation entry point: one photo in, its wires out (``segment(image, cfg)``)."""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from capture.errors import WirescanError

from .segment_paper import PaperConfig, segment_paper
from .segment_ridge import RidgeConfig, segment_ridge
from .wires2d import Wires2D

METHODS = ("paper", "default")


class SegmentationError(WirescanError):
    """A photo that cannot be segmented (empty, not an image)."""


@dataclass(frozen=True)
class SegmentConfig:
    method: str = "default"  # "paper" (Section III, the reference) or "default" (ridges)
    paper: PaperConfig = field(default_factory=PaperConfig)
    ridge: RidgeConfig = field(default_factory=RidgeConfig)


def to_gray(image: np.ndarray) -> np.ndarray:
    if image is None or image.size == 0 or min(image.shape[:2]) < 8:
        raise SegmentationError("empty image (or smaller than 8x8 pixels)")
    if image.ndim == 3:
        return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    return image


def segment(image: np.ndarray, cfg: SegmentConfig = SegmentConfig()) -> Wires2D:
    """The wires in one photo (BGR or grey), by ``cfg.method``."""
    gray = to_gray(image)
    if cfg.method == "paper":
        return segment_paper(gray, cfg.paper)
    if cfg.method == "default":
        return segment_ridge(gray, cfg.ridge, image if image.ndim == 3 else None)
    raise SegmentationError(f"unknown segmentation method {cfg.method!r}; use one of "
                            f"{', '.join(METHODS)}")

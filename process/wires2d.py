"""Wires found in one photo: ordered pixel polylines with normals (the segmentation output)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np


@dataclass
class Wire2D:
    id: int
    points_px: np.ndarray  # (N, 2) x, y, ordered from one end to the other
    normals: np.ndarray  # (N, 2) unit normals
    confidence: float  # 0..1
    width_px: float  # apparent width
    polarity: int = -1  # -1 darker than its background, +1 brighter
    # what the detector measured on the curve (coverage, residual, features); not written
    extra: dict = field(default_factory=dict, repr=False)

    @property
    def length_px(self) -> float:
        return float(np.sum(np.linalg.norm(np.diff(self.points_px, axis=0), axis=1)))

    def to_json(self) -> dict[str, Any]:
        return {
            "id": self.id,
            "confidence": round(float(self.confidence), 4),
            "width_px": round(float(self.width_px), 2),
            "polarity": self.polarity,
            "points_px": np.round(self.points_px, 2).tolist(),
            "normals": np.round(self.normals, 4).tolist(),
        }


@dataclass
class Wires2D:
    width: int
    height: int
    wires: list[Wire2D] = field(default_factory=list)
    count: int = 0  # the wire count (the paper's scan-line count, or len(wires))
    strength: np.ndarray | None = None  # uint8 (height, width): 0 no wire .. 255 certain
    method: str = ""

    def to_json(self) -> dict[str, Any]:
        return {"width": self.width, "height": self.height, "count": self.count,
                "method": self.method, "wires": [w.to_json() for w in self.wires]}

    def strength_map(self) -> np.ndarray:
        """The strength map, or one drawn from the wires if the method made none."""
        if self.strength is not None:
            return self.strength
        out = np.zeros((self.height, self.width), np.uint8)
        for w in self.wires:
            pts = np.round(w.points_px * 16).astype(np.int32)
            cv2.polylines(out, [pts], False, int(round(255 * w.confidence)),
                          max(1, int(round(w.width_px))), cv2.LINE_AA, shift=4)
        return out


def border_ends(points_px: np.ndarray, width: int, height: int, near_px: float) -> float:
    """The fraction of a polyline's two ends within ``near_px`` of the frame's border (a
    cable crosses the frame or ends at its support; a painted dash ends inside it)."""
    ends = np.asarray(points_px, float)[[0, -1]]
    edge = np.minimum(np.minimum(ends[:, 0], width - 1 - ends[:, 0]),
                      np.minimum(ends[:, 1], height - 1 - ends[:, 1]))
    return float(np.mean(edge <= near_px))


def normals_of(points: np.ndarray, smooth: int = 5) -> np.ndarray:
    """Unit normals (tangent rotated +90 deg) of an ordered polyline."""
    pts = np.asarray(points, float)
    if len(pts) < 2:
        return np.tile([0.0, 1.0], (len(pts), 1))
    k = max(1, min(smooth, len(pts) // 2))
    pad = np.vstack([np.repeat(pts[:1], k, 0), pts, np.repeat(pts[-1:], k, 0)])
    tangent = pad[2 * k:] - pad[:-2 * k]
    norm = np.linalg.norm(tangent, axis=1, keepdims=True)
    tangent = tangent / np.where(norm > 0, norm, 1)
    return np.column_stack([-tangent[:, 1], tangent[:, 0]])


def draw_overlay(image: np.ndarray, wires: Wires2D) -> np.ndarray:
    """The wires drawn on the photo, coloured by id, with their ids, for a person."""
    out = image.copy() if image.ndim == 3 else cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    scale = max(1, int(round(max(out.shape[:2]) / 1000)))
    palette = [(0, 0, 255), (0, 200, 255), (0, 255, 0), (255, 128, 0), (255, 0, 255),
               (255, 255, 0), (128, 0, 255), (0, 128, 255)]
    for w in wires.wires:
        color = palette[w.id % len(palette)]
        pts = np.round(w.points_px * 16).astype(np.int32)
        cv2.polylines(out, [pts], False, color, 2 * scale, cv2.LINE_AA, shift=4)
        x, y = w.points_px[len(w.points_px) // 2]
        cv2.putText(out, f"{w.id} ({w.confidence:.2f})", (int(x) + 4, int(y) - 4 * scale),
                    cv2.FONT_HERSHEY_SIMPLEX, 0.6 * scale, color, scale, cv2.LINE_AA)
    cv2.putText(out, f"{wires.method}: {wires.count} wire(s)", (10 * scale, 30 * scale),
                cv2.FONT_HERSHEY_SIMPLEX, 0.9 * scale, (255, 255, 255), 2 * scale, cv2.LINE_AA)
    return out

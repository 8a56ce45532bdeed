"""The paper's segmentation and counting (Section III), as the reference method.

Canny -> dilate -> erode -> left-to-right tracking (only to the right,
right-up or right-down neighbour) -> tracks shorter than 300 px dropped; the
count is the rounded mean number of tracks crossing vertical scan lines
every 100 px. The 300 px and 100 px are the paper's numbers at 6000 px width
and scale with the photo's width, as does the closing kernel (which must
bridge the two Canny edges of one wire: see shared/notes/library-facts.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .wires2d import Wire2D, Wires2D, normals_of

PAPER_WIDTH_PX = 6000


@dataclass(frozen=True)
class PaperConfig:
    """The paper's parameters, at its 6000 px width; scaled to each photo's width."""

    canny_low: int = 50
    canny_high: int = 150
    close_px_at_6000: float = 7.0  # dilate/erode kernel: bridges a wire's two edges
    min_track_px_at_6000: float = 300.0  # shorter tracks are discarded
    scan_step_px_at_6000: float = 100.0  # vertical scan lines for the count

    def scaled(self, width: int) -> tuple[int, int, int]:
        f = width / PAPER_WIDTH_PX
        kernel = max(3, int(round(self.close_px_at_6000 * f)) | 1)
        return kernel, max(10, int(round(self.min_track_px_at_6000 * f))), \
            max(2, int(round(self.scan_step_px_at_6000 * f)))


def segment_paper(gray: np.ndarray, cfg: PaperConfig = PaperConfig()) -> Wires2D:
    h, w = gray.shape
    kernel, min_len, step = cfg.scaled(w)
    edges = cv2.Canny(gray, cfg.canny_low, cfg.canny_high)
    k = np.ones((kernel, kernel), np.uint8)
    mask = cv2.erode(cv2.dilate(edges, k), k) > 0
    tracks = _track(mask, min_len)
    wires = []
    for i, pts in enumerate(tracks):
        wires.append(Wire2D(i, pts, normals_of(pts), min(1.0, len(pts) / w),
                            float(kernel), -1))
    count = _count(tracks, w, step)
    strength = (mask * 255).astype(np.uint8)
    keep = np.zeros_like(strength)
    for pts in tracks:
        cv2.polylines(keep, [np.round(pts).astype(np.int32)], False, 255, kernel)
    return Wires2D(w, h, wires, count, np.minimum(strength, keep), "paper")


def _runs(column: np.ndarray) -> list[tuple[int, int]]:
    """Vertical runs [start, end] of True in one column."""
    d = np.diff(np.concatenate([[0], column.astype(np.int8), [0]]))
    starts = np.flatnonzero(d == 1)
    ends = np.flatnonzero(d == -1) - 1
    return list(zip(starts.tolist(), ends.tolist()))


def _track(mask: np.ndarray, min_len: int) -> list[np.ndarray]:
    """Left-to-right tracking over column runs; each step goes right, right-up or right-down."""
    h, w = mask.shape
    runs = [_runs(mask[:, x]) for x in range(w)]
    used = [np.zeros(len(r), bool) for r in runs]
    tracks: list[np.ndarray] = []
    for x0 in range(w):
        for i0, run in enumerate(runs[x0]):
            if used[x0][i0]:
                continue
            used[x0][i0] = True
            pts = [(x0, 0.5 * (run[0] + run[1]))]
            lo, hi = run
            x = x0
            while x + 1 < w:
                best, best_d = -1, None
                y = 0.5 * (lo + hi)
                for j, (a, b) in enumerate(runs[x + 1]):
                    if used[x + 1][j] or b < lo - 1 or a > hi + 1:  # only the 3 neighbours
                        continue
                    dist = abs(0.5 * (a + b) - y)
                    if best_d is None or dist < best_d:
                        best, best_d = j, dist
                if best < 0:
                    break
                x += 1
                used[x][best] = True
                lo, hi = runs[x][best]
                pts.append((x, 0.5 * (lo + hi)))
            if len(pts) >= min_len:
                tracks.append(np.array(pts, float))
    return tracks


def _count(tracks: list[np.ndarray], width: int, step: int) -> int:
    counts = []
    for x in range(step // 2, width, step):
        counts.append(sum(1 for t in tracks if t[0, 0] <= x <= t[-1, 0]))
    return int(round(float(np.mean(counts)))) if counts else 0

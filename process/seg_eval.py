"""Scoring wire segmentation against ground truth, as the PLD-UAV benchmark does.

A predicted pixel matches a ground-truth pixel within ``0.0075 x diagonal``,
one to one; precision, recall and F1 are accumulated over the data set and
reported at the best data-set-wide confidence threshold (ODS). PLDM's ground
truth marks the two *edges* of each wire, so each detected wire is drawn as
its two edges (centre +- width/2) for this score.

The one-to-one matching is greedy by distance (nearest pairs first), close to
the benchmark's minimum-cost assignment and never more generous than it.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.spatial import cKDTree

from .wires2d import Wires2D

TOLERANCE_FRAC = 0.0075


def edges_map(wires: Wires2D, min_confidence: float = 0.0, two_edges: bool = True
              ) -> np.ndarray:
    """Thin (1 px) boolean map of the wires, as edges or as centre lines."""
    out = np.zeros((wires.height, wires.width), np.uint8)
    for w in wires.wires:
        if w.confidence < min_confidence:
            continue
        offsets = (-0.5, 0.5) if two_edges else (0.0,)
        for o in offsets:
            pts = w.points_px + o * max(w.width_px, 1.0) * w.normals
            cv2.polylines(out, [np.round(pts * 16).astype(np.int32)], False, 1, 1, shift=4)
    return out > 0


def thin(mask: np.ndarray) -> np.ndarray:
    """Zhang-Suen thinning of a boolean mask (for ground truth drawn thicker than 1 px)."""
    img = mask.astype(np.uint8).copy()
    changed = True
    while changed:
        changed = False
        for step in (0, 1):
            p = np.pad(img, 1)
            n = [p[:-2, 1:-1], p[:-2, 2:], p[1:-1, 2:], p[2:, 2:], p[2:, 1:-1], p[2:, :-2],
                 p[1:-1, :-2], p[:-2, :-2]]
            b = sum(n)
            a = sum((n[i] == 0) & (n[(i + 1) % 8] == 1) for i in range(8))
            if step == 0:
                c = (n[0] * n[2] * n[4] == 0) & (n[2] * n[4] * n[6] == 0)
            else:
                c = (n[0] * n[2] * n[6] == 0) & (n[0] * n[4] * n[6] == 0)
            kill = (img == 1) & (b >= 2) & (b <= 6) & (a == 1) & c
            if kill.any():
                img[kill] = 0
                changed = True
    return img > 0


def match_counts(pred: np.ndarray, gt: np.ndarray) -> tuple[int, int, int, int]:
    """(matched predicted, predicted, matched ground truth, ground truth) pixel counts."""
    tol = TOLERANCE_FRAC * float(np.hypot(*gt.shape))
    p = np.argwhere(pred)
    g = np.argwhere(gt)
    if len(p) == 0 or len(g) == 0:
        return 0, len(p), 0, len(g)
    tree = cKDTree(g)
    dist, idx = tree.query(p, k=min(8, len(g)), distance_upper_bound=tol)
    dist = np.atleast_2d(dist.T).T if dist.ndim == 1 else dist
    idx = np.atleast_2d(idx.T).T if idx.ndim == 1 else idx
    pi, kk = np.nonzero(np.isfinite(dist))
    order = np.argsort(dist[pi, kk], kind="stable")
    used_p = np.zeros(len(p), bool)
    used_g = np.zeros(len(g), bool)
    for i in order:
        a, b = pi[i], idx[pi[i], kk[i]]
        if not used_p[a] and not used_g[b]:
            used_p[a] = used_g[b] = True
    return int(used_p.sum()), len(p), int(used_g.sum()), len(g)


@dataclass
class Score:
    precision: float
    recall: float
    f1: float
    threshold: float


def best_f1(results: list[tuple[Wires2D, np.ndarray]], thresholds: np.ndarray | None = None,
            two_edges: bool = True) -> Score:
    """ODS score over a data set of (prediction, boolean ground-truth edges)."""
    if thresholds is None:
        thresholds = np.linspace(0.0, 0.95, 20)
    best = Score(0.0, 0.0, 0.0, 0.0)
    for t in thresholds:
        mp = np_ = mg = ng = 0
        for wires, gt in results:
            a, b, c, d = match_counts(edges_map(wires, t, two_edges), gt)
            mp, np_, mg, ng = mp + a, np_ + b, mg + c, ng + d
        prec = mp / np_ if np_ else 0.0
        rec = mg / ng if ng else 0.0
        f = 2 * prec * rec / (prec + rec) if prec + rec > 0 else 0.0
        if f > best.f1:
            best = Score(prec, rec, f, float(t))
    return best


def load_pldm_gt(path: str) -> np.ndarray:
    """The boolean boundary map of a PLD-UAV ``.mat`` ground-truth file (BSDS format)."""
    from scipy.io import loadmat

    gt = loadmat(path)["groundTruth"]
    return thin(gt[0, 0]["Boundaries"][0, 0] > 0)

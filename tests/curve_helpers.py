"""Helpers for tests that give the association synthetic photos: known wires projected
into known cameras, with pixel noise, as the segmentation would hand them over."""

from __future__ import annotations

import numpy as np

from process.wires2d import Wire2D, Wires2D, normals_of


def photo_curves(cam, pose, wires_points: list[np.ndarray], rng: np.random.Generator,
                 noise_px: float, shown=None) -> tuple[Wires2D, dict[int, int]]:
    """One photo's curves: each wire's in-frame points (those ``shown`` keeps, a mask
    per wire's points, all by default) if at least 50, with Gaussian noise; and which
    wire each curve id shows."""
    found, truth_of = [], {}
    for wi, pts in enumerate(wires_points):
        uv, front = cam.project(pose, pts)
        ok = front & cam.in_image(np.nan_to_num(uv, nan=-1e9))
        if shown is not None:
            ok &= shown(pts)
        if ok.sum() < 50:
            continue
        p = uv[ok] + rng.normal(0, noise_px, (ok.sum(), 2))
        found.append(Wire2D(len(found), p, normals_of(p), 0.5, 2.0))
        truth_of[found[-1].id] = wi
    return Wires2D(cam.width, cam.height, found, len(found)), truth_of

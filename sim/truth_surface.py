"""The simulator's true surface under the line, and the true clearance over it: what
the clearance bench and the DSM test measure ``process``'s clearance against.

The surface is everything solid as the renderer draws it: the terrain, each tree's two
crossed crown quads (an ellipse of crown in each) and trunk, roofs, fence tops, sampled
every ``SAMPLE_M``. The true clearance of a wire metre uses ``process``'s definition
(``process/clearance.py``): height over the highest surface point within
``CELL_RADIUS_M`` horizontally and under it.
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from process.clearance import CELL_RADIUS_M

SAMPLE_M = 0.2  # the true surface sampled this finely (the 2 m cell holds ~300 samples)


def true_surface(world, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Points of everything solid between ``lo`` and ``hi`` (2D), in enu."""
    xs = np.arange(lo[0], hi[0], SAMPLE_M)
    ys = np.arange(lo[1], hi[1], SAMPLE_M)
    gx, gy = np.meshgrid(xs, ys)
    parts = [np.column_stack([gx.ravel(), gy.ravel(),
                              world.terrain.height(gx.ravel(), gy.ravel())])]
    for tr in world.trees:  # two crossed vertical quads, an ellipse of crown in each
        r = tr.crown_radius_m
        c = np.asarray(tr.base_enu_m, float) + [0, 0, tr.height_m - r]
        if np.any(c[:2] < lo - r) or np.any(c[:2] > hi + r):
            continue
        u, v = np.meshgrid(np.arange(-r, r, SAMPLE_M), np.arange(-r, r, SAMPLE_M))
        inside = (u / r) ** 2 + (v / r) ** 2 <= 1
        for yaw in (tr.yaw_rad, tr.yaw_rad + math.pi / 2):
            d = np.array([math.cos(yaw), math.sin(yaw), 0.0])
            parts.append(c + np.outer(u[inside], d) + np.outer(v[inside], [0, 0, 1.0]))
        trunk = np.arange(0, tr.height_m - r, SAMPLE_M)
        parts.append(np.asarray(tr.base_enu_m) + np.outer(trunk, [0, 0, 1.0]))
    for b in world.buildings:
        base = np.asarray(b.corners_enu_m, float)
        a, e1, e2 = base[0], base[1] - base[0], base[3] - base[0]
        s, t = np.meshgrid(np.arange(0, 1, SAMPLE_M / np.linalg.norm(e1)),
                           np.arange(0, 1, SAMPLE_M / np.linalg.norm(e2)))
        roof = a + np.outer(s.ravel(), e1) + np.outer(t.ravel(), e2) + [0, 0, b.height_m]
        parts.append(roof)
    for f in world.fences:
        posts = np.asarray(f.posts_enu_m, float)
        for p0, p1 in itertools.pairwise(posts):
            k = np.linspace(0, 1, max(2, int(np.linalg.norm(p1 - p0) / SAMPLE_M)))
            parts.append(p0 + np.outer(k, p1 - p0) + [0, 0, f.height_m])
    pts = np.vstack(parts)
    keep = np.all((pts[:, :2] >= lo) & (pts[:, :2] <= hi), axis=1)
    return pts[keep]


def true_clearance(points_enu: np.ndarray, truth_wire: np.ndarray, surface: np.ndarray
                   ) -> np.ndarray:
    """At each of our wire metres (x, y): the true wire's height there (the nearest true
    wire point horizontally) over the highest true surface point within 2 m under it."""
    from scipy.spatial import cKDTree

    tw = cKDTree(truth_wire[:, :2])
    ts = cKDTree(surface[:, :2])
    out = np.full(len(points_enu), np.nan)
    for i, p in enumerate(points_enu):
        _, j = tw.query(p[:2])
        z = truth_wire[j, 2]
        idx = ts.query_ball_point(p[:2], CELL_RADIUS_M)
        under = surface[idx][surface[idx][:, 2] < z]
        if len(under):
            out[i] = z - under[:, 2].max()
    return out

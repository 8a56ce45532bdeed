"""The simulator's true surface under the line, and the true clearance over it: what
the clearance bench and the DSM test measure ``process``'s clearance against.

The surface is everything solid as the renderer draws it: the terrain, each tree's two
crossed crown quads (where the crown's texture is opaque: its ragged rim) and trunk, roofs, fence tops, sampled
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
    return true_surface_normals(world, lo, hi)[0]


def true_surface_normals(world, lo: np.ndarray, hi: np.ndarray
                         ) -> tuple[np.ndarray, np.ndarray]:
    """(points, unit normals) of everything solid between ``lo`` and ``hi`` (2D), in
    enu; the normal is NaN where the surface faces every way (a trunk)."""
    xs = np.arange(lo[0], hi[0], SAMPLE_M)
    ys = np.arange(lo[1], hi[1], SAMPLE_M)
    gx, gy = np.meshgrid(xs, ys)
    x, y = gx.ravel(), gy.ravel()
    h = 0.5 * SAMPLE_M
    dzdx = (world.terrain.height(x + h, y) - world.terrain.height(x - h, y)) / (2 * h)
    dzdy = (world.terrain.height(x, y + h) - world.terrain.height(x, y - h)) / (2 * h)
    parts = [np.column_stack([x, y, world.terrain.height(x, y)])]
    normals = [np.column_stack([-dzdx, -dzdy, np.ones_like(x)])]
    for tr in world.trees:  # two crossed vertical quads, the crown's texture on each
        r = tr.crown_radius_m
        c = np.asarray(tr.base_enu_m, float) + [0, 0, tr.height_m - r]
        if np.any(c[:2] < lo - r) or np.any(c[:2] > hi + r):
            continue
        u, v = np.meshgrid(np.arange(-r, r, SAMPLE_M), np.arange(-r, r, SAMPLE_M))
        inside = crown_opaque(tr, u, v)
        for yaw in (tr.yaw_rad, tr.yaw_rad + math.pi / 2):
            d = np.array([math.cos(yaw), math.sin(yaw), 0.0])
            parts.append(c + np.outer(u[inside], d) + np.outer(v[inside], [0, 0, 1.0]))
            normals.append(np.tile([-d[1], d[0], 0.0], (int(inside.sum()), 1)))
        trunk = np.arange(0, tr.height_m - r, SAMPLE_M)
        parts.append(np.asarray(tr.base_enu_m) + np.outer(trunk, [0, 0, 1.0]))
        normals.append(np.full((len(trunk), 3), np.nan))
    for b in world.buildings:
        base = np.asarray(b.corners_enu_m, float)
        a, e1, e2 = base[0], base[1] - base[0], base[3] - base[0]
        s, t = np.meshgrid(np.arange(0, 1, SAMPLE_M / np.linalg.norm(e1)),
                           np.arange(0, 1, SAMPLE_M / np.linalg.norm(e2)))
        roof = a + np.outer(s.ravel(), e1) + np.outer(t.ravel(), e2) + [0, 0, b.height_m]
        parts.append(roof)
        normals.append(np.tile([0.0, 0.0, 1.0], (len(roof), 1)))
    for f in world.fences:
        posts = np.asarray(f.posts_enu_m, float)
        for p0, p1 in itertools.pairwise(posts):
            k = np.linspace(0, 1, max(2, int(np.linalg.norm(p1 - p0) / SAMPLE_M)))
            parts.append(p0 + np.outer(k, p1 - p0) + [0, 0, f.height_m])
            d = (p1 - p0)[:2] / max(float(np.linalg.norm((p1 - p0)[:2])), 1e-9)
            normals.append(np.tile([-d[1], d[0], 0.0], (len(k), 1)))  # the fence's face
    pts, nrm = np.vstack(parts), np.vstack(normals)
    nrm = nrm / np.linalg.norm(nrm, axis=1, keepdims=True)
    keep = np.all((pts[:, :2] >= lo) & (pts[:, :2] <= hi), axis=1)
    return pts[keep], nrm[keep]


# a crown texture's pixel is drawn solid from this opacity on: the renderer blends the
# texture by its alpha, and the alpha ramps from 0 to 1 over 1/12 of the radius at the
# ragged rim (sim/textures.foliage), so 0.5 is the rim's middle (0.1 or 0.9 would move
# the rim by ~0.03 r, a tenth of a metre at the largest crowns)
CROWN_ALPHA = 0.5


def crown_alpha(tree) -> np.ndarray:
    """The crown texture's alpha, 0-1 (float32, what ``crown_opaque`` samples)."""
    return tree.texture[:, :, 3].astype(np.float32) / 255.0


def crown_opaque(tree, u_m: np.ndarray, v_m: np.ndarray, alpha: np.ndarray | None = None
                 ) -> np.ndarray:
    """Where on a crown quad (u across it, v up from the crown's centre, metres) the
    renderer draws the crown: the texture's alpha there (sim/render.py maps the texture's
    first row to the quad's top, +r, and its first column to -r) at least CROWN_ALPHA.
    The texture's rim is ragged (0.74-0.96 of the radius at the top: random-22's
    corridor crowns drawn 0.19 m lower than a full ellipse's top at the median, 0.57 m at
    p95), so a full ellipse of radius r is not what the photos show. ``alpha``: the
    tree's ``crown_alpha`` if the caller has it (a copy of the texture per call was 4 of
    random-12's 10 s in ``photos_seeing``)."""
    import cv2

    r = tree.crown_radius_m
    alpha = crown_alpha(tree) if alpha is None else alpha
    th, tw = alpha.shape
    u_m, v_m = np.atleast_2d(np.asarray(u_m, float)), np.atleast_2d(np.asarray(v_m, float))
    col = ((u_m + r) / (2 * r) * (tw - 1)).astype(np.float32)
    row = ((r - v_m) / (2 * r) * (th - 1)).astype(np.float32)
    a = cv2.remap(alpha, col, row, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                  borderValue=0.0)
    return a >= CROWN_ALPHA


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


def true_tops(points_enu: np.ndarray, truth_wire: np.ndarray, surface: np.ndarray
              ) -> np.ndarray:
    """(M, 3) the highest true surface point within the 2 m cell under each wire metre
    (under the true wire there); NaN where there is none."""
    from scipy.spatial import cKDTree

    tw = cKDTree(truth_wire[:, :2])
    ts = cKDTree(surface[:, :2])
    out = np.full((len(points_enu), 3), np.nan)
    for i, p in enumerate(points_enu):
        z = truth_wire[tw.query(p[:2])[1], 2]
        cell = surface[ts.query_ball_point(p[:2], CELL_RADIUS_M)]
        cell = cell[cell[:, 2] < z]
        if len(cell):
            out[i] = cell[np.argmax(cell[:, 2])]
    return out


OCCLUDER_M = 0.15  # a ray passing this close to a true surface sample (0.2 m apart) hits it
RAY_STEP_M = 0.1
NEAR_TARGET_M = 0.5  # the last stretch of the ray: the target's own surface


# a photo sees a surface where the cell's width of it (2 x CELL_RADIUS_M), foreshortened
# by the angle it is seen at, spans at least one matching block in the photo: SGBM's
# 5 px block, the smallest patch stereo measures. A crown quad seen edge-on (the renderer
# draws a crown as two crossed vertical quads: the one pointing at the camera is a line
# in the photo) is not seen, though no ray to it is blocked (random-22, 1 MP: 8 of the
# 10 worst metres' true tops lay on such a quad, 3-5 m from the quad stereo saw)
MIN_SEEN_PX = 5.0


def _crown_quads(world) -> list[tuple]:
    """Per tree, per quad in the order sim/render.py draws them: (tree, centre, axis
    across the quad, its normal, the crown's alpha), horizontal axes."""
    out = []
    for tr in world.trees:
        c = np.asarray(tr.base_enu_m, float) + [0, 0, tr.height_m - tr.crown_radius_m]
        alpha = crown_alpha(tr)
        for yaw in (tr.yaw_rad, tr.yaw_rad + math.pi / 2):
            d = np.array([math.cos(yaw), math.sin(yaw), 0.0])
            out.append((tr, c, d, np.array([-d[1], d[0], 0.0]), alpha))
    return out


def _on_quad(target: np.ndarray, quads: list, near: list[int]) -> int | None:
    """The crown quad (index into ``quads``) the target lies on (within a sample), if any."""
    for k in near:
        tr, c, d, n, _ = quads[k]
        off = target - c
        if abs(float(off @ n)) <= 0.5 * SAMPLE_M and abs(float(off @ d)) <= tr.crown_radius_m \
                and abs(float(off[2])) <= tr.crown_radius_m:
            return k
    return None


def _painted_over(cam: np.ndarray, target: np.ndarray, own: int | None, quads: list,
                  near: list[int]) -> bool:
    """Whether a crown quad the renderer draws after the target's own surface covers its
    pixel, whatever its depth: sim/render.py paints the ground first, then objects far to
    near by the distance of their base, each tree's second quad over its first, so a
    crown drawn later hides the target even where it lies behind it (random-22: the
    nearer half of every crown's first quad is painted over by the second)."""
    ray = target - cam
    dist = float(np.linalg.norm(ray))
    if own is None:  # the ground (or a roof, a fence): every crown is drawn after it
        later = near
    else:
        d_own = float(np.linalg.norm(np.asarray(quads[own][0].base_enu_m) - cam))
        later = [k for k in near if k != own and (
            quads[k][0] is quads[own][0] and k > own
            or quads[k][0] is not quads[own][0]
            and float(np.linalg.norm(np.asarray(quads[k][0].base_enu_m) - cam)) < d_own)]
    for k in later:
        tr, c, d, n, alpha = quads[k]
        den = float(ray @ n)
        if abs(den) < 1e-9:
            continue
        t = float((c - cam) @ n) / den  # along the ray, 1 at the target
        if t <= 0 or (own is None and t >= 1.0 - NEAR_TARGET_M / dist):
            continue  # behind the camera; on the ground: at or under the ground point
        x = cam + t * ray
        off = x - c
        if crown_opaque(tr, np.array([[float(off @ d)]]), np.array([[float(off[2])]]),
                        alpha)[0, 0]:
            return True
    return False


def photos_seeing(targets_enu: np.ndarray, photos: list[dict], camera: dict,
                  surface: np.ndarray, normals: np.ndarray | None = None,
                  world=None, per_photo: bool = False) -> np.ndarray:
    """How many of the true photos see each target point: in front of the camera,
    inside the image (with its distortion), and no true surface sample within
    OCCLUDER_M of the ray before the last NEAR_TARGET_M (trees, roofs, the ground in
    between; the wires, a few cm thick, are left out). With ``normals`` (per surface
    sample, from ``true_surface_normals``; the target's is its nearest sample's), the
    target's surface must also show MIN_SEEN_PX of the cell's width in the photo. With
    ``world``, what the renderer paints over the target is not seen either
    (``_painted_over``: its draw order, not depth, decides what a photo shows).
    ``per_photo``: (targets, photos) bool, which photo sees which target."""
    import cv2
    from scipy.spatial import cKDTree

    from capture.rotations import quat_to_matrix

    K = np.asarray(camera["K"], float).reshape(3, 3)
    D = np.asarray(camera["D"], float)
    w, h = camera["width"], camera["height"]
    tree = cKDTree(surface)
    seen = np.zeros((len(targets_enu), len(photos)), bool)
    ok_t = np.all(np.isfinite(targets_enu), axis=1)
    t_normal = np.full((len(targets_enu), 3), np.nan)
    if normals is not None and ok_t.any():
        t_normal[ok_t] = normals[tree.query(targets_enu[ok_t])[1]]
    focal_px = float(K[0, 0])
    quads = _crown_quads(world) if world is not None else []
    if quads:
        q_tree = cKDTree(np.array([q[1][:2] for q in quads]))
        q_reach = max(q[0].crown_radius_m for q in quads) + 0.5
        own = {}
    for n_ph, ph in enumerate(photos):
        R = quat_to_matrix(ph["q_enu_camera_xyzw"])  # camera -> enu
        c = np.asarray(ph["position_enu_m"], float)
        pc = (targets_enu[ok_t] - c) @ R
        front = pc[:, 2] > 0.5
        uv = np.full((len(pc), 2), -1.0)
        if front.any():
            uv[front] = cv2.projectPoints(pc[front].reshape(-1, 1, 3), np.zeros(3),
                                          np.zeros(3), K, D)[0].reshape(-1, 2)
        inside = front & (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
        idx = np.nonzero(ok_t)[0][inside]
        for k in idx:
            t = targets_enu[k]
            d = np.linalg.norm(t - c)
            if np.all(np.isfinite(t_normal[k])):  # foreshortened below a block: edge-on
                facing = abs(float(np.dot(t_normal[k], (t - c) / d)))
                if facing * 2 * CELL_RADIUS_M * focal_px / d < MIN_SEEN_PX:
                    continue
            if quads and k not in own:
                own[k] = _on_quad(t, quads, q_tree.query_ball_point(t[:2], q_reach))
            if not quads or own[k] is None:  # the ground, a roof: hidden by what is before
                s = np.arange(0.0, d - NEAR_TARGET_M, RAY_STEP_M)
                ray = c + np.outer(s / d, t - c)
                dist, j = tree.query(ray, distance_upper_bound=OCCLUDER_M)
                near = np.isfinite(dist)
                # a surface the ray passes through or under (its nearest sample not below
                # the ray): a grazing ray over a roof or the ground passes over its samples
                if np.any(surface[j[near], 2] >= ray[near, 2]):
                    continue
            if quads:
                # a crown, as the renderer paints it: hidden only by the crowns drawn
                # after it (nothing drawn before it, the ray-cast ground included, covers
                # it), which the ray meets anywhere up to a crown's reach past the target
                s2 = np.arange(0.0, d + q_reach, 1.0)
                pts2 = c[:2] + np.outer(s2 / d, (t - c)[:2])
                cand = sorted({i for lst in q_tree.query_ball_point(pts2, q_reach)
                               for i in lst})
                if _painted_over(c, t, own[k], quads, cand):
                    continue
            seen[k, n_ph] = True
    return seen if per_photo else seen.sum(axis=1)


def similarity(src: np.ndarray, dst: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """(scale, R, t) with dst ~ scale R src + t, least squares (Umeyama 1991)."""
    ms, md = src.mean(axis=0), dst.mean(axis=0)
    a, b = src - ms, dst - md
    U, S, Vt = np.linalg.svd(b.T @ a / len(src))
    E = np.eye(3)
    if np.linalg.det(U @ Vt) < 0:
        E[2, 2] = -1
    R = U @ E @ Vt
    scale = float(np.trace(np.diag(S) @ E) / (a ** 2).sum(axis=1).mean())
    return scale, R, md - scale * R @ ms

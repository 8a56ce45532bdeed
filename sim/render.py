"""Photo renderer: the synthetic world seen through a calibrated camera.

Terrain and sky are ray-cast per pixel (true perspective, so SIFT features
on the ground are consistent between photos); buildings, trees, fences and
pylons are drawn far to near on top; the wires last, anti-aliased, with the
width their diameter has at their distance (never under ~1.5 px: a thinner
wire is drawn 1.5 px wide with proportionally less contrast, as a sub-pixel
wire looks). Everything is rendered in a pinhole canvas and then warped
through the ``plumb_bob`` distortion of the camera.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from process.camera_model import CameraModel, Pose

from .sampling import sample
from .scene import LightSpec
from .world import World, sun_vector

SKY_ZENITH = np.array([200, 150, 95], np.float32)  # BGR
SKY_HORIZON = np.array([235, 220, 205], np.float32)
HAZE = np.array([215, 205, 195], np.float32)
WIRE_BGR = np.array([38, 38, 42], np.float32)
SUN = np.array([0.4, -0.5, 0.77]) / np.linalg.norm([0.4, -0.5, 0.77])
CLOUD_ALTITUDE_M = 1500.0
CLOUD_TEXEL_M = 12.0
MIN_WIRE_PX = 1.5
OVERCAST_ZENITH = np.array([175, 172, 168], np.float32)
OVERCAST_HORIZON = np.array([215, 213, 210], np.float32)
NEAR_M = 0.3


class Renderer:
    """Renders photos of one world through one camera (caches per camera)."""

    def __init__(self, world: World, camera: CameraModel) -> None:
        self.world = world
        self.camera = camera
        self._canvas_setup()
        self._detail_mips = [world.detail]
        while self._detail_mips[-1].shape[0] > 8:
            self._detail_mips.append(cv2.pyrDown(self._detail_mips[-1]))
        ground = world.ground_map.astype(np.float32)
        self._ground = ground
        self._ground_flat = cv2.GaussianBlur(ground, (0, 0), 40)
        hx = cv2.Sobel(world.terrain.heights, cv2.CV_32F, 1, 0, ksize=3) / (
            8 * world.terrain.spacing_m)
        hy = cv2.Sobel(world.terrain.heights, cv2.CV_32F, 0, 1, ksize=3) / (
            8 * world.terrain.spacing_m)
        self._grad = (hx, hy)
        light = world.scene.light
        self.light = light
        self.sun = SUN if light == LightSpec() else sun_vector(light)
        # haze over objects and wires too (the built-in scenes were tuned without it)
        self._fog_objects = light != LightSpec()

    # ------------------------------------------------------------------ canvas
    def _canvas_setup(self) -> None:
        cam = self.camera
        if not cam.has_distortion:
            self.canvas_K = cam.K.copy()
            self.canvas_size = (cam.width, cam.height)
            self._maps = None
            return
        ys, xs = np.mgrid[0:cam.height, 0:cam.width].astype(np.float32)
        pix = np.stack([xs.ravel(), ys.ravel()], axis=1)
        norm = cam.undistort_pixels(pix).astype(np.float32)
        f = cam.K[0, 0], cam.K[1, 1]
        nx, ny = norm[:, 0], norm[:, 1]
        x0, x1 = float(nx.min()), float(nx.max())
        y0, y1 = float(ny.min()), float(ny.max())
        w = int(math.ceil((x1 - x0) * f[0])) + 3
        h = int(math.ceil((y1 - y0) * f[1])) + 3
        K = np.array([[f[0], 0, -x0 * f[0] + 1], [0, f[1], -y0 * f[1] + 1], [0, 0, 1.0]])
        self.canvas_K = K
        self.canvas_size = (w, h)
        mx = (nx * K[0, 0] + K[0, 2]).reshape(cam.height, cam.width)
        my = (ny * K[1, 1] + K[1, 2]).reshape(cam.height, cam.width)
        self._maps = (mx.astype(np.float32), my.astype(np.float32))

    # ------------------------------------------------------------------ main
    def render(self, pose: Pose, *, objects: bool = True, wires: bool = True) -> np.ndarray:
        """BGR uint8 photo (before sensor effects) from ``pose``.

        ``objects`` and ``wires`` leave those layers out (ground truth checks).
        """
        w, h = self.canvas_size
        K = self.canvas_K
        R = pose.R_enu_camera
        u = ((np.arange(w, dtype=np.float32) - K[0, 2]) / K[0, 0])
        v = ((np.arange(h, dtype=np.float32) - K[1, 2]) / K[1, 1])
        d = [(R[i, 0] * u[None, :] + R[i, 1] * v[:, None] + R[i, 2]).astype(np.float32)
             for i in range(3)]
        t = self._ground_hits(pose, d)
        hit = np.isfinite(t)
        canvas = np.empty((h, w, 3), np.float32)
        if hit.any():
            canvas[hit] = self._ground_color(pose, d, t, hit)
        if not hit.all():
            canvas[~hit] = self._sky(pose, d, ~hit)
        self._draw_objects(canvas, pose, objects, wires)
        if self.light.glare > 0:
            self._glare(canvas, d)
        out = np.clip(canvas, 0, 255).astype(np.uint8)
        if self._maps is not None:
            out = cv2.remap(out, self._maps[0], self._maps[1], cv2.INTER_LINEAR,
                            borderMode=cv2.BORDER_REPLICATE)
        return out

    def _glare(self, canvas: np.ndarray, d: list[np.ndarray]) -> None:
        """Veiling glare towards the sun (backlight): light scattered in the lens lifts the
        dark parts of the photo, most near the sun's direction."""
        s = self.sun
        cos = (d[0] * s[0] + d[1] * s[1] + d[2] * s[2]) / np.sqrt(d[0] ** 2 + d[1] ** 2
                                                                   + d[2] ** 2)
        veil = self.light.glare * (0.25 * np.exp(-(1 - cos) / 0.15)
                                   + 0.6 * np.exp(-(1 - cos) / 0.02))
        canvas += veil[:, :, None] * (255 - canvas)

    def _fog(self, dist_m: float) -> float:
        return (1 - math.exp(-dist_m / self.light.haze_visibility_m)) if self._fog_objects \
            else 0.0

    # ------------------------------------------------------------------ sky
    def _sky(self, pose: Pose, d: list[np.ndarray], sky: np.ndarray) -> np.ndarray:
        """Colours (N, 3) of the pixels ``sky`` (a mask): gradient and clouds."""
        dx, dy, dz = d[0][sky], d[1][sky], d[2][sky]
        norm = np.sqrt(dx * dx + dy * dy + dz * dz)
        el = np.clip(dz / norm, -1, 1)
        k = np.sqrt(np.clip(el, 0, 1))[:, None]
        if self.light.sky == "overcast":
            out = OVERCAST_HORIZON * (1 - k) + OVERCAST_ZENITH * k
        else:
            out = SKY_HORIZON * (1 - k) + SKY_ZENITH * k
        if self.light.sun_glow > 0:
            s = self.sun
            cos = (dx * s[0] + dy * s[1] + dz * s[2]) / norm
            glow = self.light.sun_glow * (255 * np.exp(-(1 - cos) / 0.0015)
                                          + 60 * np.exp(-(1 - cos) / 0.05))
            out = out + glow[:, None] * np.array([0.85, 0.95, 1.0])
        amount = self.world.scene.terrain.clouds
        up = dz > 1e-3
        if amount > 0 and up.any():
            c = pose.position_enu_m
            tc = (CLOUD_ALTITUDE_M - c[2]) / dz[up]
            n = self.world.clouds.shape[0]
            mx = ((c[0] + tc * dx[up]) / CLOUD_TEXEL_M) % n
            my = ((c[1] + tc * dy[up]) / CLOUD_TEXEL_M) % n
            val = sample(self.world.clouds, mx, my, wrap=True)
            thr = 1.0 - amount
            cover = (np.clip((val - thr) / 0.25, 0, 1) * np.clip(el[up] * 8, 0, 1))[:, None]
            shade = (235 - 50 * np.clip((val - thr) / 0.5, 0, 1))[:, None]
            out[up] = out[up] * (1 - cover) + shade * cover
        return out.astype(np.float32)

    # ------------------------------------------------------------------ terrain
    def _height(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return self.world.terrain.height(x, y)

    def _ground_hits(self, pose: Pose, d: list[np.ndarray]) -> np.ndarray:
        """Distance parameter t along each (unnormalised) ray to the terrain; inf = none."""
        c = pose.position_enu_m
        terrain = self.world.terrain
        t_max = terrain.extent_m
        step = 4
        dc = [a[::step, ::step] for a in d]
        t = np.full(dc[0].shape, np.inf, np.float32)
        lo = np.zeros_like(t)
        active = np.ones(t.shape, bool)
        prev = np.zeros_like(t)
        tk = 0.5
        while tk < t_max and active.any():
            f = c[2] + tk * dc[2] - self._height(c[0] + tk * dc[0], c[1] + tk * dc[1])
            outside = (np.abs(c[0] + tk * dc[0]) > t_max / 2) | (np.abs(c[1] + tk * dc[1])
                                                                 > t_max / 2)
            crossed = active & (f <= 0) & ~outside
            lo[crossed] = prev[crossed]
            t[crossed] = tk
            active &= ~crossed & ~outside
            prev[active] = tk
            tk *= 1.25
        found = np.isfinite(t)
        a, b = lo[found], t[found]
        dx, dy, dz = dc[0][found], dc[1][found], dc[2][found]
        for _ in range(10):
            m = 0.5 * (a + b)
            f = c[2] + m * dz - self._height(c[0] + m * dx, c[1] + m * dy)
            a = np.where(f > 0, m, a)
            b = np.where(f > 0, b, m)
        t[found] = 0.5 * (a + b)
        big = np.where(np.isfinite(t), t, 1e7).astype(np.float32)
        full = cv2.resize(big, (d[0].shape[1], d[0].shape[0]), interpolation=cv2.INTER_LINEAR)
        full = full[: d[0].shape[0], : d[0].shape[1]]
        valid = full < t_max
        tf = full[valid]
        dx, dy, dz = d[0][valid], d[1][valid], d[2][valid]
        gx, gy = self._grad
        for _ in range(3):  # Newton on f(t) = cz + t dz - H(c + t d)
            px, py = c[0] + tf * dx, c[1] + tf * dy
            f = c[2] + tf * dz - self._height(px, py)
            mx, my = terrain.grid_coords(px, py)
            hxv, hyv = sample(gx, mx, my), sample(gy, mx, my)
            df = dz - hxv * dx - hyv * dy
            df = np.where(np.abs(df) < 1e-4, -1e-4, df)
            tf = np.clip(tf - f / df, 0.05, t_max)
        out = np.full(d[0].shape, np.inf, np.float32)
        out[valid] = tf
        return out

    def _ground_color(self, pose: Pose, d: list[np.ndarray], t: np.ndarray,
                      hit: np.ndarray) -> np.ndarray:
        world = self.world
        c = pose.position_enu_m
        th = t[hit]
        dx, dy, dz = d[0][hit], d[1][hit], d[2][hit]
        px, py = c[0] + th * dx, c[1] + th * dy
        norm = np.sqrt(dx * dx + dy * dy + dz * dz)
        dist = th * norm
        origin = -world.terrain.extent_m / 2
        gx = (px - origin) / world.ground_map_m
        gy = (py - origin) / world.ground_map_m
        color = sample(self._ground, gx, gy)
        footprint = dist / self.camera.focal_px / np.maximum(np.abs(dz) / norm, 0.15)
        detail = self._detail(px, py, footprint)
        scene = world.scene.terrain
        if not scene.near_texture:  # the paper's hard case: no texture near the camera
            flat = sample(self._ground_flat, gx, gy)
            k = np.clip((dist - 0.7 * scene.texture_far_m) / (0.3 * scene.texture_far_m), 0, 1)
            color = flat * (1 - k[:, None]) + color * k[:, None]
            detail = 1 + (detail - 1) * k
        color = color * detail[:, None]
        fog = (1 - np.exp(-dist / self.light.haze_visibility_m))[:, None]
        return color * (1 - fog) + HAZE * fog

    def _detail(self, px: np.ndarray, py: np.ndarray, footprint: np.ndarray) -> np.ndarray:
        """Two detail layers of incommensurate period and orientation, multiplied, so the
        ground texture never repeats within a survey (a repeat fools SfM's matching)."""
        a = self._detail_layer(px, py, footprint, self.world.detail_m)
        c, s = 0.866, 0.5  # the second layer turned by 30 deg, at 1.37x the texel
        qx, qy = c * px - s * py + 17.3, s * px + c * py - 41.9
        b = self._detail_layer(qx, qy, footprint, self.world.detail_m * 1.37)
        return 1.0 + (a - 1.0) * 0.7 + (b - 1.0) * 0.5

    def _detail_layer(self, px: np.ndarray, py: np.ndarray, footprint: np.ndarray,
                      texel: float) -> np.ndarray:
        level = np.floor(np.log2(np.maximum(footprint / texel, 1e-6)) + 0.5).astype(int)
        level = np.clip(level, 0, len(self._detail_mips))
        out = np.ones(px.shape, np.float32)
        for k, tile in enumerate(self._detail_mips):
            sel = level == k
            if not sel.any():
                continue
            scale = texel * 2**k
            n = tile.shape[0]
            out[sel] = sample(tile, (px[sel] / scale) % n, (py[sel] / scale) % n, wrap=True)
        return out

    # ------------------------------------------------------------------ objects
    def _draw_objects(self, img: np.ndarray, pose: Pose, objects: bool, wires: bool) -> None:
        c = pose.position_enu_m
        world = self.world
        if objects:
            draw = ([(b, self._building) for b in world.buildings]
                    + [(t, self._tree) for t in world.trees]
                    + [(f, self._fence) for f in world.fences]
                    + [(p, self._pylon) for p in world.pylons])
            for obj, fn in sorted(draw, key=lambda it: -_distance(it[0], c)):  # far to near
                fn(img, pose, obj)
        if not wires:
            return
        for wire in sorted(world.wires, key=lambda w: -float(
                np.min(np.linalg.norm(w.points_enu_m[::40] - c, axis=1)))):
            self._wire(img, pose, wire.points_enu_m, wire.diameter_m)

    def _pix(self, pose: Pose, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        cam = pose.to_camera(pts)
        z = cam[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = cam[:, :2] / z[:, None] * np.array([self.canvas_K[0, 0], self.canvas_K[1, 1]]) \
                + self.canvas_K[:2, 2]
        return uv, z

    def _quad(self, img: np.ndarray, pose: Pose, corners: np.ndarray, tex: np.ndarray,
              shade: float) -> None:
        """Textured planar quad; corners (4, 3) = texture's TL, TR, BR, BL."""
        uv, z = self._pix(pose, corners)
        if np.any(z < NEAR_M):
            return
        w, h = self.canvas_size
        x0, y0 = np.floor(uv.min(0)).astype(int)
        x1, y1 = np.ceil(uv.max(0)).astype(int)
        x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, w - 1), min(y1, h - 1)
        if x1 <= x0 or y1 <= y0:
            return
        th, tw = tex.shape[:2]
        src = np.float32([[0, 0], [tw - 1, 0], [tw - 1, th - 1], [0, th - 1]])
        dst = (uv - [x0, y0]).astype(np.float32)
        H = cv2.getPerspectiveTransform(src, dst)
        size = (x1 - x0 + 1, y1 - y0 + 1)
        if tex.shape[2] == 4:
            warped = cv2.warpPerspective(tex, H, size, flags=cv2.INTER_LINEAR,
                                         borderMode=cv2.BORDER_CONSTANT, borderValue=0)
            alpha = warped[:, :, 3:4].astype(np.float32) / 255
            rgb = warped[:, :, :3].astype(np.float32)
        else:
            rgb = cv2.warpPerspective(tex, H, size, flags=cv2.INTER_LINEAR).astype(np.float32)
            mask = cv2.warpPerspective(np.full((th, tw), 255, np.uint8), H, size)
            alpha = mask[:, :, None].astype(np.float32) / 255
        roi = img[y0:y1 + 1, x0:x1 + 1]
        fog = self._fog(float(np.min(z)))
        roi[:] = roi * (1 - alpha) + (rgb * shade * (1 - fog) + HAZE * fog) * alpha

    def _building(self, img: np.ndarray, pose: Pose, b) -> None:
        c = pose.position_enu_m
        base = b.corners_enu_m
        up = np.array([0, 0, b.height_m])
        centre = base.mean(0)
        for i in range(4):
            p0, p1 = base[i], base[(i + 1) % 4]
            mid = 0.5 * (p0 + p1) + up / 2
            normal = np.cross(p1 - p0, [0, 0, 1.0])
            normal /= np.linalg.norm(normal)
            if normal @ (mid - centre) < 0:
                normal = -normal
            if normal @ (c - mid) <= 0:
                continue
            shade = 0.65 + 0.45 * max(0.0, float(normal @ self.sun))
            if self.light.sky == "overcast":
                shade = 0.8
            self._quad(img, pose, np.array([p0 + up, p1 + up, p1, p0]), b.facades[i], shade)
        if c[2] > base[0, 2] + b.height_m:
            roof = np.full((8, 8, 3), 90, np.uint8)
            self._quad(img, pose, base[[3, 2, 1, 0]] + up, roof, 1.0)

    def _tree(self, img: np.ndarray, pose: Pose, tr) -> None:
        base = tr.base_enu_m
        r = tr.crown_radius_m
        self._segments(img, pose, base[None], (base + [0, 0, tr.height_m - r])[None], 0.35,
                       (40, 60, 80))
        centre = base + [0, 0, tr.height_m - r]
        for yaw in (tr.yaw_rad, tr.yaw_rad + math.pi / 2):
            a = np.array([math.cos(yaw), math.sin(yaw), 0.0]) * r
            up = np.array([0, 0, r])
            self._quad(img, pose, np.array([centre - a + up, centre + a + up, centre + a - up,
                                            centre - a - up]), tr.texture, 1.0)

    def _fence(self, img: np.ndarray, pose: Pose, fe) -> None:
        posts = fe.posts_enu_m
        top = posts + [0, 0, fe.height_m]
        self._segments(img, pose, posts, top, 0.1, (70, 90, 110))
        for frac in (0.45, 0.9):
            rail = posts + [0, 0, fe.height_m * frac]
            self._segments(img, pose, rail[:-1], rail[1:], 0.05, (170, 175, 180))

    def _pylon(self, img: np.ndarray, pose: Pose, py) -> None:
        base, h = py.base_enu_m, py.height_m
        line = self.world.line_dir
        along = np.array([line[0], line[1], 0.0])
        left = np.array([-line[1], line[0], 0.0])
        heights = sorted({w.height_m + py.attach_offset_m for w in self.world.scene.line.wires})
        if py.kind == "pole":
            self._segments(img, pose, base[None], (base + [0, 0, h])[None], 0.3, (50, 70, 90))
            for z in heights:
                p = base + [0, 0, z - 0.15]
                self._segments(img, pose, (p - left * py.crossarm_half_m)[None],
                               (p + left * py.crossarm_half_m)[None], 0.12, (50, 70, 90))
            return
        color = (95, 100, 105)
        b0, b1 = 0.08 * h + 1.0, 0.6
        legs_a, legs_b = [], []
        for sa in (-1, 1):
            for sl in (-1, 1):
                legs_a.append(base + sa * b0 * along + sl * b0 * left)
                legs_b.append(base + sa * b1 * along + sl * b1 * left + [0, 0, h])
        A, B = np.array(legs_a), np.array(legs_b)
        self._segments(img, pose, A, B, 0.25, color)
        n = 8
        levels = [A + (B - A) * k / n for k in range(n + 1)]
        for k in range(n):
            lo, hi = levels[k], levels[k + 1]
            order = [0, 1, 3, 2]
            for i in range(4):
                a, b = order[i], order[(i + 1) % 4]
                self._segments(img, pose, lo[[a]], hi[[b]], 0.08, color)
                self._segments(img, pose, lo[[b]], hi[[a]], 0.08, color)
            self._segments(img, pose, hi[order], hi[order[1:] + order[:1]], 0.1, color)
        for z in heights:
            p = base + [0, 0, z - 0.3]
            self._segments(img, pose, (p - left * py.crossarm_half_m)[None],
                           (p + left * py.crossarm_half_m)[None], 0.3, color)

    def _segments(self, img: np.ndarray, pose: Pose, p0: np.ndarray, p1: np.ndarray,
                  width_m: float, color: tuple[int, int, int]) -> None:
        cam0, cam1 = pose.to_camera(p0), pose.to_camera(p1)
        for a, b in zip(cam0, cam1):
            if a[2] < NEAR_M and b[2] < NEAR_M:
                continue
            if a[2] < NEAR_M or b[2] < NEAR_M:  # clip at the near plane
                f = (NEAR_M - a[2]) / (b[2] - a[2])
                cut = a + f * (b - a)
                a, b = (cut, b) if a[2] < NEAR_M else (a, cut)
            uv = np.array([a[:2] / a[2], b[:2] / b[2]]) * [self.canvas_K[0, 0],
                                                          self.canvas_K[1, 1]] + self.canvas_K[:2, 2]
            if not np.all(np.abs(uv) < 1e6):
                continue
            depth = min(a[2], b[2])
            px = max(1, int(round(width_m * self.camera.focal_px / depth)))
            pts = np.round(uv * 16).astype(np.int64)
            fog = self._fog(depth)
            col = tuple(float(c) * (1 - fog) + float(hz) * fog for c, hz in zip(color, HAZE))
            cv2.line(img, tuple(map(int, pts[0])), tuple(map(int, pts[1])), col, px,
                     cv2.LINE_AA, shift=4)

    def _wire(self, img: np.ndarray, pose: Pose, points: np.ndarray, diameter_m: float) -> None:
        cam = pose.to_camera(points)
        front = cam[:, 2] > NEAR_M
        if not front.any():
            return
        w, h = self.canvas_size
        f = self.camera.focal_px
        uv = cam[:, :2] / np.maximum(cam[:, 2:3], NEAR_M) * [self.canvas_K[0, 0],
                                                             self.canvas_K[1, 1]] \
            + self.canvas_K[:2, 2]
        inside = front & (uv[:, 0] > -50) & (uv[:, 0] < w + 50) & (uv[:, 1] > -50) & \
            (uv[:, 1] < h + 50)
        idx = np.flatnonzero(inside)
        if len(idx) < 2:
            return
        runs = np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1)
        alpha = np.zeros((h, w), np.float32)
        box = [w, h, 0, 0]
        for run in runs:
            for start in range(0, len(run) - 1, 48):
                seg = run[start:start + 49]
                if len(seg) < 2:
                    continue
                width = diameter_m * f / float(np.median(cam[seg, 2]))
                self._wire_run(alpha, uv[seg], width, box)
        if box[2] <= box[0]:
            return
        x0, y0, x1, y1 = box
        a = alpha[y0:y1 + 1, x0:x1 + 1, None]
        roi = img[y0:y1 + 1, x0:x1 + 1]
        fog = self._fog(float(np.min(cam[inside, 2])))
        roi[:] = roi * (1 - a) + (WIRE_BGR * (1 - fog) + HAZE * fog) * a

    @staticmethod
    def _wire_run(alpha: np.ndarray, uv: np.ndarray, width_px: float, box: list[int]) -> None:
        """Coverage of one run of a wire, at 4x supersampling then area-averaged, so that
        sub-pixel width and position show; merged into ``alpha`` by maximum."""
        thick = max(MIN_WIRE_PX, width_px)
        contrast = min(1.0, width_px / MIN_WIRE_PX)
        pad = int(math.ceil(thick)) + 3
        x0, y0 = np.floor(uv.min(0)).astype(int) - pad
        x1, y1 = np.ceil(uv.max(0)).astype(int) + pad
        hh, ww = alpha.shape
        x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, ww - 1), min(y1, hh - 1)
        if x1 <= x0 or y1 <= y0:
            return
        ss = 4
        mask = np.zeros(((y1 - y0 + 1) * ss, (x1 - x0 + 1) * ss), np.uint8)
        pts = np.round(((uv - [x0, y0]) * ss + (ss - 1) / 2) * 16).astype(np.int32)
        cv2.polylines(mask, [pts], False, 255, max(1, int(round(thick * ss))), cv2.LINE_AA,
                      shift=4)
        cover = cv2.resize(mask, (x1 - x0 + 1, y1 - y0 + 1), interpolation=cv2.INTER_AREA)
        roi = alpha[y0:y1 + 1, x0:x1 + 1]
        np.maximum(roi, cover.astype(np.float32) * (contrast / 255), out=roi)
        box[0], box[1] = min(box[0], x0), min(box[1], y0)
        box[2], box[3] = max(box[2], x1), max(box[3], y1)


def _distance(obj: object, c: np.ndarray) -> float:
    """Distance from the camera centre used to order objects far to near."""
    if hasattr(obj, "corners_enu_m"):
        return float(np.linalg.norm(obj.corners_enu_m.mean(0) - c))  # type: ignore[attr-defined]
    if hasattr(obj, "posts_enu_m"):
        return float(np.min(np.linalg.norm(obj.posts_enu_m - c, axis=1)))  # type: ignore
    return float(np.linalg.norm(obj.base_enu_m - c))  # type: ignore[attr-defined]

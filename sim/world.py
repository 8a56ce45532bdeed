"""The synthetic world built from a scene: terrain, pylons, wires, objects.

Everything is seeded from ``scene.seed``; the wires' exact geometry is the
ground truth the processor is scored against.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from process.catenary import Catenary

from . import textures
from .sampling import sample
from .scene import LightSpec, Scene

WIRE_STEP_M = 0.25


def sun_vector(light: LightSpec) -> np.ndarray:
    """Unit enu vector towards the sun."""
    el, az = math.radians(light.sun_elevation_deg), math.radians(light.sun_azimuth_deg)
    return np.array([math.cos(el) * math.sin(az), math.cos(el) * math.cos(az), math.sin(el)])


@dataclass(frozen=True)
class WireTruth:
    id: int
    span: int
    index: int  # wire index within the span's configuration
    plane: int
    points_enu_m: np.ndarray  # (N, 3), every WIRE_STEP_M along the span
    catenary: Catenary  # in s = distance along the line from span_start
    span_start_enu_m: np.ndarray
    span_end_enu_m: np.ndarray
    vertex_enu_m: np.ndarray
    sag_m: float
    diameter_m: float
    plane_normal_enu: np.ndarray
    plane_offset_m: float
    kind: str = "conductor"  # or "shield"
    sub: int = 0  # sub-conductor within its bundle


@dataclass(frozen=True)
class Pylon:
    base_enu_m: np.ndarray
    height_m: float
    kind: str
    crossarm_half_m: float
    attach_offset_m: float = 0.0  # added to every attachment height at this pylon


@dataclass(frozen=True)
class Tree:
    base_enu_m: np.ndarray
    height_m: float
    crown_radius_m: float
    texture: np.ndarray  # BGRA
    yaw_rad: float
    kind: str = "tree"  # or "bush"
    under_line: bool = False


@dataclass(frozen=True)
class Building:
    corners_enu_m: np.ndarray  # (4, 3) footprint at ground level, counter-clockwise
    height_m: float
    facades: tuple[np.ndarray, ...]  # one texture per wall
    under_line: bool = False


@dataclass(frozen=True)
class Fence:
    posts_enu_m: np.ndarray  # (N, 3) post bases
    height_m: float
    under_line: bool = False


class Terrain:
    """Height field on a square grid; bilinear everywhere inside it."""

    def __init__(self, heights: np.ndarray, extent_m: float) -> None:
        self.heights = heights.astype(np.float32)
        self.extent_m = extent_m
        self.n = heights.shape[0]
        self.spacing_m = extent_m / (self.n - 1)
        self.origin_m = -extent_m / 2

    def grid_coords(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return ((np.asarray(x) - self.origin_m) / self.spacing_m,
                (np.asarray(y) - self.origin_m) / self.spacing_m)

    def height(self, x: np.ndarray | float, y: np.ndarray | float) -> np.ndarray:
        gx, gy = self.grid_coords(np.asarray(x, np.float32), np.asarray(y, np.float32))
        return sample(self.heights, gx, gy)


@dataclass
class World:
    scene: Scene
    terrain: Terrain
    line_origin_enu: np.ndarray  # 2D, first pylon
    line_dir: np.ndarray  # 2D unit vector along the line
    line_left: np.ndarray  # 2D unit vector to the left of it
    pylons: list[Pylon] = field(default_factory=list)
    wires: list[WireTruth] = field(default_factory=list)
    trees: list[Tree] = field(default_factory=list)
    buildings: list[Building] = field(default_factory=list)
    fences: list[Fence] = field(default_factory=list)
    ground_map: np.ndarray | None = None  # BGR, texel ground_map_m, covering the terrain
    ground_map_m: float = 1.0
    detail: np.ndarray | None = None  # detail tile, float32 around 1
    detail_m: float = 0.04
    clouds: np.ndarray | None = None

    def along_lateral(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        d = np.asarray(xy)[..., :2] - self.line_origin_enu
        return d @ self.line_dir, -(d @ self.line_left)  # lateral + to the right

    def line_point(self, along_m: float, lateral_m: float) -> np.ndarray:
        """2D enu point at ``along_m`` along the line, ``lateral_m`` to its right."""
        return self.line_origin_enu + along_m * self.line_dir - lateral_m * self.line_left

    def ground_z(self, xy: np.ndarray) -> float:
        return float(self.terrain.height(xy[0], xy[1]))


def build_world(scene: Scene) -> World:
    rng = np.random.default_rng(scene.seed)
    t = scene.terrain
    terrain = Terrain(_heights(scene, rng), t.extent_m)
    az = math.radians(scene.line.azimuth_deg)
    direction = np.array([math.sin(az), math.cos(az)])
    world = World(scene, terrain, np.asarray(scene.line.start_enu_m, float), direction,
                  np.array([-direction[1], direction[0]]))
    _pylons_and_wires(world)
    _objects(world, rng)
    world.ground_map = _ground_map(world, rng)
    _corridor_objects(world, np.random.default_rng([scene.seed, 2]))  # its own stream: the
    # built-in scenes' draws stay what they were
    world.detail = textures.detail_tile(t.ground, 1024, rng)
    world.clouds = textures.periodic_fbm(1024, rng, beta=2.4, low_cut=3.0)
    return world


def _heights(scene: Scene, rng: np.random.Generator) -> np.ndarray:
    t = scene.terrain
    n = int(t.extent_m / 4) + 1
    cells = max(2, int(t.extent_m / max(t.relief_wavelength_m, 1.0)))
    near = textures.fbm((n, n), rng, base_cells=cells, octaves=3) - 0.5
    hills = textures.fbm((n, n), rng, base_cells=max(2, int(t.extent_m / 500)), octaves=4)
    coords = (np.arange(n) * t.extent_m / (n - 1)) - t.extent_m / 2
    cx = np.mean([scene.line.start_enu_m[0]])
    xx, yy = np.meshgrid(coords, coords)
    r = np.hypot(xx - cx, yy - scene.line.start_enu_m[1])
    ramp = np.clip((r - t.hills_distance_m) / max(t.hills_distance_m * 0.5, 1.0), 0, 1)
    heights = 2 * t.relief_m * near + t.hills_height_m * ramp * (0.3 + hills)
    if t.slope_along_pct or t.slope_across_pct:
        heights = heights + _slope(scene, xx, yy)
    return heights.astype(np.float32)


SLOPE_REACH_M = 300.0  # the slope holds this far beyond the line, then the ground levels


def _slope(scene: Scene, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """The terrain's slope plane (m) at enu x, y: zero at the line's middle."""
    az = math.radians(scene.line.azimuth_deg)
    d = np.array([math.sin(az), math.cos(az)])
    length = float(sum(scene.line.span_lengths_m))
    sx, sy = scene.line.start_enu_m
    along = (x - sx) * d[0] + (y - sy) * d[1] - length / 2
    right = (x - sx) * d[1] - (y - sy) * d[0]
    reach = length / 2 + SLOPE_REACH_M
    t = scene.terrain
    return (t.slope_along_pct / 100 * np.clip(along, -reach, reach)
            + t.slope_across_pct / 100 * np.clip(right, -SLOPE_REACH_M, SLOPE_REACH_M))


def _pylons_and_wires(world: World) -> None:
    line = world.scene.line
    along = np.concatenate([[0.0], np.cumsum(line.span_lengths_m)])
    extra = line.attachment_offsets_m or (0.0,) * len(along)
    for s, dz in zip(along, extra):
        xy = world.line_point(float(s), 0.0)
        half = max(abs(w.offset_m) + (w.bundle > 1) * w.bundle_spacing_m / 2
                   for w in line.wires) + 0.3
        world.pylons.append(Pylon(np.array([*xy, world.ground_z(xy)]),
                                  line.pylon_height_m + dz, line.pylon_type, half, dz))
    left3 = np.array([*world.line_left, 0.0])
    wid = 0
    for span in range(len(line.span_lengths_m)):
        s1, s2 = float(along[span]), float(along[span + 1])
        p1, p2 = world.pylons[span], world.pylons[span + 1]
        g1 = p1.base_enu_m[2] + p1.attach_offset_m
        g2 = p2.base_enu_m[2] + p2.attach_offset_m
        for index, spec in enumerate(line.wires):
            for sub, (d_lat, d_z) in enumerate(bundle_offsets(spec.bundle,
                                                              spec.bundle_spacing_m)):
                offset = spec.offset_m + d_lat
                z1, z2 = g1 + spec.height_m + d_z, g2 + spec.height_m + d_z
                cat = Catenary.with_sag(0.0, z1, s2 - s1, z2, spec.sag_m)
                s = np.append(np.arange(0.0, s2 - s1, WIRE_STEP_M), s2 - s1)
                xy = world.line_point(s1, 0.0)[None, :] + s[:, None] * world.line_dir[None, :] \
                    + offset * world.line_left[None, :]
                points = np.column_stack([xy, cat.z(s)])
                s_vertex = min(max(cat.s0_m, 0.0), s2 - s1)
                vertex_xy = world.line_point(s1, 0.0) + s_vertex * world.line_dir \
                    + offset * world.line_left
                world.wires.append(WireTruth(
                    id=wid, span=span, index=index, plane=spec.plane, points_enu_m=points,
                    catenary=cat, span_start_enu_m=points[0], span_end_enu_m=points[-1],
                    vertex_enu_m=np.array([*vertex_xy, float(cat.z(s_vertex))]),
                    sag_m=cat.sag_m(0.0, s2 - s1), diameter_m=spec.diameter_m,
                    plane_normal_enu=left3, plane_offset_m=float(left3 @ points[0]),
                    kind=spec.kind, sub=sub))
                wid += 1


def bundle_offsets(n: int, spacing_m: float) -> list[tuple[float, float]]:
    """(lateral, vertical) offsets (m) of a bundle's sub-conductors from the phase's
    attachment point: one wire, a horizontal pair, a triangle (apex up), a square."""
    h = spacing_m / 2
    return {1: [(0.0, 0.0)],
            2: [(-h, 0.0), (h, 0.0)],
            3: [(-h, 0.0), (h, 0.0), (0.0, spacing_m * math.sqrt(3) / 2)],
            4: [(-h, 0.0), (h, 0.0), (-h, spacing_m), (h, spacing_m)]}[n]


def lowest_wire_z(world: World, xy: np.ndarray, lateral_reach_m: float = np.inf) -> float:
    """The lowest wire point (enu z) above ``xy`` among the wires within
    ``lateral_reach_m`` of it sideways (inf if none passes there)."""
    along, lat = world.along_lateral(np.asarray(xy, float))
    low = np.inf
    for w in world.wires:
        a, wl = world.along_lateral(w.points_enu_m[[0, -1]])
        if not a[0] <= along <= a[1] or abs(float(wl[0]) - float(lat)) > lateral_reach_m:
            continue
        k = int(np.clip(round((along - a[0]) / WIRE_STEP_M), 0, len(w.points_enu_m) - 1))
        low = min(low, float(w.points_enu_m[k, 2]))
    return low


def _corridor_objects(world: World, rng: np.random.Generator) -> None:
    """Trees, bushes, sheds and fences under the line, each below its lowest wire by at
    least ``min_clearance_m`` (their heights go into truth.json for clearance)."""
    t = world.scene.terrain
    length = float(sum(world.scene.line.span_lengths_m))
    width = t.corridor_width_m

    def room(xy: np.ndarray, reach_m: float) -> float:
        """Height an object at ``xy`` may have (to the wire above, less the clearance)."""
        top = lowest_wire_z(world, xy, reach_m)
        if not np.isfinite(top):
            return 30.0  # beyond the line's ends: no wire above
        return top - world.ground_z(xy) - t.min_clearance_m - float(rng.uniform(0, 6))

    for kind, count in (("tree", t.corridor_trees), ("bush", t.corridor_bushes)):
        for _ in range(count):
            xy = world.line_point(float(rng.uniform(0, length)),
                                  float(rng.uniform(-width, width)))
            h = float(rng.uniform(5.0, 18.0) if kind == "tree" else rng.uniform(0.8, 3.0))
            r = float((rng.uniform(0.25, 0.4) if kind == "tree" else rng.uniform(0.4, 0.6)) * h)
            h = min(h, room(xy, r + 1.0))
            if h < 0.8:
                continue
            r = min(r, 0.5 * h)
            world.trees.append(Tree(np.array([*xy, world.ground_z(xy)]), h, r,
                                    textures.foliage(rng), float(rng.uniform(0, math.pi)),
                                    kind, True))
    for _ in range(t.corridor_buildings):
        xy = world.line_point(float(rng.uniform(0.1, 0.9) * length),
                              float(rng.uniform(-width, width)))
        w, d = float(rng.uniform(4, 10)), float(rng.uniform(3, 7))
        h = min(float(rng.uniform(2.5, 8.0)), room(xy, max(w, d)))
        if h < 2.0:
            continue
        yaw = math.atan2(world.line_dir[1], world.line_dir[0]) + rng.normal(0, 0.3)
        c, s = math.cos(yaw), math.sin(yaw)
        local = np.array([[-w / 2, -d / 2], [w / 2, -d / 2], [w / 2, d / 2], [-w / 2, d / 2]])
        corners = local @ np.array([[c, s], [-s, c]]) + xy
        z = min(world.ground_z(p) for p in corners)
        sides = [float(np.linalg.norm(corners[(i + 1) % 4] - corners[i])) for i in range(4)]
        world.buildings.append(Building(np.column_stack([corners, np.full(4, z)]), h,
                                        tuple(textures.facade(rng, L, h) for L in sides), True))
    for _ in range(t.corridor_fences):  # across the line
        a = float(rng.uniform(0.1, 0.9) * length)
        lat = np.arange(-2 * width, 2 * width, 3.0)
        xy = np.array([world.line_point(a + 0.05 * float(x), float(x)) for x in lat])
        z = world.terrain.height(xy[:, 0], xy[:, 1])
        world.fences.append(Fence(np.column_stack([xy, z]), 1.2, True))


def _objects(world: World, rng: np.random.Generator) -> None:
    scene = world.scene
    t = scene.terrain
    length = float(sum(scene.line.span_lengths_m))
    survey_lateral = scene.survey.lateral_m
    far_side = -1.0 if survey_lateral >= 0 else 1.0  # the side of the line away from the camera

    def spot(min_lat: float, max_lat: float) -> np.ndarray:
        a = rng.uniform(-0.2 * length, 1.2 * length)
        lat = far_side * rng.uniform(min_lat, max_lat)
        return world.line_point(a, lat)

    for _ in range(t.trees):
        xy = spot(14.0, 160.0)
        h = float(rng.uniform(6.0, 15.0))
        world.trees.append(Tree(np.array([*xy, world.ground_z(xy)]), h,
                                float(rng.uniform(0.25, 0.4) * h), textures.foliage(rng),
                                float(rng.uniform(0, math.pi))))
    for _ in range(t.buildings):
        xy = spot(45.0, 180.0)
        w, d, h = rng.uniform(8, 20), rng.uniform(6, 14), rng.uniform(5, 12)
        yaw = math.atan2(world.line_dir[1], world.line_dir[0]) + rng.normal(0, 0.2)
        c, s = math.cos(yaw), math.sin(yaw)
        local = np.array([[-w / 2, -d / 2], [w / 2, -d / 2], [w / 2, d / 2], [-w / 2, d / 2]])
        corners = local @ np.array([[c, s], [-s, c]]) + xy
        z = min(world.ground_z(p) for p in corners)
        sides = [float(np.linalg.norm(corners[(i + 1) % 4] - corners[i])) for i in range(4)]
        world.buildings.append(Building(np.column_stack([corners, np.full(4, z)]), float(h),
                                        tuple(textures.facade(rng, L, float(h)) for L in sides)))
    for k in range(t.fences):
        lat = far_side * (10.0 + 6.0 * k)
        along = np.arange(-0.1 * length, 1.1 * length, 3.0)
        xy = np.array([world.line_point(float(a), lat) for a in along])
        z = world.terrain.height(xy[:, 0], xy[:, 1])
        world.fences.append(Fence(np.column_stack([xy, z]), 1.3))


def _ground_map(world: World, rng: np.random.Generator) -> np.ndarray:
    """Colour of the ground at 1 m per texel: parcels, ploughing, roads, hill shade."""
    t = world.scene.terrain
    n = int(t.extent_m / world.ground_map_m)
    palette = {
        "fields": [[60, 120, 150], [70, 140, 110], [50, 100, 90], [90, 150, 170], [40, 110, 80]],
        "meadow": [[60, 130, 90], [55, 120, 80], [70, 140, 100]],
        "scrub": [[70, 110, 120], [60, 100, 90], [80, 120, 130]],
    }[t.ground if t.ground in ("fields", "meadow", "scrub") else "fields"]
    parcel = 60
    cells = n // parcel + 2
    ids = rng.integers(0, len(palette), (cells, cells))
    colors = np.asarray(palette, np.float32)[ids]
    img = cv2.resize(colors, (cells * parcel, cells * parcel), interpolation=cv2.INTER_NEAREST)
    img = img[:n, :n]
    angle = rng.uniform(0, np.pi, (cells, cells)).astype(np.float32)
    ang = cv2.resize(angle, (cells * parcel, cells * parcel), interpolation=cv2.INTER_NEAREST)
    ang = ang[:n, :n]
    yy, xx = np.mgrid[0:n, 0:n].astype(np.float32)
    rows = 0.5 + 0.5 * np.sin((xx * np.cos(ang) + yy * np.sin(ang)) * 2 * np.pi / 3.0)
    img *= (0.85 + 0.2 * rows)[:, :, None]
    img *= (0.7 + 0.6 * textures.fbm((n, n), rng, base_cells=n // 40))[:, :, None]
    for _ in range(world.scene.terrain.roads):
        a = rng.uniform(0.2, 0.8) * float(sum(world.scene.line.span_lengths_m))
        p = world.line_point(a, 0.0)
        ang_r = math.atan2(world.line_dir[1], world.line_dir[0]) + rng.uniform(0.9, 2.2)
        d = np.array([math.cos(ang_r), math.sin(ang_r)])
        ends = [p - 2000 * d, p + 2000 * d]
        pix = [((e - (-t.extent_m / 2)) / world.ground_map_m).astype(int) for e in ends]
        cv2.line(img, tuple(map(int, pix[0])), tuple(map(int, pix[1])), (95, 95, 100), 7)
        if not t.road_markings:
            cv2.line(img, tuple(map(int, pix[0])), tuple(map(int, pix[1])), (210, 210, 210), 1)
            continue
        side = np.array([-d[1], d[0]]) * 3.0 / world.ground_map_m  # edge lines 3 m out
        for sgn in (-1, 1):
            a, b = (pix[0] + sgn * side).astype(int), (pix[1] + sgn * side).astype(int)
            cv2.line(img, tuple(map(int, a)), tuple(map(int, b)), (225, 225, 225), 1)
        dash = 3.0 / world.ground_map_m  # a 3 m dash every 9 m
        total = float(np.linalg.norm(pix[1] - pix[0]))
        u = (pix[1] - pix[0]) / total
        for k in np.arange(0.0, total, 3 * dash):
            a, b = pix[0] + u * k, pix[0] + u * (k + dash)
            cv2.line(img, tuple(map(int, a)), tuple(map(int, b)), (225, 225, 225), 1)
    gy, gx = np.gradient(cv2.resize(world.terrain.heights, (n, n)), world.terrain.extent_m / n)
    light = world.scene.light
    if light == LightSpec():  # the shading the built-in scenes were tuned on
        shade = np.clip(1.0 - 0.6 * (gx * 0.6 + gy * 0.4), 0.5, 1.4)
    else:  # Lambert under the scene's sun (relative to flat ground), or the overcast sky's
        sun = sun_vector(light)
        lam = (sun[2] - gx * sun[0] - gy * sun[1]) / np.sqrt(1 + gx * gx + gy * gy)
        direct = np.clip(lam / max(sun[2], 0.1), 0.2, 2.0)
        shade = (0.8 + 0.2 * direct if light.sky == "overcast"
                 else 0.45 + 0.55 * direct) * light.brightness
        if light.sun_elevation_deg < 20 and light.sky == "clear":  # warm, low light
            img *= np.array([0.85, 0.95, 1.08], np.float32)
    img *= shade[:, :, None]
    return np.clip(img, 0, 255).astype(np.uint8)

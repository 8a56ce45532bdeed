"""Clearance: how far every metre of a wire is from what lies under it.

Two surfaces, both as points in ``enu``: the SfM points (whatever the photos
matched: ground, vegetation, roofs) and, when the user gives one, a surface of
their own (``--ground LAS``, e.g. the utility's LiDAR, read with laspy and
brought into ``enu`` through its CRS). Per wire metre:

- ``vertical_m``: the wire's height over the highest surface point within
  ``radius_m`` horizontally of it (and under it);
- ``shortest_m``: the 3D distance to the nearest surface point under the wire;
- ``sigma_m``: the wire's own height uncertainty there (propagated from its
  catenary covariance) combined with the surface's: for SfM points the
  spread of the highest points in the cell (their depth noise), for a user
  surface the spread the same way (its roughness at that scale).

A metre with no surface point within ``radius_m`` has no clearance (null):
nothing was seen under it. ``--clearance-min M`` flags every stretch whose
clearance is below ``M`` (within one sigma counts as a possible violation).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from capture.errors import WirescanError

from .catenary import Catenary
from .plausibility import catenary_uncertainty
from .wire_fit import WireResult

# horizontal radius of the cell under a wire metre: a conductor swings and the SfM
# points are sparse (drone-3wire: ~1 point per 2 m^2 on the ground), so a cell of
# 2 m radius (12.6 m^2) holds a handful of them
CELL_RADIUS_M = 2.0
STEP_M = 1.0  # one sample per wire metre (the "every metre")
MIN_POINTS = 3  # fewer points under a metre: nothing measured there


class SurfaceError(WirescanError):
    """A user surface cannot be read or placed."""


@dataclass
class Surface:
    name: str  # "SfM points" or the file name
    points_enu: np.ndarray  # (N, 3)
    note: str = ""  # what the user should know about it (an unstated vertical datum ...)
    # per point: how many photos saw it (dense stereo: the distinct photos of the pairs
    # that found it; SfM points: 2, at least, by construction); None: not from photos
    photos: np.ndarray | None = None
    sigma_m: np.ndarray | None = None  # per point: its own vertical sigma (dense stereo)
    # per point, (N, 3) horizontal: how far the object seen there may reach behind it,
    # away from the camera, unseen (dense stereo: a crown's silhouette hides its back);
    # a cell that only this reach touches has its top from it (``hidden``)
    behind_enu_m: np.ndarray | None = None


@dataclass
class WireClearance:
    wire_id: int
    surface: str
    s_m: np.ndarray  # along the wire's plane
    points_enu: np.ndarray  # (M, 3) the wire metre by metre
    vertical_m: np.ndarray  # NaN where nothing was seen under it
    shortest_m: np.ndarray
    sigma_m: np.ndarray
    violations: list[dict] = field(default_factory=list)
    # per metre: the photos that saw the surface point setting its clearance (-1: the
    # surface is not from photos, a user's LiDAR or DSM)
    photos: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    # per metre: the share of the 2 m cell's 0.5 m squares holding a surface point: where
    # it is low the photos saw part of what lies under the wire there
    cell_coverage: np.ndarray = field(default_factory=lambda: np.zeros(0))
    # per metre: a seen object beside the cell may reach into it unseen, higher than what
    # was seen in it (``possible_m``: the clearance possibly this low, an upper bound of
    # the surface; its violations are possible, never certain)
    hidden: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    possible_m: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def min_vertical_m(self) -> float | None:
        ok = np.isfinite(self.vertical_m)
        return float(np.min(self.vertical_m[ok])) if ok.any() else None

    def to_json(self) -> dict:
        def arr(v: np.ndarray, nd: int = 3) -> list:
            return [None if not np.isfinite(x) else round(float(x), nd) for x in v]

        i = (int(np.nanargmin(self.vertical_m)) if np.isfinite(self.vertical_m).any()
             else None)
        return {"surface": self.surface, "step_m": STEP_M, "cell_radius_m": CELL_RADIUS_M,
                "min_vertical_m": None if i is None else round(float(self.vertical_m[i]), 3),
                "min_sigma_m": None if i is None else round(float(self.sigma_m[i]), 3),
                "min_at_enu_m": None if i is None else np.round(self.points_enu[i], 3).tolist(),
                "min_shortest_m": None if not np.isfinite(self.shortest_m).any()
                else round(float(np.nanmin(self.shortest_m)), 3),
                "seen_fraction": round(float(np.isfinite(self.vertical_m).mean()), 3)
                if len(self.vertical_m) else 0.0,
                "points_enu_m": np.round(self.points_enu, 3).tolist(),
                "vertical_m": arr(self.vertical_m), "shortest_m": arr(self.shortest_m),
                "sigma_m": arr(self.sigma_m),
                "cell_coverage": arr(self.cell_coverage, 2),
                "seen_by_photos": None if len(self.photos) and self.photos.max() < 0
                else [int(x) for x in self.photos],
                "possible_vertical_m": arr(self.possible_m) if len(self.possible_m)
                else None,
                "violations": self.violations}


def wire_metres(wire: WireResult) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(s, points (M, 3), height sigma (M,)) every ``STEP_M`` along the seen stretch."""
    s_pts = wire.points_enu @ wire.along
    order = np.argsort(s_pts)
    s1, s2 = float(s_pts[order[0]]), float(s_pts[order[-1]])
    s = np.linspace(s1, s2, max(2, int(np.ceil((s2 - s1) / STEP_M)) + 1))
    z = np.interp(s, s_pts[order], wire.points_enu[order, 2])
    sig = np.full(len(s), np.nan)
    unc = catenary_uncertainty(wire)
    if unc is not None and unc.cov is not None:
        c = wire.catenary
        p = np.array([c.s0_m, c.z0_m, c.a_m])
        g = np.zeros((len(s), 3))
        for k in range(3):
            h = 1e-6 * max(abs(p[k]), 1.0)
            dp = np.zeros(3)
            dp[k] = h
            hi, lo = p + dp, p - dp
            g[:, k] = (Catenary(hi[2], hi[0], hi[1]).z(s) - Catenary(lo[2], lo[0], lo[1]).z(s)
                       ) / (2 * h)
        sig = np.sqrt(np.clip(np.einsum("ij,jk,ik->i", g, unc.cov, g), 0, None))
        sig = np.hypot(sig, unc.sigma_point_m)  # the curve's and one point's own scatter
    elif unc is not None:
        sig[:] = unc.sigma_point_m
    return s, wire.to_enu(s, z), sig


def wire_clearance(wire_id: int, wire: WireResult, surface: Surface,
                   minimum_m: float | None = None) -> WireClearance:
    from scipy.spatial import cKDTree

    s, pts, sig_w = wire_metres(wire)
    n = len(s)
    vert, short, sig = (np.full(n, np.nan) for _ in range(3))
    seen = np.full(n, -1 if surface.photos is None else 0, int)
    cover = np.zeros(n)
    hidden = np.zeros(n, bool)
    possible = np.full(n, np.nan)
    sp = surface.points_enu
    behind = surface.behind_enu_m
    reach = float(np.max(np.linalg.norm(behind, axis=1))) if behind is not None and len(
        behind) else 0.0
    if len(sp):
        tree2 = cKDTree(sp[:, :2])
        for i, p in enumerate(pts):
            idx = np.asarray(tree2.query_ball_point(p[:2], CELL_RADIUS_M + reach), int)
            if len(idx) < MIN_POINTS:
                continue
            off = sp[idx, :2] - p[:2]
            seen_in = np.hypot(off[:, 0], off[:, 1]) <= CELL_RADIUS_M
            in_cell = seen_in.copy()
            drop = np.zeros(len(idx))
            if reach > 0:  # the point's reach behind it passes within the cell
                along = _reach_into_cell(off, behind[idx, :2])
                in_cell |= np.isfinite(along)
                # what hides behind a silhouette's top is taken round, as deep as it
                # reaches (a crown): lower by r - sqrt(r^2 - x^2) at x behind the top,
                # where x is where the reach enters the cell (its highest part there)
                r = np.linalg.norm(behind[idx, :2], axis=1)
                x = np.where(np.isfinite(along), along, 0.0)
                drop = np.where(seen_in, 0.0, r - np.sqrt(np.clip(r**2 - x**2, 0, None)))
            idx, seen_in, drop = idx[in_cell], seen_in[in_cell], drop[in_cell]
            cell = sp[idx].copy()
            cell[:, 2] -= drop
            is_under = cell[:, 2] < p[2]
            if np.sum(is_under & seen_in) < MIN_POINTS:
                continue
            # what an object seen beside the cell may hide in it: the clearance possibly
            # this low (an upper bound of the surface, not a measurement)
            reach_top = cell[is_under & ~seen_in, 2]
            if len(reach_top) and reach_top.max() > cell[is_under & seen_in, 2].max():
                possible[i] = p[2] - float(reach_top.max())
                hidden[i] = True
            idx, cell = idx[seen_in], cell[seen_in]
            is_under = cell[:, 2] < p[2]
            under = cell[is_under]
            order = np.argsort(under[:, 2])
            top = under[order[-MIN_POINTS:], 2]
            vert[i] = p[2] - top[-1]
            if not hidden[i]:
                possible[i] = vert[i]
            top_index = idx[is_under][order[-1]]
            if surface.photos is not None:
                seen[i] = int(surface.photos[top_index])
            short[i] = float(np.min(np.linalg.norm(under - p, axis=1)))
            cover[i] = _coverage(cell[:, :2] - p[:2])
            # the surface's part: the spread of its highest points, at least the top
            # point's own sigma (dense stereo: from its pair's disparity precision)
            sig_s = float(np.std(top))
            if surface.sigma_m is not None:
                sig_s = max(sig_s, float(surface.sigma_m[top_index]))
            sig[i] = np.hypot(sig_w[i] if np.isfinite(sig_w[i]) else 0.0, sig_s)
    wc = WireClearance(wire_id, surface.name, s, pts, vert, short, sig, photos=seen,
                       cell_coverage=cover, hidden=hidden, possible_m=possible)
    if minimum_m is not None:
        wc.violations = violations(wc, minimum_m)
    return wc


def _reach_into_cell(offsets: np.ndarray, reach: np.ndarray) -> np.ndarray:
    """How far (m) along each reach [offset, offset + reach] (2D, the cell centred on the
    origin) it enters the cell of CELL_RADIUS_M; inf where it does not."""
    r = np.linalg.norm(reach, axis=1)
    u = reach / np.maximum(r, 1e-12)[:, None]
    b = np.einsum("ij,ij->i", offsets, u)
    c = np.einsum("ij,ij->i", offsets, offsets) - CELL_RADIUS_M**2
    disc = b * b - c
    root = np.sqrt(np.clip(disc, 0, None))
    first, last = -b - root, -b + root  # where the line through the reach crosses it
    hit = (disc >= 0) & (last >= 0) & (first <= r) & (r > 0)
    return np.where(hit, np.clip(first, 0.0, None), np.inf)


COVER_SQUARE_M = 0.5  # the squares the cell's coverage is counted in (2 dense voxels)


def _coverage(offsets_m: np.ndarray) -> float:
    """The share of the squares of the cell (disc of CELL_RADIUS_M) holding a point."""
    g = np.arange(-CELL_RADIUS_M, CELL_RADIUS_M, COVER_SQUARE_M) + COVER_SQUARE_M / 2
    gx, gy = np.meshgrid(g, g)
    inside = np.hypot(gx, gy) <= CELL_RADIUS_M
    k = np.floor((offsets_m + CELL_RADIUS_M) / COVER_SQUARE_M).astype(int)
    n = len(g)
    ok = (k >= 0).all(axis=1) & (k < n).all(axis=1)
    hit = np.zeros((n, n), bool)
    hit[k[ok, 1], k[ok, 0]] = True
    return float(np.sum(hit & inside) / np.sum(inside))


def violations(wc: WireClearance, minimum_m: float) -> list[dict]:
    """Stretches whose clearance is below ``minimum_m`` or within one sigma of it;
    ``certain`` when the stretch's lowest metre is below it by more than one sigma."""
    out: list[dict] = []
    v, sg = wc.vertical_m, np.nan_to_num(wc.sigma_m)
    maybe = wc.possible_m if len(wc.possible_m) == len(v) else v
    below = np.isfinite(v) & ((v - sg < minimum_m) | (np.nan_to_num(maybe, nan=np.inf)
                                                     < minimum_m))
    i = 0
    while i < len(v):
        if not below[i]:
            i += 1
            continue
        j = i
        while j + 1 < len(v) and below[j + 1]:
            j += 1
        k = i + int(np.nanargmin(v[i:j + 1]))
        out.append({"from_enu_m": np.round(wc.points_enu[i], 2).tolist(),
                    "to_enu_m": np.round(wc.points_enu[j], 2).tolist(),
                    "length_m": round(float(wc.s_m[j] - wc.s_m[i]), 2),
                    "min_vertical_m": round(float(v[k]), 3),
                    "sigma_m": round(float(sg[k]), 3),
                    "certain": bool(v[k] + sg[k] < minimum_m),  # its lowest metre surely
                    "threshold_m": minimum_m})
        i = j + 1
    return out


def read_ground_las(path: str | Path, georef) -> Surface:
    """A user's LAS/LAZ surface in ``enu`` (its CRS from its WKT/GeoTIFF VLR; heights
    as that CRS says; class 2 ground only where the file classifies ground)."""
    import laspy

    p = Path(path)
    if not p.is_file():
        raise SurfaceError(f"--ground {p}: no such file")
    try:
        las = laspy.read(p)
    except (laspy.errors.LaspyException, OSError, ValueError) as exc:
        raise SurfaceError(f"--ground {p}: not a LAS file laspy can read ({exc})") from None
    crs = las.header.parse_crs()
    if crs is None:
        raise SurfaceError(f"--ground {p}: the file names no CRS (no WKT or GeoTIFF VLR); "
                           f"wirescan cannot place it")
    if georef is None:
        raise SurfaceError(f"--ground {p}: the flight log has no origin, so the wires are "
                           f"not on Earth to compare with it")
    xyz = np.column_stack([np.asarray(las.x), np.asarray(las.y), np.asarray(las.z)])
    cls = np.asarray(las.classification)
    if np.any(cls == 2):
        xyz = xyz[cls == 2]
    return _surface_in_enu(xyz, crs, georef, f"--ground {p}", p.name)


def _surface_in_enu(xyz: np.ndarray, crs, georef, what: str, name: str) -> Surface:
    """Points (x, y, height) in ``crs`` (its vertical part, if any, saying what the
    heights are) as a Surface in ``enu``."""
    from pyproj import Transformer

    vertical = _vertical_kind(crs)
    t = Transformer.from_crs(crs.sub_crs_list[0] if crs.is_compound else crs, "EPSG:4326",
                             always_xy=True)
    lon, lat = t.transform(xyz[:, 0], xyz[:, 1])
    h = xyz[:, 2]
    if vertical == "ellipsoidal":
        if georef.geoid is None:
            raise SurfaceError(f"{what}: its heights are ellipsoidal, and no geoid grid "
                               f"is installed to compare them with the log's (mean sea level)")
        h = h - georef.geoid.undulation_m(lat, lon)
    elif vertical not in ("EGM96", "unstated"):
        raise SurfaceError(f"{what}: its heights ({vertical}) are neither EGM96 nor "
                           f"ellipsoidal; wirescan converts only those")
    note = (f"{name} states no vertical datum (a 2D CRS): its heights were taken as mean "
            f"sea level (EGM96)" if vertical == "unstated" else "")
    return Surface(name, georef.to_enu(lat, lon, h), note)


# a DSM's vertical unit (GDAL's band unit type or the vertical CRS's axis unit) in metres
_UNIT_M = {"": 1.0, "m": 1.0, "metre": 1.0, "meter": 1.0, "metres": 1.0, "meters": 1.0,
           "ft": 0.3048, "foot": 0.3048, "feet": 0.3048, "international foot": 0.3048,
           "us survey foot": 1200 / 3937, "us_survey_foot": 1200 / 3937,
           "ftus": 1200 / 3937, "foot_us": 1200 / 3937}
DSM_MARGIN_M = 10.0  # read the DSM this far beyond the wires (the 2 m cell + their swing)


def read_surface_dsm(path: str | Path, georef, near_enu_m: np.ndarray | None = None
                     ) -> Surface:
    """A user's digital surface model (GeoTIFF, any raster GDAL reads) in ``enu``, one
    point per cell centre (rasterio). Its CRS from the file; heights as its vertical CRS
    says (a 2D CRS: taken as MSL, said), in its vertical unit (the band's unit type, else
    the vertical CRS's axis unit: metres or feet); nodata cells left out. With
    ``near_enu_m`` (the wires' points) only the window around them is read."""
    import rasterio
    import rasterio.errors
    from pyproj import CRS, Transformer
    from rasterio.transform import xy
    from rasterio.windows import Window, from_bounds

    p = Path(path)
    what = f"--surface {p}"
    if not p.is_file():
        raise SurfaceError(f"{what}: no such file")
    if georef is None:
        raise SurfaceError(f"{what}: the flight log has no origin, so the wires are "
                           f"not on Earth to compare with it")
    try:
        src = rasterio.open(p)
    except rasterio.errors.RasterioIOError as exc:
        raise SurfaceError(f"{what}: not a raster rasterio can read ({exc})") from None
    with src:
        if src.crs is None:
            raise SurfaceError(f"{what}: the file names no CRS; wirescan cannot place it")
        crs = CRS.from_wkt(src.crs.to_wkt())
        horiz = crs.sub_crs_list[0] if crs.is_compound else crs
        if horiz.is_geographic:
            raise SurfaceError(f"{what}: its grid is in degrees ({horiz.name}); give a DSM "
                               f"in a projected CRS (metres or feet)")
        unit = (src.units[0] or "").strip().lower() if src.units else ""
        if not unit and crs.is_compound:
            unit = crs.sub_crs_list[1].axis_info[0].unit_name.lower()
        if unit not in _UNIT_M:
            raise SurfaceError(f"{what}: its heights are in '{unit}', not metres or feet")
        window = Window(0, 0, src.width, src.height)
        if near_enu_m is not None and len(near_enu_m):
            g = georef.geodetic(np.asarray(near_enu_m, float))
            x, y = Transformer.from_crs("EPSG:4326", horiz, always_xy=True).transform(
                g.lon_deg, g.lat_deg)
            m = DSM_MARGIN_M / horiz.axis_info[0].unit_conversion_factor
            window = from_bounds(x.min() - m, y.min() - m, x.max() + m, y.max() + m,
                                 src.transform).round_offsets().round_lengths()
            try:
                window = window.intersection(Window(0, 0, src.width, src.height))
            except rasterio.errors.WindowError:
                raise SurfaceError(f"{what}: the DSM does not cover the wires") from None
        z = src.read(1, window=window, masked=True).astype(float)
        tr = src.window_transform(window)
    rows, cols = np.nonzero(~np.ma.getmaskarray(z))
    if not len(rows):
        raise SurfaceError(f"{what}: no data under the wires (every cell is nodata)")
    xs, ys = xy(tr, rows, cols, offset="center")
    h_m = np.asarray(z[rows, cols], float) * _UNIT_M[unit]
    xyz = np.column_stack([np.asarray(xs, float), np.asarray(ys, float), h_m])
    return _surface_in_enu(xyz, crs, georef, what, p.name)


def _vertical_kind(crs) -> str:
    """"EGM96", "ellipsoidal", "unstated" (a 2D CRS) or the vertical CRS's name."""
    if crs.is_compound:
        v = crs.sub_crs_list[1]
        return "EGM96" if v.to_epsg() == 5773 else (v.name or "unknown")
    if len(crs.axis_info) == 3:
        return "ellipsoidal"
    return "unstated"

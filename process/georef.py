"""Where the result lies on Earth, and which heights its outputs carry.

The flight log's ``origin.alt_m`` is above *mean sea level*, as MAVLink's
``GLOBAL_POSITION_INT.alt`` (the flight-log contract). A GNSS receiver's
"mean sea level" is its built-in geoid, EGM96 on the receivers autopilots
use (u-blox, the NMEA GGA altitude), so wirescan reads it as an EGM96 height
(EPSG:5773). An ellipsoidal (WGS84) height is that plus the geoid undulation
``N``, which only a geoid grid gives: EGM96 (``us_nga_egm96_15.tif`` from
PROJ's data, or ``egm96_15.gtx`` from Debian's ``proj-data``), looked up in
the PROJ data folders. Without one the outputs say that ellipsoidal heights
are unknown, and ``--heights ellipsoidal`` is refused rather than mislabelled.

Horizontal: the ``enu`` frame is the origin's tangent plane (exact, through
ECEF), turned into WGS84 latitude/longitude and from there into the output
CRS (``--crs EPSG:...``; default the origin's UTM zone) by pyproj.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from enum import Enum
from functools import lru_cache
from pathlib import Path

import numpy as np

from capture.errors import WirescanError
from capture.geo import EnuFrame

# Grid files of the EGM96 geoid, in the order they are preferred (the same model: the
# new PROJ name, then the one Debian's proj-data ships)
EGM96_GRIDS = ("us_nga_egm96_15.tif", "egm96_15.gtx")
EGM96_HEIGHT_EPSG = 5773
WGS84_3D_EPSG = 4979


class GeorefError(WirescanError):
    """The requested CRS or heights cannot be produced (one sentence says why)."""


class Heights(str, Enum):
    """Which heights the georeferenced outputs (LAS) carry."""

    MSL = "msl"  # above mean sea level, as the autopilot recorded them (EGM96 height)
    ELLIPSOIDAL = "ellipsoidal"  # above the WGS84 ellipsoid (needs the geoid grid)


def proj_data_dirs() -> list[Path]:
    """Where PROJ grids may lie: the environment's, pyproj's own, the system's."""
    import pyproj.datadir

    dirs = [os.environ.get("PROJ_DATA"), os.environ.get("PROJ_LIB"),
            pyproj.datadir.get_data_dir(), pyproj.datadir.get_user_data_dir(),
            "/usr/share/proj", "/usr/local/share/proj"]
    out: list[Path] = []
    for d in dirs:
        for part in (d or "").split(os.pathsep):
            if part and Path(part) not in out:
                out.append(Path(part))
    return out


@dataclass(frozen=True)
class Geoid:
    """A geoid grid: undulation ``N`` (m) with ``h_ellipsoidal = H_msl + N``."""

    model: str
    path: Path

    def undulation_m(self, lat_deg: np.ndarray, lon_deg: np.ndarray) -> np.ndarray:
        t = _geoid_transformer(str(self.path))
        lon = np.atleast_1d(np.asarray(lon_deg, float))
        lat = np.atleast_1d(np.asarray(lat_deg, float))
        _, _, n = t.transform(lon, lat, np.zeros_like(lat))
        n = np.asarray(n, float)
        if not np.all(np.isfinite(n)):
            raise GeorefError(f"the geoid grid {self.path} does not cover "
                              f"{float(lat[0]):.4f}, {float(lon[0]):.4f}")
        return n


@lru_cache(maxsize=4)
def _geoid_transformer(path: str):
    from pyproj import Transformer

    # vgridshift with multiplier +1 adds the grid value: 0 m in -> N out
    return Transformer.from_pipeline(
        "+proj=pipeline +step +proj=unitconvert +xy_in=deg +xy_out=rad "
        f"+step +proj=vgridshift +grids={path} +multiplier=1 "
        "+step +proj=unitconvert +xy_in=rad +xy_out=deg")


@lru_cache(maxsize=8)
def _topocentric(lat_deg: float, lon_deg: float, h_ell_m: float):
    """WGS84 (lat, lon in degrees, ellipsoidal height) <-> the ``enu`` tangent frame,
    exact through ECEF (PROJ's ``topocentric``; agrees with ``capture.geo.EnuFrame``)."""
    from pyproj import Transformer

    return Transformer.from_pipeline(
        "+proj=pipeline +step +proj=axisswap +order=2,1 "
        "+step +proj=unitconvert +xy_in=deg +xy_out=rad +step +proj=cart +ellps=WGS84 "
        f"+step +proj=topocentric +ellps=WGS84 +lat_0={lat_deg!r} +lon_0={lon_deg!r} "
        f"+h_0={h_ell_m!r}")


def find_geoid(dirs: list[Path] | None = None) -> Geoid | None:
    for d in proj_data_dirs() if dirs is None else dirs:
        for name in EGM96_GRIDS:
            if (d / name).is_file():
                return Geoid("EGM96", d / name)
    return None


def utm_epsg(lat_deg: float, lon_deg: float) -> int:
    """The WGS84 UTM zone of a point (EPSG:326zz north, 327zz south)."""
    zone = int(np.floor((lon_deg + 180.0) / 6.0)) % 60 + 1
    return (32600 if lat_deg >= 0 else 32700) + zone


def horizontal_crs(text: str | None, lat_deg: float, lon_deg: float):
    """``--crs``: a horizontal CRS pyproj knows (heights are chosen with ``--heights``)."""
    from pyproj import CRS
    from pyproj.exceptions import CRSError

    if text is None:
        return CRS.from_epsg(utm_epsg(lat_deg, lon_deg))
    try:
        crs = CRS.from_user_input(text)
    except CRSError:
        raise GeorefError(f"--crs {text}: not a coordinate reference system pyproj knows "
                          f"(e.g. EPSG:32632)") from None
    if crs.is_vertical or crs.is_compound or len(crs.axis_info) != 2:
        raise GeorefError(f"--crs {text}: give a horizontal (2D) CRS; the heights are "
                          f"chosen with --heights msl|ellipsoidal")
    if not (crs.is_projected or crs.is_geographic):
        raise GeorefError(f"--crs {text}: neither projected nor geographic")
    return crs


@dataclass
class GeoPoints:
    """Points of the ``enu`` frame on Earth."""

    lat_deg: np.ndarray
    lon_deg: np.ndarray
    height_msl_m: np.ndarray  # EGM96 height, as the log's origin
    height_ellipsoidal_m: np.ndarray | None  # None without a geoid grid


class Georef:
    """The output georeferencing of one run: origin, geoid, output CRS, heights."""

    def __init__(self, lat_deg: float, lon_deg: float, alt_msl_m: float,
                 crs: str | None = None, heights: Heights | str = Heights.MSL,
                 geoid: Geoid | None | bool = True) -> None:
        self.lat_deg, self.lon_deg, self.alt_msl_m = lat_deg, lon_deg, alt_msl_m
        self.heights = Heights(heights)
        self.geoid = find_geoid() if geoid is True else (geoid or None)
        if self.heights is Heights.ELLIPSOIDAL and self.geoid is None:
            raise GeorefError("--heights ellipsoidal needs the EGM96 geoid grid "
                              f"({' or '.join(EGM96_GRIDS)}), found in none of "
                              f"{', '.join(map(str, proj_data_dirs()))} (Debian: apt-get "
                              f"install proj-data)")
        self.crs_horizontal = horizontal_crs(crs, lat_deg, lon_deg)
        self.n_origin_m = (float(self.geoid.undulation_m(lat_deg, lon_deg)[0])
                           if self.geoid else None)
        # the tangent frame hangs at the origin's ellipsoidal height where it is known;
        # without a geoid at its MSL height (a 40 m error there scales distances 40 m /
        # 6371 km = 6 ppm: 3 mm at 500 m from the origin)
        self.origin_h_m = alt_msl_m + (self.n_origin_m or 0.0)
        self.frame = EnuFrame(lat_deg, lon_deg, self.origin_h_m)

    @classmethod
    def of(cls, origin, crs: str | None = None, heights: Heights | str = Heights.MSL,
           geoid: Geoid | None | bool = True) -> Georef | None:
        if origin is None:
            return None
        return cls(origin.lat_deg, origin.lon_deg, origin.alt_m, crs, heights, geoid)

    # -- points ---------------------------------------------------------------------
    def geodetic(self, points_enu_m: np.ndarray) -> GeoPoints:
        pts = np.asarray(points_enu_m, float).reshape(-1, 3)
        t = _topocentric(self.lat_deg, self.lon_deg, self.origin_h_m)
        lat, lon, h = (np.asarray(v, float) for v in t.transform(
            pts[:, 0], pts[:, 1], pts[:, 2], direction="INVERSE"))
        if self.geoid is None:
            return GeoPoints(lat, lon, h, None)
        return GeoPoints(lat, lon, h - self.geoid.undulation_m(lat, lon), h)

    def to_enu(self, lat_deg, lon_deg, height_msl_m) -> np.ndarray:
        """(N, 3) ``enu`` of WGS84 points with heights above mean sea level (EGM96)."""
        lat = np.atleast_1d(np.asarray(lat_deg, float))
        lon = np.atleast_1d(np.asarray(lon_deg, float))
        h = np.atleast_1d(np.asarray(height_msl_m, float))
        if self.geoid is not None:
            h = h + self.geoid.undulation_m(lat, lon)
        t = _topocentric(self.lat_deg, self.lon_deg, self.origin_h_m)
        return np.column_stack([np.asarray(v, float) for v in t.transform(lat, lon, h)])

    def output_heights(self, g: GeoPoints) -> np.ndarray:
        return g.height_ellipsoidal_m if self.heights is Heights.ELLIPSOIDAL \
            else g.height_msl_m

    def projected(self, points_enu_m: np.ndarray) -> np.ndarray:
        """(N, 3): x, y in the output CRS (its axis order: east/lon first), z the chosen
        heights."""
        from pyproj import Transformer

        g = self.geodetic(points_enu_m)
        t = Transformer.from_crs("EPSG:4326", self.crs_horizontal, always_xy=True)
        x, y = t.transform(g.lon_deg, g.lat_deg)
        return np.column_stack([x, y, self.output_heights(g)])

    # -- what the outputs say ---------------------------------------------------------
    def output_crs(self):
        """The full (3D) CRS of the LAS file: horizontal + the chosen heights."""
        from pyproj import CRS
        from pyproj.crs import CompoundCRS

        if self.heights is Heights.ELLIPSOIDAL:
            return self.crs_horizontal.to_3d()
        return CompoundCRS(f"{self.crs_horizontal.name} + EGM96 height",
                           [self.crs_horizontal, CRS.from_epsg(EGM96_HEIGHT_EPSG)])

    def height_text(self) -> str:
        if self.heights is Heights.ELLIPSOIDAL:
            return (f"heights above the WGS84 ellipsoid, from the log's mean-sea-level "
                    f"heights plus the {self.geoid.model} geoid undulation "
                    f"({self.geoid.path.name}, N = {self.n_origin_m:.2f} m at the origin)")
        text = ("heights above mean sea level as the autopilot recorded them, read as "
                "EGM96 heights (EPSG:5773)")
        if self.geoid is None:
            return text + ("; no geoid grid was installed, so ellipsoidal heights are not "
                           "given (install Debian's proj-data for them)")
        return text + (f"; ellipsoidal = these + N ({self.geoid.model}, "
                       f"{self.geoid.path.name}: N = {self.n_origin_m:.2f} m at the origin)")

    def crs_text(self) -> str:
        return f"{self.crs_horizontal.name} ({_epsg(self.crs_horizontal)}), {self.height_text()}"

    def to_json(self) -> dict:
        return {
            "origin_alt_datum": "mean sea level (EGM96 height, EPSG:5773), as the log's origin",
            "origin_alt_ellipsoidal_m": None if self.n_origin_m is None
            else round(self.alt_msl_m + self.n_origin_m, 3),
            "geoid": None if self.geoid is None else {
                "model": self.geoid.model, "grid": self.geoid.path.name,
                "undulation_at_origin_m": round(self.n_origin_m, 3)},
            "geoid_missing": None if self.geoid else (
                "no EGM96 geoid grid installed: ellipsoidal heights unknown"),
            "output_crs": {"name": self.crs_horizontal.name,
                           "id": _epsg(self.crs_horizontal)},
            "heights": self.heights.value,
            "vertical_datum": self.height_text(),
        }


def _epsg(crs) -> str:
    code = crs.to_epsg()
    return f"EPSG:{code}" if code else crs.name

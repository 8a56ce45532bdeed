"""Georeferencing: enu <-> WGS84 <-> the output CRS, and which heights (MSL, ellipsoidal)."""

from __future__ import annotations

import shutil
import subprocess

import numpy as np
import pytest

from capture.geo import EnuFrame
from process.georef import Georef, GeorefError, Heights, find_geoid, utm_epsg

LAT, LON, ALT_MSL = 43.7201, 10.4011, 12.0  # the test logs' origin (Pisa)
GEOID = find_geoid()
needs_geoid = pytest.mark.skipif(GEOID is None, reason="no EGM96 geoid grid installed "
                                 "(Debian: apt-get install proj-data)")


def test_utm_zone_of_the_origin() -> None:
    assert utm_epsg(LAT, LON) == 32632
    assert utm_epsg(-33.9, 18.4) == 32734  # Cape Town: south, zone 34
    assert utm_epsg(51.5, -0.1) == 32630


def test_a_known_point_goes_to_utm_and_back_within_a_centimetre() -> None:
    from pyproj import Transformer

    g = Georef(LAT, LON, ALT_MSL, geoid=None)
    p = np.array([[312.25, -187.5, 24.0], [0.0, 0.0, 0.0], [-950.0, 1210.0, 3.0]])
    xyz = g.projected(p)
    back = Transformer.from_crs(g.crs_horizontal, "EPSG:4326", always_xy=True)
    lon, lat = back.transform(xyz[:, 0], xyz[:, 1])
    enu = g.to_enu(lat, lon, xyz[:, 2])
    assert np.abs(enu[:, :2] - p[:, :2]).max() < 0.01
    assert np.abs(enu[:, 2] - p[:, 2]).max() < 0.01
    # the enu frame of capture (its own ECEF code) agrees with PROJ's topocentric one
    frame = EnuFrame(LAT, LON, ALT_MSL)
    geo = g.geodetic(p)
    for k in range(len(p)):
        la, lo, h = frame.to_geodetic(p[k])
        assert (la, lo) == pytest.approx((geo.lat_deg[k], geo.lon_deg[k]), abs=1e-9)
        assert h == pytest.approx(geo.height_msl_m[k], abs=1e-3)
    # the origin itself is the UTM coordinate pyproj gives for it, at the log's MSL height
    ux, uy = Transformer.from_crs("EPSG:4326", "EPSG:32632", always_xy=True).transform(LON, LAT)
    assert xyz[1] == pytest.approx([ux, uy, ALT_MSL], abs=1e-3)


@pytest.mark.skipif(shutil.which("gdaltransform") is None, reason="GDAL's command-line tools "
                    "are not installed (apt-get install gdal-bin)")
def test_gdal_puts_the_origin_where_pyproj_does() -> None:
    g = Georef(LAT, LON, ALT_MSL, geoid=None)
    x, y, _ = g.projected(np.zeros((1, 3)))[0]
    res = subprocess.run(["gdaltransform", "-s_srs", "EPSG:4326", "-t_srs", "EPSG:32632",
                          "-output_xy"], input=f"{LON} {LAT}\n", capture_output=True,
                         text=True, check=True)  # gdaltransform: x = longitude first
    gx, gy = map(float, res.stdout.split())
    assert np.hypot(gx - x, gy - y) < 0.01


@needs_geoid
def test_ellipsoidal_heights_are_msl_plus_the_egm96_undulation() -> None:
    g = Georef(LAT, LON, ALT_MSL, heights=Heights.ELLIPSOIDAL)
    # EGM96 in Tuscany is about 47 m (the geoid maps); the exact figure is checked against
    # the system PROJ through GDAL below
    assert g.n_origin_m == pytest.approx(46.9, abs=0.3)
    p = g.geodetic(np.array([[100.0, 50.0, 20.0]]))
    n_there = float(g.geoid.undulation_m(p.lat_deg, p.lon_deg)[0])
    assert p.height_ellipsoidal_m[0] - p.height_msl_m[0] == pytest.approx(n_there, abs=1e-6)
    assert p.height_msl_m[0] == pytest.approx(ALT_MSL + 20.0, abs=0.01)
    assert "ellipsoid" in g.height_text() and GEOID.path.name in g.height_text()
    crs = g.output_crs()
    assert len(crs.axis_info) == 3 and crs.is_projected


@needs_geoid
@pytest.mark.skipif(shutil.which("gdaltransform") is None, reason="GDAL's command-line tools "
                    "are not installed (apt-get install gdal-bin)")
def test_gdal_gives_the_same_geoid_height() -> None:
    """The system's PROJ (through GDAL) and pyproj's own read EGM96 the same way."""
    g = Georef(LAT, LON, ALT_MSL)
    res = subprocess.run(["gdaltransform", "-s_srs", "EPSG:4979", "-t_srs", "EPSG:4326+5773"],
                         input=f"{LON} {LAT} 100\n", capture_output=True, text=True,
                         check=True)
    h_msl = float(res.stdout.split()[2])
    assert 100.0 - h_msl == pytest.approx(g.n_origin_m, abs=0.01)


def test_without_a_geoid_msl_is_said_and_ellipsoidal_refused() -> None:
    g = Georef(LAT, LON, ALT_MSL, geoid=None)
    assert g.geodetic(np.zeros((1, 3))).height_ellipsoidal_m is None
    assert "no geoid grid" in g.height_text()
    assert g.to_json()["geoid"] is None and g.to_json()["geoid_missing"]
    crs = g.output_crs()
    assert crs.is_compound and crs.sub_crs_list[1].to_epsg() == 5773
    with pytest.raises(GeorefError, match="geoid"):
        Georef(LAT, LON, ALT_MSL, heights="ellipsoidal", geoid=None)
    # the search itself: a folder without the grid finds none
    assert find_geoid([]) is None


def test_a_wrong_crs_is_one_sentence() -> None:
    with pytest.raises(GeorefError, match="not a coordinate reference system"):
        Georef(LAT, LON, ALT_MSL, crs="EPSG:999999", geoid=None)
    with pytest.raises(GeorefError, match="horizontal"):
        Georef(LAT, LON, ALT_MSL, crs="EPSG:4979", geoid=None)
    g = Georef(LAT, LON, ALT_MSL, crs="EPSG:25832", geoid=None)  # ETRS89 / UTM 32N
    assert g.crs_horizontal.to_epsg() == 25832

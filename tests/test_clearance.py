"""Clearance to a surface the user supplies (--ground LAS): read through its CRS, placed
in enu, every wire metre measured, violations of --clearance-min flagged."""

from __future__ import annotations

import numpy as np
import pytest
from synthetic_reconstruction import PLANE_X_M, synthetic_reconstruction

from process.clearance import SurfaceError, read_ground_las, violations, wire_clearance
from process.georef import Georef, find_geoid
from process.outputs import OutputOptions, assess

GROUND_MSL_M = 12.0 + 1.5  # the origin is at 12 m MSL: this ground lies 1.5 m above enu 0
ROOF_MSL_M = GROUND_MSL_M + 7.0  # a 7 m building under wire 0 at s = -20 .. -14 m


def write_ground(path, georef: Georef, crs, heights: str = "msl") -> None:
    """A 0.5 m grid of ground points (class 2) around the line, with a flat roof."""
    import laspy
    from pyproj import Transformer

    xs, ys = np.meshgrid(np.arange(-10, 20, 0.5), np.arange(-40, 40, 0.5))
    enu = np.column_stack([xs.ravel(), ys.ravel(), np.zeros(xs.size)])
    roof = (np.abs(enu[:, 0] - PLANE_X_M) < 4) & (enu[:, 1] > -20) & (enu[:, 1] < -14)
    g = georef.geodetic(enu)
    h = np.where(roof, ROOF_MSL_M, GROUND_MSL_M)
    if heights == "ellipsoidal":
        h = h + georef.geoid.undulation_m(g.lat_deg, g.lon_deg)
    horiz = crs.sub_crs_list[0] if crs.is_compound else crs
    x, y = Transformer.from_crs("EPSG:4326", horiz, always_xy=True).transform(g.lon_deg,
                                                                               g.lat_deg)
    header = laspy.LasHeader(point_format=6, version="1.4")
    header.add_crs(crs)
    header.scales = np.array([0.001, 0.001, 0.001])
    header.offsets = np.array([np.floor(x.min()), np.floor(y.min()), 0.0])
    las = laspy.LasData(header)
    las.x, las.y, las.z = x, y, h
    las.classification = np.full(len(x), 2, np.uint8)
    las.write(str(path))


@pytest.fixture(scope="module")
def rec(tmp_path_factory):
    return synthetic_reconstruction(tmp_path_factory.mktemp("clearance"))


def test_clearance_to_a_user_las_in_utm_with_msl_heights(rec, tmp_path) -> None:
    g = Georef.of(rec.origin)
    path = tmp_path / "ground.las"
    write_ground(path, g, g.output_crs())
    surface = read_ground_las(path, g)
    assert surface.note == ""
    assert np.median(surface.points_enu[:, 2]) == pytest.approx(1.5, abs=0.01)
    wc = wire_clearance(0, rec.wires[0], surface, minimum_m=5.0)
    wire_z = lambda s: 12.0 + s ** 2 / 1000.0  # the synthetic wire's catenary
    i = int(np.argmin(np.abs(wc.s_m - 0.0)))
    assert wc.vertical_m[i] == pytest.approx(wire_z(0.0) - 1.5, abs=0.06)  # 2 cm wire noise
    k = int(np.argmin(np.abs(wc.s_m + 17.0)))
    assert wc.vertical_m[k] == pytest.approx(wire_z(-17.0) - 8.5, abs=0.06)  # over the roof
    assert wc.shortest_m[k] <= wc.vertical_m[k] + 0.001  # the LAS stores millimetres
    # 12.29 - 8.5 = 3.8 m over the roof: the one violation of 5 m
    v = wc.violations
    assert len(v) == 1 and v[0]["certain"]
    assert -21.0 <= v[0]["from_enu_m"][1] <= -19.0 and -15.0 <= v[0]["to_enu_m"][1] <= -13.0
    assert v[0]["min_vertical_m"] == pytest.approx(wire_z(-14.0) - 8.5, abs=0.1)
    assert np.all(np.isfinite(wc.sigma_m)) and np.all(wc.sigma_m < 0.1)


@pytest.mark.skipif(find_geoid() is None, reason="no EGM96 geoid grid installed")
def test_a_las_with_ellipsoidal_heights_is_brought_to_msl(rec, tmp_path) -> None:
    g = Georef.of(rec.origin)
    from pyproj import CRS

    path = tmp_path / "ground_ell.las"
    write_ground(path, g, CRS.from_epsg(25832).to_3d(), heights="ellipsoidal")
    surface = read_ground_las(path, g)
    assert np.median(surface.points_enu[:, 2]) == pytest.approx(1.5, abs=0.01)


def test_a_2d_crs_is_taken_as_msl_and_said(rec, tmp_path) -> None:
    g = Georef.of(rec.origin)
    path = tmp_path / "ground2d.las"
    write_ground(path, g, g.crs_horizontal)
    a = assess(rec, OutputOptions(ground_las=path, clearance_min_m=5.0, dense_surface=False))
    assert any("states no vertical datum" in w for w in a.warnings)
    assert [wc.surface for wc in a.clearance[0]] == ["SfM points", "ground2d.las"]
    assert any("ground2d.las" in w and "below the 5 m clearance" in w for w in a.warnings)


def test_a_las_without_crs_is_refused(rec, tmp_path) -> None:
    import laspy

    las = laspy.LasData(laspy.LasHeader(point_format=6, version="1.4"))
    las.x, las.y, las.z = np.zeros(3), np.zeros(3), np.zeros(3)
    path = tmp_path / "nocrs.las"
    las.write(str(path))
    with pytest.raises(SurfaceError, match="names no CRS"):
        read_ground_las(path, Georef.of(rec.origin))
    with pytest.raises(SurfaceError, match="no such file"):
        read_ground_las(tmp_path / "missing.las", Georef.of(rec.origin))


def test_violations_are_stretches() -> None:
    from process.clearance import WireClearance

    s = np.arange(10.0)
    v = np.array([9, 9, 4, 3, 4, 9, 9, 5.05, 9, np.nan])
    wc = WireClearance(0, "x", s, np.column_stack([s, s, s]), v, v, np.full(10, 0.1))
    out = violations(wc, 5.0)
    assert [(o["length_m"], o["certain"]) for o in out] == [(2.0, True), (0.0, False)]

"""Clearance to a surface the user supplies (--ground LAS): read through its CRS, placed
in enu, every wire metre measured, violations of --clearance-min flagged."""

from __future__ import annotations

import numpy as np
import pytest
from synthetic_reconstruction import PLANE_X_M, synthetic_reconstruction

from process.clearance import (
    SurfaceError,
    read_ground_las,
    read_surface_dsm,
    violations,
    wire_clearance,
)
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


# -- --surface DSM.tif, written with rasterio from the simulator's truth ----------------

DSM_CELL_M = 0.5  # a utility's DSM: 0.25-1 m cells


@pytest.fixture(scope="module")
def forest(tmp_path_factory):
    """A randomised world with trees and bushes under the line (seed 3: 171 trees and 85
    bushes in the corridor), its true surface around one span's middle wire, and that
    wire as a WireResult (its true points; its catenary in the wire's own plane)."""
    from truth_wires import wire_result

    from sim.random_scene import random_scene
    from sim.truth_surface import true_surface
    from sim.world import build_world

    scene = random_scene(3)
    world = build_world(scene)
    tw = max(world.wires, key=lambda w: sum(t.under_line for t in world.trees
                                            if np.linalg.norm(t.base_enu_m[:2] - w.vertex_enu_m[:2]) < 40))
    wire = wire_result(tw)
    pts = wire.points_enu
    lo = pts[:, :2].min(axis=0) - 15
    hi = pts[:, :2].max(axis=0) + 15
    return scene, world, tw, wire, true_surface(world, lo, hi)


def write_dsm(path, georef: Georef, surface_enu: np.ndarray, crs, unit_m: float = 1.0,
              unit_name: str | None = None, heights: str = "msl") -> np.ndarray:
    """The highest true surface point in every DSM_CELL_M cell of ``crs`` (a DSM as a
    utility's LiDAR gives it), heights in units of ``unit_m`` metres, nodata where no
    point fell. Returns the DSM as ``enu`` points (each cell's top at its centre), worked
    out here independently of the reader: the reference the reader must reproduce."""
    import rasterio
    from pyproj import Transformer
    from rasterio.transform import from_origin

    horiz = crs.sub_crs_list[0] if crs.is_compound else crs
    g = georef.geodetic(surface_enu)
    h = g.height_msl_m if heights == "msl" else g.height_ellipsoidal_m
    to_xy = Transformer.from_crs("EPSG:4326", horiz, always_xy=True)
    x, y = to_xy.transform(g.lon_deg, g.lat_deg)
    x0, y1 = np.floor(x.min()), np.ceil(y.max())
    col = ((x - x0) / DSM_CELL_M).astype(int)
    row = ((y1 - y) / DSM_CELL_M).astype(int)
    z = np.full((row.max() + 1, col.max() + 1), -np.inf)
    np.maximum.at(z, (row, col), h / unit_m)
    nodata = -9999.0
    r, c = np.nonzero(np.isfinite(z))
    z[~np.isfinite(z)] = nodata
    z = z.astype(np.float32)
    with rasterio.open(path, "w", driver="GTiff", width=z.shape[1], height=z.shape[0],
                       count=1, dtype="float32", crs=crs.to_wkt(), nodata=nodata,
                       transform=from_origin(x0, y1, DSM_CELL_M, DSM_CELL_M)) as dst:
        dst.write(z, 1)
        if unit_name:
            dst.units = (unit_name,)
    lon, lat = to_xy.transform(x0 + (c + 0.5) * DSM_CELL_M, y1 - (r + 0.5) * DSM_CELL_M,
                               direction="INVERSE")
    h_cell = z[r, c].astype(float) * unit_m
    if heights != "msl":
        h_cell = h_cell - georef.geoid.undulation_m(lat, lon)
    return georef.to_enu(lat, lon, h_cell)


def _dsm_vs_truth(forest, path, georef, dsm_enu):
    """Our clearance over the DSM as read against (a) the same DSM placed here: the
    reader's CRS, datum and units; (b) the true surface itself: what a 0.5 m DSM costs."""
    from sim.truth_surface import true_clearance

    _, _, tw, wire, truth_surface = forest
    surface = read_surface_dsm(path, georef, wire.points_enu)
    wc = wire_clearance(0, wire, surface, minimum_m=None)
    same = true_clearance(wc.points_enu, wc.points_enu, dsm_enu)  # the same wire metres
    true = true_clearance(wc.points_enu, np.asarray(tw.points_enu_m), truth_surface)
    ok = np.isfinite(wc.vertical_m) & np.isfinite(same)
    assert ok.mean() > 0.99  # a DSM covers every metre
    # the reader against the DSM: float32 heights (~2e-6 m at 30 m), pyproj both ways
    # (< 1 mm), a point on the 2 m cell's rim in or out (< 1 mm x the ground's slope)
    d = np.abs(wc.vertical_m[ok] - same[ok])
    assert np.max(d) < 0.005
    return surface, wc, true, ok


def test_a_dsm_geotiff_of_the_true_forest_gives_the_true_clearance(forest, tmp_path) -> None:
    scene, *_, truth_surface = forest
    g = Georef(*scene.origin)
    path = tmp_path / "dsm.tif"
    dsm = write_dsm(path, g, truth_surface, g.crs_horizontal)
    surface, wc, true, ok = _dsm_vs_truth(forest, path, g, dsm)
    assert "states no vertical datum" in surface.note  # a 2D CRS: taken as MSL, said
    err = np.abs(wc.vertical_m[ok] - true[ok])
    # against the true surface: the DSM keeps each 0.5 m cell's top at its centre, a point
    # moves <= 0.35 m sideways; on the scene's ground (slope 9.6 % along, 2.8 % across)
    # that is <= 0.04 m; a crown (the renderer's vertical quads) that the cell's rim cuts
    # is in or out of the 2 m cell whole: metres of many metres' error, a few per cent
    # (8 % with crowns as full ellipses; 10.1 % with the texture's ragged rim, which
    # puts more crown edge within a DSM cell of the 2 m cell's rim: bound 12 %)
    p50, p90, worst = np.percentile(err, [50, 90, 100])
    print(f"DSM vs truth: p50 {p50:.4f} p90 {p90:.4f} max {worst:.4f} m, "
          f"> 0.3 m: {np.mean(err > 0.3):.3f}")
    assert np.percentile(err, 50) < 0.04
    assert np.mean(err > 0.3) < 0.12
    assert (true < wc.vertical_m.max()).all()  # something lies under the line
    assert np.nanmin(true) < np.nanmax(true) - 3  # trees: not flat ground


@pytest.mark.skipif(find_geoid() is None, reason="no EGM96 geoid grid installed")
def test_a_dsm_in_feet_with_ellipsoidal_heights_is_converted(forest, tmp_path) -> None:
    scene, _, _, _, truth_surface = forest
    g = Georef(*scene.origin)
    path = tmp_path / "dsm_ft.tif"
    dsm = write_dsm(path, g, truth_surface, g.crs_horizontal.to_3d(),
                    unit_m=0.3048, unit_name="ft", heights="ellipsoidal")
    surface, *_ = _dsm_vs_truth(forest, path, g, dsm)
    assert surface.note == ""


def test_a_dsm_in_egm96_feet_via_its_compound_crs(forest, tmp_path) -> None:
    """A compound CRS with EPSG:5773 (EGM96 height) says MSL; the band's unit type (US
    survey feet) says the unit."""
    from pyproj import CRS

    scene, _, _, _, truth_surface = forest
    g = Georef(*scene.origin)
    crs = CRS.from_user_input(f"EPSG:{g.crs_horizontal.to_epsg()}+5773")
    path = tmp_path / "dsm_c.tif"
    dsm = write_dsm(path, g, truth_surface, crs, unit_m=1200 / 3937,
                    unit_name="US survey foot")
    surface, *_ = _dsm_vs_truth(forest, path, g, dsm)
    assert surface.note == ""


def test_dsm_mistakes_are_one_line(forest, tmp_path) -> None:
    import rasterio
    from rasterio.transform import from_origin

    scene, _, _, wire, _ = forest
    g = Georef(*scene.origin)
    with pytest.raises(SurfaceError, match="no such file"):
        read_surface_dsm(tmp_path / "missing.tif", g)
    (tmp_path / "text.tif").write_text("not a raster")
    with pytest.raises(SurfaceError, match="not a raster"):
        read_surface_dsm(tmp_path / "text.tif", g)
    z = np.zeros((4, 4), np.float32)
    with rasterio.open(tmp_path / "nocrs.tif", "w", driver="GTiff", width=4, height=4,
                       count=1, dtype="float32", transform=from_origin(0, 4, 1, 1)) as d:
        d.write(z, 1)
    with pytest.raises(SurfaceError, match="names no CRS"):
        read_surface_dsm(tmp_path / "nocrs.tif", g)
    with rasterio.open(tmp_path / "far.tif", "w", driver="GTiff", width=4, height=4,
                       count=1, dtype="float32", crs="EPSG:32632",
                       transform=from_origin(100000, 4000000, 1, 1)) as d:
        d.write(z, 1)
    with pytest.raises(SurfaceError, match="does not cover the wires"):
        read_surface_dsm(tmp_path / "far.tif", g, wire.points_enu)


def test_what_a_seen_object_hides_behind_it_counts_as_possibly_under_the_wire(rec) -> None:
    """A crown seen from one side, 3.5 m beside the wire (outside the 2 m cell), whose
    silhouette hides 2.5 m behind it towards the wire: the metres beside it measure the
    ground they saw, and say that the crown possibly reaches in (possible_m from its
    top; a possible violation, never a certain one)."""
    from process.clearance import Surface

    wire = rec.wires[0]
    xs, ys = np.meshgrid(np.arange(-2.0, 12.0, 0.25), np.arange(-40.0, 40.0, 0.25))
    ground = np.column_stack([xs.ravel(), ys.ravel(), np.zeros(xs.size)])
    yy, zz = np.meshgrid(np.arange(-3.0, 3.0, 0.25), np.arange(2.0, 6.0, 0.25))
    crown = np.column_stack([np.full(yy.size, PLANE_X_M - 3.5), yy.ravel(), zz.ravel()])
    pts = np.vstack([ground, crown])
    behind = np.zeros_like(pts)
    behind[len(ground):, 0] = 2.5  # away from a camera at -x, towards the wire
    z_wire = wire.points_enu[np.argmin(np.abs(wire.points_enu[:, 1])), 2]
    minimum = z_wire - 2.0  # the crown (5.25 m in the cell) is under it, the ground not
    seen = wire_clearance(0, wire, Surface("dense", pts), minimum)
    reach = wire_clearance(0, wire, Surface("dense", pts, behind_enu_m=behind), minimum)
    mid = np.abs(seen.points_enu[:, 1]) < 1.0
    assert mid.any()
    assert np.allclose(seen.vertical_m[mid], seen.points_enu[mid, 2], atol=0.01)
    assert not seen.hidden[mid].any()
    assert np.allclose(reach.vertical_m[mid], reach.points_enu[mid, 2], atol=0.01)
    # the reach enters the 2 m cell 1.5 m behind the top, a round crown 2.5 m deep is
    # 2.5 - sqrt(2.5^2 - 1.5^2) = 0.5 m lower there
    assert np.allclose(reach.possible_m[mid], reach.points_enu[mid, 2] - 5.25, atol=0.01)
    assert reach.hidden[mid].all()
    assert reach.violations and not any(v["certain"] for v in reach.violations)
    assert not seen.violations
    far = np.abs(reach.points_enu[:, 1]) > 6.0  # beyond the crown's ends: ground only
    assert not reach.hidden[far].any()
    assert np.allclose(reach.possible_m[far], reach.vertical_m[far])


def test_truth_sees_a_crown_as_the_renderer_paints_it() -> None:
    """sim/render.py paints a tree's second crown quad over its first whatever their
    depths, and a crown over the ground behind or before it; the truth's visibility
    (photos_seeing with the world) must say what the photo shows, not what depth would:
    a camera looking at a tree from the side of its first quad's face sees that quad's
    near half only where the second quad does not cover it."""
    from types import SimpleNamespace

    from capture.rotations import matrix_to_quat
    from sim.truth_surface import crown_opaque, photos_seeing
    from sim.world import Tree

    size = 64
    yy, xx = np.mgrid[:size, :size]
    alpha = ((np.hypot(xx - size / 2 + 0.5, yy - size / 2 + 0.5) <= size / 2) * 255)
    texture = np.dstack([np.full((size, size, 3), 90), alpha]).astype(np.uint8)
    # quad 0 runs east-west (yaw 0), quad 1 north-south; the crown's centre at 6 m
    tree = Tree(np.zeros(3), 8.0, 2.0, texture, 0.0)
    world = SimpleNamespace(trees=[tree])
    # the camera 20 m south, 45 deg west of the quad 0's normal, level, looking at the crown
    cam = np.array([-14.0, -14.0, 6.0])
    fwd = -cam * [1, 1, 0] / np.linalg.norm(cam[:2])
    right = np.cross(fwd, [0, 0, 1.0])
    R = np.column_stack([right, [0, 0, -1.0], fwd])  # camera -> enu (x right, y down)
    photo = {"q_enu_camera_xyzw": matrix_to_quat(R).tolist(), "position_enu_m": cam.tolist()}
    camera = {"K": [500.0, 0, 320, 0, 500.0, 240, 0, 0, 1], "D": [0.0] * 5, "width": 640,
              "height": 480}
    c = np.array([0.0, 0.0, 6.0])
    u, v = np.meshgrid(np.arange(-2.0, 2.0, 0.2), np.arange(-2.0, 2.0, 0.2))
    solid = crown_opaque(tree, u, v)
    samples = np.vstack([c + np.column_stack([u[solid], 0 * u[solid], v[solid]]),
                         c + np.column_stack([0 * u[solid], u[solid], v[solid]])])
    # quad 0 (along x): its half x < 0 lies nearer the camera, in front of quad 1 (along
    # y), but quad 1, drawn after it, covers it in the photo; its half x > 0 lies behind
    # quad 1. Quad 1, drawn last, shows where it is in front (y < 0) and where quad 0 is
    # in front of it (y > 0)
    near_half = c + [[-1.0, 0, 0.5], [-0.6, 0, -0.8]]
    far_half = c + [[1.0, 0, 0.5], [0.6, 0, -0.8]]
    on_quad1 = c + [[0, -1.0, 0.5], [0, 1.0, -0.5]]
    # the ground behind the crown, its ray through the crown's centre 4.1 m up (not
    # within the 0.15 m of a sample that the samples' own test needs), and beside it
    ground = np.array([[30.0, 30.0, 0.0], [30.0, 20.0, 0.0]])
    pts = np.vstack([near_half, far_half, on_quad1, ground])
    assert photos_seeing(pts, [photo], camera, samples, None, world=world).tolist() == [
        0, 0, 0, 0, 1, 1, 0, 1]

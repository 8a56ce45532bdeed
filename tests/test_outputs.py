"""The outputs read by the tools utilities use: laspy, GDAL (ogrinfo/ogr2ogr), pyproj,
pycolmap, the mcap library with Foxglove's schemas; heights and datum stated in each."""

from __future__ import annotations

import json
import shutil
import subprocess
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from synthetic_reconstruction import synthetic_reconstruction

import process.outputs as outputs_mod
from process.georef import Georef, find_geoid
from process.outputs import OutputOptions, assess, write_outputs

GEOID = find_geoid()
needs_gdal = pytest.mark.skipif(shutil.which("ogr2ogr") is None, reason="GDAL's command-line "
                                "tools are not installed (apt-get install gdal-bin)")
needs_geoid = pytest.mark.skipif(GEOID is None, reason="no EGM96 geoid grid installed "
                                 "(apt-get install proj-data)")


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("outputs")
    rec = synthetic_reconstruction(tmp)
    opts = OutputOptions(clearance_min_m=5.0, dense_surface=False, mcap=tmp / "out" / "result.mcap")
    a = assess(rec, opts)
    paths = write_outputs(tmp / "out", rec, opts, a)
    return rec, a, paths


def test_json_keeps_the_implausible_wire_apart_with_its_reasons(result) -> None:
    _, _, paths = result
    data = json.loads(paths["reconstruction"].read_text())
    assert [w["id"] for w in data["wires"]] == [0]
    assert [w["id"] for w in data["doubtful_wires"]] == [1]
    bad = data["doubtful_wires"][0]
    assert not bad["plausibility"]["ok"] and "476,874" in bad["plausibility"]["reasons"][0]
    assert any("wire 1 is implausible" in w for w in data["warnings"])
    good = data["wires"][0]
    assert good["catenary"]["sag_sigma_m"] > 0
    assert good["uncertainty"]["covariance_s0_z0_a"] is not None
    # the run's repeated warning appears once, with its count
    assert data["warnings"].count("photo 2: no wire found (2 times)") == 1
    assert "mean sea level" in data["georeferencing"]["vertical_datum"]
    assert data["georeferencing"]["output_crs"]["id"] == "EPSG:32632"


def test_clearance_to_the_tree_under_the_wire(result) -> None:
    """Wire 0 hangs at 12.0 + s^2/1000 m; the tree's crown tops out at 8 m at s = 10 m."""
    _, _, paths = result
    data = json.loads(paths["reconstruction"].read_text())
    cl = data["wires"][0]["clearance"][0]
    assert cl["surface"] == "SfM points"
    wire_z = 12.0 + 10.0 ** 2 / 1000.0
    assert cl["min_vertical_m"] == pytest.approx(wire_z - 8.0, abs=0.2)
    assert cl["violations"] and cl["violations"][0]["threshold_m"] == 5.0
    v = cl["violations"][0]
    # over the tree: its points spread 1 m (sigma) about s = 10 m, the cell reaches 2 m
    assert 4.0 <= v["from_enu_m"][1] <= 10.0 <= v["to_enu_m"][1] <= 16.0
    # away from the tree: the ground at 0 m
    i = int(np.argmin(np.abs(np.array(cl["points_enu_m"])[:, 1] + 25.0)))
    assert cl["vertical_m"][i] == pytest.approx(12.0 + 0.625, abs=0.2)
    gj = json.loads(paths["clearance"].read_text())
    assert len(gj["features"]) == len(cl["vertical_m"]) + len(
        data["doubtful_wires"][0]["clearance"][0]["vertical_m"])


def _wire0_lowest(rec):
    w = rec.wires[0]
    return w.points_enu[int(np.argmin(w.points_enu[:, 2]))]


def test_las_is_1_4_with_its_crs_classes_and_the_known_point(result) -> None:
    import laspy
    from pyproj import Transformer

    rec, a, paths = result
    las = laspy.read(paths["las"])
    assert str(las.header.version) == "1.4"
    crs = las.header.parse_crs()
    assert crs.is_compound
    assert crs.sub_crs_list[0].to_epsg() == 32632 and crs.sub_crs_list[1].to_epsg() == 5773
    cls = np.asarray(las.classification)
    src = np.asarray(las.point_source_id)
    assert set(cls[src == 0]) == {14} and set(cls[src == 1]) == {1}
    assert np.all(np.asarray(las.withheld)[src == 1]) and not np.any(
        np.asarray(las.withheld)[src == 0])
    # the known point back from the file through pyproj into enu: within 1 cm
    p = _wire0_lowest(rec)
    xyz = np.column_stack([las.x, las.y, las.z])[src == 0]
    to_geo = Transformer.from_crs(crs.sub_crs_list[0], "EPSG:4326", always_xy=True)
    lon, lat = to_geo.transform(xyz[:, 0], xyz[:, 1])
    back = a.georef.to_enu(lat, lon, xyz[:, 2])
    k = int(np.argmin(np.linalg.norm(back - p, axis=1)))
    assert np.hypot(*(back[k, :2] - p[:2])) < 0.01
    assert abs(back[k, 2] - p[2]) < 0.01


@needs_geoid
def test_las_with_ellipsoidal_heights_in_another_crs(tmp_path, result) -> None:
    import laspy

    rec, _, _ = result
    opts = OutputOptions(crs="EPSG:25832", heights="ellipsoidal", dense_surface=False)
    paths = write_outputs(tmp_path, rec, opts)
    las = laspy.read(paths["las"])
    crs = las.header.parse_crs()
    assert len(crs.axis_info) == 3 and "ETRS89" in crs.name
    g = Georef.of(rec.origin, geoid=True)
    p = _wire0_lowest(rec)
    msl = g.geodetic(p).height_msl_m[0]
    src = np.asarray(las.point_source_id)
    z = np.asarray(las.z)[src == 0]
    assert np.min(np.abs(z - (msl + g.n_origin_m))) < 0.01  # N varies < 1 mm over 40 m


@needs_gdal
def test_gdal_reads_the_geojson_and_agrees_with_the_las(tmp_path, result) -> None:
    import laspy

    _, a, paths = result
    info = subprocess.run(["ogrinfo", "-so", "-al", str(paths["geojson"])],
                          capture_output=True, text=True, check=True).stdout
    assert "Feature Count: 1" in info and "WGS 84" in info
    out = tmp_path / "utm.geojson"
    subprocess.run(["ogr2ogr", "-f", "GeoJSON", "-t_srs", "EPSG:32632", str(out),
                    str(paths["geojson"])], check=True, capture_output=True)
    coords = np.array(json.loads(out.read_text())["features"][0]["geometry"]["coordinates"])
    las = laspy.read(paths["las"])
    src = np.asarray(las.point_source_id)
    xyz = np.column_stack([las.x, las.y, las.z])[src == 0]
    assert len(coords) == len(xyz)
    assert np.abs(coords[:, :2] - xyz[:, :2]).max() < 0.01  # GDAL's UTM = ours
    props = json.loads(paths["geojson"].read_text())["features"][0]["properties"]
    if GEOID is not None:  # GeoJSON Z: ellipsoidal (RFC 7946); LAS: MSL
        assert np.abs(coords[:, 2] - xyz[:, 2] - a.georef.n_origin_m).max() < 0.01
        assert props["z"].startswith("height above the WGS84 ellipsoid")
    assert "EGM96" in props["vertical_datum"]


@needs_gdal
def test_without_a_geoid_the_geojson_says_its_heights_are_msl(tmp_path, result, monkeypatch
                                                               ) -> None:
    rec, _, _ = result
    monkeypatch.setattr("process.georef.find_geoid", lambda dirs=None: None)
    a = outputs_mod.assess(rec, OutputOptions(dense_surface=False))
    assert a.georef.geoid is None
    assert any("no geoid grid" in w for w in a.warnings)
    path = tmp_path / "w.geojson"
    path.write_text(json.dumps(outputs_mod.geojson(rec, a, True)))
    data = json.loads(path.read_text())
    assert "NOT the ellipsoidal height" in data["features"][0]["properties"]["z"]
    info = subprocess.run(["ogrinfo", "-so", "-al", str(path)], capture_output=True,
                          text=True, check=True).stdout
    assert "EGM96 height" in info  # GDAL reads the crs member: Z is EGM96, not 4979


def test_kml_altitudes_are_msl_absolute(result) -> None:
    rec, a, paths = result
    root = ET.parse(paths["kml"]).getroot()
    ns = {"k": "http://www.opengis.net/kml/2.2"}
    folders = root.findall(".//k:Folder", ns)
    assert folders[0].find("k:name", ns).text == "wires"
    wires = folders[0].findall("k:Placemark", ns)
    assert len(wires) == 1 and len(folders[1].findall("k:Placemark", ns)) == 1
    assert wires[0].find(".//k:altitudeMode", ns).text == "absolute"
    c = np.array([[float(v) for v in t.split(",")]
                  for t in wires[0].find(".//k:coordinates", ns).text.split()])
    msl = a.georef.geodetic(rec.wires[0].points_enu).height_msl_m
    assert np.abs(c[:, 2] - msl).max() < 0.001
    assert "mean sea level" in root.find(".//k:Document/k:description", ns).text
    if shutil.which("ogrinfo"):
        info = subprocess.run(["ogrinfo", "-so", "-al", str(paths["kml"])],
                              capture_output=True, text=True, check=True).stdout
        assert "Feature Count: 1" in info


def test_colmap_model_folder_reads_back(result) -> None:
    import pycolmap

    rec, _, paths = result
    model = pycolmap.Reconstruction(str(paths["colmap"]))
    assert model.num_images() == 3 and model.num_points3D() == len(rec.sfm_points)
    img = model.image(1)
    assert np.allclose(img.projection_center(), rec.solution.state.c[0], atol=1e-6)


def test_result_mcap_decodes_with_foxglove_schemas(result) -> None:
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    rec, _, paths = result
    with open(paths["mcap"], "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        msgs = {ch.topic: (sch.name, m) for sch, ch, _, m in reader.iter_decoded_messages()}
    name, scene = msgs["/result/scene"]
    assert name == "foxglove.SceneUpdate"
    ents = {e.id: e for e in scene.entities}
    assert all(e.frame_id == "enu" for e in ents.values())
    wire = ents["wire/0"].lines[0]
    assert wire.type == 0 and len(wire.points) == len(rec.wires[0].points_enu)  # LINE_STRIP
    assert "doubtful_wire/1" in ents and "wire/1" not in ents
    cam = ents["camera/0"].lines[0]
    assert cam.type == 2 and len(cam.points) == 16  # LINE_LIST: 8 segments of a frustum
    assert cam.points[0].x == pytest.approx(rec.solution.state.c[0][0])
    assert len(ents["sfm_points"].cubes) == len(rec.sfm_points)
    assert any(k.startswith("clearance/0/") for k in ents)
    with open(paths["mcap"], "rb") as f:
        meta = {m.name: m.metadata for m in make_reader(f).iter_metadata()}
    assert "EGM96" in meta["wirescan-result"]["vertical_datum"]
    assert json.loads(meta["wirescan-result"]["origin"])["lat_deg"] == pytest.approx(43.7201)
    name, cloud = msgs["/result/sfm_points"]
    assert name == "foxglove.PointCloud"
    xyz = np.frombuffer(cloud.data, "<f4").reshape(-1, 3)
    assert np.allclose(xyz, rec.sfm_points, atol=1e-3)


def test_a_log_without_origin_gives_local_outputs_and_says_so(tmp_path, result) -> None:
    import dataclasses

    import laspy

    rec, _, _ = result
    local = dataclasses.replace(rec, origin=None)
    paths = write_outputs(tmp_path, local, OutputOptions(dense_surface=False))
    assert "kml" not in paths
    data = json.loads(paths["reconstruction"].read_text())
    assert data["georeferencing"] is None
    assert any("no origin" in w for w in data["warnings"])
    las = laspy.read(paths["las"])
    assert las.header.parse_crs() is None
    assert np.allclose(np.column_stack([las.x, las.y, las.z])[: len(rec.wires[0].points_enu)],
                       rec.wires[0].points_enu, atol=0.001)
    assert json.loads(paths["geojson"].read_text())["features"] == []
    from process.report import write_report

    page = write_report(tmp_path, local, data, opts=OutputOptions(dense_surface=False)).read_text()
    assert "The log has no origin: local enu metres only" in page

"""What ``wirescan process`` writes besides the report.

- ``reconstruction.json``: the contract (``shared/contracts/reconstruction.md``),
  plus per wire its catenary's uncertainty, its plausibility, its lowest point
  on Earth and its clearance; wires found implausible go to ``doubtful_wires``
  (same fields, with the reasons) instead of ``wires``; ``georeferencing``
  says which heights and datum every output carries.
- ``wires.geojson`` (RFC 7946: WGS84 lon/lat, heights above the ellipsoid when
  the geoid grid is installed; otherwise mean sea level, said in a ``crs``
  member and in every feature) and ``doubtful_wires.geojson``.
- ``wires.las``: LAS 1.4 (laspy), the output CRS (``--crs``, default UTM) with
  the chosen heights in a WKT VLR; class 14 (wire - conductor) for each wire,
  doubtful wires as class 1 with the *withheld* flag; point source = wire id.
  Class 13 (shield wire) for the wires the line's geometry tells apart as shield
  wires, 15 (tower) for the points of each support found standing under the wires'
  ends (point source = 1000 + support index); ``supports.py`` says when neither
  is assigned (``line.notes`` in reconstruction.json).
- ``wires.kml`` (Google Earth; see ``kml.py``), ``wires.ply`` (enu metres,
  ASCII), ``colmap/`` (the SfM model as a COLMAP model folder, enu metres),
  ``clearance.geojson`` (every wire metre with its clearance).
"""

from __future__ import annotations

import json
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from capture.rotations import matrix_to_quat, rotation_angle_deg

from .clearance import Surface, WireClearance, read_ground_las, read_surface_dsm, wire_clearance
from .georef import Georef, Heights
from .plausibility import Plausibility, check_wire
from .reconstruct import Reconstruction
from .supports import LineModel, line_model
from .wire_fit import height_above_ground

LAS_CLASS_UNCLASSIFIED = 1
LAS_CLASS_SHIELD_WIRE = 13  # where supports.py tells them apart
LAS_CLASS_WIRE_CONDUCTOR = 14
LAS_CLASS_TOWER = 15  # the points of the supports supports.py finds standing
TOWER_SOURCE_ID = 1000  # LAS point source id of support k: 1000 + k (wires: their id)


@dataclass(frozen=True)
class OutputOptions:
    crs: str | None = None  # horizontal output CRS (pyproj input); None: the UTM zone
    heights: Heights = Heights.MSL  # which heights the LAS carries
    clearance_min_m: float | None = None  # flag every stretch below it
    ground_las: Path | None = None  # a surface of the user's (LAS/LAZ with a CRS)
    surface_dsm: Path | None = None  # a DSM of the user's (GeoTIFF with a CRS, rasterio)
    report_assets: bool = False  # images in OUT/report-assets/ instead of embedded
    mcap: Path | None = None  # write the result as a foxglove.SceneUpdate here
    # a dense surface under the wires by stereo on neighbouring photos (dense_surface.py;
    # drone-3wire: clearance error p95 0.09 m against 0.11 m from the SfM points, ~25 s)
    dense_surface: bool = True


@dataclass
class Assessment:
    """What the outputs add to a reconstruction: where it is, whether each wire is
    plausible, how far it is from what lies under it."""

    georef: Georef | None
    checks: list[Plausibility]
    clearance: list[list[WireClearance]]  # per wire, per surface
    surfaces: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)  # the run's and the assessment's
    dense: dict | None = None  # how the dense surface was built (pairs, points)
    line: LineModel | None = None  # spans, shield wires, supports (supports.py)

    def plausible(self, i: int) -> bool:
        return self.checks[i].ok


def dedupe(warnings: list[str]) -> list[str]:
    """Each warning once, in first-seen order, with how often it came."""
    counts = Counter(warnings)
    seen: list[str] = []
    for w in warnings:
        if w not in seen:
            seen.append(w)
    return [w if counts[w] == 1 else f"{w} ({counts[w]} times)" for w in seen]


def check_output_options(opts: OutputOptions) -> None:
    """The options' mistakes, found before the long run (one line each)."""
    from .clearance import SurfaceError
    from .georef import Georef

    Georef(0.0, 0.0, 0.0, opts.crs, opts.heights)  # a CRS pyproj knows; a geoid if needed
    if opts.ground_las is not None and not Path(opts.ground_las).is_file():
        raise SurfaceError(f"--ground {opts.ground_las}: no such file")
    if opts.surface_dsm is not None and not Path(opts.surface_dsm).is_file():
        raise SurfaceError(f"--surface {opts.surface_dsm}: no such file")
    if opts.clearance_min_m is not None and not opts.clearance_min_m > 0:
        raise SurfaceError(f"--clearance-min {opts.clearance_min_m:g}: give a positive "
                           f"distance in metres")


def assess(rec: Reconstruction, opts: OutputOptions = OutputOptions()) -> Assessment:
    georef = Georef.of(rec.origin, opts.crs, opts.heights)
    warnings = list(rec.warnings)
    if georef is None:
        warnings.append("the log has no origin: the outputs are in local enu metres only "
                        "(no GeoJSON, KML or CRS in the LAS)")
    elif georef.geoid is None:
        warnings.append("no geoid grid is installed: heights are above mean sea level as "
                        "recorded, ellipsoidal heights are not given (apt-get install "
                        "proj-data)")
    checks = [check_wire(w) for w in rec.wires]
    dense_points = np.zeros((0, 3))
    surfaces: list[Surface] = []
    if rec.sfm_points is not None and len(rec.sfm_points):
        sfm = np.asarray(rec.sfm_points, float)
        surfaces.append(Surface("SfM points", sfm, photos=np.full(len(sfm), 2)))
    dense_info = None
    if opts.dense_surface and rec.problem is not None and rec.wires:
        import cv2

        from .dense_surface import dense_surface

        try:
            ds = dense_surface(rec)
        except (cv2.error, ValueError) as exc:
            warnings.append(f"the dense surface under the wires could not be built ({exc}); "
                            f"clearance is to the SfM points only")
        else:
            dense_info = {"pairs_used": ds.pairs_used, "pairs_skipped": ds.pairs_skipped,
                          "pairs": [list(p) for p in ds.pairs],
                          "points": len(ds.points_enu)}
            dense_points = ds.points_enu
            if len(ds.points_enu):
                surfaces.append(Surface("dense stereo", ds.points_enu, photos=ds.photos,
                                        sigma_m=ds.sigma_m, behind_enu_m=ds.behind_enu_m))
            else:
                warnings.append("stereo on neighbouring photos gave no surface under the "
                                "wires; clearance is to the SfM points only")
    if opts.ground_las is not None:
        s = read_ground_las(opts.ground_las, georef)
        surfaces.append(s)
        if s.note:
            warnings.append(s.note)
    if opts.surface_dsm is not None:
        near = np.vstack([w.points_enu for w in rec.wires]) if rec.wires else None
        s = read_surface_dsm(opts.surface_dsm, georef, near)
        surfaces.append(s)
        if s.note:
            warnings.append(s.note)
    line = _line_model(rec, checks, dense_points)
    for i, c in enumerate(checks):
        if not c.ok:
            warnings.append(f"wire {i} is implausible and kept apart from the wires: "
                            + "; ".join(c.reasons))
    clearance = [[wire_clearance(i, w, s, opts.clearance_min_m) for s in surfaces]
                 for i, w in enumerate(rec.wires)]
    for i, per in enumerate(clearance):
        for wc in per:
            for v in wc.violations:
                warnings.append(
                    f"wire {i}: {v['length_m']:.0f} m {'below' if v['certain'] else 'possibly below'} "
                    f"the {v['threshold_m']:g} m clearance to the {wc.surface} (lowest "
                    f"{v['min_vertical_m']:.2f} ± {v['sigma_m']:.2f} m)")
    return Assessment(georef, checks, clearance, [s.name for s in surfaces], dedupe(warnings),
                      dense_info, line)


def _line_model(rec: Reconstruction, checks: list[Plausibility], dense_points: np.ndarray
                ) -> LineModel:
    """Shield wires, supports and the span-vs-supports check (supports.py) over the
    plausible wires; a wire inconsistent with the supports joins the implausible ones
    (its reasons added). Indices in the result: into ``rec.wires``."""
    good = [i for i, c in enumerate(checks) if c.ok]
    sfm = np.zeros((0, 3)) if rec.sfm_points is None else np.asarray(rec.sfm_points, float)
    pts = np.vstack([sfm, np.asarray(dense_points, float).reshape(-1, 3)])
    sig = np.array([checks[i].uncertainty.lowest_m if checks[i].uncertainty is not None
                    and np.isfinite(checks[i].uncertainty.lowest_m) else 0.1 for i in good])
    m = line_model([rec.wires[i] for i in good], pts, sig)
    back = dict(enumerate(good))
    for k, reasons in m.inconsistent.items():
        checks[back[k]].ok = False
        checks[back[k]].reasons += reasons
    for c in checks:
        c.supports_checked = bool(m.supports)
    for s in m.supports:
        s.wire_ends = [(back[i], e) for i, e in s.wire_ends]
    return LineModel([[back[i] for i in sp] for sp in m.spans],
                     sorted(back[i] for i in m.shield_wires), m.supports,
                     {back[k]: v for k, v in m.inconsistent.items()}, m.notes)


def _r(v: Any, nd: int = 4) -> Any:
    if v is None:
        return None
    return np.round(np.asarray(v, float), nd).tolist()


def _planes_sigma(rec: Reconstruction):
    """The planes' azimuth and offset sigmas (process/plane_uncertainty.py), for the fast
    solver's solution; None otherwise or where they are not determined."""
    from .plane_uncertainty import plane_sigma

    if rec.problem is None or rec.solution is None or rec.config.solver != "fast":
        return None
    try:  # a sigma that cannot be formed must not cost the outputs of a good solve
        return plane_sigma(rec.problem, rec.solution, rec.config.fast,
                           rec.metrics.get("eps_P_initial_px"))
    except (np.linalg.LinAlgError, ValueError, FloatingPointError):
        return None


def _across_json(rec: Reconstruction, i: int, planes) -> dict[str, Any]:
    """The uncertainty's across-line fields of wire ``i`` (added to the catenary's)."""
    w = rec.wires[i]
    plane = rec.problem.tracks[w.track].plane
    pts = w.points_enu

    def across(at) -> float | None:  # None: this plane's offset is not determined
        v = planes.across_m(plane, w.normal, at)
        return round(v, 4) if np.isfinite(v) else None

    return {
        "azimuth_sigma_deg": (round(float(np.degrees(planes.azimuth_rad)), 5)
                              if np.isfinite(planes.azimuth_rad) else None),
        "plane_offset_sigma_m": across(None),
        "across_sigma_m": across(pts[len(pts) // 2]),
        "across_sigma_ends_m": [across(pts[0]), across(pts[-1])],
        "across_method": "1-sigma horizontally across the wire's plane (a surveyor's "
                         "across-line error): the planes' common azimuth and this plane's "
                         "offset, from the planes stage's Jacobian at the solution with the "
                         "cameras held, the azimuth's sigma the largest of that, a "
                         "delete-one-wire jackknife and the same Jacobian with the cameras "
                         "free (priors, SfM points), with the step still left to the "
                         "minimum; at the wire's middle point and its two ends. Not in it: "
                         "the cameras' common error (georeferencing)"}


def _wire_json(rec: Reconstruction, a: Assessment, i: int, planes=None) -> dict[str, Any]:
    w = rec.wires[i]
    chk = a.checks[i]
    cat = None
    if w.catenary is not None:
        s, e = w.span_ends_enu
        unc = chk.uncertainty
        cat = {"a_m": round(w.catenary.a_m, 3), "vertex_enu_m": _r(w.vertex_enu),
               "span_start_enu_m": _r(s), "span_end_enu_m": _r(e),
               "sag_m": round(float(w.sag_m), 4), "rms_m": round(float(w.rms_m), 4),
               "s0_m": round(w.catenary.s0_m, 4), "z0_m": round(w.catenary.z0_m, 4),
               "sag_sigma_m": None if unc is None or not np.isfinite(unc.sag_m)
               else round(unc.sag_m, 4)}
    low = w.points_enu[int(np.argmin(w.points_enu[:, 2]))]
    lowest: dict[str, Any] = {"enu_m": _r(low, 3)}
    if a.georef is not None:
        g = a.georef.geodetic(low)
        lowest.update({"lat_deg": round(float(g.lat_deg[0]), 8),
                       "lon_deg": round(float(g.lon_deg[0]), 8),
                       "height_msl_m": round(float(g.height_msl_m[0]), 3),
                       "height_ellipsoidal_m": None if g.height_ellipsoidal_m is None
                       else round(float(g.height_ellipsoidal_m[0]), 3)})
    hag = height_above_ground(low[None], rec.sfm_points)
    lowest["above_ground_m"] = None if hag is None else round(hag, 3)
    lowest["above_ground_method"] = ("10th percentile of the SfM points within 15 m "
                                     "horizontally taken as the ground")
    return {"id": i, "plane": {"normal_enu": _r(w.normal, 6), "offset_m": round(w.offset_m, 4)},
            "points_enu_m": _r(w.points_enu, 3), "catenary": cat,
            "support_images": w.support,
            "residual_px": round(w.residual_px, 3) if np.isfinite(w.residual_px) else None,
            "plane_index": rec.problem.tracks[w.track].plane if rec.problem else None,
            "inlier_points": w.inliers, "outlier_points": w.outliers,
            "uncertainty": None if chk.uncertainty is None else dict(
                chk.uncertainty.to_json(),
                **({} if planes is None else _across_json(rec, i, planes))),
            "plausibility": chk.to_json(), "lowest_point": lowest,
            "kind": _kind(a, i),
            "clearance": [wc.to_json() for wc in a.clearance[i]]}


def reconstruction_json(rec: Reconstruction, opts: OutputOptions = OutputOptions(),
                        assessment: Assessment | None = None) -> dict[str, Any]:
    a = assessment or assess(rec, opts)
    o = rec.origin
    planes = _planes_sigma(rec)
    wires = [_wire_json(rec, a, i, planes) for i in range(len(rec.wires))]
    cams = []
    st = rec.solution.state
    for i, seq in enumerate(rec.problem.seqs):
        R, c = st.R[i], st.c[i]
        prior = rec.priors.get(seq)
        cams.append({"seq": seq, "position_enu_m": _r(c), "q_enu_camera_xyzw": _r(
            matrix_to_quat(R), 8),
            "prior_shift_m": None if prior is None else round(float(np.linalg.norm(
                c - prior.position_enu_m)), 4),
            "prior_rot_deg": None if prior is None else round(float(rotation_angle_deg(
                R, prior.R_enu_camera)), 4)})
    used = sorted({s for w in rec.wires for s in w.support})
    return {"format": "wirescan-reconstruction", "version": "1",
            "source": {"log": Path(rec.log_path).name, "images_used": len(used),
                       "images_total": rec.photos_total},
            "origin": None if o is None else {"lat_deg": o.lat_deg, "lon_deg": o.lon_deg,
                                              "alt_m": o.alt_m},
            "frame": "enu",
            "wires": [w for w, c in zip(wires, a.checks) if c.ok],
            "doubtful_wires": [w for w, c in zip(wires, a.checks) if not c.ok],
            "cameras": cams, "metrics": _clean(rec.metrics), "warnings": a.warnings,
            "georeferencing": None if a.georef is None else a.georef.to_json(),
            "line": None if a.line is None else a.line.to_json(),
            "clearance": {"surfaces": a.surfaces, "threshold_m": opts.clearance_min_m,
                          "dense_surface": a.dense,
                          "method": "per wire metre: height over the highest surface point "
                                    "within 2 m horizontally and under the wire; shortest: "
                                    "3D distance to the nearest such point"}}


def _kind(a: Assessment, i: int) -> str:
    """"shield" where the line's geometry tells it (supports.py), else "conductor"
    (LAS class 14: every wire not told apart as a shield wire)."""
    return "shield" if a.line is not None and i in a.line.shield_wires else "conductor"


def _clean(v: Any) -> Any:
    if isinstance(v, dict):
        return {k: _clean(x) for k, x in v.items()}
    if isinstance(v, (float, np.floating)):
        return round(float(v), 4)
    return v


def geojson(rec: Reconstruction, a: Assessment, plausible: bool = True) -> dict[str, Any]:
    """RFC 7946 LineString Z per wire (lon, lat, height; which height: see properties)."""
    g = a.georef
    feats = []
    if g is not None:
        z_text = ("height above the WGS84 ellipsoid (RFC 7946)" if g.geoid is not None else
                  "height above mean sea level (EGM96), NOT the ellipsoidal height RFC 7946 "
                  "expects: no geoid grid was installed")
        for i, w in enumerate(rec.wires):
            if a.checks[i].ok != plausible:
                continue
            p = g.geodetic(w.points_enu)
            z = p.height_ellipsoidal_m if p.height_ellipsoidal_m is not None else p.height_msl_m
            coords = [[round(float(lo), 8), round(float(la), 8), round(float(h), 3)]
                      for lo, la, h in zip(p.lon_deg, p.lat_deg, z)]
            unc = a.checks[i].uncertainty
            props = {"id": i, "plausible": a.checks[i].ok, "reasons": a.checks[i].reasons,
                     "sag_m": None if w.sag_m is None else round(w.sag_m, 3),
                     "sag_sigma_m": None if unc is None or not np.isfinite(unc.sag_m)
                     else round(unc.sag_m, 3),
                     "catenary_a_m": None if w.catenary is None else round(w.catenary.a_m, 2),
                     "lowest_height_msl_m": round(float(np.min(p.height_msl_m)), 3),
                     "lowest_height_ellipsoidal_m": None if p.height_ellipsoidal_m is None
                     else round(float(np.min(p.height_ellipsoidal_m)), 3),
                     "z": z_text, "vertical_datum": g.height_text(),
                     "support_images": w.support}
            feats.append({"type": "Feature", "properties": props,
                          "geometry": {"type": "LineString", "coordinates": coords}})
    out: dict[str, Any] = {"type": "FeatureCollection", "features": feats}
    if g is not None:
        out["wirescan_georeferencing"] = g.to_json()
        if g.geoid is None:  # GDAL honours this (GeoJSON 2008) member: Z is EGM96 height
            out["crs"] = {"type": "name", "properties": {
                "name": "urn:ogc:def:crs,crs:EPSG::4326,crs:EPSG::5773"}}
    return out


def clearance_geojson(rec: Reconstruction, a: Assessment) -> dict[str, Any]:
    """One Point Z per wire metre (WGS84, as wires.geojson) with its clearance."""
    g = a.georef
    feats = []
    for i, per in enumerate(a.clearance):
        for wc in per:
            if g is None or not len(wc.points_enu):
                continue
            p = g.geodetic(wc.points_enu)
            z = p.height_ellipsoidal_m if p.height_ellipsoidal_m is not None else p.height_msl_m
            for k in range(len(wc.points_enu)):
                v, sh, sg = wc.vertical_m[k], wc.shortest_m[k], wc.sigma_m[k]
                feats.append({"type": "Feature", "geometry": {"type": "Point", "coordinates": [
                    round(float(p.lon_deg[k]), 8), round(float(p.lat_deg[k]), 8),
                    round(float(z[k]), 3)]},
                    "properties": {"wire": i, "plausible": a.checks[i].ok,
                                   "surface": wc.surface, "s_m": round(float(wc.s_m[k]), 2),
                                   "vertical_m": None if not np.isfinite(v) else round(float(v), 3),
                                   "shortest_m": None if not np.isfinite(sh) else round(float(sh), 3),
                                   "sigma_m": None if not np.isfinite(sg) else round(float(sg), 3)}})
    out: dict[str, Any] = {"type": "FeatureCollection", "features": feats}
    if g is not None:
        out["wirescan_georeferencing"] = g.to_json()
        if g.geoid is None:
            out["crs"] = {"type": "name", "properties": {
                "name": "urn:ogc:def:crs,crs:EPSG::4326,crs:EPSG::5773"}}
    return out


def write_ply(path: Path, rec: Reconstruction) -> None:
    rows = [(p, i) for i, w in enumerate(rec.wires) for p in w.points_enu]
    with open(path, "w") as f:
        f.write("ply\nformat ascii 1.0\ncomment wirescan wires, enu metres\n"
                f"element vertex {len(rows)}\nproperty double x\nproperty double y\n"
                "property double z\nproperty int wire\nend_header\n")
        f.writelines(f"{p[0]:.4f} {p[1]:.4f} {p[2]:.4f} {i}\n" for p, i in rows)


def write_las(path: Path, rec: Reconstruction, a: Assessment) -> None:
    """LAS 1.4, point format 6, in the output CRS with the chosen heights (WKT VLR);
    without an origin, local ``enu`` metres and no CRS."""
    import laspy

    pts = [(p, i) for i, w in enumerate(rec.wires) for p in w.points_enu]
    for k, sup in enumerate(a.line.supports if a.line else []):
        pts += [(p, TOWER_SOURCE_ID + k) for p in sup.points_enu]
    enu = np.array([p for p, _ in pts], float).reshape(-1, 3)
    ids = np.array([i for _, i in pts], int)
    header = laspy.LasHeader(point_format=6, version="1.4")
    header.system_identifier = "wirescan"
    header.generating_software = "wirescan process"
    if a.georef is not None:
        xyz = a.georef.projected(enu)
        header.add_crs(a.georef.output_crs())
        geographic = a.georef.crs_horizontal.is_geographic
    else:
        xyz, geographic = enu, False
    xy_scale = 1e-8 if geographic else 1e-3  # 1e-8 deg = 1 mm
    header.scales = np.array([xy_scale, xy_scale, 1e-3])
    header.offsets = np.floor(xyz.min(axis=0)) if len(xyz) else np.zeros(3)
    las = laspy.LasData(header)
    las.x, las.y, las.z = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    tower = ids >= TOWER_SOURCE_ID
    ok = np.array([True if i >= TOWER_SOURCE_ID else a.checks[i].ok for i in ids], bool)
    shield = np.isin(ids, a.line.shield_wires if a.line else [])
    cls = np.where(tower, LAS_CLASS_TOWER, np.where(
        ok, np.where(shield, LAS_CLASS_SHIELD_WIRE, LAS_CLASS_WIRE_CONDUCTOR),
        LAS_CLASS_UNCLASSIFIED))
    las.classification = cls.astype(np.uint8)
    las.withheld = ~ok
    las.point_source_id = ids.astype(np.uint16)
    las.write(str(path))


def write_colmap(folder: Path, rec: Reconstruction) -> None:
    """The refined cameras and the SfM points as a COLMAP model (binary and text), in
    ``enu`` metres; image names as in ``work/sfm/images``."""
    import pycolmap

    from .sfm import _camera, image_name

    folder.mkdir(parents=True, exist_ok=True)
    model, params = _camera(rec.camera.to_calibration())
    r = pycolmap.Reconstruction()
    r.add_camera_with_trivial_rig(pycolmap.Camera(
        model=model, width=rec.camera.width, height=rec.camera.height,
        params=[float(v) for v in params.split(",")], camera_id=1))
    st = rec.solution.state
    for i, seq in enumerate(rec.problem.seqs):
        R_cw = st.R[i].T
        cam_from_world = pycolmap.Rigid3d(pycolmap.Rotation3d(R_cw), -R_cw @ st.c[i])
        r.add_image_with_trivial_frame(pycolmap.Image(name=image_name(seq), camera_id=1,
                                                      image_id=i + 1), cam_from_world)
    for p in (rec.sfm_points if rec.sfm_points is not None else np.zeros((0, 3))):
        r.add_point3D(np.asarray(p, float), pycolmap.Track(),
                      np.array([128, 128, 128], np.uint8))
    r.write(str(folder))
    r.write_text(str(folder))
    (folder / "README.txt").write_text(
        "COLMAP model written by wirescan process: the refined cameras and the SfM points in "
        "the flight log's enu frame (metres, east-north-up at the origin in "
        "reconstruction.json). Points carry no tracks. Image names: work/sfm/images.\n")


def write_outputs(out: Path, rec: Reconstruction, opts: OutputOptions = OutputOptions(),
                  assessment: Assessment | None = None, data: dict | None = None
                  ) -> dict[str, Path]:
    """Every output file of ``rec``; ``data``: its reconstruction_json when the caller
    made it already (with the same assessment), not made again (the planes' sigmas)."""
    from .kml import write_kml

    a = assessment or assess(rec, opts)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"reconstruction": out / "reconstruction.json", "geojson": out / "wires.geojson",
             "doubtful_geojson": out / "doubtful_wires.geojson", "las": out / "wires.las",
             "ply": out / "wires.ply", "kml": out / "wires.kml", "colmap": out / "colmap",
             "clearance": out / "clearance.geojson"}
    if data is None:
        data = reconstruction_json(rec, opts, a)
    paths["reconstruction"].write_text(json.dumps(data, indent=1))
    paths["geojson"].write_text(json.dumps(geojson(rec, a, True)))
    paths["doubtful_geojson"].write_text(json.dumps(geojson(rec, a, False)))
    paths["clearance"].write_text(json.dumps(clearance_geojson(rec, a)))
    write_las(paths["las"], rec, a)
    write_ply(paths["ply"], rec)
    if a.georef is not None:
        write_kml(paths["kml"], rec, a)
    else:
        paths.pop("kml")
    write_colmap(paths["colmap"], rec)
    if opts.mcap is not None:
        from .result_mcap import write_result_mcap

        paths["mcap"] = write_result_mcap(opts.mcap, rec, a)
    return paths

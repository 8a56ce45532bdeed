"""What ``wirescan process`` writes: reconstruction.json (the contract), GeoJSON, LAS, PLY."""

from __future__ import annotations

import datetime as _dt
import json
import struct
from pathlib import Path
from typing import Any

import numpy as np

from capture.geo import EnuFrame
from capture.rotations import matrix_to_quat, rotation_angle_deg

from .reconstruct import Reconstruction

LAS_CLASS_WIRE_CONDUCTOR = 14


def _r(v: Any, nd: int = 4) -> Any:
    if v is None:
        return None
    return np.round(np.asarray(v, float), nd).tolist()


def reconstruction_json(rec: Reconstruction) -> dict[str, Any]:
    o = rec.origin
    wires = []
    for i, w in enumerate(rec.wires):
        cat = None
        if w.catenary is not None:
            a, b = w.span_ends_enu
            cat = {"a_m": round(w.catenary.a_m, 3), "vertex_enu_m": _r(w.vertex_enu),
                   "span_start_enu_m": _r(a), "span_end_enu_m": _r(b),
                   "sag_m": round(float(w.sag_m), 4), "rms_m": round(float(w.rms_m), 4),
                   "s0_m": round(w.catenary.s0_m, 4), "z0_m": round(w.catenary.z0_m, 4)}
        wires.append({"id": i, "plane": {"normal_enu": _r(w.normal, 6),
                                         "offset_m": round(w.offset_m, 4)},
                      "points_enu_m": _r(w.points_enu, 3), "catenary": cat,
                      "support_images": w.support,
                      "residual_px": round(w.residual_px, 3) if np.isfinite(w.residual_px)
                      else None,
                      "plane_index": rec.problem.tracks[w.track].plane,
                      "inlier_points": w.inliers, "outlier_points": w.outliers})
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
            "frame": "enu", "wires": wires, "cameras": cams,
            "metrics": _clean(rec.metrics), "warnings": rec.warnings}


def _clean(v: Any) -> Any:
    if isinstance(v, dict):
        return {k: _clean(x) for k, x in v.items()}
    if isinstance(v, (float, np.floating)):
        return round(float(v), 4)
    return v


def geojson(rec: Reconstruction) -> dict[str, Any]:
    """WGS84 LineStringZ per wire (altitude as in the log's origin, metres)."""
    o = rec.origin
    frame = EnuFrame(o.lat_deg, o.lon_deg, o.alt_m) if o is not None else None
    feats = []
    for i, w in enumerate(rec.wires):
        if frame is None:
            break
        coords = []
        for p in w.points_enu:
            lat, lon, alt = frame.to_geodetic(p)
            coords.append([round(lon, 8), round(lat, 8), round(alt, 3)])
        props = {"id": i, "sag_m": None if w.sag_m is None else round(w.sag_m, 3),
                 "catenary_a_m": None if w.catenary is None else round(w.catenary.a_m, 2),
                 "lowest_alt_m": round(float(np.min(w.points_enu[:, 2]) + o.alt_m), 3),
                 "support_images": w.support}
        feats.append({"type": "Feature", "properties": props,
                      "geometry": {"type": "LineString", "coordinates": coords}})
    return {"type": "FeatureCollection", "features": feats}


def write_ply(path: Path, rec: Reconstruction) -> None:
    rows = [(p, i) for i, w in enumerate(rec.wires) for p in w.points_enu]
    with open(path, "w") as f:
        f.write("ply\nformat ascii 1.0\ncomment wirescan wires, enu metres\n"
                f"element vertex {len(rows)}\nproperty double x\nproperty double y\n"
                "property double z\nproperty int wire\nend_header\n")
        for p, i in rows:
            f.write(f"{p[0]:.4f} {p[1]:.4f} {p[2]:.4f} {i}\n")


def write_las(path: Path, rec: Reconstruction) -> None:
    """LAS 1.2, point format 0, class 14 (wire conductor), point source = wire id.
    Coordinates are the log's local ``enu`` metres (no projected CRS is attached)."""
    pts = [(p, i) for i, w in enumerate(rec.wires) for p in w.points_enu]
    xyz = np.array([p for p, _ in pts]).reshape(-1, 3)
    scale = 0.001
    offset = np.floor(xyz.min(axis=0)) if len(xyz) else np.zeros(3)
    today = _dt.date.today()
    lo = xyz.min(axis=0) if len(xyz) else np.zeros(3)
    hi = xyz.max(axis=0) if len(xyz) else np.zeros(3)
    header = struct.pack(
        "<4sHHLHH8sBB32s32sHHHLLBHL5L3d3d6d", b"LASF", 0, 0, 0, 0, 0, b"\0" * 8, 1, 2,
        b"wirescan".ljust(32, b"\0"), b"wirescan process".ljust(32, b"\0"),
        today.timetuple().tm_yday, today.year, 227, 227, 0, 0, 20, len(pts),
        len(pts), 0, 0, 0, 0, scale, scale, scale, *offset,
        hi[0], lo[0], hi[1], lo[1], hi[2], lo[2])
    assert len(header) == 227
    with open(path, "wb") as f:
        f.write(header)
        for (p, i) in pts:
            q = np.round((np.asarray(p) - offset) / scale).astype(np.int64)
            f.write(struct.pack("<lllHBBbBH", int(q[0]), int(q[1]), int(q[2]), 0, 0b00001001,
                                LAS_CLASS_WIRE_CONDUCTOR, 0, 0, i))


def write_outputs(out: Path, rec: Reconstruction) -> dict[str, Path]:
    out.mkdir(parents=True, exist_ok=True)
    paths = {"reconstruction": out / "reconstruction.json", "geojson": out / "wires.geojson",
             "las": out / "wires.las", "ply": out / "wires.ply"}
    paths["reconstruction"].write_text(json.dumps(reconstruction_json(rec), indent=1))
    paths["geojson"].write_text(json.dumps(geojson(rec)))
    write_las(paths["las"], rec)
    write_ply(paths["ply"], rec)
    return paths

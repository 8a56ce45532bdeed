"""``--mcap OUT/result.mcap``: the result for Foxglove, in the flight log's ``enu`` frame.

One ``foxglove.SceneUpdate`` on ``/result/scene`` (stamped at the first
photo, lifetime 0 = shown for the whole flight when opened with the log):

- ``wire/<i>``: each wire as a line strip (implausible ones grey, thinner,
  in their own ``doubtful_wire/<i>`` entities);
- ``camera/<seq>``: each refined camera as a frustum (line list, 2 m deep);
- ``sfm_points``: the SfM points as small cubes (at most ``MAX_CUBES``);
- ``clearance/<i>/<k>``: each clearance violation as a red line strip.

A ``wirescan-result`` metadata record names the frame, its origin and the heights.

The SfM points also go whole as a ``foxglove.PointCloud`` on
``/result/sfm_points``.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from capture.flightlog import FlightLog

MAX_CUBES = 20_000  # a scene update of ~20 k cubes stays under 2 MB
FRUSTUM_DEPTH_M = 2.0
PALETTE = [(0.90, 0.10, 0.29), (0.24, 0.71, 0.29), (0.26, 0.39, 0.85), (0.96, 0.51, 0.19),
           (0.57, 0.12, 0.71), (0.26, 0.83, 0.96)]


def _stamp(ns: int):
    from google.protobuf.timestamp_pb2 import Timestamp

    t = Timestamp()
    t.FromNanoseconds(int(ns))
    return t


def _color(rgb: tuple[float, float, float], a: float = 1.0):
    from foxglove_schemas_protobuf.Color_pb2 import Color

    return Color(r=rgb[0], g=rgb[1], b=rgb[2], a=a)


def _points(xyz: np.ndarray):
    from foxglove_schemas_protobuf.Point3_pb2 import Point3

    return [Point3(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in xyz]


def _line(kind: str, xyz: np.ndarray, rgb, thickness: float, a: float = 1.0):
    from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
    from foxglove_schemas_protobuf.Pose_pb2 import Pose
    from foxglove_schemas_protobuf.Quaternion_pb2 import Quaternion

    return LinePrimitive(type=getattr(LinePrimitive.Type, kind),
                         pose=Pose(orientation=Quaternion(w=1.0)), thickness=thickness,
                         scale_invariant=True, points=_points(xyz), color=_color(rgb, a))


def frustum_enu(R_enu_camera: np.ndarray, c_enu: np.ndarray, K: np.ndarray, w: int, h: int,
                depth_m: float = FRUSTUM_DEPTH_M) -> np.ndarray:
    """(16, 3): the 8 segments (apex to the 4 image corners, the image rectangle) of a
    camera's view pyramid at ``depth_m``, as a LINE_LIST."""
    corners_px = np.array([[0, 0], [w, 0], [w, h], [0, h]], float)
    rays = np.column_stack([(corners_px - K[:2, 2]) / np.diag(K)[:2], np.ones(4)])
    far = c_enu + depth_m * rays @ R_enu_camera.T
    seg = [c_enu, far[0], c_enu, far[1], c_enu, far[2], c_enu, far[3],
           far[0], far[1], far[1], far[2], far[2], far[3], far[3], far[0]]
    return np.array(seg)


def scene_update(rec, a, stamp_ns: int):
    from foxglove_schemas_protobuf.CubePrimitive_pb2 import CubePrimitive
    from foxglove_schemas_protobuf.KeyValuePair_pb2 import KeyValuePair
    from foxglove_schemas_protobuf.Pose_pb2 import Pose
    from foxglove_schemas_protobuf.Quaternion_pb2 import Quaternion
    from foxglove_schemas_protobuf.SceneEntity_pb2 import SceneEntity
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
    from foxglove_schemas_protobuf.Vector3_pb2 import Vector3

    ts = _stamp(stamp_ns)
    ents = []

    def entity(id_: str, meta: dict[str, str], **prims) -> SceneEntity:
        return SceneEntity(timestamp=ts, frame_id="enu", id=id_, frame_locked=True,
                           metadata=[KeyValuePair(key=k, value=v) for k, v in meta.items()],
                           **prims)

    for i, w in enumerate(rec.wires):
        ok = a.checks[i].ok
        rgb = PALETTE[i % len(PALETTE)] if ok else (0.6, 0.6, 0.6)
        meta = {"sag_m": "" if w.sag_m is None else f"{w.sag_m:.3f}",
                "plausible": str(ok).lower(), "reasons": "; ".join(a.checks[i].reasons)}
        ents.append(entity(f"{'wire' if ok else 'doubtful_wire'}/{i}", meta,
                           lines=[_line("LINE_STRIP", w.points_enu, rgb, 4.0 if ok else 2.0)]))
    st = rec.solution.state
    for k, seq in enumerate(rec.problem.seqs):
        seg = frustum_enu(st.R[k], st.c[k], rec.camera.K, rec.camera.width, rec.camera.height)
        ents.append(entity(f"camera/{seq}", {"seq": str(seq)},
                           lines=[_line("LINE_LIST", seg, (0.1, 0.1, 0.1), 1.5)]))
    pts = rec.sfm_points if rec.sfm_points is not None else np.zeros((0, 3))
    if len(pts):
        sub = pts[:: max(1, int(np.ceil(len(pts) / MAX_CUBES)))]
        size = Vector3(x=0.15, y=0.15, z=0.15)
        cubes = [CubePrimitive(pose=Pose(position=Vector3(x=float(p[0]), y=float(p[1]),
                                                          z=float(p[2])),
                                         orientation=Quaternion(w=1.0)),
                               size=size, color=_color((0.55, 0.55, 0.55), 0.8)) for p in sub]
        ents.append(entity("sfm_points", {"points": str(len(pts)), "shown": str(len(sub))},
                           cubes=cubes))
    for i, per in enumerate(a.clearance):
        for wc in per:
            for k, v in enumerate(wc.violations):
                sel = np.array([np.linalg.norm(p - v["from_enu_m"]) for p in wc.points_enu])
                j0 = int(np.argmin(sel))
                j1 = int(np.argmin([np.linalg.norm(p - v["to_enu_m"]) for p in wc.points_enu]))
                seg = wc.points_enu[min(j0, j1):max(j0, j1) + 1]
                if len(seg) < 2:
                    seg = np.vstack([seg, seg + [0, 0, -0.2]])
                ents.append(entity(f"clearance/{i}/{k}", {
                    "surface": wc.surface, "min_vertical_m": f"{v['min_vertical_m']:.2f}",
                    "threshold_m": f"{v['threshold_m']:g}"},
                    lines=[_line("LINE_STRIP", seg, (1.0, 0.0, 0.0), 8.0)]))
    return SceneUpdate(entities=ents)


def point_cloud(points_enu: np.ndarray, stamp_ns: int):
    from foxglove_schemas_protobuf.PackedElementField_pb2 import PackedElementField
    from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud
    from foxglove_schemas_protobuf.Pose_pb2 import Pose
    from foxglove_schemas_protobuf.Quaternion_pb2 import Quaternion

    f32 = PackedElementField.NumericType.FLOAT32
    fields = [PackedElementField(name=n, offset=4 * k, type=f32) for k, n in enumerate("xyz")]
    data = np.asarray(points_enu, "<f4").reshape(-1, 3).tobytes()
    return PointCloud(timestamp=_stamp(stamp_ns), frame_id="enu",
                      pose=Pose(orientation=Quaternion(w=1.0)), point_stride=12,
                      fields=fields, data=data)


def write_result_mcap(path: Path, rec, a) -> Path:
    from mcap_protobuf.writer import Writer

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    photos = FlightLog.open(rec.log_path).photos
    stamp = min((p.stamp_ns for p in photos), default=0)
    with open(path, "wb") as f:
        w = Writer(f)
        o = rec.origin
        w.add_metadata("wirescan-result", {
            "frame": "enu (east, north, up; metres)",
            "origin": "" if o is None else json.dumps({"lat_deg": o.lat_deg, "lon_deg": o.lon_deg,
                                                       "alt_m": o.alt_m}),
            "vertical_datum": "local enu only" if a.georef is None else a.georef.height_text(),
            "log": Path(rec.log_path).name})
        w.write_message("/result/scene", scene_update(rec, a, stamp), log_time=stamp,
                        publish_time=stamp)
        if rec.sfm_points is not None and len(rec.sfm_points):
            w.write_message("/result/sfm_points", point_cloud(rec.sfm_points, stamp),
                            log_time=stamp, publish_time=stamp)
        w.finish()
    return path




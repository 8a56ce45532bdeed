"""``truth.json``: the simulator's ground truth beside every simulated flight log."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from process.camera_model import CameraModel

from .scene import Scene, scene_to_dict
from .world import World

FORMAT = "wirescan-sim-truth"
VERSION = "1"


@dataclass
class PhotoTruth:
    seq: int
    stamp_ns: int
    position_enu_m: list[float]
    q_enu_camera_xyzw: list[float]
    prior_position_error_m: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    prior_rotation_error_rad: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    prior_rotation_error_deg: float = 0.0
    visible_wire_ids: list[int] = field(default_factory=list)


def visible_runs(points: np.ndarray, visible: np.ndarray) -> list[np.ndarray]:
    """The runs of consecutive ``points`` whose ``visible`` is true (a wire leaves the frame
    and comes back: each stretch in view on its own), each of at least 2 points."""
    runs, cur = [], []
    for ok, p in zip(visible, points):
        if ok:
            cur.append(p)
        elif cur:
            runs.append(np.array(cur))
            cur = []
    if cur:
        runs.append(np.array(cur))
    return [r for r in runs if len(r) >= 2]


def in_view(camera: CameraModel, pose, points_enu_m: np.ndarray) -> np.ndarray:
    """Which points the photo shows: in front, inside the frame, and inside the field of
    view. The last matters: a distortion polynomial folds points far outside the field of
    view back into the frame (k1 = 0.003, k2 = -0.0006 put points 80 deg off the axis
    inside a 60 deg photo), and they are no more seen than any other point behind the
    photo's edge."""
    uv, front = camera.project(pose, points_enu_m)
    inside = front & camera.in_image(np.nan_to_num(uv, nan=-1e9))
    lim = _fov_box(camera)
    cam = pose.to_camera(np.asarray(points_enu_m, float))
    with np.errstate(divide="ignore", invalid="ignore"):
        x, y = cam[:, 0] / cam[:, 2], cam[:, 1] / cam[:, 2]
    return inside & (np.abs(x) <= lim[0]) & (np.abs(y) <= lim[1])


def _fov_box(camera: CameraModel) -> tuple[float, float]:
    """Half-extent of the photo in undistorted normalised coordinates (its border
    undistorted, 2% margin)."""
    w, h = camera.width, camera.height
    t = np.linspace(0, 1, 64)
    border = np.concatenate([np.column_stack([t * w, np.zeros_like(t)]),
                             np.column_stack([t * w, np.full_like(t, h)]),
                             np.column_stack([np.zeros_like(t), t * h]),
                             np.column_stack([np.full_like(t, w), t * h])])
    xy = np.abs(camera.undistort_pixels(border))
    return float(xy[:, 0].max() * 1.02), float(xy[:, 1].max() * 1.02)


def visible_wires(world: World, camera: CameraModel, pose) -> list[int]:
    """Ids of wires of which at least 20 sampled points land inside the photo."""
    ids = []
    for wire in world.wires:
        inside = in_view(camera, pose, wire.points_enu_m)
        if inside.sum() >= 20:
            ids.append(wire.id)
    return ids


def truth_dict(scene: Scene, world: World, camera: CameraModel, photos: list[PhotoTruth],
               mount: dict[str, Any]) -> dict[str, Any]:
    def r(a: np.ndarray, nd: int = 4) -> list:
        return np.round(np.asarray(a, float), nd).tolist()

    return {
        "format": FORMAT,
        "version": VERSION,
        "scene": scene_to_dict(scene),
        "origin": {"lat_deg": scene.origin[0], "lon_deg": scene.origin[1],
                   "alt_m": scene.origin[2]},
        "frame": "enu",
        "camera": {"width": camera.width, "height": camera.height, "K": r(camera.K.ravel(), 6),
                   "D": r(camera.D, 8)},
        "camera_mount": mount,
        "wires": [
            {
                "id": w.id, "span": w.span, "index": w.index, "plane": w.plane,
                "diameter_m": w.diameter_m, "kind": w.kind, "sub": w.sub,
                "plane_enu": {"normal_enu": r(w.plane_normal_enu, 9),
                              "offset_m": round(w.plane_offset_m, 4)},
                "catenary": {
                    "a_m": round(w.catenary.a_m, 4),
                    "vertex_enu_m": r(w.vertex_enu_m),
                    "span_start_enu_m": r(w.span_start_enu_m),
                    "span_end_enu_m": r(w.span_end_enu_m),
                    "sag_m": round(w.sag_m, 4),
                },
                "points_enu_m": r(w.points_enu_m),
            }
            for w in world.wires
        ],
        "pylons": [{"base_enu_m": r(p.base_enu_m), "height_m": p.height_m, "type": p.kind}
                   for p in world.pylons],
        # what stands on the ground, with its height over its base (clearance truth);
        # under_line: placed under the wires (within terrain.corridor_width_m of the axis)
        "vegetation": [{"kind": t.kind, "base_enu_m": r(t.base_enu_m),
                        "height_m": round(t.height_m, 4),
                        "crown_radius_m": round(t.crown_radius_m, 4),
                        "top_enu_m": r(t.base_enu_m + [0, 0, t.height_m]),
                        "under_line": t.under_line} for t in world.trees],
        "buildings": [{"corners_enu_m": r(b.corners_enu_m), "height_m": round(b.height_m, 4),
                       "roof_z_enu_m": round(float(b.corners_enu_m[0, 2] + b.height_m), 4),
                       "under_line": b.under_line} for b in world.buildings],
        "fences": [{"posts_enu_m": r(f.posts_enu_m), "height_m": f.height_m,
                    "under_line": f.under_line} for f in world.fences],
        "photos": [vars(p) for p in photos],
    }


def write_truth(path: Path, data: dict[str, Any]) -> None:
    path.write_text(json.dumps(data, indent=1))


def load_truth(path: str | Path) -> dict[str, Any]:
    data = json.loads(Path(path).read_text())
    if data.get("format") != FORMAT:
        raise ValueError(f"{path}: not a wirescan simulator truth file")
    return data


def reframe(data: dict[str, Any], R: np.ndarray, t: np.ndarray, origin: dict[str, float]
            ) -> dict[str, Any]:
    """The truth expressed in another ``enu`` frame (``p' = R p + t``), e.g. the one a
    capture run anchored at its first GNSS fix."""
    from capture.rotations import matrix_to_quat, quat_to_matrix

    def pts(a: Any) -> list:
        return np.round(np.asarray(a, float) @ R.T + t, 4).tolist()

    out = dict(data)
    out["origin"] = origin
    wires = []
    for w in data["wires"]:
        w = dict(w)
        w["points_enu_m"] = pts(w["points_enu_m"])
        cat = dict(w["catenary"])
        for key in ("vertex_enu_m", "span_start_enu_m", "span_end_enu_m"):
            cat[key] = pts(cat[key])
        w["catenary"] = cat
        n = R @ np.asarray(w["plane_enu"]["normal_enu"], float)
        n[2] = 0.0
        n /= np.linalg.norm(n)
        w["plane_enu"] = {"normal_enu": np.round(n, 9).tolist(),
                          "offset_m": round(float(n @ np.asarray(w["points_enu_m"][0])), 4)}
        wires.append(w)
    out["wires"] = wires
    out["pylons"] = [{**p, "base_enu_m": pts(p["base_enu_m"])} for p in data["pylons"]]
    out["vegetation"] = [{**v, "base_enu_m": pts(v["base_enu_m"]), "top_enu_m": pts(v["top_enu_m"])}
                         for v in data.get("vegetation", [])]
    out["buildings"] = [{**b, "corners_enu_m": pts(b["corners_enu_m"]),
                         "roof_z_enu_m": round(float(pts(b["corners_enu_m"])[0][2])
                                               + b["height_m"], 4)}
                        for b in data.get("buildings", [])]
    out["fences"] = [{**f, "posts_enu_m": pts(f["posts_enu_m"])} for f in data.get("fences", [])]
    photos = []
    for p in data["photos"]:
        p = dict(p)
        p["position_enu_m"] = pts(p["position_enu_m"])
        q = matrix_to_quat(R @ quat_to_matrix(p["q_enu_camera_xyzw"]))
        p["q_enu_camera_xyzw"] = np.round(q, 8).tolist()
        photos.append(p)
    out["photos"] = photos
    return out

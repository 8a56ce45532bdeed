"""A reconstruction (``reconstruction.json``) scored against the simulator's truth.

Each true wire seen in at least two photos is matched with the reconstructed
wire closest to it (median distance); per match: the median and 95th
percentile 3D distance of the reconstructed points to the true wire, the
completeness (share of the true wire seen by two photos that has a
reconstructed point within 0.5 m), the sag error (reconstructed sag against
the true catenary's sag over the same stretch, and over the whole span when
the stretch covers it) and the plane depth error (distance from the mean
camera to the plane, relative).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from capture.rotations import quat_to_matrix, rotation_angle_deg
from process.camera_model import CameraModel, Pose

from .truth import in_view

MATCH_M = 1.0  # a reconstructed wire further than this (median) from a true one is no match


@dataclass
class WireScore:
    true_id: int
    rec_id: int | None
    median_m: float | None = None
    p95_m: float | None = None
    completeness: float | None = None
    sag_true_m: float | None = None
    sag_rec_m: float | None = None
    depth_err_rel: float | None = None
    median_rel_m: float | None = None  # after removing the geo-reference's own error
    # every reconstructed point's distance to the true wire, before and after that
    distances_m: np.ndarray | None = field(default=None, repr=False)
    rel_distances_m: np.ndarray | None = field(default=None, repr=False)

    @property
    def sag_err_m(self) -> float | None:
        if self.sag_true_m is None or self.sag_rec_m is None:
            return None
        return abs(self.sag_rec_m - self.sag_true_m)


@dataclass
class Score:
    wires: list[WireScore]
    extra_wires: int  # reconstructed wires that match no true wire
    camera_err_m: float  # median, refined
    prior_err_m: float  # median, prior
    camera_rot_deg: float
    prior_rot_deg: float

    @property
    def found(self) -> int:
        return sum(w.rec_id is not None for w in self.wires)


def _true_sag(w: dict, p1: np.ndarray, p2: np.ndarray) -> float:
    c = w["catenary"]
    v = np.asarray(c["vertex_enu_m"])
    n = np.asarray(w["plane_enu"]["normal_enu"])
    along = np.array([-n[1], n[0], 0.0])
    a = c["a_m"]
    s1, s2 = (p1 - v) @ along, (p2 - v) @ along
    z = lambda s: a * (np.cosh(s / a) - 1)
    return float(0.5 * (z(s1) + z(s2)) - z(0.5 * (s1 + s2)))


class _Polyline:
    """Distances to a polyline's segments (not to its vertices: the truth is sampled every
    0.25 m, and a point between two samples is on the wire, not 0.12 m off it)."""

    def __init__(self, points: np.ndarray) -> None:
        self.p = np.asarray(points, float)
        self.tree = cKDTree(self.p)

    def distance(self, pts: np.ndarray) -> np.ndarray:
        pts = np.asarray(pts, float).reshape(-1, 3)
        _, j = self.tree.query(pts)
        best = np.full(len(pts), np.inf)
        for a, b in ((j - 1, j), (j, j + 1)):  # the two segments at the nearest vertex
            ok = (a >= 0) & (b < len(self.p))
            a, b = np.clip(a, 0, len(self.p) - 1), np.clip(b, 0, len(self.p) - 1)
            seg = self.p[b] - self.p[a]
            t = np.einsum("ij,ij->i", pts - self.p[a], seg) / np.maximum(
                np.einsum("ij,ij->i", seg, seg), 1e-12)
            foot = self.p[a] + np.clip(t, 0.0, 1.0)[:, None] * seg
            d = np.linalg.norm(pts - foot, axis=1)
            best = np.where(ok, np.minimum(best, d), best)
        return best


def _georeference_error(rec: dict, truth: dict):
    """The rigid motion that takes the reconstructed cameras onto the true ones (mean
    rotation, then centroids): what is left after it is the relative error."""
    true = {p["seq"]: p for p in truth["photos"]}
    pairs = [(c, true[c["seq"]]) for c in rec["cameras"] if c["seq"] in true]
    if len(pairs) < 2:
        return None
    M = sum(quat_to_matrix(t["q_enu_camera_xyzw"]) @ quat_to_matrix(c["q_enu_camera_xyzw"]).T
            for c, t in pairs)
    U, _, Vt = np.linalg.svd(M)
    R = U @ np.diag([1, 1, np.sign(np.linalg.det(U @ Vt))]) @ Vt
    cr = np.mean([c["position_enu_m"] for c, _ in pairs], axis=0)
    ct = np.mean([t["position_enu_m"] for _, t in pairs], axis=0)
    return lambda pts: (np.asarray(pts) - cr) @ R.T + ct


def score(rec: dict, truth: dict) -> Score:
    cam = truth["camera"]
    model = CameraModel(cam["width"], cam["height"], np.array(cam["K"]).reshape(3, 3),
                        np.array(cam["D"]))
    poses = [Pose.from_quat(p["q_enu_camera_xyzw"], p["position_enu_m"]) for p in truth["photos"]]
    centre = np.mean([p.position_enu_m for p in poses], axis=0)
    rec_centre = np.mean([c["position_enu_m"] for c in rec["cameras"]], axis=0)
    # the reconstruction is only as well placed as its geo-reference: match within that
    true_pos = {p["seq"]: np.asarray(p["position_enu_m"]) for p in truth["photos"]}
    same = [true_pos[c["seq"]] for c in rec["cameras"] if c["seq"] in true_pos]
    shift = float(np.linalg.norm(rec_centre - np.mean(same, axis=0))) if same else 0.0
    match_m = max(MATCH_M, 3.0 * shift)
    rec_pts = [np.asarray(w["points_enu_m"]).reshape(-1, 3) for w in rec["wires"]]
    trees = [cKDTree(p) for p in rec_pts]
    used: set[int] = set()
    to_true = _georeference_error(rec, truth)
    out = []
    for tw in truth["wires"]:
        tp = np.asarray(tw["points_enu_m"])
        seen = np.zeros(len(tp), int)
        for pose in poses:
            seen += in_view(model, pose, tp)
        visible = tp[seen >= 2]
        if len(visible) < 2:
            continue
        true_line = _Polyline(tw["points_enu_m"])
        best, best_med = None, np.inf
        for i, p in enumerate(rec_pts):
            med = float(np.median(true_line.distance(p)))
            if med < best_med and i not in used:  # one reconstructed wire per true wire
                best, best_med = i, med
        if best is None or best_med > match_m:
            out.append(WireScore(tw["id"], None))
            continue
        used.add(best)
        d = true_line.distance(rec_pts[best])
        comp = float(np.mean(trees[best].query(visible)[0] < 0.5))
        ws = WireScore(tw["id"], best, float(np.median(d)), float(np.percentile(d, 95)), comp)
        ws.distances_m = d
        if to_true is not None:
            ws.rel_distances_m = true_line.distance(to_true(rec_pts[best]))
            ws.median_rel_m = float(np.median(ws.rel_distances_m))
        rc = rec["wires"][best]["catenary"]
        if rc:
            p1, p2 = np.asarray(rc["span_start_enu_m"]), np.asarray(rc["span_end_enu_m"])
            ws.sag_rec_m = rc["sag_m"]
            ws.sag_true_m = _true_sag(tw, p1, p2)
        # depth: from each solution's own cameras (a geo-referencing shift cancels)
        n_t = np.asarray(tw["plane_enu"]["normal_enu"])
        n_r = np.asarray(rec["wires"][best]["plane"]["normal_enu"])
        dt = tw["plane_enu"]["offset_m"] - n_t @ centre
        dr = rec["wires"][best]["plane"]["offset_m"] - n_r @ rec_centre
        ws.depth_err_rel = abs(abs(dr) - abs(dt)) / max(abs(dt), 1e-6)
        out.append(ws)
    cams = {c["seq"]: c for c in rec["cameras"]}
    e_ref, e_pri, r_ref, r_pri = [], [], [], []
    for p in truth["photos"]:
        c = cams.get(p["seq"])
        if c is None:
            continue
        e_ref.append(np.linalg.norm(np.subtract(c["position_enu_m"], p["position_enu_m"])))
        e_pri.append(np.linalg.norm(p["prior_position_error_m"]))
        r_ref.append(rotation_angle_deg(quat_to_matrix(c["q_enu_camera_xyzw"]),
                                        quat_to_matrix(p["q_enu_camera_xyzw"])))
        r_pri.append(p["prior_rotation_error_deg"])
    med = lambda v: float(np.median(v)) if v else float("nan")
    return Score(out, len(rec_pts) - len(used), med(e_ref), med(e_pri), med(r_ref), med(r_pri))

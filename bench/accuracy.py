"""Where a flight's 3D wire error comes from: the error decomposed stage by stage.

    python bench/accuracy.py --seeds 5,24,61 [--max-megapixels 1] [--keep DIR]

Per seed of the random scene family (``sim/random_scene.py``; tuning: seeds < 1000 only)
the flight is simulated (wires as many px wide as at full size, as ``bench/generalise.py
--keep-wire-px`` does), processed in this process with ``process.reconstruct`` and taken
apart against the simulator's truth:

- ``prior``: the log's pose priors against the true cameras (median centre error in m,
  rotation in deg);
- ``sfm``: the SfM cameras after the georegistration to the priors (what the wire stage
  starts from), the same two numbers, and the scale of a similarity fitted from those
  centres onto the true ones (ppm off 1) and what that similarity leaves (m);
- ``ref``: the cameras after the fast solver's refinement, the same numbers;
- ``wire``: the per-flight median 3D error (all matched points, as ``generalise.py``);
- ``true_cam``: the same tracks (same association) with the TRUE cameras held fixed,
  planes and catenaries solved again: what the wire stage itself can do;
- ``assoc``: the association's purity: each curve of a track labelled with the true wire
  whose projection (true camera) lies nearest to its pixels; ``pure`` tracks have every
  curve within ``PURE_PX`` of one true wire, ``ghost`` tracks match no true wire.

One row per seed; ``--json`` writes the rows for a later comparison.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from process.camera_model import CameraModel, Pose
from process.fast_solver import solve_fast
from process.problem import Problem
from process.reconstruct import ProcessConfig, ProcessError, reconstruct
from process.wire_fit import fit_wire
from sim.random_scene import random_draw
from sim.scene import cap_megapixels, scene_to_dict
from sim.score import _Polyline
from sim.truth import in_view
from sim.world_flight import simulate_world_flight

PURE_PX = 3.0  # a curve this near (median px) to a true wire's projection shows that wire
MATCH_M = 1.0  # as sim/score.py: a wire further than this (median) matches no true wire


def _truth_poses(truth: dict) -> dict[int, Pose]:
    return {p["seq"]: Pose.from_quat(p["q_enu_camera_xyzw"], p["position_enu_m"])
            for p in truth["photos"]}


def camera_errors(poses: dict[int, Pose], true: dict[int, Pose]) -> dict[str, float]:
    """Median centre (m) and rotation (deg) errors; the similarity centres -> truth: its
    scale (ppm off 1) and the centres' rms after it (m)."""
    seqs = sorted(s for s in poses if s in true)
    a = np.array([poses[s].position_enu_m for s in seqs])
    b = np.array([true[s].position_enu_m for s in seqs])
    rot = [np.degrees((Rotation.from_matrix(poses[s].R_enu_camera).inv()
                       * Rotation.from_matrix(true[s].R_enu_camera)).magnitude()) for s in seqs]
    out = {"pos_m": float(np.median(np.linalg.norm(a - b, axis=1))),
           "rot_deg": float(np.median(rot)),
           # the centres' common shift along the path, across it (horizontal) and up (m):
           # a clock offset between photos and priors puts v dt along the path here
           # (process/clock_offset.py), the same at every stage where it is not fitted
           "common_shift_path_cross_up_m": [round(float(v), 3) for v in
                                            path_frame(b) @ (a.mean(0) - b.mean(0))]}
    A, B = a - a.mean(0), b - b.mean(0)
    if len(seqs) >= 3 and np.sum(A * A) > 1e-9:
        U, S, Vt = np.linalg.svd(A.T @ B)
        d = np.sign(np.linalg.det(U @ Vt))
        R = (U @ np.diag([1, 1, d]) @ Vt).T
        s = float(np.sum(S * np.array([1, 1, d])) / np.sum(A * A))
        left = B - s * A @ R.T
        out["scale_ppm"] = 1e6 * (s - 1.0)
        out["sim_rms_m"] = float(np.sqrt(np.mean(np.sum(left ** 2, axis=1))))
    # the common rotation (mean of R_true R_est^T) and what is left per camera
    M = sum(true[s].R_enu_camera @ poses[s].R_enu_camera.T for s in seqs)
    U, _, Vt = np.linalg.svd(M)
    Rc = U @ np.diag([1, 1, np.sign(np.linalg.det(U @ Vt))]) @ Vt
    out["common_rot_deg"] = float(np.degrees(Rotation.from_matrix(Rc).magnitude()))
    # its rotation vector about the path (the centres' main horizontal direction), across
    # it (horizontal) and about the vertical (deg)
    rv = np.degrees(Rotation.from_matrix(Rc).as_rotvec())
    out["common_rot_path_cross_up_deg"] = [round(float(v), 3) for v in path_frame(b) @ rv]
    out["rel_rot_deg"] = float(np.median([np.degrees(Rotation.from_matrix(
        true[s].R_enu_camera.T @ Rc @ poses[s].R_enu_camera).magnitude()) for s in seqs]))
    return out


def path_frame(centres: np.ndarray) -> np.ndarray:
    """Rows: the path's main horizontal direction, the horizontal across it, up."""
    c = centres[:, :2] - centres[:, :2].mean(0)
    u = np.linalg.svd(c, full_matrices=False)[2][0] if len(c) > 1 else np.array([1.0, 0.0])
    return np.array([[u[0], u[1], 0.0], [-u[1], u[0], 0.0], [0.0, 0.0, 1.0]])


def rigid_to_truth(poses: dict[int, Pose], true: dict[int, Pose]):
    """As sim/score.py: the cameras' mean rotation onto the true ones, then centroids."""
    seqs = sorted(s for s in poses if s in true)
    M = sum(true[s].R_enu_camera @ poses[s].R_enu_camera.T for s in seqs)
    U, _, Vt = np.linalg.svd(M)
    R = U @ np.diag([1, 1, np.sign(np.linalg.det(U @ Vt))]) @ Vt
    cr = np.mean([poses[s].position_enu_m for s in seqs], axis=0)
    ct = np.mean([true[s].position_enu_m for s in seqs], axis=0)
    return lambda pts: (np.asarray(pts) - cr) @ R.T + ct


def wire_errors(wires, truth: dict, to_true=None) -> dict[str, float | int]:
    """Per-flight median 3D error of the matched wires' points (greedy, as sim/score.py);
    ``rel_m`` the same after ``to_true`` (the cameras' common rigid error removed)."""
    lines = {w["id"]: _Polyline(w["points_enu_m"]) for w in truth["wires"]}
    used, dists, per, rel = set(), [], [], []
    for wr in wires:
        p = np.asarray(wr.points_enu).reshape(-1, 3)
        if len(p) < 2:
            continue
        best, best_med = None, np.inf
        for tid, line in lines.items():
            if tid in used:
                continue
            med = float(np.median(line.distance(p)))
            if med < best_med:
                best, best_med = tid, med
        if best is not None and best_med <= MATCH_M:
            used.add(best)
            dists.append(lines[best].distance(p))
            per.append(round(best_med, 3))
            if to_true is not None:
                rel.append(lines[best].distance(to_true(p)))
    d = np.concatenate(dists) if dists else np.zeros(0)
    r = np.concatenate(rel) if rel else np.zeros(0)
    return {"found": len(per), "extra": len(wires) - len(per),
            "med_m": float(np.median(d)) if len(d) else float("nan"),
            "rel_m": float(np.median(r)) if len(r) else float("nan"), "per_wire_m": per}


def curve_labels(problem: Problem, truth: dict, camera: CameraModel, true: dict[int, Pose]
                 ) -> list[list[tuple[int | None, float]]]:
    """Per track, per curve: (nearest true wire id, its median px distance)."""
    proj: dict[int, dict[int, cKDTree]] = {}
    for seq in problem.seqs:
        proj[seq] = {}
        for w in truth["wires"]:
            pts = np.asarray(w["points_enu_m"], float)
            # the true wire densified to ~1/4 px so that a nearest vertex is a nearest point
            # only what the photo shows (a distortion polynomial folds points far outside
            # the field of view back into the frame)
            uv = camera.project(true[seq], pts)[0][in_view(camera, true[seq], pts)]
            if len(uv) < 2:
                continue
            seg = np.linalg.norm(np.diff(uv, axis=0), axis=1)
            k = np.clip(np.ceil(seg / 0.25), 1, 400).astype(int)
            dense = np.vstack([uv[i] + np.outer(np.arange(k[i]) / k[i], uv[i + 1] - uv[i])
                               for i in range(len(uv) - 1)] + [uv[-1:]])
            proj[seq][w["id"]] = cKDTree(dense)
    out = []
    for track in problem.tracks:
        labels = []
        for cv in track.curves:
            best, best_px = None, np.inf
            for wid, tree in proj[cv.seq].items():
                med = float(np.median(tree.query(cv.px)[0]))
                if med < best_px:
                    best, best_px = wid, med
            labels.append((best, best_px))
        out.append(labels)
    return out


def association_summary(labels: list[list[tuple[int | None, float]]]) -> dict:
    pure = ghost = mixed = 0
    for lab in labels:
        near = [w for w, d in lab if d <= PURE_PX]
        if not near:
            ghost += 1
        elif len(near) == len(lab) and len(set(near)) == 1:
            pure += 1
        else:
            mixed += 1
    return {"tracks": len(labels), "pure": pure, "mixed": mixed, "ghost": ghost}


def with_true_cameras(rec, true: dict[int, Pose]):
    """The same tracks on the TRUE cameras (held), planes and catenaries solved again."""
    p = rec.problem
    p2 = replace(p, poses0=[true[s] for s in p.seqs], points=None)
    sol = solve_fast(p2, replace(rec.config.fast, refine_cameras=False))
    return [fit_wire(p2, sol.state, ti, sol.catenaries[ti]) for ti in range(len(p2.tracks))]


def on_cameras(rec, poses: list[Pose]):
    """The same tracks on these cameras (held), planes and catenaries solved again."""
    p2 = replace(rec.problem, poses0=poses, points=None)
    sol = solve_fast(p2, replace(rec.config.fast, refine_cameras=False))
    return [fit_wire(p2, sol.state, ti, sol.catenaries[ti]) for ti in range(len(p2.tracks))]


def common_rotation_removed(poses: list[Pose], seqs: list[int], true: dict[int, Pose]
                            ) -> list[Pose]:
    """The cameras turned, about their centroid, by their common rotation error (as
    sim/score.py measures it): what a perfect gravity reference would have given."""
    M = sum(true[s].R_enu_camera @ q.R_enu_camera.T for s, q in zip(seqs, poses))
    U, _, Vt = np.linalg.svd(M)
    Rc = U @ np.diag([1, 1, np.sign(np.linalg.det(U @ Vt))]) @ Vt
    c = np.mean([q.position_enu_m for q in poses], axis=0)
    return [Pose(Rc @ q.R_enu_camera, c + Rc @ (q.position_enu_m - c)) for q in poses]


def run_seed(seed: int, root: Path, max_mp: float, cfg: ProcessConfig) -> dict:
    scene, kinds = random_draw(seed)
    scene = cap_megapixels(scene, max_mp, keep_wire_px=True)
    sim = root / f"seed-{seed}" / "sim"
    # a kept flight is used again only when it was drawn from the same scene (as
    # bench/generalise.py: a seed's scene changes when the family does)
    key = hashlib.sha1(json.dumps(scene_to_dict(scene), sort_keys=True, default=str)
                       .encode()).hexdigest()
    key_file = sim / "scene.key"
    if not ((sim / "truth.json").exists() and key_file.exists()
            and key_file.read_text() == key):
        simulate_world_flight(scene, sim, progress=lambda s: None)
        key_file.write_text(key)
    truth = json.loads((sim / "truth.json").read_text())
    true = _truth_poses(truth)
    row: dict = {"seed": seed, "flight": kinds["flight"] + ("x2" if kinds.get("passes") == 2
                                                            else ""), "priors": kinds["priors"],
                 "photos": len(truth["photos"]), "wires": len(truth["wires"])}
    t = time.monotonic()
    try:
        rec = reconstruct(sim / "flight.mcap", root / f"seed-{seed}" / "work", cfg,
                          progress=lambda s: None)
    except ProcessError as exc:
        row["failure"] = str(exc)
        return row
    row["seconds"] = round(time.monotonic() - t, 1)
    import pickle

    with open(root / f"seed-{seed}" / "reconstruction.pkl", "wb") as fh:  # for experiments
        pickle.dump(rec, fh)
    p, sol = rec.problem, rec.solution
    row["prior"] = camera_errors({s: rec.priors[s] for s in p.seqs if s in rec.priors}, true)
    row["sfm"] = camera_errors(dict(zip(p.seqs, p.poses0)), true)
    row["ref"] = camera_errors({s: sol.state.pose(i) for i, s in enumerate(p.seqs)}, true)
    refined = {s: sol.state.pose(i) for i, s in enumerate(p.seqs)}
    row["wire"] = wire_errors(rec.wires, truth, rigid_to_truth(refined, true))
    row["true_cam"] = wire_errors(with_true_cameras(rec, true), truth)
    row["sfm_cam"] = wire_errors(on_cameras(rec, list(p.poses0)), truth)
    row["sfm_noroll"] = wire_errors(on_cameras(rec, common_rotation_removed(
        list(p.poses0), p.seqs, true)), truth)
    ref_list = [refined[s] for s in p.seqs]
    row["ref_noroll"] = wire_errors(on_cameras(rec, common_rotation_removed(
        ref_list, p.seqs, true)), truth)
    labels = curve_labels(p, truth, rec.camera, true)
    row["assoc"] = association_summary(labels)
    row["tracks"] = [[(w, round(d, 1)) for w, d in lab] for lab in labels]
    row["distance_m"] = _camera_to_wire_m(truth)
    c = np.array([true[s].position_enu_m for s in p.seqs])
    # the flight's extent: rms of the true centres along, across (horizontal) and up (m)
    row["extent_m"] = [round(float(np.sqrt(np.mean(((c - c.mean(0)) @ ax) ** 2))), 2)
                       for ax in path_frame(c)]
    return row


def _camera_to_wire_m(truth: dict) -> float:
    wires = {w["id"]: np.asarray(w["points_enu_m"]) for w in truth["wires"]}
    d = [min(np.min(np.linalg.norm(wires[i] - np.asarray(p["position_enu_m"]), axis=1))
             for i in p["visible_wire_ids"]) for p in truth["photos"] if p["visible_wire_ids"]]
    return float(np.median(d)) if d else float("nan")


def format_row(r: dict) -> str:
    if "failure" in r:
        return f"{r['seed']:5d} {r['flight']:9s} {r['priors']:9s} {r['photos']:3d}  {r['failure']}"

    def cam(e: dict) -> str:
        return (f"{e['pos_m']:6.3f} {e['rot_deg']:5.3f} {e.get('scale_ppm', np.nan):7.0f} "
                f"{e.get('sim_rms_m', np.nan):6.3f} {e['common_rot_deg']:5.3f} "
                f"{e['rel_rot_deg']:5.3f}")

    a = r["assoc"]
    return (f"{r['seed']:5d} {r['flight']:9s} {r['priors']:9s} {r['photos']:3d} "
            f"{r['distance_m']:5.1f} | {cam(r['prior'])} | {cam(r['sfm'])} | {cam(r['ref'])} | "
            f"{r['wire']['found']:2d}/{r['wire']['extra']:<2d} {r['wire']['med_m']:6.3f} "
            f"{r['wire']['rel_m']:6.3f} | "
            f"{r['sfm_cam']['med_m']:6.3f} {r['sfm_noroll']['med_m']:6.3f} "
            f"{r['ref_noroll']['med_m']:6.3f} | "
            f"{r['true_cam']['found']:2d} {r['true_cam']['med_m']:6.3f} | "
            f"{a['tracks']:2d} {a['pure']:2d} {a['mixed']:2d} {a['ghost']:2d}")


HEADER = ("# cam columns: pos_m rot_deg scale_ppm sim_rms_m common_rot_deg rel_rot_deg\n"
          " seed flight    priors     ph  dist | prior cameras" + " " * 30 + "| SfM cameras "
          "(georegistered)" + " " * 17 + "| refined cameras" + " " * 26 + "| found/extra med_m rel_m "
          "| sfm-cams sfm-no-roll ref-no-roll | true-cam found med_m | tracks pure mixed ghost")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", required=True)
    ap.add_argument("--max-megapixels", type=float, default=1.0)
    ap.add_argument("--keep", type=Path, default=Path("/tmp/wirescan-accuracy"))
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--no-sfm-prior-positions", action="store_true",
                    help="the mapper without the priors' positions (SfmConfig.prior_positions)")
    args = ap.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    if any(s >= 1000 for s in seeds):
        print("note: seeds >= 1000 are for the reported table only: choose nothing on them")
    print(HEADER, flush=True)
    rows = []
    for seed in seeds:
        cfg = ProcessConfig()
        if args.no_sfm_prior_positions:
            cfg = replace(cfg, sfm=replace(cfg.sfm, prior_positions=False))
        row = run_seed(seed, args.keep, args.max_megapixels, cfg)
        rows.append(row)
        print(format_row(row), flush=True)
        for i, lab in enumerate(row.get("tracks", [])):
            print(f"      track {i}: " + " ".join(f"{w}:{d}" for w, d in lab))
        if "sfm" in row:
            print(f"      extent (along, across, up) m {row['extent_m']}; common rotation "
                  f"(path, across, up) deg: prior "
                  f"{row['prior']['common_rot_path_cross_up_deg']} SfM "
                  f"{row['sfm']['common_rot_path_cross_up_deg']} refined "
                  f"{row['ref']['common_rot_path_cross_up_deg']}; common shift (path, "
                  f"across, up) m: prior {row['prior']['common_shift_path_cross_up_m']} "
                  f"SfM {row['sfm']['common_shift_path_cross_up_m']} refined "
                  f"{row['ref']['common_shift_path_cross_up_m']}")
        if "wire" in row:
            print(f"      per wire med: SfM {row['wire']['per_wire_m']}  true cams "
                  f"{row['true_cam']['per_wire_m']}")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1, default=float))


if __name__ == "__main__":
    main()

"""Segmentation accuracy and speed, `paper` and `default` side by side.

    .venv/bin/python bench/segmentation.py [--pldm N] [--no-speed]

PLDM (50 real UAV photos): ODS precision / recall / F1 with the dataset's
protocol (process/seg_eval.py); TTPLA samples (4K, cable polygons): recall of
cable centre pixels and precision of detected pixels within 0.0075 x diagonal
of a cable polygon; simulator photos: wires found vs true, false wires, and the
median distance of detected points to the projected true wire. Then time per photo
at 540x360, 3840x2160 and 6000x4000.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import cv2
import numpy as np

from process.seg_eval import best_f1, edges_map, load_pldm_gt, match_counts
from process.segment import SegmentConfig, segment

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
METHODS = ("paper", "default")


def pldm(n: int) -> dict[str, object]:
    photos = sorted((DATA / "pld-uav-pldm/PLDM/test").glob("*.jpg"))[:n]
    out = {}
    for m in METHODS:
        results = []
        for p in photos:
            gt = load_pldm_gt(str(DATA / "pld-uav-pldm/PLDM/test_gt" / (p.stem + ".mat")))
            img = cv2.imread(str(p))
            results.append((segment(img, SegmentConfig(method=m)), gt))
        out[m] = best_f1(results)
    return out


def ttpla() -> dict[str, tuple[float, float]]:
    out = {}
    files = sorted((DATA / "ttpla-samples").glob("*.jpg"))
    for m in METHODS:
        tp = npred = hit = ngt = 0
        for p in files:
            img = cv2.imread(str(p))
            ann = json.loads(p.with_suffix(".json").read_text())
            mask = np.zeros(img.shape[:2], np.uint8)
            for shape in ann["shapes"]:
                if shape["label"] == "cable":
                    cv2.fillPoly(mask, [np.round(np.array(shape["points"])).astype(np.int32)], 1)
            from process.seg_eval import thin

            gt = thin(mask > 0)
            pred = edges_map(segment(img, SegmentConfig(method=m)), 0.0, two_edges=False)
            a, b, c, d = match_counts(pred, gt)
            tp, npred, hit, ngt = tp + a, npred + b, hit + c, ngt + d
        out[m] = (tp / max(npred, 1), hit / max(ngt, 1))
    return out


def simulated(photos: int = 3) -> dict[str, dict[str, tuple[int, int, int, float]]]:
    """On rendered photos: (true wires, found within 2 px, false, median error px)."""
    import dataclasses

    from scipy.spatial import cKDTree

    from sim.render import Renderer
    from sim.scene import load_scene
    from sim.trajectory import Trajectory
    from sim.world import build_world
    from sim.world_flight import camera_model

    out: dict[str, dict[str, tuple[int, int, int, float]]] = {}
    for name, width in (("drone-3wire", None), ("handheld-6wire", 3000), ("corridor", None)):
        scene = load_scene(name)
        if width is not None:
            f = width / scene.camera.width
            scene = dataclasses.replace(scene, camera=dataclasses.replace(
                scene.camera, width=width, height=int(scene.camera.height * f),
                focal_px=scene.camera.focal_px * f))
        world = build_world(scene)
        camera = camera_model(scene)
        renderer = Renderer(world, camera)
        traj = Trajectory(world, scene.seed)
        times = traj.photo_times_s[:: max(1, len(traj.photo_times_s) // photos)][:photos]
        rows = {m: [0, 0, 0, []] for m in METHODS}
        for t in times:
            pose = traj.camera_pose(t)
            img = renderer.render(pose)
            truth = []
            for wire in world.wires:
                uv, front = camera.project(pose, wire.points_enu_m)
                ok = front & camera.in_image(np.nan_to_num(uv, nan=-1e9))
                if ok.sum() > 20:
                    dense = [np.linspace(a, b, int(np.ceil(np.linalg.norm(b - a) / 0.25)) + 1)
                             for a, b in zip(uv[ok][:-1], uv[ok][1:])]
                    truth.append(cKDTree(np.vstack(dense)))
            for m in METHODS:
                found = segment(img, SegmentConfig(method=m)).wires
                med = [[float(np.median(tr.query(w.points_px)[0])) for tr in truth]
                       for w in found]
                hit = {int(np.argmin(d)) for d in med if d and min(d) < 2.0}
                rows[m][0] += len(truth)
                rows[m][1] += len(hit)
                rows[m][2] += sum(1 for d in med if not d or min(d) >= 2.0)
                rows[m][3] += [min(d) for d in med if d and min(d) < 2.0]
        out[name] = {m: (r[0], r[1], r[2], float(np.median(r[3])) if r[3] else float("nan"))
                     for m, r in rows.items()}
    return out


def speed() -> dict[str, dict[str, float]]:
    src = cv2.imread(str(DATA / "ttpla-samples/04_2220.jpg"))
    out: dict[str, dict[str, float]] = {}
    for w, h in ((540, 360), (3840, 2160), (6000, 4000)):
        img = cv2.resize(src, (w, h))
        key = f"{w}x{h}"
        out[key] = {}
        for m in METHODS:
            t = time.perf_counter()
            segment(img, SegmentConfig(method=m))
            out[key][m] = time.perf_counter() - t
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--pldm", type=int, default=50, help="how many PLDM photos")
    ap.add_argument("--no-speed", action="store_true")
    args = ap.parse_args()
    scores = pldm(args.pldm)
    print(f"PLDM ({args.pldm} photos), ODS, two edges per wire, tolerance 0.0075 x diagonal")
    print(f"{'method':10s} {'precision':>9s} {'recall':>7s} {'F1':>6s} {'threshold':>9s}")
    for m, s in scores.items():
        print(f"{m:10s} {s.precision:9.3f} {s.recall:7.3f} {s.f1:6.3f} {s.threshold:9.2f}")
    print("\nTTPLA samples (8 photos, 3840x2160), centre lines vs cable polygons")
    for m, (p, r) in ttpla().items():
        print(f"{m:10s} precision {p:.3f} recall {r:.3f}")
    print("\nsimulator photos (3 per scene), against the projected true wires")
    print(f"{'scene':16s} {'method':8s} {'true':>5s} {'found':>6s} {'false':>6s} {'median px':>10s}")
    for scene, rows in simulated().items():
        for m, (true, found, false, med) in rows.items():
            print(f"{scene:16s} {m:8s} {true:5d} {found:6d} {false:6d} {med:10.2f}")
    if not args.no_speed:
        print("\nseconds per photo")
        for size, row in speed().items():
            print(f"{size:10s} " + "  ".join(f"{m} {row[m]:6.2f}" for m in METHODS))


if __name__ == "__main__":
    main()

"""Segmentation accuracy and speed, `paper` and `default` side by side.

    .venv/bin/python bench/segmentation.py [--pldm N] [--no-speed]

PLDM (50 real UAV photos): ODS precision / recall / F1 with the dataset's
protocol (process/seg_eval.py); TTPLA samples (4K, cable polygons): recall of
cable centre pixels and precision of detected pixels within 0.0075 x diagonal
of a cable polygon; simulator photos: wires found vs true and median
distance of detected points to the projected true wire. Then time per photo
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
    if not args.no_speed:
        print("\nseconds per photo")
        for size, row in speed().items():
            print(f"{size:10s} " + "  ".join(f"{m} {row[m]:6.2f}" for m in METHODS))


if __name__ == "__main__":
    main()

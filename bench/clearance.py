"""Clearance against the simulator's truth: every wire metre, on scenes with trees,
bushes and buildings under the line.

    python bench/clearance.py --random 3 --max-megapixels 4
    python bench/clearance.py --scene drone-3wire --threshold 9.5

Per scene: simulates the flight, runs ``process`` (the reconstruction), measures
clearance to the SfM points as ``process`` does, and the same clearance on the
truth: the true wire over the true surface (the terrain, each tree's two
crossed crown quads as the renderer draws them, roofs, fence tops), with the
same definition (height over the highest surface point within 2 m
horizontally). Prints the error metre by metre where the SfM saw the surface
(p50, p95, worst), the share of wire metres with a clearance, and for the
threshold (default: the scene's ``min_clearance_m`` + 2 m) how many true
violation metres were flagged and how many flags lie more than 1 m above it.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from process.clearance import CELL_RADIUS_M, Surface, wire_clearance
from process.reconstruct import ProcessError, reconstruct
from sim.scene import cap_megapixels, load_scene
from sim.truth_surface import true_clearance, true_surface
from sim.world import build_world
from sim.world_flight import simulate_world_flight


def bench(scene, out: Path, threshold: float | None) -> dict:
    t0 = time.monotonic()
    log, truth_path = simulate_world_flight(scene, out, progress=lambda s: None)
    try:
        rec = reconstruct(log, out / "work", progress=lambda s: None)
    except ProcessError as exc:
        return [{"scene": scene.name, "error": str(exc)}]
    truth = json.loads(truth_path.read_text())
    rows = [measure(rec, scene, truth, threshold, dense) for dense in (False, True)]
    for row in rows:
        row["seconds"] = round(time.monotonic() - t0, 1)
    return rows


def measure(rec, scene, truth: dict, threshold: float | None, dense: bool = False) -> dict:
    """Our clearance (to the SfM points, or the dense surface) against the truth's, metre
    by metre."""
    world = build_world(scene)
    thr = threshold if threshold is not None else scene.terrain.min_clearance_m + 2.0
    if dense:
        from process.dense_surface import dense_surface

        ds = dense_surface(rec)
        sfm = Surface("dense stereo", ds.points_enu)
        dense_note = {"pairs_used": ds.pairs_used, "pairs_skipped": ds.pairs_skipped[:3]}
    else:
        dense_note = {}
        sfm = Surface("SfM points", rec.sfm_points)
    errs, seen, n_metres = [], 0, 0
    true_viol = flagged_true = false_flags = 0
    for w in rec.wires:
        mid = w.points_enu.mean(axis=0)
        tw = min(truth["wires"], key=lambda t: float(np.min(np.linalg.norm(
            np.asarray(t["points_enu_m"]) - mid, axis=1))))
        tpts = np.asarray(tw["points_enu_m"], float)
        wc = wire_clearance(0, w, sfm, thr)
        lo = wc.points_enu[:, :2].min(axis=0) - CELL_RADIUS_M - 1
        hi = wc.points_enu[:, :2].max(axis=0) + CELL_RADIUS_M + 1
        true = true_clearance(wc.points_enu, tpts, true_surface(world, lo, hi))
        n_metres += len(true)
        ok = np.isfinite(wc.vertical_m) & np.isfinite(true)
        seen += int(np.isfinite(wc.vertical_m).sum())
        errs.extend((wc.vertical_m[ok] - true[ok]).tolist())
        flag = np.isfinite(wc.vertical_m) & (wc.vertical_m - np.nan_to_num(wc.sigma_m) < thr)
        true_viol += int(np.sum(true < thr))
        flagged_true += int(np.sum((true < thr) & flag))
        false_flags += int(np.sum((true > thr + 1.0) & flag))
    e = np.abs(np.asarray(errs))
    return {"scene": scene.name, "surface": sfm.name, "wires": len(rec.wires), "true_wires": len(truth["wires"]),
            "metres": n_metres, "seen_fraction": round(seen / max(n_metres, 1), 3),
            "err_p50_m": round(float(np.percentile(e, 50)), 3) if len(e) else None,
            "err_p95_m": round(float(np.percentile(e, 95)), 3) if len(e) else None,
            "err_max_m": round(float(e.max()), 3) if len(e) else None,
            "bias_m": round(float(np.median(errs)), 3) if len(e) else None,
            "threshold_m": thr, "true_violation_metres": true_viol,
            "flagged_of_them": flagged_true, "flags_1m_above": false_flags, **dense_note}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    which = ap.add_mutually_exclusive_group(required=True)
    which.add_argument("--scene", nargs="+")
    which.add_argument("--random", type=int, nargs="+", metavar="SEED")
    ap.add_argument("--max-megapixels", type=float, default=4.0)
    ap.add_argument("--threshold", type=float, default=None)
    ap.add_argument("--out", type=Path, default=Path("/tmp/wirescan-bench-clearance"))
    args = ap.parse_args()
    if args.random is not None:
        from sim.random_scene import random_scene

        scenes = [random_scene(s) for s in args.random]
    else:
        scenes = [load_scene(s) for s in args.scene]
    for sc in scenes:
        sc = cap_megapixels(sc, args.max_megapixels)
        for row in bench(sc, args.out / sc.name, args.threshold):
            print(json.dumps(row), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

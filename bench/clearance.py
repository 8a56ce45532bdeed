"""Clearance against the simulator's truth: every wire metre, on scenes with trees,
bushes and buildings under the line.

    python bench/clearance.py --random 3 --max-megapixels 4
    python bench/clearance.py --scene drone-3wire --threshold 9.5
    python bench/clearance.py --random 22 --max-megapixels 1 --true-cameras

Per scene: simulates the flight, runs ``process`` (the reconstruction), measures
clearance to the SfM points as ``process`` does, and the same clearance on the
truth: the true wire over the true surface (the terrain, each tree's two
crossed crown quads as the renderer draws them, roofs, fence tops), with the
same definition (height over the highest surface point within 2 m
horizontally). Prints the error metre by metre where the SfM saw the surface
(p50, p95, worst), the share of wire metres with a clearance, and for the
threshold (default: the scene's ``min_clearance_m`` + 2 m) how many true
violation metres were flagged and how many flags lie more than 1 m above it.

``--true-cameras``: the reconstruction replaced by the truth (true cameras, the true
wires over the stretch the photos see, 3000 samples of the true surface as the SfM
points), as tests/test_dense_surface.py's fixture: the dense surface's own error, apart
from what SfM and the wire fit add. The dense stage's wall and CPU seconds are printed
(``dense_seconds``, ``dense_cpu_seconds``).

With the dense surface, ``error_causes_metres`` breaks the metres whose surface error
exceeds 0.3 m down by cause (``error_causes``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from process.clearance import CELL_RADIUS_M, Surface, wire_clearance
from process.reconstruct import ProcessError, reconstruct
from sim.scene import cap_megapixels, load_scene
from sim.truth_surface import photos_seeing, true_clearance, true_surface_normals, true_tops
from sim.world import build_world
from sim.world_flight import simulate_world_flight


def bench(scene, out: Path, threshold: float | None, true_cameras: bool = False,
          dense_only: bool = False) -> list[dict]:
    import pickle

    t0 = time.monotonic()
    cached = out / ("truth.pickle" if true_cameras else "reconstruction.pickle")
    world = None
    if cached.is_file():  # the same scene again: only the clearance
        rec, truth = pickle.loads(cached.read_bytes())
    elif true_cameras:
        out.mkdir(parents=True, exist_ok=True)
        # the module docstring's ``--true-cameras``: tests/truth_wires.py's, as the
        # dense-surface test
        sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
        from truth_wires import true_reconstruction

        rec, truth, world, *_ = true_reconstruction(scene, out)
        cached.write_bytes(pickle.dumps((rec, truth)))
    else:
        log, truth_path = simulate_world_flight(scene, out, progress=lambda s: None)
        try:
            rec = reconstruct(log, out / "work", progress=lambda s: None)
        except ProcessError as exc:
            return [{"scene": scene.name, "error": str(exc)}]
        truth = json.loads(truth_path.read_text())
        cached.write_bytes(pickle.dumps((rec, truth)))
    world = world if world is not None else build_world(scene)
    rows = [measure(rec, scene, truth, world, threshold, dense)
            for dense in ((True,) if true_cameras or dense_only else (False, True))]
    for row in rows:
        row["seconds"] = round(time.monotonic() - t0, 1)
    return rows


FULL_COVER = 0.75  # a metre whose 2 m cell the surface covers this much (clearance.py)


def measure(rec, scene, truth: dict, world, threshold: float | None, dense: bool = False
            ) -> dict:
    """Our clearance (to the SfM points, or the dense surface) against the truth's, metre
    by metre, where the true surface under the metre is seen from >= 2 photos.

    The reconstruction sits in its own frame: GNSS priors carry metres of bias (random-22:
    our cameras 1.8 m west, 4.5 m up of the true ones), which moves cameras, wires and
    surface together and leaves clearance alone. Before comparing places, our wire
    metres are brought onto the truth by the median shift of our camera centres onto the
    true ones (nothing of the wires or the surface enters it). ``world``: the scene's
    sim World (built once per scene by ``bench``)."""
    thr = threshold if threshold is not None else scene.terrain.min_clearance_m + 2.0
    if dense:
        from process.dense_surface import dense_surface

        t_dense, cpu_dense = time.monotonic(), time.process_time()
        ds = dense_surface(rec, keep_pairs=True)
        cpu_dense = time.process_time() - cpu_dense
        sfm = Surface("dense stereo", ds.points_enu, photos=ds.photos, sigma_m=ds.sigma_m,
                      behind_enu_m=ds.behind_enu_m)
        dense_note = {"pairs_used": ds.pairs_used, "pairs_skipped": ds.pairs_skipped[:3],
                      "dense_seconds": round(time.monotonic() - t_dense, 1),
                      "dense_cpu_seconds": round(cpu_dense, 1)}
    else:
        dense_note = {}
        sfm = Surface("SfM points", rec.sfm_points, photos=np.full(len(rec.sfm_points), 2))
    photos = {p["seq"]: p for p in truth["photos"]}
    seqs = [s for s in rec.problem.seqs if s in photos]
    ci = rec.problem.cam_index
    # a translation: the cameras of one straight pass leave the roll about it undetermined
    shift = np.median([np.asarray(photos[q]["position_enu_m"]) - rec.solution.state.c[ci[q]]
                       for q in seqs], axis=0)
    to_truth = lambda p: np.asarray(p, float) + shift
    rows = []
    for w in rec.wires:
        # the true wire nearest ours along its whole stretch (a bundle's sub-conductors lie
        # 0.3-0.45 m apart: one point of ours, the middle, matched a neighbour on random-3,
        # a wire 3.9 m off in height with the true wires themselves)
        ours = to_truth(w.points_enu[::5])
        tw = min(truth["wires"], key=lambda t: float(np.mean(cKDTree(
            np.asarray(t["points_enu_m"], float)).query(ours)[0])))
        tpts = np.asarray(tw["points_enu_m"], float)
        wc = wire_clearance(0, w, sfm, thr)
        here = to_truth(wc.points_enu)
        lo = here[:, :2].min(axis=0) - CELL_RADIUS_M - 1
        hi = here[:, :2].max(axis=0) + CELL_RADIUS_M + 1
        surface, normals = true_surface_normals(world, lo, hi)
        true = true_clearance(here, tpts, surface)
        ours_over_true = true_clearance(here, here, surface)  # our wire, the true surface
        tops = true_tops(here, tpts, surface)
        seen_photo = photos_seeing(tops, truth["photos"], truth["camera"], surface, normals,
                                   world=world, per_photo=True)
        seen_by = seen_photo.sum(axis=1)
        wire_dz = here[:, 2] - tpts[cKDTree(tpts[:, :2]).query(here[:, :2])[1], 2]
        rows.append((wc, true, ours_over_true, seen_by, wire_dz, tops, seen_photo))
    out = {"scene": scene.name, "surface": sfm.name, "wires": len(rec.wires),
           "true_wires": len(truth["wires"]), "threshold_m": thr,
           "frame_shift_m": np.round(shift, 2).tolist()}
    if not rows:
        return {**out, "metres": 0, **dense_note}
    v = np.concatenate([r[0].vertical_m for r in rows])
    sg = np.nan_to_num(np.concatenate([r[0].sigma_m for r in rows]))
    true = np.concatenate([r[1] for r in rows])
    oot = np.concatenate([r[2] for r in rows])
    seen2 = np.concatenate([r[3] for r in rows]) >= 2
    dz = np.concatenate([r[4] for r in rows])
    ours_photos = np.concatenate([r[0].photos for r in rows])
    cover = np.concatenate([r[0].cell_coverage for r in rows])
    full = cover >= FULL_COVER
    measured = np.isfinite(v) & np.isfinite(true)
    m = measured & seen2

    def pct(x: np.ndarray) -> dict:
        e = np.abs(x)
        if not len(e):
            return {"p50": None, "p95": None, "max": None}
        return {"p50": round(float(np.percentile(e, 50)), 3),
                "p95": round(float(np.percentile(e, 95)), 3), "max": round(float(e.max()), 3)}

    if dense:
        dense_note["error_causes_metres"] = error_causes(
            rows, ds, truth, world, shift, m & (np.abs(v - oot) > ERROR_M))
    maybe = np.concatenate([r[0].possible_m for r in rows])  # a seen object's reach
    flag = np.isfinite(v) & ((v - sg < thr) | (np.nan_to_num(maybe, nan=np.inf) < thr))
    return {**out, "metres": len(v), "seen_by_2_photos": int(seen2.sum()),
            "measured": int(measured.sum()), "measured_of_seen": int(m.sum()),
            "measured_fraction_of_seen": round(float(m.sum() / max(seen2.sum(), 1)), 3),
            "ours_says_2_photos": int(np.sum(ours_photos >= 2)),
            "error_m": pct((v - true)[m]), "surface_error_m": pct((v - oot)[m]),
            "wire_height_error_m": pct(dz[m]),
            "covered_metres": int((m & full).sum()),  # the cell under the metre >= 75 % seen
            "error_m_covered": pct((v - true)[m & full]),
            "surface_error_m_covered": pct((v - oot)[m & full]),
            "within_1_sigma": round(float(np.mean(np.abs(v - true)[m] <= sg[m])), 3)
            if m.any() else None,
            "true_violation_metres_seen": int(np.sum(seen2 & (true < thr))),
            "flagged_of_them": int(np.sum(seen2 & (true < thr) & flag)),
            "true_violation_metres_all": int(np.sum(true < thr)),
            "flags_1m_above": int(np.sum((true > thr + 1.0) & flag)), **dense_note}


ERROR_M = 0.3  # the p95 bound: the metres over it are broken down by cause
ON_WIRE_M = 2.0  # our top this close to a true wire: the wire's own stereo points
# our top this close (horizontally) to a pylon's axis: the support (a lattice tower's
# base is 0.08 x 40 m + 1 m = 4.2 m across at 40 m, sim/render.py)
AT_SUPPORT_M = 6.0
NEAR_TOP_M = 0.5  # a pair's point this close to the true top found it (CHECK_VOXEL_M)


def error_causes(rows, ds, truth: dict, world, shift: np.ndarray, over: np.ndarray
                 ) -> dict[str, int]:
    """Why each metre of ``over`` (the seen, measured metres whose surface error, our
    clearance against our wire over the true surface, exceeds ERROR_M) is off: our surface above the true one (on a wire, at a support, or stereo's own), or
    the true top missed: seen (both photos) by fewer than two of the chosen pairs, found by
    one pair only (the two-pair check drops it), by two or more and lost after (cells,
    wire exclusion, surface filter), stereo points under it lower (a silhouette's top) or
    none near it (a hole)."""
    from process.clearance import CELL_RADIUS_M as R

    index = {p["seq"]: i for i, p in enumerate(truth["photos"])}
    pairs = [(pp.seqs, cKDTree(pp.points_enu + shift)) for pp in ds.per_pair
             if len(pp.points_enu)]
    ours = ds.points_enu + shift
    ours_xy = cKDTree(ours[:, :2]) if len(ours) else None
    wires = cKDTree(np.vstack([np.asarray(t["points_enu_m"], float) for t in truth["wires"]]))
    pylons = np.array([p.base_enu_m[:2] for p in world.pylons]).reshape(-1, 2)
    out: dict[str, int] = {}
    k = 0
    for wc, _, ours_over_true, _, _, tops, seen_photo in rows:
        here = wc.points_enu + shift
        for i in range(len(ours_over_true)):
            if not over[k + i]:
                continue
            e = wc.vertical_m[i] - ours_over_true[i]  # the surface's part of the error
            if e < 0:  # our surface above the truth: what is our top?
                cell = ours[ours_xy.query_ball_point(here[i, :2], R)]
                q = cell[cell[:, 2] < here[i, 2]]
                q = q[np.argmax(q[:, 2])] if len(q) else here[i]
                if wires.query(q)[0] < ON_WIRE_M:
                    c = "surface above the truth: a wire"
                elif len(pylons) and np.min(np.linalg.norm(pylons - q[:2], axis=1)) < AT_SUPPORT_M:
                    c = "surface above the truth: a support"
                else:
                    c = "surface above the truth: stereo"
            else:
                top = tops[i]
                see = sum(1 for s, _ in pairs if seen_photo[i, index[s[0]]]
                          and seen_photo[i, index[s[1]]])
                found = sum(1 for _, t in pairs
                            if np.isfinite(t.query(top, distance_upper_bound=NEAR_TOP_M)[0]))
                near = ours[ours_xy.query_ball_point(top[:2], NEAR_TOP_M)]
                if see < 2:
                    c = "top missed: seen by < 2 chosen pairs"
                elif found == 1:
                    c = "top missed: found by 1 pair (two-pair check)"
                elif found >= 2:
                    c = "top missed: found by 2+ pairs, lost after"
                elif len(near):
                    c = "top missed: stereo lower there (silhouette)"
                else:
                    c = "top missed: stereo hole"
            out[c] = out.get(c, 0) + 1
        k += len(ours_over_true)
    return dict(sorted(out.items()))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    which = ap.add_mutually_exclusive_group(required=True)
    which.add_argument("--scene", nargs="+")
    which.add_argument("--random", type=int, nargs="+", metavar="SEED")
    ap.add_argument("--max-megapixels", type=float, default=4.0)
    ap.add_argument("--threshold", type=float, default=None)
    ap.add_argument("--out", type=Path, default=Path("/tmp/wirescan-bench-clearance"))
    ap.add_argument("--true-cameras", action="store_true",
                    help="the truth as the reconstruction: the dense surface's own error")
    ap.add_argument("--dense-only", action="store_true",
                    help="measure the dense surface only (not the SfM points too)")
    args = ap.parse_args()
    if args.random is not None:
        from sim.random_scene import random_scene

        scenes = [random_scene(s) for s in args.random]
    else:
        scenes = [load_scene(s) for s in args.scene]
    for sc in scenes:
        sc = cap_megapixels(sc, args.max_megapixels)
        sub = sc.name + ("-true-cameras" if args.true_cameras else "")
        for row in bench(sc, args.out / sub, args.threshold, args.true_cameras,
                         args.dense_only):
            print(json.dumps(row), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Segmentation on real photos it was not trained on: `paper` and `default` side by side.

    .venv/bin/python bench/segmentation.py [--folds 5] [--no-speed] [--train]

Data (bench/seg_datasets.py): PLD-UAV PLDM (50), Yetgin & Gerek / mendeley-pl (80, half
without any wire), TTPLA samples (8 x 3840x2160). Scores: ODS F as PLD-UAV scores it
(one-to-one match within 0.0075 x diagonal, best data-set-wide threshold; PLDM curves
drawn as their two edges, the others as centre lines), F at the fixed report threshold
(confidence >= 0.5), and on TTPLA cables found / labelled and curves off every cable.

`default`'s curve classifier (process/seg_confidence.py) is chosen by k-fold cross-
validation: every photo's curves are scored by a model fitted on the other folds only,
and every number printed for `default` comes from those held-back folds. A second table
leaves a whole data set out of training. `--train` then fits the shipped model on all
three sets and writes process/seg_confidence.json.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import pickle
import sys
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from seg_datasets import CABLE_FOUND_FRAC, ON_WIRE_FRAC, REAL, SIM_SEEDS, Photo, load

from process.seg_confidence import MODEL_PATH, fit
from process.seg_eval import best_f1, edges_map
from process.segment import SegmentConfig, segment
from process.segment_ridge import RidgeConfig
from process.wires2d import Wires2D

METHODS = ("paper", "default")
REPORT_THRESHOLD = 0.5  # RidgeConfig.min_confidence: a curve more likely a wire than not
L2 = 3.0  # the classifier's ridge penalty, chosen by the inner folds (see choose_l2)
CACHE = Path("/tmp/wirescan-seg-bench")
# which data chose what: printed with the results
PROVENANCE = """constants and where they were chosen (folds: PLDM, mendeley-pl, TTPLA and the
simulator's renders of seeds < 1000, each data set dealt round the folds):
  detector (ridge scales, hysteresis percentiles, grouping distance, largest gap, candidate
      length; process/segment_ridge.py): --detector-cv chooses one of DETECTOR_GRID per
      outer fold on its training folds only (printed below with the inner scores); the
      shipped RidgeConfig is the grid entry the same objective picks on all four sets
      (printed as "all sets"), unless it leads the shipped entry by less than 0.005 (the
      spread between the inner folds' picks; round 2: length 0.10 at 0.859 vs 0.857,
      kept at 0.15); without --detector-cv they are the shipped values
  detector constants outside the grid (link angle 25 deg, group angle 8 deg, min segment
      12 px, coverage 0.35, residual 1.5 px, refine radius 4 px): set by hand on PLDM and
      the simulator in earlier rounds, not cross-validated
  local noise normalisation (segment_ridge noise_norm, window 0.009): chosen by the
      previous round's --detector-cv in all 5 outer folds (against 0.018 and off); the idea
      and its cap (3 x median response) came from one look at how much of each TTPLA cable
      (all 8 photos) passed the thresholds, so TTPLA is not fully unseen for it
  curve features (process/seg_features.py) are measurements, no thresholds: which ones to
      measure was chosen by looking at curves in all three real sets (outer_ratio and
      side_sat after the held-back confidences of all 8 TTPLA photos; side_texture and
      width_cv after the thick dark cables on sky of TTPLA 53_00231; border_ends after the
      previous round's off-cable curves, its reach the detector's 3 x widest sigma); the
      outer band's width (2 x the curve's width) is a double yellow line's geometry, not
      fitted; round 4's candidates for paint and edges (listed below DETECTOR_GRID) were
      measured on 5-fold held-back folds of all four sets and none was adopted
  classifier coefficients (process/seg_confidence.py): fitted on the training folds only,
      each data set weighing alike
  classifier L2 penalty: chosen inside the training folds (inner 4-fold split)
  report threshold 0.5: not tuned (a calibrated probability: more likely a wire than not)
  match tolerance 0.0075 x diagonal, cable found at >= 50 % of its centre line, curve on a
      wire at >= 50 % of its points: the benchmark's and this bench's definitions"""


# The detector settings chosen by cross-validation: each outer fold picks one of these on
# its training folds only (held-out objective of an inner 4-fold split, see
# nested_detector), and is scored with its pick. The first entry is the shipped
# RidgeConfig's defaults; every other entry changes one constant (a coordinate grid: a full
# product of 7 constants would be 100+ detection passes, 3 min each on 2 shared cores).
DETECTOR_GRID: dict[str, dict] = {
    "shipped": {},  # sigmas 1.0/1.6/2.6, hysteresis 85/97, grouping 3 px, length 0.15
    "hyst 80/96": {"low_percentile": 80.0, "high_percentile": 96.0},
    "length 0.10": {"min_length_frac": 0.10},  # short dead-end spans
    # a curve with an end at the frame's border: 0.15 of its line's run across the frame,
    # not of the diagonal (segment_ridge border_chord_length). Dev run (5-fold held back,
    # shipped classifier penalty chosen inside): TTPLA 50/66, 16 off -> 52/66, 18 off
    # (cables on some candidate 59 -> 63); sim 278 -> 281/335, 9 off; PLDM ODS 0.955 ->
    # 0.952, mendeley 0.878 -> 0.875; objective 0.864 -> 0.868 (< 0.005 ahead: not shipped)
    "border chord": {"border_chord_length": True},
}
# Earlier rounds of this grid (the same folds and objective), entries since dropped because
# every outer fold's training folds scored them below the shipped setting or within 0.01 of
# it (inner objective, folds 0-4):
EARLIER_ROUNDS = """  round 1 (shipped 90/98): shipped 0.845 0.828 0.850 0.840 0.829
      hyst 85/97 0.865 0.854 0.854 0.858 0.843 (chosen in folds 0-3 -> now shipped)
      length 0.10 0.848 0.850 0.844 0.852 0.844 (chosen in fold 4)
      hyst 93/99 0.792 0.796 0.777 0.785 0.769   sigma+4.2 (ridge scale 4.2 px added)
      0.817 0.825 0.842 0.847 0.836   group 5px 0.806 0.813 0.833 0.824 0.808
      gap 0.25 x diagonal 0.841 0.826 0.850 0.834 0.828: dropped
  round 2 (shipped 85/97; runs of 11:03 and 14:15 UTC, 2026-12-16): hyst 90/98 0.845 0.828
      0.850 0.840 0.829 against shipped 0.865 0.854 0.854 0.858 0.843: below it in every
      fold, dropped. Measured, not copied, though the digits are round 1's (10:43): all
      three runs had the same features (side_texture and width_cv since 10:23), folds and
      detector per setting (only the default moved from 90/98 to 85/97), and the bench is
      deterministic. border_ends (16:54) came after it.
  round 3 (17:37) and round 4 (20:59, with hyst 90/98 back in the grid to measure it again
      with border_ends; the same features, folds and objective in both): mixed polarity
      (segment_ridge merge_across_polarity: pieces of one wire joined whatever their
      polarity, each point keeping its own, the other sign's side lobes dropped first)
      0.809 0.798 0.794 0.817 0.812, last in every fold (all sets 0.825 against shipped
      0.864; 5-fold dev run TTPLA 49/66, 13 off -> 41/66, 9 off, PLDM 0.952 -> 0.934, sim
      278 -> 216/335): dropped, and the option removed from the detector after round 4.
      Round 4: hyst 90/98 0.842 0.828 0.847 0.843 0.838 against shipped 0.857 0.852 0.851
      0.864 0.859 (all sets 0.834 vs 0.864): below it in every fold again, dropped"""

# Round 4 (2026-12-16, ~20:50 UTC): features for paint and edges, each measured as an
# addition to the shipped FEATURES on the 5-fold held-back folds of all four sets (not
# nested; shipped detector's candidates; penalty fixed at the shipped 10), none adopted.
# F at 0.5 for PLDM/mendeley-pl (TTPLA and sim: cables found, curves off):
#   shipped features                 PLDM 0.948 mend 0.869 TTPLA 49/66 13 off  sim 278/335 9 off
#   + beyond_step (|outer_l - outer_r| over |contrast| + it + 1, median over profiles: the
#     level beyond each side, past the near bands: a kerb, a road edge, a crossarm's edge)
#                                    PLDM 0.945 mend 0.874 TTPLA 49/66 14 off  sim 278 9 off
#   + yellow_excess ((R+G)/2 - B of the core over the near sides: yellow paint > 0, the
#     asphalt between a double yellow line < 0)          the same as shipped, to the digit
#   + both                           PLDM 0.948 mend 0.874 TTPLA 49/66 14 off  sim 278 9 off
#   + both + step_sign (|sum| over sum of |outer_l - outer_r|: one side always brighter)
#                                    PLDM 0.945 mend 0.878 TTPLA 49/66 16 off  sim 278 8 off
#   + both + core_chroma (max - min channel in the core: low for white paint, and for a
#     cable too)                     PLDM 0.945 mend 0.867 TTPLA 50/66 14 off  sim 277 9 off
#   + both + width_slope (Theil-Sen trend of the width, end to end, over its median:
#     perspective)                   PLDM 0.945 mend 0.874 TTPLA 49/66 14 off  sim 279 9 off
#   + both + near_step_sign (step_sign on the near bands)    TTPLA 49/66 16 off
#   + outer_min_ratio (the smaller of the line's contrast against either outer level)
#                                    PLDM 0.945 mend 0.863 TTPLA 49/66 15 off  sim 275 9 off
#   without the simulator in the folds: shipped 49/66 10 off; + beyond_step 48/66 10 off.
# beyond_step is above 0.5 for none of the 230 real wires (max 0.43) and for 39 of 227 real
# non-wires, but those were already rejected; the curves still kept off a cable lie inside
# the wires' range (kerb 0.40, pole 0.38, road edge 0.36, white paint 0.02, the yellow gap
# 0.03) except 08_1890's crossarm edge (0.86: 0.63 -> 0.58, still kept). yellow_excess
# separates 04_3420's yellow lines (+0.10, +0.17) and 04_585's gap (-0.39), but 3 of the
# 4 sets hold no yellow paint and TTPLA's cables against a low sun read +0.05-0.09: the fit
# gives it no weight. Of the 13 off-cable curves 4 are on cables TTPLA did not label.
# (Measured with a script outside the repository that added these to seg_features on the
# cached candidates of c20dff3; the detector has not changed since.)


def candidate_config(overrides: dict | None = None) -> SegmentConfig:
    """Every candidate curve the detector hands to the classifier, unclassified."""
    return SegmentConfig(ridge=RidgeConfig(min_confidence=0.0, classify=False,
                                           **(overrides or {})))


def on_truth_frac(photo: Photo, dist: np.ndarray, pts: np.ndarray, width_px: float) -> float:
    """Fraction of a curve's points within tolerance of the truth (PLDM: of an edge)."""
    h, w = dist.shape
    q = np.clip(np.round(pts).astype(int), 0, [w - 1, h - 1])
    tol = photo.tolerance_px + (0.5 * width_px if photo.two_edges else 0.0)
    return float((dist[q[:, 1], q[:, 0]] <= tol).mean())


def candidates(photos: list[Photo], overrides: dict | None = None) -> list[dict]:
    """Per photo: its candidate curves (features, label) and the seconds taken; cached by
    the detector's code and configuration."""
    src = (Path(__file__).resolve().parents[1] / "process")
    key = hashlib.sha1(repr(candidate_config(overrides)).encode() + b"".join(
        (src / f).read_bytes() for f in ("segment_ridge.py", "seg_features.py", "segment.py",
                                          "wires2d.py")
    )).hexdigest()[:12]
    out = []
    for ds in dict.fromkeys(p.dataset for p in photos):  # one cache file per data set
        these = [p for p in photos if p.dataset == ds]
        path = CACHE / f"candidates-{key}-{ds}.pkl"
        cached = _cached(path, these) or _cached(CACHE / f"candidates-{key}.pkl", these)
        if cached is None:
            cached = [_detect_one(p, overrides) for p in these]
            CACHE.mkdir(parents=True, exist_ok=True)
            path.write_bytes(pickle.dumps([{k: v for k, v in it.items() if k != "photo"}
                                           for it in cached]))
        out += cached
    return out


def _cached(path: Path, photos: list[Photo]) -> list[dict] | None:
    """The cached candidates of ``photos`` in ``path`` (a file of one data set, or of an
    earlier run's three sets together), None when absent."""
    if not path.exists():
        return None
    by_name = {c["name"]: c for c in pickle.loads(path.read_bytes())}
    names = [f"{p.dataset}/{p.name}" for p in photos]
    if not all(n in by_name for n in names):
        return None
    return [{**by_name[n], "photo": p} for n, p in zip(names, photos)]


def _detect_one(p: Photo, overrides: dict | None) -> dict:
    img = p.image()
    t = time.perf_counter()
    wires = segment(img, candidate_config(overrides))
    seconds = time.perf_counter() - t
    dist = p.truth_distance()
    for wi in wires.wires:
        wi.extra["on_truth"] = on_truth_frac(p, dist, wi.points_px, wi.width_px)
    wires.strength = None  # not needed here; 8 MB a 4K photo
    print(f"  {p.dataset} {p.name}: {len(wires.wires)} candidates ({seconds:.2f} s)",
          file=sys.stderr, flush=True)
    return {"name": f"{p.dataset}/{p.name}", "photo": p, "wires": wires, "seconds": seconds}


def _rows(items: list[dict]) -> tuple[list[dict], np.ndarray]:
    rows = [wi.extra["features"] for it in items for wi in it["wires"].wires]
    labels = np.array([wi.extra["on_truth"] >= ON_WIRE_FRAC for it in items
                       for wi in it["wires"].wires], float)
    return rows, labels


def _weights(items: list[dict]) -> np.ndarray:
    """Per curve, so that each data set weighs alike in the fit (TTPLA's 8 photos hold
    the road markings; PLDM's and mendeley's 130 photos would drown them)."""
    ds = np.array([it["photo"].dataset for it in items for _ in it["wires"].wires])
    w = np.ones(len(ds))
    for d in np.unique(ds):
        w[ds == d] = len(ds) / (len(np.unique(ds)) * np.sum(ds == d))
    return w


def _fit(items: list[dict], l2: float, meta: dict | None = None):
    rows, y = _rows(items)
    return fit(rows, y, l2, meta=meta, weights=_weights(items))


def _log_loss(model, items: list[dict]) -> float:
    """Held-out log loss, each data set weighing alike (as in the fit)."""
    rows, y = _rows(items)
    if not rows:
        return 0.0
    p = np.clip(model.probability(rows), 1e-6, 1 - 1e-6)
    return float(np.sum(_weights(items) * -(y * np.log(p) + (1 - y) * np.log(1 - p))))


def folds_of(items: list[dict], k: int) -> np.ndarray:
    """Fold of each photo: every data set dealt round the k folds in its own order."""
    fold = np.zeros(len(items), int)
    seen: dict[str, int] = {}
    for i, it in enumerate(items):
        ds = it["photo"].dataset
        fold[i] = seen.get(ds, 0) % k
        seen[ds] = seen.get(ds, 0) + 1
    return fold


def choose_l2(train: list[dict], grid=(0.1, 0.3, 1.0, 3.0, 10.0, 30.0)) -> float:
    """The penalty with the lowest held-out log loss on an inner 4-fold split of ``train``."""
    inner = folds_of(train, 4)
    best, best_loss = L2, np.inf
    for l2 in grid:
        loss = 0.0
        for f in range(4):
            tr = [it for it, g in zip(train, inner) if g != f]
            te = [it for it, g in zip(train, inner) if g == f]
            if _rows(tr)[1].std() == 0:
                continue
            loss += _log_loss(_fit(tr, l2), te)
        if loss < best_loss:
            best, best_loss = l2, loss
    return best


def held_back(items: list[dict], groups: np.ndarray, l2: float | None = None
              ) -> list[Wires2D]:
    """Each photo's curves with the confidence of a model that never saw its group
    (``l2`` None: the penalty chosen inside the training groups)."""
    out: list[Wires2D | None] = [None] * len(items)
    for g in np.unique(groups):
        train = [it for it, gi in zip(items, groups) if gi != g]
        model = _fit(train, choose_l2(train) if l2 is None else l2)
        for i in np.flatnonzero(groups == g):
            out[i] = _scored(items[i], model)
    return out  # type: ignore[return-value]


def held_back_boosted(items: list[dict], groups: np.ndarray) -> list[Wires2D]:
    """``held_back`` with gradient-boosted trees (bench/seg_boost.py) in place of the
    logistic regression: the non-linear stage the issue asked to try, on the same folds."""
    from seg_boost import fit_boosted

    from process.seg_confidence import FEATURES

    out: list[Wires2D | None] = [None] * len(items)
    for g in np.unique(groups):
        train = [it for it, gi in zip(items, groups) if gi != g]
        model = fit_boosted(*_rows(train), FEATURES, _weights(train))
        for i in np.flatnonzero(groups == g):
            out[i] = _scored(items[i], model)
    return out  # type: ignore[return-value]


def _scored(item: dict, model) -> Wires2D:
    wires = item["wires"]
    new = [dataclasses.replace(wi, confidence=float(p)) for wi, p in
           zip(wires.wires, model.probability([wi.extra["features"] for wi in wires.wires]))]
    return dataclasses.replace(wires, wires=new)


def objective(photos: list[Photo], preds: list[Wires2D]) -> float:
    """One number to choose the detector by: the mean over the data sets of F at the report
    threshold (TTPLA: F of cables found and curves on a cable)."""
    fs = []
    for r in report(photos, preds, REPORT_THRESHOLD, ods=False).values():
        if "found" in r:
            rec = r["found"] / max(1, r["labelled"])
            prec = 1.0 - r["off"] / r["curves"] if r["curves"] else 0.0
            fs.append(2 * rec * prec / (rec + prec) if rec + prec > 0 else 0.0)
        else:
            fs.append(r["fixed"].f1)
    return float(np.mean(fs))


def nested_detector(by_setting: dict[str, list[dict]], groups: np.ndarray
                    ) -> tuple[list[Wires2D], dict[int, tuple[str, dict[str, float]]]]:
    """Held-back predictions where each outer fold also chose the detector setting on its
    training folds only: every setting's classifier is cross-validated inside those folds
    (inner 4-fold, fixed penalty ``L2`` for speed), the best ``objective`` wins, and the
    fold is scored by that setting's detector and a classifier fitted on all its training
    folds (penalty chosen inside them)."""
    n = len(groups)
    out: list[Wires2D | None] = [None] * n
    chosen: dict[int, tuple[str, dict[str, float]]] = {}
    for g in np.unique(groups):
        tr = np.flatnonzero(groups != g)
        scores = {}
        for name, items in by_setting.items():
            train = [items[i] for i in tr]
            inner = held_back(train, folds_of(train, 4), L2)
            scores[name] = objective([it["photo"] for it in train], inner)
        best = max(scores, key=lambda k: scores[k])
        chosen[int(g)] = (best, scores)
        items = by_setting[best]
        train = [items[i] for i in tr]
        model = _fit(train, choose_l2(train))
        for i in np.flatnonzero(groups == g):
            out[i] = _scored(items[i], model)
    return out, chosen  # type: ignore[return-value]


def report(photos: list[Photo], preds: list[Wires2D], threshold: float, ods: bool = True
           ) -> dict[str, dict]:
    """Per data set: ODS (``ods``) and fixed-threshold P/R/F; TTPLA cables found and curves
    off."""
    out: dict[str, dict] = {}
    for ds in sorted({p.dataset for p in photos}):
        idx = [i for i, p in enumerate(photos) if p.dataset == ds]
        two = photos[idx[0]].two_edges
        pairs = [(preds[i], photos[i].gt) for i in idx]
        row: dict = {}
        if ods or not photos[idx[0]].cables:  # the objective's term there: the cable count
            row["fixed"] = best_f1(pairs, np.array([threshold]), two)
            row["ods"] = best_f1(pairs, np.linspace(0.0, 0.95, 20), two) if ods \
                else row["fixed"]
        if photos[idx[0]].cables:  # TTPLA and the simulator: per cable, per curve
            found = labelled = curves = off = 0
            worst = 0
            for i in idx:
                kept = [w for w in preds[i].wires if w.confidence >= threshold]
                shown = dataclasses.replace(preds[i], wires=kept)
                found_i, off_i = ttpla_counts(photos[i], shown)
                found += found_i
                labelled += len(photos[i].cables)
                curves += len(kept)
                off += off_i
                worst = max(worst, off_i)
            row.update(found=found, labelled=labelled, curves=curves, off=off, worst_off=worst)
        out[ds] = row
    return out


def ttpla_counts(photo: Photo, wires: Wires2D) -> tuple[int, int]:
    """(cables found, curves off every cable) in one TTPLA photo."""
    tol = photo.tolerance_px
    pred = edges_map(wires, 0.0, two_edges=False)
    if pred.any():
        dpred = cv2.distanceTransform((~pred).astype(np.uint8), cv2.DIST_L2, 5)
        found = sum(int((dpred[c] <= tol).mean() >= CABLE_FOUND_FRAC) for c in photo.cables)
    else:
        found = 0
    dist = photo.truth_distance()
    off = sum(int(on_truth_frac(photo, dist, w.points_px, 0.0) < ON_WIRE_FRAC)
              for w in wires.wires)
    return found, off


def reliability(preds: list[Wires2D], bins: int = 10) -> list[tuple]:
    p = np.array([w.confidence for wires in preds for w in wires.wires])
    y = np.array([w.extra["on_truth"] >= ON_WIRE_FRAC for wires in preds for w in wires.wires],
                 float)
    rows = []
    edges = np.linspace(0, 1, bins + 1)
    for a, b in zip(edges[:-1], edges[1:]):
        m = (p >= a) & ((p < b) if b < 1 else (p <= b))
        if m.any():
            rows.append((a, b, int(m.sum()), float(p[m].mean()), float(y[m].mean())))
    brier = float(np.mean((p - y) ** 2)) if len(p) else float("nan")
    return rows + [("brier", brier)]


def print_table(title: str, scores: dict[str, dict], fixed: float = REPORT_THRESHOLD) -> None:
    print(f"\n{title}")
    print(f"{'data':9s} {'ODS P':>6s} {'R':>6s} {'F':>6s} {'thr':>5s} | {f'@{fixed:g} P':>6s} "
          f"{'R':>6s} {'F':>6s} | TTPLA cables found/labelled, curves (off any cable; worst photo)")
    for ds, r in scores.items():
        o, f = r["ods"], r["fixed"]
        line = (f"{ds:9s} {o.precision:6.3f} {o.recall:6.3f} {o.f1:6.3f} {o.threshold:5.2f} | "
                f"{f.precision:6.3f} {f.recall:6.3f} {f.f1:6.3f} |")
        if "found" in r:
            line += (f" {r['found']}/{r['labelled']}, {r['curves']} curves ({r['off']} off; "
                     f"worst {r['worst_off']})")
        print(line)


def simulated(seeds: tuple[int, ...], max_megapixels: float = 3.0
              ) -> dict[str, tuple[int, int, int, int]]:
    """Photos from the simulator's randomised scene family (sim/random_scene.py; seeds no
    fit has seen), one mid-survey photo per seed: per method (true wires in view, found
    within 2 px median, curves off every true wire, photos)."""
    from scipy.spatial import cKDTree

    from sim.random_scene import random_scene
    from sim.render import Renderer
    from sim.scene import cap_megapixels
    from sim.trajectory import Trajectory
    from sim.world import build_world
    from sim.world_flight import camera_model

    rows = {m: [0, 0, 0, 0] for m in METHODS}
    for seed in seeds:
        # wires as many px wide as at full size (at 3 MP they would be ~0.4 px otherwise)
        scene = cap_megapixels(random_scene(seed), max_megapixels, keep_wire_px=True)
        world = build_world(scene)
        camera = camera_model(scene)
        traj = Trajectory(world, scene.seed)
        t = traj.photo_times_s[len(traj.photo_times_s) // 2]
        pose = traj.camera_pose(t)
        img = Renderer(world, camera).render(pose)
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
            med = [[float(np.median(tr.query(w.points_px)[0])) for tr in truth] for w in found]
            rows[m][0] += len(truth)
            rows[m][1] += len({int(np.argmin(d)) for d in med if d and min(d) < 2.0})
            rows[m][2] += sum(1 for d in med if not d or min(d) >= 2.0)
            rows[m][3] += 1
    return {m: tuple(r) for m, r in rows.items()}


def speed() -> dict[str, dict[str, tuple[float, float]]]:
    """(wall seconds, CPU seconds of this process) per photo: the best of 2 runs."""
    src = cv2.imread(str(Path(load(("ttpla",))[0].path)))
    out: dict[str, dict[str, tuple[float, float]]] = {}
    for w, h in ((540, 360), (3840, 2160), (6000, 4000)):
        img = cv2.resize(src, (w, h), interpolation=cv2.INTER_CUBIC)
        out[f"{w}x{h}"] = {}
        for m in METHODS:
            runs = []
            for _ in range(2):
                t, c = time.perf_counter(), time.process_time()
                segment(img, SegmentConfig(method=m))
                runs.append((time.perf_counter() - t, time.process_time() - c))
            out[f"{w}x{h}"][m] = min(runs)
    return out


def ridge_overrides(pairs: list[str]) -> dict:
    """``KEY=VALUE`` strings as RidgeConfig overrides, each value parsed as its field's type."""
    fields = {f.name: f for f in dataclasses.fields(RidgeConfig)}
    out: dict = {}
    for pair in pairs:
        key, _, text = pair.partition("=")
        if key not in fields or not text:
            raise SystemExit(f"--ridge {pair}: expected KEY=VALUE with KEY one of "
                             f"{', '.join(fields)}")
        default = getattr(RidgeConfig(), key)
        if isinstance(default, bool):
            if text.lower() not in ("true", "false", "1", "0"):
                raise SystemExit(f"--ridge {pair}: {key} is true or false")
            out[key] = text.lower() in ("true", "1")
        elif isinstance(default, tuple):
            out[key] = tuple(float(v) for v in text.split(","))
        else:
            out[key] = type(default)(text)
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--folds", type=int, default=5)
    ap.add_argument("--no-speed", action="store_true")
    ap.add_argument("--no-paper", action="store_true", help="skip the paper method's scores")
    ap.add_argument("--sim", type=int, default=4, metavar="N",
                    help="photos from N random simulator scenes (0: none)")
    ap.add_argument("--sim-first-seed", type=int, default=1001)
    ap.add_argument("--no-sim-folds", action="store_true",
                    help="leave the simulator's renders (seeds < 1000) out of the fold sets")
    ap.add_argument("--detector-cv", action="store_true",
                    help="also choose the detector setting (DETECTOR_GRID) per outer fold on its "
                    "training folds (detects every photo once per setting; cached)")
    ap.add_argument("--boosted", action="store_true",
                    help="also score a non-linear classifier (gradient-boosted trees, "
                    "bench/seg_boost.py; not shipped) on the same held-back folds")
    ap.add_argument("--ridge", action="append", default=[], metavar="KEY=VALUE",
                    help="score this detector setting (a RidgeConfig field, e.g. "
                    "border_chord_length=True) in place of the shipped one; repeatable")
    ap.add_argument("--train", action="store_true",
                    help="fit the shipped classifier on all three sets, write "
                    "process/seg_confidence.json")
    args = ap.parse_args()
    photos = load(REAL + (() if args.no_sim_folds else ("sim",)))
    overrides = ridge_overrides(args.ridge)
    if overrides and args.train:
        raise SystemExit("--ridge and --train: the shipped model is fitted on the shipped "
                         "detector's curves only")
    items = candidates(photos, overrides or None)
    if overrides:
        print(f"detector setting: {overrides} (not the shipped RidgeConfig)")
    print(PROVENANCE)
    print(EARLIER_ROUNDS)
    heuristic = [dataclasses.replace(it["wires"], wires=[
        dataclasses.replace(w, confidence=w.extra["heuristic"]) for w in it["wires"].wires
        if w.length_px >= RidgeConfig().fallback_min_length_frac * np.hypot(
            it["wires"].width, it["wires"].height)]) for it in items]
    print_table("default, classical fallback (heuristic score, classifier off; report at the "
                "old 0.11)", report(photos, heuristic, 0.11), 0.11)
    groups = folds_of(items, args.folds)
    preds = held_back(items, groups)
    print_table(f"default, held-back folds ({args.folds}-fold, each data set dealt round the "
                "folds)", report(photos, preds, REPORT_THRESHOLD))
    if args.boosted:
        print_table("gradient-boosted trees (depth 2, 150 rounds, rate 0.1: textbook values, "
                    "not tuned; the same features, weights and held-back folds; not shipped)",
                    report(photos, held_back_boosted(items, groups), REPORT_THRESHOLD))
    if args.detector_cv:
        by_setting = {name: items if not ov else candidates(photos, ov)
                      for name, ov in DETECTOR_GRID.items()}
        nested, chosen = nested_detector(by_setting, groups)
        print("\ndetector setting chosen per outer fold on its training folds only (inner "
              "4-fold objective: mean F at 0.5 over the data sets)")
        for g, (best, sc) in chosen.items():
            print(f"  fold {g}: {best:12s} " + "  ".join(f"{k} {v:.3f}" for k, v in sc.items()))
        print_table("default, held-back folds, detector setting AND classifier chosen on the "
                    "training folds (the figure to trust)", report(photos, nested,
                                                                   REPORT_THRESHOLD))
        whole = {name: objective(photos, held_back(its, groups, L2))
                 for name, its in by_setting.items()}
        print("  all sets (what the shipped default is chosen on): " +
              "  ".join(f"{k} {v:.3f}" for k, v in whole.items()) +
              f" -> {max(whole, key=lambda k: whole[k])}")
        for g in np.unique(groups):
            print(f"  fold {g} scored with: {chosen[int(g)][0]}")
    f0 = np.flatnonzero(groups == 0)
    print_table("default (shipped detector), fold 0 alone (the local normalisation and the "
                "outer_ratio/side_sat/side_texture/width_cv features were designed looking at "
                "all 8 TTPLA photos, fold 0 among them)",
                report([photos[i] for i in f0], [preds[i] for i in f0], REPORT_THRESHOLD))
    trusted = nested if args.detector_cv else preds
    print("\nreliability on the held-back folds" + (" (detector and classifier chosen there)"
          if args.detector_cv else "") + " (confidence bin: curves, mean confidence, "
          "fraction that are wires)")
    for r in reliability(trusted):
        if r[0] == "brier":
            print(f"  Brier score {r[1]:.3f}")
        else:
            print(f"  {r[0]:.1f}-{r[1]:.1f}: {r[2]:5d}  {r[3]:.2f}  {r[4]:.2f}")
    names = sorted({it["photo"].dataset for it in items})
    ds_groups = np.array([names.index(it["photo"].dataset) for it in items])
    print_table("default, each data set left out of training altogether",
                report(photos, held_back(items, ds_groups), REPORT_THRESHOLD))
    if not args.no_paper:
        paper = [segment(p.image(), SegmentConfig(method="paper")) for p in photos]
        print_table("paper (nothing fitted; confidence = track length / width)",
                    report(photos, paper, 0.0), 0.0)
    if args.sim:
        seeds = tuple(range(args.sim_first_seed, args.sim_first_seed + args.sim))
        print(f"\nsimulator, randomised scene family (sim world --random), seeds {seeds[0]}-"
              f"{seeds[-1]}, one photo each at <= 3 MP (wires kept as wide in px as at full size); "
              "no fit saw them")
        for m, (true, found, false, n) in simulated(seeds).items():
            print(f"{m:10s} wires in view {true}, found {found}, curves off every wire {false}"
                  f" ({n} photos)")
    secs = {ds: np.mean([it["seconds"] for it in items if it["photo"].dataset == ds])
            for ds in dict.fromkeys(p.dataset for p in photos)}
    print("\ncandidate detection, mean seconds per photo: " +
          ", ".join(f"{k} {v:.2f}" for k, v in secs.items()))
    if not args.no_speed:
        import os

        print(f"\nseconds per photo, wall (CPU), best of 2 (one TTPLA photo resized; 2 cores "
              f"shared by other work: load average {os.getloadavg()[0]:.1f})")
        for size, row in speed().items():
            print(f"{size:10s} " + "  ".join(f"{m} {row[m][0]:6.2f} ({row[m][1]:5.2f})"
                                            for m in METHODS))
    if args.train:
        y = _rows(items)[1]
        l2 = choose_l2(items)
        meta = {"trained_on": "PLD-UAV PLDM test (50), mendeley-pl (80; CC BY 4.0), TTPLA "
                "samples (8; Apache-2.0)" + ("" if args.no_sim_folds else
                f", simulator renders (sim world --random, seeds {SIM_SEEDS[0]}-"
                f"{SIM_SEEDS[-1]})") + ": every candidate curve, label = half its points "
                "within 0.0075 x diagonal of the truth; each data set weighted alike",
                "by": "bench/segmentation.py --train", "l2": l2, "curves": len(y),
                "wires": int(y.sum())}
        model = _fit(items, l2, meta)
        MODEL_PATH.write_text(json.dumps(model.to_json(), indent=1) + "\n")
        print(f"\nwrote {MODEL_PATH} ({len(y)} curves, {int(y.sum())} wires, L2 {l2})")


if __name__ == "__main__":
    main()

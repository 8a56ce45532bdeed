"""Does the chain hold on flights it was not tuned on? A fresh-seed bench over the scene family.

    python bench/generalise.py --seeds 1000-1029 [--max-megapixels MP] [--timeout S] [--keep DIR]

Per visible wire it also says where the chain lost it ("lost at"): not seen as a curve
(the photo's Wire2D curves against the truth projected with the true camera), no group of
the association joining its curves, dropped by one of the checks of
``process/reconstruct.py``, or fitted / judged / scored away (``STAGE_HELP``).

Per seed: draw the scene (``sim/random_scene.py``), simulate it (``sim world``), run
``wirescan process`` on the log in a child process (so a crash or a hang of one seed
never stops the bench), score the result against truth.json (``sim/score.py``) and
print one row at once. Then a summary: wire recall, extras per flight, the
distribution of the per-flight medians, the issue's "done when" checks and the
failures by category.

Tuning may look at seeds below 1000 only; the table README quotes is seeds >= 1000.
Full size by default (what README quotes); ``--max-megapixels`` for quick runs.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import subprocess
import sys
import tempfile
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from process.camera_model import CameraModel, Pose
from process.reconstruct import STAGES_FILE
from sim.random_scene import random_draw
from sim.scene import cap_megapixels, scene_to_dict
from sim.score import score
from sim.truth import in_view, visible_runs
from sim.world_flight import simulate_world_flight

TUNING_SEEDS_BELOW = 1000
MIN_PHOTOS = 3  # a wire counts as visible when it is in at least this many photos
RTK_MEDIAN_M = 0.10  # the "done when" bounds
GNSS_REL_SHARE = 0.01
GNSS_SAG_M = 0.10


@dataclass
class Row:
    seed: int
    flight: str = "-"
    priors: str = "-"
    megapixels: float = 0.0
    photos: int = 0
    wires: int = 0
    visible: int = 0  # wires in >= MIN_PHOTOS photos
    found: int = 0  # of those, matched by a reconstructed wire
    extra: int = 0
    median_m: float | None = None
    p95_m: float | None = None
    rel_median_m: float | None = None  # after removing the priors' common rigid error
    rel_p95_m: float | None = None
    distance_m: float | None = None  # median camera-to-wire distance
    sag_err_m: float | None = None
    depth_err_pct: float | None = None
    seconds: dict[str, float] = field(default_factory=dict)
    failure: str = ""  # category: reason
    warnings: int = 0
    # per true wire visible in >= MIN_PHOTOS photos: the stage where it was lost
    lost: dict[int, str] = field(default_factory=dict)
    # of those lost at a check, the ones whose group held another wire's curves too
    mixed: set[int] = field(default_factory=set)

    @property
    def rel_share(self) -> float | None:
        if self.rel_median_m is None or not self.distance_m:
            return None
        return self.rel_median_m / self.distance_m


def _f(v: float | None, fmt: str = "{:.3f}") -> str:
    return "-" if v is None or (isinstance(v, float) and not np.isfinite(v)) else fmt.format(v)


HEADER = (f"{'seed':>5s} {'flight':9s} {'priors':9s} {'MP':>5s} {'ph':>3s} {'wires':>5s} "
          f"{'vis3':>4s} {'found':>5s} {'extra':>5s} {'med_m':>6s} {'p95_m':>6s} {'rel_m':>6s} "
          f"{'rp95_m':>6s} {'rel%':>6s} {'sag_m':>6s} {'depth%':>6s} {'sim_s':>6s} {'seg_s':>6s} "
          f"{'sfm_s':>6s} {'asc_s':>6s} {'opt_s':>6s} {'tot_s':>6s}  failure")


def format_row(r: Row) -> str:
    s = r.seconds
    return (f"{r.seed:5d} {r.flight:9s} {r.priors:9s} {r.megapixels:5.1f} {r.photos:3d} "
            f"{r.wires:5d} {r.visible:4d} {r.found:5d} {r.extra:5d} {_f(r.median_m):>6s} "
            f"{_f(r.p95_m):>6s} {_f(r.rel_median_m):>6s} {_f(r.rel_p95_m):>6s} "
            f"{_f(None if r.rel_share is None else 100 * r.rel_share, '{:.2f}'):>6s} "
            f"{_f(r.sag_err_m):>6s} {_f(r.depth_err_pct, '{:.2f}'):>6s} "
            + " ".join(f"{_f(s.get(k), '{:.0f}'):>6s}" for k in
                       ("render", "segmentation", "sfm", "association", "optimization",
                        "total"))
            + (f"  {r.failure}" if r.failure else ""))


def format_lost(r: Row) -> str:
    """One line: how many of the row's visible wires were lost at each stage (and which)."""
    by: dict[str, list[int]] = {}
    for wid, stage in sorted(r.lost.items()):
        by.setdefault(stage, []).append(wid)
    def mixed(k: str) -> str:
        m = [w for w in by[k] if w in r.mixed]
        return f"; mixed {','.join(map(str, m))}" if m else ""

    parts = [f"{k} {len(by[k])} ({','.join(map(str, by[k]))}{mixed(k)})"
             for k in ("found",) + LOST_ORDER if k in by]
    return f"      lost at: {'; '.join(parts) if parts else '-'}"


def visible_in_photos(truth: dict, min_photos: int = MIN_PHOTOS) -> set[int]:
    """Ids of the true wires that at least ``min_photos`` photos see (>= 20 samples in
    the frame, as truth.json's ``visible_wire_ids`` counts them)."""
    counts: dict[int, int] = {}
    for p in truth["photos"]:
        for i in p["visible_wire_ids"]:
            counts[i] = counts.get(i, 0) + 1
    return {i for i, n in counts.items() if n >= min_photos}


def camera_to_wire_m(truth: dict) -> float:
    """Median over the photos of the distance from the camera to the nearest visible wire."""
    wires = {w["id"]: np.asarray(w["points_enu_m"]) for w in truth["wires"]}
    d = []
    for p in truth["photos"]:
        c = np.asarray(p["position_enu_m"])
        near = [np.min(np.linalg.norm(wires[i] - c, axis=1)) for i in p["visible_wire_ids"]]
        if near:
            d.append(min(near))
    return float(np.median(d)) if d else float("nan")


# --- where a wire was lost --------------------------------------------------------------
# The stages in the order the chain runs them (process/track_checks.py: checked_tracks and
# what follows), each with the label a wire lost there gets.
STAGES = ("segmentation", "association", "ground", "non_parallel", "unchecked",
          "contradicted", "fit", "plausibility", "score")
STAGE_HELP = {
    "segmentation": "seen as a 2D curve in < 2 photos",
    "seg<3": "seen as a 2D curve in exactly 2 photos (a wire needs 3 to be checked)",
    "association": "curves in >= 2 photos, no group joins 2 of them",
    "assoc<3": "curves in >= 3 photos, the best group joins only 2",
    "ground": "its group dropped as a ground structure (_drop_ground_structures)",
    "non_parallel": "dropped by _drop_non_parallel (azimuth, residual, height, strays)",
    "unchecked": "its track kept < 3 photos (_drop_unchecked)",
    "contradicted": "withheld: more photos look at its place and show no curve there than "
                    "show it (_drop_contradicted)",
    "fit": "its track placed no points (fit_wire)",
    "plausibility": "in doubtful_wires (process/plausibility.py)",
    "score": "reconstructed, but further than the match distance from the true wire",
    "bundle": "a bundle's sub-conductor whose curves show a sibling too (one wire in the photos)",
    "found": "found",
    "no_run": "the run ended without stages.json (crash, timeout)",
}
LOST_ORDER = ("bundle", "segmentation", "seg<3", "association", "assoc<3", "ground", "non_parallel",
              "unchecked", "contradicted", "fit", "plausibility", "score", "no_run")
# a curve point counts as on the true wire within the wire's own image width plus this
# many px: the ridge detector places a centre line within ~1 px on a clean render (it is
# subpixel), doubled for JPEG, blur and antialiasing; not tuned on any seed
CURVE_SLACK_PX = 2.0
# a curve belongs to a wire when at least this share of its points lie on it
CURVE_ON_WIRE_SHARE = 0.5
# a photo sees the wire as a curve when its curves cover at least this share of the wire's
# in-frame length: the association's own overlap test (AssociationConfig.min_overlap) asks
# 0.15 of the shorter curve; a little more, so that a wire counted as detected can be joined
DETECTED_COVER = 0.25


def _projected_wire(model: CameraModel, pose: Pose, points_enu: np.ndarray
                    ) -> list[np.ndarray]:
    """The true wire in one photo: its in-view runs, densified to <= 1 px steps."""
    inside = in_view(model, pose, points_enu)
    uv, _ = model.project(pose, points_enu)
    out = []
    for r in visible_runs(uv, inside):
        seg = np.linalg.norm(np.diff(r, axis=0), axis=1)
        arc = np.concatenate([[0.0], np.cumsum(seg)])
        at = np.linspace(0.0, arc[-1], max(2, int(np.ceil(arc[-1])) + 1))
        out.append(np.column_stack([np.interp(at, arc, r[:, 0]), np.interp(at, arc, r[:, 1])]))
    return out


def wire_detections(truth: dict, curves: list[dict], wire_ids: set[int]
                    ) -> dict[int, dict[int, set[int]]]:
    """Per true wire: for each photo whose curves cover >= DETECTED_COVER of its in-frame
    length, the ids of the Wire2D curves that lie on it (>= CURVE_ON_WIRE_SHARE of their
    points within the wire's image width + CURVE_SLACK_PX of the truth projected with the
    true camera)."""
    cam = truth["camera"]
    model = CameraModel(cam["width"], cam["height"], np.array(cam["K"]).reshape(3, 3),
                        np.array(cam["D"]))
    by_seq: dict[int, list[dict]] = {}
    for cv in curves:
        by_seq.setdefault(int(cv["seq"]), []).append(cv)
    wires = {w["id"]: w for w in truth["wires"] if w["id"] in wire_ids}
    out: dict[int, dict[int, set[int]]] = {i: {} for i in wires}
    spread_m = {i: _bundle_spread_m(w, truth["wires"]) for i, w in wires.items()}
    for p in truth["photos"]:
        seq = int(p["seq"])
        pose = Pose.from_quat(p["q_enu_camera_xyzw"], p["position_enu_m"])
        for wid in set(p["visible_wire_ids"]) & set(wires):
            pts = np.asarray(wires[wid]["points_enu_m"], float)
            runs = _projected_wire(model, pose, pts)
            if not runs or not by_seq.get(seq):
                continue
            line = np.vstack(runs)
            depth = pose.to_camera(pts)[:, 2]
            depth = depth[depth > 0]
            # a bundle shown as one thick curve: its centre line lies up to the bundle's
            # spread off each sub-conductor
            width_px = model.focal_px * (wires[wid]["diameter_m"] + spread_m[wid]) / float(
                np.median(depth))
            tol = width_px + CURVE_SLACK_PX
            tree = cKDTree(line)
            covered = np.zeros(len(line), bool)
            ids = set()
            for cv in by_seq[seq]:
                cp = np.asarray(cv["points_px"], float)
                d, _ = tree.query(cp)
                if np.mean(d <= tol) < CURVE_ON_WIRE_SHARE:
                    continue
                ids.add(int(cv["id"]))
                for j in cKDTree(cp).query_ball_point(line, tol, return_length=True
                                                      ).nonzero()[0]:
                    covered[j] = True
            if ids and covered.mean() >= DETECTED_COVER:
                out[wid][seq] = ids
    return out


def _bundle_spread_m(w: dict, all_wires: list[dict]) -> float:
    """How far (m) the furthest other sub-conductor of ``w``'s bundle runs from it (0 for a
    single conductor)."""
    pts = np.asarray(w["points_enu_m"], float)
    tree = cKDTree(pts)
    far = 0.0
    for x in all_wires:
        if x["id"] != w["id"] and x["span"] == w["span"] and x["index"] == w["index"] \
                and x["kind"] == w["kind"]:
            far = max(far, float(np.median(tree.query(np.asarray(x["points_enu_m"]))[0])))
    return far


def _best_group(groups: list, det: dict[int, set[int]]) -> tuple[int, int]:
    """The group joining most photos of a wire's curves: (its index, those photos)."""
    best, best_n = -1, 0
    for gi, g in enumerate(groups):
        n = len({s for s, i in g if i in det.get(s, ())})
        if n > best_n:
            best, best_n = gi, n
    return best, best_n


def lost_at(truth: dict, stages: dict | None, curves: list[dict] | None, rec: dict | None,
            matched: set[int], visible: set[int]) -> dict[int, str]:
    """Per visible true wire the stage where it was lost (STAGE_HELP), or "found"."""
    if stages is None or curves is None:
        return {i: ("found" if i in matched else "no_run") for i in visible}
    det = wire_detections(truth, curves, visible)
    doubtful = {int(w["id"]) for w in (rec or {}).get("doubtful_wires", [])}
    out = {}
    for wid in sorted(visible):
        d = det[wid]
        if wid in matched:
            out[wid] = "found"
            continue
        if len(d) < 2:
            out[wid] = "segmentation"
            continue
        label = None
        for stage in ("association", "ground", "non_parallel", "unchecked", "contradicted",
                      "wires"):
            if stage == "contradicted" and stage not in stages:  # a run before that check
                continue
            if stage not in stages:
                label = {"association": "association"}.get(stage, stage)
                break
            _, n = _best_group(stages[stage], d)
            if stage == "association" and n >= 2 and n < 3 <= len(d):
                label = "assoc<3"
                break
            if n < 2 or (stage in ("unchecked", "contradicted", "wires") and n < min(3, len(d))):
                label = {"wires": "fit"}.get(stage, stage)
                break
        if label is None:
            gi, _ = _best_group(stages["wires"], d)
            label = "plausibility" if gi in doubtful else "score"
        if len(d) == 2:  # no check can pass a wire seen in two photos
            label = "seg<3"
        if _merged_with_sibling(wid, d, det, truth, matched):
            label = "bundle"
        out[wid] = label
    return out


CHECK_BEFORE = {"ground": "association", "non_parallel": "ground", "unchecked": "non_parallel",
                "contradicted": "unchecked"}


def mixed_losses(truth: dict, stages: dict | None, curves: list[dict] | None,
                 lost: dict[int, str]) -> set[int]:
    """The wires lost at a check (CHECK_BEFORE) whose best group, as the check got it,
    held a curve that lies on another visible true wire and not on this one (a bundle's
    sub-conductors count as one wire): there the check dropped a mix of wires, which is an
    association failure, not a true wire dropped. Clutter curves (on no true wire) do
    not count as mixing."""
    if stages is None or curves is None:
        return set()
    checked = {w for w, st in lost.items() if st in CHECK_BEFORE}
    if not checked:
        return set()
    det = wire_detections(truth, curves, set(lost))
    by_id = {w["id"]: w for w in truth["wires"]}

    def bundle(w: int) -> tuple:
        x = by_id[w]
        return x["span"], x["index"], x["kind"]

    out = set()
    for wid in checked:
        before = stages.get(CHECK_BEFORE[lost[wid]])
        if not before:
            continue
        gi, _ = _best_group(before, det[wid])
        own = {(s, i) for o in det if bundle(o) == bundle(wid) for s, ids in det[o].items()
               for i in ids}
        other = {(s, i) for o in det if bundle(o) != bundle(wid) for s, ids in det[o].items()
                 for i in ids}
        if gi >= 0 and any(tuple(m) in other and tuple(m) not in own for m in before[gi]):
            out.add(wid)
    return out


def _merged_with_sibling(wid: int, det: dict[int, set[int]],
                        all_det: dict[int, dict[int, set[int]]], truth: dict,
                        matched: set[int]) -> bool:
    """Whether the curves that show a bundle's sub-conductor show another sub-conductor of
    the same bundle too, in most photos: the photos show the bundle as one wire, and one
    reconstructed wire cannot match two true ones. (With ``--keep-wire-px`` at 1 MP the
    sub-conductors grow ~5x while their 0.3-0.45 m spacing does not: random-4's 0.15 m
    wires 0.3 m apart merge at 1 MP, and are ~70 px apart at full size.) A bundle that
    was lost as a whole carries its stage on its lowest merged sub-conductor (the others
    say "bundle"): each is counted once."""
    w = next(x for x in truth["wires"] if x["id"] == wid)
    sibs = [x["id"] for x in truth["wires"] if x["id"] != wid and x["span"] == w["span"]
            and x["index"] == w["index"] and x["kind"] == w["kind"] and x["id"] in all_det]
    for sid in sibs:
        shared = sum(bool(ids & all_det[sid].get(seq, set())) for seq, ids in det.items())
        if shared >= max(2, 0.5 * len(det)) and (sid in matched or sid < wid):
            return True
    return False


def _read_stages(result: Path) -> tuple[dict | None, list[dict] | None]:
    work = result / "work"
    try:
        stages = json.loads((work / STAGES_FILE).read_text())
    except (OSError, ValueError):
        return None, None
    try:
        z = np.load(work / "association_input.npz")
        curves = json.loads(str(z["curves"]))
    except (OSError, ValueError, KeyError):
        return stages, None
    return stages, curves


def _category(stderr: str, code: int | None) -> str:
    line = next((ln for ln in reversed(stderr.strip().splitlines()) if ln.strip()), "")
    text = line.lower()
    if code is None:
        return "timeout: " + line
    if code < 0:
        return f"killed (signal {-code})"
    if "internal error" in text or code not in (1, 2):
        return f"crash (exit {code}): " + line
    for key, cat in (("no wire found", "no wire"), ("overlap", "no overlap"),
                     ("structure from motion", "sfm"), ("sfm", "sfm"),
                     ("photo", "photos")):
        if key in text:
            return f"{cat}: {line}"
    return f"refused (exit {code}): {line}"


def process_command(log: Path, result: Path,
                    ridge_percentiles: tuple[float, float] | None = None) -> list[str]:
    """``wirescan process`` in a child process; with ``ridge_percentiles`` (low, high) the
    ridge segmentation's hysteresis percentiles replace its defaults for that run (the
    CLI has no option for them: the child sets them on the ProcessConfig's default
    segmentation before it parses its arguments)."""
    args = ["process", str(log), "-o", str(result)]
    if ridge_percentiles is None:
        return [sys.executable, "-m", "capture.cli", *args]
    low, high = ridge_percentiles
    code = ("import functools, sys; import process.reconstruct as r; "
            f"r.RidgeConfig = functools.partial(r.RidgeConfig, low_percentile={low!r}, "
            f"high_percentile={high!r}); from capture.cli import main; "
            f"sys.exit(main({args!r}))")
    return [sys.executable, "-c", code]


def run_seed(seed: int, max_mp: float | None, timeout_s: float, keep: Path | None,
             keep_wire_px: bool = False,
             ridge_percentiles: tuple[float, float] | None = None) -> Row:
    row = Row(seed)
    with tempfile.TemporaryDirectory() as tmp:
        out = (keep / f"seed-{seed}") if keep else Path(tmp)
        out.mkdir(parents=True, exist_ok=True)
        scene, kinds = random_draw(seed)
        scene = cap_megapixels(scene, max_mp, keep_wire_px=keep_wire_px)
        row.priors, row.flight = str(kinds["priors"]), str(kinds["flight"])
        row.megapixels = scene.camera.width * scene.camera.height / 1e6
        t = time.monotonic()
        # a kept folder's flight is used again when it was drawn from the same scene
        key = hashlib.sha1(json.dumps(scene_to_dict(scene), sort_keys=True, default=str)
                           .encode()).hexdigest()
        key_file, log, truth_path = (out / "sim" / "scene.key", out / "sim" / "flight.mcap",
                                     out / "sim" / "truth.json")
        reuse = (keep is not None and log.exists() and truth_path.exists()
                 and key_file.exists() and key_file.read_text() == key)
        if not reuse:
            try:
                log, truth_path = simulate_world_flight(scene, out / "sim",
                                                        progress=lambda s: None)
            except Exception as exc:  # a simulator bug: say which seed, go on
                row.failure = f"sim crash: {type(exc).__name__}: {exc}"
                traceback.print_exc(file=sys.stderr)
                return row
            key_file.write_text(key)
            row.seconds["render"] = time.monotonic() - t
        truth = json.loads(truth_path.read_text())
        row.photos = len(truth["photos"])
        row.wires = len(truth["wires"])
        visible = visible_in_photos(truth)
        row.visible = len(visible)
        row.distance_m = camera_to_wire_m(truth)
        result = out / "result"
        for stale in (result / "reconstruction.json", result / "work" / STAGES_FILE):
            stale.unlink(missing_ok=True)  # a kept folder: the last run's result is not this one's
        cmd = process_command(log, result, ridge_percentiles)
        try:
            done = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s,
                                  check=False)
            code, stderr = done.returncode, done.stderr
        except subprocess.TimeoutExpired as exc:
            code = None
            stderr = (exc.stderr.decode() if isinstance(exc.stderr, bytes) else exc.stderr) or ""
            stderr += f"\nno result after {timeout_s:.0f} s"
        rec_path = result / "reconstruction.json"
        stages, curves = _read_stages(result)
        if code != 0 or not rec_path.exists():
            row.failure = _category(stderr, code)
            row.lost = lost_at(truth, stages, curves, None, set(), visible)
            row.mixed = mixed_losses(truth, stages, curves, row.lost)
            return row
        rec = json.loads(rec_path.read_text())
        row.seconds.update(rec.get("metrics", {}).get("seconds", {}))
        row.warnings = len(rec.get("warnings", []))
        s = score(rec, truth)
        matched = [w for w in s.wires if w.rec_id is not None]
        row.found = sum(w.true_id in visible for w in matched)
        row.extra = s.extra_wires
        row.lost = lost_at(truth, stages, curves, rec, {w.true_id for w in matched}, visible)
        row.mixed = mixed_losses(truth, stages, curves, row.lost)
        if matched:
            d = np.concatenate([w.distances_m for w in matched])
            row.median_m, row.p95_m = float(np.median(d)), float(np.percentile(d, 95))
            rel = [w.rel_distances_m for w in matched if w.rel_distances_m is not None]
            if rel:
                r = np.concatenate(rel)
                row.rel_median_m, row.rel_p95_m = float(np.median(r)), float(np.percentile(r,
                                                                                           95))
            sag = [w.sag_err_m for w in matched if w.sag_err_m is not None]
            row.sag_err_m = float(np.median(sag)) if sag else None
            row.depth_err_pct = float(np.median([100 * w.depth_err_rel for w in matched]))
        elif row.visible:
            row.failure = f"no wire matched ({len(rec.get('wires', []))} reconstructed)"
    return row


def summary(rows: list[Row]) -> str:
    lines = ["", f"Summary over {len(rows)} flights"]
    visible = sum(r.visible for r in rows)
    found = sum(r.found for r in rows)
    lines.append(f"  wire recall (found / visible in >= {MIN_PHOTOS} photos): {found}/{visible}"
                 f" = {_f(found / visible if visible else None, '{:.1%}')}  (goal >= 95%)")
    lines.append(f"  extra wires per flight: {_f(np.mean([r.extra for r in rows]), '{:.2f}')}"
                 f"  (goal <= 0.1)")
    meds = [r.median_m for r in rows if r.median_m is not None]
    if meds:
        q = np.percentile(meds, [0, 25, 50, 75, 100])
        lines.append("  per-flight median 3D error (m): min {:.3f}  p25 {:.3f}  median {:.3f}  "
                     "p75 {:.3f}  max {:.3f}".format(*q))
    rtk = [r for r in rows if r.priors == "rtk_fixed"]
    if rtk:
        ok = sum(r.median_m is not None and r.median_m <= RTK_MEDIAN_M for r in rtk)
        lines.append(f"  RTK fixed: median <= {RTK_MEDIAN_M} m in {ok}/{len(rtk)} flights "
                     f"(goal >= 90%)")
    gnss = [r for r in rows if r.priors == "gnss"]
    if gnss:
        ok = sum(r.rel_share is not None and r.rel_share <= GNSS_REL_SHARE for r in gnss)
        sag = sum(r.sag_err_m is not None and r.sag_err_m <= GNSS_SAG_M for r in gnss)
        lines.append(f"  standalone GNSS: relative error <= {GNSS_REL_SHARE:.0%} of the "
                     f"camera-to-wire distance in {ok}/{len(gnss)}, sag error <= {GNSS_SAG_M} m "
                     f"in {sag}/{len(gnss)}")
    total: dict[str, int] = {}
    for r in rows:
        for stage in r.lost.values():
            total[stage] = total.get(stage, 0) + 1
    if total:
        n = sum(total.values())
        lines.append(f"  where the {n} visible wires ended (stage: count, what it means):")
        for k in ("found",) + LOST_ORDER:
            if k in total:
                mixed = sum(w in r.mixed for r in rows for w, st in r.lost.items() if st == k)
                lines.append(f"    {k:13s} {total[k]:3d}  {total[k] / n:6.1%}  {STAGE_HELP[k]}"
                             + (f" ({mixed} of them in a group mixed with another wire's "
                                "curves)" if mixed else ""))
    failures: dict[str, list[int]] = {}
    for r in rows:
        if r.failure:
            failures.setdefault(r.failure.split(":")[0], []).append(r.seed)
    lines.append("  failures by category: " + ("none" if not failures else "; ".join(
        f"{k}: {len(v)} (seeds {', '.join(map(str, v))})" for k, v in sorted(failures.items()))))
    return "\n".join(lines)


def parse_seeds(text: str) -> list[int]:
    seeds: list[int] = []
    for part in text.split(","):
        a, _, b = part.partition("-")
        seeds += list(range(int(a), int(b or a) + 1))
    return seeds


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", required=True, help="e.g. 1000-1029 or 1000,1004-1006")
    ap.add_argument("--max-megapixels", type=float, default=None,
                    help="scale the photos down (default: full size, what README quotes)")
    ap.add_argument("--keep-wire-px", action="store_true",
                    help="with --max-megapixels: wires as many pixels wide as at full size")
    ap.add_argument("--timeout", type=float, default=3600.0, help="per process run (s)")
    ap.add_argument("--keep", type=Path, default=None,
                    help="keep every seed's files here; a seed's flight kept there from the "
                    "same scene is used again (not rendered), and SfM reuses its features "
                    "and matches")
    ap.add_argument("--ridge-percentiles", default=None, metavar="LOW,HIGH",
                    help="the ridge segmentation's hysteresis percentiles for this run "
                    "(default: RidgeConfig's); e.g. 90,98 to compare settings on the 3D chain")
    args = ap.parse_args()
    ridge = (tuple(float(v) for v in args.ridge_percentiles.split(","))
             if args.ridge_percentiles else None)
    if ridge is not None and len(ridge) != 2:
        ap.error("--ridge-percentiles: two numbers, LOW,HIGH")
    seeds = parse_seeds(args.seeds)
    tuning = [s for s in seeds if s < TUNING_SEEDS_BELOW]
    size = f"at most {args.max_megapixels:g} MP" if args.max_megapixels else "full size"
    if args.max_megapixels and args.keep_wire_px:
        size += " (wires as many px wide as at full size)"
    print(f"Fresh-seed bench: seeds {args.seeds}, photos {size}. Tuning may look at seeds "
          f"< {TUNING_SEEDS_BELOW} only; the README table is seeds >= {TUNING_SEEDS_BELOW}"
          + (f" (THIS RUN HAS {len(tuning)} TUNING SEEDS: not for the README)" if tuning
             else " (this run: none below)")
          + (f"; ridge hysteresis percentiles {ridge[0]:g}/{ridge[1]:g}" if ridge else ""))
    print("vis3: wires in >= 3 photos; med/p95: all matched points' distance to the true wire; "
          "rel: the same after removing the cameras' common rigid error; rel%: rel_m over the "
          "camera-to-wire distance")
    print(HEADER, flush=True)
    rows = []
    for seed in seeds:
        try:
            row = run_seed(seed, args.max_megapixels, args.timeout, args.keep,
                           args.keep_wire_px, ridge)
        except Exception as exc:  # the bench itself: still one row, go on
            row = Row(seed, failure=f"bench crash: {type(exc).__name__}: {exc}")
            traceback.print_exc(file=sys.stderr)
        rows.append(row)
        print(format_row(row), flush=True)
        print(format_lost(row), flush=True)
    print(summary(rows))


if __name__ == "__main__":
    main()

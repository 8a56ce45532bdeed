"""Does the chain hold on flights it was not tuned on? A fresh-seed bench over the scene family.

    python bench/generalise.py --seeds 1000-1029 [--max-megapixels MP] [--timeout S] [--keep DIR]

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
import json
import subprocess
import sys
import tempfile
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from sim.random_scene import random_draw
from sim.scene import cap_megapixels
from sim.score import score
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


def run_seed(seed: int, max_mp: float | None, timeout_s: float, keep: Path | None,
             keep_wire_px: bool = False) -> Row:
    row = Row(seed)
    with tempfile.TemporaryDirectory() as tmp:
        out = (keep / f"seed-{seed}") if keep else Path(tmp)
        out.mkdir(parents=True, exist_ok=True)
        scene, kinds = random_draw(seed)
        scene = cap_megapixels(scene, max_mp, keep_wire_px=keep_wire_px)
        row.priors, row.flight = str(kinds["priors"]), str(kinds["flight"])
        row.megapixels = scene.camera.width * scene.camera.height / 1e6
        t = time.monotonic()
        try:
            log, truth_path = simulate_world_flight(scene, out / "sim", progress=lambda s: None)
        except Exception as exc:  # a simulator bug: say which seed, go on
            row.failure = f"sim crash: {type(exc).__name__}: {exc}"
            traceback.print_exc(file=sys.stderr)
            return row
        row.seconds["render"] = time.monotonic() - t
        truth = json.loads(truth_path.read_text())
        row.photos = len(truth["photos"])
        row.wires = len(truth["wires"])
        visible = visible_in_photos(truth)
        row.visible = len(visible)
        row.distance_m = camera_to_wire_m(truth)
        result = out / "result"
        cmd = [sys.executable, "-m", "capture.cli", "process", str(log), "-o", str(result)]
        try:
            done = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s,
                                  check=False)
            code, stderr = done.returncode, done.stderr
        except subprocess.TimeoutExpired as exc:
            code = None
            stderr = (exc.stderr.decode() if isinstance(exc.stderr, bytes) else exc.stderr) or ""
            stderr += f"\nno result after {timeout_s:.0f} s"
        rec_path = result / "reconstruction.json"
        if code != 0 or not rec_path.exists():
            row.failure = _category(stderr, code)
            return row
        rec = json.loads(rec_path.read_text())
        row.seconds.update(rec.get("metrics", {}).get("seconds", {}))
        row.warnings = len(rec.get("warnings", []))
        s = score(rec, truth)
        matched = [w for w in s.wires if w.rec_id is not None]
        row.found = sum(w.true_id in visible for w in matched)
        row.extra = s.extra_wires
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
    ap.add_argument("--keep", type=Path, default=None, help="keep every seed's files here")
    args = ap.parse_args()
    seeds = parse_seeds(args.seeds)
    tuning = [s for s in seeds if s < TUNING_SEEDS_BELOW]
    size = f"at most {args.max_megapixels:g} MP" if args.max_megapixels else "full size"
    if args.max_megapixels and args.keep_wire_px:
        size += " (wires as many px wide as at full size)"
    print(f"Fresh-seed bench: seeds {args.seeds}, photos {size}. Tuning may look at seeds "
          f"< {TUNING_SEEDS_BELOW} only; the README table is seeds >= {TUNING_SEEDS_BELOW}"
          + (f" (THIS RUN HAS {len(tuning)} TUNING SEEDS: not for the README)" if tuning
             else " (this run: none below)"))
    print("vis3: wires in >= 3 photos; med/p95: all matched points' distance to the true wire; "
          "rel: the same after removing the cameras' common rigid error; rel%: rel_m over the "
          "camera-to-wire distance")
    print(HEADER, flush=True)
    rows = []
    for seed in seeds:
        try:
            row = run_seed(seed, args.max_megapixels, args.timeout, args.keep,
                           args.keep_wire_px)
        except Exception as exc:  # the bench itself: still one row, go on
            row = Row(seed, failure=f"bench crash: {type(exc).__name__}: {exc}")
            traceback.print_exc(file=sys.stderr)
        rows.append(row)
        print(format_row(row), flush=True)
    print(summary(rows))


if __name__ == "__main__":
    main()

"""Where the time of `wirescan process` goes, per stage, and how it grows.

    python bench/speed.py [--cases handheld-3000:7,handheld-6000:7,drone-3wire:11,corridor:30,corridor:60]
                          [--random 1,2,3] [--sift-sizes 1600,2400,3200]
                          [--sift-features 4096,8192] [--sequential]
                          [--cache DIR] [--association-only]

A case is ``SCENE:PHOTOS[:MATCHING]``: ``handheld-3000`` and ``handheld-6000`` are the
paper's setting (handheld-6wire) at 3000x2000 and at its own 6000x4000 px,
``drone-3wire`` the built-in drone pass, ``corridor`` the built-in 3-span corridor
lengthened (spans repeated, photos every 12 m) to PHOTOS photos; MATCHING
(``auto`` by default, or ``exhaustive``) sets the SfM pairs. ``--random SEEDS`` adds
flights of the randomised family (``sim world --random SEED``) with their own photo
counts. Simulated logs are kept in ``--cache`` (rendering a 60-photo corridor takes
minutes), so a second run measures the processing only. ``--sift-sizes`` runs every
case once per SIFT extraction size (``--sift-max-size``, px of the longer side) so that
speed and accuracy are read against the size on the same flights (issue 14: "extraction
sized to what the wires need: measure accuracy against size"); ``--sift-features`` likewise
per ``max_num_features`` (with ``--sift-sizes``: every size at every count). ``--sequential`` runs
each case a second time with the segmentation before SfM instead of beside it (the
overlap's gain, measured on the same flights in one run). ``--association-only`` runs
no SfM: it replays the association of each case from the curves and cameras an earlier
run kept (``CACHE/work/CASE/association_input.npz``), CPU seconds and groups, and how
its CPU time grew with the photos.

Per case, one row: seconds of each stage (wall clock), the process's CPU seconds,
SfM pairs against the exhaustive count, photos registered, solver evaluations, and
the wires against the simulator's truth. Then, for every scene run at two photo
counts, how each stage grew against the photos. On a machine shared with other jobs
the wall clock is inflated by the load: the CPU seconds (all threads) and the ratios
between rows of one run are what to read.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import shutil
import sys
import time
import tomllib
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from process.outputs import reconstruction_json
from process.reconstruct import ProcessConfig, ProcessError, reconstruct
from process.sfm import SfmConfig
from sim.scene import builtin_scenes, load_scene
from sim.score import score
from sim.world_flight import simulate_world_flight

CASES = "handheld-3000:7,handheld-6000:7,drone-3wire:11,corridor:30,corridor:60"
SPACING_M = 12.0  # the built-in corridor's photo spacing


def scene_file(name: str, photos: int, cache: Path) -> Path | str:
    """The scene of a case, written as a JSON scene file when it is derived."""
    if name == "drone-3wire":
        return name
    if name.startswith("handheld-"):
        data = tomllib.loads(builtin_scenes()["handheld-6wire"].read_text())
        width = int(name.split("-")[1])
        scale = width / data["camera"]["width"]
        data["camera"].update(width=width, height=round(data["camera"]["height"] * scale),
                              focal_px=data["camera"]["focal_px"] * scale)
    elif name == "corridor":
        data = tomllib.loads(builtin_scenes()["corridor"].read_text())
        sv = data["survey"]
        sv["along_end_m"] = sv["along_start_m"] + (photos - 1) * SPACING_M + 1.0
        sv["photo_spacing_m"] = SPACING_M
        base, spans = list(data["line"]["span_lengths_m"]), []
        while sum(spans) < sv["along_end_m"] + 10.0:
            spans.append(base[len(spans) % len(base)])
        data["line"]["span_lengths_m"] = spans
        data["description"] = f"the built-in corridor lengthened to {photos} photos"
    else:
        raise SystemExit(f"unknown case scene {name!r}")
    data["name"] = f"{name}-{photos}"
    path = cache / f"{name}-{photos}.json"
    path.write_text(json.dumps(data))
    return path


def simulated(case: str, cache: Path) -> tuple[Path, Path, float]:
    """(flight.mcap, truth.json, render seconds or 0 when cached) of a case."""
    if case.startswith("random-"):
        seed = int(case.split("-")[1])
        out = cache / case
        if not (out / "truth.json").exists():
            from sim.random_scene import random_scene

            t = time.monotonic()
            simulate_world_flight(random_scene(seed), out, progress=lambda s: None)
            return out / "flight.mcap", out / "truth.json", time.monotonic() - t
        return out / "flight.mcap", out / "truth.json", 0.0
    name, photos = case.split(":")[:2]
    out = cache / f"{name}-{photos}"
    if (out / "truth.json").exists():
        return out / "flight.mcap", out / "truth.json", 0.0
    t = time.monotonic()
    scene = scene_file(name, int(photos), cache)
    simulate_world_flight(load_scene(scene), out, progress=lambda s: None)
    return out / "flight.mcap", out / "truth.json", time.monotonic() - t


STAGES = (("segmentation", "seg"), ("SfM features", "sift"), ("SfM match", "match"),
          ("SfM mapping", "map"), ("association", "assoc"), ("optimisation", "optim"))


class CpuByStage:
    """A progress callback that books the process's CPU seconds (all threads) to the
    stage that last reported: the wall clock of a loaded machine says little."""

    def __init__(self) -> None:
        self.cpu: dict[str, float] = {}
        self.wall: dict[str, float] = {}
        self.last: dict[str, str] = {}  # each stage's last update (pairs, photos registered)
        self.stage = "start"
        self.mark, self.wall_mark = time.process_time(), time.monotonic()

    def __call__(self, text: str) -> None:
        stage = getattr(text, "stage", str(text))
        if hasattr(text, "stage"):
            self.last[text.stage] = str(text)
        name = next((short for prefix, short in STAGES if stage.startswith(prefix)),
                    self.stage)
        if str(text).startswith("optimisation done"):
            name = "after"
        self.book(name)

    def book(self, name: str) -> None:
        now, wall = time.process_time(), time.monotonic()
        self.cpu[self.stage] = self.cpu.get(self.stage, 0.0) + now - self.mark
        self.wall[self.stage] = self.wall.get(self.stage, 0.0) + wall - self.wall_mark
        self.stage, self.mark, self.wall_mark = name, now, wall


def run_case(case: str, cache: Path, sift_px: int | None = None,
             overlap: bool = True, features: int | None = None) -> dict:
    log, truth_path, t_render = simulated(case, cache)
    matching = case.split(":")[2] if case.count(":") == 2 else "auto"
    sfm = SfmConfig(matching=matching)
    if sift_px is not None:
        sfm = replace(sfm, max_image_size=sift_px)
        case = f"{case}@{sift_px}"
    if features is not None:
        sfm = replace(sfm, max_num_features=features)
        case = f"{case}@f{features}"
    if not overlap:
        case = f"{case}@seq"
    cfg = ProcessConfig(sfm=sfm, overlap_segmentation=overlap)
    from capture.flightlog import FlightLog

    fl = FlightLog.open(log)
    cal = fl.calibration
    row = {"case": case, "photos": len(fl.photos), "mp": cal.width * cal.height / 1e6,
           "render_s": t_render}
    work = cache / "work" / case.replace(":", "-").replace("@", "-")
    # a kept work folder would let SfM reuse its features and matches (process/sfm.py's
    # features.key): every case is timed from the photos
    shutil.rmtree(work, ignore_errors=True)
    cpu0, t0 = time.process_time(), time.monotonic()
    try:
        cpu = CpuByStage()
        rec = reconstruct(log, work, cfg, progress=cpu)
        cpu.book("after")
    except ProcessError as exc:  # the stages that ran, still timed
        cpu.book("after")
        row.update(error=str(exc), wall_s=time.monotonic() - t0,
                   cpu_s=time.process_time() - cpu0)
        row.update({f"cpu_{k}": v for k, v in cpu.cpu.items()})
        row.update({f"wall_{k}": v for k, v in cpu.wall.items()})
        row["last"] = cpu.last
        return row
    row.update(wall_s=time.monotonic() - t0, cpu_s=time.process_time() - cpu0)
    row.update({f"cpu_{k}": v for k, v in cpu.cpu.items()})
    m = rec.metrics
    row.update({k: m["seconds"].get(k, 0.0) for k in ("segmentation", "sfm", "association",
                                                       "optimization", "total")})
    row.update(m.get("sfm", {}))
    row["evaluations"] = m["evaluations"]
    row["solver_s"] = rec.solution.seconds if rec.solution else 0.0
    row["registered"] = rec.problem.n_cams if rec.problem else 0
    s = score(reconstruction_json(rec), json.loads(truth_path.read_text()))
    matched = [w for w in s.wires if w.rec_id is not None]
    med = [w.median_m for w in matched]
    rel = [w.median_rel_m for w in matched if w.median_rel_m is not None]
    row.update(cam_m=s.camera_err_m, cam_deg=s.camera_rot_deg)  # pose accuracy
    row.update(found=s.found, wires=len(s.wires), extra=s.extra_wires,
               median_m=float(np.median(med)) if med else None,
               rel_m=float(np.median(rel)) if rel else None,
               depth_pct=float(np.median([100 * w.depth_err_rel for w in matched]))
               if matched else None)
    row["unregistered"] = sum("SfM could not register" in w for w in rec.warnings)
    return row


def replay_association(case: str, cache: Path) -> dict:
    """The association of a case again, as ``reconstruct`` runs it, on what an earlier
    run kept: CPU seconds (one core), curves, groups and measured pairs."""
    from capture.flightlog import FlightLog
    from process import reconstruct as R
    from process.associate import associate, sample_curves
    from process.camera_model import CameraModel

    log, _, _ = simulated(case, cache)
    work = cache / "work" / case.replace(":", "-").replace("@", "-")
    fl = FlightLog.open(log)
    cam = CameraModel.from_calibration(fl.calibration)
    records = {p.seq: p.capture for p in fl.iter_photos() if p.capture is not None}
    inp = R.load_association_input(work / R.ASSOCIATION_INPUT_FILE)
    cfg = ProcessConfig()
    curves = [c for c in sample_curves(inp["segs"], cam, cfg.association)
              if c.seq in inp["poses"]]
    curves, doubt = R._registered_curves(curves, inp["registered"], inp["doubt_px"],
                                         records, cam, cfg, [])
    cpu0, t0 = time.process_time(), time.monotonic()
    a = associate(curves, inp["poses"], cam, inp["points_enu"], cfg.association, doubt)
    return {"case": case, "photos": len(inp["poses"]), "curves": len(curves),
            "groups": len(a.groups), "pairs_measured": a.pairs_measured,
            "cpu_s": time.process_time() - cpu0, "wall_s": time.monotonic() - t0}


def _f(v, fmt: str = "{:.1f}") -> str:
    return "-" if v is None else fmt.format(v)


HEADER = (f"{'case':24s} {'ph':>3s} {'MP':>4s} | {'seg':>6s} {'sift':>6s} {'match':>6s} "
          f"{'pairs':>10s} {'map':>6s} {'reg':>5s} {'assoc':>6s} {'optim':>6s} {'evals':>5s} | "
          f"{'total':>6s} {'cpu':>6s} | {'wires':>7s} {'med_m':>5s} {'rel_m':>5s} {'depth':>6s}"
          f" | cameras vs truth (m, deg) | CPU s per stage")


def line(r: dict) -> str:
    if "error" in r:
        stages = " ".join(f"{short} {r.get('wall_' + short, 0.0):.1f}/{r.get('cpu_' + short, 0.0):.1f}"
                          for _, short in STAGES if "cpu_" + short in r)
        return (f"{r['case']:24s} {r['photos']:3d} {r['mp']:4.1f} | failed after "
                f"{r['wall_s']:.1f} s ({r['cpu_s']:.1f} CPU s): {r['error']}\n"
                f"{'':24s} wall/CPU s per stage: {stages}; "
                + "; ".join(r.get("last", {}).get(k, "") for k in ("SfM matching", "SfM mapping")))
    pairs = f"{int(r.get('pairs', 0))}/{int(r.get('pairs_exhaustive', 0))}"
    return (f"{r['case']:24s} {r['photos']:3d} {r['mp']:4.1f} | {r['segmentation']:6.1f} "
            f"{_f(r.get('extraction_s')):>6s} {_f(r.get('matching_s')):>6s} {pairs:>10s} "
            f"{_f(r.get('mapping_s')):>6s} {r['photos'] - r['unregistered']:>2d}/{r['photos']:<2d} "
            f"{r['association']:6.1f} {r['optimization']:6.1f} {r['evaluations']:5d} | "
            f"{r['total']:6.1f} {r['cpu_s']:6.1f} | {r['found']:>2d}/{r['wires']:<2d}+{r['extra']:<2d} "
            f"{_f(r['median_m'], '{:.3f}'):>5s} {_f(r['rel_m'], '{:.3f}'):>5s} "
            f"{_f(r['depth_pct'], '{:.2f}%'):>6s} | cam {_f(r.get('cam_m'), '{:.3f}')} m "
            f"{_f(r.get('cam_deg'), '{:.3f}')} deg | "
            + " ".join(f"{short} {r.get('cpu_' + short, 0.0):.1f}" for _, short in STAGES))


def growth(rows: list[dict]) -> list[str]:
    """Each stage's seconds at the larger photo count over the smaller, per scene."""
    out = []
    by_scene: dict[str, list[dict]] = {}
    for r in rows:
        if "error" not in r and not r["case"].startswith("random"):
            base, _, px = r["case"].partition("@")
            key = (base.split(":")[0] + ":" + (base.split(":") + ["auto"])[2]
                   + (f"@{px}" if px else ""))
            by_scene.setdefault(key, []).append(r)
    for key, rs in by_scene.items():
        rs.sort(key=lambda r: r["photos"])
        for a, b in itertools.pairwise(rs):
            stages = ["segmentation", "extraction_s", "matching_s", "mapping_s", "association",
                      "optimization", "total", "cpu_s"]
            ratios = " ".join(f"{s.replace('_s', '')} {b.get(s, 0) / max(a.get(s, 0), 1e-9):.2f}"
                              for s in stages)
            out.append(f"{key:18s} photos {a['photos']} -> {b['photos']} "
                       f"(x{b['photos'] / a['photos']:.2f}): {ratios}; pairs "
                       f"{int(a.get('pairs', 0))} -> {int(b.get('pairs', 0))}")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cases", default=CASES)
    ap.add_argument("--random", default="", help="seeds of the randomised family, e.g. 1,2,3")
    ap.add_argument("--sift-sizes", default="",
                    help="run each case at each of these SIFT sizes (px), e.g. 1600,2400,3200")
    ap.add_argument("--sift-features", default="",
                    help="run each case at each of these max_num_features, e.g. 4096,8192")
    ap.add_argument("--sequential", action="store_true",
                    help="also run each case with the segmentation before SfM")
    ap.add_argument("--cache", type=Path, default=Path("/tmp/wirescan-speed"))
    ap.add_argument("--association-only", action="store_true",
                    help="replay each case's association from an earlier run's work folder")
    args = ap.parse_args()
    args.cache.mkdir(parents=True, exist_ok=True)
    cases = [c for c in args.cases.split(",") if c]
    cases += [f"random-{s}" for s in args.random.split(",") if s]
    if args.association_only:
        rows = []
        for case in cases:
            rows.append(replay_association(case, args.cache))
            r = rows[-1]
            print(f"{case:18s} {r['photos']:3d} photos {r['curves']:4d} curves: "
                  f"{r['cpu_s']:6.1f} CPU s ({r['wall_s']:.1f} s wall), {r['groups']} groups, "
                  f"{r['pairs_measured']} pair medians on the sweep", flush=True)
        for a, b in itertools.combinations(rows, 2):
            if a["case"].split(":")[0] == b["case"].split(":")[0] and a["photos"] < b["photos"]:
                print(f"{a['case']} -> {b['case']} (photos x{b['photos'] / a['photos']:.2f}): "
                      f"association CPU x{b['cpu_s'] / max(a['cpu_s'], 1e-9):.2f}")
        return
    print(f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f} at the start",
          flush=True)
    print(HEADER, flush=True)
    rows = []
    sizes = [int(v) for v in args.sift_sizes.split(",") if v] or [None]
    counts = [int(v) for v in args.sift_features.split(",") if v] or [None]
    for case in cases:
        for px, features in itertools.product(sizes, counts):
            for overlap in (True, False) if args.sequential else (True,):
                r = run_case(case, args.cache, px, overlap, features)
                rows.append(r)
                print(line(r), flush=True)
    print(f"load average {os.getloadavg()[0]:.1f} at the end")
    print("\nGrowth with the photos (stage seconds at the larger count / at the smaller)")
    print("\n".join(growth(rows)))
    print("\n" + json.dumps(rows, default=float))


if __name__ == "__main__":
    main()

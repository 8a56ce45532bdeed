"""`wirescan process FLIGHT.mcap -o OUT/`: the 3D wires, their catenaries and sag, a report."""

from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

from capture.errors import WirescanError

from .importer.import_cmd import add_import_options, flight_log_for
from .outputs import reconstruction_json, write_outputs
from .reconstruct import SOLVERS, ProcessConfig, reconstruct
from .report import write_report
from .segment import METHODS
from .sfm import SfmConfig


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("process", help="reconstruct the wires of a flight log in 3D",
                       description="Segment the wires in every photo, recover the cameras by "
                       "SfM, fit each wire into its vertical plane and a catenary, and write "
                       "reconstruction.json, wires.geojson, wires.las, wires.ply, report.html.")
    p.add_argument("log", metavar="FLIGHT.mcap|PHOTO_DIR",
                   help="a flight log, or a folder of photos (imported into OUT/flight.mcap "
                   "first, as `wirescan import` does)")
    p.add_argument("-o", "--out", required=True, metavar="OUT")
    p.add_argument("--solver", choices=SOLVERS, default="fast",
                   help="'fast' (default): sparse robust least squares with the pose priors; "
                   "'paper': the paper's objective under NEWUOA")
    p.add_argument("--planes", type=int, default=None, metavar="K",
                   help="put the wires on K parallel planes (the paper's Fig. 5); "
                   "default: one plane per wire")
    p.add_argument("--refine-cameras", choices=("auto", "yes", "no"), default="auto",
                   help="auto: where SfM gave the cameras, not on the pose priors alone")
    p.add_argument("--lambda", dest="lam", type=float, default=10.0,
                   help="the paper solver's lambda (default 10)")
    p.add_argument("--max-evaluations", type=int, default=20000,
                   help="the paper solver's evaluation budget")
    p.add_argument("--segmentation", choices=METHODS, default="default")
    p.add_argument("--sift-max-size", type=int, default=SfmConfig().max_image_size,
                   help="longest image side for SIFT extraction (px, default %(default)s)")
    add_import_options(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise WirescanError(f"{out}: cannot create the output folder: {exc.strerror}") from None
    if not os.access(out, os.W_OK):
        raise WirescanError(f"{out}: the output folder is not writable")
    base = ProcessConfig()
    cfg = ProcessConfig(solver=args.solver, planes=args.planes,
                        refine_cameras=args.refine_cameras,
                        segmentation=replace(base.segmentation, method=args.segmentation),
                        sfm=SfmConfig(max_image_size=args.sift_max_size),
                        paper=replace(base.paper, lam=args.lam,
                                      max_evaluations=args.max_evaluations))
    start = time.monotonic()

    def progress(text: str) -> None:
        print(f"[{time.monotonic() - start:6.1f} s] {text}", file=sys.stderr, flush=True)

    args.log = flight_log_for(args, out, progress)  # a photo folder: imported first
    rec = reconstruct(args.log, out / "work", cfg, progress)
    data = reconstruction_json(rec)
    write_outputs(out, rec)
    progress("report: overlays, views, sag profiles")
    report = write_report(out, rec, data)
    for w in data["wires"]:
        c = w["catenary"]
        sag = f"sag {c['sag_m']:.2f} m, lowest {min(p[2] for p in w['points_enu_m']):.2f} m" \
            if c else "no catenary"
        print(f"wire {w['id']}: {len(w['support_images'])} photos, {sag}", file=sys.stderr)
    for text in rec.warnings:
        print(f"warning: {text}", file=sys.stderr)
    print(f"{len(data['wires'])} wire(s) -> {out / 'reconstruction.json'}; report: {report}")
    return 0

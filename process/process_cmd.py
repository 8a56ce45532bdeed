"""`wirescan process FLIGHT.mcap -o OUT/`: the 3D wires, their catenaries and sag, a report."""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

from capture.out_dir import output_folder

from .georef import Heights
from .importer.import_cmd import add_import_options, flight_log_for
from .outputs import OutputOptions, assess, check_output_options, reconstruction_json, write_outputs
from .progress import TerminalProgress
from .reconstruct import SOLVERS, ProcessConfig, reconstruct
from .report import write_failure_report, write_report
from .run_record import RunRecord
from .segment import METHODS
from .sfm import SfmConfig


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("process", help="reconstruct the wires of a flight log in 3D",
                       description="Segment the wires in every photo, recover the cameras by "
                       "SfM, fit each wire into its vertical plane and a catenary, and write "
                       "reconstruction.json, wires.geojson (+ doubtful_wires.geojson), wires.las "
                       "(LAS 1.4 with its CRS), wires.kml, wires.ply, clearance.geojson, colmap/ "
                       "and report.html (also when the run ends in an error).")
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
    p.add_argument("--seed", type=int, default=SfmConfig().seed,
                   help="seed of COLMAP's random sampling: the same log and seed give the "
                        "same model (default %(default)s)")
    add_import_options(p)
    p.add_argument("--gcp", metavar="FILE", default=None,
                   help="ground control points, OpenDroneMap's gcp_list.txt (a projection "
                   "line, then 'geo_x geo_y geo_z px py image_name [name]'; names chk*/check* "
                   "are check points): the model is brought onto them")
    p.add_argument("--crs", metavar="EPSG:CODE", default=None,
                   help="horizontal CRS of wires.las (pyproj; default: the origin's UTM zone)")
    p.add_argument("--heights", choices=[h.value for h in Heights], default=Heights.MSL.value,
                   help="heights of wires.las: 'msl' (default, as the log: EGM96) or "
                   "'ellipsoidal' (WGS84; needs the EGM96 geoid grid, Debian's proj-data)")
    p.add_argument("--clearance-min", type=float, default=None, metavar="M",
                   help="flag every wire stretch with less clearance than M metres")
    p.add_argument("--ground", type=Path, default=None, metavar="LAS",
                   help="a surface of your own (LAS/LAZ with a CRS) for the clearance")
    p.add_argument("--surface", type=Path, default=None, metavar="DSM.tif",
                   help="a digital surface model of your own (GeoTIFF with a CRS; heights "
                        "MSL or ellipsoidal, metres or feet) for the clearance")
    p.add_argument("--report-assets", action="store_true",
                   help="photos of the report in OUT/report-assets/ (default: embedded)")
    p.add_argument("--mcap", type=Path, default=None, metavar="OUT/result.mcap",
                   help="also write the result as a foxglove.SceneUpdate MCAP")
    p.add_argument("--no-dense-surface", action="store_true",
                   help="clearance to the SfM points only (no stereo under the wires)")
    p.add_argument("--spans", default=None, metavar="auto|N",
                   help="a corridor as span jobs on a Dask cluster, merged into one "
                   "reconstruction.json: N jobs cut along the flight path, or 'auto' "
                   "(each job's own photos at least the overlap it adds)")
    p.add_argument("--workers", type=int, default=2, metavar="K",
                   help="--spans: local Dask worker processes (default %(default)s)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="--spans: a Dask scheduler (tcp://host:8786) instead of a local "
                   "cluster; its workers must see the log and OUT at the same paths")
    p.add_argument("--span-sfm", default="shared", choices=("shared", "own"),
                   help="--spans: one SfM of all the photos shared by the jobs, so their "
                   "wires sit in one gauge (default), or each job its own")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    out = output_folder(args.out, option="-o")
    base = ProcessConfig()
    cfg = ProcessConfig(solver=args.solver, planes=args.planes, gcp_file=args.gcp,
                        refine_cameras=args.refine_cameras,
                        segmentation=replace(base.segmentation, method=args.segmentation),
                        sfm=SfmConfig(max_image_size=args.sift_max_size, seed=args.seed),
                        paper=replace(base.paper, lam=args.lam,
                                      max_evaluations=args.max_evaluations))
    opts = OutputOptions(crs=args.crs, heights=Heights(args.heights),
                         clearance_min_m=args.clearance_min, ground_las=args.ground,
                         surface_dsm=args.surface,
                         report_assets=args.report_assets, mcap=args.mcap,
                         dense_surface=not args.no_dense_surface)
    check_output_options(opts)  # a wrong --crs or a missing geoid: before the long run
    if args.spans is not None:  # a corridor as span jobs (process/spans.py)
        from .spans import run_cli

        return run_cli(args, out, cfg, opts)
    # per photo / per pair with the time left: a bar on a terminal, lines in a log file
    progress = TerminalProgress(sys.stderr).watch()
    record = RunRecord(str(args.log))
    try:
        args.log = flight_log_for(args, out, progress)  # a photo folder: imported first
        record.log_path = str(args.log)
        rec = reconstruct(args.log, out / "work", cfg, progress, record=record)
        assessment = assess(rec, opts)
        data = reconstruction_json(rec, opts, assessment)
        write_outputs(out, rec, opts, assessment, data)
        progress("report: overlays, views, sag and clearance profiles")
        report = write_report(out, rec, data, assessment, record, opts)
    except BaseException as exc:  # every run leaves a report, the error in words
        if not isinstance(exc, KeyboardInterrupt):
            report = write_failure_report(out, record, exc, cfg, args.report_assets)
            # on stdout, where a run's result goes: stderr keeps the one line of the error
            print(f"report: {report}", flush=True)
        raise
    finally:
        progress.close()
    for w in data["wires"]:
        c = w["catenary"]
        sag = f"sag {c['sag_m']:.2f} m, lowest {min(p[2] for p in w['points_enu_m']):.2f} m" \
            if c else "no catenary"
        print(f"wire {w['id']}: {len(w['support_images'])} photos, {sag}", file=sys.stderr)
    for w in data["doubtful_wires"]:
        print(f"wire {w['id']}: implausible, kept apart: "
              f"{'; '.join(w['plausibility']['reasons'])}", file=sys.stderr)
    for text in data["warnings"]:
        print(f"warning: {text}", file=sys.stderr)
    print(f"{len(data['wires'])} wire(s) -> {out / 'reconstruction.json'}; report: {report}")
    return 0

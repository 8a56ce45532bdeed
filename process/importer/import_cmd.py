"""`wirescan import PHOTO_OR_DIR... -o FLIGHT.mcap`: photos and a log into a flight log."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from .errors import ImportInputError

if TYPE_CHECKING:  # the readers (Pillow, pymavlink, pyulog) load only when a command runs
    from .to_flightlog import ImportOptions, ImportResult


def add_import_options(p: argparse.ArgumentParser) -> None:
    """The options `import` and `process DIR_OF_PHOTOS` share."""
    p.add_argument("--log", dest="log_file", metavar="FILE", type=Path,
                   help="the autopilot's log: .tlog, DataFlash .bin (CAM/TRIG) or ULog .ulg "
                   "(camera_capture); the priors are taken from it")
    p.add_argument("--time-offset", type=float, default=None, metavar="S",
                   help="log clock minus camera clock, seconds (default: estimated from the "
                   "log's shutter events or the photos' own positions)")
    p.add_argument("--camera", dest="camera_toml", metavar="CAMERA.toml", type=Path,
                   help="intrinsics ([camera] focal_px, cx, cy, D), [mount] and [prior] "
                   "that override the metadata")


def options_from(args: argparse.Namespace) -> ImportOptions:
    from .to_flightlog import ImportOptions

    return ImportOptions(log=args.log_file, time_offset_s=args.time_offset,
                         camera_toml=args.camera_toml)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("import", help="photos (EXIF, DJI XMP) and an autopilot log -> a "
                       "flight log", description="Write a wirescan flight log from photos "
                       "recorded by others: EXIF time, GPS and focal length, DJI's gimbal "
                       "and aircraft angles, RTK accuracy; or the priors from a tlog, "
                       "DataFlash .bin or ULog.")
    p.add_argument("inputs", nargs="+", metavar="PHOTO_OR_DIR", type=Path)
    p.add_argument("-o", "--out", required=True, metavar="FLIGHT.mcap", type=Path)
    add_import_options(p)
    p.set_defaults(func=run)


def report(result: ImportResult) -> None:
    for text in result.notes:
        print(f"note: {text}", file=sys.stderr)
    for text in result.lines:
        print(f"warning: {text}", file=sys.stderr)
    print(f"{result.placed} of {result.total} photos placed ({result.written} written); "
          f"intrinsics from {result.calibration_source}; {result.clock} -> {result.out}",
          file=sys.stderr)


def run(args: argparse.Namespace) -> int:
    from .to_flightlog import import_photos

    result = import_photos(list(args.inputs), args.out, options_from(args),
                           progress=lambda s: print(s, file=sys.stderr) if args.verbose
                           else None)
    report(result)
    return 0


def flight_log_for(args: argparse.Namespace, out: Path, progress=lambda s: None) -> str:
    """`process`'s input as a flight log: a photo folder (or photos) is imported into
    ``OUT/flight.mcap`` first; a flight log is used as it is."""
    from .to_flightlog import PHOTO_SUFFIXES, import_photos

    inputs = [Path(p) for p in (args.log if isinstance(args.log, list) else [args.log])]
    if len(inputs) == 1 and not inputs[0].is_dir() and \
            inputs[0].suffix.lower() not in PHOTO_SUFFIXES:
        if args.log_file is not None or args.camera_toml is not None:
            raise ImportInputError(f"{inputs[0]}: --log and --camera are for a folder of "
                                   f"photos; this is a flight log already")
        return str(inputs[0])
    target = out / "flight.mcap"
    progress(f"importing {', '.join(str(p) for p in inputs)} into {target}")
    result = import_photos(inputs, target, options_from(args), progress=progress)
    report(result)
    return str(target)

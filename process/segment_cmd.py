"""`wirescan segment PHOTO_OR_LOG... -o OUT/`: the wires of each photo, for people and tools.

Per photo it writes ``OUT/<stem>.json`` (the wires), ``OUT/<stem>.png`` (8-bit
wire-strength map, the photo's size) and ``OUT/<stem>_overlay.jpg``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np

from capture.flightlog import FlightLog
from capture.out_dir import output_folder

from .segment import METHODS, SegmentationError, SegmentConfig, segment
from .wires2d import draw_overlay

MCAP_MAGIC = b"\x89MCAP"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("segment", help="find the wires in photos or in a flight log",
                       description="Segment the wires of each photo (JPEG/PNG files, or every "
                       "photo of a flight log) and write JSON, a strength map and an overlay.")
    p.add_argument("inputs", nargs="+", metavar="PHOTO_OR_LOG")
    p.add_argument("-o", "--out", required=True, metavar="OUT")
    p.add_argument("--method", choices=METHODS, default="default",
                   help="'paper': the paper's Section III (reference); 'default': ridges")
    p.set_defaults(func=run)


def _photos(inputs: list[str]) -> Iterator[tuple[str, np.ndarray]]:
    for name in inputs:
        path = Path(name)
        if not path.exists():
            raise SegmentationError(f"{name}: no such file")
        if path.is_dir():
            raise SegmentationError(f"{name}: is a directory; give photo files or a flight log")
        with open(path, "rb") as f:
            head = f.read(5)
        if head.startswith(MCAP_MAGIC):
            log = FlightLog.open(path)
            for photo in log.iter_photos():
                yield f"{path.stem}_{photo.seq:04d}", photo.decode()
            continue
        if path.stat().st_size == 0:
            raise SegmentationError(f"{name}: empty file")
        img = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if img is None:
            raise SegmentationError(f"{name}: not an image OpenCV can read (JPEG, PNG, TIFF ...)")
        yield path.stem, img


def run(args: argparse.Namespace) -> int:
    cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)  # we report in our words
    out = output_folder(args.out, option="-o")
    cfg = SegmentConfig(method=args.method)
    n = 0
    for stem, img in _photos(args.inputs):
        t = time.perf_counter()
        wires = segment(img, cfg)
        (out / f"{stem}.json").write_text(json.dumps(wires.to_json()))
        cv2.imwrite(str(out / f"{stem}.png"), wires.strength_map())
        cv2.imwrite(str(out / f"{stem}_overlay.jpg"), draw_overlay(img, wires),
                    [cv2.IMWRITE_JPEG_QUALITY, 90])
        n += 1
        print(f"[{n}] {stem}: {len(wires.wires)} wire(s), count {wires.count} "
              f"({time.perf_counter() - t:.1f} s)", file=sys.stderr, flush=True)
    print(f"segmented {n} photo(s) -> {out}")
    return 0

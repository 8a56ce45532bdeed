"""`wirescan demo`: the README's first command, on the built-in simulated flight.

It simulates a drone survey of a distribution line (``sim world``), checks
the flight log as a pilot would (``inspect``), and segments the wires in
every photo (``segment``), writing overlays a person can look at. When the
reconstruction stage lands (issue 6) it runs ``process`` here too.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import cv2

from capture.flightlog import FlightLog
from capture.inspect_cmd import format_text
from capture.summary import summarize
from process.segment import segment
from process.wires2d import draw_overlay

from .scene import load_scene
from .world_flight import simulate_world_flight

DEMO_SCENE = "drone-3wire"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="run the built-in simulated flight and show the result")
    p.add_argument("--out", default="demo-out", help="output folder (default: demo-out)")
    p.add_argument("--scene", default=DEMO_SCENE, help=f"scene (default: {DEMO_SCENE})")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    out = Path(args.out)
    start = time.monotonic()

    def say(text: str) -> None:
        print(f"[{time.monotonic() - start:6.1f} s] {text}", file=sys.stderr, flush=True)

    say(f"1/3 simulating a survey flight of scene {args.scene!r}")
    log_path, truth_path = simulate_world_flight(load_scene(args.scene), out,
                                                 progress=lambda t: say("    " + t))
    say("2/3 inspecting the flight log")
    flight = FlightLog.open(log_path)
    print(format_text(summarize(flight)))
    say("3/3 segmenting the wires in every photo")
    seg_dir = out / "segmentation"
    seg_dir.mkdir(parents=True, exist_ok=True)
    counts = {}
    for photo in flight.iter_photos():
        img = photo.decode()
        wires = segment(img)
        stem = f"photo_{photo.seq:04d}"
        (seg_dir / f"{stem}.json").write_text(json.dumps(wires.to_json()))
        cv2.imwrite(str(seg_dir / f"{stem}_overlay.jpg"), draw_overlay(img, wires))
        counts[photo.seq] = len(wires.wires)
        say(f"    photo {photo.seq}: {len(wires.wires)} wire(s)")
    true_wires = len(json.loads(truth_path.read_text())["wires"])
    say(f"done: {len(counts)} photos, {true_wires} true wires, wires found per photo "
        f"{list(counts.values())}")
    print(f"\nresult: {out.resolve()}  (flight.mcap, truth.json, segmentation/*_overlay.jpg)")
    return 0

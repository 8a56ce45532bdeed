"""`wirescan demo`: the README's first command, on the built-in simulated flight.

It simulates a drone survey of a distribution line (``sim world``), checks
the flight log as a pilot would (``inspect``), reconstructs the wires in 3D
(``process``: segmentation, SfM, the wire-plane minimisation, catenaries, the
report) and scores the result against the simulator's truth.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from capture.flightlog import FlightLog
from capture.inspect_cmd import format_text
from capture.summary import summarize
from process.outputs import reconstruction_json, write_outputs
from process.reconstruct import reconstruct
from process.report import write_report

from .scene import load_scene
from .score import score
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
    print(format_text(summarize(FlightLog.open(log_path))))
    say("3/3 reconstructing the wires (wirescan process)")
    result = out / "result"
    rec = reconstruct(log_path, result / "work", progress=lambda t: say("    " + t))
    data = reconstruction_json(rec)
    write_outputs(result, rec)
    report = write_report(result, rec, data)
    s = score(data, json.loads(truth_path.read_text()))
    for w in s.wires:
        if w.rec_id is None:
            say(f"    true wire {w.true_id}: not found")
        else:
            say(f"    true wire {w.true_id}: median error {w.median_m:.3f} m, sag "
                f"{w.sag_rec_m:.2f} m (true {w.sag_true_m:.2f} m), completeness "
                f"{100 * w.completeness:.0f}%")
    say(f"done: {s.found}/{len(s.wires)} true wires found, {s.extra_wires} extra")
    print(f"\nresult: {report.resolve()}  (and reconstruction.json, wires.geojson, wires.las "
          f"in {result.resolve()})")
    return 0

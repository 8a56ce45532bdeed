"""`wirescan sim ...`: the simulator's commands."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from .scene import builtin_scenes, load_scene


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("sim", help="simulated world, autopilot, camera and replay",
                       description="The simulator: no hardware needed.")
    simsub = p.add_subparsers(dest="sim_command", metavar="SIMCOMMAND")
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])

    scenes = simsub.add_parser("scenes", help="list the built-in scenes")
    scenes.set_defaults(func=run_scenes)

    world = simsub.add_parser("world", help="write a flight log straight from a scene",
                              description="Render a scene's survey and write DIR/flight.mcap "
                              "(noisy priors, per the flight-log contract) and DIR/truth.json.")
    world.add_argument("--scene", required=True, help="built-in scene name or a .toml/.json file")
    world.add_argument("--out", required=True, metavar="DIR")
    world.add_argument("--seed", type=int, default=None, help="override the scene's seed")
    world.set_defaults(func=run_world)


def run_scenes(args: argparse.Namespace) -> int:
    for name, path in builtin_scenes().items():
        scene = load_scene(path)
        s, c = scene.survey, scene.camera
        print(f"{name:18s} {len(scene.line.wires)} wires x {len(scene.line.span_lengths_m)} "
              f"span(s), {s.kind}, {c.width}x{c.height}: {scene.description}")
    return 0


def run_world(args: argparse.Namespace) -> int:
    from .world_flight import simulate_world_flight

    scene = load_scene(args.scene)
    start = time.monotonic()

    def progress(text: str) -> None:
        print(f"[{time.monotonic() - start:6.1f} s] {text}", file=sys.stderr, flush=True)

    log, truth = simulate_world_flight(scene, Path(args.out), seed=args.seed, progress=progress)
    print(f"flight log: {log}\ntruth:      {truth}")
    return 0

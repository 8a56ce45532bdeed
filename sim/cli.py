"""`wirescan sim ...`: the simulator's commands."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from capture.out_dir import output_folder

from .scene import Scene, SceneError, builtin_scenes, cap_megapixels, load_scene


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"{text!r}: must be a number > 0")
    return value


def _scene_args(p: argparse.ArgumentParser) -> None:
    which = p.add_mutually_exclusive_group(required=True)
    which.add_argument("--scene", help="built-in scene name or a .toml/.json file")
    which.add_argument("--random", type=int, metavar="SEED",
                       help="a scene drawn from the family (see sim scenes --describe-random)")
    p.add_argument("--max-megapixels", type=_positive, default=None, metavar="MP",
                   help="scale the photos down (same field of view) to at most this size")
    p.add_argument("--keep-wire-px", action="store_true",
                   help="with --max-megapixels: thicker wires, as many pixels wide as at "
                   "full size (same centre lines)")


def _scene(args: argparse.Namespace) -> Scene:
    if args.random is not None:
        from .random_scene import random_scene

        scene = random_scene(args.random)
    else:
        scene = load_scene(args.scene)
    return cap_megapixels(scene, args.max_megapixels, keep_wire_px=args.keep_wire_px)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("sim", help="simulated world, autopilot, camera and replay",
                       description="The simulator: no hardware needed.")
    simsub = p.add_subparsers(dest="sim_command", metavar="SIMCOMMAND")
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])

    scenes = simsub.add_parser("scenes", help="list the built-in scenes")
    scenes.add_argument("--describe-random", action="store_true",
                        help="print the distributions that --random SEED draws from")
    scenes.set_defaults(func=run_scenes)

    world = simsub.add_parser("world", help="write a flight log straight from a scene",
                              description="Render a scene's survey and write DIR/flight.mcap "
                              "(noisy priors, per the flight-log contract) and DIR/truth.json.")
    _scene_args(world)
    world.add_argument("--out", required=True, metavar="DIR")
    world.add_argument("--seed", type=int, default=None, help="override the scene's seed")
    world.set_defaults(func=run_world)

    fl = simsub.add_parser("fly", help="run the real capture code against the emulator",
                           description="Fly a scene with the emulated autopilot and simulated "
                           "camera over real UDP, capture in the loop; writes DIR/flight.mcap "
                           "and DIR/truth.json.")
    _scene_args(fl)
    fl.add_argument("--out", required=True, metavar="DIR")
    fl.add_argument("--speed", type=_positive, default=1.0, help="faster than real time")
    fl.set_defaults(func=run_fly)

    rep = simsub.add_parser("replay", help="play a .tlog or flight log as a live vehicle",
                            description="Play a recording's MAVLink messages to --connect "
                            "with their recorded timing (divided by --speed).")
    rep.add_argument("file", metavar="FILE", help="a MAVLink .tlog or a wirescan flight log")
    rep.add_argument("--connect", required=True, metavar="URI",
                     help="where to send, e.g. udpout:127.0.0.1:14550")
    rep.add_argument("--speed", type=_positive, default=1.0, help="1 = recorded speed")
    rep.add_argument("--start", type=float, default=0.0,
                     help="begin this many seconds into the recording")
    rep.add_argument("--duration", type=float, default=None,
                     help="replay only this many seconds of the recording")
    rep.add_argument("--include-gcs", action="store_true",
                     help="also replay the ground station's messages (system id 255)")
    rep.set_defaults(func=run_replay)

    ap = simsub.add_parser("autopilot", help="run the emulated autopilot until Ctrl-C",
                           description="Fly a scene's survey with the emulated autopilot, "
                           "for a ground station or capture to connect to.")
    ap.add_argument("--scene", required=True)
    ap.add_argument("--connect", required=True, metavar="URI",
                    help="e.g. udpout:127.0.0.1:14550 or tcpin:127.0.0.1:5760")
    ap.add_argument("--speed", type=_positive, default=1.0, help="faster than real time")
    ap.add_argument("--loop", action="store_true", help="fly the survey again and again")
    ap.add_argument("--duration", type=float, default=None, help="stop after this many s")
    ap.set_defaults(func=run_autopilot)


def run_scenes(args: argparse.Namespace) -> int:
    if args.describe_random:
        from .random_scene import describe_family

        print(describe_family())
        return 0
    for name, path in builtin_scenes().items():
        scene = load_scene(path)
        s, c = scene.survey, scene.camera
        print(f"{name:18s} {len(scene.line.wires)} wires x {len(scene.line.span_lengths_m)} "
              f"span(s), {s.kind}, {c.width}x{c.height}: {scene.description}")
    return 0


def run_world(args: argparse.Namespace) -> int:
    from .world_flight import simulate_world_flight

    if args.random is not None and args.seed is not None:
        raise SceneError("--seed overrides a scene's seed; --random SEED is the seed already")
    scene = _scene(args)
    start = time.monotonic()

    def progress(text: str) -> None:
        print(f"[{time.monotonic() - start:6.1f} s] {text}", file=sys.stderr, flush=True)

    log, truth = simulate_world_flight(scene, _out_dir(args.out), seed=args.seed,
                                       progress=progress)
    print(f"flight log: {log}\ntruth:      {truth}")
    return 0


def _out_dir(text: str) -> Path:
    return output_folder(text, error=SceneError)


def run_replay(args: argparse.Namespace) -> int:
    from .replay import replay

    def progress(t_s: float, sent: int) -> None:
        print(f"replayed {t_s:7.1f} s of the recording, {sent} messages", file=sys.stderr,
              flush=True)

    sent = replay(args.file, args.connect, speed=args.speed, include_gcs=args.include_gcs,
                  start_s=args.start, end_s=None if args.duration is None else
                  args.start + args.duration, progress=progress)
    print(f"replayed {sent} messages from {args.file}")
    return 0


def run_autopilot(args: argparse.Namespace) -> int:
    from capture.clock import ScaledClock
    from capture.geo import EnuFrame

    from .autopilot import EmulatedAutopilot
    from .trajectory import Trajectory
    from .world import build_world

    scene = load_scene(args.scene)
    traj = Trajectory(build_world(scene), scene.seed)
    clock = ScaledClock(speed=args.speed)
    with EmulatedAutopilot(traj, args.connect, frame=EnuFrame(*scene.origin), clock=clock,
                           loop=args.loop) as ap:
        print(f"emulated autopilot flying {scene.name!r} ({traj.duration_s:.0f} s) on "
              f"{args.connect}; flight_start_ns = {ap.flight_start_ns}; Ctrl-C stops",
              file=sys.stderr, flush=True)
        end = None if args.duration is None else time.monotonic() + args.duration
        try:
            while end is None or time.monotonic() < end:
                time.sleep(0.2)
                if not args.loop and ap.flight_time_s() > traj.duration_s and end is None:
                    break
        except KeyboardInterrupt:
            pass
        print(f"sent {sum(ap.sent.values())} messages", file=sys.stderr)
    return 0


def run_fly(args: argparse.Namespace) -> int:
    from .fly import fly

    start = time.monotonic()

    def progress(text: str) -> None:
        print(f"[{time.monotonic() - start:6.1f} s] {text}", file=sys.stderr, flush=True)

    log, truth = fly(_scene(args), _out_dir(args.out), speed=args.speed, progress=progress)
    print(f"flight log: {log}\ntruth:      {truth}")
    return 0

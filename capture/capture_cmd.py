"""`wirescan capture`: record photos with their pose priors on the companion computer."""

from __future__ import annotations

import argparse
import math
import signal
import sys
import threading
import tomllib
from pathlib import Path
from typing import Any

from .cameras import camera_names, make_camera
from .clock import SystemClock
from .errors import WirescanError
from .flightlog import CameraMount
from .link import VehicleLink, load_signing_key
from .pose_prior import PriorConfig
from .recorder import CaptureSession, Trigger
from .rotations import R_BODY_CAMERA_FORWARD, axis_angle_matrix, matrix_to_quat

CONFIG_KEYS = {
    "mount": {"q_body_camera_xyzw", "tilt_deg", "yaw_deg", "t_body_camera_m"},
    "prior": {"attitude_sigma_deg", "stale_attitude_sigma_deg"},
    "recording": {"min_free_mb"},
    "camera": None,  # checked by the camera backend
}


class ConfigError(WirescanError):
    pass


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("capture", help="record photos with pose priors (companion computer)",
                       description="Connect to the flight controller, trigger the camera, and "
                       "record every photo with its pose prior to OUT/flight.mcap.")
    p.add_argument("--connect", required=True, metavar="URI",
                   help="udpin:0.0.0.0:14550, udpout:HOST:PORT, tcp:HOST:PORT, /dev/ttyACM0,57600")
    p.add_argument("--camera", required=True, help="camera backend (oak, uvc, pattern, sim ...)")
    p.add_argument("--trigger", default="interval:2s",
                   help="interval:2s, distance:5m or mavlink (default interval:2s)")
    p.add_argument("--out", required=True, metavar="DIR")
    p.add_argument("--config", metavar="FILE", help="TOML: [mount], [camera], [prior], "
                   "[recording]")
    p.add_argument("--duration", type=float, default=None, help="stop after this many seconds")
    p.add_argument("--signing-key", metavar="FILE",
                   help="MAVLink 2 signing key (64 hex digits or a passphrase); unsigned "
                   "commands are then refused")
    p.add_argument("--link-timeout", type=float, default=30.0,
                   help="give up if no vehicle is heard within this many seconds")
    p.set_defaults(func=run)


def load_config(path: str | None) -> dict[str, Any]:
    if path is None:
        return {}
    try:
        data = tomllib.loads(Path(path).read_text())
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such config file") from None
    except (OSError, ValueError) as exc:
        raise ConfigError(f"{path}: cannot read config: {exc}") from None
    for section, value in data.items():
        if section not in CONFIG_KEYS:
            raise ConfigError(f"{path}: unknown section [{section}]; known: "
                              f"{', '.join(sorted(CONFIG_KEYS))}")
        allowed = CONFIG_KEYS[section]
        if allowed is not None:
            unknown = sorted(set(value) - allowed)
            if unknown:
                raise ConfigError(f"{path}: unknown key(s) in [{section}]: {', '.join(unknown)}")
    return data


def mount_from(cfg: dict[str, Any]) -> CameraMount:
    m = cfg.get("mount", {})
    t = tuple(float(v) for v in m.get("t_body_camera_m", (0.0, 0.0, 0.0)))
    if "q_body_camera_xyzw" in m:
        return CameraMount(tuple(float(v) for v in m["q_body_camera_xyzw"]), t)  # type: ignore
    R = axis_angle_matrix([0, 0, 1], math.radians(float(m.get("yaw_deg", 0.0)))) @ \
        R_BODY_CAMERA_FORWARD @ axis_angle_matrix([1, 0, 0], math.radians(float(
            m.get("tilt_deg", 0.0))))
    return CameraMount(tuple(matrix_to_quat(R)), t)  # type: ignore[arg-type]


def run(args: argparse.Namespace) -> int:
    cfg = load_config(args.config)
    trigger = Trigger.parse(args.trigger)
    clock = SystemClock()
    if args.camera not in camera_names():
        raise WirescanError(f"no camera backend {args.camera!r}; available: "
                            f"{', '.join(camera_names())}")
    camera = make_camera(args.camera, cfg.get("camera", {}), clock)
    key = load_signing_key(args.signing_key) if args.signing_key else None
    link = VehicleLink(args.connect, clock=clock, signing_key=key).start()
    prior = PriorConfig(**cfg.get("prior", {}))
    session = CaptureSession(link, camera, Path(args.out), clock=clock, trigger=trigger,
                             mount=mount_from(cfg), prior=prior,
                             min_free_bytes=int(cfg.get("recording", {}).get("min_free_mb", 200)
                                                * 1e6))

    def stop(signum: int, frame: object) -> None:
        session.stop()

    signal.signal(signal.SIGINT, stop)
    signal.signal(signal.SIGTERM, stop)
    done = threading.Event()

    def status() -> None:
        while not done.wait(1.0):
            if getattr(session, "writer", None) is not None:
                print("\r" + session.status_line(), end="", file=sys.stderr, flush=True)

    threading.Thread(target=status, daemon=True).start()
    try:
        if not link.wait_connected(args.link_timeout):
            raise WirescanError(f"{args.connect}: no heartbeat and time sync from a vehicle "
                                f"within {args.link_timeout:g} s (wrong URI, or the link is "
                                "dead)")
        session.run(duration_s=args.duration)
    finally:
        done.set()
        link.stop()
    print(f"\nrecorded {session.stats.photos} photo(s) to {Path(args.out) / 'flight.mcap'}")
    return 0

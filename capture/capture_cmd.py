"""`wirescan capture`: record photos with their pose priors on the companion computer."""

from __future__ import annotations

import argparse
import math
import signal
import sys
import threading
from pathlib import Path
from typing import Any

import numpy as np

from .cameras import camera_names, make_camera
from .clock import SystemClock
from .config_file import read_toml_sections
from .errors import WirescanError
from .flightlog import CameraMount
from .link import VehicleLink, load_signing_key
from .out_dir import output_folder
from .pose_prior import PriorConfig
from .recorder import CaptureFailed, CaptureSession, Trigger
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
    return read_toml_sections(path, CONFIG_KEYS, ConfigError)


def _number(path: str, section: str, key: str, value: Any, *, positive: bool = False,
            minimum: float | None = None) -> float:
    where = f"{path}: [{section}] {key}"
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{where} = {value!r}: must be a number")
    x = float(value)
    if not math.isfinite(x):
        raise ConfigError(f"{where} = {value!r}: must be finite")
    if positive and x <= 0:
        raise ConfigError(f"{where} = {value!r}: must be greater than 0")
    if minimum is not None and x < minimum:
        raise ConfigError(f"{where} = {value!r}: must be at least {minimum:g}")
    return x


def _vector(path: str, section: str, key: str, value: Any, n: int) -> tuple[float, ...]:
    if not isinstance(value, list) or len(value) != n:
        raise ConfigError(f"{path}: [{section}] {key} = {value!r}: must be a list of {n} "
                          "numbers")
    return tuple(_number(path, section, f"{key}[{i}]", v) for i, v in enumerate(value))


# A quaternion written in a config is a unit one up to its printed digits: 4 decimals
# already give |q| within 2e-4 of 1. Further off it is a typo (or [0,0,0,0]), not rounding.
UNIT_QUATERNION_TOLERANCE = 1e-3


def mount_from(cfg: dict[str, Any], path: str = "config") -> CameraMount:
    """The camera mount the config describes, every value checked."""
    m = cfg.get("mount", {})
    if not isinstance(m, dict):
        raise ConfigError(f"{path}: [mount] must be a table")
    t = _vector(path, "mount", "t_body_camera_m", m.get("t_body_camera_m", [0.0, 0.0, 0.0]), 3)
    if "q_body_camera_xyzw" in m:
        if "tilt_deg" in m or "yaw_deg" in m:
            raise ConfigError(f"{path}: [mount] give q_body_camera_xyzw or tilt_deg/yaw_deg, "
                              "not both")
        q = np.array(_vector(path, "mount", "q_body_camera_xyzw", m["q_body_camera_xyzw"], 4))
        norm = float(np.linalg.norm(q))
        if abs(norm - 1.0) > UNIT_QUATERNION_TOLERANCE:
            raise ConfigError(f"{path}: [mount] q_body_camera_xyzw = {m['q_body_camera_xyzw']!r}"
                              f" is not a unit quaternion (norm {norm:.4g})")
        return CameraMount(tuple(float(v) for v in q / norm), t)  # type: ignore[arg-type]
    tilt = _number(path, "mount", "tilt_deg", m.get("tilt_deg", 0.0))
    yaw = _number(path, "mount", "yaw_deg", m.get("yaw_deg", 0.0))
    R = axis_angle_matrix([0, 0, 1], math.radians(yaw)) @ \
        R_BODY_CAMERA_FORWARD @ axis_angle_matrix([1, 0, 0], math.radians(tilt))
    return CameraMount(tuple(matrix_to_quat(R)), t)  # type: ignore[arg-type]


def prior_from(cfg: dict[str, Any], path: str = "config") -> PriorConfig:
    p = cfg.get("prior", {})
    if not isinstance(p, dict):
        raise ConfigError(f"{path}: [prior] must be a table")
    values = {k: _number(path, "prior", k, v, positive=True) for k, v in p.items()}
    return PriorConfig(**values)


def min_free_bytes_from(cfg: dict[str, Any], path: str = "config") -> int:
    r = cfg.get("recording", {})
    if not isinstance(r, dict):
        raise ConfigError(f"{path}: [recording] must be a table")
    mb = _number(path, "recording", "min_free_mb", r.get("min_free_mb", 200), minimum=0.0)
    return int(mb * 1e6)


def check_out_dir(out: str) -> Path:
    """The output folder, made if missing; refused unless a flight log can be written in it."""
    path = output_folder(out)
    log_path = path / "flight.mcap"
    if log_path.exists() and log_path.is_dir():
        raise WirescanError(f"--out {out}: {log_path} is a folder")
    return path


def _positive_seconds(name: str, value: float | None) -> None:
    if value is not None and (not math.isfinite(value) or value <= 0):
        raise WirescanError(f"{name} {value:g}: must be a finite number of seconds > 0")


def run(args: argparse.Namespace) -> int:
    # everything the user gave is checked before the link starts
    cfg = load_config(args.config)
    path = args.config or "config"
    trigger = Trigger.parse(args.trigger)
    _positive_seconds("--duration", args.duration)
    _positive_seconds("--link-timeout", args.link_timeout)
    mount = mount_from(cfg, path)
    prior = prior_from(cfg, path)
    min_free = min_free_bytes_from(cfg, path)
    if not isinstance(cfg.get("camera", {}), dict):
        raise ConfigError(f"{path}: [camera] must be a table")
    clock = SystemClock()
    if args.camera not in camera_names():
        raise WirescanError(f"no camera backend {args.camera!r}; available: "
                            f"{', '.join(camera_names())}")
    camera = make_camera(args.camera, cfg.get("camera", {}), clock)
    key = load_signing_key(args.signing_key) if args.signing_key else None
    out = check_out_dir(args.out)
    link = VehicleLink(args.connect, clock=clock, signing_key=key).start()
    session = CaptureSession(link, camera, out, clock=clock, trigger=trigger, mount=mount,
                             prior=prior, min_free_bytes=min_free)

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
    print(f"\nrecorded {session.stats.photos} photo(s) to {out / 'flight.mcap'}")
    if session.failure is not None:
        raise CaptureFailed(f"capture stopped early: {session.failure} "
                            f"({session.stats.dropped} photo(s) not recorded)")
    return 0

"""`wirescan demo`: the README's first command.

Until the simulator's renderer and the processor land (issues 3 and 6) this
writes a small simulated flight log — three catenary wires over a sky
gradient, seen by a camera flying beside them, with noisy pose priors — and
prints its `inspect` summary. It becomes the full demo (simulate, process,
report) when those land.
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import cv2
import numpy as np

from capture.flightlog import Calibration, CameraMount, CaptureRecord, FlightLog, FlightLogWriter
from capture.flightlog import Origin
from capture.inspect_cmd import format_text
from capture.summary import summarize

WIDTH, HEIGHT, FOCAL_PX = 960, 640, 800.0
# camera optical frame (x right, y down, z forward) -> enu, looking north
R_ENU_CAMERA = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="run the built-in simulated flight and show the result")
    p.add_argument("--out", default="demo-out", help="output folder (default: demo-out)")
    p.add_argument("--seed", type=int, default=1)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "flight.mcap"
    print(f"[1/2] simulating a flight -> {path}", flush=True)
    write_demo_log(path, seed=args.seed)
    print("[2/2] inspecting the flight log", flush=True)
    print(format_text(summarize(FlightLog.open(path))))
    print(f"\nresult: {path.resolve()}")
    return 0


def wire_points(offset_e_m: float, height_m: float, sag_m: float, span_m: float = 120.0
                ) -> np.ndarray:
    """A catenary wire along east at north = 30 m, sampled every 0.25 m (enu)."""
    a = span_m**2 / (8 * sag_m)
    s = np.arange(-span_m / 2, span_m / 2, 0.25)
    z = height_m - sag_m + a * (np.cosh(s / a) - 1)
    return np.stack([s, np.full_like(s, 30.0 + offset_e_m), z], axis=1)


def render(position_enu: np.ndarray, wires: list[np.ndarray], rng: np.random.Generator
           ) -> np.ndarray:
    rows = np.linspace(0, 1, HEIGHT)[:, None, None]
    sky = (np.array([235, 200, 160]) * (1 - rows) + np.array([250, 235, 215]) * rows)
    img = np.repeat(sky, WIDTH, axis=1).astype(np.uint8)
    for pts in wires:
        cam = (pts - position_enu) @ R_ENU_CAMERA
        cam = cam[cam[:, 2] > 1.0]
        uv = FOCAL_PX * cam[:, :2] / cam[:, 2:3] + np.array([WIDTH / 2, HEIGHT / 2])
        cv2.polylines(img, [np.round(uv * 16).astype(np.int32)], False, (40, 40, 40), 2,
                      cv2.LINE_AA, shift=4)
    noise = rng.normal(0, 2.0, img.shape)
    return np.clip(img + noise, 0, 255).astype(np.uint8)


def write_demo_log(path: Path, *, seed: int = 1, photos: int = 6) -> None:
    rng = np.random.default_rng(seed)
    wires = [wire_points(0.0, 20.0 + 1.5 * k, 2.5) for k in range(3)]
    cal = Calibration(WIDTH, HEIGHT, (FOCAL_PX, 0, WIDTH / 2, 0, FOCAL_PX, HEIGHT / 2, 0, 0, 1))
    q_cam = _quat_xyzw(R_ENU_CAMERA)
    t0 = time.time_ns()
    now = [t0]  # the simulated clock: log times follow the simulated flight
    mount = CameraMount((0.5, 0.5, 0.5, 0.5))
    with FlightLogWriter(path, vehicle="demo (simulated)", camera="demo camera",
                         origin=Origin(43.7201, 10.4011, 12.0), camera_mount=mount,
                         clock=lambda: now[0]) as w:
        w.write_calibration(cal, t0)
        for i in range(photos):
            stamp = t0 + int(i * 2e9)
            for k in range(20):  # 10 Hz attitude between photos
                now[0] = stamp + k * 100_000_000
                w.write_mavlink("ATTITUDE", {"time_boot_ms": 1000 + i * 2000 + k * 100,
                                             "roll": 0.0, "pitch": 0.0, "yaw": 0.0},
                                sysid=1, compid=1)
            now[0] = stamp
            truth = np.array([-15.0 + 6.0 * i, 0.0, 19.0])
            prior = truth + rng.normal(0, [0.02, 0.02, 0.03])
            cap = CaptureRecord(
                seq=i, stamp_ns=stamp, position_enu_m=tuple(prior), q_enu_camera_xyzw=q_cam,
                position_sigma_m=(0.02, 0.02, 0.03), attitude_sigma_deg=0.5,
                gravity_camera=(0.0, 1.0, 0.0), attitude_age_ms=4.0, fix_age_ms=60.0)
            jpeg = cv2.imencode(".jpg", render(truth, wires, rng),
                                [cv2.IMWRITE_JPEG_QUALITY, 90])[1].tobytes()
            w.write_photo(jpeg, cap, seq=i, stamp_ns=stamp)


def _quat_xyzw(r: np.ndarray) -> tuple[float, float, float, float]:
    w = math.sqrt(max(0.0, 1 + r[0, 0] + r[1, 1] + r[2, 2])) / 2
    x = math.copysign(math.sqrt(max(0.0, 1 + r[0, 0] - r[1, 1] - r[2, 2])) / 2, r[2, 1] - r[1, 2])
    y = math.copysign(math.sqrt(max(0.0, 1 - r[0, 0] + r[1, 1] - r[2, 2])) / 2, r[0, 2] - r[2, 0])
    z = math.copysign(math.sqrt(max(0.0, 1 - r[0, 0] - r[1, 1] + r[2, 2])) / 2, r[1, 0] - r[0, 1])
    return (x, y, z, w)

"""What capture sustains on one core without loss: MAVLink messages/s and photos/s.

    .venv/bin/python bench/capture_rate.py [--seconds 5]

The emulated autopilot streams ATTITUDE, ATTITUDE_QUATERNION and HIGHRES_IMU at
rising rates over UDP on 127.0.0.1 while capture records (pattern camera,
1920x1080 JPEG, one photo every 0.1 s); the table compares what the autopilot
sent with what reached the flight log. Pinned to one CPU where the OS allows.
"""

from __future__ import annotations

import argparse
import os
import socket
import sys
import tempfile
import time
from pathlib import Path

from capture.cameras import PatternCamera
from capture.clock import SystemClock
from capture.flightlog import CameraMount, FlightLog
from capture.geo import EnuFrame
from capture.link import VehicleLink
from capture.recorder import CaptureSession, Trigger
from sim.autopilot import EmulatedAutopilot
from sim.scene import load_scene
from sim.trajectory import Trajectory
from sim.world import build_world

STREAMS = ("ATTITUDE", "ATTITUDE_QUATERNION", "HIGHRES_IMU")


def port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def run(traj, frame, hz: float, seconds: float, photo_interval: float) -> tuple:
    p = port()
    clock = SystemClock()
    rates = {"HEARTBEAT": 1.0, "SYSTEM_TIME": 1.0, "GLOBAL_POSITION_INT": 10.0,
             "GPS_RAW_INT": 5.0, **{s: hz for s in STREAMS}}
    ap = EmulatedAutopilot(traj, f"udpout:127.0.0.1:{p}", frame=frame, rates_hz=rates,
                           loop=True)
    link = VehicleLink(f"udpin:127.0.0.1:{p}", clock=clock)
    link._request_streams = lambda: None  # keep the benchmark's rates, not capture's
    with tempfile.TemporaryDirectory() as d:
        cam = PatternCamera({"width": 1920, "height": 1080}, clock)
        session = CaptureSession(link, cam, Path(d), clock=clock,
                                 trigger=Trigger("interval", photo_interval),
                                 mount=CameraMount((0.5, 0.5, 0.5, 0.5)))
        with ap:
            link.start()
            link.wait_connected(10)
            before = dict(ap.sent)
            t = time.monotonic()
            session.run(duration_s=seconds)
            elapsed = time.monotonic() - t
            link.stop()
            sent = {s: ap.sent[s] - before.get(s, 0) for s in STREAMS}
        log = FlightLog.open(Path(d) / "flight.mcap")
        got = {s: log.topics.get(f"/mavlink/{s}").count if f"/mavlink/{s}" in log.topics else 0
               for s in STREAMS}
        return sum(sent.values()) / elapsed, sum(got.values()) / elapsed, \
            len(log.photos) / elapsed, session.stats.dropped


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=5.0)
    args = ap.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    scene = load_scene("drone-3wire")
    traj = Trajectory(build_world(scene), scene.seed)
    frame = EnuFrame(*scene.origin)
    print(f"{'stream Hz':>9s} {'sent msg/s':>11s} {'logged msg/s':>13s} {'loss %':>7s} "
          f"{'photos/s':>9s} {'dropped':>8s}")
    for hz in (50, 100, 200, 400):
        sent, got, photos, dropped = run(traj, frame, hz, args.seconds, 0.1)
        loss = 100 * max(0.0, 1 - got / sent) if sent else 0.0
        print(f"{hz:9d} {sent:11.0f} {got:13.0f} {loss:7.2f} {photos:9.1f} {dropped:8d}",
              flush=True)
    sys.exit(0)


if __name__ == "__main__":
    main()

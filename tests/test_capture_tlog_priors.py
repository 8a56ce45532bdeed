"""Pose priors on a real vehicle's telemetry, replayed at flight speed.

The ArduPlane .tlog in ../shared/data is played to capture over UDP with each
message sent when the autopilot's own clock (``time_boot_ms``) says, so the
vehicle flies at its real speed (the log's file timestamps do not: they run
1-30x faster than its boot clock). The player notes the wall-clock time at
which it played boot time b0, which gives every exposure its instant on the
log's timeline independently of capture's clock sync. Each position prior is
compared with the log's own track there: its GLOBAL_POSITION_INT fixes,
interpolated with their velocities (cubic Hermite).
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import shared_data
from mavlink_helpers import free_port

from capture.cameras import PatternCamera
from capture.clock import SystemClock
from capture.flightlog import CameraMount, FlightLog
from capture.geo import EnuFrame
from capture.link import VehicleLink
from capture.mavlink_io import connect, mavlink
from capture.recorder import CaptureSession, Trigger
from sim.replay import recorded_messages

MOUNT = CameraMount((0.5, 0.5, 0.5, 0.5))  # forward camera, no lever arm
# The part of the flight where the aircraft moves: take-off roll at ~575 s of boot time,
# then a climb to ~100 m at 18-28 m/s until the log ends at 659 s. Played: 40 s of it, the
# take-off's acceleration (0.5 m/s at 587 s, 16.5 at 598) and the climb at 16-28 m/s, with
# a photo every 0.2 s (5 Hz: the GLOBAL_POSITION_INT fixes come at ~2 Hz, so most priors
# are extrapolated or interpolated between fixes). The whole 93 s of flight at 2 Hz took
# 97 s of the suite for the same checks on ~180 priors.
FLIGHT_BOOT_S = (586.0, 626.0)
PHOTO_INTERVAL_S = 0.2


def boot_timed(tlog: Path) -> list[tuple[float, bytes, object]]:
    """(boot s, packet, decoded message) of the vehicle's messages, in file order, each at
    the newest boot time seen so far (messages without one go with the last)."""
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    out = []
    boot = None
    for rec in recorded_messages(tlog):
        msgs = parser.parse_buffer(rec.packet) or []
        if not msgs:
            continue
        msg = msgs[0]
        t = getattr(msg, "time_boot_ms", None)
        if t is not None:
            boot = t / 1000 if boot is None else max(boot, t / 1000)
        if boot is not None:
            out.append((boot, rec.packet, msg))
    return out


class FlightSpeedPlayer(threading.Thread):
    def __init__(self, messages, uri: str, start_s: float, end_s: float) -> None:
        super().__init__(daemon=True)
        self.messages = [m for m in messages if start_s <= m[0] <= end_s]
        self.uri = uri
        self.b0 = self.messages[0][0]
        self.wall0_ns: int | None = None

    def boot_s(self, wall_ns: int) -> float:
        """The log's boot time played at wall-clock ``wall_ns``."""
        assert self.wall0_ns is not None
        return self.b0 + (wall_ns - self.wall0_ns) / 1e9

    def run(self) -> None:
        conn = connect(self.uri, source_system=2, source_component=1)
        m0 = time.monotonic()
        self.wall0_ns = time.time_ns() - int((time.monotonic() - m0) * 1e9)
        try:
            for boot, packet, _ in self.messages:
                wait = m0 + (boot - self.b0) - time.monotonic()
                if wait > 0:
                    time.sleep(wait)
                try:
                    conn.write(packet)
                except OSError:
                    pass
        finally:
            conn.close()


def hermite_track(messages, frame: EnuFrame):
    """The log's own track: GLOBAL_POSITION_INT in ``frame`` (enu), with velocities."""
    rows = {}
    for _, _, m in messages:
        if m.get_type() == "GLOBAL_POSITION_INT":
            rows[m.time_boot_ms] = m
    ts = np.array(sorted(rows)) / 1000
    p = np.array([frame.to_enu(rows[k].lat / 1e7, rows[k].lon / 1e7, rows[k].alt / 1000)
                  for k in sorted(rows)])
    v = np.array([[rows[k].vy / 100, rows[k].vx / 100, -rows[k].vz / 100] for k in sorted(rows)])

    def at(t: float) -> np.ndarray:
        i = int(np.clip(np.searchsorted(ts, t), 1, len(ts) - 1))
        t0, t1 = ts[i - 1], ts[i]
        h = t1 - t0
        s = (t - t0) / h
        h00, h10 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s
        h01, h11 = -2 * s**3 + 3 * s**2, s**3 - s**2
        return h00 * p[i - 1] + h10 * h * v[i - 1] + h01 * p[i] + h11 * h * v[i]

    return at, ts


@pytest.mark.slow
def test_tlog_at_flight_speed_priors_within_3_sigma(tmp_path: Path) -> None:
    tlog = shared_data("flightlogs/cuav-cmac-2016-arduplane.tlog")
    messages = boot_timed(tlog)
    port = free_port()
    clock = SystemClock()
    link = VehicleLink(f"udpin:127.0.0.1:{port}", clock=clock).start()
    session = CaptureSession(link, PatternCamera({"width": 160, "height": 120}, clock),
                             tmp_path, clock=clock, trigger=Trigger("interval", PHOTO_INTERVAL_S),
                             mount=MOUNT, min_free_bytes=0)
    player = FlightSpeedPlayer(messages, f"udpout:127.0.0.1:{port}", *FLIGHT_BOOT_S)
    player.start()
    try:
        assert link.wait_connected(15), "capture never synced to the replayed vehicle"
        session.run(duration_s=FLIGHT_BOOT_S[1] - FLIGHT_BOOT_S[0] - 3.0)
    finally:
        player.join()
        link.stop()
    log = FlightLog.open(tmp_path / "flight.mcap")
    o = log.origin
    assert o is not None
    track, fix_ts = hermite_track(messages, EnuFrame(o.lat_deg, o.lon_deg, o.alt_m))
    caps = [c for c in log.captures if c.lat_deg is not None]
    assert len(caps) >= 150
    rows = []
    for c in caps:
        b = player.boot_s(c.stamp_ns)
        if not fix_ts[0] <= b <= fix_ts[-1]:
            continue
        err = np.asarray(c.position_enu_m) - track(b)
        fix_h, fix_v = c.extra["fix_sigma_m"]
        rows.append((*err, *c.position_sigma_m, c.fix_age_ms, c.extra["stale"],
                     np.linalg.norm(c.extra["velocity_enu_m_s"][:2]), fix_h, fix_v))
    a = np.array(rows, dtype=float)
    err, sig = a[:, :3], a[:, 3:6]
    inside = np.all(np.abs(err) <= 3 * sig, axis=1)
    horiz = np.hypot(err[:, 0], err[:, 1])
    fast = a[:, 8] > 15
    # the part of sigma that is not the fix's own accuracy (which the log's track shares):
    # sync, interpolation and extrapolation. The errors against the track are theirs.
    fix_sig = np.column_stack([a[:, 9], a[:, 9], a[:, 10]])
    motion = np.sqrt(np.maximum(sig**2 - fix_sig**2, 0))
    inside_motion = np.all(np.abs(err) <= 3 * motion + 0.05, axis=1)
    print(f"\n{len(a)} priors ({fast.sum()} at > 15 m/s): {inside.mean():.1%} within 3 sigma; "
          f"horizontal error median {np.median(horiz):.2f} m, max {horiz.max():.2f} m; "
          f"sigma_h median {np.median(sig[:, 0]):.2f} m, max {sig[:, 0].max():.2f} m; "
          f"fix age median {np.median(a[:, 6]):.0f} ms, max {a[:, 6].max():.0f} ms; "
          f"stale {int(a[:, 7].sum())}; within 3x the motion part of sigma (+5 cm): "
          f"{inside_motion.mean():.1%}, its median {np.median(motion[:, 0]):.2f} m")
    assert fast.sum() >= 100, "the test must cover the flight at speed"
    assert inside.mean() >= 0.99
    # and the sigma is honest without the fix's accuracy to hide in: the motion terms alone
    # cover the errors (5 cm: the log's 1e-7 deg and mm resolution, rounding of vx/vy)
    assert inside_motion.mean() >= 0.99

"""A tiny MAVLink vehicle for the base-install check: pymavlink only, no `sim`.

    python mavlink_peer.py PORT SECONDS

Listens on udp 127.0.0.1:PORT, and once a peer has spoken: HEARTBEAT 1 Hz,
SYSTEM_TIME 1 Hz, ATTITUDE 50 Hz, GLOBAL_POSITION_INT 10 Hz, GPS_RAW_INT
5 Hz; answers TIMESYNC and acknowledges every COMMAND_LONG. The vehicle flies
east at 5 m/s, 40 m up, level. It stops by itself after SECONDS.
"""

from __future__ import annotations

import sys
import time

from pymavlink import mavutil

M = mavutil.mavlink


def main(port: int, seconds: float) -> None:
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=1,
                                      source_component=1, dialect="common")
    t0 = time.monotonic()
    next_at = {"hb": 0.0, "st": 0.0, "att": 0.0, "pos": 0.0, "gps": 0.0}
    period = {"hb": 1.0, "st": 1.0, "att": 0.02, "pos": 0.1, "gps": 0.2}
    heard = False
    while time.monotonic() - t0 < seconds:
        msg = conn.recv_match(blocking=True, timeout=0.005)
        if msg is not None and msg.get_type() != "BAD_DATA":
            heard = True
            kind = msg.get_type()
            if kind == "TIMESYNC" and msg.tc1 == 0:
                conn.mav.timesync_send(time.monotonic_ns() - int(t0 * 1e9), msg.ts1)
            elif kind == "COMMAND_LONG":
                conn.mav.command_ack_send(msg.command, M.MAV_RESULT_ACCEPTED)
        if not heard:
            continue
        now = time.monotonic()
        boot_ms = int((now - t0) * 1000)
        east_m = 5.0 * (now - t0)
        for key, due in next_at.items():
            if now < due:
                continue
            next_at[key] = now + period[key]
            if key == "hb":
                conn.mav.heartbeat_send(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                        M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 0,
                                        M.MAV_STATE_ACTIVE)
            elif key == "st":
                conn.mav.system_time_send(int(time.time() * 1e6), boot_ms)
            elif key == "att":
                conn.mav.attitude_send(boot_ms, 0.0, 0.0, 1.5708, 0.0, 0.0, 0.0)
            elif key == "pos":
                lat = int(43.72 * 1e7)
                lon = int((10.40 + east_m / 80_500.0) * 1e7)
                conn.mav.global_position_int_send(boot_ms, lat, lon, 52_000, 40_000,
                                                  0, 500, 0, 9000)
            elif key == "gps":
                lat = int(43.72 * 1e7)
                lon = int((10.40 + east_m / 80_500.0) * 1e7)
                conn.mav.gps_raw_int_send(boot_ms * 1000, 6, lat, lon, 52_000, 70, 90,
                                          500, 9000, 18)


if __name__ == "__main__":
    main(int(sys.argv[1]), float(sys.argv[2]))

"""A recording process for the crash tests: photos at ~10 Hz, telemetry at 50 Hz.

Prints ``photo <seq> <monotonic_s>`` after each photo's write call returns, and
``ready`` once the writer is open. Stops only when killed or sent SIGTERM.
"""

from __future__ import annotations

import sys
import time

from conftest import CAL, MOUNT, ORIGIN, capture_record, jpeg

from capture.flightlog import FlightLogWriter

path = sys.argv[1]
images = [jpeg(i, (480, 640)) for i in range(4)]
with FlightLogWriter(path, origin=ORIGIN, camera_mount=MOUNT, vehicle="crash test") as w:
    w.write_calibration(CAL)
    print("ready", flush=True)
    seq = 0
    next_photo = time.monotonic()
    while True:
        now = time.monotonic()
        if now >= next_photo:
            stamp = time.time_ns()
            w.write_photo(images[seq % 4], capture_record(seq, stamp), seq=seq, stamp_ns=stamp)
            print(f"photo {seq} {time.monotonic():.6f}", flush=True)
            seq += 1
            next_photo += 0.1
        w.write_mavlink("ATTITUDE", {"time_boot_ms": int(now * 1000), "roll": 0.0,
                                     "pitch": 0.0, "yaw": 0.0}, sysid=1, compid=1)
        time.sleep(0.02)

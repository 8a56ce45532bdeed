"""Clock sync on synthetic samples: jumps of the autopilot's clock are found, jitter is not."""

from __future__ import annotations

import numpy as np

from capture.timesync import TimeSync

OFFSET_NS = 1_765_555_200_000_000_000  # host UNIX ns at the autopilot's boot


def feed_arrivals(ts: TimeSync, rng, t0_s: float, t1_s: float, jump_s: float = 0.0,
                  delay_max_s: float = 0.3) -> None:
    """50 Hz telemetry whose link delay is uniform in [0, delay_max_s] (a busy radio)."""
    for t in np.arange(t0_s, t1_s, 0.02):
        boot = int((t + jump_s) * 1e9)
        ts.add_arrival(boot, OFFSET_NS + int((t + rng.uniform(0, delay_max_s)) * 1e9))


def test_arrival_jitter_is_not_a_jump_and_jumps_are_found() -> None:
    rng = np.random.default_rng(0)
    ts = TimeSync()
    feed_arrivals(ts, rng, 0.0, 20.0)
    assert ts.jumps == [], "300 ms of delay jitter is not a clock jump"
    assert ts.state().source == "arrival"
    # the sync's sigma: the median extra delay over the least delayed message (~150 ms)
    assert 0.1 < ts.sigma_s() < 0.2
    feed_arrivals(ts, rng, 20.0, 30.0, jump_s=5.0)
    feed_arrivals(ts, rng, 30.0, 40.0, jump_s=2.0)  # then -3 s
    feed_arrivals(ts, rng, 40.0, 50.0, jump_s=3.0)  # then +1 s: over twice the 0.3 s jitter
    steps = [j.step_s for j in ts.jumps]
    assert len(steps) == 3, steps
    assert abs(steps[0] - 5.0) < 0.35 and abs(steps[1] + 3.0) < 0.35, steps
    assert abs(steps[2] - 1.0) < 0.35, steps
    # after the jumps the mapping follows the new clock
    host = OFFSET_NS + int(49.0 * 1e9)
    assert abs(ts.boot_ns(host) - int(52.0 * 1e9)) < 0.35e9


def test_timesync_jump_is_found_with_its_step() -> None:
    ts = TimeSync()
    for k in range(40):
        host = OFFSET_NS + k * 200_000_000
        ts.add_timesync(host, k * 200_000_000 + 1_000_000, host + 2_000_000)  # 2 ms rtt
    assert ts.jumps == [] and ts.state().source == "timesync"
    assert abs(ts.sigma_s() - 0.001) < 1e-4  # half the round trip
    for k in range(40, 60):
        host = OFFSET_NS + k * 200_000_000
        ts.add_timesync(host, k * 200_000_000 + 1_000_000 + 5_000_000_000, host + 2_000_000)
    assert len(ts.jumps) == 1 and abs(ts.jumps[0].step_s - 5.0) < 0.01

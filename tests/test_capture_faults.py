"""Capture under faults: kill -9, a full disk, garbage, gaps, clock jumps, outages.

Every test runs the real capture code against the emulated autopilot over UDP
on 127.0.0.1; what a ground station is told is received by a pymavlink ground
station on its own socket, and checked against what the flight log holds.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Self

import numpy as np
import pytest
from mavlink_helpers import free_port, scene_trajectory

from capture.cameras import PatternCamera
from capture.clock import SystemClock
from capture.flightlog import CameraMount, FlightLog
from capture.link import VehicleLink
from capture.mavlink_io import connect
from capture.mavlink_io import mavlink as M
from capture.recorder import CaptureSession, Trigger
from capture.summary import summarize
from sim.autopilot import EmulatedAutopilot, Faults

MOUNT = CameraMount((0.5, 0.5, 0.5, 0.5))


class GroundStation:
    """A pymavlink ground station: heartbeats to capture, keeps what capture tells it."""

    def __init__(self, port: int) -> None:
        self.conn = connect(f"udpout:127.0.0.1:{port}", source_system=255,
                            source_component=190)
        self.captured: list[tuple[float, object]] = []  # (monotonic s, CAMERA_IMAGE_CAPTURED)
        self.statustext: list[str] = []  # chunked texts joined (MAVLink 2 id, chunk_seq)
        self._chunks: dict[int, list[str]] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self) -> Self:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(5)
        self.conn.close()

    def _run(self) -> None:
        next_hb = 0.0
        while not self._stop.is_set():
            if time.monotonic() >= next_hb:  # capture answers every peer heard lately
                self.conn.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                next_hb = time.monotonic() + 0.3
            msg = self.conn.recv_match(blocking=True, timeout=0.02)
            if msg is None:
                continue
            if msg.get_type() == "CAMERA_IMAGE_CAPTURED":
                self.captured.append((time.monotonic(), msg))
            elif msg.get_type() == "STATUSTEXT":
                if msg.id == 0:
                    self.statustext.append(msg.text)
                    continue
                parts = self._chunks.setdefault(msg.id, [])
                parts.append(msg.text)
                if len(msg.text) < 50:  # the last chunk
                    self.statustext.append("".join(self._chunks.pop(msg.id)))

    def announced(self) -> list[object]:
        """The photos announced as taken (capture_result 1)."""
        return [m for _, m in list(self.captured) if m.capture_result == 1]

    def wait_statustext(self, *words: str, timeout: float = 5.0) -> bool:
        """Until a text holding every one of ``words`` has arrived (the ground station's
        thread may be scheduled late on a loaded machine: what capture sent just before
        it finished is then still in the socket)."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if any(all(w in t for w in words) for t in list(self.statustext)):
                return True
            time.sleep(0.01)
        return False

    def wait_announced(self, n: int, timeout: float) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if len(self.announced()) >= n:
                return True
            time.sleep(0.002)
        return False


def capture_process(port: int, out: Path, config: Path, *extra: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "capture.cli", "capture", "--connect",
                             f"udpin:127.0.0.1:{port}", "--camera", "pattern", "--trigger",
                             "interval:0.1s", "--out", str(out), "--config", str(config),
                             "--link-timeout", "20", *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def assert_announced_on_disk(announced: list, path: Path) -> FlightLog:
    log = FlightLog.open(path)
    on_disk = {p.stamp_ns // 1000: p.seq for p in log.photos}
    priors = {c.seq for c in log.captures}
    for m in announced:
        assert m.time_utc in on_disk, f"photo {m.image_index} announced but not in the file"
        assert on_disk[m.time_utc] in priors, f"photo {m.image_index} without its prior"
    return log


@pytest.mark.slow
def test_kill_9_at_20_moments_keeps_every_announced_photo(tmp_path: Path) -> None:
    """Half the kills land right as the k-th photo is announced (the moment the old code
    lost it), half at delays that step through the trigger period's phases."""
    _scene, _world, traj, frame = scene_trajectory()
    port = free_port()
    config = tmp_path / "c.toml"
    config.write_text("[camera]\nwidth = 640\nheight = 480\n[recording]\nmin_free_mb = 1\n")
    moments = [("announced", k) for k in range(1, 11)] + \
              [("after", 0.3 + 0.137 * k) for k in range(10)]
    checked = 0
    with EmulatedAutopilot(traj, f"udpout:127.0.0.1:{port}", frame=frame, loop=True), \
            GroundStation(port) as gcs:
        for i, (kind, value) in enumerate(moments):
            out = tmp_path / f"run{i}"
            before = len(gcs.captured)
            base = len(gcs.announced())
            child = capture_process(port, out, config)
            try:
                first = 1 if kind == "after" else int(value)
                assert gcs.wait_announced(base + first, 30), f"run {i}: no photo announced"
                if kind == "after":
                    time.sleep(value)
            finally:
                child.send_signal(signal.SIGKILL)
                child.communicate(timeout=10)
            time.sleep(0.2)  # what was sent before the kill arrives
            announced = [m for _, m in gcs.captured[before:] if m.capture_result == 1]
            assert announced, f"run {i}"
            log = assert_announced_on_disk(announced, out / "flight.mcap")
            assert log.recovery is not None  # it was killed, not finished
            checked += len(announced)
    assert checked >= 20 + sum(range(1, 11))


@pytest.mark.slow
def test_full_disk_stops_announces_and_fails(tmp_path: Path, tmpfs) -> None:
    """A 4 MB disk and no free-space threshold: the photo that would not fit is not taken
    on trust; capture stops, tells the ground station, finishes the file, exits non-zero."""
    disk = tmpfs("4m")
    _scene, _world, traj, frame = scene_trajectory()
    port = free_port()
    config = tmp_path / "c.toml"
    config.write_text("[camera]\nwidth = 640\nheight = 480\n[recording]\nmin_free_mb = 0\n")
    with EmulatedAutopilot(traj, f"udpout:127.0.0.1:{port}", frame=frame, loop=True), \
            GroundStation(port) as gcs:
        child = capture_process(port, disk, config, "--duration", "60")
        _out, err = child.communicate(timeout=90)
        time.sleep(0.3)
    assert child.returncode not in (0, None), err
    assert "disk full" in err.strip().splitlines()[-1]
    announced = gcs.announced()
    assert len(announced) >= 5
    log = assert_announced_on_disk(announced, disk / "flight.mcap")
    assert log.recovery is None, "the file is finished: room was kept for its end"
    assert len(log.photos) == len(announced)
    assert any("disk full" in t for t in gcs.statustext), gcs.statustext
    assert any("disk full" in e.data.message for e in log.events)
    # the photo that did not fit, and any taken after it before the trigger stopped, are
    # announced as not taken (result 0), and each of them is a "not recorded" event
    failed = [m for _, m in gcs.captured if m.capture_result == 0]
    assert 1 <= len(failed) <= 3, [m.image_index for m in failed]
    assert min(m.image_index for m in failed) > max(m.image_index for m in announced)
    not_recorded = [e for e in log.events if e.data.message.startswith("photo ")
                    and "not recorded" in e.data.message]
    assert len(not_recorded) == len(failed)


@pytest.mark.slow
def test_disk_filled_by_another_process_kills_the_writer(tmp_path: Path, tmpfs) -> None:
    """Something else fills the disk: the writer dies on its next flush. Capture stops
    triggering, says so, and exits non-zero; every photo it announced is in the file."""
    disk = tmpfs("16m")
    _scene, _world, traj, frame = scene_trajectory()
    port = free_port()
    config = tmp_path / "c.toml"
    config.write_text("[camera]\nwidth = 320\nheight = 240\n[recording]\nmin_free_mb = 0\n")
    with EmulatedAutopilot(traj, f"udpout:127.0.0.1:{port}", frame=frame, loop=True), \
            GroundStation(port) as gcs:
        child = capture_process(port, disk, config, "--duration", "60")
        try:
            assert gcs.wait_announced(5, 30)
            with open(disk / "filler", "wb") as f:  # fill it to the last byte
                try:
                    while True:
                        f.write(b"\0" * 65536)
                        f.flush()
                except OSError:
                    pass
            _out, err = child.communicate(timeout=60)
        finally:
            if child.poll() is None:
                child.kill()
                child.communicate()
        time.sleep(0.3)
    assert child.returncode not in (0, None), err
    assert any("triggering stopped" in t for t in gcs.statustext), gcs.statustext
    announced = gcs.announced()
    assert_announced_on_disk(announced, disk / "flight.mcap")
    assert len(announced) >= 5


# ---------------------------------------------------------------------- in-process faults
class LossyRelay:
    """UDP between the autopilot and capture that loses a fraction of the datagrams from
    the vehicle (one MAVLink message each) after they were numbered: a lossy radio."""

    def __init__(self, to_port: int, loss: float, seed: int = 1) -> None:
        import socket

        self.port = free_port()
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", self.port))
        self.sock.settimeout(0.05)
        self.out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.out.settimeout(0.05)
        self.to = ("127.0.0.1", to_port)
        self.loss = loss
        self.rng = np.random.default_rng(seed)
        self.dropped = 0
        self.vehicle: tuple | None = None
        self._stop = threading.Event()
        self._threads = [threading.Thread(target=self._up, daemon=True),
                         threading.Thread(target=self._down, daemon=True)]

    def __enter__(self) -> Self:
        for t in self._threads:
            t.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(2)
        self.sock.close()
        self.out.close()

    def _up(self) -> None:  # vehicle -> capture, lossy
        while not self._stop.is_set():
            try:
                data, addr = self.sock.recvfrom(65536)
            except OSError:
                continue
            self.vehicle = addr
            if self.rng.random() < self.loss:
                self.dropped += 1
                continue
            self.out.sendto(data, self.to)

    def _down(self) -> None:  # capture -> vehicle
        while not self._stop.is_set():
            try:
                data, _ = self.out.recvfrom(65536)
            except OSError:
                continue
            if self.vehicle is not None:
                self.sock.sendto(data, self.vehicle)


def run_session(out: Path, seconds: float, *, faults: Faults | None = None,
                trigger: Trigger | None = None, setup=None, relay_loss=None,
                **ap_kw):
    _scene, _world, traj, frame = scene_trajectory()
    port = free_port()
    clock = SystemClock()
    relay = LossyRelay(port, relay_loss) if relay_loss is not None else None
    ap_port = relay.port if relay is not None else port
    ap = EmulatedAutopilot(traj, f"udpout:127.0.0.1:{ap_port}", frame=frame, loop=True,
                           faults=faults, **ap_kw)
    link = VehicleLink(f"udpin:127.0.0.1:{port}", clock=clock)
    session = CaptureSession(link, PatternCamera({"width": 320, "height": 240}, clock), out,
                             clock=clock, trigger=trigger or Trigger("interval", 0.2),
                             mount=MOUNT)
    if relay is not None:
        relay.__enter__()
    try:
        with ap:
            link.start()
            try:
                assert link.wait_connected(10)
                if setup is not None:
                    setup(port, ap, link, session)
                session.run(duration_s=seconds)
            finally:
                link.stop()
    finally:
        if relay is not None:
            relay.__exit__()
    session.relay = relay
    return session, FlightLog.open(out / "flight.mcap"), ap


@pytest.mark.slow
def test_outage_makes_priors_stale_and_the_trigger_does_not_burst(tmp_path: Path) -> None:
    """A 4 s link outage: photos go on at the trigger's pace (no catch-up burst after it),
    their priors carry the fix forward with the velocity, their sigma grows with the age,
    and they are marked stale; before and after, priors are fresh."""
    _session, log, _ap = run_session(tmp_path, 12.0, faults=Faults(link_drops=[(4.0, 4.0)]))
    caps = log.captures
    stamps = np.array([c.stamp_ns for c in caps]) / 1e9
    gaps = np.diff(stamps)
    assert gaps.min() > 0.2 * 0.8, f"a burst: photos {gaps.min():.3f} s apart"
    stale = [c for c in caps if c.extra["stale"]]
    fresh = [c for c in caps if not c.extra["stale"]]
    assert len(stale) >= 10 and len(fresh) >= 10
    # stale: beyond 2.5 sample periods of the 10 Hz fixes or of the 50 Hz attitude
    for c in stale:
        assert c.fix_age_ms > 250 or c.attitude_age_ms > 50, c
    for c in fresh:
        assert c.fix_age_ms <= 250 and c.attitude_age_ms <= 50, c
    assert sum(c.fix_age_ms > 1000 for c in stale) >= 10
    assert summarize(log, check_images=False)["priors"]["stale"] == len(stale)  # inspect's
    # sigma grows with the age: the stalest prior has the largest sigma
    ages = np.array([c.fix_age_ms for c in stale])
    sig = np.array([c.position_sigma_m[0] for c in stale])
    assert sig[np.argmax(ages)] == sig.max()
    assert sig.max() > 3 * min(c.position_sigma_m[0] for c in fresh)
    events = [e.data.message for e in log.events]
    assert any(m.startswith("link lost: nothing heard") for m in events), events
    assert "link regained" in events


@pytest.mark.slow
def test_clock_jumps_are_events(tmp_path: Path) -> None:
    _session, log, _ap = run_session(tmp_path, 9.0,
                                   faults=Faults(clock_jumps=[(3.0, 5.0), (6.0, -3.0)]))
    jumps = [e.data.message for e in log.events if e.data.message.startswith("clock jump")]
    assert len(jumps) == 2, jumps
    steps = [float(m.split("stepped by ")[1].split()[0]) for m in jumps]
    assert abs(steps[0] - 5.0) < 0.01 and abs(steps[1] + 3.0) < 0.01, steps
    # the photos after the jumps are still placed on the autopilot's (jumped) timeline
    ages = [c.attitude_age_ms for c in log.captures if c.stamp_ns > log.captures[0].stamp_ns]
    assert np.median(ages) < 25


@pytest.mark.slow
def test_sequence_gaps_are_counted_per_source(tmp_path: Path) -> None:
    """10% of the autopilot's messages lost on the way: the loss is counted for its
    (system, component), within 4 binomial sigmas of the true rate."""
    session, log, _ap = run_session(tmp_path, 7.0, relay_loss=0.10)
    st = session.link.status
    lost, got = st.source_lost[(1, 1)], st.source_received[(1, 1)]
    n = lost + got
    assert n > 1000
    # counted from the sequence numbers alone: against what the relay really dropped
    # (its count also holds the messages sent before capture listened, and after)
    assert lost <= session.relay.dropped
    assert abs(lost / n - 0.10) < 4 * np.sqrt(0.1 * 0.9 / n), lost / n
    events = [e.data.message for e in log.events if "sequence gaps" in e.data.message]
    assert events and "1/1:" in events[0]
    assert "MAVLink message(s) lost" in log.events[-1].data.message


@pytest.mark.slow
def test_garbage_on_the_port_is_not_a_lost_link(tmp_path: Path) -> None:
    """Random bytes sprayed at capture's port at ~1 MB/s: no false "link lost"."""
    rng = np.random.default_rng(3)
    stop = threading.Event()

    def spray(port, ap, link, session) -> None:
        import socket

        def run() -> None:
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
                while not stop.is_set():
                    s.sendto(rng.integers(0, 256, 1000, dtype=np.uint8).tobytes(),
                             ("127.0.0.1", port))
                    time.sleep(0.001)

        threading.Thread(target=run, daemon=True).start()

    try:
        session, log, _ap = run_session(tmp_path, 8.0, setup=spray)
    finally:
        stop.set()
    assert session.link.status.bad_data > 1000, "the garbage did arrive"
    events = [e.data.message for e in log.events]
    assert not any(m.startswith("link lost") for m in events), events
    assert len(log.photos) >= 25


@pytest.mark.slow
def test_interval_faster_than_the_camera_counts_missed_slots(tmp_path: Path) -> None:
    """A 5 ms interval: the camera cannot keep it; every slot without a photo is counted
    and logged, and photos + missed slots account for the whole recording time."""
    seconds = 4.0
    session, log, _ap = run_session(tmp_path, seconds, trigger=Trigger("interval", 0.005))
    st = session.stats
    assert st.missed_slots > 0
    slots = len(log.photos) + st.missed_slots + st.dropped
    stamps = [p.stamp_ns for p in log.photos]
    span_s = (max(stamps) - min(stamps)) / 1e9
    assert abs(slots - span_s / 0.005) < 0.05 * span_s / 0.005 + 5
    assert any("trigger slot(s) missed" in e.data.message for e in log.events)


@pytest.mark.slow
def test_writer_dying_mid_flight_stops_capture_and_says_so(tmp_path: Path) -> None:
    """The disk fails under the writer (ENOSPC on its stream after 5 photos, as a disk
    filled by someone else does): triggering stops, STATUSTEXT, the failure is kept for
    the exit code, every photo announced as taken is in the file, the rest result 0."""
    gcs_box: list[GroundStation] = []

    def inject(port, ap, link, session) -> None:
        gcs = GroundStation(port).__enter__()
        gcs_box.append(gcs)

        def fail_later() -> None:
            while session.stats.photos < 5:
                time.sleep(0.01)
            stream = session.writer._stream

            def enospc(data: bytes) -> int:
                raise OSError(28, "No space left on device")

            stream.write = enospc

        threading.Thread(target=fail_later, daemon=True).start()

    try:
        session, _log, _ap = run_session(tmp_path, 20.0, setup=inject,
                                        trigger=Trigger("interval", 0.1))
        # the ground station heard it (failed once under pytest-xdist with a fixed 0.3 s
        # here: its thread had not read the last texts yet)
        said = gcs_box[0].wait_statustext("triggering stopped", "writer stopped")
        time.sleep(0.3)
    finally:
        for g in gcs_box:
            g.__exit__()
    gcs = gcs_box[0]
    assert session.failure is not None and "writer stopped" in session.failure
    assert said, gcs.statustext
    announced = gcs.announced()
    assert len(announced) >= 5
    assert_announced_on_disk(announced, tmp_path / "flight.mcap")
    failed = [m for _, m in gcs.captured if m.capture_result == 0]
    assert failed and min(m.image_index for m in failed) > max(m.image_index for m in announced)
    assert session.stats.photos == len(announced)
    # it stopped at once: not 20 s of photos
    assert session._seq < 5 + 20


@pytest.mark.slow
def test_flood_of_10000_messages_per_second_every_loss_counted(tmp_path: Path) -> None:
    """A second source floods capture's port at 10 000 messages/s on top of the vehicle.
    Its losses are counted from the 8-bit sequence numbers: never more than were lost, a
    lower bound (a run of 256 or more lost in a row wraps the sequence unseen), reported
    per source; the vehicle's photos go on."""
    sent = [0]
    stop = threading.Event()

    def flood(port, ap, link, session) -> None:
        def run() -> None:
            conn = connect(f"udpout:127.0.0.1:{port}", source_system=7, source_component=42)
            period = 1e-4
            next_t = time.monotonic()
            while not stop.is_set() and sent[0] < 40_000:
                conn.mav.attitude_send(sent[0] % 2**32, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
                sent[0] += 1
                next_t += period
                wait = next_t - time.monotonic()
                if wait > 0:
                    time.sleep(wait)
            conn.close()

        threading.Thread(target=run, daemon=True).start()

    try:
        session, log, _ap = run_session(tmp_path, 8.0, setup=flood)
    finally:
        stop.set()
    st = session.link.status
    got, lost = st.source_received[(7, 42)], st.source_lost[(7, 42)]
    assert sent[0] >= 20_000
    assert got > 0.2 * sent[0]  # how much gets through depends on the machine's load
    unseen = sent[0] - got - lost
    print(f"\nflood: sent {sent[0]}, received {got}, counted lost {lost}, unseen {unseen}")
    assert unseen >= 0, "more counted than were lost"
    assert lost > 0
    events = [e.data.message for e in log.events if "sequence gaps" in e.data.message]
    assert any("7/42:" in m and "at least" in m for m in events), events
    assert len(log.photos) >= 25, "the vehicle's photos go on under the flood"

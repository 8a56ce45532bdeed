"""`wirescan sim replay`: play a recording as a live vehicle over MAVLink.

Plays a real MAVLink telemetry log (``.tlog``, as QGroundControl and MAVProxy
write them) or a wirescan flight log (its ``/mavlink/*`` topics) at recorded
speed or faster, so capture can be exercised on a real vehicle's telemetry.
A recording's ground-station messages (system id 255, and any system whose
HEARTBEAT says it is a GCS) are left out unless asked for: the replay is the
vehicle.
"""

from __future__ import annotations

import inspect
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

from capture.errors import WirescanError
from capture.flightlog import FlightLog, contract
from capture.mavlink_io import connect, encode, mavlink, mavutil

GCS_SYSID = 255


class ReplayError(WirescanError):
    """A recording that cannot be replayed."""


@dataclass(frozen=True)
class Recorded:
    t_s: float  # since the first replayed message
    name: str
    sysid: int
    compid: int
    packet: bytes


def recorded_messages(path: str | Path, *, include_gcs: bool = False) -> Iterator[Recorded]:
    path = Path(path)
    if not path.exists():
        raise ReplayError(f"{path}: no such file")
    with open(path, "rb") as f:
        head = f.read(8)
    if head.startswith(b"\x89MCAP"):
        yield from _from_flight_log(path, include_gcs)
    else:
        _check_tlog(path)
        yield from _from_tlog(path, include_gcs)


def _check_tlog(path: Path) -> None:
    """A .tlog is records of an 8-byte microsecond stamp and a MAVLink packet (0xFE v1,
    0xFD v2): anything else (a photo, a text file) is not one."""
    with open(path, "rb") as f:
        head = f.read(9)
    if len(head) < 9 or head[8] not in (0xFE, 0xFD):
        raise ReplayError(f"{path}: not a MAVLink .tlog or a wirescan flight log")


def _ground_stations(path: Path) -> set[int]:
    """System ids that announce themselves as ground stations (HEARTBEAT type GCS)."""
    conn = mavutil.mavlink_connection(str(path), dialect="ardupilotmega")
    found = {GCS_SYSID}
    try:
        while (msg := conn.recv_match(type="HEARTBEAT")) is not None:
            if msg.type == mavlink.MAV_TYPE_GCS:
                found.add(msg.get_srcSystem())
    finally:
        conn.close()
    return found


def _from_tlog(path: Path, include_gcs: bool) -> Iterator[Recorded]:
    gcs = set() if include_gcs else _ground_stations(path)
    conn = mavutil.mavlink_connection(str(path), dialect="ardupilotmega")
    t0 = None
    n = 0
    try:
        while True:
            try:
                msg = conn.recv_match()
            except Exception as exc:  # pymavlink on bytes that are no MAVLink
                raise ReplayError(f"{path}: not readable as a .tlog ({type(exc).__name__})"
                                  ) from None
            if msg is None:
                break
            if msg.get_type() == "BAD_DATA":
                continue
            if msg.get_srcSystem() in gcs:
                continue
            t = float(msg._timestamp)
            t0 = t if t0 is None else t0
            n += 1
            yield Recorded(t - t0, msg.get_type(), msg.get_srcSystem(), msg.get_srcComponent(),
                           bytes(msg.get_msgbuf()))
    finally:
        conn.close()
    if n == 0:
        raise ReplayError(f"{path}: no MAVLink messages in it (not a .tlog or .mcap flight log?)")


def _from_flight_log(path: Path, include_gcs: bool) -> Iterator[Recorded]:
    log = FlightLog.open(path, require=())
    topics = [t for t in log.topics if t.startswith(contract.MAVLINK_PREFIX)]
    if not topics:
        raise ReplayError(f"{path}: the flight log has no /mavlink/* topics to replay")
    encoders: dict[tuple[int, int], object] = {}
    t0 = None
    for m in log.messages(topics):
        name = m.topic.removeprefix(contract.MAVLINK_PREFIX)
        fields = dict(m.data)
        sysid, compid = int(fields.pop("_sysid", 1)), int(fields.pop("_compid", 1))
        if sysid == GCS_SYSID and not include_gcs:
            continue
        mav = encoders.get((sysid, compid))
        if mav is None:
            mav = encoders[(sysid, compid)] = mavlink.MAVLink(None, srcSystem=sysid,
                                                              srcComponent=compid)
        fn = getattr(mav, name.lower() + "_encode", None)
        if fn is None:
            continue  # a message of another dialect
        params = inspect.signature(fn).parameters
        values = {k: v for k, v in fields.items() if k in params}
        for k, p in params.items():  # a writer may leave fields out: they replay as 0
            if k not in values and p.default is inspect.Parameter.empty:
                values[k] = 0
        msg = encode(mav, name, values)
        t0 = m.log_time_ns if t0 is None else t0
        yield Recorded((m.log_time_ns - t0) / 1e9, name, sysid, compid, msg.pack(mav))


def replay(path: str | Path, uri: str, *, speed: float = 1.0, include_gcs: bool = False,
           start_s: float = 0.0, end_s: float | None = None,
           progress: Callable[[float, int], None] | None = None) -> int:
    """Send the recording to ``uri`` with its timing divided by ``speed``; return the count.

    Only the part of the recording from ``start_s`` to ``end_s`` (seconds) is played.
    """
    if speed <= 0:
        raise ReplayError("speed must be positive")
    conn = connect(uri, source_system=1, source_component=1)
    start = time.monotonic()
    sent = 0
    last_report = 0.0
    try:
        for rec in recorded_messages(path, include_gcs=include_gcs):
            if rec.t_s < start_s:
                continue
            if end_s is not None and rec.t_s > end_s:
                break
            wait = start + (rec.t_s - start_s) / speed - time.monotonic()
            if wait > 0:
                time.sleep(wait)
            try:
                conn.write(rec.packet)
            except OSError:
                pass  # no listener yet: a radio link loses it too
            sent += 1
            if progress is not None and rec.t_s - last_report >= 5.0:
                last_report = rec.t_s
                progress(rec.t_s, sent)
    finally:
        conn.close()
    return sent

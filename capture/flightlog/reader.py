"""Reader of wirescan flight logs (contract v1), whoever wrote them.

``FlightLog.open(path)`` makes one streaming pass over the file: it checks the
format, keeps the metadata, calibrations, capture records, events and the
timing of every topic, and remembers only a reference to each photo. Photos
are then streamed one at a time with :meth:`FlightLog.iter_photos`, so a log of
any size fits in memory. A file whose writer was killed is read up to its last
complete record; a file with damaged bytes in the middle is read past them (see
``scan``); :attr:`FlightLog.recovery` says which it was and what was lost.
Metadata records are checked against their ``crc32`` where they carry one; a
damaged record is reported in :attr:`FlightLog.metadata_problems` and never used
(``origin`` and ``camera_mount`` raise :class:`DamagedMetadataError`).
"""

from __future__ import annotations

import bisect
import logging
import math
import os
from array import array
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field, replace
from typing import Any

import cv2
import numpy as np
from mcap.records import Channel, Header, Message, Metadata, Schema

from ..errors import (
    DamagedMetadataError,
    LogNotFoundError,
    MissingTopicError,
    UndecodableImageError,
    UnsupportedVersionError,
    WrongFormatError,
)
from ..geo import EnuFrame
from . import contract, foxglove
from .messages import Decoders, image_fields, log_message, scan_messages
from .records import (
    ASSUMED_ATTITUDE_SIGMA_DEG,
    ASSUMED_POSITION_SIGMA_M,
    Calibration,
    CameraMount,
    CaptureRecord,
    LogMessage,
    Origin,
)
from .recovery import Recovery, make_recovery
from .scan import Damage, ScanEnd

log = logging.getLogger(__name__)

# How far apart an image's timestamp and its capture's stamp_ns may be and still be one
# photo, where a writer did not make them equal (rounding through float seconds: under a
# microsecond at today's epoch). 1 ms: triggered photos come at most ~10 per second (100 ms
# apart), and 1 ms at a survey's 15 m/s moves a prior by 1.5 cm; closer photos (a burst
# with one camera time, 1 us apart on import) join only where the pair is unambiguous.
JOIN_TOLERANCE_NS = 1_000_000


@dataclass
class TopicInfo:
    """One topic's schema and the times of its messages (log time, ns)."""

    topic: str
    schema_name: str
    message_encoding: str
    log_times_ns: array = field(default_factory=lambda: array("q"))

    @property
    def count(self) -> int:
        return len(self.log_times_ns)

    @property
    def first_ns(self) -> int | None:
        return min(self.log_times_ns) if self.log_times_ns else None

    @property
    def last_ns(self) -> int | None:
        return max(self.log_times_ns) if self.log_times_ns else None

    def mean_rate_hz(self) -> float | None:
        if self.count < 2:
            return None
        span = (self.last_ns - self.first_ns) / 1e9  # type: ignore[operator]
        return (self.count - 1) / span if span > 0 else None


@dataclass(frozen=True)
class PhotoRef:
    seq: int
    stamp_ns: int
    format: str
    size_bytes: int


@dataclass(frozen=True)
class Photo:
    """One photo with its pose prior (``capture`` is None where the log has none)."""

    seq: int
    stamp_ns: int
    format: str
    data: bytes
    capture: CaptureRecord | None
    log_path: str = ""

    def decode(self, flags: int = cv2.IMREAD_COLOR) -> np.ndarray:
        """The image as a numpy array (BGR by default); a typed error if it does not decode.

        The pixels as stored: an EXIF orientation tag (a phone held upright writes 6) is
        not applied, as the calibration (its width and height, K) and COLMAP, which reads
        the photos for SfM, both take them (OpenCV would turn the image: every such photo
        'did not match the calibration', or a tag 3 turned one by 180 deg unnoticed)."""
        buf = np.frombuffer(self.data, dtype=np.uint8)
        flags |= cv2.IMREAD_IGNORE_ORIENTATION
        try:
            img = cv2.imdecode(buf, flags) if buf.size else None
        except cv2.error as exc:  # e.g. a reduced-size decode of a 1x1 PNG
            if flags == cv2.IMREAD_COLOR | cv2.IMREAD_IGNORE_ORIENTATION:
                raise UndecodableImageError(
                    self.log_path, self.seq, f"photo seq {self.seq} ({len(self.data)} bytes) "
                    f"does not decode as {self.format} ({exc.err})") from None
            img = cv2.imdecode(buf, cv2.IMREAD_COLOR | cv2.IMREAD_IGNORE_ORIENTATION)
        if img is None:
            raise UndecodableImageError(
                self.log_path,
                self.seq,
                f"photo seq {self.seq} ({len(self.data)} bytes) does not decode as {self.format}",
            )
        return img


_INDEXED_TOPICS = {contract.TOPIC_IMAGE, contract.TOPIC_CAPTURE, contract.TOPIC_CALIBRATION,
                   contract.TOPIC_EVENT, contract.TOPIC_CAMERA_POSE}


def _pose_fields(msg: Any, publish_ns: int) -> tuple[int, tuple, tuple] | None:
    """(stamp, position, q_xyzw) of a ``foxglove.PoseInFrame`` in ``enu`` (protobuf or its
    JSON form), None for one in another frame or without a usable pose."""
    if isinstance(msg, dict):
        if msg.get("frame_id") != "enu":
            return None
        ts, pose = msg.get("timestamp") or {}, msg.get("pose") or {}
        stamp = int(ts["sec"]) * 10**9 + int(ts.get("nsec", 0)) if "sec" in ts else publish_ns
        pos, q = pose.get("position") or {}, pose.get("orientation") or {}
        p = tuple(float(pos.get(k, 0.0)) for k in "xyz")
        r = tuple(float(q.get(k, 0.0)) for k in "xyzw")
    else:
        if getattr(msg, "frame_id", None) != "enu":
            return None
        stamp = msg.timestamp.ToNanoseconds() if msg.HasField("timestamp") else publish_ns
        pp, qq = msg.pose.position, msg.pose.orientation
        p, r = (pp.x, pp.y, pp.z), (qq.x, qq.y, qq.z, qq.w)
    if not all(math.isfinite(v) for v in p + r) or sum(v * v for v in r) < 1e-12:
        return None
    return stamp, p, r


class FlightLog:
    """An opened flight log. Build it with :meth:`open`."""

    def __init__(self, path: str) -> None:
        self.path = path
        self.metadata: dict[str, dict[str, str]] = {}
        self.topics: dict[str, TopicInfo] = {}
        self.calibrations: list[Calibration] = []
        self.captures: list[CaptureRecord] = []
        self.photos: list[PhotoRef] = []
        self.events: list[LogMessage] = []
        self.warnings: list[str] = []
        self.recovery: Recovery | None = None
        self.library = ""
        # name -> why the record cannot be trusted (its values are not in ``metadata``)
        self.metadata_problems: dict[str, str] = {}
        self.metadata_verified: set[str] = set()
        # photo messages that could not be read as a foxglove.CompressedImage: (seq, why)
        self.unreadable_photos: list[tuple[int, str]] = []
        self._damaged_metadata: dict[str, dict[str, str]] = {}
        self._captures_by_key: dict[tuple[int, int], CaptureRecord] = {}
        # (the image message's MCAP sequence, its stamp) -> the photo's seq, where a
        # writer's sequence numbers are not the photos' seq (see _join_photos)
        self._photo_seq: dict[tuple[int, int], int] = {}
        self._joined_captures: set[int] = set()  # id() of the captures a photo took
        # /camera/pose messages (stamp, position, q): the prior of a photo without a
        # capture record (a writer that sends the viewers' topic only)
        self._camera_poses: list[tuple[int, tuple, tuple]] = []

    # ------------------------------------------------------------------ opening
    @classmethod
    def open(cls, path: str | os.PathLike[str], *, require: Iterable[str] = contract.REQUIRED_TOPICS
             ) -> FlightLog:
        path = os.fspath(path)
        if not os.path.exists(path):
            raise LogNotFoundError(path, "no such file")
        if os.path.isdir(path):
            raise LogNotFoundError(path, "is a directory, not a flight log (.mcap) file")
        if not os.access(path, os.R_OK):
            raise LogNotFoundError(path, "not readable (permission denied)")
        flight = cls(path)
        flight._index()
        flight._check_format()
        for topic in require:
            if topic not in flight.topics or flight.topics[topic].count == 0:
                cut = " (the file was cut before any arrived)" if flight.recovery else ""
                raise MissingTopicError(path, topic, f"no {topic} messages{cut}: "
                                        "this log holds nothing wirescan can process")
        if contract.TOPIC_CALIBRATION in require and not flight.calibrations:
            why = [w for w in flight.warnings if contract.TOPIC_CALIBRATION in w]
            raise MissingTopicError(path, contract.TOPIC_CALIBRATION,
                                    f"no usable {contract.TOPIC_CALIBRATION} message"
                                    + (f": {why[-1]}" if why else ""))
        flight._join_and_warn()
        return flight

    def _index(self) -> None:
        end = ScanEnd()
        decoders = Decoders()
        raw_metadata: list[Metadata] = []
        last_ns: int | None = None
        last_seq: int | None = None
        open_damage: list[Damage] = []  # regions still waiting for the first photo after
        seen_damage = 0
        for channel, schema, record in scan_messages(self.path, end, raw_metadata):
            for d in end.damage[seen_damage:]:
                d.before_ns, d.seq_before = last_ns, last_seq
                open_damage.append(d)
            seen_damage = len(end.damage)
            if isinstance(record, Header):
                self.library = record.library
                continue
            info = self.topics.get(channel.topic)
            if info is None:
                info = self.topics[channel.topic] = TopicInfo(
                    channel.topic, schema.name if schema else "", channel.message_encoding)
            info.log_times_ns.append(record.log_time)
            last_ns = record.log_time if last_ns is None else max(last_ns, record.log_time)
            for d in open_damage:
                if d.after_ns is None:
                    d.after_ns = record.log_time
            seq = self._take(channel, schema, record, decoders)
            if seq is not None:
                for d in open_damage:
                    if d.seq_before is not None and seq > d.seq_before + 1:
                        d.lost_seqs = tuple(range(d.seq_before + 1, seq))
                open_damage = []
                last_seq = seq
        self._take_metadata(raw_metadata, end)
        if end.cut or end.damage:
            self.recovery = make_recovery(end, (t.first_ns for t in self.topics.values() if t.count),
                                          last_ns, len(self.photos), contract.TOPIC_IMAGE)

    def _take_metadata(self, records: list[Metadata], end: ScanEnd) -> None:
        """Keep the metadata records that pass their checksum; report the others."""
        flight = next((r for r in records if r.name == contract.META_FLIGHT), None)
        declared = flight is not None and \
            flight.metadata.get(contract.META_CHECKSUM_DECLARATION) == contract.META_CHECKSUM_KEY
        for record in records:
            data = dict(record.metadata)
            problem = contract.metadata_problem(record.name, data, declared)
            name = record.name if problem is None else \
                contract.closest_metadata_name(record.name)
            if name == contract.META_CHANNEL:  # used by the scan only; a damaged one is said
                if problem is not None:
                    self.metadata_problems[name] = problem
                continue
            if problem is None:
                self.metadata[name] = data
                self.metadata_problems.pop(name, None)
                if contract.META_CHECKSUM_KEY in data:
                    self.metadata_verified.add(name)
            else:
                self.metadata.pop(name, None)
                self.metadata_verified.discard(name)
                self.metadata_problems[name] = problem
                self._damaged_metadata[name] = data
        # records the scan could not even parse: named by the summary's index where it has one
        index = {m.offset: m.name for m in end.summary.metadata_indexes} if end.summary else {}
        for d in end.damage:
            if d.repaired:
                continue
            names = [n for off, n in index.items() if d.start <= off < d.end]
            if not names and d.what in ("metadata", "record"):  # "record": its type was hit
                names = [f"metadata at byte {d.start}"]
            for n in names:
                if n not in self.metadata or n in self.metadata_problems:
                    self.metadata.pop(n, None)
                    self.metadata_problems[n] = f"is unreadable ({d.detail})"

    def _take(self, channel: Channel, schema: Schema | None, record: Message,
              decoders: Decoders) -> int | None:
        """Keep what the index needs of one message; the photo's seq if it is one."""
        topic = channel.topic
        if topic not in _INDEXED_TOPICS:
            return None
        try:
            msg = decoders.decode(channel, schema, record.data)
            if topic == contract.TOPIC_IMAGE:
                stamp, fmt, data = image_fields(msg, record.publish_time)
                self.photos.append(PhotoRef(record.sequence, stamp, fmt, len(data)))
                return record.sequence
            if topic == contract.TOPIC_CAPTURE:
                self.captures.append(CaptureRecord.from_json(msg))
            elif topic == contract.TOPIC_CAMERA_POSE:
                pose = _pose_fields(msg, record.publish_time)
                if pose is not None:
                    self._camera_poses.append(pose)
            elif topic == contract.TOPIC_CALIBRATION:
                cal = foxglove.calibration_from_message(msg)
                if not (cal.width > 0 and cal.height > 0 and len(cal.K) == 9 and
                        all(math.isfinite(v) for v in cal.K + cal.D) and cal.fx > 0 and
                        cal.fy > 0):
                    raise ValueError(f"not a usable calibration ({cal.width}x{cal.height}, "
                                     f"K {list(cal.K)})")
                last = self.calibrations[-1] if self.calibrations else None
                # a writer may repeat the calibration (wirescan's does, in every photo's
                # chunk): only a change is a new one
                if last is None or replace(last, stamp_ns=cal.stamp_ns) != cal:
                    self.calibrations.append(cal)
            elif topic == contract.TOPIC_EVENT:
                self.events.append(LogMessage(topic, schema.name if schema else "",
                                              record.log_time, record.publish_time,
                                              record.sequence, msg))
        except Exception as exc:  # noqa: BLE001  (a message this reader cannot use: said, skipped)
            what = f"photo seq {record.sequence}" if topic == contract.TOPIC_IMAGE else \
                f"a {topic} message"
            if topic == contract.TOPIC_IMAGE:
                why = (f"photo seq {record.sequence} could not be read as a "
                       f"foxglove.CompressedImage ({exc})")
                self.unreadable_photos.append((record.sequence, why))
            self.warnings.append(f"{what} could not be read ({type(exc).__name__}: {exc}); "
                                 "skipped")
        return None

    def _check_format(self) -> None:
        flight = self.metadata.get(contract.META_FLIGHT)
        problem = self.metadata_problems.get(contract.META_FLIGHT)
        if flight is None and problem is not None:
            # Damaged: its other values are not used, but a format and major version that
            # still read exactly as this reader's are (one flip cannot make them so).
            damaged = self._damaged_metadata.get(contract.META_FLIGHT, {})
            if damaged.get("format") != contract.FORMAT or \
                    damaged.get("version", "").split(".")[0] != str(contract.MAJOR_VERSION):
                raise DamagedMetadataError(self.path, contract.META_FLIGHT,
                                           f"the 'flight' metadata record {problem}: its "
                                           "format and version cannot be trusted")
            return
        unnamed = [n for n in self.metadata_problems if n.startswith("metadata at byte")]
        if flight is None and unnamed:
            raise DamagedMetadataError(self.path, contract.META_FLIGHT,
                                       "no readable 'flight' metadata record, and the damaged "
                                       f"{unnamed[0]} may have been it")
        if flight is None:
            raise WrongFormatError(self.path, "an MCAP file but not a wirescan flight log "
                                   "(no 'flight' metadata record)")
        fmt = flight.get("format", "")
        if fmt != contract.FORMAT:
            raise WrongFormatError(self.path, f"flight.format is {fmt!r}, "
                                   f"expected {contract.FORMAT!r}")
        version = flight.get("version", "")
        try:
            major = int(version.split(".")[0])
        except ValueError:
            raise UnsupportedVersionError(self.path, f"flight.version {version!r} is not a "
                                          "version number") from None
        if major != contract.MAJOR_VERSION:
            raise UnsupportedVersionError(
                self.path, f"flight log version {version} is not supported by this wirescan "
                f"(it reads version {contract.MAJOR_VERSION}); update wirescan")

    def _join_photos(self) -> None:
        """Each photo's capture record. The contract joins them on the exact timestamp
        and seq (the image's MCAP ``sequence``); a writer may leave that sequence 0 (the
        mcap writer's default) or count on its own, or round one of the two stamps
        (float seconds on the way). A photo without its exact pair takes a capture that
        no photo took exactly and that lies within :data:`JOIN_TOLERANCE_NS` of it, where
        that pair is the only one for both (its own seq's first), and the capture's seq;
        a photo with a seq an earlier photo has (a writer that numbers everything 0), a
        free number in time order, its capture with it. Each kind of repair is said once
        in ``warnings``."""
        exact = {(c.seq, c.stamp_ns): c for c in self.captures}
        keys = [(p.seq, p.stamp_ns) for p in self.photos]
        joined = {k: exact[k] for k in keys if k in exact}
        claimed = {id(c) for c in joined.values()}
        # the rest: pairs within the tolerance of photos and captures nobody took, kept
        # where the pair is the only one for both (a burst may be 1 us apart: the importer)
        free_caps = sorted(((c.stamp_ns, n) for n, c in enumerate(self.captures)
                            if id(c) not in claimed))
        free_stamps = [t for t, _ in free_caps]
        near: dict[tuple[int, int], list[CaptureRecord]] = {}
        for key in keys:
            if key in joined:
                continue
            lo = bisect.bisect_left(free_stamps, key[1] - JOIN_TOLERANCE_NS)
            hi = bisect.bisect_right(free_stamps, key[1] + JOIN_TOLERANCE_NS)
            near[key] = [self.captures[n] for _, n in free_caps[lo:hi]]
        wanted: dict[int, int] = {}  # capture id -> photos near it
        for cands in near.values():
            for c in cands:
                wanted[id(c)] = wanted.get(id(c), 0) + 1
        by_seq_near, by_stamp, worst_ns = 0, 0, 0
        for key, cands in near.items():
            same_seq = [c for c in cands if c.seq == key[0]]
            pick = same_seq if len(same_seq) == 1 else cands
            if len(pick) != 1 or wanted[id(pick[0])] != 1:
                continue
            joined[key] = pick[0]
            if pick[0].seq == key[0]:
                by_seq_near += 1
            else:
                by_stamp += 1
            worst_ns = max(worst_ns, abs(pick[0].stamp_ns - key[1]))
        self._joined_captures = {id(c) for c in joined.values()}
        new = {k: (joined[k].seq if k in joined else k[0]) for k in keys}
        renumbered = 0
        if len(set(new.values())) < len(new):  # one seq per photo: the rest in time order
            taken = {c.seq for c in joined.values()}
            used = taken | set(new.values())
            free = (n for n in range(len(keys) + len(used) + 1) if n not in used)
            seen: set[int] = set()
            for k in sorted(new, key=lambda k: k[1]):
                # a photo without a capture may not take a capture's seq; any photo whose
                # seq an earlier one has (a writer that numbers everything 0) takes a new
                # one, its capture record renumbered with it
                if new[k] in seen or (k not in joined and new[k] in taken):
                    new[k], renumbered = next(free), renumbered + 1
                    if k in joined:
                        joined[k] = replace(joined[k], seq=new[k])
                seen.add(new[k])
        self._photo_seq = {k: v for k, v in new.items() if v != k[0]}
        self.photos = [PhotoRef(new[(p.seq, p.stamp_ns)], p.stamp_ns, p.format, p.size_bytes)
                       for p in self.photos]
        # keyed by the photo's own (seq, stamp): what capture_for and iter_photos look up
        self._captures_by_key = {(new[k], k[1]): c for k, c in joined.items()}
        if by_seq_near:
            self.warnings.append(
                f"{by_seq_near} photo(s) joined to the capture record of their seq whose "
                f"stamp_ns differs from the image's timestamp (by up to "
                f"{worst_ns / 1e3:.0f} us; the contract has them equal)")
        if by_stamp:
            self.warnings.append(
                f"{by_stamp} photo(s) whose MCAP sequence is not their capture record's seq "
                "joined to it on the timestamp alone and numbered by it")
        if renumbered:
            self.warnings.append(
                f"{renumbered} photo(s) shared a seq with another photo: numbered anew in "
                "time order")

    def _priors_from_camera_pose(self) -> None:
        """A photo without a capture record takes its prior from the ``/camera/pose`` of
        its exact timestamp (the contract: the same prior, for viewers), with no sigmas
        (taken as the stand-ins) and no gravity (from the attitude); said once."""
        if not self._camera_poses:
            return
        poses = {stamp: (p, q) for stamp, p, q in self._camera_poses}
        taken = []
        for ph in self.photos:
            key = (ph.seq, ph.stamp_ns)
            if key in self._captures_by_key or ph.stamp_ns not in poses:
                continue
            p, q = poses[ph.stamp_ns]
            self._captures_by_key[key] = CaptureRecord(
                seq=ph.seq, stamp_ns=ph.stamp_ns, position_enu_m=p, q_enu_camera_xyzw=q,
                extra={"prior_source": contract.TOPIC_CAMERA_POSE})
            taken.append(ph.seq)
        if taken:
            sx, sy, sz = ASSUMED_POSITION_SIGMA_M
            self.warnings.append(
                f"{len(taken)} photo(s) without a capture record (seq {_ranges(taken)}) take "
                f"their prior from {contract.TOPIC_CAMERA_POSE}, without sigmas: taken as "
                f"{sx:g}/{sy:g}/{sz:g} m and {ASSUMED_ATTITUDE_SIGMA_DEG:g} deg")

    def _join_and_warn(self) -> None:
        self._join_photos()
        self._priors_from_camera_pose()
        for p in self.photos:
            if (p.seq, p.stamp_ns) not in self._captures_by_key:
                self.warnings.append(f"photo seq {p.seq} has no capture record: no pose prior")
        lost = [c.seq for c in self.captures if id(c) not in self._joined_captures]
        if lost:
            self.warnings.append(f"capture records without a photo (seq {_ranges(lost)})")
        self._warn_assumed_sigmas()
        self._check_origin_against_geotags()
        for name, problem in sorted(self.metadata_problems.items()):
            self.warnings.append(f"metadata record '{name}' {problem}: its values are not used")
        if contract.META_ORIGIN not in self.metadata and \
                contract.META_ORIGIN not in self.metadata_problems:
            self.warnings.append("no origin metadata: results cannot be geo-referenced")
        if contract.META_CAMERA_MOUNT not in self.metadata and \
                contract.META_CAMERA_MOUNT not in self.metadata_problems:
            self.warnings.append("no camera_mount metadata")
        image = self.topics.get(contract.TOPIC_IMAGE)
        if image is not None and image.message_encoding != "protobuf":
            self.warnings.append(f"{contract.TOPIC_IMAGE} is {image.message_encoding}-encoded "
                                 "(the contract says protobuf); read as Foxglove's "
                                 "CompressedImage in that encoding")
        if self.recovery is not None:
            r = self.recovery
            lost_s = "" if r.approx_lost_s is None else f", about {r.approx_lost_s:.1f} s"
            if r.damage:
                lost = [d for d in r.damage if not d.repaired]
                photos = "" if r.photos_lost is None else f", {r.photos_lost} photo(s) lost"
                seqs = f" (seq {_ranges(list(r.lost_seqs))})" if r.lost_seqs else ""
                self.warnings.append(
                    f"file is damaged: {len(lost)} region(s) unreadable, "
                    f"{sum(d.lost_bytes for d in lost)} bytes skipped{photos}{seqs}; "
                    f"{len(r.damage) - len(lost)} damaged field(s) read around; "
                    "every record after the damage was read")
            if r.cut:
                self.warnings.append(
                    f"file was cut ({r.reason}); recovered every complete message, "
                    f"lost {r.cut_bytes} bytes at the end{lost_s}")

    def _warn_assumed_sigmas(self) -> None:
        """Say where a prior's sigma is missing and what it is taken to be instead."""
        # (an imported photo with no fix or no attitude says so in its own extra fields)
        no_pos = [c.seq for c in self.captures
                  if not c.position_sigma_m and not c.extra.get("no_fix")]
        no_att = [c.seq for c in self.captures
                  if not c.attitude_sigma_deg and not c.extra.get("no_attitude")]
        n = len(self.captures)
        if no_pos:
            sx, sy, sz = ASSUMED_POSITION_SIGMA_M
            self.warnings.append(
                f"{len(no_pos)} of {n} capture records have no position_sigma_m (seq "
                f"{_ranges(no_pos)}): taken as {sx:g}/{sy:g}/{sz:g} m (standalone GNSS)")
        if no_att:
            self.warnings.append(
                f"{len(no_att)} of {n} capture records have no attitude_sigma_deg (seq "
                f"{_ranges(no_att)}): taken as {ASSUMED_ATTITUDE_SIGMA_DEG:g} deg")

    def _check_origin_against_geotags(self) -> None:
        """The origin against the photos' own geotags (``lat_deg``/``lon_deg`` of the
        capture records, where a writer gives them): ``position_enu_m`` put back on the
        globe from the origin must land near them. Catches a damaged origin where no
        checksum can (a writer that writes none). Horizontal only: heights may be on
        another datum (MSL vs ellipsoid: tens of metres)."""
        data = self.metadata.get(contract.META_ORIGIN)
        if not data or contract.META_ORIGIN in self.metadata_problems:
            return
        try:
            o = Origin.from_metadata(data)
            frame = EnuFrame(o.lat_deg, o.lon_deg, o.alt_m)
        except (KeyError, ValueError):
            return  # the origin property says why
        caps = [c for c in self.captures if c.lat_deg is not None and c.lon_deg is not None]
        if not caps or not all(math.isfinite(v) for v in (o.lat_deg, o.lon_deg, o.alt_m)):
            return
        off = [float(np.hypot(*(frame.to_enu(c.lat_deg, c.lon_deg, o.alt_m)[:2]  # type: ignore[arg-type]
                                - np.asarray(c.position_enu_m[:2], float)))) for c in caps]
        sigmas = [max(c.position_sigma_m[:2]) for c in caps if c.position_sigma_m]
        # 5 sigma of the photos' own horizontal prior, and never under 10 m: a geotag may
        # be the antenna's while position_enu_m is the camera's, extrapolated to mid-exposure
        # (metres at survey speeds); a damaged digit of the origin moves it by 1 m (5th
        # decimal) to 1000 km.
        tolerance_m = max(10.0, 5.0 * float(np.median(sigmas)) if sigmas else 10.0)
        median_m = float(np.median(off))
        if median_m <= tolerance_m:
            return
        text = (f"disagrees with the photos' own geotags: they lie {median_m:.0f} m from where "
                f"the origin puts them (median of {len(caps)}; tolerance {tolerance_m:.0f} m)")
        if contract.META_ORIGIN in self.metadata_verified:  # as written: the writer's error
            self.warnings.append(f"the origin {text}")
        else:
            self.metadata.pop(contract.META_ORIGIN)
            self.metadata_problems[contract.META_ORIGIN] = text

    # ------------------------------------------------------------------ metadata
    @property
    def flight(self) -> dict[str, str]:
        return self.metadata.get(contract.META_FLIGHT, {})

    def _damaged(self, name: str, what: str) -> DamagedMetadataError | None:
        problem = self.metadata_problems.get(name)
        if problem is None and name not in self.metadata:
            # not there: was it among the records that could not even be parsed?
            unnamed = [n for n in self.metadata_problems if n.startswith("metadata at byte")]
            if unnamed:
                problem = (f"is missing and a metadata record could not be read "
                           f"({unnamed[0]}): it may have been this one")
        if problem is None:
            return None
        return DamagedMetadataError(self.path, name, f"the '{name}' metadata record {problem}: "
                                    f"{what} cannot be trusted")

    @property
    def origin(self) -> Origin | None:
        """The ``enu`` origin; None if the log has none. Raises
        :class:`DamagedMetadataError` if the record is damaged (never a wrong origin)."""
        error = self._damaged(contract.META_ORIGIN, "the enu origin (lat, lon, alt)")
        if error is not None:
            raise error
        data = self.metadata.get(contract.META_ORIGIN)
        if not data:
            return None
        try:
            origin = Origin.from_metadata(data)
        except (KeyError, ValueError) as exc:
            raise DamagedMetadataError(self.path, contract.META_ORIGIN,
                                       f"the 'origin' metadata record is unreadable ({exc})"
                                       ) from None
        if not (all(math.isfinite(v) for v in (origin.lat_deg, origin.lon_deg, origin.alt_m))
                and abs(origin.lat_deg) <= 90 and abs(origin.lon_deg) <= 180):
            raise DamagedMetadataError(self.path, contract.META_ORIGIN,
                                       f"the 'origin' metadata record is out of range {data}")
        return origin

    @property
    def camera_mount(self) -> CameraMount | None:
        """The camera mount; None if absent; :class:`DamagedMetadataError` if damaged."""
        error = self._damaged(contract.META_CAMERA_MOUNT, "the camera mount")
        if error is not None:
            raise error
        data = self.metadata.get(contract.META_CAMERA_MOUNT)
        if not data:
            return None
        try:
            return CameraMount.from_metadata(data)
        except (KeyError, ValueError, TypeError) as exc:
            raise DamagedMetadataError(self.path, contract.META_CAMERA_MOUNT,
                                       f"the 'camera_mount' metadata record is unreadable "
                                       f"({exc})") from None

    @property
    def calibration(self) -> Calibration:
        """The calibration in force for most photos (the first one where they tie, or
        where the log has no photos)."""
        if len(self.calibrations) == 1 or not self.photos:
            return self.calibrations[0]
        counts = [0] * len(self.calibrations)
        for p in self.photos:
            counts[self._calibration_index(p.stamp_ns)] += 1
        return self.calibrations[counts.index(max(counts))]

    def calibration_at(self, stamp_ns: int) -> Calibration:
        """The calibration in force at ``stamp_ns``: the latest one stamped at or before
        it (the earliest, before any; a writer may write them in any order)."""
        return self.calibrations[self._calibration_index(stamp_ns)]

    def _calibration_index(self, stamp_ns: int) -> int:
        before = [i for i, c in enumerate(self.calibrations) if c.stamp_ns <= stamp_ns]
        if not before:
            return min(range(len(self.calibrations)),
                       key=lambda i: self.calibrations[i].stamp_ns)
        return max(before, key=lambda i: (self.calibrations[i].stamp_ns, i))

    def capture_for(self, seq: int, stamp_ns: int) -> CaptureRecord | None:
        return self._captures_by_key.get((seq, stamp_ns))

    # ------------------------------------------------------------------ streaming
    def messages(self, topics: Iterable[str] | None = None) -> Iterator[LogMessage]:
        """Every message (of ``topics``, if given), decoded, in file order.

        A message that does not decode with its channel's schema is skipped (the
        index pass said so in ``warnings``).
        """
        wanted = None if topics is None else set(topics)
        decoders = Decoders()
        for channel, schema, record in scan_messages(self.path, ScanEnd(), []):
            if isinstance(record, Header):
                continue
            if wanted is not None and channel.topic not in wanted:
                continue
            try:
                yield log_message(channel, schema, record, decoders)
            except Exception:  # noqa: BLE001, S112  (undecodable: reported by open())
                continue

    def iter_photos(self) -> Iterator[Photo]:
        """Each photo in file order with its capture record, one in memory at a time."""
        index = self._captures_by_key
        for m in self.messages([contract.TOPIC_IMAGE]):
            try:
                stamp, fmt, data = image_fields(m.data, m.publish_time_ns)
            except ValueError:
                continue
            seq = self._photo_seq.get((m.sequence, stamp), m.sequence)
            yield Photo(seq, stamp, fmt, data, index.get((seq, stamp)), self.path)


def _ranges(values: list[int]) -> str:
    values = sorted(values)
    parts: list[str] = []
    start = prev = values[0]
    for v in values[1:] + [None]:  # type: ignore[list-item]
        if v is not None and v == prev + 1:
            prev = v
            continue
        parts.append(str(start) if start == prev else f"{start}-{prev}")
        if v is not None:
            start = prev = v
    return ", ".join(parts)

"""Photos (and an autopilot log) -> one wirescan flight log, through ``FlightLogWriter``.

A photo that cannot be read is left out with one line; one that can be read
but not placed (no position in its metadata, outside the log) is kept
without a pose prior, with one line: ``process`` can still register it by SfM.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from capture.capture_cmd import mount_from
from capture.flightlog import CameraMount, CaptureRecord, FlightLogWriter, Origin
from capture.geo import EnuFrame
from capture.rotations import R_ENU_NED, matrix_to_quat

from .attitude import R_enu_camera_from_gimbal, R_ned_body_from_flight
from .clock import Pairing, pair_with_log, time_from_name
from .dji_xmp import DjiXmp, parse_dji_xmp
from .errors import ImportInputError, PhotoError
from .exif import PhotoMeta, read_photo_meta
from .intrinsics import intrinsics, load_camera_toml
from .logs import LogTrack, read_log
from .priors import GIMBAL_ATTITUDE_SIGMA_DEG, record_from_log, record_from_metadata, \
    track_buffers

log = logging.getLogger(__name__)

WRITER_NAME = "wirescan-import 0.1.0"
PHOTO_SUFFIXES = {".jpg", ".jpeg", ".png"}
UNKNOWN_TIME_BASE_NS = 946_684_800 * 1_000_000_000  # 2000-01-01: photos with no time at all
MAX_PENDING_PHOTOS = 16  # photos queued before waiting for the disk (bounds memory)


@dataclass(frozen=True)
class ImportOptions:
    log: Path | None = None  # .tlog, .bin or .ulg
    time_offset_s: float | None = None  # log clock - camera clock; None: estimate
    camera_toml: Path | None = None


@dataclass
class ImportResult:
    out: Path
    total: int
    written: int
    placed: int
    calibration_source: str
    clock: str
    lines: list[str] = field(default_factory=list)  # one per photo left out or unplaced
    notes: list[str] = field(default_factory=list)


@dataclass
class _Photo:
    meta: PhotoMeta
    dji: DjiXmp | None
    camera_ns: int | None  # on the camera's clock, zone applied where known
    zone_known: bool


def collect_photos(inputs: list[Path]) -> list[Path]:
    """The photo files named, and the JPEG/PNG files directly inside named folders (or in
    their `images/` when they hold none themselves: a photogrammetry project folder)."""
    paths: list[Path] = []
    for p in inputs:
        if p.is_dir():
            found = sorted(q for q in p.iterdir() if q.suffix.lower() in PHOTO_SUFFIXES
                           and q.is_file())
            if not found and (p / "images").is_dir():  # OpenSfM's and ODM's project folder
                found = sorted(q for q in (p / "images").iterdir()
                               if q.suffix.lower() in PHOTO_SUFFIXES and q.is_file())
            if not found:
                raise ImportInputError(f"{p}: no photos (.jpg, .jpeg, .png) in this folder")
            paths += found
        elif p.is_file():
            paths.append(p)
        else:
            raise ImportInputError(f"{p}: no such file or folder")
    if not paths:
        raise ImportInputError("no photos given")
    return paths


def import_photos(inputs: list[Path], out: Path, opts: ImportOptions = ImportOptions(),
                  progress: Callable[[str], None] = lambda s: None) -> ImportResult:
    cfg = load_camera_toml(opts.camera_toml)
    att_sigma = float(cfg.get("prior", {}).get("attitude_sigma_deg", GIMBAL_ATTITUDE_SIGMA_DEG))
    paths = collect_photos(inputs)
    lines: list[str] = []
    notes: list[str] = []
    photos: list[_Photo] = []
    for path in paths:
        try:
            meta = read_photo_meta(path)
        except PhotoError as exc:
            lines.append(f"{exc}; left out")
            continue
        notes += [f"{path.name}: {n}" for n in meta.notes]
        camera_ns, zone = meta.stamp_ns(), meta.utc_offset_s is not None
        if camera_ns is None:
            named = time_from_name(path.name)
            if named is not None:
                camera_ns, zone = named
        photos.append(_Photo(meta, parse_dji_xmp(meta.xmp), camera_ns, zone))
    if not photos:
        raise ImportInputError(f"none of the {len(paths)} files is a photo this import reads")
    if any(p.camera_ns is not None and not p.zone_known for p in photos):
        notes.append("the camera's times carry no time zone: taken as UTC"
                     + ("; the offset to the log is estimated" if opts.log else ""))

    # one camera: the first photo that gives intrinsics sets them
    intr = next((i for i in (intrinsics(p.meta, p.dji, cfg) for p in photos) if i), None)
    if intr is None and cfg.get("camera"):
        c = cfg["camera"]
        raise ImportInputError(f"{opts.camera_toml}: [camera] is {c.get('width')}x"
                               f"{c.get('height')}; no photo has that size")
    if intr is None:
        raise ImportInputError("no focal length in the photos' metadata (FocalLength with "
                               "FocalPlaneResolution, FocalLengthIn35mmFilm, DJI calibration)"
                               "; give --camera CAMERA.toml")
    cal = intr.calibration
    kept = []
    for p in photos:
        if (p.meta.width, p.meta.height) != (cal.width, cal.height):
            lines.append(f"{p.meta.path}: {p.meta.width}x{p.meta.height}, not the "
                         f"{cal.width}x{cal.height} of the first photo (one camera per "
                         f"flight log); left out")
        else:
            kept.append(p)
    photos = kept
    if all(p.camera_ns is not None for p in photos):
        photos.sort(key=lambda p: (p.camera_ns, p.meta.path.name))
    else:
        notes.append("some photos carry no time: ordered by file name")

    track: LogTrack | None = None
    pairing: Pairing | None = None
    if opts.log is not None:
        track = read_log(opts.log)
        notes += [f"{opts.log.name}: {n}" for n in track.notes]
        llh = [(p.meta.lat_deg, p.meta.lon_deg, p.meta.alt_m)
               if p.meta.lat_deg is not None and p.meta.lon_deg is not None else None
               for p in photos]
        pairing = pair_with_log([p.camera_ns for p in photos], llh, track, opts.time_offset_s)
        clock = f"log - camera = {pairing.offset_s:+.3f} s ({pairing.method})"
    elif opts.time_offset_s is not None:
        clock = f"camera times shifted by {opts.time_offset_s:+.3f} s (given)"
    else:
        clock = "camera times as recorded"
    progress(f"{len(photos)} photos; intrinsics from {intr.source}; {clock}")

    frame, origin = _origin(photos, track)
    mount = _mount(photos, cfg, track)
    records: list[tuple[_Photo, int, CaptureRecord | None]] = []
    buffers = track_buffers(track) if track is not None else None
    span = track.span_ns if track is not None else None
    last = None
    for i, p in enumerate(photos):
        stamp = _stamp(i, p, pairing, opts)
        if last is not None and stamp <= last:
            stamp = last + 1000  # equal camera times (a burst): keep the order, 1 us apart
        last = stamp
        rec: CaptureRecord | None = None
        why = ""
        if track is not None and pairing is not None:
            log_ns = pairing.log_ns.get(i)
            if log_ns is None:
                why = "no time to look up in the log" if p.camera_ns is None else \
                    "no shutter event of the log pairs with it"
            elif span is not None and not span[0] - 1e9 <= log_ns <= span[1] + 1e9:
                why = f"its time is {_outside(log_ns, span)} the log"
            else:
                rec = record_from_log(i, stamp, log_ns, track, buffers, pairing.event.get(i),
                                      frame, mount, att_sigma)
                why = "" if rec is not None else "the log has no position or attitude there"
        else:
            rec = record_from_metadata(i, stamp, p.meta, p.dji, frame, att_sigma)
            why = "" if rec is not None else "no GPS position in its metadata"
        if rec is None:
            lines.append(f"{p.meta.path}: cannot place it ({why}); written without a pose "
                         f"prior")
        records.append((p, stamp, rec))

    vehicle = track.vehicle if track is not None else "photos imported from their metadata"
    camera = " ".join(v for v in (photos[0].meta.make, photos[0].meta.model) if v) or "unknown"
    stamps = [s for _, s, _ in records]
    now = [stamps[0]]
    with FlightLogWriter(out, vehicle=vehicle, camera=f"{camera} {cal.width}x{cal.height}",
                         writer_name=WRITER_NAME, origin=origin, camera_mount=mount,
                         clock=lambda: now[0], queue_size=100_000) as w:
        w.write_calibration(cal, stamps[0])
        w.write_event("info", f"imported by {WRITER_NAME}: intrinsics from {intr.source}; "
                      f"{clock}", name="import", stamp_ns=stamps[0])
        for text in notes + lines:
            w.write_event("warning", text, name="import", stamp_ns=stamps[0])
        pending = []
        for seq, (p, stamp, rec) in enumerate(records):
            now[0] = stamp
            pending.append(w.write_photo(p.meta.path.read_bytes(), rec, seq=seq,
                                         stamp_ns=stamp, fmt=p.meta.format))
            if len(pending) >= MAX_PENDING_PHOTOS:
                pending.pop(0).wait()
            progress(f"photo {seq + 1}/{len(records)}: {p.meta.path.name}"
                     + ("" if rec is not None else " (no pose prior)"))
    return ImportResult(out, len(paths), len(records), sum(r is not None for *_, r in records),
                        intr.source, clock, lines, notes)


def _stamp(i: int, p: _Photo, pairing: Pairing | None, opts: ImportOptions) -> int:
    """The photo's time in the flight log: on the log's clock where there is a log."""
    if pairing is not None and i in pairing.log_ns:
        return pairing.log_ns[i]
    if p.camera_ns is None:
        return UNKNOWN_TIME_BASE_NS + i * 1_000_000_000
    shift = pairing.offset_s if pairing is not None else (opts.time_offset_s or 0.0)
    return int(p.camera_ns + shift * 1e9)


def _outside(t: int, span: tuple[int, int]) -> str:
    return f"{(span[0] - t) / 1e9:.1f} s before" if t < span[0] else \
        f"{(t - span[1]) / 1e9:.1f} s after"


def _origin(photos: list[_Photo], track: LogTrack | None) -> tuple[EnuFrame, Origin]:
    """The ``enu`` origin: the log's first fix, else the first photo with a position (at
    its take-off height where DJI's RelativeAltitude says it)."""
    if track is not None and len(track.pos_t_ns):
        o = (float(track.lat_deg[0]), float(track.lon_deg[0]), float(track.alt_m[0]))
    else:
        o = None
        for p in photos:
            m, d = p.meta, p.dji
            lat = m.lat_deg if m.lat_deg is not None else (d.gps_lat_deg if d else None)
            lon = m.lon_deg if m.lon_deg is not None else (d.gps_lon_deg if d else None)
            alt = m.alt_m if m.alt_m is not None else (d.absolute_altitude_m if d else None)
            if lat is not None and lon is not None and alt is not None:
                rel = d.relative_altitude_m if d is not None else None
                o = (lat, lon, alt - (rel or 0.0))
                break
        if o is None:
            o = (0.0, 0.0, 0.0)
    return EnuFrame(*o), Origin(*o)


def _mount(photos: list[_Photo], cfg: dict, track: LogTrack | None) -> CameraMount:
    """The camera in the body: the [mount] of --camera, else (DJI) the first photo's gimbal
    relative to its aircraft, else forward and level (as capture's default)."""
    if "mount" in cfg or track is not None:
        return mount_from(cfg)
    for p in photos:
        d = p.dji
        if d is not None and d.has_gimbal and d.has_flight:
            R_ned_camera = R_ENU_NED @ R_enu_camera_from_gimbal(
                d.gimbal_yaw_deg, d.gimbal_pitch_deg, d.gimbal_roll_deg or 0.0)
            R_body_camera = R_ned_body_from_flight(d.flight_yaw_deg, d.flight_pitch_deg,
                                                   d.flight_roll_deg).T @ R_ned_camera
            return CameraMount(tuple(float(v) for v in matrix_to_quat(R_body_camera)))
    return mount_from({})



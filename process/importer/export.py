"""A flight log's photos written out as a drone's camera would: JPEG + EXIF + DJI XMP.

The simulator's check that the import loses nothing: `wirescan sim world` ->
this export -> `wirescan import` -> `process` must give the wires that
processing the original log gives. EXIF is written with piexif (time with
SubSecTimeOriginal and OffsetTimeOriginal, GPS position and
GPSHPositioningError, FocalLength with FocalPlaneResolution); the XMP packet
carries the gimbal and aircraft angles, the altitudes, RTK flag and standard
deviations and the calibration (``DewarpData``) in DJI's form. The JPEG's
image data is kept byte for byte: the segments are inserted, nothing is
re-encoded.
"""

from __future__ import annotations

import datetime as dt
import io
from fractions import Fraction
from pathlib import Path

import numpy as np
import piexif
from piexif._common import split_into_segments

from capture.flightlog import Calibration, CaptureRecord, FlightLog
from capture.rotations import R_BODY_CAMERA_FORWARD as _R_BODY_CAMERA_FWD
from capture.rotations import quat_to_matrix

from .attitude import gimbal_angles_deg
from .dji_xmp import RTK_FIXED, RTK_SINGLE, DjiXmp, dji_xmp_packet

XMP_HEADER = b"http://ns.adobe.com/xap/1.0/\x00"
# the sensor pixel pitch the export states (FocalPlaneResolution): any value works, the
# focal length in mm is written to match it; 2.4 um is a common 1/2.3" sensor's
PIXEL_PITCH_MM = 0.0024


def _rational(x: float, den: int) -> tuple[int, int]:
    f = Fraction(x).limit_denominator(den)
    return f.numerator, f.denominator


def _dms(deg: float) -> tuple[tuple[int, int], ...]:
    deg = abs(deg)
    d = int(deg)
    m = int((deg - d) * 60)
    s = (deg - d - m / 60) * 3600
    return (d, 1), (m, 1), (int(round(s * 1e7)), 10_000_000)


def exif_bytes(*, stamp_ns: int, lat_deg: float, lon_deg: float, alt_m: float,
               h_error_m: float | None, focal_mm: float, px_per_mm: float, width: int,
               height: int, make: str = "wirescan", model: str = "sim") -> bytes:
    t = dt.datetime.fromtimestamp(stamp_ns // 1_000_000_000, dt.UTC)
    ms = (stamp_ns % 1_000_000_000) // 1_000_000
    gps = {
        piexif.GPSIFD.GPSVersionID: (2, 3, 0, 0),
        piexif.GPSIFD.GPSLatitudeRef: b"N" if lat_deg >= 0 else b"S",
        piexif.GPSIFD.GPSLatitude: _dms(lat_deg),
        piexif.GPSIFD.GPSLongitudeRef: b"E" if lon_deg >= 0 else b"W",
        piexif.GPSIFD.GPSLongitude: _dms(lon_deg),
        piexif.GPSIFD.GPSAltitudeRef: 0 if alt_m >= 0 else 1,
        piexif.GPSIFD.GPSAltitude: _rational(abs(alt_m), 10_000),
        piexif.GPSIFD.GPSMeasureMode: b"3",
    }
    if h_error_m is not None:
        gps[piexif.GPSIFD.GPSHPositioningError] = _rational(h_error_m, 10_000)
    exif = {
        piexif.ExifIFD.DateTimeOriginal: t.strftime("%Y:%m:%d %H:%M:%S").encode(),
        piexif.ExifIFD.SubSecTimeOriginal: f"{ms:03d}".encode(),
        piexif.ExifIFD.OffsetTimeOriginal: b"+00:00",
        piexif.ExifIFD.FocalLength: _rational(focal_mm, 1_000_000),
        piexif.ExifIFD.FocalPlaneXResolution: _rational(px_per_mm * 10, 1000),
        piexif.ExifIFD.FocalPlaneYResolution: _rational(px_per_mm * 10, 1000),
        piexif.ExifIFD.FocalPlaneResolutionUnit: 3,  # centimetre
        piexif.ExifIFD.PixelXDimension: width,
        piexif.ExifIFD.PixelYDimension: height,
    }
    zeroth = {piexif.ImageIFD.Make: make.encode(), piexif.ImageIFD.Model: model.encode(),
              piexif.ImageIFD.Orientation: 1}
    return piexif.dump({"0th": zeroth, "Exif": exif, "GPS": gps})


def with_metadata(jpeg: bytes, exif: bytes, xmp_packet: bytes | None) -> bytes:
    """``jpeg`` with an EXIF (piexif) and an XMP APP1 segment; the image data untouched."""
    buf = io.BytesIO()
    piexif.insert(exif, jpeg, buf)
    data = buf.getvalue()
    if xmp_packet is None:
        return data
    segments = split_into_segments(data)
    seg = b"\xff\xe1" + (len(XMP_HEADER) + len(xmp_packet) + 2).to_bytes(2, "big") + \
        XMP_HEADER + xmp_packet
    # after SOI and the APPn segments already there (EXIF first, as cameras write it)
    at = 1
    while at < len(segments) and 0xE0 <= segments[at][1] <= 0xEF:
        at += 1
    return b"".join(segments[:at] + [seg] + segments[at:])


def dji_values(rec: CaptureRecord, cal: Calibration, R_body_camera: np.ndarray,
               rtk: bool, takeoff_alt_m: float) -> DjiXmp:
    R_enu_camera = quat_to_matrix(rec.q_enu_camera_xyzw)
    gy, gp, gr = gimbal_angles_deg(R_enu_camera)
    # the aircraft's angles are those of a forward camera on it (R_enu_body @ R_fwd)
    fy, fp, fr = gimbal_angles_deg(R_enu_camera @ R_body_camera.T @ _R_BODY_CAMERA_FWD)
    sig = rec.position_sigma_m or (None, None, None)
    cx0, cy0 = (cal.width - 1) / 2, (cal.height - 1) / 2
    D = (list(cal.D) + [0.0] * 5)[:5]
    return DjiXmp(
        gimbal_yaw_deg=gy, gimbal_pitch_deg=gp, gimbal_roll_deg=gr,
        flight_yaw_deg=fy, flight_pitch_deg=fp, flight_roll_deg=fr,
        relative_altitude_m=(rec.alt_m or 0.0) - takeoff_alt_m, absolute_altitude_m=rec.alt_m,
        rtk_flag=RTK_FIXED if rtk else RTK_SINGLE,
        rtk_std_lon_m=sig[0], rtk_std_lat_m=sig[1], rtk_std_hgt_m=sig[2],
        dewarp=(cal.fx, cal.fy, cal.cx - cx0, cal.cy - cy0, *D))


def export_photos(log_path: Path, out_dir: Path) -> list[Path]:
    """Every photo of a flight log with a pose prior -> ``out_dir/IMG_<seq>.JPG``."""
    log = FlightLog.open(log_path)
    cal = log.calibration
    mount = log.camera_mount
    R_body_camera = quat_to_matrix(mount.q_body_camera_xyzw) if mount else _R_BODY_CAMERA_FWD
    out_dir.mkdir(parents=True, exist_ok=True)
    takeoff = log.origin.alt_m if log.origin else 0.0
    written = []
    for photo in log.iter_photos():
        rec = photo.capture
        if rec is None or rec.lat_deg is None:
            continue
        sig = rec.position_sigma_m
        rtk = bool(sig and max(sig) < 0.1)
        exif = exif_bytes(stamp_ns=rec.stamp_ns, lat_deg=rec.lat_deg, lon_deg=rec.lon_deg,
                          alt_m=rec.alt_m, h_error_m=sig[0] if sig else None,
                          focal_mm=cal.fx * PIXEL_PITCH_MM, px_per_mm=1 / PIXEL_PITCH_MM,
                          width=cal.width, height=cal.height)
        xmp = dji_xmp_packet(dji_values(rec, cal, R_body_camera, rtk, takeoff))
        path = out_dir / f"IMG_{photo.seq:04d}.JPG"
        path.write_bytes(with_metadata(photo.data, exif, xmp))
        written.append(path)
    return written


"""What a photo's EXIF says, read with Pillow (``Image.getexif`` and its IFDs).

Times, GPS, focal length and size: the raw facts of one file, in SI units and
named with them. Nothing here decides how they are used (see ``priors.py``).
"""

from __future__ import annotations

import datetime as dt
import math
from dataclasses import dataclass, field
from pathlib import Path

from PIL import ExifTags, Image, UnidentifiedImageError

from .errors import PhotoError

_IFD_EXIF = ExifTags.IFD.Exif
_IFD_GPS = ExifTags.IFD.GPSInfo
_T = ExifTags.Base
_G = ExifTags.GPS
# FocalPlaneResolutionUnit (EXIF 2.3): 2 inch, 3 centimetre, 4 millimetre, 5 micrometre
_MM_PER_UNIT = {1: 25.4, 2: 25.4, 3: 10.0, 4: 1.0, 5: 0.001}


@dataclass(frozen=True)
class PhotoMeta:
    """The EXIF of one photo (``None`` where a tag is absent)."""

    path: Path
    width: int
    height: int
    format: str  # "jpeg" or "png"
    make: str = ""
    model: str = ""
    orientation: int = 1
    # DateTimeOriginal + SubSecTimeOriginal; ``utc_offset_s`` from OffsetTimeOriginal
    taken_local: dt.datetime | None = None
    utc_offset_s: float | None = None
    lat_deg: float | None = None
    lon_deg: float | None = None
    alt_m: float | None = None  # GPSAltitude (above sea level; below if GPSAltitudeRef = 1)
    gps_h_error_m: float | None = None  # GPSHPositioningError
    gps_dop: float | None = None  # GPSDOP
    gps_measure_mode: int | None = None  # GPSMeasureMode: 2 = 2D fix, 3 = 3D fix
    gps_img_direction_deg: float | None = None  # GPSImgDirection (true or magnetic north)
    focal_length_mm: float | None = None
    focal_length_35mm: float | None = None
    focal_plane_px_per_mm: tuple[float, float] | None = None  # (x, y)
    xmp: bytes | None = None  # the raw XMP packet, if the file has one
    notes: list[str] = field(default_factory=list)

    def stamp_ns(self, assume_utc_offset_s: float = 0.0) -> int | None:
        """Capture time (UNIX ns), with OffsetTimeOriginal or else ``assume_utc_offset_s``."""
        if self.taken_local is None:
            return None
        offset = self.utc_offset_s if self.utc_offset_s is not None else assume_utc_offset_s
        aware = self.taken_local.replace(tzinfo=dt.timezone(dt.timedelta(seconds=offset)))
        return _datetime_ns(aware)


def _datetime_ns(t: dt.datetime) -> int:
    whole = int(t.replace(microsecond=0).timestamp())
    return whole * 1_000_000_000 + t.microsecond * 1000


def read_photo_meta(path: Path) -> PhotoMeta:
    """EXIF of ``path``; raises :class:`PhotoError` if it is not an image Pillow reads."""
    try:
        with Image.open(path) as im:
            fmt = (im.format or "").lower()
            width, height = im.size
            exif = im.getexif()
            xmp = im.info.get("xmp")
    except FileNotFoundError:
        raise PhotoError(path, "no such file") from None
    except (UnidentifiedImageError, OSError) as exc:
        raise PhotoError(path, f"not an image ({exc})") from None
    if fmt not in ("jpeg", "png"):
        raise PhotoError(path, f"a {fmt or 'unknown'} image; the flight log holds JPEG or PNG")
    sub = exif.get_ifd(_IFD_EXIF)
    gps = exif.get_ifd(_IFD_GPS)
    notes: list[str] = []
    taken, offset = _taken(sub, exif, notes)
    lat = _dms(gps.get(_G.GPSLatitude), gps.get(_G.GPSLatitudeRef), "S")
    lon = _dms(gps.get(_G.GPSLongitude), gps.get(_G.GPSLongitudeRef), "W")
    alt = _num(gps.get(_G.GPSAltitude))
    if alt is not None and _ref_byte(gps.get(_G.GPSAltitudeRef)) == 1:
        alt = -alt
    res = None
    rx, ry = _num(sub.get(_T.FocalPlaneXResolution)), _num(sub.get(_T.FocalPlaneYResolution))
    unit = int(sub.get(_T.FocalPlaneResolutionUnit, 2))
    if rx and ry and unit in _MM_PER_UNIT:
        res = (rx / _MM_PER_UNIT[unit], ry / _MM_PER_UNIT[unit])
    mode = gps.get(_G.GPSMeasureMode)
    return PhotoMeta(
        path=path, width=int(width), height=int(height), format=fmt,
        make=_text(exif.get(_T.Make)), model=_text(exif.get(_T.Model)),
        orientation=int(exif.get(_T.Orientation, 1) or 1),
        taken_local=taken, utc_offset_s=offset,
        lat_deg=lat, lon_deg=lon, alt_m=alt,
        gps_h_error_m=_num(gps.get(_G.GPSHPositioningError)),
        gps_dop=_num(gps.get(_G.GPSDOP)),
        gps_measure_mode=int(mode) if isinstance(mode, str) and mode.isdigit() else None,
        gps_img_direction_deg=_num(gps.get(_G.GPSImgDirection)),
        focal_length_mm=_num(sub.get(_T.FocalLength)),
        focal_length_35mm=_num(sub.get(_T.FocalLengthIn35mmFilm)) or None,
        focal_plane_px_per_mm=res,
        xmp=bytes(xmp) if isinstance(xmp, (bytes, bytearray)) else
        (xmp.encode() if isinstance(xmp, str) else None),
        notes=notes,
    )


def _taken(sub, exif, notes: list[str]) -> tuple[dt.datetime | None, float | None]:
    text = _text(sub.get(_T.DateTimeOriginal)) or _text(exif.get(_T.DateTime))
    if not text:
        return None, None
    try:
        taken = dt.datetime.strptime(text.strip(), "%Y:%m:%d %H:%M:%S")
    except ValueError:
        notes.append(f"DateTimeOriginal {text!r} is not a date")
        return None, None
    subsec = _text(sub.get(_T.SubsecTimeOriginal)).strip()
    if subsec.isdigit():
        taken = taken.replace(microsecond=int(round(float("0." + subsec) * 1e6)) % 1_000_000)
    offset = None
    off = _text(sub.get(_T.OffsetTimeOriginal)).strip()
    if len(off) == 6 and off[0] in "+-" and off[3] == ":":
        sign = -1 if off[0] == "-" else 1
        offset = sign * (int(off[1:3]) * 3600 + int(off[4:6]) * 60)
    return taken, offset


def _text(value) -> str:
    if value is None:
        return ""
    if isinstance(value, bytes):
        value = value.decode("utf-8", "replace")
    return str(value).replace("\x00", "").strip()


def _num(value) -> float | None:
    if value is None:
        return None
    try:
        f = float(value)
    except (TypeError, ValueError, ZeroDivisionError):
        return None
    return f if math.isfinite(f) else None


def _ref_byte(value) -> int | None:
    if isinstance(value, bytes):
        return value[0] if value else None
    try:
        return int(value)
    except (TypeError, ValueError):
        return None


def _dms(value, ref, negative: str) -> float | None:
    if value is None:
        return None
    try:
        d, m, s = (float(v) for v in value)
    except (TypeError, ValueError, ZeroDivisionError):
        return None
    deg = d + m / 60.0 + s / 3600.0
    if not math.isfinite(deg):
        return None
    return -deg if _text(ref).upper() == negative else deg

"""DJI's XMP packet (``drone-dji:`` namespace), read with defusedxml, and written back.

DJI writes one ``rdf:Description`` whose attributes carry the values, signed
with a leading ``+`` (``drone-dji:GimbalPitchDegree="-54.80"``); some models
write child elements instead: both are read. Angles are degrees: yaw
clockwise from north, pitch 0 = level and -90 = straight down, roll right
wing down positive (the aircraft's and the gimbal's, both in ``ned``).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, fields

from defusedxml import ElementTree as SafeET

NS_DJI = "http://www.dji.com/drone-dji/1.0/"
NS_RDF = "http://www.w3.org/1999/02/22-rdf-syntax-ns#"
NS_X = "adobe:ns:meta/"

# DJI's RtkFlag: 0 no position, 16 single point (standalone GNSS), 34 RTK float,
# 50 RTK fixed (DJI's P4 RTK / M300 documentation)
RTK_FIXED = 50
RTK_FLOAT = 34
RTK_SINGLE = 16

# attribute -> field; the numeric ones
_NUMERIC = {
    "GimbalYawDegree": "gimbal_yaw_deg",
    "GimbalPitchDegree": "gimbal_pitch_deg",
    "GimbalRollDegree": "gimbal_roll_deg",
    "FlightYawDegree": "flight_yaw_deg",
    "FlightPitchDegree": "flight_pitch_deg",
    "FlightRollDegree": "flight_roll_deg",
    "RelativeAltitude": "relative_altitude_m",
    "AbsoluteAltitude": "absolute_altitude_m",
    "GpsLatitude": "gps_lat_deg",
    "GpsLongitude": "gps_lon_deg",
    "GpsLongtitude": "gps_lon_deg",  # DJI's own spelling on several models
    "RtkFlag": "rtk_flag",
    "RtkStdLon": "rtk_std_lon_m",
    "RtkStdLat": "rtk_std_lat_m",
    "RtkStdHgt": "rtk_std_hgt_m",
    "CalibratedFocalLength": "calibrated_focal_px",
    "CalibratedOpticalCenterX": "calibrated_cx_px",
    "CalibratedOpticalCenterY": "calibrated_cy_px",
}


@dataclass(frozen=True)
class DjiXmp:
    """The ``drone-dji:`` values of one photo (``None`` where absent)."""

    gimbal_yaw_deg: float | None = None
    gimbal_pitch_deg: float | None = None
    gimbal_roll_deg: float | None = None
    flight_yaw_deg: float | None = None
    flight_pitch_deg: float | None = None
    flight_roll_deg: float | None = None
    relative_altitude_m: float | None = None
    absolute_altitude_m: float | None = None
    gps_lat_deg: float | None = None
    gps_lon_deg: float | None = None
    rtk_flag: float | None = None
    rtk_std_lon_m: float | None = None
    rtk_std_lat_m: float | None = None
    rtk_std_hgt_m: float | None = None
    calibrated_focal_px: float | None = None
    calibrated_cx_px: float | None = None
    calibrated_cy_px: float | None = None
    # DewarpData "DATE;fx,fy,cx,cy,k1,k2,p1,p2,k3": cx, cy measured from the image centre
    dewarp: tuple[float, ...] | None = None

    @property
    def has_gimbal(self) -> bool:
        return self.gimbal_yaw_deg is not None and self.gimbal_pitch_deg is not None

    @property
    def has_flight(self) -> bool:
        return None not in (self.flight_yaw_deg, self.flight_pitch_deg, self.flight_roll_deg)


def parse_dji_xmp(packet: bytes | str | None) -> DjiXmp | None:
    """The DJI values of an XMP packet, or ``None`` if it has none (or is not XML)."""
    if not packet:
        return None
    text = packet.decode("utf-8", "replace") if isinstance(packet, bytes) else packet
    text = text.strip().strip("\x00")
    try:
        root = SafeET.fromstring(text)
    except (ET.ParseError, ValueError):
        return None
    raw: dict[str, str] = {}
    for desc in root.iter(f"{{{NS_RDF}}}Description"):
        for key, value in desc.attrib.items():
            if key.startswith(f"{{{NS_DJI}}}"):
                raw[key[len(NS_DJI) + 2:]] = value
        for child in desc:
            if child.tag.startswith(f"{{{NS_DJI}}}") and child.text:
                raw[child.tag[len(NS_DJI) + 2:]] = child.text
    if not raw:
        return None
    values: dict[str, object] = {}
    for attr, name in _NUMERIC.items():
        if attr in raw:
            v = _number(raw[attr])
            if v is not None:
                values[name] = v
    if "DewarpData" in raw:
        values["dewarp"] = _dewarp(raw["DewarpData"])
    return DjiXmp(**values)  # type: ignore[arg-type]


def _number(text: str) -> float | None:
    try:
        v = float(text.strip())
    except ValueError:
        return None
    return v if math.isfinite(v) else None


def _dewarp(text: str) -> tuple[float, ...] | None:
    body = text.split(";", 1)[-1]
    try:
        vals = tuple(float(v) for v in body.split(","))
    except ValueError:
        return None
    return vals if len(vals) == 9 else None


def dji_xmp_packet(x: DjiXmp, extra: dict[str, str] | None = None) -> bytes:
    """An XMP packet in DJI's form (attributes, signed values) holding ``x``."""
    ET.register_namespace("x", NS_X)
    ET.register_namespace("rdf", NS_RDF)
    ET.register_namespace("drone-dji", NS_DJI)
    meta = ET.Element(f"{{{NS_X}}}xmpmeta")
    rdf = ET.SubElement(meta, f"{{{NS_RDF}}}RDF")
    desc = ET.SubElement(rdf, f"{{{NS_RDF}}}Description", {f"{{{NS_RDF}}}about": "DJI Meta Data"})
    by_field = {}
    for attr, name in _NUMERIC.items():
        by_field.setdefault(name, attr)
    for f in fields(x):
        value = getattr(x, f.name)
        if value is None:
            continue
        if f.name == "dewarp":
            desc.set(f"{{{NS_DJI}}}DewarpData",
                     "2026-01-01;" + ",".join(f"{v:.10g}" for v in value))
        elif f.name == "rtk_flag":
            desc.set(f"{{{NS_DJI}}}RtkFlag", str(int(value)))
        else:
            desc.set(f"{{{NS_DJI}}}{by_field[f.name]}", f"{value:+.10g}")
    for key, value in (extra or {}).items():
        desc.set(f"{{{NS_DJI}}}{key}", value)
    body = ET.tostring(meta, encoding="unicode")
    return ('<?xpacket begin="\ufeff" id="W5M0MpCehiHzreSzNTczkc9d"?>\n' + body
            + '\n<?xpacket end="w"?>').encode("utf-8")

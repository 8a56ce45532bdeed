"""Names and schemas fixed by ``shared/contracts/flightlog.md`` (v1).

One place for every string of the contract, so the writer, the reader and the
tests cannot drift apart.
"""

from __future__ import annotations

import json
import zlib
from typing import Any

FORMAT = "wirescan-flightlog"
VERSION = "1"
MAJOR_VERSION = 1

# Metadata records
META_FLIGHT = "flight"
META_ORIGIN = "origin"
META_CAMERA_MOUNT = "camera_mount"
# Added by wirescan writers (readers of v1 need neither): the topic, encodings and
# schema name of each channel, written outside the chunks as it is registered, so
# that a reader still knows a channel whose Channel record sat in a damaged chunk.
META_CHANNEL = "wirescan.channel"

# Every metadata record a wirescan writer writes carries ``crc32``: 8 hex digits,
# the CRC-32 (zlib) of the UTF-8 bytes of the JSON text
# ``[name, [[key, value], ...]]`` (keys sorted, ``crc32`` left out, separators
# "," and ":", non-ASCII kept). The ``flight`` record also says
# ``metadata_checksum = crc32``: then every record of the file must carry one.
META_CHECKSUM_KEY = "crc32"
META_CHECKSUM_DECLARATION = "metadata_checksum"

# Topics
TOPIC_CALIBRATION = "/camera/calibration"
TOPIC_IMAGE = "/camera/image"
TOPIC_CAPTURE = "/camera/capture"
TOPIC_CAMERA_POSE = "/camera/pose"
TOPIC_FIX = "/vehicle/fix"
TOPIC_VEHICLE_POSE = "/vehicle/pose"
TOPIC_EVENT = "/capture/event"
TOPIC_TF = "/tf"  # foxglove.FrameTransform: enu -> body -> camera, for viewers
MAVLINK_PREFIX = "/mavlink/"

# Without these a log holds no photo that can be processed.
REQUIRED_TOPICS = (TOPIC_CALIBRATION, TOPIC_IMAGE)

# Foxglove protobuf schema of each topic that has one.
SCHEMA_CALIBRATION = "foxglove.CameraCalibration"
SCHEMA_IMAGE = "foxglove.CompressedImage"
SCHEMA_POSE = "foxglove.PoseInFrame"
SCHEMA_FIX = "foxglove.LocationFix"
SCHEMA_LOG = "foxglove.Log"
SCHEMA_FRAME_TRANSFORM = "foxglove.FrameTransform"
SCHEMA_CAPTURE = "wirescan.Capture"
MAVLINK_SCHEMA_PREFIX = "mavlink."

FRAME_CAMERA = "camera"
FRAME_ENU = "enu"
FRAME_BODY = "body"

_NUM = {"type": "number"}
_VEC3 = {"type": "array", "items": _NUM, "minItems": 3, "maxItems": 3}

CAPTURE_JSON_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": SCHEMA_CAPTURE,
    "description": "Pose prior of one photo (wirescan flight log v1).",
    "type": "object",
    "properties": {
        "seq": {"type": "integer", "description": "photo sequence number"},
        "stamp_ns": {"type": "integer", "description": "mid-exposure, ns since UNIX epoch"},
        "position_enu_m": {**_VEC3, "description": "camera centre in enu"},
        "position_sigma_m": {**_VEC3, "description": "1-sigma of position_enu_m"},
        "q_enu_camera_xyzw": {
            "type": "array",
            "items": _NUM,
            "minItems": 4,
            "maxItems": 4,
            "description": "rotation camera -> enu, [x, y, z, w]",
        },
        "attitude_sigma_deg": {"type": "number"},
        "gravity_camera": {**_VEC3, "description": "unit gravity (down) in camera frame"},
        "lat_deg": {"type": "number"},
        "lon_deg": {"type": "number"},
        "alt_m": {"type": "number", "description": "metres above mean sea level"},
        "attitude_age_ms": {"type": "number"},
        "fix_age_ms": {"type": "number"},
    },
    "required": ["seq", "stamp_ns", "position_enu_m", "q_enu_camera_xyzw"],
}


def mavlink_json_schema(name: str, fields: dict[str, Any]) -> dict[str, Any]:
    """A JSON schema for ``mavlink.<name>`` from one message's fields."""

    def kind(value: Any) -> dict[str, Any]:
        if isinstance(value, bool):
            return {"type": "boolean"}
        if isinstance(value, int):
            return {"type": "integer"}
        if isinstance(value, float):
            return {"type": "number"}
        if isinstance(value, str):
            return {"type": "string"}
        if isinstance(value, (list, tuple)):
            return {"type": "array"}
        return {}

    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": MAVLINK_SCHEMA_PREFIX + name,
        "description": f"MAVLink {name} as received, plus _sysid and _compid",
        "type": "object",
        "properties": {key: kind(value) for key, value in fields.items()},
    }


def schema_bytes(schema: dict[str, Any]) -> bytes:
    return json.dumps(schema, separators=(",", ":")).encode()


def metadata_crc32(name: str, data: dict[str, str]) -> str:
    """The ``crc32`` value of a metadata record (see ``META_CHECKSUM_KEY``)."""
    items = [[k, v] for k, v in sorted(data.items()) if k != META_CHECKSUM_KEY]
    text = json.dumps([name, items], separators=(",", ":"), ensure_ascii=False)
    return f"{zlib.crc32(text.encode()):08x}"


def with_checksum(name: str, data: dict[str, str]) -> dict[str, str]:
    out = {k: v for k, v in data.items() if k != META_CHECKSUM_KEY}
    out[META_CHECKSUM_KEY] = metadata_crc32(name, out)
    return out


def _one_bit_apart(a: str, b: str) -> bool:
    if len(a) != len(b):
        return False
    flips = sum((ord(x) ^ ord(y)).bit_count() for x, y in zip(a, b, strict=True))
    return flips == 1


def metadata_problem(name: str, data: dict[str, str], declared: bool) -> str | None:
    """Why a metadata record cannot be trusted, or None.

    ``declared``: the file's writer checksums every record (``flight`` says so).
    A record without a checksum in a file whose writer does not declare one is
    trusted as it is (the contract does not require checksums).
    """
    value = data.get(META_CHECKSUM_KEY)
    if value is not None:
        if value != metadata_crc32(name, data):
            return "fails its checksum (damaged on the storage)"
        return None
    if any(_one_bit_apart(k, META_CHECKSUM_KEY) for k in data):
        return "its checksum key is damaged"
    if declared or any(_one_bit_apart(k, META_CHECKSUM_DECLARATION) for k in data) or \
            META_CHECKSUM_DECLARATION in data:
        return "carries no checksum although its writer checksums every record"
    return None


def closest_metadata_name(name: str) -> str:
    """A known record name one flipped bit away from ``name`` (else ``name``)."""
    for known in (META_FLIGHT, META_ORIGIN, META_CAMERA_MOUNT, META_CHANNEL):
        if _one_bit_apart(name, known):
            return known
    return name

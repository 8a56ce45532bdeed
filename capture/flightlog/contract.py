"""Names and schemas fixed by ``shared/contracts/flightlog.md`` (v1).

One place for every string of the contract, so the writer, the reader and the
tests cannot drift apart.
"""

from __future__ import annotations

import json
from typing import Any

FORMAT = "wirescan-flightlog"
VERSION = "1"
MAJOR_VERSION = 1

# Metadata records
META_FLIGHT = "flight"
META_ORIGIN = "origin"
META_CAMERA_MOUNT = "camera_mount"

# Topics
TOPIC_CALIBRATION = "/camera/calibration"
TOPIC_IMAGE = "/camera/image"
TOPIC_CAPTURE = "/camera/capture"
TOPIC_CAMERA_POSE = "/camera/pose"
TOPIC_FIX = "/vehicle/fix"
TOPIC_VEHICLE_POSE = "/vehicle/pose"
TOPIC_EVENT = "/capture/event"
MAVLINK_PREFIX = "/mavlink/"

# Without these a log holds no photo that can be processed.
REQUIRED_TOPICS = (TOPIC_CALIBRATION, TOPIC_IMAGE)

# Foxglove protobuf schema of each topic that has one.
SCHEMA_CALIBRATION = "foxglove.CameraCalibration"
SCHEMA_IMAGE = "foxglove.CompressedImage"
SCHEMA_POSE = "foxglove.PoseInFrame"
SCHEMA_FIX = "foxglove.LocationFix"
SCHEMA_LOG = "foxglove.Log"
SCHEMA_CAPTURE = "wirescan.Capture"
MAVLINK_SCHEMA_PREFIX = "mavlink."

FRAME_CAMERA = "camera"
FRAME_ENU = "enu"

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

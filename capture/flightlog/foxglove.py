"""Foxglove protobuf messages of the flight log: built from records, read back.

The schemas themselves come from ``foxglove-schemas-protobuf``; MCAP needs each
as a serialized ``FileDescriptorSet`` with its dependencies.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.LocationFix_pb2 import LocationFix
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
from google.protobuf.timestamp_pb2 import Timestamp
from mcap_protobuf.schema import build_file_descriptor_set

from . import contract
from .records import Calibration

MESSAGE_CLASSES: dict[str, Any] = {
    contract.SCHEMA_CALIBRATION: CameraCalibration,
    contract.SCHEMA_IMAGE: CompressedImage,
    contract.SCHEMA_POSE: PoseInFrame,
    contract.SCHEMA_FIX: LocationFix,
    contract.SCHEMA_LOG: Log,
    contract.SCHEMA_FRAME_TRANSFORM: FrameTransform,
}

# foxglove.Log levels
LOG_LEVELS = {"debug": 1, "info": 2, "warning": 3, "error": 4, "fatal": 5}
LOG_LEVEL_NAMES = {v: k for k, v in LOG_LEVELS.items()}


def schema_data(schema_name: str) -> bytes:
    """The serialized FileDescriptorSet MCAP stores for a Foxglove schema."""
    return build_file_descriptor_set(MESSAGE_CLASSES[schema_name]).SerializeToString()


def timestamp(stamp_ns: int) -> Timestamp:
    return Timestamp(seconds=stamp_ns // 1_000_000_000, nanos=stamp_ns % 1_000_000_000)


def stamp_ns(ts: Timestamp) -> int:
    return ts.seconds * 1_000_000_000 + ts.nanos


def calibration_message(cal: Calibration, stamp: int) -> CameraCalibration:
    fx, fy, cx, cy = cal.fx, cal.fy, cal.cx, cal.cy
    return CameraCalibration(
        timestamp=timestamp(stamp),
        frame_id=cal.frame_id,
        width=cal.width,
        height=cal.height,
        distortion_model=cal.distortion_model,
        D=list(cal.D),
        K=list(cal.K),
        R=[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        P=[fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
    )


def calibration_from_message(msg: CameraCalibration | dict[str, Any]) -> Calibration:
    """From the protobuf message, or from Foxglove's JSON form of it (a dict)."""
    if isinstance(msg, dict):
        ts = msg.get("timestamp") or {}
        return Calibration(
            width=int(msg["width"]),
            height=int(msg["height"]),
            K=tuple(float(v) for v in msg["K"]),
            D=tuple(float(v) for v in msg.get("D", ())),
            distortion_model=str(msg.get("distortion_model", "")),
            frame_id=str(msg.get("frame_id", "")),
            stamp_ns=int(ts.get("sec", 0)) * 1_000_000_000 + int(ts.get("nsec", 0)),
        )
    return Calibration(
        width=int(msg.width),
        height=int(msg.height),
        K=tuple(float(v) for v in msg.K),
        D=tuple(float(v) for v in msg.D),
        distortion_model=msg.distortion_model,
        frame_id=msg.frame_id,
        stamp_ns=stamp_ns(msg.timestamp),
    )


def image_message(stamp: int, data: bytes, fmt: str) -> CompressedImage:
    return CompressedImage(
        timestamp=timestamp(stamp), frame_id=contract.FRAME_CAMERA, data=data, format=fmt
    )


def pose_message(
    stamp: int, frame_id: str, position: Sequence[float], q_xyzw: Sequence[float]
) -> PoseInFrame:
    msg = PoseInFrame(timestamp=timestamp(stamp), frame_id=frame_id)
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (float(v) for v in position)
    o = msg.pose.orientation
    o.x, o.y, o.z, o.w = (float(v) for v in q_xyzw)
    return msg


def frame_transform_message(stamp: int, parent_frame_id: str, child_frame_id: str,
                            translation_m: Sequence[float], q_parent_child_xyzw: Sequence[float]
                            ) -> FrameTransform:
    """``child`` placed in ``parent``: its origin at ``translation_m`` (parent frame) and
    ``q_parent_child_xyzw`` rotating child vectors into the parent (Foxglove's convention)."""
    msg = FrameTransform(timestamp=timestamp(stamp), parent_frame_id=parent_frame_id,
                         child_frame_id=child_frame_id)
    msg.translation.x, msg.translation.y, msg.translation.z = (float(v) for v in translation_m)
    r = msg.rotation
    r.x, r.y, r.z, r.w = (float(v) for v in q_parent_child_xyzw)
    return msg


def fix_message(
    stamp: int,
    lat_deg: float,
    lon_deg: float,
    alt_m: float,
    covariance: Sequence[float] | None,
    frame_id: str = "gnss",
) -> LocationFix:
    msg = LocationFix(
        timestamp=timestamp(stamp),
        frame_id=frame_id,
        latitude=float(lat_deg),
        longitude=float(lon_deg),
        altitude=float(alt_m),
    )
    if covariance is not None:
        msg.position_covariance.extend(float(v) for v in covariance)
        msg.position_covariance_type = LocationFix.PositionCovarianceType.DIAGONAL_KNOWN
    return msg


def log_message(stamp: int, level: str, text: str, name: str) -> Log:
    if level not in LOG_LEVELS:
        raise ValueError(f"unknown event level {level!r}; use one of {sorted(LOG_LEVELS)}")
    return Log(timestamp=timestamp(stamp), level=LOG_LEVELS[level], message=text, name=name)

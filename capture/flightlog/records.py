"""Typed records of a flight log: what the writer takes and the reader gives."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np


@dataclass(frozen=True)
class Calibration:
    """Camera intrinsics as in ``foxglove.CameraCalibration``.

    ``K`` row-major 3x3 in pixels; ``D`` = [k1, k2, p1, p2, k3] for ``plumb_bob``
    (8 values for ``rational_polynomial``).
    """

    width: int
    height: int
    K: tuple[float, ...]
    D: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0)
    distortion_model: str = "plumb_bob"
    frame_id: str = "camera"
    stamp_ns: int = 0

    @property
    def fx(self) -> float:
        return self.K[0]

    @property
    def fy(self) -> float:
        return self.K[4]

    @property
    def cx(self) -> float:
        return self.K[2]

    @property
    def cy(self) -> float:
        return self.K[5]

    def matrix(self) -> np.ndarray:
        return np.asarray(self.K, dtype=float).reshape(3, 3)


@dataclass(frozen=True)
class Origin:
    """The ``enu`` origin: WGS84 latitude/longitude, altitude above MSL."""

    lat_deg: float
    lon_deg: float
    alt_m: float

    def to_metadata(self) -> dict[str, str]:
        return {k: repr(float(v)) for k, v in asdict(self).items()}

    @classmethod
    def from_metadata(cls, data: dict[str, str]) -> Origin:
        return cls(float(data["lat_deg"]), float(data["lon_deg"]), float(data["alt_m"]))


@dataclass(frozen=True)
class CameraMount:
    """Camera in the vehicle body (FRD): rotation camera->body and lever arm."""

    q_body_camera_xyzw: tuple[float, float, float, float]
    t_body_camera_m: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def to_metadata(self) -> dict[str, str]:
        return {
            "q_body_camera_xyzw": json.dumps([float(v) for v in self.q_body_camera_xyzw]),
            "t_body_camera_m": json.dumps([float(v) for v in self.t_body_camera_m]),
        }

    @classmethod
    def from_metadata(cls, data: dict[str, str]) -> CameraMount:
        q = tuple(float(v) for v in json.loads(data["q_body_camera_xyzw"]))
        t = tuple(float(v) for v in json.loads(data.get("t_body_camera_m", "[0, 0, 0]")))
        return cls(q, t)  # type: ignore[arg-type]


_CAPTURE_FIELDS = (
    "seq",
    "stamp_ns",
    "position_enu_m",
    "position_sigma_m",
    "q_enu_camera_xyzw",
    "attitude_sigma_deg",
    "gravity_camera",
    "lat_deg",
    "lon_deg",
    "alt_m",
    "attitude_age_ms",
    "fix_age_ms",
)


# What a pose prior is taken to be worth where its writer left the sigmas out (the
# contract makes them optional): standalone GNSS (eph 2-5 m, epv about twice that) and a
# consumer autopilot's attitude (1-3 deg). One place for every consumer (pair search,
# similarity, solver weights); the reader says in a warning that they were assumed.
ASSUMED_POSITION_SIGMA_M = (5.0, 5.0, 10.0)
ASSUMED_ATTITUDE_SIGMA_DEG = 2.0


@dataclass(frozen=True)
class CaptureRecord:
    """The pose prior of one photo (``wirescan.Capture``).

    Optional fields are ``None`` where the writer did not know them. Fields a
    writer added beyond the contract are kept in ``extra``.
    """

    seq: int
    stamp_ns: int
    position_enu_m: tuple[float, float, float]
    q_enu_camera_xyzw: tuple[float, float, float, float]
    position_sigma_m: tuple[float, float, float] | None = None
    attitude_sigma_deg: float | None = None
    gravity_camera: tuple[float, float, float] | None = None
    lat_deg: float | None = None
    lon_deg: float | None = None
    alt_m: float | None = None
    attitude_age_ms: float | None = None
    fix_age_ms: float | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def position_sigma_or_assumed_m(self) -> tuple[float, float, float]:
        """``position_sigma_m``, or :data:`ASSUMED_POSITION_SIGMA_M` where it is missing."""
        return self.position_sigma_m or ASSUMED_POSITION_SIGMA_M

    @property
    def attitude_sigma_or_assumed_deg(self) -> float:
        """``attitude_sigma_deg``, or :data:`ASSUMED_ATTITUDE_SIGMA_DEG` where it is
        missing."""
        return self.attitude_sigma_deg or ASSUMED_ATTITUDE_SIGMA_DEG

    @property
    def gravity_or_from_attitude_camera(self) -> tuple[float, float, float] | None:
        """``gravity_camera``, or where a writer left it out (the contract makes it
        optional) the down direction of the prior's own attitude, which is what gravity in
        the camera is "from the attitude"; None for a prior that has no attitude."""
        if self.gravity_camera is not None:
            return self.gravity_camera
        if self.extra.get("no_attitude"):
            return None
        from ..rotations import quat_to_matrix

        down = quat_to_matrix(self.q_enu_camera_xyzw).T @ np.array([0.0, 0.0, -1.0])
        return tuple(float(v) for v in down)  # type: ignore[return-value]

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for name in _CAPTURE_FIELDS:
            value = getattr(self, name)
            if value is None:
                continue
            if isinstance(value, tuple):
                value = [float(v) for v in value]
            elif name in ("seq", "stamp_ns"):
                value = int(value)
            else:
                value = float(value)
            out[name] = value
        out.update(self.extra)
        return out

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> CaptureRecord:
        def vec(name: str) -> tuple[float, ...] | None:
            value = data.get(name)
            return None if value is None else tuple(float(v) for v in value)

        def num(name: str) -> float | None:
            value = data.get(name)
            return None if value is None else float(value)

        return cls(
            seq=int(data["seq"]),
            stamp_ns=int(data["stamp_ns"]),
            position_enu_m=vec("position_enu_m"),  # type: ignore[arg-type]
            q_enu_camera_xyzw=vec("q_enu_camera_xyzw"),  # type: ignore[arg-type]
            position_sigma_m=vec("position_sigma_m"),  # type: ignore[arg-type]
            attitude_sigma_deg=num("attitude_sigma_deg"),
            gravity_camera=vec("gravity_camera"),  # type: ignore[arg-type]
            lat_deg=num("lat_deg"),
            lon_deg=num("lon_deg"),
            alt_m=num("alt_m"),
            attitude_age_ms=num("attitude_age_ms"),
            fix_age_ms=num("fix_age_ms"),
            extra={k: v for k, v in data.items() if k not in _CAPTURE_FIELDS},
        )


@dataclass(frozen=True)
class LogMessage:
    """One decoded message of any topic.

    ``data`` is a dict for JSON topics and a protobuf message for protobuf ones.
    """

    topic: str
    schema_name: str
    log_time_ns: int
    publish_time_ns: int
    sequence: int
    data: Any

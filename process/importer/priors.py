"""The pose prior of one imported photo: from its own metadata, or from a log.

Position sigmas come from what the data says, most specific first:
DJI's RTK standard deviations (``RtkStdLon/Lat/Hgt``, when ``RtkFlag`` says
RTK), EXIF ``GPSHPositioningError``, EXIF ``GPSDOP`` times a range error,
else the accuracy ``capture.pose_prior.gnss_sigmas`` gives a 3D fix without a
reported accuracy. A log's fixes carry their own accuracy (GPS_RAW_INT
h_acc/eph and fix type, DataFlash GPA/HDop, ULog eph/epv).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from capture.flightlog import CameraMount, CaptureRecord
from capture.geo import EnuFrame
from capture.pose_prior import (
    DEFAULT_UERE_M,
    GPS_FIX_RTK_FIXED,
    PriorConfig,
    TelemetryBuffers,
    capture_record,
    gnss_sigmas,
)
from capture.rotations import R_BODY_CAMERA_FORWARD, R_ENU_NED, matrix_to_quat, slerp

from .attitude import R_enu_camera_from_gimbal
from .dji_xmp import RTK_FIXED, RTK_FLOAT, DjiXmp
from .exif import PhotoMeta
from .logs import CameraEvent, LogTrack, VERTICAL_PER_HORIZONTAL

# No metadata states a gimbal's attitude accuracy; DJI's stabilised gimbals hold
# about +-0.01 deg of angular vibration, but the yaw reference is the compass: a few
# degrees. 2 deg is the simulated standalone scenes' attitude noise (drone-noisy);
# `--camera` [prior] attitude_sigma_deg overrides it.
GIMBAL_ATTITUDE_SIGMA_DEG = 2.0
# a photo with no attitude at all: the prior orientation says nothing
UNKNOWN_ATTITUDE_SIGMA_DEG = 180.0


@dataclass(frozen=True)
class PositionSigma:
    sigma_m: tuple[float, float, float]  # east, north, up
    source: str


def position_sigma(meta: PhotoMeta, dji: DjiXmp | None) -> PositionSigma:
    if dji is not None and dji.rtk_flag and \
            None not in (dji.rtk_std_lon_m, dji.rtk_std_lat_m, dji.rtk_std_hgt_m):
        kind = {RTK_FIXED: "RTK fixed", RTK_FLOAT: "RTK float"}.get(int(dji.rtk_flag),
                                                                   f"flag {dji.rtk_flag:g}")
        return PositionSigma((float(dji.rtk_std_lon_m), float(dji.rtk_std_lat_m),
                              float(dji.rtk_std_hgt_m)), f"DJI RtkStd ({kind})")
    if meta.gps_h_error_m:
        h = float(meta.gps_h_error_m)
        return PositionSigma((h, h, VERTICAL_PER_HORIZONTAL * h), "EXIF GPSHPositioningError")
    fix = 2 if meta.gps_measure_mode == 2 else 3
    if dji is not None and dji.rtk_flag == RTK_FIXED:
        fix = GPS_FIX_RTK_FIXED
    if meta.gps_dop:
        h = float(meta.gps_dop) * DEFAULT_UERE_M
        return PositionSigma((h, h, VERTICAL_PER_HORIZONTAL * h), "EXIF GPSDOP x range error")
    h, v = gnss_sigmas(fix, 0, 0)
    return PositionSigma((h, h, v), "no accuracy in the metadata: a GNSS fix's usual")


def record_from_metadata(seq: int, stamp_ns: int, meta: PhotoMeta, dji: DjiXmp | None,
                         frame: EnuFrame, attitude_sigma_deg: float) -> CaptureRecord | None:
    """The prior from the photo's own GPS and (DJI) gimbal angles; None without a position."""
    lat, lon, alt = meta.lat_deg, meta.lon_deg, meta.alt_m
    if dji is not None:
        lat = lat if lat is not None else dji.gps_lat_deg
        lon = lon if lon is not None else dji.gps_lon_deg
        alt = alt if alt is not None else dji.absolute_altitude_m
    if lat is None or lon is None or alt is None:
        return None
    sig = position_sigma(meta, dji)
    extra: dict = {"position_source": "photo metadata", "sigma_source": sig.source,
                   "file": meta.path.name}
    if dji is not None and dji.has_gimbal:
        R = R_enu_camera_from_gimbal(dji.gimbal_yaw_deg, dji.gimbal_pitch_deg,
                                     dji.gimbal_roll_deg or 0.0)
        att_sigma = attitude_sigma_deg
        gravity = tuple(float(v) for v in R.T @ np.array([0.0, 0.0, -1.0]))
        extra["attitude_source"] = "DJI gimbal angles"
        for name in ("gimbal_yaw_deg", "gimbal_pitch_deg", "gimbal_roll_deg", "flight_yaw_deg",
                     "flight_pitch_deg", "flight_roll_deg", "relative_altitude_m"):
            value = getattr(dji, name)
            if value is not None:
                extra[name] = value
    else:  # a level camera facing GPSImgDirection (or north): the orientation is unknown
        yaw = math.radians(meta.gps_img_direction_deg or 0.0)
        c, s = math.cos(yaw), math.sin(yaw)
        R_ned_level = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        R = R_ENU_NED @ R_ned_level @ R_BODY_CAMERA_FORWARD
        att_sigma, gravity = UNKNOWN_ATTITUDE_SIGMA_DEG, None
        extra["no_attitude"] = True
    return CaptureRecord(
        seq=seq, stamp_ns=stamp_ns,
        position_enu_m=tuple(float(v) for v in frame.to_enu(lat, lon, alt)),  # type: ignore
        q_enu_camera_xyzw=tuple(float(v) for v in matrix_to_quat(R)),  # type: ignore
        position_sigma_m=sig.sigma_m, attitude_sigma_deg=att_sigma,
        gravity_camera=gravity, lat_deg=lat, lon_deg=lon, alt_m=alt,  # type: ignore[arg-type]
        fix_age_ms=0.0, attitude_age_ms=0.0 if gravity is not None else None, extra=extra)


def track_buffers(track: LogTrack) -> TelemetryBuffers:
    """The whole log in capture's own interpolating buffers (keyed by UNIX ns)."""
    buf = TelemetryBuffers(seconds=1e7)
    for t, q in zip(track.att_t_ns, track.q_ned_body_xyzw):
        buf.add_attitude(int(t), q, track.kind)
    for i, t in enumerate(track.pos_t_ns):
        buf.set_accuracy(float(track.sigma_h_m[i]), float(track.sigma_v_m[i]),
                         int(track.fix_type[i]))
        buf.add_position(int(t), float(track.lat_deg[i]), float(track.lon_deg[i]),
                         float(track.alt_m[i]))
    return buf


def record_from_log(seq: int, stamp_ns: int, log_ns: int, track: LogTrack,
                    buffers: TelemetryBuffers, event: CameraEvent | None, frame: EnuFrame,
                    mount: CameraMount, attitude_sigma_deg: float) -> CaptureRecord | None:
    """The prior from the log: the shutter event's own position and attitude where the log
    recorded one, else the track interpolated at ``log_ns`` (exactly as capture does)."""
    cfg = PriorConfig(attitude_sigma_deg=attitude_sigma_deg)
    extra = {"position_source": f"log {track.path.name}", "log_time_ns": int(log_ns)}
    if event is not None:
        one = TelemetryBuffers(seconds=1e7)
        q = event.q_ned_body_xyzw
        if q is None:  # the event has no attitude: the log's, slerped at the shutter
            if not len(track.att_t_ns):
                return None
            q = tuple(_slerp_at(track.att_t_ns, track.q_ned_body_xyzw, log_ns))
        one.add_attitude(int(log_ns), np.asarray(q, float), event.kind)
        if len(track.pos_t_ns):  # the accuracy of the fixes around the shutter
            i = min(int(np.searchsorted(track.pos_t_ns, log_ns)), len(track.pos_t_ns) - 1)
            sh, sv, ft = (float(track.sigma_h_m[i]), float(track.sigma_v_m[i]),
                          int(track.fix_type[i]))
        else:
            sh, sv = gnss_sigmas(3, 0, 0)
            ft = 3
        one.set_accuracy(sh, sv, ft)
        one.add_position(int(log_ns), event.lat_deg, event.lon_deg, event.alt_m)
        extra.update(event=event.kind, event_index=event.index)
        rec = capture_record(seq, stamp_ns, log_ns, one, frame, mount, cfg, extra)
    else:
        rec = capture_record(seq, stamp_ns, log_ns, buffers, frame, mount, cfg, extra)
    if rec is None or rec.extra.get("no_fix"):
        return None
    return rec


def _slerp_at(t_ns: np.ndarray, q_xyzw: np.ndarray, at_ns: int) -> np.ndarray:
    i = int(np.searchsorted(t_ns, at_ns))
    if i <= 0 or i >= len(t_ns):
        return q_xyzw[0 if i <= 0 else -1]
    f = (at_ns - t_ns[i - 1]) / (t_ns[i] - t_ns[i - 1])
    return slerp(q_xyzw[i - 1], q_xyzw[i], float(f))

"""MAVLink telemetry of a simulated vehicle, as message fields.

The same field dictionaries are sent over the wire by the emulated autopilot
and written straight into ``/mavlink/*`` topics by ``sim world``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from capture.geo import EnuFrame
from capture.rotations import GRAVITY_M_S2, R_ENU_NED, matrix_to_euler, matrix_to_quat

from .scene import PriorSpec
from .trajectory import VehicleState

GPS_FIX_3D = 3
GPS_FIX_RTK_FLOAT = 5
GPS_FIX_RTK_FIXED = 6


@dataclass(frozen=True)
class GnssQuality:
    """What GPS_RAW_INT reports: DOPs (x100), 1-sigma accuracies (mm), fix type."""

    eph: int  # HDOP x 100
    epv: int  # VDOP x 100
    h_acc_mm: int
    v_acc_mm: int
    fix_type: int
    satellites: int

    @classmethod
    def from_priors(cls, p: PriorSpec) -> GnssQuality:
        fix = {"rtk_fixed": GPS_FIX_RTK_FIXED, "rtk_float": GPS_FIX_RTK_FLOAT,
               "gnss": GPS_FIX_3D}.get(p.fix, GPS_FIX_RTK_FIXED if p.rtk else GPS_FIX_3D)
        return cls(70 if p.rtk else 90, 110 if p.rtk else 140,
                   int(round(p.gnss_sigma_h_m * 1000)), int(round(p.gnss_sigma_v_m * 1000)),
                   fix, 22 if p.rtk else 14)


def attitude(state: VehicleState, time_boot_ms: int, R_err: np.ndarray | None = None) -> dict:
    R = state.R_ned_body if R_err is None else state.R_ned_body @ R_err
    roll, pitch, yaw = matrix_to_euler(R)
    w = state.omega_body_rad_s
    return {"time_boot_ms": int(time_boot_ms), "roll": roll, "pitch": pitch, "yaw": yaw,
            "rollspeed": float(w[0]), "pitchspeed": float(w[1]), "yawspeed": float(w[2])}


def attitude_quaternion(state: VehicleState, time_boot_ms: int,
                        R_err: np.ndarray | None = None) -> dict:
    R = state.R_ned_body if R_err is None else state.R_ned_body @ R_err
    x, y, z, w = matrix_to_quat(R)
    om = state.omega_body_rad_s
    return {"time_boot_ms": int(time_boot_ms), "q1": float(w), "q2": float(x), "q3": float(y),
            "q4": float(z), "rollspeed": float(om[0]), "pitchspeed": float(om[1]),
            "yawspeed": float(om[2]), "repr_offset_q": [0.0, 0.0, 0.0, 0.0]}


def highres_imu(state: VehicleState, time_usec: int, rng: np.random.Generator | None = None
                ) -> dict:
    """Specific force (accelerometer: acceleration minus gravity) and rates in body FRD."""
    a_ned = R_ENU_NED @ state.accel_enu_m_s2
    f_body = state.R_ned_body.T @ (a_ned - np.array([0.0, 0.0, GRAVITY_M_S2]))
    gyro = state.omega_body_rad_s.copy()
    if rng is not None:
        f_body = f_body + rng.normal(0, 0.02, 3)
        gyro = gyro + rng.normal(0, 0.002, 3)
    return {"time_usec": int(time_usec), "xacc": float(f_body[0]), "yacc": float(f_body[1]),
            "zacc": float(f_body[2]), "xgyro": float(gyro[0]), "ygyro": float(gyro[1]),
            "zgyro": float(gyro[2]), "xmag": 0.2, "ymag": 0.0, "zmag": 0.4,
            "abs_pressure": 1000.0, "diff_pressure": 0.0, "pressure_alt": 0.0,
            "temperature": 20.0, "fields_updated": 0x1FFF, "id": 0}


def global_position_int(state: VehicleState, frame: EnuFrame, time_boot_ms: int,
                        error_enu_m: np.ndarray, home_alt_m: float) -> dict:
    lat, lon, alt = frame.to_geodetic(state.position_enu_m + error_enu_m)
    v = state.velocity_enu_m_s
    roll, pitch, yaw = matrix_to_euler(state.R_ned_body)
    return {"time_boot_ms": int(time_boot_ms), "lat": int(round(lat * 1e7)),
            "lon": int(round(lon * 1e7)), "alt": int(round(alt * 1000)),
            "relative_alt": int(round((alt - home_alt_m) * 1000)),
            "vx": int(round(v[1] * 100)), "vy": int(round(v[0] * 100)),
            "vz": int(round(-v[2] * 100)), "hdg": int(round(math.degrees(yaw) % 360 * 100))}


def gps_raw_int(state: VehicleState, frame: EnuFrame, time_usec: int, error_enu_m: np.ndarray,
                q: GnssQuality) -> dict:
    lat, lon, alt = frame.to_geodetic(state.position_enu_m + error_enu_m)
    v = state.velocity_enu_m_s
    speed = math.hypot(v[0], v[1])
    cog = math.degrees(math.atan2(v[0], v[1])) % 360 if speed > 0.1 else 0.0
    return {"time_usec": int(time_usec), "fix_type": q.fix_type if q.fix_type else 0,
            "lat": int(round(lat * 1e7)), "lon": int(round(lon * 1e7)),
            "alt": int(round(alt * 1000)), "eph": q.eph, "epv": q.epv,
            "vel": int(round(speed * 100)), "cog": int(round(cog * 100)),
            "satellites_visible": q.satellites, "h_acc": q.h_acc_mm, "v_acc": q.v_acc_mm}

"""Camera frames from the angles photo metadata carries, and the angles of a camera frame.

A DJI gimbal's yaw/pitch/roll (degrees, ``ned``, Z-Y-X like MAVLink) orient a
frame whose x axis is the optical axis, y to the right and z down: the
``body``-like frame of a forward camera. The contract's ``camera`` frame
(OpenCV: x right, y down, z forward) is that frame through
``R_BODY_CAMERA_FORWARD``. Gimbal pitch -90 deg therefore looks straight down
(optical axis -z in ``enu``).
"""

from __future__ import annotations

import math

import numpy as np

from capture.rotations import R_BODY_CAMERA_FORWARD, R_ENU_NED, euler_to_matrix, matrix_to_euler


def R_enu_camera_from_gimbal(yaw_deg: float, pitch_deg: float, roll_deg: float) -> np.ndarray:
    """Rotation camera -> ``enu`` of a camera on a gimbal at these ``ned`` angles."""
    R_ned_gimbal = euler_to_matrix(math.radians(roll_deg), math.radians(pitch_deg),
                                   math.radians(yaw_deg))
    return R_ENU_NED @ R_ned_gimbal @ R_BODY_CAMERA_FORWARD


def gimbal_angles_deg(R_enu_camera: np.ndarray) -> tuple[float, float, float]:
    """(yaw, pitch, roll) degrees of the gimbal frame that gives ``R_enu_camera``."""
    R_ned_gimbal = R_ENU_NED @ np.asarray(R_enu_camera, float) @ R_BODY_CAMERA_FORWARD.T
    roll, pitch, yaw = matrix_to_euler(R_ned_gimbal)
    return math.degrees(yaw), math.degrees(pitch), math.degrees(roll)


def R_ned_body_from_flight(yaw_deg: float, pitch_deg: float, roll_deg: float) -> np.ndarray:
    """The aircraft's attitude (``body`` FRD -> ``ned``) from DJI's Flight angles."""
    return euler_to_matrix(math.radians(roll_deg), math.radians(pitch_deg),
                           math.radians(yaw_deg))

"""Camera geometry shared by the simulator and the processor.

A :class:`CameraModel` is the log's calibration (pinhole plus OpenCV
``plumb_bob`` or ``rational_polynomial`` distortion); a :class:`Pose` is a
camera centre and the rotation camera -> ``enu``.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from capture.flightlog import Calibration
from capture.rotations import matrix_to_quat, quat_to_matrix


@dataclass(frozen=True)
class Pose:
    """Camera centre in ``enu`` (m) and rotation camera -> ``enu``."""

    R_enu_camera: np.ndarray
    position_enu_m: np.ndarray

    @property
    def q_enu_camera_xyzw(self) -> np.ndarray:
        return matrix_to_quat(self.R_enu_camera)

    @classmethod
    def from_quat(cls, q_enu_camera_xyzw, position_enu_m) -> Pose:
        return cls(quat_to_matrix(q_enu_camera_xyzw), np.asarray(position_enu_m, dtype=float))

    def to_camera(self, points_enu: np.ndarray) -> np.ndarray:
        """Points (N, 3) in enu -> camera frame."""
        return (np.asarray(points_enu) - self.position_enu_m) @ self.R_enu_camera


@dataclass(frozen=True)
class CameraModel:
    width: int
    height: int
    K: np.ndarray
    D: np.ndarray

    @classmethod
    def from_calibration(cls, cal: Calibration) -> CameraModel:
        return cls(cal.width, cal.height, cal.matrix(), np.asarray(cal.D, dtype=float))

    @classmethod
    def simple(cls, width: int, height: int, focal_px: float,
               distortion: tuple[float, ...] = (0, 0, 0, 0, 0)) -> CameraModel:
        K = np.array([[focal_px, 0, (width - 1) / 2], [0, focal_px, (height - 1) / 2],
                      [0, 0, 1.0]])
        return cls(width, height, K, np.asarray(distortion, dtype=float))

    def to_calibration(self, stamp_ns: int = 0) -> Calibration:
        model = "plumb_bob" if len(self.D) == 5 else "rational_polynomial"
        return Calibration(self.width, self.height, tuple(float(v) for v in self.K.ravel()),
                           tuple(float(v) for v in self.D), model, "camera", stamp_ns)

    @property
    def focal_px(self) -> float:
        return float(0.5 * (self.K[0, 0] + self.K[1, 1]))

    @property
    def has_distortion(self) -> bool:
        return bool(np.any(self.D != 0))

    def project_camera(self, points_cam: np.ndarray) -> np.ndarray:
        """Camera-frame points (N, 3) with z > 0 -> distorted pixels (N, 2)."""
        pts = np.asarray(points_cam, dtype=np.float64).reshape(-1, 1, 3)
        uv, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), self.K, self.D)
        return uv.reshape(-1, 2)

    def project(self, pose: Pose, points_enu: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """enu points -> (pixels (N, 2), in_front mask (N,)). Pixels behind are NaN."""
        cam = pose.to_camera(points_enu)
        front = cam[:, 2] > 1e-6
        uv = np.full((len(cam), 2), np.nan)
        if front.any():
            uv[front] = self.project_camera(cam[front])
        return uv, front

    def undistort_pixels(self, uv: np.ndarray) -> np.ndarray:
        """Distorted pixels (N, 2) -> normalised pinhole coordinates (N, 2)."""
        pts = np.asarray(uv, dtype=np.float64).reshape(-1, 1, 2)
        if not self.has_distortion:
            out = (pts.reshape(-1, 2) - self.K[:2, 2]) / np.array([self.K[0, 0], self.K[1, 1]])
            return out
        return cv2.undistortPoints(pts, self.K, self.D).reshape(-1, 2)

    def in_image(self, uv: np.ndarray, margin: float = 0.0) -> np.ndarray:
        return ((uv[:, 0] >= -margin) & (uv[:, 0] <= self.width - 1 + margin)
                & (uv[:, 1] >= -margin) & (uv[:, 1] <= self.height - 1 + margin))

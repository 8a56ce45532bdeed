"""The camera's intrinsics from photo metadata, or from ``--camera CAMERA.toml``.

In order of trust: the TOML; DJI's factory calibration in the XMP
(``DewarpData``, else ``CalibratedFocalLength`` and ``CalibratedOpticalCenterX/Y``);
EXIF FocalLength with FocalPlaneX/YResolution (the sensor's pixel pitch); the
35 mm equivalent focal length (CIPA DC-008 defines it on the diagonal: a
43.27 mm diagonal). The principal point is the image centre where nothing
says otherwise; distortion zero.

The TOML (unknown sections and keys are errors)::

    [camera]
    width = 4000
    height = 3000
    focal_px = 2950.0          # or fx, fy
    cx = 1999.5                # optional, default the centre
    cy = 1499.5
    D = [-0.1, 0.02, 0, 0, 0]  # optional, OpenCV plumb_bob (or 8: rational_polynomial)
    [mount]                    # for a log's attitude: as `wirescan capture` (tilt_deg, yaw_deg,
    tilt_deg = -90             # q_body_camera_xyzw, t_body_camera_m); default: forward, level
    [prior]
    attitude_sigma_deg = 2.0   # of the gimbal's or autopilot's attitude
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from capture.config_file import read_toml_sections
from capture.flightlog import Calibration

from .dji_xmp import DjiXmp
from .errors import ImportInputError
from .exif import PhotoMeta

DIAGONAL_35MM_MM = math.hypot(36.0, 24.0)  # 43.27 mm

CONFIG_KEYS = {
    "camera": {"width", "height", "focal_px", "fx", "fy", "cx", "cy", "D"},
    "mount": {"q_body_camera_xyzw", "tilt_deg", "yaw_deg", "t_body_camera_m"},
    "prior": {"attitude_sigma_deg"},
}


def load_camera_toml(path: str | Path | None) -> dict[str, Any]:
    if path is None:
        return {}
    data = read_toml_sections(path, CONFIG_KEYS, ImportInputError, "camera")
    cam = data.get("camera", {})
    if cam and not ({"focal_px"} <= set(cam) or {"fx", "fy"} <= set(cam)):
        raise ImportInputError(f"{path}: [camera] needs focal_px (or fx and fy)")
    return data


@dataclass(frozen=True)
class Intrinsics:
    calibration: Calibration
    source: str  # in words, for the log and the user


def intrinsics(meta: PhotoMeta, dji: DjiXmp | None, cfg: dict[str, Any]) -> Intrinsics | None:
    """The calibration of ``meta``'s camera, or None if nothing gives a focal length."""
    w, h = meta.width, meta.height
    cx0, cy0 = (w - 1) / 2.0, (h - 1) / 2.0
    cam = cfg.get("camera")
    if cam:
        if (int(cam.get("width", w)), int(cam.get("height", h))) != (w, h):
            return None
        fx = float(cam.get("fx", cam.get("focal_px", 0.0)))
        fy = float(cam.get("fy", cam.get("focal_px", 0.0)))
        D = tuple(float(v) for v in cam.get("D", (0, 0, 0, 0, 0)))
        return Intrinsics(_cal(w, h, fx, fy, float(cam.get("cx", cx0)),
                               float(cam.get("cy", cy0)), D), "the --camera file")
    if dji is not None and dji.dewarp is not None:
        fx, fy, dcx, dcy, k1, k2, p1, p2, k3 = dji.dewarp
        return Intrinsics(_cal(w, h, fx, fy, cx0 + dcx, cy0 + dcy, (k1, k2, p1, p2, k3)),
                          "DJI DewarpData")
    if dji is not None and dji.calibrated_focal_px:
        cx = dji.calibrated_cx_px if dji.calibrated_cx_px is not None else cx0
        cy = dji.calibrated_cy_px if dji.calibrated_cy_px is not None else cy0
        return Intrinsics(_cal(w, h, dji.calibrated_focal_px, dji.calibrated_focal_px, cx, cy),
                          "DJI CalibratedFocalLength")
    if meta.focal_length_mm and meta.focal_plane_px_per_mm:
        rx, ry = meta.focal_plane_px_per_mm
        return Intrinsics(_cal(w, h, meta.focal_length_mm * rx, meta.focal_length_mm * ry,
                               cx0, cy0), "EXIF FocalLength and FocalPlaneResolution")
    if meta.focal_length_35mm:
        f = meta.focal_length_35mm * math.hypot(w, h) / DIAGONAL_35MM_MM
        return Intrinsics(_cal(w, h, f, f, cx0, cy0), "EXIF FocalLengthIn35mmFilm")
    return None


def _cal(w: int, h: int, fx: float, fy: float, cx: float, cy: float,
         D: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0)) -> Calibration:
    model = "rational_polynomial" if len(D) == 8 else "plumb_bob"
    return Calibration(w, h, (fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0), D, model)

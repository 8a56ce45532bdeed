"""Camera backends by name, for `wirescan capture --camera NAME`.

Backends register through the ``wirescan.cameras`` entry-point group (a
factory taking the parsed ``[camera]`` config table), so the simulator's
camera is found without capture importing the simulator.
"""

from __future__ import annotations

from importlib.metadata import entry_points
from typing import Any

import cv2
import numpy as np

from .camera import Camera, CameraError, Frame
from .clock import Clock
from .flightlog import Calibration

GROUP = "wirescan.cameras"


def setting(settings: dict[str, Any], key: str, default: Any, *, kind: type = float,
            positive: bool = False, minimum: float | None = None) -> Any:
    """One ``[camera]`` value, checked: a number of the right kind (finite, positive ...)."""
    value = settings.get(key, default)
    ok = not isinstance(value, bool) and isinstance(value, (int, float)) and \
        (kind is float or float(value).is_integer())
    if ok:
        x = kind(value)
        ok = np.isfinite(x) and not (positive and x <= 0) and \
            not (minimum is not None and x < minimum)
    if not ok:
        what = "an integer" if kind is int else "a number"
        cond = " > 0" if positive else "" if minimum is None else f" >= {minimum:g}"
        raise CameraError(f"[camera] {key} = {value!r}: must be {what}{cond}")
    return x


def matrix_setting(settings: dict[str, Any], key: str, n: tuple[int, ...]) -> tuple[float, ...]:
    """A list of one of the lengths ``n`` of finite numbers (K: 9, D: 5 or 8)."""
    value = settings[key]
    if not isinstance(value, list) or len(value) not in n or not all(
            not isinstance(v, bool) and isinstance(v, (int, float)) and np.isfinite(v)
            for v in value):
        raise CameraError(f"[camera] {key} = {value!r}: must be a list of "
                          f"{' or '.join(map(str, n))} finite numbers")
    return tuple(float(v) for v in value)


def camera_names() -> list[str]:
    return sorted(ep.name for ep in entry_points(group=GROUP))


def make_camera(name: str, settings: dict[str, Any], clock: Clock) -> Camera:
    for ep in entry_points(group=GROUP):
        if ep.name == name:
            return ep.load()(settings, clock)
    raise CameraError(f"no camera backend {name!r}; available: {', '.join(camera_names())}")


class UvcCamera:
    """A UVC (USB video class) camera through OpenCV's VideoCapture.

    Settings: ``device`` (index or path), ``width``, ``height``, ``K`` (row-major
    3x3) and ``D`` from a calibration, ``jpeg_quality``. The frame's host time is
    taken when the grab returns, minus ``latency_s`` (the driver's delay).
    """

    name = "uvc"

    def __init__(self, settings: dict[str, Any], clock: Clock) -> None:
        self.settings = settings
        self.clock = clock
        self._cap: cv2.VideoCapture | None = None
        for key in ("width", "height"):
            if key in settings:
                setting(settings, key, 0, kind=int, positive=True)
        setting(settings, "exposure_s", 0.005, positive=True)
        setting(settings, "latency_s", 0.03, minimum=0.0)
        q = setting(settings, "jpeg_quality", 92, kind=int, positive=True)
        if q > 100:
            raise CameraError(f"[camera] jpeg_quality = {q}: must be 1..100")
        if "K" in settings:
            K = matrix_setting(settings, "K", (9,))
            if K[0] <= 0 or K[4] <= 0:
                raise CameraError(f"[camera] K = {list(K)}: the focal lengths K[0], K[4] "
                                  "must be > 0")
        if "D" in settings:
            matrix_setting(settings, "D", (5, 8))

    def open(self) -> None:
        dev = self.settings.get("device", 0)
        cap = cv2.VideoCapture(dev)
        if not cap.isOpened():
            raise CameraError(f"UVC camera {dev!r} cannot be opened (not connected?)")
        if "width" in self.settings:
            cap.set(cv2.CAP_PROP_FRAME_WIDTH, int(self.settings["width"]))
            cap.set(cv2.CAP_PROP_FRAME_HEIGHT, int(self.settings["height"]))
        self._cap = cap

    def calibration(self) -> Calibration:
        s = self.settings
        if "K" not in s:
            raise CameraError("UVC camera: the config's [camera] needs K (and D) from a "
                              "calibration; wirescan cannot measure wires without it")
        w = int(s.get("width", self._cap.get(cv2.CAP_PROP_FRAME_WIDTH) if self._cap else 0))
        h = int(s.get("height", self._cap.get(cv2.CAP_PROP_FRAME_HEIGHT) if self._cap else 0))
        return Calibration(w, h, tuple(float(v) for v in s["K"]),
                           tuple(float(v) for v in s.get("D", [0, 0, 0, 0, 0])))

    def trigger(self) -> Frame:
        if self._cap is None:
            raise CameraError("UVC camera not open")
        ok, img = self._cap.read()
        now = self.clock.now_ns()
        if not ok or img is None:
            raise CameraError("UVC camera returned no frame (unplugged?)")
        exposure = float(self.settings.get("exposure_s", 0.005))
        start = now - int(float(self.settings.get("latency_s", 0.03)) * 1e9)
        ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY,
                                            int(self.settings.get("jpeg_quality", 92))])
        return Frame(buf.tobytes(), "jpeg", start, exposure, img.shape[1], img.shape[0])

    def close(self) -> None:
        if self._cap is not None:
            self._cap.release()
            self._cap = None


def uvc(settings: dict[str, Any], clock: Clock) -> UvcCamera:
    return UvcCamera(settings, clock)


class PatternCamera:
    """A camera with no hardware: a textured test pattern and a fixed calibration.

    For bench tests of the capture chain (link, sync, priors, recording) where
    what the photo shows does not matter.
    """

    name = "pattern"

    def __init__(self, settings: dict[str, Any], clock: Clock) -> None:
        self.clock = clock
        self.width = setting(settings, "width", 640, kind=int, minimum=8)
        self.height = setting(settings, "height", 480, kind=int, minimum=8)
        self.exposure_s = setting(settings, "exposure_s", 0.002, positive=True)
        self._rng = np.random.default_rng(setting(settings, "seed", 0, kind=int, minimum=0))

    def open(self) -> None:
        pass

    def calibration(self) -> Calibration:
        f = 0.8 * self.width
        return Calibration(self.width, self.height,
                           (f, 0, self.width / 2, 0, f, self.height / 2, 0, 0, 1))

    def trigger(self) -> Frame:
        start = self.clock.now_ns()
        img = self._rng.integers(0, 255, (self.height // 8, self.width // 8, 3), dtype=np.uint8)
        img = cv2.resize(img, (self.width, self.height), interpolation=cv2.INTER_NEAREST)
        _ok, buf = cv2.imencode(".jpg", img)
        return Frame(buf.tobytes(), "jpeg", start, self.exposure_s, self.width, self.height)

    def close(self) -> None:
        pass


def pattern(settings: dict[str, Any], clock: Clock) -> PatternCamera:
    return PatternCamera(settings, clock)

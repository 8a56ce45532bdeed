"""The camera interface capture uses; real cameras and the simulator implement it.

A camera takes one photo per :meth:`Camera.trigger` and says when the exposure
happened on the host clock (the clock capture was given), so capture can put
it on the autopilot's timeline and interpolate the pose there.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

from .errors import WirescanError
from .flightlog import Calibration


class CameraError(WirescanError):
    """The camera failed or is not there (no device, unplugged, driver error)."""


class CameraBusy(CameraError):
    """A trigger arrived while the camera was still taking the previous photo."""


@dataclass(frozen=True)
class Frame:
    """One photo: encoded bytes and when it was exposed (host clock, ns)."""

    data: bytes
    format: str  # "jpeg" or "png"
    exposure_start_ns: int
    exposure_s: float
    width: int
    height: int
    device_stamp_ns: int | None = None  # the camera's own clock, where it has one

    @property
    def mid_exposure_ns(self) -> int:
        return self.exposure_start_ns + int(self.exposure_s * 5e8)


@runtime_checkable
class Camera(Protocol):
    """What capture needs of a camera. ``open`` before use, ``close`` after."""

    name: str

    def open(self) -> None: ...

    def calibration(self) -> Calibration: ...

    def trigger(self) -> Frame: ...

    def close(self) -> None: ...

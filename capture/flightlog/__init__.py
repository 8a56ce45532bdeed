"""The wirescan flight log (``shared/contracts/flightlog.md`` v1): writer and reader."""

from . import contract
from .reader import FlightLog, Photo, PhotoRef, Recovery, TopicInfo
from .records import Calibration, CameraMount, CaptureRecord, LogMessage, Origin
from .scan import Damage
from .writer import Durable, FlightLogWriter

__all__ = [
    "Calibration",
    "CameraMount",
    "CaptureRecord",
    "Damage",
    "Durable",
    "FlightLog",
    "FlightLogWriter",
    "LogMessage",
    "Origin",
    "Photo",
    "PhotoRef",
    "Recovery",
    "TopicInfo",
    "contract",
]

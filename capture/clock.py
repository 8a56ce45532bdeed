"""Clocks, passed in rather than read from ``time`` directly, so tests control time.

A clock gives UNIX time in nanoseconds (``now_ns``) and can sleep until a
moment on its own timeline. :class:`ScaledClock` runs faster than real time:
the simulator and the capture code sharing one can fly a survey in seconds.
"""

from __future__ import annotations

import time
from typing import Protocol


class Clock(Protocol):
    def now_ns(self) -> int: ...

    def sleep(self, seconds: float) -> None: ...


class SystemClock:
    """The host's wall clock."""

    def now_ns(self) -> int:
        return time.time_ns()

    def sleep(self, seconds: float) -> None:
        if seconds > 0:
            time.sleep(seconds)


class ScaledClock:
    """UNIX time that starts at ``start_ns`` and runs ``speed`` times faster than real time."""

    def __init__(self, start_ns: int | None = None, speed: float = 1.0) -> None:
        self.speed = speed
        self._start_ns = time.time_ns() if start_ns is None else start_ns
        self._t0 = time.monotonic_ns()

    def now_ns(self) -> int:
        return self._start_ns + int((time.monotonic_ns() - self._t0) * self.speed)

    def sleep(self, seconds: float) -> None:
        if seconds > 0:
            time.sleep(seconds / self.speed)

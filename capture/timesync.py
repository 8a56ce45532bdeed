"""The autopilot's clock on the host's timeline.

MAVLink TIMESYNC: we send ``tc1 = 0, ts1 = host ns``; the autopilot answers
``tc1 = its boot clock (ns), ts1 = ours``. The round trip bounds the error;
the samples with the shortest round trips, fitted with a line over a window,
give offset and drift. Without TIMESYNC answers, SYSTEM_TIME (the
autopilot's UNIX time with its boot time) is the fallback, trusting the
autopilot's UNIX time to be the host's; before that, the arrival times of
timestamped telemetry (the smallest host-minus-boot difference in a window,
i.e. the least delayed message) — which also serves a replayed recording,
whose SYSTEM_TIME belongs to the day it was flown.
"""

from __future__ import annotations

import threading
from collections import deque
from dataclasses import dataclass

import numpy as np

# System time trusted as the host's (SYSTEM_TIME fallback): the host's NTP offset is
# unknown to us; 0.1 s is a generous bound for a host synced once before take-off.
SYSTEM_TIME_SIGMA_S = 0.1
# A step of the arrival-time offset counts as a clock jump only when it is well beyond
# what the link's delay has varied by in the window: twice the largest extra delay seen,
# and never under 0.5 s (a telemetry radio's queue can hold a few hundred ms when busy).
ARRIVAL_JUMP_MIN_S = 0.5


@dataclass(frozen=True)
class SyncState:
    source: str  # "timesync", "arrival", "system_time" or "none"
    samples: int
    rtt_ms: float | None  # median round trip of the samples used
    drift_ppm: float
    sigma_s: float = 0.0  # 1-sigma of a host<->boot mapping (see TimeSync.sigma_s)


@dataclass(frozen=True)
class ClockJump:
    host_ns: int
    step_s: float  # boot clock minus what the previous mapping predicted
    source: str


class TimeSync:
    """Maps host ns <-> autopilot boot ns; thread-safe; feed it samples as they come."""

    def __init__(self, window: int = 60) -> None:
        self._lock = threading.Lock()
        self._ts: deque[tuple[int, int, int]] = deque(maxlen=window)  # (host_mid, boot, rtt)
        self._st: deque[tuple[int, int]] = deque(maxlen=window)  # (host, boot) from SYSTEM_TIME
        self._arrival: deque[tuple[int, int]] = deque(maxlen=200)  # (host rx, boot)
        self._fit: tuple[float, float, int] | None = None  # boot = a + b * (host - h0)
        self._source = "none"
        self.jumps: list[ClockJump] = []  # steps of the autopilot's clock, as detected

    # ------------------------------------------------------------------ samples
    def add_timesync(self, sent_host_ns: int, boot_ns: int, received_host_ns: int) -> None:
        rtt = received_host_ns - sent_host_ns
        if rtt < 0 or rtt > 1_000_000_000:
            return  # a reply to somebody else's request, or far too late to be useful
        with self._lock:
            self._ts.append(((sent_host_ns + received_host_ns) // 2, boot_ns, rtt))
            self._refit()

    def add_system_time(self, unix_us: int, boot_ms: int) -> None:
        if unix_us <= 0:
            return  # no GNSS time yet
        with self._lock:
            self._st.append((unix_us * 1000, boot_ms * 1_000_000))
            if not self._ts:
                self._refit()

    def add_arrival(self, boot_ns: int, received_host_ns: int) -> None:
        """A timestamped telemetry message received at ``received_host_ns``."""
        with self._lock:
            if self._arrival and not self._ts:
                step = self._arrival_step(received_host_ns, boot_ns)
                if step is not None:  # the autopilot rebooted or its clock jumped
                    self.jumps.append(ClockJump(received_host_ns, step, "arrival"))
                    self._arrival.clear()
            elif self._arrival and boot_ns < self._arrival[-1][1] - 1_000_000_000:
                self._arrival.clear()
            self._arrival.append((received_host_ns, boot_ns))
            if not self._ts:
                self._refit()

    def _arrival_step(self, host_ns: int, boot_ns: int) -> float | None:
        """The step (s) of the boot clock this sample shows against the current offset, if
        it is a jump rather than delay: a message cannot arrive before it was sent, so a
        sample earlier than the fit by more than the jitter, or later by far more, is one."""
        data = np.array(self._arrival, dtype=np.float64)
        excess = data[:, 0] - data[:, 1]
        base = float(np.min(excess))
        widest = float(np.max(excess)) - base
        step = base - (host_ns - boot_ns)  # > 0: the boot clock jumped forward
        limit = max(ARRIVAL_JUMP_MIN_S * 1e9, 2 * widest)
        if step > limit or -step > limit + widest:
            return step / 1e9
        return None

    def _refit(self) -> None:
        if not self._ts and self._arrival:
            data = np.array(self._arrival, dtype=np.float64)
            offset = float(np.min(data[:, 0] - data[:, 1]))  # least delayed message
            h0 = int(data[-1, 0])
            self._fit = (float(h0 - offset), 1.0, h0)
            self._source = "arrival"
            return
        if self._ts:
            data = np.array(self._ts, dtype=np.float64)
            rtts = data[:, 2]
            keep = rtts <= np.percentile(rtts, 50) + 1e5  # the best half, plus 0.1 ms
            host, boot = data[keep, 0], data[keep, 1]
            self._source = "timesync"
        elif self._st:
            data = np.array(self._st, dtype=np.float64)
            host, boot = data[:, 0], data[:, 1]
            self._source = "system_time"
        else:
            return
        h0 = int(host[0])
        x = host - h0
        if len(x) >= 3 and x.max() - x.min() > 2e9:  # drift only over a long enough window
            b, a = np.polyfit(x, boot, 1)
            if abs(b - 1) > 1e-3:  # nonsense (a clock jump inside the window): offset only
                b, a = 1.0, float(np.median(boot - x))
        else:
            b, a = 1.0, float(np.median(boot - x))
        self._fit = (float(a), float(b), h0)
        if len(self._ts) > 5 and self._source == "timesync":
            # a clock jump: recent samples disagree with the fit by far more than their rtt
            last_host, last_boot, last_rtt = self._ts[-1]
            pred = a + b * (last_host - h0)
            if abs(pred - last_boot) > max(10 * last_rtt, 5e6):
                self.jumps.append(ClockJump(int(last_host), (last_boot - pred) / 1e9,
                                            "timesync"))
                self._ts.clear()
                self._ts.append((last_host, last_boot, last_rtt))
                self._fit = (float(last_boot), 1.0, int(last_host))

    # ------------------------------------------------------------------ mapping
    @property
    def ready(self) -> bool:
        return self._fit is not None

    def boot_ns(self, host_ns: int) -> int:
        with self._lock:
            if self._fit is None:
                raise RuntimeError("no time sync with the autopilot yet")
            a, b, h0 = self._fit
        return int(a + b * (host_ns - h0))

    def host_ns(self, boot_ns: int) -> int:
        with self._lock:
            if self._fit is None:
                raise RuntimeError("no time sync with the autopilot yet")
            a, b, h0 = self._fit
        return int(h0 + (boot_ns - a) / b)

    def take_jumps(self) -> list[ClockJump]:
        """The jumps found since the last call (and forget them)."""
        with self._lock:
            out, self.jumps = self.jumps, []
        return out

    def sigma_s(self) -> float:
        """1-sigma (s) of where an instant lands on the autopilot's timeline.

        TIMESYNC: half the median round trip (the reply may have been made anywhere in
        it). Arrival times: the median extra delay of the messages over the least
        delayed one (the least delayed message is taken as undelayed; a link whose
        delay varies that much may well delay its fastest message that much too).
        SYSTEM_TIME: the host's own clock error, unknown here (SYSTEM_TIME_SIGMA_S).
        """
        with self._lock:
            return self._sigma_locked()

    def _sigma_locked(self) -> float:
        if self._source == "timesync" and self._ts:
            return float(np.median([s[2] for s in self._ts])) / 2e9
        if self._source == "arrival" and self._arrival:
            data = np.array(self._arrival, dtype=np.float64)
            excess = data[:, 0] - data[:, 1]
            return float(np.median(excess - excess.min())) / 1e9 + 1e-3
        if self._source == "system_time":
            return SYSTEM_TIME_SIGMA_S
        return 0.0

    def state(self) -> SyncState:
        with self._lock:
            rtt = float(np.median([s[2] for s in self._ts]) / 1e6) if self._ts else None
            b = self._fit[1] if self._fit else 1.0
            return SyncState(self._source, len(self._ts) or len(self._st), rtt, (b - 1) * 1e6,
                             self._sigma_locked())

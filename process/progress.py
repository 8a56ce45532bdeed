"""Progress a person can follow: per photo or per pair, with an estimate of the time left.

Core code reports through a plain callback ``progress(text)``; what it passes is a
``str`` (a message) or an :class:`Update`, a ``str`` subclass that also carries the
stage, the count done, the total and the estimate, so a caller that only prints
(``print``, a test's ``lambda t: None``) keeps working and one that draws a bar
(:class:`TerminalProgress`, the CLI's) can. A :class:`Tracker` counts one stage; its
:meth:`Tracker.heartbeat` keeps reporting while a long call that cannot report by
itself runs (a pycolmap call), so no stage stays silent.
"""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Self, TextIO

ProgressFn = Callable[[str], None]

# a stage's updates at most this often (s): a line a second is what a log can take
MIN_INTERVAL_S = 1.0
# while a call that cannot report runs, a line this often (s): the issue asks that no
# stage be silent for more than 10 s
HEARTBEAT_S = 5.0


def _duration(s: float) -> str:
    s = max(0.0, s)
    if s < 60:
        return f"{s:.0f} s"
    if s < 3600:
        return f"{int(s // 60)} min {int(s % 60):02d} s"
    return f"{int(s // 3600)} h {int(s % 3600 // 60):02d} min"


class Update(str):
    """One stage's state; as a string: ``SIFT 5/11 photos, 12 s, ~10 s left (note)``."""

    stage: str
    done: float
    total: float
    unit: str
    elapsed_s: float
    eta_s: float | None
    note: str

    def __new__(cls, stage: str, done: float, total: float, unit: str, elapsed_s: float,
                eta_s: float | None, note: str = "") -> Self:
        left = f", ~{_duration(eta_s)} left" if eta_s is not None and done < total else ""
        if unit:
            text = f"{stage} {done:g}/{total:g} {unit}, {_duration(elapsed_s)}{left}"
        else:  # one step that cannot count
            text = f"{stage}: {_duration(elapsed_s)}{'' if done >= total else ', running'}"
        text += f" ({note})" if note else ""
        obj = super().__new__(cls, text)
        obj.stage, obj.done, obj.total, obj.unit = stage, done, total, unit
        obj.elapsed_s, obj.eta_s, obj.note = elapsed_s, eta_s, note
        return obj

    @property
    def fraction(self) -> float:
        return min(1.0, self.done / self.total) if self.total > 0 else 0.0


class Tracker:
    """Counts one stage of ``total`` units (photos, pairs, evaluations ...).

    The estimate of the time left is the rate so far (seconds per unit) times the units
    left; ``weights`` lets a caller say that units differ (a pair costs what a pair
    costs, a photo twice the pixels costs about twice)."""

    def __init__(self, progress: ProgressFn, stage: str, total: float, unit: str,
                 clock: Callable[[], float] = time.monotonic,
                 min_interval_s: float = MIN_INTERVAL_S) -> None:
        self.progress, self.stage, self.total, self.unit = progress, stage, total, unit
        self.clock, self.min_interval_s = clock, min_interval_s
        self.start = clock()
        self.done = 0.0
        self.note = ""
        self._last_emit: float | None = None
        self._lock = threading.Lock()

    def update(self) -> Update:
        elapsed = self.clock() - self.start
        eta = elapsed / self.done * (self.total - self.done) if self.done > 0 else None
        return Update(self.stage, self.done, self.total, self.unit, elapsed, eta, self.note)

    def emit(self, force: bool = False) -> None:
        with self._lock:
            now = self.clock()
            if not force and self._last_emit is not None and \
                    now - self._last_emit < self.min_interval_s:
                return
            self._last_emit = now
            upd = self.update()
        self.progress(upd)

    def advance(self, n: float = 1, note: str | None = None) -> None:
        self.done = min(self.total, self.done + n) if self.total else self.done + n
        if note is not None:
            self.note = note
        self.emit(force=self.done >= self.total)

    def set(self, done: float, note: str | None = None) -> None:
        self.advance(done - self.done, note)

    def finish(self, note: str | None = None) -> None:
        """The stage ended before its total (an optimiser converged, photos skipped)."""
        self.total = self.done
        if note is not None:
            self.note = note
        self.emit(force=True)

    @contextmanager
    def heartbeat(self, every_s: float = HEARTBEAT_S) -> Iterator[Tracker]:
        """Report every ``every_s`` seconds while the block runs (a pycolmap call that
        reports nothing itself): the estimate then comes from the units done before."""
        stop = threading.Event()

        def beat() -> None:
            while not stop.wait(every_s):
                self.emit(force=True)

        thread = threading.Thread(target=beat, name=f"progress:{self.stage}", daemon=True)
        thread.start()
        try:
            yield self
        finally:
            stop.set()
            thread.join()


@contextmanager
def stage(progress: ProgressFn, name: str, every_s: float = HEARTBEAT_S
          ) -> Iterator[Tracker]:
    """A stage of one step that cannot count (a call into a library): its start, a
    heartbeat while it runs, its end."""
    tracker = Tracker(progress, name, 1, "")
    tracker.emit(force=True)
    with tracker.heartbeat(every_s):
        yield tracker
    tracker.advance(1)


class TerminalProgress:
    """The CLI's renderer: a bar redrawn in place on a terminal, plain lines (at most one
    per stage every ``line_interval_s``, and each stage's last) when the output is a
    file or a pipe. Messages (plain ``str``) are printed as lines either way.

    As a context manager it also watches for silence: a stage that reports nothing for
    ``silence_s`` (a step that cannot count, in code that has no tracker) gets a line
    saying what is still running and for how long."""

    def __init__(self, stream: TextIO = sys.stderr, tty: bool | None = None,
                 clock: Callable[[], float] = time.monotonic, line_interval_s: float = 5.0,
                 silence_s: float = HEARTBEAT_S, width: int = 24) -> None:
        self.stream, self.clock = stream, clock
        self.tty = stream.isatty() if tty is None else tty
        self.start = clock()
        self.line_interval_s, self.silence_s, self.width = line_interval_s, silence_s, width
        self._bar_shown = False
        self._last_line: dict[str, float] = {}
        self._last_output = self.start
        self._last_text = ""
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._watch: threading.Thread | None = None

    def __enter__(self) -> Self:
        return self.watch()

    def __exit__(self, *exc) -> None:
        self.close()

    def watch(self) -> Self:
        """Start watching for silence (:meth:`close` stops it)."""
        if self._watch is None:
            self._watch = threading.Thread(target=self._watchdog, name="progress-watchdog",
                                           daemon=True)
            self._watch.start()
        return self

    def close(self) -> None:
        self._stop.set()
        if self._watch is not None:
            self._watch.join()
        with self._lock:
            if self._bar_shown:
                self.stream.write("\n")
                self._bar_shown = False

    def _watchdog(self) -> None:
        while not self._stop.wait(min(1.0, self.silence_s)):
            with self._lock:
                quiet = self.clock() - self._last_output
                if quiet >= self.silence_s and self._last_text:
                    self._line(f"... still running: {self._last_text} "
                               f"(nothing new for {quiet:.0f} s)", remember=False)

    def _stamp(self) -> str:
        return f"[{self.clock() - self.start:6.1f} s]"

    def __call__(self, item: str) -> None:
        with self._lock:
            if isinstance(item, Update):
                self._update(item)
            else:
                self._line(str(item))

    def _line(self, text: str, remember: bool = True) -> None:
        if self._bar_shown:  # keep the bar's last state on its own line
            self.stream.write("\n")
            self._bar_shown = False
        print(f"{self._stamp()} {text}", file=self.stream, flush=True)
        self._last_output = self.clock()
        if remember:
            self._last_text = text

    def _update(self, u: Update) -> None:
        finished = u.done >= u.total
        self._last_text = str(u)
        if self.tty:
            filled = round(self.width * u.fraction)
            bar = "#" * filled + "-" * (self.width - filled)
            self.stream.write(f"\r\x1b[2K{self._stamp()} [{bar}] {u}")
            self.stream.flush()
            self._bar_shown = True
            self._last_output = self.clock()
            if finished:
                self.stream.write("\n")
                self._bar_shown = False
            return
        now = self.clock()
        last = self._last_line.get(u.stage)
        if finished or last is None or now - last >= self.line_interval_s:
            self._last_line[u.stage] = now
            self._line(str(u))

"""Progress a person can follow: counts, the time left, a bar on a terminal, lines in a
log, and no stage silent for long (a clock under the test's control where it can be)."""

from __future__ import annotations

import io
import time

from process.progress import TerminalProgress, Tracker, Update, stage


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def test_tracker_estimates_the_time_left_from_the_rate_so_far() -> None:
    clock, seen = Clock(), []
    tr = Tracker(seen.append, "SfM features", 10, "photos", clock=clock, min_interval_s=0)
    clock.t += 6.0
    tr.advance(3, note="SIFT at 2400 px")
    u = seen[-1]
    assert isinstance(u, Update) and isinstance(u, str)  # a plain print still works
    assert (u.done, u.total, u.elapsed_s) == (3, 10, 6.0)
    assert abs(u.eta_s - 14.0) < 1e-9  # 2 s a photo, 7 photos left
    assert str(u) == "SfM features 3/10 photos, 6 s, ~14 s left (SIFT at 2400 px)"
    clock.t += 14.0
    tr.advance(7)
    assert seen[-1].done == 10 and "left" not in seen[-1]


def test_tracker_throttles_but_always_reports_the_end() -> None:
    clock, seen = Clock(), []
    tr = Tracker(seen.append, "optimisation", 1000, "evaluations", clock=clock,
                 min_interval_s=1.0)
    for _ in range(999):
        clock.t += 0.01
        tr.advance()
    assert 5 <= len(seen) <= 12  # ~10 s of work: about one a second, not 999
    tr.advance()
    assert seen[-1].done == 1000
    tr2 = Tracker(seen.append, "NEWUOA", 20000, "evaluations", clock=clock)
    tr2.advance(350)
    tr2.finish(note="converged")
    assert seen[-1].total == 350 and seen[-1].note == "converged"


def test_heartbeat_reports_while_a_call_blocks() -> None:
    seen: list[str] = []
    with stage(seen.append, "association", every_s=0.05):
        time.sleep(0.3)  # a library call that reports nothing itself
    assert len(seen) >= 4  # the start, beats, the end
    assert seen[0].startswith("association: 0 s, running") and seen[-1].done == 1


def test_terminal_lines_when_not_a_tty_bar_when_a_tty() -> None:
    clock = Clock()
    out = io.StringIO()
    term = TerminalProgress(out, tty=False, clock=clock, line_interval_s=5.0)
    tr = Tracker(term, "SfM matching", 100, "pairs", clock=clock, min_interval_s=0)
    for _ in range(100):
        clock.t += 0.5
        tr.advance()
    lines = out.getvalue().splitlines()
    assert "\r" not in out.getvalue()
    # 50 s of matching: a line every 5 s and the last one, not one per pair
    assert 9 <= len(lines) <= 12, lines
    assert lines[-1].endswith("SfM matching 100/100 pairs, 50 s")
    assert "~" in lines[1] and "left" in lines[1]

    out = io.StringIO()
    term = TerminalProgress(out, tty=True, clock=clock)
    tr = Tracker(term, "SfM features", 4, "photos", clock=clock, min_interval_s=0)
    tr.advance(2)
    term("a message")
    tr.advance(2)
    text = out.getvalue()
    assert "\r\x1b[2K" in text and "[############------------]" in text
    assert "a message" in text and text.endswith("4/4 photos, 0 s\n")


def test_terminal_says_what_is_still_running_when_nothing_reports() -> None:
    out = io.StringIO()
    with TerminalProgress(out, tty=False, silence_s=0.1) as term:
        term("association: which curve is which wire")
        time.sleep(0.45)
    text = out.getvalue()
    assert "still running: association: which curve is which wire" in text

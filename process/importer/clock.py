"""When each photo was taken, and the offset between the camera's clock and the log's.

A photo's time comes from its EXIF (DateTimeOriginal + SubSecTimeOriginal,
OffsetTimeOriginal for the zone) or else from its file name
(``IMG_20161113_124310_250.jpg``, ``raw20161113124310250Z.jpg`` ...). Camera
clocks are set by hand and drift: with a log, the offset ``log - camera`` is
given (``--time-offset``) or estimated:

- from shutter events in the log: paired in order when there are as many as
  photos, else by the offset that pairs the most photos;
- from positions: where the photos carry GNSS positions too, the offset that
  puts the log's track closest to them.
"""

from __future__ import annotations

import datetime as dt
import re
from dataclasses import dataclass

import numpy as np

from .logs import CameraEvent, LogTrack

_NAME_TIME = re.compile(
    r"(?<!\d)(\d{4})-?(\d{2})-?(\d{2})[T_\-]?(\d{2})[:\-]?(\d{2})[:\-]?(\d{2})"
    r"(?:[._\-]?(\d{1,6}))?(Z)?(?!\d)")


def time_from_name(name: str) -> tuple[int, bool] | None:
    """(UNIX ns, zone given) from a date and time in a file name, or None."""
    m = _NAME_TIME.search(name)
    if not m:
        return None
    y, mo, d, h, mi, s, frac, z = m.groups()
    try:
        t = dt.datetime(int(y), int(mo), int(d), int(h), int(mi), int(s), tzinfo=dt.UTC)
    except ValueError:
        return None
    if not 1990 <= t.year <= 2100:
        return None
    ns = int(t.timestamp()) * 1_000_000_000
    if frac:
        ns += int(round(float("0." + frac) * 1e9))
    return ns, z is not None


@dataclass(frozen=True)
class Pairing:
    """Photo index -> log time (ns) of that photo, with how the offset was found."""

    offset_s: float
    method: str
    log_ns: dict[int, int]
    event: dict[int, CameraEvent]


def pair_with_log(photo_ns: list[int | None], photo_llh: list[tuple | None], track: LogTrack,
                  given_offset_s: float | None) -> Pairing:
    """Each photo's time on the log's clock (and its shutter event, if the log has them)."""
    known = [i for i, t in enumerate(photo_ns) if t is not None]
    events = track.events
    if events:
        return _pair_events(photo_ns, known, events, given_offset_s)
    if given_offset_s is not None:
        off, method = given_offset_s, "given"
    else:
        off, method = _offset_from_positions(photo_ns, photo_llh, track)
    return Pairing(off, method, {i: int(photo_ns[i] + off * 1e9) for i in known}, {})


def _pair_events(photo_ns, known, events, given_offset_s) -> Pairing:
    ev_t = np.array([e.stamp_ns for e in events], np.int64)
    if given_offset_s is None and len(events) == len(photo_ns):
        offs = [(events[i].stamp_ns - photo_ns[i]) / 1e9 for i in known]
        off = float(np.median(offs)) if offs else 0.0
        return Pairing(off, f"{len(events)} shutter events paired in order",
                       {i: events[i].stamp_ns for i in range(len(events))},
                       {i: events[i] for i in range(len(events))})
    if not known:
        return Pairing(0.0, "photo times unknown", {}, {})
    pt = np.array([photo_ns[i] for i in known], np.int64)
    # two shutters are never closer than the photos' own spacing: half of it pairs safely
    tol_ns = 0.5 * float(np.median(np.diff(np.sort(ev_t)))) if len(ev_t) > 1 else 1e9
    if given_offset_s is not None:
        off_ns = given_offset_s * 1e9
    else:
        cands = (ev_t[None, :] - pt[:, None]).ravel()
        score = [np.sum(np.min(np.abs(ev_t[None, :] - (pt[:, None] + c)), axis=1) < tol_ns)
                 for c in cands]
        best = cands[int(np.argmax(score))]
        near = np.abs(ev_t[None, :] - (pt[:, None] + best))
        j = np.argmin(near, axis=1)
        ok = near[np.arange(len(pt)), j] < tol_ns
        off_ns = float(np.median(ev_t[j[ok]] - pt[ok]))
    log_ns, event, used = {}, {}, set()
    for i, t in zip(known, pt):
        j = int(np.argmin(np.abs(ev_t - (t + off_ns))))
        if abs(ev_t[j] - (t + off_ns)) < tol_ns and j not in used:
            used.add(j)
            log_ns[i], event[i] = int(ev_t[j]), events[j]
    method = "given" if given_offset_s is not None else \
        f"{len(event)} of {len(photo_ns)} photos paired with {len(events)} shutter events"
    return Pairing(off_ns / 1e9, method, log_ns, event)


def _offset_from_positions(photo_ns, photo_llh, track: LogTrack) -> tuple[float, str]:
    idx = [i for i, (t, p) in enumerate(zip(photo_ns, photo_llh))
           if t is not None and p is not None]
    span = track.span_ns
    if len(idx) < 2 or span is None or len(track.pos_t_ns) < 2:
        return 0.0, "none (no photo positions to compare with the log): offset 0"
    t = np.array([photo_ns[i] for i in idx], float)
    llh = np.array([photo_llh[i] for i in idx], float)
    lat0 = np.radians(np.mean(llh[:, 0]))
    scale = np.array([111_320.0, 111_320.0 * np.cos(lat0)])

    def cost(off_s: float) -> float:
        p = track.position_at(t + off_s * 1e9)
        return float(np.median(np.linalg.norm((p[:, :2] - llh[:, :2]) * scale, axis=1)))

    # every offset that puts some photo inside the log, coarse then fine
    lo = (span[0] - t.max()) / 1e9
    hi = (span[1] - t.min()) / 1e9
    grid = np.linspace(lo, hi, max(int((hi - lo) / 0.5), 2))
    best = float(grid[int(np.argmin([cost(o) for o in grid]))])
    for step in (0.1, 0.01):
        fine = best + np.arange(-10, 11) * step
        best = float(fine[int(np.argmin([cost(o) for o in fine]))])
    return best, f"from the photos' own positions against the log's track " \
                 f"(median {cost(best):.1f} m apart)"

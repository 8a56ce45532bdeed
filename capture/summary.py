"""What `wirescan inspect` reports about a flight log, as plain data.

The same dictionary is printed as text for a pilot and as JSON for machines.
"""

from __future__ import annotations

import datetime as _dt
import os
from typing import Any

import cv2
import numpy as np

from .errors import DamagedMetadataError, UndecodableImageError
from .flightlog import FlightLog, contract, foxglove

GAP_THRESHOLD_S = 1.0


def summarize(flight: FlightLog, *, check_images: bool = True) -> dict[str, Any]:
    """Summary of an opened log. ``check_images`` decodes every photo (at 1/8 scale)."""
    starts = [t.first_ns for t in flight.topics.values() if t.count]
    ends = [t.last_ns for t in flight.topics.values() if t.count]
    t0 = min(starts) if starts else 0
    t1 = max(ends) if ends else 0
    photos_ok, bad, notes = _check_photos(flight) if check_images else (None, [], [])
    bad = [{"seq": seq, "reason": why} for seq, why in flight.unreadable_photos] + bad
    with_capture = sum(1 for p in flight.photos if flight.capture_for(p.seq, p.stamp_ns))
    return {
        "file": flight.path,
        "size_bytes": os.path.getsize(flight.path),
        "flight": dict(flight.flight),
        "start_utc": _utc(t0) if starts else None,
        "duration_s": round((t1 - t0) / 1e9, 3),
        "photos": {
            "count": len(flight.photos),
            "with_capture_record": with_capture,
            "decoded_ok": photos_ok,
            "bad": bad,
            "seq_first": min((p.seq for p in flight.photos), default=None),
            "seq_last": max((p.seq for p in flight.photos), default=None),
            "mean_bytes": int(np.mean([p.size_bytes for p in flight.photos]))
            if flight.photos else 0,
        },
        "topics": [
            {
                "topic": t.topic,
                "schema": t.schema_name,
                "count": t.count,
                "rate_hz": _round(t.mean_rate_hz(), 2),
            }
            for t in sorted(flight.topics.values(), key=lambda t: t.topic)
        ],
        "calibration": _calibration(flight),
        "origin": _origin(flight),
        "camera_mount": _mount(flight),
        "priors": _priors(flight),
        "telemetry_gaps": _gaps(flight, t0),
        "recovery": _recovery(flight),
        "events": [_event(e, t0) for e in flight.events],
        "metadata_problems": dict(sorted(flight.metadata_problems.items())),
        "warnings": list(flight.warnings) + notes,
    }


def _event(e: Any, t0: int) -> dict[str, Any]:
    data = e.data
    if isinstance(data, dict):  # a JSON-encoded foxglove.Log
        level, message = data.get("level", "?"), str(data.get("message", ""))
    else:
        level, message = getattr(data, "level", "?"), str(getattr(data, "message", ""))
    return {"t_s": round((e.log_time_ns - t0) / 1e9, 3),
            "level": foxglove.LOG_LEVEL_NAMES.get(level, str(level)) if isinstance(level, int)
            else str(level),
            "message": message}


def _check_photos(flight: FlightLog) -> tuple[int, list[dict[str, Any]], list[str]]:
    """Decode every photo (at 1/8 scale): how many decode, and each one that does not
    (or whose size matches no calibration of the log), with why."""
    sizes = {(c.width, c.height) for c in flight.calibrations}
    # a 1/8-scale JPEG decode is ceil(size / 8) on each side
    reduced = {(-(-w // 8), -(-h // 8)) for w, h in sizes}
    ok = 0
    bad: list[dict[str, Any]] = []
    scaled: dict[str, list[int]] = {}
    for photo in flight.iter_photos():
        try:
            img = photo.decode(cv2.IMREAD_REDUCED_GRAYSCALE_8)
        except UndecodableImageError as exc:
            bad.append({"seq": photo.seq, "reason": exc.detail})
            continue
        h, w = img.shape[:2]
        if sizes and (w, h) not in reduced | sizes:
            full = photo.decode(cv2.IMREAD_GRAYSCALE)  # not a JPEG: no reduced decode
            h, w = full.shape[:2]
            if (w, h) not in sizes:
                cal = ", ".join(f"{cw}x{ch}" for cw, ch in sorted(sizes))
                text = f"photo seq {photo.seq} is {w}x{h} px but the calibration is {cal}"
                # the same shape at another scale: usable with a scaled K (said); any
                # other shape: the calibration cannot describe it (bad). 1% covers the
                # rounding of odd sizes halved (e.g. 4056x3040 -> 2028x1520).
                if any(abs(w * ch - h * cw) <= 0.01 * w * ch for cw, ch in sizes):
                    scaled.setdefault(f"{w}x{h} px but the calibration is {cal}",
                                      []).append(photo.seq)
                else:
                    bad.append({"seq": photo.seq, "reason": text})
                    continue
        ok += 1
    notes = [f"{len(seqs)} photo(s) (seq {seqs[0]}..{seqs[-1]}) are {what}: same shape, "
             "K must be scaled" for what, seqs in scaled.items()]
    return ok, bad, notes


def _calibration(flight: FlightLog) -> dict[str, Any] | None:
    if not flight.calibrations:
        return None
    c = flight.calibration
    return {
        "width": c.width,
        "height": c.height,
        "fx_px": c.fx,
        "fy_px": c.fy,
        "cx_px": c.cx,
        "cy_px": c.cy,
        "distortion_model": c.distortion_model,
        "D": list(c.D),
        "changes": len(flight.calibrations) - 1,
    }


def _origin(flight: FlightLog) -> dict[str, Any] | None:
    try:
        o = flight.origin
    except DamagedMetadataError as exc:
        return {"damaged": exc.detail}
    return None if o is None else {"lat_deg": o.lat_deg, "lon_deg": o.lon_deg, "alt_m": o.alt_m}


def _mount(flight: FlightLog) -> dict[str, Any] | None:
    try:
        m = flight.camera_mount
    except DamagedMetadataError as exc:
        return {"damaged": exc.detail}
    if m is None:
        return None
    return {"q_body_camera_xyzw": list(m.q_body_camera_xyzw),
            "t_body_camera_m": list(m.t_body_camera_m)}


def _stats(values: list[float]) -> dict[str, float] | None:
    if not values:
        return None
    return {"median": round(float(np.median(values)), 3), "worst": round(float(max(values)), 3)}


def _priors(flight: FlightLog) -> dict[str, Any]:
    caps = flight.captures
    horiz = [max(c.position_sigma_m[0], c.position_sigma_m[1]) for c in caps if c.position_sigma_m]
    vert = [c.position_sigma_m[2] for c in caps if c.position_sigma_m]
    return {
        "count": len(caps),
        "position_sigma_horizontal_m": _stats(horiz),
        "position_sigma_vertical_m": _stats(vert),
        "attitude_sigma_deg": _stats([c.attitude_sigma_deg for c in caps
                                      if c.attitude_sigma_deg is not None]),
        "attitude_age_ms": _stats([c.attitude_age_ms for c in caps
                                   if c.attitude_age_ms is not None]),
        "fix_age_ms": _stats([c.fix_age_ms for c in caps if c.fix_age_ms is not None]),
        "with_gravity": sum(1 for c in caps if c.gravity_camera is not None),
        "with_geotag": sum(1 for c in caps if c.lat_deg is not None),
        # capture marks a prior stale when its nearest sample is > 2.5 sample periods away
        "stale": sum(1 for c in caps if c.extra.get("stale")),
    }


def _gaps(flight: FlightLog, t0: int) -> list[dict[str, float]]:
    """Silences longer than a second in the vehicle telemetry (all of it together)."""
    times: list[int] = []
    for t in flight.topics.values():
        if t.topic.startswith(contract.MAVLINK_PREFIX) or t.topic.startswith("/vehicle/"):
            times.extend(t.log_times_ns)
    if len(times) < 2:
        return []
    stamps = np.sort(np.asarray(times, dtype=np.int64))
    gaps = np.diff(stamps) / 1e9
    return [
        {"start_s": round((int(stamps[i]) - t0) / 1e9, 3), "duration_s": round(float(gaps[i]), 3)}
        for i in np.flatnonzero(gaps > GAP_THRESHOLD_S)
    ]


def _recovery(flight: FlightLog) -> dict[str, Any]:
    r = flight.recovery
    if r is None:
        return {"recovered": False}
    return {
        "recovered": True,
        "kind": r.kind,
        "cut": r.cut,
        "damaged": r.damaged,
        "reason": r.reason,
        "kept_bytes": r.kept_bytes,
        "lost_bytes": r.lost_bytes,
        "cut_bytes": r.cut_bytes,
        "approx_lost_s": _round(r.approx_lost_s, 2),
        "last_message_utc": _utc(r.last_message_ns) if r.last_message_ns else None,
        "summary": r.summary,
        "photos_lost": r.photos_lost,
        "lost_seqs": list(r.lost_seqs),
        "damage": [
            {
                "start_byte": d.start,
                "end_byte": d.end,
                "what": d.what,
                "detail": d.detail,
                "repaired": d.repaired,
                "lost_bytes": d.lost_bytes,
                "between_utc": [_utc(d.before_ns) if d.before_ns else None,
                                _utc(d.after_ns) if d.after_ns else None],
                "lost_seqs": list(d.lost_seqs),
            }
            for d in r.damage
        ],
    }


def _utc(ns: int) -> str:
    return _dt.datetime.fromtimestamp(ns / 1e9, _dt.UTC).isoformat(timespec="milliseconds")


def _round(value: float | None, digits: int) -> float | None:
    return None if value is None else round(value, digits)

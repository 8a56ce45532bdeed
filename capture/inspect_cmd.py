"""`wirescan inspect FLIGHT.mcap`: what is in a flight log, for a pilot in the field."""

from __future__ import annotations

import argparse
import json
from typing import Any

from .flightlog import FlightLog
from .summary import summarize


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("inspect", help="summarise a flight log (.mcap)",
                       description="Summarise a wirescan flight log: photos, telemetry, "
                       "calibration, pose-prior quality, gaps, and whether it was cut.")
    p.add_argument("log", metavar="FLIGHT.mcap")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument("--no-decode", action="store_true",
                   help="do not decode every photo (faster on huge logs)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    flight = FlightLog.open(args.log)
    summary = summarize(flight, check_images=not args.no_decode)
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(format_text(summary))
    return 0


def format_text(s: dict[str, Any]) -> str:
    lines: list[str] = []
    add = lines.append
    fl = s["flight"]
    add(f"{s['file']}  ({s['size_bytes'] / 1e6:.1f} MB, {fl.get('format')} v{fl.get('version')},"
        f" written by {fl.get('writer') or '?'})")
    if fl.get("vehicle") or fl.get("camera"):
        add(f"  vehicle: {fl.get('vehicle') or '?'}   camera: {fl.get('camera') or '?'}")
    add(f"  start {s['start_utc']}   duration {_dur(s['duration_s'])}")
    rec = s["recovery"]
    if rec["recovered"]:
        lost = f", about {rec['approx_lost_s']:.1f} s" if rec["approx_lost_s"] is not None else ""
        add(f"  CUT AND RECOVERED: {rec['reason']}; kept every complete message up to "
            f"{rec['last_message_utc']}, lost {rec['lost_bytes']} bytes{lost}")
    else:
        add("  file complete (summary and footer present)")
    ph = s["photos"]
    decoded = "" if ph["decoded_ok"] is None else f", {ph['decoded_ok']} decode"
    add("")
    add(f"Photos: {ph['count']} (seq {ph['seq_first']}..{ph['seq_last']}), "
        f"{ph['with_capture_record']} with pose prior{decoded}, "
        f"mean {ph['mean_bytes'] / 1e3:.0f} kB")
    cal = s["calibration"]
    if cal:
        d = ", ".join(f"{v:.4g}" for v in cal["D"])
        add(f"Calibration: {cal['width']}x{cal['height']} fx {cal['fx_px']:.1f} fy "
            f"{cal['fy_px']:.1f} cx {cal['cx_px']:.1f} cy {cal['cy_px']:.1f} "
            f"{cal['distortion_model']} [{d}]" + (f" ({cal['changes']} changes)"
                                                   if cal["changes"] else ""))
    o = s["origin"]
    add(f"Origin: {o['lat_deg']:.7f}, {o['lon_deg']:.7f}, {o['alt_m']:.2f} m AMSL" if o
        else "Origin: missing (results cannot be geo-referenced)")
    pr = s["priors"]
    add("")
    add(f"Pose priors ({pr['count']}):       median     worst")
    for key, label in (("position_sigma_horizontal_m", "position sigma horiz m"),
                       ("position_sigma_vertical_m", "position sigma vert m"),
                       ("attitude_sigma_deg", "attitude sigma deg"),
                       ("attitude_age_ms", "attitude age ms"),
                       ("fix_age_ms", "fix age ms")):
        v = pr[key]
        add(f"  {label:24s}" + (f"{v['median']:>8.3f}  {v['worst']:>8.3f}" if v else "     n/a"))
    add("")
    add("Topics:")
    for t in s["topics"]:
        rate = f"{t['rate_hz']:8.2f} Hz" if t["rate_hz"] is not None else "          "
        add(f"  {t['topic']:28s} {t['count']:7d}  {rate}  {t['schema']}")
    gaps = s["telemetry_gaps"]
    add("")
    if gaps:
        add(f"Telemetry gaps > 1 s: {len(gaps)}")
        for g in gaps[:20]:
            add(f"  at {_dur(g['start_s'])}: {g['duration_s']:.1f} s silent")
        if len(gaps) > 20:
            add(f"  ... and {len(gaps) - 20} more")
    else:
        add("Telemetry gaps > 1 s: none")
    if s["events"]:
        add(f"Events: {len(s['events'])}")
        for e in s["events"][:30]:
            add(f"  {_dur(e['t_s'])} {e['level']:7s} {e['message']}")
    if s["warnings"]:
        add("Warnings:")
        for w in s["warnings"]:
            add(f"  - {w}")
    return "\n".join(lines)


def _dur(seconds: float) -> str:
    m, sec = divmod(max(seconds, 0.0), 60)
    return f"{int(m):02d}:{sec:05.2f}"

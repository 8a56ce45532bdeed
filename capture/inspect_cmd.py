"""`wirescan inspect FLIGHT.mcap`: what is in a flight log, for a pilot in the field."""

from __future__ import annotations

import argparse
import json
from typing import Any

from .errors import UntrustworthyLogError
from .flightlog import FlightLog, contract
from .summary import summarize

# Metadata a result depends on: damaged, inspect exits non-zero (the log's
# georeference or frames would be wrong, and a copy or the card may still be good).
_TRUSTED_METADATA = (contract.META_FLIGHT, contract.META_ORIGIN, contract.META_CAMERA_MOUNT)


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
    """Print the summary; then, if part of the log cannot be trusted (a photo that does
    not decode, damaged origin, mount or flight metadata), say so in one line and exit
    2. A cut or damaged file whose kept records are sound exits 0: what was lost is in
    the summary, and what is there can be used."""
    flight = FlightLog.open(args.log)
    summary = summarize(flight, check_images=not args.no_decode)
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(format_text(summary), flush=True)
    problems = [b["reason"] for b in summary["photos"]["bad"]]
    problems += [f"the '{name}' metadata record {why} (not used)"
                 for name, why in summary["metadata_problems"].items()
                 if name in _TRUSTED_METADATA]
    for key in ("origin", "camera_mount"):  # unreadable or out of range, checksum or not
        value = summary[key]
        if value and "damaged" in value and key not in summary["metadata_problems"]:
            problems.append(value["damaged"])
    if problems:
        more = f" (and {len(problems) - 1} more problem(s), listed above)" if \
            len(problems) > 1 else ""
        raise UntrustworthyLogError(flight.path, problems[0] + more)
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
        if rec["damaged"]:
            regions = [d for d in rec["damage"] if not d["repaired"]]
            photos = "unknown" if rec["photos_lost"] is None else str(rec["photos_lost"])
            seqs = f" (seq {', '.join(map(str, rec['lost_seqs']))})" if rec["lost_seqs"] else ""
            add(f"  DAMAGED AND RECOVERED: {len(regions)} unreadable region(s) "
                f"({sum(d['lost_bytes'] for d in regions)} bytes) skipped, every record "
                f"after them read; photos lost: {photos}{seqs}; summary {rec['summary']}")
            for d in rec["damage"][:10]:
                state = "read around" if d["repaired"] else f"{d['lost_bytes']} bytes skipped"
                add(f"    {d['what']} at byte {d['start_byte']}: {d['detail']} ({state})")
            if len(rec["damage"]) > 10:
                add(f"    ... and {len(rec['damage']) - 10} more")
            add("    (bytes changed on the storage after they were written: copy the file "
                "again from the vehicle if you can, and check the card)")
        if rec["cut"]:
            reason = "the file ends before its footer" if rec["damaged"] else rec["reason"]
            add(f"  CUT AND RECOVERED: {reason}; kept every complete message up to "
                f"{rec['last_message_utc']}, lost {rec['cut_bytes']} bytes at the end{lost}")
    else:
        add("  file complete (summary and footer present)")
    damaged_meta = [n for n in s["metadata_problems"] if n in _TRUSTED_METADATA]
    if damaged_meta:
        add(f"  METADATA DAMAGED, not used: {', '.join(damaged_meta)} (see below)")
    ph = s["photos"]
    decoded = "" if ph["decoded_ok"] is None else f", {ph['decoded_ok']} decode"
    add("")
    add(f"Photos: {ph['count']} (seq {ph['seq_first']}..{ph['seq_last']}), "
        f"{ph['with_capture_record']} with pose prior{decoded}, "
        f"mean {ph['mean_bytes'] / 1e3:.0f} kB")
    for b in ph["bad"]:
        add(f"  BAD PHOTO: {b['reason']}")
    cal = s["calibration"]
    if cal:
        d = ", ".join(f"{v:.4g}" for v in cal["D"])
        add(f"Calibration: {cal['width']}x{cal['height']} fx {cal['fx_px']:.1f} fy "
            f"{cal['fy_px']:.1f} cx {cal['cx_px']:.1f} cy {cal['cy_px']:.1f} "
            f"{cal['distortion_model']} [{d}]" + (f" ({cal['changes']} changes)"
                                                   if cal["changes"] else ""))
    o = s["origin"]
    if o and "damaged" in o:
        add(f"Origin: DAMAGED, not used: {o['damaged']}")
    else:
        add(f"Origin: {o['lat_deg']:.7f}, {o['lon_deg']:.7f}, {o['alt_m']:.2f} m AMSL" if o
            else "Origin: missing (results cannot be geo-referenced)")
    m = s["camera_mount"]
    if m and "damaged" in m:
        add(f"Camera mount: DAMAGED, not used: {m['damaged']}")
    pr = s["priors"]
    add("")
    stale = pr.get("stale", 0)
    add(f"Pose priors ({pr['count']}" + (f", {stale} STALE: telemetry had stopped"
                                         if stale else "") + "):       median     worst")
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

"""``wires.kml`` for Google Earth: one LineString per wire, written with ElementTree.

KML's ``altitudeMode`` ``absolute`` is height above mean sea level (Google
Earth's EGM96), which is what the flight log's origin holds: the altitudes
are the wires' MSL heights, whatever ``--heights`` says for the LAS.
Implausible wires are in a folder of their own, hidden by default.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

KML_NS = "http://www.opengis.net/kml/2.2"
COLOURS = ["ff4b19e6", "ff4bb43c", "ffd86343", "ff3182f5", "ffb41e91", "fff4d442"]  # aabbggrr


def _sub(parent: ET.Element, tag: str, text: str | None = None, **attrs: str) -> ET.Element:
    e = ET.SubElement(parent, tag, attrs)
    if text is not None:
        e.text = text
    return e


def write_kml(path: Path, rec, a) -> None:
    ET.register_namespace("", KML_NS)
    root = ET.Element(f"{{{KML_NS}}}kml")
    doc = _sub(root, "Document")
    _sub(doc, "name", f"wirescan: {Path(rec.log_path).name}")
    _sub(doc, "description", "Altitudes: " + a.georef.height_text()
         + " (KML altitudeMode absolute = above mean sea level).")
    for i in range(len(COLOURS)):
        style = _sub(doc, "Style", id=f"wire{i}")
        ls = _sub(style, "LineStyle")
        _sub(ls, "color", COLOURS[i])
        _sub(ls, "width", "3")
    good = _sub(doc, "Folder")
    _sub(good, "name", "wires")
    bad = _sub(doc, "Folder")
    _sub(bad, "name", "implausible wires (see the report)")
    _sub(bad, "visibility", "0")
    for i, w in enumerate(rec.wires):
        chk = a.checks[i]
        g = a.georef.geodetic(w.points_enu)
        pm = _sub(good if chk.ok else bad, "Placemark")
        _sub(pm, "name", f"wire {i}" + ("" if chk.ok else " (implausible)"))
        sag = "no catenary" if w.sag_m is None else f"sag {w.sag_m:.2f} m"
        _sub(pm, "description", f"{sag}; lowest point {float(g.height_msl_m.min()):.2f} m above "
             f"mean sea level" + ("" if chk.ok else "; " + "; ".join(chk.reasons)))
        _sub(pm, "styleUrl", f"#wire{i % len(COLOURS)}")
        if not chk.ok:
            _sub(pm, "visibility", "0")
        line = _sub(pm, "LineString")
        _sub(line, "altitudeMode", "absolute")
        _sub(line, "coordinates", " ".join(
            f"{lo:.8f},{la:.8f},{h:.3f}" for lo, la, h in zip(g.lon_deg, g.lat_deg,
                                                           g.height_msl_m)))
    ET.ElementTree(root).write(path, encoding="utf-8", xml_declaration=True)

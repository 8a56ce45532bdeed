"""The report's ground-control table: one row per point with its residual (control) or
error (check) in metres e/n/u, from the metrics block gcp.GcpResult.summary() writes."""

from __future__ import annotations

import re

from process.report import _gcp_html

SUMMARY = {"control_points": 2, "check_points": 1, "control_rms_m": 0.0123,
           "check_rms_m": 0.0177, "check_max_m": 0.0177,
           "transform": {"scale": 1.00012, "rotation_deg": 0.0123,
                         "translation_m": [-7.01, 0.32, 0.05]},
           "points": [
               {"name": "gcp1", "check": False, "photos": 4, "error_m": 0.0101,
                "error_enu_m": [0.0099, -0.0012, 0.0015]},
               {"name": "gcp2", "check": False, "photos": 3, "error_m": 0.0141,
                "error_enu_m": [-0.0100, 0.0100, 0.0001]},
               {"name": "chk1", "check": True, "photos": 5, "error_m": 0.0177,
                "error_enu_m": [0.0040, 0.0150, -0.0085]},
               {"name": "chk2", "check": True, "photos": 1, "error_m": None,
                "error_enu_m": None}]}


def test_one_row_per_point_with_its_kind_and_error() -> None:
    page = _gcp_html(SUMMARY)
    rows = re.findall(r"<tr><td>(.*?)</tr>", page)
    assert len(rows) == 4
    cells = [re.sub(r"<[^>]+>", "|", r).strip("|").split("||") for r in rows]
    assert cells[0] == ["gcp1", "control", "4", "0.010", "+0.010", "-0.001", "+0.002"]
    assert cells[2] == ["chk1", "check", "5", "0.018", "+0.004", "+0.015", "-0.009"]
    assert cells[3][:3] == ["chk2", "check", "1"] and "not triangulated" in rows[3]
    assert "residual rms 0.012 m" in page and "rms 0.018 m, worst 0.018 m" in page
    assert "-7.01, +0.32, +0.05 m" in page


def test_no_table_without_control_points() -> None:
    assert _gcp_html(None) == "" and _gcp_html({}) == ""

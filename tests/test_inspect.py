"""`wirescan inspect`: the summary a pilot reads, and the same as JSON."""

from __future__ import annotations

import json
from pathlib import Path

from conftest import run_cli, write_full_log


def test_inspect_json_content(tmp_path: Path) -> None:
    path = tmp_path / "gap.mcap"
    write_full_log(path, photos=5, gap_at=1)  # 3 s link drop after photo 1
    result = run_cli("inspect", "--json", str(path))
    assert result.returncode == 0, result.stderr
    s = json.loads(result.stdout)
    assert s["photos"]["count"] == 5 and s["photos"]["with_capture_record"] == 5
    assert s["photos"]["decoded_ok"] == 5
    assert s["calibration"]["width"] == 320 and s["calibration"]["fy_px"] == 301.0
    assert s["calibration"]["D"] == [-0.1, 0.01, 0.001, -0.002, 0.0]
    assert s["origin"] == {"lat_deg": 43.7201, "lon_deg": 10.4011, "alt_m": 12.0}
    pr = s["priors"]
    assert pr["position_sigma_horizontal_m"] == {"median": 1.5, "worst": 1.5}
    assert pr["position_sigma_vertical_m"] == {"median": 3.0, "worst": 3.0}
    assert pr["attitude_age_ms"]["median"] == 3.1 and pr["fix_age_ms"]["worst"] == 120.0
    topics = {t["topic"]: t for t in s["topics"]}
    # 10 Hz telemetry inside each second, with one 3 s hole: 50 messages over 7.9 s
    assert topics["/mavlink/ATTITUDE"]["count"] == 50
    assert 5.0 < topics["/mavlink/ATTITUDE"]["rate_hz"] < 7.0
    gaps = s["telemetry_gaps"]
    assert len(gaps) == 1
    assert 3.0 < gaps[0]["duration_s"] < 3.2 and 1.8 < gaps[0]["start_s"] < 2.0
    assert 7.5 < s["duration_s"] < 8.5
    assert s["recovery"] == {"recovered": False}
    assert s["events"] == [{"t_s": s["events"][0]["t_s"], "level": "warning",
                            "message": "disk below 1 GB"}]
    assert s["warnings"] == []


def test_inspect_text_for_the_pilot(tmp_path: Path) -> None:
    path = tmp_path / "gap.mcap"
    write_full_log(path, photos=5, gap_at=1)
    out = run_cli("inspect", str(path)).stdout
    assert "file complete" in out
    assert "Photos: 5 (seq 0..4), 5 with pose prior, 5 decode" in out
    assert "Calibration: 320x240 fx 300.0 fy 301.0" in out
    assert "Origin: 43.7201000, 10.4011000, 12.00 m AMSL" in out
    assert "Telemetry gaps > 1 s: 1" in out and "3.1 s silent" in out
    assert "warning disk below 1 GB" in out
    assert "position sigma horiz m" in out

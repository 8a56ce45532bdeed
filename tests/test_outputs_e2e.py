"""`wirescan process` end to end on a simulated flight: every output a utility loads, read
by its own library, and the report in a real browser."""

from __future__ import annotations

import json

import numpy as np
import pytest
from browser import chromium_missing, open_in_chromium
from conftest import SHARED_RUN_TIMEOUT_S, ProcessedRun


@pytest.mark.slow
@pytest.mark.timeout(SHARED_RUN_TIMEOUT_S)
def test_process_drone_3wire_writes_every_output(drone3_processed: ProcessedRun) -> None:
    """The shared run (conftest.drone3_processed: `wirescan process` with --clearance-min 8
    and --mcap on the simulated drone-3wire)."""
    import laspy
    import pycolmap
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    run = drone3_processed
    out, truth = run.out, run.truth
    data = json.loads((out / "reconstruction.json").read_text())
    # what the command prints: one line per wire on stderr, the result's path on stdout
    assert f"{len(data['wires'])} wire(s) -> {out / 'reconstruction.json'}" in run.stdout
    assert sum(line.startswith("wire ") for line in run.stderr.splitlines()) >= 3
    assert len(data["wires"]) >= 3 and data["doubtful_wires"] == []
    for w in data["wires"]:
        assert w["plausibility"]["ok"] and w["catenary"]["sag_sigma_m"] is not None
        # the wires hang 9-11 m over flat ground (truth: lowest 10.0 m, ground ~0.3-1.2 m)
        cl = w["clearance"][0]
        assert cl["surface"] == "SfM points" and 8.0 < cl["min_vertical_m"] < 10.5
        assert 8.0 < w["lowest_point"]["above_ground_m"] < 10.5
        assert cl["violations"] == []  # nothing under this line comes within 8 m
        dense = w["clearance"][1]  # bench/clearance.py: error p95 0.09 m on this scene
        assert dense["surface"] == "dense stereo" and dense["seen_fraction"] > 0.8
        assert 9.0 < dense["min_vertical_m"] < 10.5
    low_true = min(min(p[2] for p in tw["points_enu_m"]) for tw in truth["wires"])
    low = min(w["lowest_point"]["enu_m"][2] for w in data["wires"])
    assert abs(low - low_true) < 0.15
    las = laspy.read(out / "wires.las")
    assert str(las.header.version) == "1.4" and las.header.parse_crs().is_compound
    assert set(np.asarray(las.classification)) == {14}
    model = pycolmap.Reconstruction(str(out / "colmap"))
    assert model.num_images() == len(data["cameras"]) and model.num_points3D() > 1000
    with open(out / "result.mcap", "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        scenes = [m for _, ch, _, m in reader.iter_decoded_messages(topics=["/result/scene"])]
    ids = {e.id for e in scenes[0].entities}
    assert {f"wire/{w['id']}" for w in data["wires"]} <= ids and "sfm_points" in ids
    assert sum(i.startswith("camera/") for i in ids) == len(data["cameras"])
    gj = json.loads((out / "wires.geojson").read_text())
    assert len(gj["features"]) == len(data["wires"])
    assert "EGM96" in gj["features"][0]["properties"]["vertical_datum"]
    if chromium_missing() is None:
        r = open_in_chromium(out / "report.html")
        assert r.console_errors == [] and r.page_errors == [] and r.broken_images == []
        assert r.images == len(truth["photos"])

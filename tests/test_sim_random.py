"""The scene family (`sim world --random SEED`): valid, deterministic draws whose truth is
what the photos show, and the chain's accuracy on a few of them at small image sizes."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from conftest import run_cli

from sim.random_scene import FAMILY, random_draw, random_scene
from sim.render import Renderer
from sim.scene import cap_megapixels, check_scene, scene_from_dict, scene_to_dict
from sim.trajectory import Trajectory
from sim.truth import in_view
from sim.world import build_world, lowest_wire_z
from sim.world_flight import camera_model

DRAWS = range(60)  # cheap: no world is built


@pytest.mark.parametrize("seed", DRAWS)
def test_draw_is_valid_and_deterministic(seed: int) -> None:
    scene, kinds = random_draw(seed)
    assert scene == random_scene(seed) and scene.seed == seed
    check_scene(scene)
    assert scene_from_dict(scene_to_dict(scene)) == scene  # a scene file can hold it
    line, c, s, p = scene.line, scene.camera, scene.survey, scene.priors
    conductors = [w for w in line.wires if w.kind == "conductor"]
    assert 1 <= sum(w.bundle for w in line.wires) <= 12
    assert all(0.008 <= w.diameter_m <= 0.040 for w in conductors)
    assert all(60.0 - 1e-6 <= L <= 450.0 for L in line.span_lengths_m)
    assert all(8.0 <= w.height_m <= 45.0 for w in line.wires)
    assert all(1.0 <= w.sag_m <= 12.0 for w in line.wires)
    assert all(-4.0 <= dz <= 4.0 for dz in line.attachment_offsets_m)
    assert all(w.bundle == 1 or 0.3 <= w.bundle_spacing_m <= 0.45 for w in line.wires)
    assert abs(scene.terrain.slope_along_pct) <= 15.0
    assert 12e6 <= c.width * c.height <= 45.5e6 and -45.0 <= c.tilt_deg <= 45.0
    assert 70 <= c.jpeg_quality <= 95 and 0.2 <= p.attitude_sigma_deg <= 3.0
    if kinds["flight"] == "handheld":
        assert 1.5 <= s.height_m <= 1.9 and s.kind == "handheld"
    elif kinds["flight"] != "crossing":
        assert 10.0 <= abs(s.lateral_m) <= 60.0
    sigma = {"rtk_fixed": (0.01, 0.04), "rtk_float": (0.15, 0.6), "gnss": (1.0, 3.0)}
    lo, hi = sigma[str(kinds["priors"])]
    assert lo <= p.gnss_sigma_h_m <= hi and p.fix == kinds["priors"]


def test_the_draws_cover_the_family() -> None:
    seen: dict[str, set] = {}
    for seed in DRAWS:
        for k, v in random_draw(seed)[1].items():
            seen.setdefault(k, set()).add(v)
    for key in ("arrangement", "flight", "priors", "light"):
        assert seen[key] == set(FAMILY[key if key != "priors" else "priors"].options), key
    assert seen["under"] == set(FAMILY["under_line"].options)
    assert {1, 2, 3} <= seen["circuits"] and seen["shields"] >= {0, 1, 2}
    assert len(seen["bundle"]) >= 3


def test_max_megapixels_keeps_the_field_of_view() -> None:
    scene = random_scene(3)
    small = cap_megapixels(scene, 0.25)
    c0, c1 = scene.camera, small.camera
    assert c1.width * c1.height <= 0.25e6 * 1.01
    assert abs(c1.width / c1.focal_px - c0.width / c0.focal_px) < 1e-3
    assert cap_megapixels(scene, 100.0) == scene


def test_describe_random_prints_every_distribution() -> None:
    result = run_cli("sim", "scenes", "--describe-random")
    assert result.returncode == 0, result.stderr
    for name in FAMILY:
        assert name in result.stdout
    assert "uniform 60 to 450" in result.stdout  # span_m
    assert "rtk_fixed" in result.stdout and "two_layer" in result.stdout


def grey(img: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(img, cv2.COLOR_BGR2GRAY).astype(np.float32)


# a parallel pass, a hand-held walk, an oblique pass, a crossing (looking along the line)
RENDER_SEEDS = [5, 7, 10, 20]


@pytest.mark.parametrize("seed", RENDER_SEEDS)
def test_truth_lands_on_wire_pixels(seed: int) -> None:
    """Projected truth points fall on pixels the wires changed, and 3 px beside the wire
    (across it) nothing changed: at 0.3 MP, where a wire is a faint 1.5 px line."""
    scene = cap_megapixels(random_scene(seed), 0.3)
    world = build_world(scene)
    camera = camera_model(scene)
    traj = Trajectory(world, scene.seed)
    renderer = Renderer(world, camera)
    pose = traj.camera_pose(traj.photo_times_s[len(traj.photo_times_s) // 2])
    diff = np.abs(grey(renderer.render(pose, wires=False)) - grey(renderer.render(pose)))
    on, off, wires_seen = [], [], 0
    for wire in world.wires:
        ok = in_view(camera, pose, wire.points_enu_m)
        uv, _ = camera.project(pose, wire.points_enu_m)
        ok &= camera.in_image(np.nan_to_num(uv, nan=-1e9), margin=-6)
        idx = np.flatnonzero(ok)
        if len(idx) < 20:
            continue
        wires_seen += 1
        pts = uv[idx]
        tangent = np.gradient(pts, axis=0)
        tangent /= np.linalg.norm(tangent, axis=1, keepdims=True) + 1e-12
        normal = np.column_stack([-tangent[:, 1], tangent[:, 0]])
        p = np.round(pts).astype(int)
        on.append(diff[p[:, 1], p[:, 0]])
        # 4 px across every wire: the neighbours of parallel wires (bundles 0.3 m apart)
        # may be there, so the other wires' own pixels are masked by the same projection
        q = np.round(pts + 4 * normal).astype(int)
        off.append(diff[q[:, 1], q[:, 0]])
    assert wires_seen >= 1, "the photo in the middle of the flight sees a wire"
    on_all = np.concatenate(on)
    assert np.mean(on_all > 0.5) > 0.9, f"truth off its wire pixels: {np.mean(on_all > 0.5)}"
    assert np.median(np.concatenate(off)) < np.median(on_all) / 2


def test_objects_under_the_line_stay_below_the_wires() -> None:
    """Forest under the line (seed 3): every tree under it tops out below the lowest wire
    over it by the scene's clearance, and truth.json gives each one with its height."""
    scene = cap_megapixels(random_scene(3), 0.05)
    assert random_draw(3)[1]["under"] == "forest"
    world = build_world(scene)
    under = [t for t in world.trees if t.under_line]
    assert len(under) >= 20
    for t in under:
        top = t.base_enu_m[2] + t.height_m
        assert top <= lowest_wire_z(world, t.base_enu_m[:2], t.crown_radius_m + 1.0) \
            - scene.terrain.min_clearance_m + 1e-6


def test_sim_world_random_writes_log_and_truth(tmp_path: Path) -> None:
    out = tmp_path / "w"
    result = run_cli("sim", "world", "--random", "9", "--max-megapixels", "0.1", "--out",
                     str(out), timeout=300)
    assert result.returncode == 0, result.stderr
    truth = json.loads((out / "truth.json").read_text())
    assert truth["scene"]["name"] == "random-9" and truth["camera"]["width"] <= 400
    assert 5 <= len(truth["photos"]) <= 30
    assert truth["buildings"] and all(b["height_m"] > 0 for b in truth["buildings"])
    assert any(b["under_line"] for b in truth["buildings"])  # seed 9: buildings under it
    for v in truth["vegetation"]:
        assert v["height_m"] > 0 and len(v["top_enu_m"]) == 3
    kinds = {w["kind"] for w in truth["wires"]}
    assert kinds <= {"conductor", "shield"}
    inspect = run_cli("inspect", "--json", str(out / "flight.mcap"))
    assert inspect.returncode == 0, inspect.stderr
    assert json.loads(inspect.stdout)["photos"]["count"] == len(truth["photos"])


@pytest.mark.parametrize("args", [
    ["sim", "autopilot", "--scene", "drone-3wire", "--connect", "udpout:127.0.0.1:9",
     "--speed", "0"],
    ["sim", "fly", "--random", "1", "--out", "OUT", "--speed", "-2"],
    ["sim", "world", "--scene", "EMPTY", "--out", "OUT"],
    ["sim", "replay", "JPEG", "--connect", "udpout:127.0.0.1:9"],
    ["sim", "world", "--random", "1", "--seed", "2", "--out", "OUT"],
    ["sim", "world", "--random", "1", "--max-megapixels", "0", "--out", "OUT"],
    ["sim", "world", "--scene", "drone-3wire", "--out", "FILE"],
])
def test_bad_input_is_one_line_and_exit_2(tmp_path: Path, args: list[str]) -> None:
    (tmp_path / "empty.toml").write_text("")
    _, jpeg = cv2.imencode(".jpg", np.zeros((8, 8, 3), np.uint8))
    (tmp_path / "photo.jpg").write_bytes(jpeg.tobytes())
    (tmp_path / "file").write_text("x")
    subst = {"EMPTY": str(tmp_path / "empty.toml"), "JPEG": str(tmp_path / "photo.jpg"),
             "OUT": str(tmp_path / "out"), "FILE": str(tmp_path / "file")}
    result = run_cli(*[subst.get(a, a) for a in args], timeout=60)
    assert result.returncode == 2, (result.returncode, result.stderr)
    assert len(result.stderr.strip().splitlines()) == 1, result.stderr
    assert "Traceback" not in result.stderr


def _bench():
    path = Path(__file__).resolve().parents[1] / "bench" / "generalise.py"
    spec = importlib.util.spec_from_file_location("generalise", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules["generalise"] = module  # its dataclasses look their module up
    spec.loader.exec_module(module)  # type: ignore[union-attr]
    return module


# The chain on a random seed at 1 MP, the wires as many pixels wide as at full size.
# Measured on the committed pipeline: session 4, seed 24 (parallel pass, RTK fixed, 3 wires
# in >= 3 photos) found 1 of 3, no extra, median 0.125-0.128 m (not repeatable then);
# session 5 (2026-12-16, after the association's pruning and two-sided sweep, seeded and
# single-threaded mapping: the same numbers run after run) 3 of 3 and 1 extra, median
# 0.126 m, 0.078 m after the cameras' common rigid error. Seed 43 (oblique, 24 photos) ran
# past 19 minutes: too slow for the suite. The issue asks >= 95% of the wires, <= 0.1
# extra per flight and a median <= 0.10 m with RTK: the bounds below are what the pipeline
# achieves now (medians about twice), so a change that loses what it finds fails; the
# extra and the gap to the goal are open (issue #11).
E2E = {24: {"found": 3, "extra": 1, "median_m": 0.25, "rel_m": 0.15}}


@pytest.mark.slow
@pytest.mark.parametrize("seed", sorted(E2E))
def test_chain_on_random_seeds(seed: int, tmp_path: Path) -> None:
    bench = _bench()
    row = bench.run_seed(seed, 1.0, 1800.0, tmp_path, keep_wire_px=True)
    print(bench.format_row(row))
    want = E2E[seed]
    assert not row.failure, row.failure
    assert row.found >= want["found"], bench.format_row(row)
    assert row.extra <= want["extra"], bench.format_row(row)
    assert row.median_m is not None and row.median_m <= want["median_m"], bench.format_row(row)
    assert row.rel_median_m is not None and row.rel_median_m <= want["rel_m"]

"""Wire segmentation: against the simulator's exact truth and a real PLD-UAV photo."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from conftest import run_cli, shared_data
from scipy.spatial import cKDTree

from process.seg_eval import best_f1, load_pldm_gt
from process.segment import SegmentationError, SegmentConfig, segment
from sim.render import Renderer
from sim.scene import scene_from_dict
from sim.trajectory import Trajectory
from sim.world import build_world
from sim.world_flight import camera_model

SKY_SCENE = {
    "seed": 5,
    "line": {"start_enu_m": [-60.0, 0.0], "span_lengths_m": [120.0], "pylon_height_m": 22.0,
             "wires": [{"offset_m": 0.0, "height_m": 14.0, "sag_m": 2.5, "diameter_m": 0.03},
                       {"offset_m": 0.0, "height_m": 17.0, "sag_m": 2.5, "diameter_m": 0.03},
                       {"offset_m": 0.0, "height_m": 20.0, "sag_m": 2.5, "diameter_m": 0.03}]},
    "terrain": {"trees": 0, "buildings": 0, "fences": 0, "roads": 0, "clouds": 0.3},
    "camera": {"width": 1800, "height": 1200, "focal_px": 1500.0, "tilt_deg": 16.0},
    "survey": {"kind": "handheld", "height_m": 1.8, "lateral_m": 45.0, "along_start_m": 60.0,
               "along_end_m": 60.0, "wobble_deg": 0.5},
}


@pytest.fixture(scope="module")
def sky_photo():
    scene = scene_from_dict(SKY_SCENE)
    world = build_world(scene)
    camera = camera_model(scene)
    pose = Trajectory(world, 5).camera_pose(3.0)
    renderer = Renderer(world, camera)
    truth = []
    for wire in world.wires:
        uv, front = camera.project(pose, wire.points_enu_m)
        ok = front & camera.in_image(np.nan_to_num(uv, nan=-1e9))
        if ok.sum() > 20:
            truth.append(uv[ok])
    return renderer.render(pose), renderer.render(pose, wires=False), truth


def dense(curve: np.ndarray) -> np.ndarray:
    out = [np.linspace(a, b, int(np.ceil(np.linalg.norm(b - a) / 0.2)) + 1)
           for a, b in zip(curve[:-1], curve[1:])]
    return np.vstack(out)


def test_default_finds_each_wire_within_a_pixel(sky_photo) -> None:
    img, _, truth = sky_photo
    assert len(truth) == 3
    found = segment(img)
    assert found.count == 3 and len(found.wires) == 3
    for true in truth:
        tree = cKDTree(dense(true))
        # the detected wire closest to this true wire
        best = min(found.wires, key=lambda w: np.median(tree.query(w.points_px)[0]))
        d = tree.query(best.points_px)[0]
        assert np.percentile(d, 95) < 1.0, f"curve off truth: p95 {np.percentile(d, 95):.2f} px"
        covered = cKDTree(best.points_px).query(true)[0] < 2.0
        assert covered.mean() > 0.9
        assert best.polarity == -1  # dark against the sky
        assert np.allclose(np.linalg.norm(best.normals, axis=1), 1.0)
        assert 1.0 <= best.width_px <= 6.0


def test_paper_method_tracks_the_wires_on_sky(sky_photo) -> None:
    img, _, truth = sky_photo
    found = segment(img, SegmentConfig(method="paper"))
    for true in truth:
        tree = cKDTree(dense(true))
        near = [w for w in found.wires if np.median(tree.query(w.points_px)[0]) < 2.0]
        assert near, "the paper's tracking follows a near-horizontal wire on clear sky"


def test_photo_without_wire_gives_none(sky_photo) -> None:
    _, bare, _ = sky_photo
    found = segment(bare)
    assert found.wires == [] and found.count == 0
    assert int(found.strength_map().max()) == 0


@pytest.mark.parametrize("seed", [3, 4])
def test_faint_wire_over_quiet_ground_beside_busy_ground(seed: int) -> None:
    """A faint bright wire over a quiet lawn while the other half of the photo is busy
    (gravel, canopy: strong fine texture). The busy half owns the photo's top response
    percentiles, so on the raw response the wire is never a strong point; against its own
    neighbourhood (RidgeConfig.noise_norm) it is. TTPLA 06_5355's sunlit wires over grass
    beside a road were this case."""
    from process.segment_ridge import RidgeConfig

    h, w = 500, 900
    rng = np.random.default_rng(seed)
    tex = cv2.GaussianBlur(rng.normal(0, 1, (h, w)).astype(np.float32), (0, 0), 1.2)
    tex /= tex.std()
    img = np.full((h, w), 90.0, np.float32)
    img[: h // 2] += 25 * tex[: h // 2]  # busy
    img[h // 2:] += 3 * tex[h // 2:]  # quiet
    xs = np.arange(w)
    rows = np.round(320 + 0.08 * xs).astype(int)
    img[rows, xs] += 30  # a 2 px wire, 30 grey levels over the lawn
    img[rows + 1, xs] += 30
    img = np.clip(cv2.GaussianBlur(img, (0, 0), 0.7), 0, 255).astype(np.uint8)

    def on_wire(cfg: RidgeConfig) -> list[float]:
        found = segment(img, SegmentConfig(ridge=cfg)).wires
        return [float(np.mean(np.abs(wi.points_px[:, 1] - (320.5 + 0.08 * wi.points_px[:, 0]))
                               < 2.0)) * wi.length_px / w for wi in found]

    assert on_wire(RidgeConfig(noise_norm=False, classify=False, min_confidence=0.0)) == []
    hits = on_wire(RidgeConfig())  # shipped: local normalisation and the classifier
    assert len(hits) == 1 and hits[0] > 0.95, hits  # measured 1.0 of 900 px, p 0.89


def test_real_pldm_photos_match_their_ground_truth() -> None:
    """Ten PLDM photos (every fifth) as `wirescan segment` reports them (confidence >= 0.5).

    The shipped curve classifier was fitted on PLDM among others: its held-back-fold
    score (ODS F 0.95) is bench/segmentation.py's; this guards against breaking it. One
    photo alone (12) is too few: its broken third wire scores 0.49, just under the bar."""
    PLDM = shared_data("pld-uav-pldm/PLDM")
    names = sorted((p.stem for p in (PLDM / "test").glob("*.jpg")), key=int)[::5]
    default, paper = [], []
    for name in names:
        img = cv2.imread(str(PLDM / f"test/{name}.jpg"))
        gt = load_pldm_gt(str(PLDM / f"test_gt/{name}.mat"))
        default.append((segment(img), gt))
        paper.append((segment(img, SegmentConfig(method="paper")), gt))
    d, p = best_f1(default, np.array([0.0])), best_f1(paper)
    assert d.f1 > 0.85, d  # measured 0.92
    assert d.f1 > p.f1 + 0.3, (d, p)


def test_scoring_is_honest() -> None:
    """Ground truth against itself scores 1; an empty prediction scores 0."""
    from process.seg_eval import match_counts

    gt = np.zeros((100, 100), bool)
    gt[50, 10:90] = True
    assert match_counts(gt, gt) == (80, 80, 80, 80)
    shifted = np.roll(gt, 5, axis=0)  # 5 px > 0.0075 * 141 px: no match
    assert match_counts(shifted, gt)[0] == 0
    assert match_counts(np.zeros_like(gt), gt) == (0, 0, 0, 80)


def test_empty_image_is_an_error() -> None:
    with pytest.raises(SegmentationError, match="empty"):
        segment(np.zeros((0, 0, 3), np.uint8))


def test_segment_command_outputs(tmp_path: Path, sky_photo) -> None:
    img, _, _ = sky_photo
    photo = tmp_path / "span.jpg"
    cv2.imwrite(str(photo), img)
    out = tmp_path / "out"
    result = run_cli("segment", str(photo), "-o", str(out))
    assert result.returncode == 0, result.stderr
    data = json.loads((out / "span.json").read_text())
    assert (data["width"], data["height"], data["count"]) == (1800, 1200, 3)
    wire = data["wires"][0]
    assert set(wire) >= {"id", "confidence", "width_px", "points_px", "normals"}
    assert len(wire["points_px"]) == len(wire["normals"]) > 100
    strength = cv2.imread(str(out / "span.png"), cv2.IMREAD_UNCHANGED)
    assert strength.shape == (1200, 1800) and strength.dtype == np.uint8 and strength.max() > 0
    assert cv2.imread(str(out / "span_overlay.jpg")).shape == (1200, 1800, 3)


@pytest.mark.parametrize("content,words", [(None, "no such file"), (b"", "empty file"),
                                           (b"GIF89a not really", "not an image")])
def test_segment_bad_input_one_line(tmp_path: Path, content, words) -> None:
    path = tmp_path / "bad.jpg"
    if content is not None:
        path.write_bytes(content)
    result = run_cli("segment", str(path), "-o", str(tmp_path / "o"))
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and words in lines[0] and "Traceback" not in result.stderr


def test_a_stub_cut_by_the_frame_is_judged_against_its_run_across_it() -> None:
    """A cable from the top edge to an insulator, 0.10 of the diagonal long: with
    ``border_chord_length`` it is a candidate (0.15 of its vertical run across a 16:9
    frame is 0.074 of the diagonal), without it not (0.15 of the diagonal); the same stub
    away from every border is no candidate either way."""
    from process.segment_ridge import RidgeConfig, segment_ridge

    h, w = 900, 1600
    diag = float(np.hypot(h, w))
    stub = int(0.10 * diag)
    rng = np.random.default_rng(3)
    base = (150 + 20 * np.linspace(0, 1, w)[None, :] + rng.normal(0, 2, (h, w)))
    img = base.copy()
    img[0:stub, 798:801] -= 60  # at the top edge
    img[400:400 + stub, 398:401] -= 60  # inside the frame
    gray = np.clip(img, 0, 255).astype(np.uint8)

    def columns(cfg: RidgeConfig) -> list[float]:
        found = segment_ridge(gray, cfg).wires
        return [float(np.median(wi.points_px[:, 0])) for wi in found
                if np.ptp(wi.points_px[:, 1]) > 0.8 * stub]

    loose = RidgeConfig(min_confidence=0.0, classify=False, border_chord_length=True)
    strict = RidgeConfig(min_confidence=0.0, classify=False)
    found = columns(loose)
    assert any(abs(x - 799) < 3 for x in found), found
    assert not any(abs(x - 399) < 3 for x in found), found
    assert not columns(strict)


def test_a_stub_from_the_frame_is_kept_where_it_ends_at_an_insulator() -> None:
    """With ``border_stub_at_obstacle``, of two stubs from the top edge (0.10 of the
    diagonal) the one that runs into a block wider than it (an insulator) stays a
    candidate, the one that ends on the background (a painted line's end) does not."""
    from process.segment_ridge import RidgeConfig, segment_ridge

    h, w = 900, 1600
    stub = int(0.10 * np.hypot(h, w))
    rng = np.random.default_rng(3)
    img = 150 + 20 * np.linspace(0, 1, w)[None, :] + rng.normal(0, 2, (h, w))
    img[0:stub, 798:801] -= 60
    img[stub:stub + 30, 790:810] -= 60  # the insulator: 20 px wide, as dark as the cable
    img[0:stub, 1198:1201] -= 60  # ends on the background
    gray = np.clip(img, 0, 255).astype(np.uint8)
    cfg = RidgeConfig(min_confidence=0.0, classify=False, border_chord_length=True,
                      border_stub_at_obstacle=True)
    found = [float(np.median(wi.points_px[:, 0])) for wi in segment_ridge(gray, cfg).wires
             if np.ptp(wi.points_px[:, 1]) > 0.8 * stub]
    assert any(abs(x - 799) < 3 for x in found), found
    assert not any(abs(x - 1199) < 3 for x in found), found


def test_border_ends_counts_the_ends_at_the_frame() -> None:
    """A line across the frame has both ends at its border, a dash inside it none, a
    stub from the left edge one of two (``border_ends`` 1, 0, 0.5)."""
    from process.segment_ridge import RidgeConfig, segment_ridge

    h, w = 700, 1200
    rng = np.random.default_rng(2)
    img = 150 + rng.normal(0, 2, (h, w))
    img[99:102, :] -= 60  # across the frame
    img[399:402, 300:900] -= 60  # a dash inside it
    img[599:602, 0:600] -= 60  # from the left edge
    gray = np.clip(img, 0, 255).astype(np.uint8)
    found = segment_ridge(gray, RidgeConfig(min_confidence=0.0, classify=False)).wires
    ends = {round(float(np.median(wi.points_px[:, 1]))): wi.extra["border_ends"]
            for wi in found}
    assert ends.get(100) == 1.0 and ends.get(400) == 0.0 and ends.get(600) == 0.5, ends

"""The curve measurements and the curve classifier behind `default`'s confidence."""

from __future__ import annotations

import cv2
import numpy as np

from process.seg_confidence import FEATURES, fit, load
from process.seg_features import curve_features
from process.segment import SegmentConfig, segment
from process.segment_ridge import RidgeConfig
from process.wires2d import Wire2D, normals_of

H, W = 400, 600


def _ground(seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.clip(120 + rng.normal(0, 4, (H, W)), 0, 255).astype(np.float32)


def _horizontal(y: float, width_px: float, polarity: int = -1) -> Wire2D:
    pts = np.column_stack([np.arange(20, W - 20, 1.0), np.full(W - 40, y)])
    return Wire2D(0, pts, normals_of(pts), 0.5, width_px, polarity)


def _features(img: np.ndarray, wire: Wire2D) -> dict[str, float]:
    gray = np.clip(img, 0, 255).astype(np.uint8)
    return curve_features(gray, cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR), wire, [wire], {})


def test_a_thin_line_is_two_sided_and_a_step_is_not() -> None:
    line = _ground()
    line[199:201] -= 60  # a dark 2 px wire
    line = cv2.GaussianBlur(line, (0, 0), 0.8)
    step = _ground()
    step[200:] += 60  # a kerb: brighter below, the same above
    f_line = _features(line, _horizontal(199.5, 2.0))
    f_step = _features(step, _horizontal(199.5, 2.0))
    assert set(f_line) >= set(FEATURES)
    assert f_line["step_ratio"] < 0.15, f_line
    assert f_step["step_ratio"] > 0.4, f_step
    assert f_line["snr"] > f_step["snr"]


def test_a_painted_stripe_widens_and_has_a_flat_top() -> None:
    paint = _ground(1)
    for x in range(W):  # a bright stripe widening from 6 to 16 px (perspective)
        half = 3 + 5 * x / W
        paint[int(round(200 - half)):int(round(200 + half)), x] += 90
    wire = _ground(1)
    wire[199:202] += 90
    wire = cv2.GaussianBlur(wire, (0, 0), 1.2)
    f_paint = _features(paint, _horizontal(199.5, 11.0, +1))
    f_wire = _features(wire, _horizontal(200.0, 3.0, +1))
    assert f_paint["width_growth"] > 0.5, f_paint
    assert f_wire["width_growth"] < 0.2, f_wire
    assert f_paint["plateau"] > f_wire["plateau"] + 0.2, (f_paint["plateau"], f_wire["plateau"])


def test_fit_recovers_a_known_logistic_model() -> None:
    rng = np.random.default_rng(3)
    x = rng.normal(0, 1, (4000, 2))
    y = (rng.random(4000) < 1 / (1 + np.exp(-(2.0 * x[:, 0] - 1.0 * x[:, 1])))).astype(float)
    rows = [{"a": a, "b": b} for a, b in x]
    model = fit(rows, y, l2=0.1, features=("a", "b"))
    p = model.probability(rows)
    truth = 1 / (1 + np.exp(-(2.0 * x[:, 0] - 1.0 * x[:, 1])))
    assert np.abs(p - truth).mean() < 0.03
    # calibrated: in each probability decile the share of positives matches
    for lo in np.arange(0, 1, 0.2):
        m = (p >= lo) & (p < lo + 0.2)
        assert abs(y[m].mean() - p[m].mean()) < 0.06


def test_shipped_model_says_what_it_was_trained_on() -> None:
    model = load()
    assert model is not None, "process/seg_confidence.json: run bench/segmentation.py --train"
    assert "bench/segmentation.py" in model.meta["by"]
    assert "TTPLA" in model.meta["trained_on"] and model.meta["curves"] > 100
    assert len(model.coef) == 2 * len(model.features) and set(model.features) <= set(FEATURES)


def test_fallback_and_classifier_both_find_dark_wires_on_sky() -> None:
    """Three sagging dark wires on a sky gradient, a photo no model was fitted on."""
    rng = np.random.default_rng(7)
    sky = np.tile(np.linspace(200, 160, H, dtype=np.float32)[:, None], (1, W))
    sky += rng.normal(0, 2, sky.shape).astype(np.float32)
    x = np.arange(W, dtype=np.float32)
    truth = []
    for y0 in (100.0, 200.0, 300.0):
        y = y0 + 40 * ((x - W / 2) / (W / 2)) ** 2
        pts = np.round(np.column_stack([x, y]) * 16).astype(np.int32)
        cv2.polylines(sky, [pts], False, 90.0, 2, cv2.LINE_AA, shift=4)
        truth.append(np.column_stack([x, y]))
    img = cv2.cvtColor(np.clip(sky, 0, 255).astype(np.uint8), cv2.COLOR_GRAY2BGR)
    for classify in (True, False):
        found = segment(img, SegmentConfig(ridge=RidgeConfig(classify=classify))).wires
        assert len(found) == 3, (classify, [w.confidence for w in found])
        for t in truth:
            d = [np.median(np.min(np.linalg.norm(w.points_px[:, None] - t[None, ::4], axis=2),
                                  axis=1)) for w in found]
            assert min(d) < 1.5
        if classify:
            assert min(w.confidence for w in found) > 0.5


def test_the_gap_between_two_painted_lines_is_no_wire_further_out() -> None:
    """A double yellow line's dark gap differs from its painted neighbours like a dark
    wire from the ground; past the paint the road has the gap's own level again."""
    road = _ground(2)
    road[188:196] += 100  # two 8 px stripes, an 8 px gap between them
    road[204:212] += 100
    wire = _ground(2)
    wire[198:202] -= 60
    wire = cv2.GaussianBlur(wire, (0, 0), 1.0)
    f_gap = _features(road, _horizontal(199.5, 8.0, -1))
    f_wire = _features(wire, _horizontal(199.5, 4.0, -1))
    assert f_gap["outer_ratio"] < 0.3, f_gap  # measured 0.09
    assert f_wire["outer_ratio"] > 0.8, f_wire  # measured 1.0


def test_a_thick_cable_on_sky_has_smooth_sides_and_paint_on_asphalt_does_not() -> None:
    """Same width, same contrast: a thick dark cable against a flat sky and a dark painted
    stripe on textured asphalt differ in the texture beside them (``side_texture``), so
    width alone need not count against the cable."""
    sky = np.full((H, W), 200.0, np.float32) + np.random.default_rng(1).normal(0, 0.5, (H, W))
    sky[196:204] -= 120  # an 8 px cable
    rng = np.random.default_rng(2)
    asphalt = 200 + rng.normal(0, 16, (H, W)).astype(np.float32)  # 4.5 grey levels once blurred
    asphalt[196:204] -= 120
    f_cable = _features(cv2.GaussianBlur(sky, (0, 0), 1.0), _horizontal(199.5, 8.0))
    f_paint = _features(cv2.GaussianBlur(asphalt, (0, 0), 1.0), _horizontal(199.5, 8.0))
    assert abs(f_cable["width_rel"] - f_paint["width_rel"]) < 0.2 * f_cable["width_rel"]
    # the sky's spread is the + 1 grey-level floor; asphalt's at least twice that
    assert f_paint["side_texture"] > f_cable["side_texture"] + np.log(2.0)
    assert f_cable["width_cv"] < 0.1


def test_worn_paint_varies_in_width_and_a_cable_does_not() -> None:
    img = _ground()
    cable = img.copy()
    cable[197:203] -= 60
    worn = img.copy()
    for x0 in range(0, W, 40):  # the stripe is 6 px wide, then worn down to 2 px
        worn[197:203, x0:x0 + 20] -= 60
        worn[199:201, x0 + 20:x0 + 40] -= 60
    f_cable = _features(cv2.GaussianBlur(cable, (0, 0), 0.8), _horizontal(199.5, 6.0))
    f_worn = _features(cv2.GaussianBlur(worn, (0, 0), 0.8), _horizontal(199.5, 6.0))
    assert f_worn["width_cv"] > 2 * f_cable["width_cv"] + 0.1


def test_boosted_trees_learn_an_interaction_the_logistic_cannot() -> None:
    """bench/seg_boost.py (the non-linear classifier the bench sets beside the shipped one):
    "thick and smooth-sided = cable, thick and textured = paint" is an interaction; on such a
    pattern (label = sign(a) == sign(b)) the trees must score well on held-out points, and
    the shipped logistic regression (linear and square terms) cannot, which is what
    the comparison is for."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
    from seg_boost import fit_boosted

    rng = np.random.default_rng(3)

    def sample(n: int) -> tuple[list[dict[str, float]], np.ndarray]:
        ab = rng.uniform(-1, 1, (n, 2))
        y = (np.sign(ab[:, 0]) == np.sign(ab[:, 1])).astype(float)
        return [{"a": float(a), "b": float(b), "noise": float(rng.normal())}
                for a, b in ab], y

    rows, y = sample(600)
    test_rows, test_y = sample(400)
    feats = ("a", "b", "noise")
    trees = fit_boosted(rows, y, feats)
    acc_trees = np.mean((trees.probability(test_rows) >= 0.5) == test_y)
    linear = fit(rows, y, 1.0, features=feats)
    acc_linear = np.mean((linear.probability(test_rows) >= 0.5) == test_y)
    assert acc_trees > 0.9, acc_trees
    assert acc_linear < 0.7, acc_linear
    assert trees.probability([]).shape == (0,)

"""The dense surface (process/dense_surface.py) on rendered photos of a forest scene,
with the true cameras, against the simulator's true surface: what stereo sees of the
ground and the trees under the wires, apart from what SfM and the wire fit add."""

from __future__ import annotations

import numpy as np
import pytest
from truth_wires import true_reconstruction

from process.clearance import Surface, wire_clearance
from process.dense_surface import dense_surface
from sim.random_scene import random_scene
from sim.scene import cap_megapixels
from sim.truth_surface import photos_seeing, true_clearance, true_tops

COVERED = 0.75  # a metre whose 2 m cell the stereo covers this much (bench/clearance.py)


@pytest.fixture(scope="module")
def forest(tmp_path_factory):
    """random-22 (forest under a 3-circuit line, seed < 1000) rendered at 1 MP, its
    reconstruction replaced by the truth: true cameras, the true wires seen in the
    photos, and for the disparity bounds (what SfM gives process) 3000 samples of the
    true surface under the line."""
    rec, truth, world, surface, normals = true_reconstruction(
        cap_megapixels(random_scene(22), 1.0), tmp_path_factory.mktemp("dense"))
    return rec, truth, (world, surface, normals), dense_surface(rec)


def _errors(forest):
    """Per wire metre: our clearance minus the truth's (the same true wire, over the dense
    surface and over the true surface), seen by >= 2 true photos, the cell's coverage."""
    rec, truth, (world, surface, normals), ds = forest
    err, seen2, cover = [], [], []
    for w in rec.wires:
        wc = wire_clearance(0, w, Surface("dense", ds.points_enu, photos=ds.photos,
                                          sigma_m=ds.sigma_m, behind_enu_m=ds.behind_enu_m))
        true = true_clearance(wc.points_enu, wc.points_enu, surface)
        tops = true_tops(wc.points_enu, wc.points_enu, surface)
        err.append(wc.vertical_m - true)
        seen2.append(photos_seeing(tops, truth["photos"], truth["camera"], surface,
                                   normals, world=world) >= 2)
        cover.append(wc.cell_coverage)
    e, s2, cov = np.concatenate(err), np.concatenate(seen2), np.concatenate(cover)
    measured = np.isfinite(e) & s2
    print(f"dense vs truth: {measured.sum()} of {s2.sum()} seen metres measured; error p50 "
          f"{np.percentile(np.abs(e[measured]), 50):.3f} p95 "
          f"{np.percentile(np.abs(e[measured]), 95):.3f} m; cell covered >= {COVERED}: "
          f"{np.sum(measured & (cov >= COVERED))}; under by > 1 m "
          f"{np.mean(e[measured] < -1.0):.3f}")
    return e, s2, cov, measured


@pytest.mark.slow
def test_stereo_with_the_true_cameras_against_the_true_surface(forest) -> None:
    """Measured at 1 MP: 1511 of 1977 seen metres (the truth as the renderer draws it:
    crowns' ragged rims, what it paints over; 1609 of 2053 before), error p50 0.087 m,
    p95 1.80 m (2.84 before; crown tops missed), 1.9 % of the metres with a surface made
    up > 1 m over the truth (1.3 % against the old truth; the bound below, 2 %, is close)."""
    _, _, _, ds = forest
    assert ds.pairs_used >= 4 and len(ds.points_enu) > 1000
    assert np.all(ds.photos >= 3)  # kept where two pairs agree: three photos at least
    e, s2, _, measured = _errors(forest)
    assert s2.sum() > 1000  # the flight sees most of the corridor (18 wires, 2 spans)
    # stereo measures more than 60 % of the metres the photos see (79 % measured)
    assert measured.sum() > 0.6 * s2.sum()
    # half of the metres within 0.3 m: where the top is ground or a crown stereo found
    assert np.percentile(np.abs(e[measured]), 50) < 0.3
    # no obstacle made up: a surface more than 1 m over the truth (what would raise a
    # false violation) on under 2 % of the metres
    assert np.mean(e[measured] < -1.0) < 0.02


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="issue 15's 0.3 m p95 over vegetation is not met: "
                   "stereo misses crown tops (p95 1.80 m; pairs chosen on the ground, "
                   "one pair's find dropped by the two-pair check, silhouettes)")
def test_clearance_p95_within_0_3_m_where_seen_by_two_photos(forest) -> None:
    e, _, _, measured = _errors(forest)
    assert np.percentile(np.abs(e[measured]), 95) <= 0.3


def test_hidden_depth_at_a_silhouette_only() -> None:
    """A disc (disparity 30 px) before a far background (10 px) on a plane running on
    (the ground: disparity growing down the rows): the disc's top rows may hide the
    depth step to the background behind them, at most the disc's half width; its
    inside and the running plane hide nothing."""
    from process.dense_surface import hidden_depth_m

    f_px, base_m = 800.0, 20.0
    rows = np.arange(200, dtype=np.float32)[:, None]
    disp = np.repeat(10.0 + 0.05 * rows, 300, axis=1).astype(np.float32)
    yy, xx = np.mgrid[:200, :300]
    disc = (yy - 100) ** 2 + (xx - 150) ** 2 <= 40 ** 2
    disp[disc] = 30.0
    hidden, silhouette = hidden_depth_m(disp, 5.0, f_px, base_m)
    assert silhouette[61:64, 150].all() and not silhouette[90:110, 140:160].any()
    z_disc = f_px * base_m / 30.0
    half_width_m = 40 * z_disc / f_px  # a row near the top is ~80 px wide a few rows down
    top = hidden[61:64, 150]
    step = f_px * base_m / (10.0 + 0.05 * 58) - z_disc
    assert np.all(top > 0.5 * min(step, half_width_m))
    assert np.all(top <= min(step, half_width_m) + 1e-3)
    assert np.all(hidden[90:110, 140:160] == 0)  # inside the disc
    assert np.all(hidden[150:, :50] == 0) and np.all(hidden[:30, :] == 0)  # the plane


def test_the_corridor_projected_and_banded_covers_every_point_in_it() -> None:
    """The rectified pixels matched (the corridor's projection, in bands) hold every point
    of the corridor's volume (6 m to either side of a wire, from the ground to the wire)
    in view, and leave out the sky above and the far ground beyond it; each band's search
    reaches the disparity of the nearest corridor point it holds."""
    import cv2

    from process.dense_surface import (
        CORRIDOR_M,
        MASK_MARGIN_PX,
        MAX_BASE_RATIO,
        _bands,
        _rectify,
        _to_rectified,
        corridor,
        corridor_in_image,
    )

    size = (1000, 700)
    K = np.array([[800.0, 0, 500], [0, 800.0, 350], [0, 0, 1]])
    D = np.zeros(5)
    # a camera 30 m south of an east-west wire at 10 m over flat ground, 20 m up, looking
    # north and 15 deg down; a second 6 m east of it
    tilt = np.radians(15.0)
    R = np.column_stack([[1.0, 0, 0], [0, -np.sin(tilt), -np.cos(tilt)],
                         [0, np.cos(tilt), -np.sin(tilt)]])  # camera -> enu: x east, y down
    Rw = {0: R, 1: R}
    cw = {0: np.array([0.0, -30.0, 20.0]), 1: np.array([6.0, -30.0, 20.0])}
    x = np.arange(-40.0, 40.01, 0.5)
    wire = np.column_stack([x, np.zeros_like(x), np.full_like(x, 10.0)])
    ground = np.column_stack([np.random.default_rng(0).uniform(-50, 50, (500, 2)),
                              np.zeros(500)])
    corr = corridor([wire], ground)
    a, _, r1, _, P1, _, _, base = _rectify(0, 1, Rw, cw, K, D, size)
    core, stretches = corridor_in_image(corr, Rw[a], cw[a], r1, P1, size)
    grown = cv2.dilate(core, np.ones((2 * MASK_MARGIN_PX + 1,) * 2, np.uint8))
    rng = np.random.default_rng(1)
    inside = np.column_stack([rng.uniform(-38, 38, 3000), rng.uniform(-CORRIDOR_M, CORRIDOR_M,
                                                                      3000),
                              rng.uniform(0, 10, 3000)])
    u, v, z = _to_rectified(inside, Rw[a], cw[a], r1, P1)
    seen = (z > 0) & (u >= 0) & (u < size[0] - 1) & (v >= 0) & (v < size[1] - 1)
    assert seen.sum() > 1000
    assert np.all(core[np.rint(v[seen]).astype(int), np.rint(u[seen]).astype(int)] > 0)
    # the sky 12 m over the wire is not matched (the far ground seen through the air over
    # the corridor is: 3D drops it)
    sky = np.column_stack([x, np.zeros_like(x), np.full_like(x, 22.0)])
    su, sv, sz = _to_rectified(sky, Rw[a], cw[a], r1, P1)
    ok = (sz > 0) & (su >= 0) & (su < size[0] - 1) & (sv >= 0) & (sv < size[1] - 1)
    assert ok.sum() > 20
    assert not np.any(grown[np.rint(sv[ok]).astype(int), np.rint(su[ok]).astype(int)])
    bands = _bands(grown, stretches, float(P1[0, 0]) * base, base / MAX_BASE_RATIO)
    covered = np.zeros_like(grown, bool)
    for r0, r1_, c0, c1, num_d in bands:
        covered[r0:r1_, c0:c1] = True
        rows_z = inside[seen][(np.rint(v[seen]) >= r0) & (np.rint(v[seen]) < r1_)]
        if len(rows_z):  # the band's search reaches its nearest corridor point's disparity
            zr = _to_rectified(rows_z, Rw[a], cw[a], r1, P1)[2]
            assert num_d >= float(P1[0, 0]) * base / zr.min()
    assert np.all(covered[grown > 0])
    # the bands match well under the whole rectified image (the corridor: ~half of it)
    assert covered.mean() < 0.7


def test_a_parallel_wire_is_removed_and_a_crown_close_under_the_wire_kept() -> None:
    """The exclusion (_not_wires_or_supports): stereo points on a second, unreconstructed
    conductor 1.5 m beside the wire (outside its 1 m tube) are a line parallel to it and
    go; a crown whose top is 1.2 m under the wire (a real violation) stays whole, as
    does the ground. Fails if the exclusion swallows an obstacle close under the wire."""
    from process.dense_surface import VOXEL_M, _not_wires_or_supports

    s = np.arange(-30.0, 30.0, 0.5)
    wire = np.column_stack([s, np.zeros_like(s), np.full_like(s, 12.0)])
    rng = np.random.default_rng(3)
    xs = np.arange(-20.0, 20.0, VOXEL_M)
    other = np.column_stack([xs, np.full_like(xs, 1.5), np.full_like(xs, 11.8)])
    other += rng.normal(0, 0.03, other.shape)  # a voxel's scatter
    g = np.arange(-10.0, 10.0, VOXEL_M)
    gx, gy = np.meshgrid(g, g)
    ground = np.column_stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)])
    # a crown: a half sphere of 3 m radius, its top 1.2 m under the wire
    th, ph = np.meshgrid(np.linspace(0, 2 * np.pi, 60), np.linspace(0, np.pi / 2, 20))
    crown = np.column_stack([5 + 3 * np.cos(th.ravel()) * np.cos(ph.ravel()),
                             0.3 + 3 * np.sin(th.ravel()) * np.cos(ph.ravel()),
                             7.8 + 3 * np.sin(ph.ravel())])
    pts = np.vstack([other, ground, crown])
    keep = _not_wires_or_supports(pts, [wire])
    n1, n2 = len(other), len(other) + len(ground)
    assert keep[:n1].mean() < 0.1  # the other conductor's points are not the surface
    assert keep[n1:n2].all()
    assert keep[n2:].all()
    top = crown[np.argmax(crown[:, 2])]
    assert 12.0 - top[2] == pytest.approx(1.2, abs=0.01)

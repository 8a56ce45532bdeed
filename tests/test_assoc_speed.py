"""The association's compiled pair agreements (process/sorted_nearest.py) give what the
k-d trees gave, to the bit, and so the association's result is unchanged by them.

The reference here is the tree-based measurement the association used before (one
cKDTree per cast curve, ``associate._pair_cost``), computed pair by pair. A kernel that
missed a nearest point, took one point too many into the overlap or rounded a median
differently changes a pair's agreement, then the groups' starting planes (the offsets
are means of these agreements over each group's pairs), and fails here."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree
from test_associate import photos

from process import associate as A
from process.problem import State
from process.sorted_nearest import CurveRays, SortedCasts
from process.wires2d import Wire2D, normals_of


def _tree_median(sz_a: np.ndarray, sz_b: np.ndarray, need: float) -> float:
    """The median nearest distance (m) as ``_pair_cost`` measures it, with the trees."""
    if A._overlap(sz_a, sz_b) < need:
        return np.inf
    lo = max(sz_a[:, 0].min(), sz_b[:, 0].min())
    hi = min(sz_a[:, 0].max(), sz_b[:, 0].max())
    ia = np.flatnonzero((sz_a[:, 0] >= lo) & (sz_a[:, 0] <= hi))
    ib = np.flatnonzero((sz_b[:, 0] >= lo) & (sz_b[:, 0] <= hi))
    if len(ia) < 3 or len(ib) < 3:
        return np.inf
    da, _ = cKDTree(sz_b).query(sz_a[ia])
    db, _ = cKDTree(sz_a).query(sz_b[ib])
    return float(np.median(np.concatenate([da, db])))


def _curves_on_a_plane(rng: np.random.Generator, n: int) -> list[np.ndarray]:
    """Cast-curve-like point sets: sagging runs along s at nearby heights, in any order,
    some with repeated s (a vertical stretch), some repeated points, some short."""
    out = []
    for _ in range(n):
        m = int(rng.integers(2, 260))
        s0 = rng.uniform(-40, 10)
        s = s0 + np.sort(rng.uniform(0, rng.uniform(1, 60), m))
        z = 20 + rng.normal(0, 0.3) + 0.002 * (s - s0) ** 2 + rng.normal(0, 0.02, m)
        if rng.random() < 0.3:  # a vertical stretch: one s, many heights
            k = int(rng.integers(0, m))
            s[k:k + 10] = s[k]
        if rng.random() < 0.2:
            s[-5:], z[-5:] = s[-6], z[-6]  # repeated points
        p = np.column_stack([s, z])
        out.append(p[rng.permutation(m)])  # a cast curve is not sorted along s
    return out


def test_sorted_medians_equal_the_tree_medians() -> None:
    rng = np.random.default_rng(3)
    sz = _curves_on_a_plane(rng, 60)
    sc = SortedCasts(sz)
    ea, eb = np.triu_indices(len(sz), 1)
    for need in (1e-12, 0.15):
        got = sc.medians(ea, eb, need)
        want = np.array([_tree_median(sz[a], sz[b], need) for a, b in zip(ea, eb)])
        assert np.isfinite(want).sum() > 200  # the test measures pairs, not only infs
        assert np.array_equal(got, want)


def test_compiled_casts_equal_the_world_rays_casts() -> None:
    """``CurveRays.pair_px`` (cast and measured in the kernel) against ``_WorldRays.on``
    and ``_pair_cost`` with trees, on drone-3wire's projected curves, at planes from 2 m
    ahead to far behind the wires, and behind the cameras (no ray meets them)."""
    cam, poses, segs, _, _ = photos("drone-3wire", noise_px=0.3)
    curves = A.sample_curves(segs, cam, A.AssociationConfig())
    seqs = sorted(poses)
    state = State(np.array([poses[s].R_enu_camera for s in seqs]),
                  np.array([poses[s].position_enu_m for s in seqs]),
                  A.initial_normal([poses[s] for s in seqs]), np.zeros(1))
    rays = [A._WorldRays(state, seqs.index(cv.seq), cv.rays) for cv in curves]
    base = float(np.mean(state.c @ state.normal))
    rng = np.random.default_rng(0)
    a = rng.integers(0, len(curves), 400)
    b = rng.integers(0, len(curves), 400)
    offsets = base + np.concatenate([rng.uniform(2.0, 80.0, 380), -rng.uniform(1, 50, 20)])
    cfg = A.AssociationConfig()
    need = max(cfg.min_overlap, 1e-12)
    got = CurveRays(rays).pair_px(a, b, offsets, cam.focal_px, need)
    want = np.array([A._cast_pair_cost(rays[i], rays[j], float(o), cam, cfg, False)
                     for i, j, o in zip(a, b, offsets)])
    assert np.isfinite(want).sum() > 100
    assert np.isinf(want[-20:]).all()
    assert np.array_equal(got, want)


def _with_trees(monkeypatch) -> None:
    """Make the association measure every pair with the trees, pair by pair."""
    def medians(self, ea, eb, need):
        pts = [np.column_stack([self.s[s:s + n], self.z[s:s + n]])
               for s, n in zip(self.start, self.count)]
        return np.array([_tree_median(pts[a], pts[b], need) for a, b in zip(ea, eb)])

    init = CurveRays.__init__

    def keep_rays(self, rays):
        init(self, rays)
        self.rays = rays

    def pair_px(self, a, b, offsets, focal_px, need):
        cam = type("Cam", (), {"focal_px": focal_px})()
        cfg = A.AssociationConfig(min_overlap=need)
        return np.array([A._cast_pair_cost(self.rays[i], self.rays[j], float(o), cam, cfg,
                                           False) for i, j, o in zip(a, b, offsets)])

    monkeypatch.setattr(SortedCasts, "medians", medians)
    monkeypatch.setattr(CurveRays, "__init__", keep_rays)
    monkeypatch.setattr(CurveRays, "pair_px", pair_px)


def _result(a: A.Association) -> tuple:
    return (sorted(sorted((c.seq, c.wire2d_id, len(c.px)) for c in g) for g in a.groups),
            sorted(a.offsets), sorted((c.seq, c.wire2d_id) for c in a.rejected),
            sorted((c.seq, c.wire2d_id, g, h, o, x) for c, g, h, o, x in a.ambiguous),
            a.pairs_measured)


@pytest.mark.parametrize("case", ["drone-3wire", "handheld-6wire"])
def test_the_association_is_what_the_trees_give(case: str, monkeypatch) -> None:
    """drone-3wire with clutter (curves that fit no wire), and handheld-6wire (the paper's
    two layers of three): groups, starting planes (to the bit), curves left out and
    ambiguities as with the trees. (Both are passes: a flight that crosses the planes
    measures with the trees anyway.)"""
    if case == "drone-3wire":
        cam, poses, segs, _, _ = photos("drone-3wire", noise_px=0.5, seed=4)
        rng = np.random.default_rng(1)
        for seq in list(segs)[::3]:
            x = np.linspace(rng.uniform(0, 800), rng.uniform(1200, 2300), 200)
            y = rng.uniform(200, 1400) + 0.0001 * (x - 1200) ** 2
            pts = np.column_stack([x, y])
            segs[seq].wires.append(Wire2D(90 + seq, pts, normals_of(pts), 0.3, 2.0))
    else:
        cam, poses, segs, _, _ = photos("handheld-6wire", noise_px=0.3)
    curves = A.sample_curves(segs, cam, A.AssociationConfig())
    fast = A.associate(curves, poses, cam, None)
    _with_trees(monkeypatch)
    slow = A.associate(curves, poses, cam, None)
    assert len(fast.groups) >= 3
    assert _result(fast) == _result(slow)

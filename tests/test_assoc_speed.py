"""The association's compiled pair agreements (process/sorted_nearest.py) give what the
k-d trees gave, to the bit, and so the association's result is unchanged by them.

The reference here is the tree-based measurement the association used until session 9
(one cKDTree per cast curve, ``associate._pair_cost``, kept here as ``_tree_pair_px``),
computed pair by pair. A kernel that
missed a nearest point, took one point too many into the overlap or rounded a median
differently changes a pair's agreement, then the groups' starting planes (the offsets
are means of these agreements over each group's pairs), and fails here."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from scipy.spatial import cKDTree
from test_associate import photos, random_photos

from process import associate as A
from process.problem import State
from process.sorted_nearest import CurveRays, SortedCasts
from process.wires2d import Wire2D, normals_of


def _common_stretch(sz_a: np.ndarray, sz_b: np.ndarray, need: float):
    """(ia, ib): each cast's points within both casts' extent along s, as the trees'
    code took them; None where they overlap by less than ``need`` or < 3 points each."""
    if A._overlap(sz_a, sz_b) < need:
        return None
    lo = max(sz_a[:, 0].min(), sz_b[:, 0].min())
    hi = min(sz_a[:, 0].max(), sz_b[:, 0].max())
    ia = np.flatnonzero((sz_a[:, 0] >= lo) & (sz_a[:, 0] <= hi))
    ib = np.flatnonzero((sz_b[:, 0] >= lo) & (sz_b[:, 0] <= hi))
    return None if len(ia) < 3 or len(ib) < 3 else (ia, ib)


def _tree_median(sz_a: np.ndarray, sz_b: np.ndarray, need: float) -> float:
    """The median nearest distance (m) as the trees measured it."""
    stretch = _common_stretch(sz_a, sz_b, need)
    if stretch is None:
        return np.inf
    ia, ib = stretch
    da, _ = cKDTree(sz_b).query(sz_a[ia])
    db, _ = cKDTree(sz_a).query(sz_b[ib])
    return float(np.median(np.concatenate([da, db])))


def _px(c, idx: np.ndarray, d_sz: np.ndarray) -> np.ndarray:
    """What ``_Cast.px`` gave: px of in-plane displacements across each ray."""
    v = d_sz[:, :1] * c.along[None] + d_sz[:, 1:] * np.array([0.0, 0.0, 1.0])[None]
    u = c.u[idx]
    dot = np.einsum("ij,ij->i", v, u)
    return c.k[idx] * np.sqrt(np.maximum(np.einsum("ij,ij->i", v, v) - dot * dot, 0.0))


def _tree_pair_px(ca, cb, need: float) -> float:
    """A pair of casts' agreement (px) as ``associate._pair_cost`` measured it."""
    if ca is None or cb is None:
        return np.inf
    sz_a, sz_b = ca.sz, cb.sz
    if ca.at_depth is not None and cb.at_depth is not None:
        return _tree_median(sz_a, sz_b, need) * 0.5 * (ca.at_depth + cb.at_depth)
    stretch = _common_stretch(sz_a, sz_b, need)
    if stretch is None:
        return np.inf
    ia, ib = stretch
    _, na = cKDTree(sz_b).query(sz_a[ia])
    _, nb = cKDTree(sz_a).query(sz_b[ib])
    return float(np.median(np.concatenate([_px(ca, ia, sz_b[na] - sz_a[ia]),
                                           _px(cb, ib, sz_a[nb] - sz_b[ib])])))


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


@pytest.mark.parametrize("grazing", [False, True])
def test_compiled_casts_equal_the_world_rays_casts(grazing: bool) -> None:
    """``CurveRays.pair_px`` (cast and measured in the kernel) against ``_WorldRays.on``
    and the trees, on drone-3wire's projected curves, at planes from 2 m ahead to far
    behind the wires, and behind the cameras (no ray meets them); per pair and all on
    one plane. Px across the rays (``grazing``) to 1e-12: its 3-term sums follow NumPy's
    einsum, whose order may differ on another CPU."""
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
    need = max(A.AssociationConfig().min_overlap, 1e-12)
    world = CurveRays(rays, grazing)

    def want(offs) -> np.ndarray:
        return np.array([_tree_pair_px(rays[i].on(float(o), cam.focal_px, grazing),
                                       rays[j].on(float(o), cam.focal_px, grazing), need)
                         for i, j, o in zip(a, b, offs)])

    one_plane = np.full(len(a), base + 35.0)  # the wires lie ~35 m off
    for offs in (offsets, one_plane):
        got, ref = world.pair_px(a, b, offs, cam.focal_px, need), want(offs)
        assert np.isfinite(ref).sum() > 100
        if grazing:
            np.testing.assert_allclose(got, ref, rtol=1e-12)
        else:
            assert np.array_equal(got, ref)
    assert np.isinf(want(offsets)[-20:]).all()


def _with_trees(monkeypatch) -> None:
    """Make the association measure every pair with the trees, pair by pair."""
    def medians(self, ea, eb, need):
        casts = [SimpleNamespace(
            sz=np.column_stack([self.s[s:s + n], self.z[s:s + n]]), at_depth=None,
            along=self.along, u=self.u[:, s:s + n].T, k=self.k[s:s + n])
            for s, n in zip(self.start, self.count)]
        if not self.grazing:  # in m: the pass's px per m is applied outside
            return np.array([_tree_median(casts[a].sz, casts[b].sz, need)
                             for a, b in zip(ea, eb)])
        return np.array([_tree_pair_px(casts[a], casts[b], need) for a, b in zip(ea, eb)])

    init = CurveRays.__init__

    def keep_rays(self, rays, grazing=False):
        init(self, rays, grazing)
        self.rays = rays

    def pair_px(self, a, b, offsets, focal_px, need):
        return np.array([_tree_pair_px(self.rays[i].on(float(o), focal_px, self.grazing),
                                       self.rays[j].on(float(o), focal_px, self.grazing),
                                       need) for i, j, o in zip(a, b, offsets)])

    monkeypatch.setattr(SortedCasts, "medians", medians)
    monkeypatch.setattr(CurveRays, "__init__", keep_rays)
    monkeypatch.setattr(CurveRays, "pair_px", pair_px)


def _result(a: A.Association) -> tuple:
    return (sorted(sorted((c.seq, c.wire2d_id, len(c.px)) for c in g) for g in a.groups),
            sorted(a.offsets), sorted((c.seq, c.wire2d_id) for c in a.rejected),
            sorted((c.seq, c.wire2d_id, g, h, round(o, 9), round(x, 9))
                   for c, g, h, o, x in a.ambiguous),
            a.pairs_measured)


@pytest.mark.parametrize("case", ["drone-3wire", "handheld-6wire", "random-5"])
def test_the_association_is_what_the_trees_give(case: str, monkeypatch) -> None:
    """drone-3wire with clutter (curves that fit no wire), handheld-6wire (the paper's
    two layers of three), and photos 3-8 of random-5 (three wires crossing in the image;
    these cameras straddle the planes: px across the rays): groups, starting planes,
    curves left out and ambiguities as with the trees (to the bit on a pass)."""
    if case == "drone-3wire":
        cam, poses, segs, _, _ = photos("drone-3wire", noise_px=0.5, seed=4)
        rng = np.random.default_rng(1)
        for seq in list(segs)[::3]:
            x = np.linspace(rng.uniform(0, 800), rng.uniform(1200, 2300), 200)
            y = rng.uniform(200, 1400) + 0.0001 * (x - 1200) ** 2
            pts = np.column_stack([x, y])
            segs[seq].wires.append(Wire2D(90 + seq, pts, normals_of(pts), 0.3, 2.0))
    elif case == "handheld-6wire":
        cam, poses, segs, _, _ = photos("handheld-6wire", noise_px=0.3)
    else:
        cam, poses, segs, _, _ = random_photos(5, 1.0)
        poses = {s: p for s, p in poses.items() if 3 <= s <= 8}
        segs = {s: w for s, w in segs.items() if 3 <= s <= 8}
    curves = A.sample_curves(segs, cam, A.AssociationConfig())
    fast = A.associate(curves, poses, cam, None)
    _with_trees(monkeypatch)
    slow = A.associate(curves, poses, cam, None)
    assert len(fast.groups) >= 3
    if case == "random-5":  # px across the rays: see test_compiled_casts_equal_...
        assert _result(fast)[2:] == _result(slow)[2:]
        assert _result(fast)[0] == _result(slow)[0]
        np.testing.assert_allclose(_result(fast)[1], _result(slow)[1], rtol=0, atol=1e-9)
        return
    assert _result(fast) == _result(slow)

"""Pair agreements of cast curves, many pairs at a time, compiled (numba).

The association measures a pair of curves cast on a plane by the median, over the points
of each that lie within both curves' extent along the wire, of the in-plane distance to
the other curve's nearest point (``associate._pair_cost``). Done pair by pair with a
k-d tree per cast curve, that was most of the association's time (corridor-30, 30
photos, 345 curves: 196 k pair medians at ~260 us each, nearly all of it the trees'
and NumPy's per-call overhead on ~230 points). Here each cast curve is sorted along
the wire (s), and a point's nearest neighbour is searched from its place in the other
curve's order outwards each way until the gap in s alone is no smaller than the best
distance found: exact (a point further out along s is no nearer). The distances are
computed as the trees compute them (the squared components summed, then the square
root; no fused multiply-add, no fast-math), so each median is the one the trees gave,
to the bit (checked on the replays of corridor-30, drone-3wire and tuning seeds: every
pair's cost equal).
"""

from __future__ import annotations

import numpy as np
from numba import njit


class SortedCasts:
    """Cast curves (each an (n, 2) array of in-plane (s, z), m) sorted along s and
    concatenated: curve ``e`` holds ``s[start[e]:start[e] + count[e]]``."""

    def __init__(self, sz_list: list[np.ndarray]) -> None:
        self.count = np.array([len(sz) for sz in sz_list], np.int64)
        self.start = (np.cumsum(self.count) - self.count).astype(np.int64)
        s = [sz[np.argsort(sz[:, 0], kind="stable")] for sz in sz_list]
        both = np.concatenate(s) if s else np.zeros((0, 2))
        self.s = np.ascontiguousarray(both[:, 0])
        self.z = np.ascontiguousarray(both[:, 1])

    def medians(self, ea: np.ndarray, eb: np.ndarray, need_overlap: float) -> np.ndarray:
        """For each pair of curves (``ea[p]``, ``eb[p]``): the median nearest distance (m)
        over the points of each within both curves' extent along s; inf where they overlap
        along s by less than ``need_overlap`` of the shorter (as ``associate._overlap``)
        or either has fewer than 3 points there."""
        out = np.full(len(ea), np.inf)
        _pair_medians(self.s, self.z, self.start, self.count,
                      np.asarray(ea, np.int64), np.asarray(eb, np.int64),
                      float(need_overlap), out)
        return out


class CurveRays:
    """The association's curves' rays in the world (``associate._WorldRays``),
    concatenated, to be cast on a plane of the common normal inside the kernel."""

    def __init__(self, rays: list) -> None:
        count = np.array([len(r.dn) for r in rays], np.int64)
        self.start = (np.cumsum(count) - count).astype(np.int64)
        self.count = count
        self.dn = np.concatenate([r.dn for r in rays]) if rays else np.zeros(0)
        # d @ along over all rays (a row's product does not depend on the rows beside
        # it, checked: _WorldRays.on takes it of the rays in front only)
        self.d_along = np.concatenate([r.d @ r.along for r in rays]) if rays else np.zeros(0)
        self.d_up = np.concatenate([r.d[:, 2] for r in rays]) if rays else np.zeros(0)
        self.c_n = np.array([r.c_n for r in rays], float)
        self.c_s = np.array([r.c_sz[0] for r in rays], float)
        self.c_z = np.array([r.c_sz[1] for r in rays], float)

    def pair_px(self, a: np.ndarray, b: np.ndarray, offsets: np.ndarray, focal_px: float,
                need_overlap: float) -> np.ndarray:
        """Each pair's agreement (px) with both curves cast on the plane at its offset:
        ``associate._pair_cost`` of two ``_WorldRays.on`` casts of a pass (px per m at
        the plane's distance); inf where either misses the plane."""
        a, b = np.asarray(a, np.int64), np.asarray(b, np.int64)
        offsets = np.asarray(offsets, float)
        out = np.full(len(a), np.inf)
        if len(a) > 1 and np.all(offsets == offsets[0]):  # one plane: each curve cast once
            on = np.unique(np.concatenate([a, b]))
            entry = np.full(len(self.count), -1, np.int64)
            entry[on] = np.arange(len(on))
            sz = [np.column_stack(self.cast(i, float(offsets[0]))) for i in on.tolist()]
            med = SortedCasts(sz).medians(entry[a], entry[b], need_overlap)
            at = np.array([focal_px / max(abs(float(offsets[0]) - self.c_n[i]), 1e-6)
                           for i in on.tolist()])
            ok = np.array([len(c) >= 2 for c in sz])
            fine = ok[entry[a]] & ok[entry[b]]
            out[fine] = (med * 0.5 * (at[entry[a]] + at[entry[b]]))[fine]
            return out
        _cast_pair_px(self.dn, self.d_along, self.d_up, self.start, self.count, self.c_n,
                      self.c_s, self.c_z, a, b, offsets, float(focal_px), float(need_overlap),
                      out)
        return out

    def cast(self, i: int, offset: float) -> tuple[np.ndarray, np.ndarray]:
        """Curve ``i``'s in-plane (s, z) on the plane at ``offset``, sorted along s."""
        n = int(self.count[i])
        s_out, z_out = np.empty(n), np.empty(n)
        m, _ = _cast_sorted(self.dn, self.d_along, self.d_up, self.start[i],
                            self.start[i] + n, self.c_n[i], self.c_s[i], self.c_z[i],
                            offset, s_out, z_out)
        return s_out[:m], z_out[:m]


@njit(cache=True, nogil=True, error_model="numpy")
def _first_at_least(s, lo, hi, x):
    """First index in [lo, hi) with s >= x (hi if none); s sorted."""
    while lo < hi:
        mid = (lo + hi) // 2
        if s[mid] < x:
            lo = mid + 1
        else:
            hi = mid
    return lo


@njit(cache=True, nogil=True, error_model="numpy")
def _first_above(s, lo, hi, x):
    """First index in [lo, hi) with s > x (hi if none); s sorted."""
    while lo < hi:
        mid = (lo + hi) // 2
        if s[mid] <= x:
            lo = mid + 1
        else:
            hi = mid
    return lo


@njit(cache=True, nogil=True, error_model="numpy")
def _nearest_sq(qs, qz, s, z, lo, hi):
    """Squared distance from (qs, qz) to the nearest of the points [lo, hi)."""
    pos = _first_at_least(s, lo, hi, qs)
    best = np.inf
    j = pos - 1
    while j >= lo:
        ds = qs - s[j]
        ds2 = ds * ds
        # further out along s only further: fl(a + b) >= a for b >= 0, so no point past
        # one whose gap in s alone is no smaller than the best can be nearer
        if not ds2 < best:
            break
        dz = qz - z[j]
        best = min(best, ds2 + dz * dz)
        j -= 1
    j = pos
    while j < hi:
        ds = qs - s[j]
        ds2 = ds * ds
        if not ds2 < best:
            break
        dz = qz - z[j]
        best = min(best, ds2 + dz * dz)
        j += 1
    return best


@njit(cache=True, nogil=True, error_model="numpy")
def _median_nearest(s, z, la, ha, lb, hb, need, buf):
    """The median nearest distance of two sorted curves [la, ha) and [lb, hb) over the
    points of each within both extents along s (inf as ``SortedCasts.medians``)."""
    if ha - la < 1 or hb - lb < 1:
        return np.inf
    lo = max(s[la], s[lb])
    hi = min(s[ha - 1], s[hb - 1])
    shorter = max(min(s[ha - 1] - s[la], s[hb - 1] - s[lb]), 1e-9)
    if not max(0.0, hi - lo) / shorter >= need:
        return np.inf
    a0, a1 = _first_at_least(s, la, ha, lo), _first_above(s, la, ha, hi)
    b0, b1 = _first_at_least(s, lb, hb, lo), _first_above(s, lb, hb, hi)
    if a1 - a0 < 3 or b1 - b0 < 3:
        return np.inf
    m = 0
    for i in range(a0, a1):
        buf[m] = np.sqrt(_nearest_sq(s[i], z[i], s, z, lb, hb))
        m += 1
    for i in range(b0, b1):
        buf[m] = np.sqrt(_nearest_sq(s[i], z[i], s, z, la, ha))
        m += 1
    v = np.sort(buf[:m])
    h = m // 2
    if m % 2:
        return v[h]
    return (v[h - 1] + v[h]) / 2.0  # np.median's: the two middle ones summed, halved


@njit(cache=True, nogil=True, error_model="numpy")
def _pair_medians(s, z, start, count, ea, eb, need, out):
    buf = np.empty(2 * max(1, count.max() if len(count) else 1))
    for p in range(len(ea)):
        a, b = ea[p], eb[p]
        out[p] = _median_nearest(s, z, start[a], start[a] + count[a], start[b],
                                 start[b] + count[b], need, buf)


@njit(cache=True, nogil=True, error_model="numpy")
def _cast_sorted(dn, d_along, d_up, lo, hi, c_n, c_s, c_z, offset, s_out, z_out):
    """One curve's rays [lo, hi) cast on the plane at ``offset`` as ``_WorldRays.on``
    casts them, sorted along s into s_out/z_out; returns (points, |delta|)."""
    delta = offset - c_n
    n = 0
    for i in range(lo, hi):
        t = delta / dn[i]
        if np.isfinite(t) and t > 0:
            s_out[n] = c_s + t * d_along[i]
            z_out[n] = c_z + t * d_up[i]
            n += 1
    order = np.argsort(s_out[:n], kind="mergesort")
    s_sorted = s_out[:n][order]
    z_sorted = z_out[:n][order]
    s_out[:n] = s_sorted
    z_out[:n] = z_sorted
    return n, abs(delta)


@njit(cache=True, nogil=True, error_model="numpy")
def _cast_pair_px(dn, d_along, d_up, start, count, c_n, c_s, c_z, a_idx, b_idx, offsets,
                  focal, need, out):
    size = max(1, count.max() if len(count) else 1)
    s = np.empty(2 * size)
    z = np.empty(2 * size)
    buf = np.empty(2 * size)
    for p in range(len(a_idx)):
        a, b = a_idx[p], b_idx[p]
        na, da = _cast_sorted(dn, d_along, d_up, start[a], start[a] + count[a], c_n[a],
                              c_s[a], c_z[a], offsets[p], s[:size], z[:size])
        nb, db = _cast_sorted(dn, d_along, d_up, start[b], start[b] + count[b], c_n[b],
                              c_s[b], c_z[b], offsets[p], s[size:], z[size:])
        if na < 2 or nb < 2:  # as _WorldRays.on: fewer than 2 rays meet it
            continue
        med = _median_nearest(s, z, 0, na, size, size + nb, need, buf)
        # as _pair_cost: the median, halved, times the two photos' px per m summed
        out[p] = med * 0.5 * (focal / max(da, 1e-6) + focal / max(db, 1e-6))

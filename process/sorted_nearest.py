"""Pair agreements of cast curves, many pairs at a time, compiled (numba).

The association measures a pair of curves cast on a plane by the median, over the points
of each that lie within both curves' extent along the wire (at least 3 each, overlapping
by ``min_overlap`` of the shorter), of each point's disagreement with the other curve's
nearest point, in px in its own photo: on a pass the in-plane distance times px per m at
the plane's distance (the two photos' mean), on a flight that crosses the planes the
displacement's part across the point's ray. Done pair by pair with a k-d tree per cast
curve (until session 9), that was most of the association's time (corridor-30, 30
photos, 345 curves: 196 k pair medians at ~260 us each, nearly all of it the trees' and
NumPy's per-call overhead on ~230 points). Here each cast curve is sorted along the wire
(s), and a point's nearest neighbour is searched from its place in the other curve's
order outwards each way until the gap in s alone is no smaller than the best distance
found: exact (a point further out along s is no nearer). The arithmetic is the trees'
and NumPy's (squared components summed, then the square root; no fused multiply-add, no
fast-math), so every agreement is the one the trees gave, to the bit: checked on the
replays of corridor-30 and -60, drone-3wire, handheld at 3000 and 6000 px and tuning
seeds 4, 9, 13, 22 (every pair on every plane, and every refined pair), and by
tests/test_assoc_speed.py against the tree-based code kept there.
"""

from __future__ import annotations

import numpy as np
from numba import njit


class SortedCasts:
    """Cast curves (each an (n, 2) array of in-plane (s, z), m) sorted along s and
    concatenated: curve ``e`` holds ``s[start[e]:start[e] + count[e]]``. With ``rays``
    (each curve's unit rays, (n, 3), and px per m along them, (n,), as ``_Cast.u`` and
    ``_Cast.k``) and ``along`` (the planes' in-plane horizontal direction), agreements are
    px across each ray (``_Cast.px``: a flight that crosses the planes) instead of the
    in-plane distance."""

    def __init__(self, sz_list: list[np.ndarray], rays: list | None = None,
                 along: np.ndarray | None = None) -> None:
        self.count = np.array([len(sz) for sz in sz_list], np.int64)
        self.start = (np.cumsum(self.count) - self.count).astype(np.int64)
        order = [np.argsort(sz[:, 0], kind="stable") for sz in sz_list]
        both = (np.concatenate([sz[o] for sz, o in zip(sz_list, order)]) if sz_list
                else np.zeros((0, 2)))
        self.s = np.ascontiguousarray(both[:, 0])
        self.z = np.ascontiguousarray(both[:, 1])
        self.grazing = rays is not None
        if self.grazing:
            u = np.concatenate([r[0][o] for r, o in zip(rays, order)])
            self.u = np.ascontiguousarray(u.reshape(-1, 3).T)
            self.k = np.concatenate([r[1][o] for r, o in zip(rays, order)]).astype(float)
            self.along = np.asarray(along, float)
        else:
            self.u, self.k, self.along = np.zeros((3, 0)), np.zeros(0), np.zeros(3)

    def medians(self, ea: np.ndarray, eb: np.ndarray, need_overlap: float) -> np.ndarray:
        """For each pair of curves (``ea[p]``, ``eb[p]``): the median nearest distance (m;
        px across the rays with ``rays``) over the points of each within both curves'
        extent along s; inf where they overlap along s by less than ``need_overlap`` of
        the shorter (as ``associate._overlap``) or either has fewer than 3 points there."""
        out = np.full(len(ea), np.inf)
        _pair_medians(self.s, self.z, self.u, self.k, self.along, self.grazing,
                      self.start, self.count, np.asarray(ea, np.int64),
                      np.asarray(eb, np.int64), float(need_overlap), out)
        return out


class CurveRays:
    """The association's curves' rays in the world (``associate._WorldRays``),
    concatenated, to be cast on a plane of the common normal inside the kernel."""

    def __init__(self, rays: list, grazing: bool = False) -> None:
        """``grazing``: agreements in px across each ray (``_WorldRays.on(..., True)``)."""
        count = np.array([len(r.dn) for r in rays], np.int64)
        self.start = (np.cumsum(count) - count).astype(np.int64)
        self.count = count
        self.grazing = grazing

        def cat(f, empty):
            return np.ascontiguousarray(np.concatenate([f(r) for r in rays]) if rays
                                        else empty)

        self.dn = cat(lambda r: r.dn, np.zeros(0))
        # d @ along over all rays (a row's product does not depend on the rows beside
        # it, checked: _WorldRays.on takes it of the rays in front only)
        self.d_along = cat(lambda r: r.d @ r.along, np.zeros(0))
        self.d_up = cat(lambda r: r.d[:, 2], np.zeros(0))
        self.d_len = cat(lambda r: r.d_len, np.zeros(0))
        self.u = np.ascontiguousarray(cat(lambda r: r.u, np.zeros((0, 3))).T)
        self.along = np.asarray(rays[0].along, float) if rays else np.zeros(3)
        self.c_n = np.array([r.c_n for r in rays], float)
        self.c_s = np.array([r.c_sz[0] for r in rays], float)
        self.c_z = np.array([r.c_sz[1] for r in rays], float)

    def pair_px(self, a: np.ndarray, b: np.ndarray, offsets: np.ndarray, focal_px: float,
                need_overlap: float) -> np.ndarray:
        """Each pair's agreement (px) with both curves cast on the plane at its offset:
        two ``_WorldRays.on`` casts measured as ``SortedCasts.medians`` (times px per m
        on a pass); inf where either misses the plane (fewer than 2 rays meet it)."""
        a, b = np.asarray(a, np.int64), np.asarray(b, np.int64)
        offsets = np.asarray(offsets, float)
        out = np.full(len(a), np.inf)
        if len(a) > 1 and np.all(offsets == offsets[0]):  # one plane: each curve cast once
            on = np.unique(np.concatenate([a, b]))
            entry = np.full(len(self.count), -1, np.int64)
            entry[on] = np.arange(len(on))
            casts = [self.cast(i, float(offsets[0]), focal_px) for i in on.tolist()]
            sc = SortedCasts([c[0] for c in casts],
                             [c[1:] for c in casts] if self.grazing else None, self.along)
            med = sc.medians(entry[a], entry[b], need_overlap)
            ok = np.array([len(c[0]) >= 2 for c in casts])
            fine = ok[entry[a]] & ok[entry[b]]
            if self.grazing:
                out[fine] = med[fine]
                return out
            at = np.array([focal_px / max(abs(float(offsets[0]) - self.c_n[i]), 1e-6)
                           for i in on.tolist()])
            out[fine] = (med * 0.5 * (at[entry[a]] + at[entry[b]]))[fine]
            return out
        _cast_pair_px(self.dn, self.d_along, self.d_up, self.d_len, self.u, self.along,
                      self.grazing, self.start, self.count, self.c_n, self.c_s, self.c_z,
                      a, b, offsets, float(focal_px), float(need_overlap), out)
        return out

    def support_px(self, hyp_a: np.ndarray, hyp_b: np.ndarray, offsets: np.ndarray,
                   cand_start: np.ndarray, cand: np.ndarray, focal_px: float,
                   need_overlap: float, tol: float = np.inf
                   ) -> tuple[np.ndarray, np.ndarray]:
        """For hypothesis ``h`` (curves ``hyp_a[h]`` and ``hyp_b[h]`` on the plane at
        ``offsets[h]``) and each of its candidate curves ``cand[cand_start[h]:
        cand_start[h + 1]]``: the candidate's agreement (px, as ``pair_px``) with a and
        with b on that plane, each cast once per hypothesis, all in one compiled call.
        With ``tol``, b's is left inf where a's is ``tol`` or more: the candidate is off
        the hypothesis either way."""
        px_a, px_b = np.full(len(cand), np.inf), np.full(len(cand), np.inf)
        _support_px(self.dn, self.d_along, self.d_up, self.d_len, self.u, self.along,
                    self.grazing, self.start, self.count, self.c_n, self.c_s, self.c_z,
                    np.asarray(hyp_a, np.int64), np.asarray(hyp_b, np.int64),
                    np.asarray(offsets, float), np.asarray(cand_start, np.int64),
                    np.asarray(cand, np.int64), float(focal_px), float(need_overlap),
                    float(tol), px_a, px_b)
        return px_a, px_b

    def cast(self, i: int, offset: float, focal_px: float
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Curve ``i`` on the plane at ``offset``, sorted along s: in-plane (s, z), its
        unit rays and px per m along them."""
        n = int(self.count[i])
        s_out, z_out, u_out, k_out = np.empty(n), np.empty(n), np.empty((3, n)), np.empty(n)
        m, _ = _cast_sorted(self.dn, self.d_along, self.d_up, self.d_len, self.u,
                            self.start[i], self.start[i] + n, self.c_n[i], self.c_s[i],
                            self.c_z[i], offset, focal_px, s_out, z_out, u_out, k_out)
        return np.column_stack([s_out[:m], z_out[:m]]), u_out[:, :m].T.copy(), k_out[:m]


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
def _nearest(qs, qz, s, z, lo, hi, pos):
    """(squared distance, index) of the nearest to (qs, qz) of the points [lo, hi);
    ``pos``: the first of them with s >= qs."""
    best = np.inf
    at = -1
    for step in (-1, 1):  # down along s from pos - 1, then up from pos
        j = pos - 1 if step < 0 else pos
        while lo <= j < hi:
            ds = qs - s[j]
            ds2 = ds * ds
            # further out along s only further: fl(a + b) >= a for b >= 0, so no point
            # past one whose gap in s alone is no smaller than the best can be nearer
            if not ds2 < best:
                break
            dz = qz - z[j]
            d2 = ds2 + dz * dz
            if d2 < best:
                best, at = d2, j
            j += step
    return best, at


@njit(cache=True, nogil=True, error_model="numpy")
def _px_across(s, z, u, k, along, i, j):
    """px in point i's photo of the in-plane displacement to point j: its part across
    i's ray (unit ``u``) over the ray's range (px per m ``k``). The rays of a flight that
    looks along the wires graze the planes: one px there spans metres along the ray, and
    px per m at the plane's distance counted each of them. The 3-term sums in the order
    NumPy's einsum took them in the tree-based code this replaced (first and last, then
    the middle: equal to the bit on 10^5 rows, any row count)."""
    ds = s[j] - s[i]
    dz = z[j] - z[i]
    v0 = ds * along[0] + dz * 0.0
    v1 = ds * along[1] + dz * 0.0
    v2 = ds * along[2] + dz * 1.0
    dot = (v0 * u[0, i] + v2 * u[2, i]) + v1 * u[1, i]
    vv = (v0 * v0 + v2 * v2) + v1 * v1
    return k[i] * np.sqrt(max(vv - dot * dot, 0.0))


@njit(cache=True, nogil=True, error_model="numpy")
def _median_nearest(s, z, u, k, along, grazing, la, ha, lb, hb, need, buf):
    """The median agreement of two sorted curves [la, ha) and [lb, hb) over the points
    of each within both extents along s (inf as ``SortedCasts.medians``)."""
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
    for lo_q, hi_q, lo_t, hi_t in ((a0, a1, lb, hb), (b0, b1, la, ha)):
        pos = lo_t  # the queries come in order along s: their places only move on
        for i in range(lo_q, hi_q):
            while pos < hi_t and s[pos] < s[i]:
                pos += 1
            d2, j = _nearest(s[i], z[i], s, z, lo_t, hi_t, pos)
            buf[m] = _px_across(s, z, u, k, along, i, j) if grazing else np.sqrt(d2)
            m += 1
    h = m // 2
    v = np.partition(buf[:m], h)  # v[h] the h-th smallest, v[:h] the smaller ones
    if m % 2:
        return v[h]
    return (v[:h].max() + v[h]) / 2.0  # np.median's: the two middle ones summed, halved


@njit(cache=True, nogil=True, error_model="numpy")
def _pair_medians(s, z, u, k, along, grazing, start, count, ea, eb, need, out):
    buf = np.empty(2 * max(1, count.max() if len(count) else 1))
    for p in range(len(ea)):
        a, b = ea[p], eb[p]
        out[p] = _median_nearest(s, z, u, k, along, grazing, start[a], start[a] + count[a],
                                 start[b], start[b] + count[b], need, buf)


@njit(cache=True, nogil=True, error_model="numpy")
def _cast_sorted(dn, d_along, d_up, d_len, u, lo, hi, c_n, c_s, c_z, offset, focal,
                 s_out, z_out, u_out, k_out):
    """One curve's rays [lo, hi) cast on the plane at ``offset`` as ``_WorldRays.on``
    casts them, sorted along s into the outputs; returns (points, |delta|)."""
    delta = offset - c_n
    n = 0
    for i in range(lo, hi):
        t = delta / dn[i]
        if np.isfinite(t) and t > 0:
            s_out[n] = c_s + t * d_along[i]
            z_out[n] = c_z + t * d_up[i]
            u_out[0, n], u_out[1, n], u_out[2, n] = u[0, i], u[1, i], u[2, i]
            k_out[n] = focal / (t * d_len[i])
            n += 1
    order = np.argsort(s_out[:n], kind="mergesort")
    s_out[:n] = s_out[:n][order].copy()
    z_out[:n] = z_out[:n][order].copy()
    k_out[:n] = k_out[:n][order].copy()
    for c in range(3):
        u_out[c, :n] = u_out[c, :n][order].copy()
    return n, abs(delta)


@njit(cache=True, nogil=True)
def _scratch(count, slots):
    """Buffers for ``slots`` curves cast at once (each slot as long as the longest curve):
    the longest curve's samples, then s, z, uu, kk of every slot and the nearest-distance
    buffer of two."""
    size = max(1, count.max() if len(count) else 1)
    return (size, np.empty(slots * size), np.empty(slots * size), np.empty((3, slots * size)),
            np.empty(slots * size), np.empty(2 * size))


@njit(cache=True, nogil=True, error_model="numpy")
def _cast_pair_px(dn, d_along, d_up, d_len, u, along, grazing, start, count, c_n, c_s, c_z,
                  a_idx, b_idx, offsets, focal, need, out):
    size, s, z, uu, kk, buf = _scratch(count, 2)
    for p in range(len(a_idx)):
        a, b = a_idx[p], b_idx[p]
        na, da = _cast_sorted(dn, d_along, d_up, d_len, u, start[a], start[a] + count[a],
                              c_n[a], c_s[a], c_z[a], offsets[p], focal, s[:size],
                              z[:size], uu[:, :size], kk[:size])
        nb, db = _cast_sorted(dn, d_along, d_up, d_len, u, start[b], start[b] + count[b],
                              c_n[b], c_s[b], c_z[b], offsets[p], focal, s[size:],
                              z[size:], uu[:, size:], kk[size:])
        if na < 2 or nb < 2:  # as _WorldRays.on: fewer than 2 rays meet it
            continue
        med = _median_nearest(s, z, uu, kk, along, grazing, 0, na, size, size + nb, need,
                              buf)
        if grazing:
            out[p] = med
        else:  # a pass: the median, halved, times the two photos' px per m summed
            out[p] = med * 0.5 * (focal / max(da, 1e-6) + focal / max(db, 1e-6))


@njit(cache=True, nogil=True, error_model="numpy")
def _support_px(dn, d_along, d_up, d_len, u, along, grazing, start, count, c_n, c_s, c_z,
                hyp_a, hyp_b, offsets, cand_start, cand, focal, need, tol, px_a, px_b):
    """``CurveRays.support_px``: slots 0, 1, 2 of the buffers hold a, b and a candidate;
    b's agreement is left inf where a's is ``tol`` or more (finite)."""
    size, s, z, uu, kk, buf = _scratch(count, 3)
    for h in range(len(hyp_a)):
        lo, hi = cand_start[h], cand_start[h + 1]
        if hi <= lo:
            continue
        n2 = np.empty(2, np.int64)
        dd = np.empty(2)
        for slot in range(2):
            e = hyp_a[h] if slot == 0 else hyp_b[h]
            o = slot * size
            n2[slot], dd[slot] = _cast_sorted(
                dn, d_along, d_up, d_len, u, start[e], start[e] + count[e], c_n[e], c_s[e],
                c_z[e], offsets[h], focal, s[o:o + size], z[o:o + size],
                uu[:, o:o + size], kk[o:o + size])
        o = 2 * size
        for q in range(lo, hi):
            c = cand[q]
            nc, dc = _cast_sorted(dn, d_along, d_up, d_len, u, start[c], start[c] + count[c],
                                  c_n[c], c_s[c], c_z[c], offsets[h], focal, s[o:o + size],
                                  z[o:o + size], uu[:, o:o + size], kk[o:o + size])
            if nc < 2:
                continue
            for slot in range(2):
                if n2[slot] < 2 or (slot == 1 and np.isfinite(px_a[q]) and px_a[q] >= tol):
                    continue  # (a candidate off a by tol or more is off the hypothesis;
                    # one that does not overlap a at all is judged on b alone)
                med = _median_nearest(s, z, uu, kk, along, grazing, slot * size,
                                      slot * size + n2[slot], o, o + nc, need, buf)
                if not grazing:
                    med = med * 0.5 * (focal / max(dd[slot], 1e-6) + focal / max(dc, 1e-6))
                if slot == 0:
                    px_a[q] = med
                else:
                    px_b[q] = med

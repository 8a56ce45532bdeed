"""Two tracks that show one wire, joined into one.

The association sometimes makes two groups of one conductor, each from its own photos
(the built-in corridor at 30 photos: three conductors in two groups each, cut at the
supports by span_cut into the same span-wires twice: 3 extra wires; random-9, two
passes: 4 extras). Each passes the checks alone, and the customer's report then shows a
false second conductor next to the real one.

Two tracks are taken for one wire when

- they overlap along the line (each one's points cast on the other's fitted plane), over
  ``MIN_OVERLAP_SHARE`` of the shorter one: one span's conductor seen twice, not the next
  span's;
- the curves of one, cast on the other's plane from the same cameras, are no strays of
  the other's fit (the checks' stray-curve rule, in pixels, the unit the photos measure
  in: no metric tolerance has to be guessed for the depth). One way suffices: a track
  from few photos of one pass may sit metres off in depth on its own (random-9: a
  5-photo track 13.8 m off its 14-photo duplicate, whose curves lay 0.09 px on it);
- no photo shows both in two places: a photo with curves in both whose stretches
  overlap along the line more than ``same_px`` apart in the image sees two wires
  (a bundle's sub-conductors, the two layers of a hand-held walk); a curve that is a
  stray of its own track's fit tells nothing there;
- and the two joined fit one catenary on one plane about as well as each fits alone
  (``GROWTH``), and the joined track passes the checks the caller gives.

The caller fits (each track alone, its cameras fixed, as the checks do) and judges a
joined track; this module only decides which tracks are one wire.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
from scipy.spatial import cKDTree

from .fast_solver import Solution
from .problem import Curve, Problem, Track, cast
from .wire_fit import WireResult

# share of the shorter stretch the two must overlap along the line: a conductor of one
# span in two groups from different photos overlaps over part of it (the built-in
# corridor at 30 photos: 0.28-0.54 for its three duplicates; random-9: 0.80-1.0), the
# same conductor of the next span (a cut piece) meets it at the support only (corridor:
# 0.02-0.12), where the two catenaries agree
MIN_OVERLAP_SHARE = 0.2
MIN_OVERLAP_POINTS = 10  # points of a curve within the other's stretch to compare at all
# the joined fit's rms over the two's pooled rms, at most: one wire's curves from two
# sets of photos fit one catenary about as well as each set alone (corridor-30's three
# duplicates 0.98-1.0, random-9's 0.64-1.16), the curves of two wires do not even where
# a plane between them lets one catenary pass near both (random-9, two wires of two
# layers 5.9 m apart in depth from their own photos: 2.7; tests/test_track_merge.py, a
# far layer 1 m behind: 1.9). FLOOR_PX: the pooled rms counted as at least this, the
# sub-pixel detector's own spread (span_cut's leftover floor, 0.5 px)
GROWTH = 1.5
FLOOR_PX = 0.5


@dataclass
class Fitted:
    """A track fitted alone: the one-track problem, its solution and its wire."""

    track: Track
    single: Problem
    sol: Solution
    wire: WireResult


def merge_same_wire(tracks: list[Track], fit: Callable[[Track], Fitted | None],
                    passes: Callable[[Fitted], bool], same_px: float,
                    log: list[str] | None = None) -> list[Track]:
    """``tracks`` with each set that shows one wire joined (the one seen in more photos
    keeps its place, plane and group). ``fit`` fits a track alone (None: the fit ran
    off); ``passes`` judges a joined track's fit as the checks judge a track;
    ``same_px`` (the checks' ``stray_curve_px``) how far apart two curves of one photo
    may lie and still show one wire, and the least a curve may lie off a fit and still
    be its wire."""
    fitted = [fit(t) for t in tracks]
    live = [f for f in fitted if f is not None]
    out_of_reach = [t for t, f in zip(tracks, fitted) if f is None]
    # per pair (by id: every fit is kept alive in ``made``, so no id is reused): the
    # joined fit when it passed, else None
    tried: dict[tuple[int, int], Fitted | None] = {}
    made = list(live)
    while True:
        best = None
        for i in range(len(live)):
            for j in range(i + 1, len(live)):
                a, b = live[i], live[j]
                key = (id(a), id(b))
                if key not in tried:
                    joined = _joined(a, b, fit) if candidates(a, b, same_px) else None
                    ok = (joined is not None and passes(joined)
                          and _fits_as_well(a, b, joined))
                    tried[key] = joined if ok else None
                    made.append(joined)
                joined = tried[key]
                if joined is None:
                    continue
                if best is None or joined.wire.residual_px < best[2].wire.residual_px:
                    best = (i, j, joined)
        if best is None:
            break
        i, j, joined = best
        if log is not None:
            log.append(f"two curve groups of {live[i].track.photos} and "
                       f"{live[j].track.photos} photos show one wire "
                       f"({_rms(live[i]):.1f} and {_rms(live[j]):.1f} px alone, "
                       f"{_rms(joined):.1f} px joined); joined")
        live = [f for k, f in enumerate(live) if k not in (i, j)] + [joined]
        made.append(joined)
    keep_order = {id(t): k for k, t in enumerate(tracks)}
    merged = [f.track for f in live] + out_of_reach
    return sorted(merged, key=lambda t: keep_order.get(id(t), len(tracks)))


def candidates(a: Fitted, b: Fitted, same_px: float) -> bool:
    """Whether ``a`` and ``b`` may show one wire: they overlap along the line, one's
    curves are no strays of the other's fit (``cross_residual``), and no photo shows the
    two in two places."""
    on = False
    for x, y in ((a, b), (b, a)):
        cross = cross_residual(x, y)
        if cross is None or cross[0] < MIN_OVERLAP_SHARE:
            return False
        on = on or cross[1] <= stray_limit_px(x, same_px)
    return on and not contradicted(a, b, same_px)


def stray_limit_px(host: Fitted, same_px: float) -> float:
    """How far (px, a curve's median) a curve may lie off the host's fit and still be
    the host's wire: the checks' stray-curve rule (``track_checks._stray_curves``: over
    ``stray_curve_px`` and 3x the track's own curves' median is not that wire)."""
    per_curve = _per_curve_medians(host, host.track.curves, host.wire.s_range)
    own = float(np.median(per_curve)) if len(per_curve) else 0.0
    return max(same_px, 3.0 * own)


def cross_residual(host: Fitted, guest: Fitted) -> tuple[float, float] | None:
    """The guest's curves cast on the host's fitted plane (the same cameras): the share
    of the shorter of the two stretches they overlap over, and the median over the
    guest's curves of each one's median residual (px, across the host's catenary as the
    fit measures it) where they overlap. None when the host has no catenary or too
    little overlaps."""
    if host.wire.catenary is None:
        return None
    s = _cast_all(host, guest.track.curves)[0]
    if len(s) == 0:
        return None
    lo, hi = host.wire.s_range
    glo, ghi = np.percentile(s, [2, 98])  # a stray end point does not make the stretch
    overlap = min(hi, ghi) - max(lo, glo)
    shorter = min(hi - lo, ghi - glo)
    if overlap <= 0 or shorter <= 0:
        return None
    per_curve = _per_curve_medians(host, guest.track.curves, (lo, hi))
    if not len(per_curve):
        return None
    return float(overlap / shorter), float(np.median(per_curve))


def _per_curve_medians(host: Fitted, curves: list[Curve], s_range: tuple[float, float]
                       ) -> np.ndarray:
    """Per curve with MIN_OVERLAP_POINTS points within ``s_range`` on the host's plane:
    the median of their residuals across the host's catenary (px)."""
    cat = host.wire.catenary
    if cat is None:
        return np.zeros(0)
    lo, hi = s_range
    out = []
    for c in curves:
        s, z, w = _cast_all(host, [c])
        inside = (s >= lo) & (s <= hi)
        if inside.sum() < MIN_OVERLAP_POINTS:
            continue
        s, z, w = s[inside], z[inside], w[inside]
        r = np.abs(z - cat.z(s)) / np.cosh(np.clip((s - cat.s0_m) / cat.a_m, -50, 50)) * w
        out.append(float(np.median(r)))
    return np.array(out)


def contradicted(a: Fitted, b: Fitted, same_px: float) -> bool:
    """Whether a photo with curves in both shows them in two places: where their
    stretches overlap along the line (cast on ``a``'s plane), the median image distance
    of ``b``'s curve to ``a``'s is over ``same_px``. A curve that is a stray of its own
    track's fit (clutter the association put there) does not count."""
    shared = {c.seq for c in a.track.curves} & {c.seq for c in b.track.curves}
    limits = {id(f): stray_limit_px(f, same_px) for f in (a, b)}

    def own(f: Fitted, c: Curve) -> bool:
        m = _per_curve_medians(f, [c], f.wire.s_range)
        return not len(m) or float(m[0]) <= limits[id(f)]

    for seq in shared:
        for ca in (c for c in a.track.curves if c.seq == seq and own(a, c)):
            sa = _cast_all(a, [ca])[0]
            if len(sa) < 2:
                continue
            tree = cKDTree(ca.px)
            for cb in (c for c in b.track.curves if c.seq == seq and own(b, c)):
                sb, keep = _cast_s(a, cb)
                inside = (sb >= sa.min()) & (sb <= sa.max())
                if inside.sum() < MIN_OVERLAP_POINTS:
                    continue  # pieces of one wire one after the other
                d, _ = tree.query(cb.px[keep][inside])
                if float(np.median(d)) > same_px:
                    return True
    return False


def _joined(a: Fitted, b: Fitted, fit: Callable[[Track], Fitted | None]) -> Fitted | None:
    base, other = (a, b) if a.track.photos >= b.track.photos else (b, a)
    seen = {id(c) for c in base.track.curves}
    curves: list[Curve] = base.track.curves + [c for c in other.track.curves
                                              if id(c) not in seen]
    return fit(replace(base.track, curves=curves))


def _fits_as_well(a: Fitted, b: Fitted, joined: Fitted) -> bool:
    na, nb = max(a.wire.inliers, 1), max(b.wire.inliers, 1)
    pooled = np.sqrt((na * _rms(a) ** 2 + nb * _rms(b) ** 2) / (na + nb))
    return bool(_rms(joined) <= GROWTH * max(pooled, FLOOR_PX))


def _rms(f: Fitted) -> float:
    return float(f.wire.residual_px)


def _cast_all(host: Fitted, curves: list[Curve]
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Curves cast on the host's fitted plane: along-line s (m), height z (m), and the
    pixels per metre of each point (focal over the camera's distance to the plane)."""
    st, idx = host.sol.state, host.single.cam_index
    S, Z, W = [], [], []
    for c in curves:
        sz, valid, delta = cast(st, idx[c.seq], c.rays, 0)
        S.append(sz[valid, 0])
        Z.append(sz[valid, 1])
        W.append(np.full(valid.sum(), host.single.camera.focal_px / max(delta, 1e-6)))
    if not S:
        return np.zeros(0), np.zeros(0), np.zeros(0)
    return np.concatenate(S), np.concatenate(Z), np.concatenate(W)


def _cast_s(host: Fitted, c: Curve) -> tuple[np.ndarray, np.ndarray]:
    sz, valid, _ = cast(host.sol.state, host.single.cam_index[c.seq], c.rays, 0)
    return sz[valid, 0], valid

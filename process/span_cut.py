"""A track that runs over several spans of one straight line, cut at its supports.

The conductors of consecutive spans of a straight line lie in the same vertical plane,
so the association (which sorts curves by the plane they lie in) joins them into one
track; but each span hangs in its own catenary, and one catenary cannot fit the whole:
the per-track fit then runs off (the built-in corridor at 30 photos: 11 of its 16
visible span-wires were lost at the non-parallel check as tracks "under the ground"
or fitting no catenary, each holding 3-4 spans; the association's plane offsets were
right within 0.3 m).

A hanging wire is convex everywhere (z'' > 0); only a support bends it the other way.
So a track is cut where its height profile on its plane has a *concave* kink: over
+-30 m around the cut, two parabolas meeting there (a wire is continuous over its
support) fit at half one parabola's robust cost or better, and the left one's slope at
the cut exceeds the right one's by more than 3 sigma of that difference (the fit's
covariance, counted per curve: a photo's points share its pose error) and by more than
the flattest span of the family turns it. A parabola stands in for the catenary
(sag 1-12 m on spans of 60-450 m: the two differ by far less than the pixel noise over
one span). The profile is every ray of the track cast onto the track's plane from
the starting cameras; residuals are in pixels (metres times focal / range), robust by
a truncation at the wire-residual limit of the checks that follow.
"""

from __future__ import annotations

import itertools
from dataclasses import replace

import numpy as np

from .problem import Curve, Problem, Track, cast, initial_state

# the cut is looked for in a window this wide on either side (m): the shortest span of
# the family and of the lines is 60 m, so a window never holds two supports
HALF_WINDOW_M = 30.0
STEP_M = 2.0  # candidate cuts this far apart along the line
MIN_POINTS = 20  # on each side of a cut: a parabola and its slope from fewer is noise
MIN_PIECE_PHOTOS = 3  # each piece seen in as many photos as a wire needs to be checked
# two parabolas' robust cost at most this share of one's across the cut: on the built-in
# corridor at 30 photos (a tuning scene) the cuts at its true supports scored 0.05-0.20,
# the spurious ones (clutter, a photo's offset) 0.40-0.75
GAIN = 0.5
KINK_SIGMAS = 3.0  # the concave kink's significance
# and its size at least (rad): a support turns the wire by about 8 sag / span (both
# sides' end slopes); the family's flattest span (1 m of sag over 450 m) gives 0.018,
# half of it here
MIN_KINK_RAD = 0.009


def split_at_supports(problem: Problem, track: Track, max_residual_px: float
                      ) -> list[Track]:
    """``track`` cut into the spans it runs over (itself alone when it shows one)."""
    prof = profile(problem, track)
    if prof is None:
        return [track]
    # only a track that one parabola does not fit is looked at: one within half the
    # wire-residual limit (rms, px) is one span (drone-3wire at 7 photos: a cut of its
    # single span made its three tracks fail the checks, 3/3 -> 0/3; the corridor's
    # multi-span tracks left 4.5-4.9 px rms)
    s_all, z, w, owner, ray = prof
    whole = _fit(s_all, z, w, max_residual_px)
    if whole is not None and whole[2] <= len(s_all) * (0.5 * max_residual_px) ** 2:
        return [track]
    cuts = sorted(_cuts(s_all, z, w, owner, max_residual_px))
    if not cuts:
        return [track]
    pieces = []
    edges = [-np.inf, *cuts, np.inf]
    for lo, hi in itertools.pairwise(edges):
        curves = []
        for ci, c in enumerate(track.curves):
            mine = owner == ci
            inside = (s_all[mine] >= lo) & (s_all[mine] < hi)
            keep = ray[mine][inside]
            if len(keep) >= 2:
                curves.append(Curve(c.seq, c.wire2d_id, c.px[keep], c.rays[keep]))
        piece = replace(track, curves=curves)
        if curves and piece.photos >= MIN_PIECE_PHOTOS:
            pieces.append(piece)
    # a cut that leaves one piece seen twice is no span found: the track stays whole
    # (random-13: trimmed to one piece, its 3 wires were lost)
    return pieces if len(pieces) >= 2 else [track]


def profile(problem: Problem, track: Track):
    """(along-line m, height m, pixels per metre, curve index) of every ray of the track
    that meets its plane, cast from the starting cameras (``problem.cast``, as the fit
    of the wire does, with its weights: focal over the camera's distance to the plane);
    None when fewer than 2 MIN_POINTS rays meet it. A ray that does not meet the plane is
    in no piece of a cut."""
    state = initial_state(problem)
    index = problem.cam_index
    S, Z, W, O, K = [], [], [], [], []
    for ci, c in enumerate(track.curves):
        sz, valid, delta = cast(state, index[c.seq], c.rays, track.plane)
        S.append(sz[valid, 0])
        Z.append(sz[valid, 1])
        W.append(np.full(valid.sum(), problem.camera.focal_px / max(delta, 1e-6)))
        O.append(np.full(valid.sum(), ci))
        K.append(np.flatnonzero(valid))
    s, z, w, o, k = (np.concatenate(v) for v in (S, Z, W, O, K))
    if len(s) < 2 * MIN_POINTS:
        return None
    return s, z, w, o, k


def _fit(s: np.ndarray, z: np.ndarray, w: np.ndarray, limit_px: float):
    """A parabola z(s), robust: fitted twice, the second time without the points off
    the first by more than ``limit_px``. (coefficients, covariance, truncated cost)."""
    keep = np.ones(len(s), bool)
    coef = cov = None
    for _ in range(2):
        if keep.sum() < MIN_POINTS:
            return None
        try:
            coef, cov = np.polyfit(s[keep], z[keep], 2, w=w[keep], cov="unscaled")
        except (np.linalg.LinAlgError, ValueError):
            return None
        r_px = np.abs(z - np.polyval(coef, s)) * w
        keep = r_px <= limit_px
    sigma2 = max(float(np.mean(np.minimum(r_px, limit_px)[keep] ** 2)) if keep.any() else
                 0.0, 0.25)  # px^2: the covariance scaled by the leftover (>= 0.5 px)
    cost = float(np.sum(np.minimum(r_px, limit_px) ** 2))
    return coef, cov * sigma2, cost


def _kinked(s: np.ndarray, z: np.ndarray, w: np.ndarray, curve: np.ndarray, q: float,
            limit_px: float):
    """Two parabolas meeting at ``q`` (a wire is continuous over its support), robust as
    :func:`_fit`: (slope left - slope right at q, its sigma, truncated cost). The points
    of one curve share its photo's pose error, so the sigma counts curves, not points:
    the covariance is scaled by points per curve."""
    left = s < q
    d = s - q
    A = np.zeros((len(s), 5))
    A[left, 0], A[left, 1] = d[left] ** 2, d[left]
    A[~left, 2], A[~left, 3] = d[~left] ** 2, d[~left]
    A[:, 4] = 1.0
    keep = np.ones(len(s), bool)
    for _ in range(2):
        if (keep & left).sum() < MIN_POINTS or (keep & ~left).sum() < MIN_POINTS:
            return None
        Aw = A[keep] * w[keep, None]
        try:
            x, *_ = np.linalg.lstsq(Aw, z[keep] * w[keep], rcond=None)
            cov = np.linalg.inv(Aw.T @ Aw)
        except np.linalg.LinAlgError:
            return None
        r_px = np.abs(z - A @ x) * w
        keep = r_px <= limit_px
    sigma2 = max(float(np.mean(r_px[keep] ** 2)) if keep.any() else 0.0, 0.25)
    per_curve = keep.sum() / max(len(np.unique(curve[keep])), 1)
    g = np.array([0.0, 1.0, 0.0, -1.0, 0.0])
    sigma = float(np.sqrt(g @ cov @ g * sigma2 * per_curve))
    return float(x[1] - x[3]), sigma, float(np.sum(np.minimum(r_px, limit_px) ** 2))


def _cuts(s: np.ndarray, z: np.ndarray, w: np.ndarray, curve: np.ndarray, limit_px: float
          ) -> list[float]:
    """The along-line positions of the supports: every candidate where two parabolas
    meeting there (each over HALF_WINDOW_M) fit far better than one and make a concave
    kink, the best first, none within HALF_WINDOW_M of a better one."""
    order = np.argsort(s)
    s, z, w, curve = (v[order] for v in (s, z, w, curve))
    found = []  # (two's cost / one's, position)
    # candidates on a STEP_M grid within a window of the profile's points (a ray cast
    # nearly along the plane lands kilometres away: no grid over the empty stretch to
    # it); a gap shorter than the window stays covered (the detector often breaks a
    # curve at the support itself)
    k = int(HALF_WINDOW_M / STEP_M)
    cells = np.unique(np.round(s / STEP_M).astype(np.int64))
    grid = np.unique((cells[:, None] + np.arange(-k, k + 1)[None]).ravel()) * STEP_M
    for q in grid[(grid > s[0]) & (grid < s[-1])]:
        lo, mid, hi = np.searchsorted(s, [q - HALF_WINDOW_M, q, q + HALF_WINDOW_M])
        if mid - lo < MIN_POINTS or hi - mid < MIN_POINTS:
            continue
        one = _fit(s[lo:hi], z[lo:hi], w[lo:hi], limit_px)
        two = _kinked(s[lo:hi], z[lo:hi], w[lo:hi], curve[lo:hi], q, limit_px)
        if one is None or two is None or two[2] > GAIN * one[2]:
            continue
        kink, sigma, cost = two
        if kink > max(KINK_SIGMAS * sigma, MIN_KINK_RAD):  # convex or flat: no support
            found.append((cost / max(one[2], 1e-9), float(q)))
    cuts: list[float] = []
    for _, q in sorted(found):
        if all(abs(q - c) > HALF_WINDOW_M for c in cuts):
            cuts.append(q)
    return cuts

"""The association's groups checked across the passes of a flight that saw the line from
two places (two parallel passes at different heights or offsets).

From one straight pass a wire's interpretation plane holds the camera path: two wires
that lie nearly in one such plane (a near and a far layer, seen at one elevation) look
alike in every photo of that pass, and only the parallax of their sag along the pass
tells their depths apart. A pair of curves from the two passes, though, agrees on the
plane where their two interpretation planes meet, whatever wires they show: a pass-A
curve of the near wire and a pass-B curve of the far one meet close to the far wire, and
the greedy grouping, which judges pairs, joined such curves (random-9, two passes 9 m
apart over two layers 5.6 m apart in depth: 11 of 13 groups mixed even on the true
cameras). The whole group decides: the curves of one wire seen from one pass agree best
on the plane of that wire, so each pass's part of a group must agree, on the plane the
other part agrees best on, nearly as well as on its own best plane. A group whose parts
do not is cut into its passes, and the parts are joined again, pass to pass, where they
do agree.
"""

from __future__ import annotations

import numpy as np

from .group_moves import move_to_better_groups

# A pass's part of a group may cost at most this many times its own best agreement on the
# plane the other pass's part agrees best on. Measured on random-9 (tuning seed, two
# passes, SfM cameras, rendered curves, 0.9-1.6 px at their own best): the parts of one
# wire cost 1.00-1.23 times their own best at the other pass's depth of that wire, at the
# depth of a wire of the other layer (10 % deeper) 1.75-3.7 times.
DEPTH_AGREEMENT_RATIO = 1.5


def viewpoint_passes(centres_m: np.ndarray) -> np.ndarray:
    """Each camera's pass (0 or 1), or all 0 for one pass. The cameras are seen across
    their path (horizontal offset across its main direction, and height): two passes are
    two clusters there, split at the largest gap along the clusters' main axis. It counts
    as two only if that gap is over 4 times the larger cluster's spread along the axis (a
    pass's own wobble; a walk or a flight that drifts spreads evenly, with no such gap),
    and each side holds two photos or more (a depth of its own)."""
    n = len(centres_m)
    out = np.zeros(n, int)
    if n < 4:
        return out
    xy = centres_m[:, :2] - centres_m[:, :2].mean(axis=0)
    _, _, vt = np.linalg.svd(xy, full_matrices=False)
    across = np.column_stack([xy @ np.array([-vt[0, 1], vt[0, 0]]),
                              centres_m[:, 2] - centres_m[:, 2].mean()])
    _, _, vt = np.linalg.svd(across, full_matrices=False)
    x = across @ vt[0]
    order = np.argsort(x)
    xs = x[order]
    gaps = np.diff(xs)
    cut = int(np.argmax(gaps))
    left, right = xs[: cut + 1], xs[cut + 1:]
    if len(left) < 2 or len(right) < 2:
        return out
    spread = max(float(np.std(left)), float(np.std(right)), 1e-3)
    if gaps[cut] <= 4.0 * spread:
        return out
    out[order[cut + 1:]] = 1
    return out


class Depths:
    """A set of curves' mean pair agreement (px) on any plane of the common normal, and
    the plane it is best on."""

    def __init__(self, curves, cost, dists, base, pair_px) -> None:
        """``pair_px(a, b, offsets)``: each pair's agreement (px) with both curves cast
        on the plane at its offset (``associate._pair_px_on_planes``)."""
        self.curves, self.cost, self.dists, self.base = curves, cost, dists, base
        self.pair_px = pair_px
        self._best: dict[frozenset, tuple[float, float] | None] = {}

    def pairs(self, I, J=None) -> list[tuple[int, int]]:
        if J is None:
            return [(a, b) for x, a in enumerate(I) for b in I[x + 1:]
                    if self.curves[a].seq != self.curves[b].seq]
        return [(a, b) for a in I for b in J if self.curves[a].seq != self.curves[b].seq]

    def at(self, pairs: list[tuple[int, int]], offset: float) -> float:
        """Mean agreement (px) of ``pairs`` on the plane at ``offset`` (inf: none meets)."""
        if not pairs:
            return np.inf
        a, b = np.array(pairs).T
        v = [c for c in self.pair_px(a, b, np.full(len(a), offset)).tolist()
             if np.isfinite(c)]
        return float(np.mean(v)) if v else np.inf

    def best(self, I: list[int]) -> tuple[float, float] | None:
        """(offset, agreement) of the plane the curves ``I`` agree best on: the sweep's
        best plane for their pairs, refined by a golden-section search between its
        neighbours (in log depth); None when no two of them overlap."""
        key = frozenset(I)
        if key in self._best:
            return self._best[key]
        pairs = self.pairs(sorted(I))
        P = [self.cost[a, b] for a, b in pairs if np.isfinite(self.cost[a, b]).any()]
        out = None
        if P:
            fin = np.isfinite(np.array(P))
            prof = np.where(fin.any(axis=0), np.where(fin, P, 0.0).sum(axis=0)
                            / np.maximum(fin.sum(axis=0), 1), np.inf)
            if np.isfinite(prof).any():
                out = self._refine(pairs, prof)
        self._best[key] = out
        return out

    def _refine(self, pairs, prof: np.ndarray) -> tuple[float, float]:
        d = self.dists
        k = int(np.argmin(prof))
        side = float(np.sign(d[k]))
        near = [j for j in (k - 1, k, k + 1) if 0 <= j < len(d) and np.sign(d[j]) == side]
        lo, hi = (float(np.log(abs(d[j]))) for j in (min(near), max(near)))
        lo, hi = min(lo, hi), max(lo, hi)
        best = (self.base + d[k], float(prof[k]))
        if hi <= lo:
            return best
        gold = 0.5 * (np.sqrt(5.0) - 1.0)

        def f(x: float) -> float:
            return self.at(pairs, self.base + side * float(np.exp(x)))

        x1, x2 = hi - gold * (hi - lo), lo + gold * (hi - lo)
        f1, f2 = f(x1), f(x2)
        for _ in range(10):  # the bracket (two sweep steps, ~20 % of the depth) to ~0.2 %
            if f1 <= f2:
                hi, x2, f2 = x2, x1, f1
                x1 = hi - gold * (hi - lo)
                f1 = f(x1)
            else:
                lo, x1, f1 = x1, x2, f2
                x2 = lo + gold * (hi - lo)
                f2 = f(x2)
        x, fx = (x1, f1) if f1 <= f2 else (x2, f2)
        return (self.base + side * float(np.exp(x)), fx) if fx < best[1] else best


def _agree(dep: Depths, P: list[int], Q: list[int]) -> bool:
    """Whether the curves ``P`` (one pass) and ``Q`` (another) can show one wire: each
    part that has a depth of its own agrees on the other's best plane within
    ``DEPTH_AGREEMENT_RATIO`` of its own best (a part of one photo has none)."""
    bp, bq = dep.best(P), dep.best(Q)
    if bp is None and bq is None:
        return True  # nothing to compare: the pair tests decided
    for own, other, I in ((bp, bq, P), (bq, bp, Q)):
        if own is None or other is None:
            continue
        if not dep.at(dep.pairs(sorted(I)), other[0]) <= DEPTH_AGREEMENT_RATIO * own[1]:
            return False
    return True


def regroup_across_passes(curves, groups: list[list[int]], pass_of_seq: dict[int, int],
                          dep: Depths, compatible, tol: float) -> list[list[int]]:
    """``groups`` with every group whose passes' parts disagree in depth (``_agree``) cut
    into those parts, and the parts (with the groups seen from one pass only) joined
    again across the passes, the best-agreeing first, where they agree in depth, their
    cross pairs agree within ``tol`` on the joint best plane and ``compatible`` (the
    grouping's rule: one photo once, one plane for every pair) holds."""
    if len(set(pass_of_seq.values())) < 2:
        return groups

    def parts(g: list[int]) -> dict[int, list[int]]:
        out: dict[int, list[int]] = {}
        for i in g:
            out.setdefault(pass_of_seq[curves[i].seq], []).append(i)
        return out

    kept, pieces = [], []
    for g in groups:
        ps = parts(g)
        if len(ps) < 2:
            pieces.append(g)
            continue
        keys = sorted(ps)
        if all(_agree(dep, ps[a], ps[b]) for x, a in enumerate(keys) for b in keys[x + 1:]):
            kept.append(g)
        else:
            pieces.extend(ps.values())

    def passes(g: list[int]) -> set[int]:
        return {pass_of_seq[curves[i].seq] for i in g}

    scores: dict[tuple[frozenset, frozenset], float] = {}

    def score(P: list[int], Q: list[int]) -> float:
        key = (frozenset(P), frozenset(Q))
        if key not in scores:
            scores[key] = _score(P, Q)
        return scores[key]

    def _score(P: list[int], Q: list[int]) -> float:
        if passes(P) & passes(Q) or not compatible(P + Q) or not _agree(dep, P, Q):
            return np.inf
        joint = dep.best(P + Q)
        if joint is None:
            return np.inf
        cross = dep.at(dep.pairs(P, Q), joint[0])
        return cross if cross < tol else np.inf

    while True:
        cand = [(score(P, Q), x, y) for x, P in enumerate(pieces) for y, Q in
                enumerate(pieces) if x < y]
        cand = [c for c in cand if np.isfinite(c[0])]
        if not cand:
            break
        _, x, y = min(cand)
        merged = pieces[x] + pieces[y]
        pieces = [p for k, p in enumerate(pieces) if k not in (x, y)] + [merged]
    return kept + pieces


def reassign_on_planes(curves, groups: list[list[int]], dep: Depths, compatible,
                       rounds: int = 3) -> list[list[int]]:
    """Each curve judged against every group on that group's own best plane (``Depths.
    best`` over all its pairs), not by its pairs' agreements on their own best planes:
    a pass-A curve of a near wire and a pass-B curve of the far wire behind it agree on
    the plane where their interpretation planes meet, but on the far wire's plane, which
    the pass-B curves fix, the near wire's curve lies off by its sag parallax. A curve
    moves to the group it agrees with clearly better there (the median over that group's
    curves of other photos, under 1/sqrt(DEPTH_AGREEMENT_RATIO) of its own group's); when
    that group holds a curve of its photo beside it, the two swap if that lowers the sum
    of their agreements as clearly. The group joined must still be ``compatible``."""
    groups = [list(g) for g in groups]
    clear = DEPTH_AGREEMENT_RATIO ** 0.5
    for _ in range(rounds):
        live = [gi for gi, g in enumerate(groups) if len({curves[i].seq for i in g}) >= 2]
        planes = {gi: dep.best(groups[gi]) for gi in live}
        live = [gi for gi in live if planes[gi] is not None]
        # a pair's agreement on a group's plane, measured once a round (the planes stay)
        known: dict[tuple[int, int, int], float] = {}

        def agreement(i: int, gi: int, without: int | None = None, planes=planes,
                      known=known) -> float:
            js = [j for j in groups[gi] if j != i and j != without
                  and curves[j].seq != curves[i].seq]
            new = [j for j in js if (gi, min(i, j), max(i, j)) not in known]
            if new:
                px = dep.pair_px(np.full(len(new), i), np.array(new),
                                 np.full(len(new), planes[gi][0]))
                known.update(((gi, min(i, j), max(i, j)), x) for j, x in zip(new, px))
            v = [known[gi, min(i, j), max(i, j)] for j in js]
            v = [x for x in v if np.isfinite(x)]
            return float(np.median(v)) if v else np.inf

        def candidates(gi: int, live=live) -> list[int]:
            return [h for h in live if h != gi] if gi in live else []

        def clashes(i: int, k: int) -> bool:  # one photo: a swap, not a second curve
            return curves[k].seq == curves[i].seq

        if not move_to_better_groups(curves, groups, agreement, candidates, clashes,
                                     compatible, clear, options=3, swaps=True,
                                     order="curves"):
            break
    return [g for g in groups if g]

"""What the wires say about the line they belong to: which are shield wires, where the
supports (towers, poles) stand, and whether each span agrees with them.

Everything here is derived from the reconstructed wires' geometry and the points the
photos gave (SfM, dense stereo); nothing is assumed about the line's design.

- **Spans**: wires whose stretches overlap along the line (more than half of the
  shorter one) hang in one span.
- **Shield wires** (LAS class 13): in a span of at least ``MIN_CONDUCTORS`` wires
  (one three-phase circuit), the top level of wires (heights within ``LEVEL_M`` of
  each other at a common place along the line) when it holds at most
  ``MAX_SHIELDS`` wires and lies further above the next level than any two levels of
  the wires under it lie apart (by ``3 sigma`` of the heights at least). A line with
  no level above its conductors (a horizontal single circuit without shields, the
  two layers of a double circuit) gets none; so does any span where the top level is
  not set apart that way: there the data does not tell a shield wire from a phase.
- **Supports** (LAS class 15): where the ends of two spans' wires meet (a wire
  cannot bend in mid-air: a support is there), or where the ends of a span's wires
  stand over a column of points rising from the ground to the wires' height (the
  support itself, seen by the photos). A wire end with neither is where the photos
  stopped seeing the wire, not a support.
- **Span vs supports**: a wire is inconsistent with the supports when its own
  stretch runs on past a support of its span by more than ``END_MEET_M`` (two spans
  read as one catenary), or its catenary at a support lies above the support's
  highest point or under the ground there (it cannot hang from it).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np

from .wire_fit import WireResult

# heights of one level: bundle sub-conductors lie 0.3-0.45 m apart (IEC; the simulator's
# 0.3-0.45 m), phases at least 1 m (distribution lines; the simulator's 1-6 m): a level
# is the wires within 0.75 m, half-way
LEVEL_M = 0.75
MIN_CONDUCTORS = 3  # one three-phase circuit under the shield wire(s)
MAX_SHIELDS = 2  # lines carry one or two earth wires
# wire ends meet at one support: a crossarm is ~1-2 m deep along the line, and a wire's
# seen stretch ends within ~1 m of where its last 0.5 m bin was (wire_fit's binning and
# the last photo's partial view): 2 m + 2 x 1 m
END_MEET_M = 4.0
# a support's column of points: 1 m height bins from 2 m over the ground (bushes, fences
# below) to the wires; a lattice tower or pole fills most of them, a tree's crown only
# its upper part; kept within this horizontal distance of the wire ends (half a
# crossarm's depth and the ends' spread, END_MEET_M)
COLUMN_BIN_M = 1.0
# the photos stop short of a tower by a share of the span (they look along the line: the
# tower hides in the crossarm's clutter); one support in a gap under a tenth of the span
JOIN_SHARE = 0.1
COLUMN_FILL = 0.6  # share of the bins holding a point (a tree's crown: its top third)
COLUMN_RADIUS_M = END_MEET_M
GROUND_RADIUS_M = 15.0  # the local ground: the low points this far around
ABOVE_TOP_TOL_M = 1.0  # a wire attaches at most this far above the highest support point


@dataclass
class Support:
    position_enu_m: np.ndarray  # (3,) on the ground under the wires' ends
    top_m: float | None  # the highest point of its column (enu z); None: not seen
    wire_ends: list[tuple[int, int]]  # (wire index, 0 = start / 1 = end)
    evidence: str  # "spans meet" or "column of points"
    points_enu: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))

    def to_json(self) -> dict:
        return {"position_enu_m": np.round(self.position_enu_m, 3).tolist(),
                "top_m": None if self.top_m is None else round(self.top_m, 3),
                "wire_ends": [list(e) for e in self.wire_ends], "evidence": self.evidence,
                "points": len(self.points_enu)}


@dataclass
class LineModel:
    spans: list[list[int]]  # wire indices per span
    shield_wires: list[int]
    supports: list[Support]
    inconsistent: dict[int, list[str]]  # wire index -> reasons (span vs supports)
    notes: list[str]  # what was not assigned and why

    def to_json(self) -> dict:
        return {"spans": self.spans, "shield_wires": self.shield_wires,
                "supports": [s.to_json() for s in self.supports],
                "notes": self.notes}


def _line_axis(wires: list[WireResult]) -> np.ndarray:
    """The line's horizontal direction: the wires' own axes, one sign."""
    ref = wires[0].along[:2]
    d = sum((w.along[:2] if w.along[:2] @ ref >= 0 else -w.along[:2]) for w in wires)
    d = np.asarray(d, float)
    return np.array([*(d / np.linalg.norm(d)), 0.0])


def _extent(w: WireResult, axis: np.ndarray) -> tuple[float, float]:
    u = w.points_enu @ axis
    return float(u.min()), float(u.max())


def _height_at(w: WireResult, axis: np.ndarray, u: float) -> float:
    uu = w.points_enu @ axis
    o = np.argsort(uu)
    return float(np.interp(u, uu[o], w.points_enu[o, 2]))


def _end_point(w: WireResult, axis: np.ndarray, which: int) -> np.ndarray:
    u = w.points_enu @ axis
    return w.points_enu[int(np.argmin(u) if which == 0 else np.argmax(u))]


def spans_of(wires: list[WireResult], axis: np.ndarray) -> list[list[int]]:
    ext = [_extent(w, axis) for w in wires]
    spans: list[list[int]] = []
    for i in np.argsort([e[0] for e in ext]):
        for sp in spans:
            lo = max(min(ext[j][0] for j in sp), ext[i][0])
            hi = min(max(ext[j][1] for j in sp), ext[i][1])
            shorter = min(ext[i][1] - ext[i][0], max(ext[j][1] - ext[j][0] for j in sp))
            if hi - lo > 0.5 * shorter:
                sp.append(int(i))
                break
        else:
            spans.append([int(i)])
    return spans


def shield_wires_of(wires: list[WireResult], span: list[int], axis: np.ndarray,
                    sigma_m: np.ndarray) -> tuple[list[int], str | None]:
    """The span's shield wires by the rule in the module's docstring, or a note why
    none is assigned."""
    if len(span) < MIN_CONDUCTORS + 1:
        return [], (f"span of wires {span}: {len(span)} wire(s), too few to tell shield "
                    f"wires from conductors (at least {MIN_CONDUCTORS} conductors under them)")
    lo = max(_extent(wires[i], axis)[0] for i in span)
    hi = min(_extent(wires[i], axis)[1] for i in span)
    u = 0.5 * (lo + hi)
    z = np.array([_height_at(wires[i], axis, u) for i in span])
    order = np.argsort(-z)
    levels: list[list[int]] = [[int(order[0])]]
    for k in order[1:]:
        if z[levels[-1][-1]] - z[k] < LEVEL_M:
            levels[-1].append(int(k))
        else:
            levels.append([int(k)])
    top = levels[0]
    if len(levels) < 2 or len(top) > MAX_SHIELDS:
        return [], (f"span of wires {span}: no level of at most {MAX_SHIELDS} wires above "
                    f"the others: no shield wire told apart")
    gap = min(z[top]) - max(z[levels[1]])
    gaps_below = [min(z[a]) - max(z[b]) for a, b in itertools.pairwise(levels[1:])]
    # a difference of two wires' heights: sqrt(2) x the larger sigma; 3 of those
    margin = 3 * np.sqrt(2) * float(np.max(sigma_m[span]))
    if gap > max(gaps_below, default=0.0) + margin and gap > LEVEL_M + margin:
        return [span[i] for i in top], None
    return [], (f"span of wires {span}: the top level lies {gap:.1f} m above the next, no "
                f"further apart than the levels under it: no shield wire told apart")


def _ground_z(points: np.ndarray, xy: np.ndarray) -> float | None:
    if not len(points):
        return None
    d = np.linalg.norm(points[:, :2] - xy, axis=1)
    near = points[d < GROUND_RADIUS_M]
    return float(np.percentile(near[:, 2], 5)) if len(near) >= 5 else None


def _column(points: np.ndarray, xy: np.ndarray, ground: float, wire_z: float
            ) -> np.ndarray | None:
    """The points standing from the ground to the wires at ``xy``, if they fill the
    height bins as a support does."""
    if not len(points):
        return None
    d = np.linalg.norm(points[:, :2] - xy, axis=1)
    near = points[(d < COLUMN_RADIUS_M) & (points[:, 2] > ground + 2.0)]
    edges = np.arange(ground + 2.0, wire_z - COLUMN_BIN_M + 1e-9, COLUMN_BIN_M)
    if len(edges) < 3 or not len(near):
        return None
    filled = np.unique(np.floor((near[:, 2] - ground - 2.0) / COLUMN_BIN_M)).astype(int)
    filled = filled[(filled >= 0) & (filled < len(edges))]
    reaches = near[:, 2].max() > wire_z - 2 * COLUMN_BIN_M
    return near if len(filled) >= COLUMN_FILL * len(edges) and reaches else None


def line_model(wires: list[WireResult], points_enu: np.ndarray | None,
               sigma_m: np.ndarray | None = None) -> LineModel:
    """Spans, shield wires, supports and the span-vs-supports check of ``wires`` (the
    plausible ones; indices into this list). ``points_enu``: what the photos saw (SfM
    and dense points); ``sigma_m``: each wire's height sigma (default 0.1 m)."""
    notes: list[str] = []
    if not wires:
        return LineModel([], [], [], {}, ["no wires"])
    pts = np.zeros((0, 3)) if points_enu is None else np.asarray(points_enu, float)
    sig = np.full(len(wires), 0.1) if sigma_m is None else np.asarray(sigma_m, float)
    axis = _line_axis(wires)
    spans = spans_of(wires, axis)
    shields: list[int] = []
    for sp in spans:
        sh, note = shield_wires_of(wires, sp, axis, sig)
        shields += sh
        if note:
            notes.append(note)
    # wire ends along the line, grouped where they meet
    ends = [(i, k, _end_point(w, axis, k)) for i, w in enumerate(wires) for k in (0, 1)]
    ends.sort(key=lambda e: float(e[2] @ axis))
    groups: list[list[tuple[int, int, np.ndarray]]] = []
    for e in ends:
        if groups and float(e[2] @ axis) - float(groups[-1][-1][2] @ axis) < END_MEET_M:
            groups[-1].append(e)
        else:
            groups.append([e])
    span_of = {i: n for n, sp in enumerate(spans) for i in sp}
    groups = _join_facing(groups, wires, axis, span_of)
    supports: list[Support] = []
    for g in groups:
        xy = _meeting_xy(g, wires, axis)
        wire_z = float(min(e[2][2] for e in g))
        ground = _ground_z(pts, xy)
        meet = len({span_of[e[0]] for e in g}) > 1 and {e[1] for e in g} == {0, 1}
        col = None if ground is None else _column(pts, xy, ground, wire_z)
        if not meet and col is None:
            continue
        gz = ground if ground is not None else wire_z - float(
            np.median([_height_over(wires[e[0]], pts) for e in g]))
        supports.append(Support(np.array([*xy, gz if np.isfinite(gz) else 0.0]),
                                None if col is None else float(col[:, 2].max()),
                                [(int(e[0]), int(e[1])) for e in g],
                                "spans meet" if meet else "column of points",
                                np.zeros((0, 3)) if col is None else col))
    if not supports:
        notes.append("no support found: the wires' ends neither meet another span's nor "
                     "stand over a column of points (the photos may not reach the towers)")
    inconsistent = _span_vs_supports(wires, spans, supports, axis, pts)
    return LineModel(spans, sorted(shields), supports, inconsistent, notes)


def _join_facing(groups, wires, axis, span_of):
    """A group of wire ends of one span followed by a group of wire starts of the next
    one (a gap with no wire in it): one support stands in that gap, where the photos did
    not see the wires up to it. Joined when the gap is under ``JOIN_SHARE`` of the
    shorter span (+ END_MEET_M)."""
    out = [groups[0]] if groups else []
    for g in groups[1:]:
        prev = out[-1]
        gap = min(float(e[2] @ axis) for e in g) - max(float(e[2] @ axis) for e in prev)
        spans_prev = {span_of[e[0]] for e in prev if e[1] == 1}
        spans_next = {span_of[e[0]] for e in g if e[1] == 0}
        facing = ({e[1] for e in prev} == {1} and {e[1] for e in g} == {0}
                  and spans_prev and spans_next and not spans_prev & spans_next)
        if facing:
            length = min(np.ptp([_extent(wires[e[0]], axis) for e in prev + g], axis=1))
            if gap < END_MEET_M + JOIN_SHARE * length:
                out[-1] = prev + g
                continue
        out.append(g)
    return out


def _meeting_xy(g, wires, axis) -> np.ndarray:
    """Where a group's wire ends meet: for ends of two spans, where the extrapolated
    catenaries of the wires at the same place across the line (lateral within LEVEL_M)
    reach the same height (a wire is continuous through its clamp); else the ends'
    middle."""
    ends = [e for e in g if e[1] == 1]
    starts = [e for e in g if e[1] == 0]
    lo = max(float(e[2] @ axis) for e in ends) if ends else None
    hi = min(float(e[2] @ axis) for e in starts) if starts else None
    mid = np.mean([e[2][:2] for e in g], axis=0)
    if lo is None or hi is None or hi <= lo:
        return mid
    left = np.array([-axis[1], axis[0]])
    us = []
    for a in ends:
        wa = wires[a[0]]
        for b in starts:
            wb = wires[b[0]]
            if abs((a[2][:2] - b[2][:2]) @ left) > LEVEL_M or wa.catenary is None \
                    or wb.catenary is None:
                continue
            u = np.linspace(lo, hi, 50)
            pa = a[2][:2][None] + np.outer(u - float(a[2] @ axis), axis[:2])
            za = wa.catenary.z(pa @ wa.along[:2])
            zb = wb.catenary.z(pa @ wb.along[:2])
            dz = za - zb
            k = np.nonzero(np.diff(np.sign(dz)))[0]
            if len(k):
                us.append(float(u[k[0]]))
    if not us:
        return mid
    u0 = float(np.median(us))
    return mid + (u0 - float(np.append(mid, 0.0) @ axis)) * axis[:2]


def _height_over(w: WireResult, pts: np.ndarray) -> float:
    from .wire_fit import height_above_ground

    h = height_above_ground(w.points_enu, pts if len(pts) else None)
    return float("nan") if h is None else h


def _span_vs_supports(wires, spans, supports, axis, pts) -> dict[int, list[str]]:
    out: dict[int, list[str]] = {}
    for i, w in enumerate(wires):
        lo, hi = _extent(w, axis)
        for s in supports:
            us = float(s.position_enu_m @ axis)
            mine = any(e[0] == i for e in s.wire_ends)
            if lo + END_MEET_M < us < hi - END_MEET_M:
                out.setdefault(i, []).append(
                    f"its stretch runs {min(us - lo, hi - us):.0f} m on past the support at "
                    f"({s.position_enu_m[0]:.0f}, {s.position_enu_m[1]:.0f}) m "
                    f"({s.evidence}): two spans read as one catenary")
            elif mine and w.catenary is not None:
                p = s.position_enu_m
                z = float(w.catenary.z(np.array([p @ w.along]))[0])
                if s.top_m is not None and z > s.top_m + ABOVE_TOP_TOL_M:
                    out.setdefault(i, []).append(
                        f"its catenary reaches the support at ({p[0]:.0f}, {p[1]:.0f}) m "
                        f"{z - s.top_m:.1f} m above the support's highest point: it cannot "
                        f"hang from it")
                elif z < p[2]:
                    out.setdefault(i, []).append(
                        f"its catenary meets the support at ({p[0]:.0f}, {p[1]:.0f}) m "
                        f"{p[2] - z:.1f} m under the ground there")
    return out

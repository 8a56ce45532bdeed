"""Per-curve measurements that tell a wire from what only looks like one.

Every feature is free of the photo's size: lengths are over the photo's diagonal,
widths over the curve's own width, contrasts over the noise beside the curve. They
feed the curve classifier (``seg_confidence``); the names say what each measures:

- a wire's two sides differ from it alike (``step_ratio`` small); a kerb, a field
  border or a building edge is a step (``step_ratio`` near 1);
- a wire keeps its width along the curve; a painted road line seen in perspective
  widens towards the camera (``width_growth``), and is wider than a wire
  (``width_rel``: width over the photo's diagonal, in thousandths);
- paint is saturated (yellow) (``sat_excess``);
- a wire spans the photo on a straight line or a shallow catenary (``span_frac``,
  ``sag_frac``, ``length_frac``) and often runs beside parallel ones (``parallel``);
- texture on one side only (a hedge against a lawn) gives ``texture_asym``;
- a wire hangs in the air and crosses whatever lies below it, so the ground beside it
  changes along its length (``side_var``); a painted line or a kerb keeps the same
  asphalt or concrete beside it all the way;
- paint has a flat top and sharp edges (``plateau``: width at 80 % of the contrast over
  the width at 50 %, near 1), a wire's profile is the lens's blur, rounded (lower);
- the dark gap between two painted lines (a double yellow line) or the bright one between
  two dark seams is a "line" only against its painted neighbours: further out (past the
  sides, ``outer_ratio``) the road has the gap's own level, where a wire still differs
  from the ground beyond; and its sides are saturated paint (``side_sat``);
- paint lies on the ground and has the ground's texture on both sides (asphalt, grass);
  a cable seen against the sky has smooth sky on both sides, however thick it is
  (``side_texture``: the sides' grey-level spread, the smoother side's, in grey levels
  over 255, log scale); a thick cable near the camera is thick *and* smooth-sided, a
  painted line thick and textured-sided, so width alone need not count against a curve;
- a cable keeps one width along its length (``width_cv``: the spread of the width
  measured profile by profile, over its median); a painted line's paint wears and a
  kerb's shadow comes and goes;
- a cable crosses the frame or ends at its support, so its ends lie at the frame's
  border (``border_ends``: the fraction of its two ends there, as the detector found
  them); a painted dash, a kerb's end, a seam between slabs ends inside the frame.
"""

from __future__ import annotations

import cv2
import numpy as np

from .wires2d import Wire2D, border_ends, normals_of

MEASURED = ("length_frac", "span_frac", "coverage", "rms_rel", "sag_frac", "snr", "contrast",
           "step_ratio", "steady", "width_rel", "width_growth", "sat_excess", "brightness",
           "texture_asym", "parallel", "polarity", "heuristic", "side_var", "plateau",
           "outer_ratio", "side_sat", "side_texture", "width_cv", "border_ends")
MAX_SAMPLES = 256  # profiles per curve: enough for medians, cheap at 6000x4000


def _resample(pts: np.ndarray, n: int) -> np.ndarray:
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] <= 0:
        return pts[:1]
    t = np.linspace(0.0, s[-1], n)
    return np.column_stack([np.interp(t, s, pts[:, 0]), np.interp(t, s, pts[:, 1])])


def _chord_in_image(p0: np.ndarray, direction: np.ndarray, w: int, h: int) -> float:
    """Length of the straight line through ``p0`` along ``direction`` inside the photo."""
    ts = []
    for k, lim in ((0, w - 1), (1, h - 1)):
        if abs(direction[k]) > 1e-9:
            ts += [(0 - p0[k]) / direction[k], (lim - p0[k]) / direction[k]]
    ts = sorted(ts)
    inside = [t for t in ts if -0.5 <= (p0 + t * direction)[0] <= w - 0.5 and
              -0.5 <= (p0 + t * direction)[1] <= h - 0.5]
    return float(max(inside) - min(inside)) if len(inside) >= 2 else 1.0


def _saturation(bgr: np.ndarray) -> np.ndarray:
    hi = bgr.max(axis=-1)
    return 255.0 * (hi - bgr.min(axis=-1)) / np.maximum(hi, 1.0)


def curve_features(gray: np.ndarray, color: np.ndarray | None, wire: Wire2D,
                   others: list[Wire2D], extra: dict[str, float]) -> dict[str, float]:
    """The features of one curve (see the module text); ``extra`` holds what the detector
    measured (``coverage``, ``rms_px``, ``heuristic``)."""
    h, w = gray.shape
    diag = float(np.hypot(h, w))
    pts = wire.points_px
    length = wire.length_px
    n = int(np.clip(length / 2, 8, MAX_SAMPLES))
    q = _resample(pts, n)
    nrm = normals_of(q, smooth=4)
    width = max(1.0, float(wire.width_px))
    r_core = width / 2 + 1.0
    r_side = int(np.ceil(width / 2 + 2 + max(3.0, 1.5 * width)))
    # the outer band: as far again past the sides (a painted neighbour is as wide as the
    # gap between two, or wider: a double yellow line at 4K is 10 px paint, 10 px gap)
    r_outer = r_side + int(np.ceil(max(4.0, 2.0 * width)))
    offs = np.arange(-r_outer, r_outer + 1, dtype=np.float32)
    xs = (q[:, :1] + nrm[:, :1] * offs[None]).astype(np.float32)
    ys = (q[:, 1:2] + nrm[:, 1:2] * offs[None]).astype(np.float32)
    g = cv2.remap(gray, xs, ys, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
                  ).astype(np.float32)
    sign = 1.0 if wire.polarity > 0 else -1.0
    core = np.abs(offs) <= r_core
    left = (offs < -(width / 2 + 2)) & (offs >= -r_side)
    right = (offs > width / 2 + 2) & (offs <= r_side)
    outer = np.abs(offs) > r_side
    centre = (g[:, core] * sign).max(axis=1) * sign
    gl, gr = np.median(g[:, left], axis=1), np.median(g[:, right], axis=1)
    contrast_i = (centre - 0.5 * (gl + gr)) * sign
    noise_i = 0.5 * (g[:, left].std(axis=1) + g[:, right].std(axis=1)) + 1.0
    step_i = np.abs(gl - gr)
    # width at half contrast, per profile, from the signed profile above the side level
    # widths at 50 % and 80 % of the contrast, on the profile sampled 4x finer (quarter px)
    prof = (g - 0.5 * (gl + gr)[:, None]) * sign
    inner = prof[:, np.abs(offs) <= r_side - 1]
    pos = np.arange(0, inner.shape[1] - 1 + 1e-9, 0.25)
    i0 = np.minimum(pos.astype(int), inner.shape[1] - 2)
    t = pos - i0
    fine = inner[:, i0] * (1 - t) + inner[:, i0 + 1] * t
    peak = np.maximum(contrast_i, 1e-3)[:, None]
    width_i = (fine > 0.5 * peak).sum(axis=1) / 4.0
    width80_i = (fine > 0.8 * peak).sum(axis=1) / 4.0
    level = 0.5 * (gl + gr)
    scale_i = np.median(np.abs(contrast_i)) + 1.0
    third = max(1, n // 3)
    w_a = np.median(width_i[:third]) + 0.5
    w_b = np.median(width_i[-third:]) + 0.5  # + 0.5 px: a 1 px wire's width is not noise
    outer_level = np.median(g[:, outer], axis=1)
    outer_ratio = float(np.median((centre - outer_level) * sign / np.maximum(
        np.abs(contrast_i), 1.0)))
    if color is not None and color.ndim == 3:
        s = _saturation(cv2.remap(color, xs, ys, cv2.INTER_LINEAR,
                                  borderMode=cv2.BORDER_REPLICATE).astype(np.float32))
        side_s = 0.5 * (np.median(s[:, left], 1) + np.median(s[:, right], 1))
        sat_excess = float(np.median(s[:, core].mean(axis=1) - side_s))
        side_sat = float(np.median(side_s - np.median(s[:, outer], 1)))
    else:
        sat_excess = side_sat = 0.0
    sl, sr = g[:, left].std(axis=1) + 1.0, g[:, right].std(axis=1) + 1.0
    d = pts[-1] - pts[0]
    chord = float(np.linalg.norm(d))
    u = d / max(chord, 1e-9)
    dev = (pts - pts[0]) @ np.array([-u[1], u[0]])
    parallel = 0
    for o in others:
        if o is wire:
            continue
        do = o.points_px[-1] - o.points_px[0]
        if abs(float(do @ u)) / max(float(np.linalg.norm(do)), 1e-9) > np.cos(np.radians(4)):
            parallel += 1
    return {
        "length_frac": length / diag,
        "span_frac": min(1.0, chord / _chord_in_image(pts[0], u, w, h)),
        "coverage": float(extra.get("coverage", 1.0)),
        "rms_rel": float(extra.get("rms_px", 0.0)) / width,
        "sag_frac": float(np.ptp(dev)) / max(chord, 1.0),
        "snr": float(np.log1p(max(0.0, np.median(contrast_i / noise_i)))),
        "contrast": float(np.median(contrast_i)) / 255.0,
        "step_ratio": float(np.median(step_i / (np.abs(contrast_i) + step_i + 1.0))),
        "steady": float(np.mean(contrast_i > 2 * noise_i)),
        "width_rel": 1000.0 * float(np.median(width_i)) / diag,
        "width_growth": float(abs(np.log(w_a / w_b))),
        "sat_excess": sat_excess / 255.0,
        "brightness": float(np.median(centre)) / 255.0,
        "texture_asym": float(np.median(np.abs(np.log(sl / sr)))),
        "parallel": float(np.log1p(parallel)),
        "polarity": float(wire.polarity),
        "heuristic": float(extra.get("heuristic", wire.confidence)),
        "side_var": float(np.median(np.abs(level - np.median(level))) / scale_i),
        "plateau": float(np.median(width80_i / np.maximum(width_i, 0.25))),
        "outer_ratio": float(np.clip(outer_ratio, -3.0, 3.0)),
        "side_sat": side_sat / 255.0,
        # sl, sr carry + 1 grey level (JPEG's quantisation floor): a flat sky is not log(0)
        "side_texture": float(np.log(np.median(np.minimum(sl, sr)) / 255.0)),
        "width_cv": float(np.median(np.abs(width_i - np.median(width_i))) /
                          (np.median(width_i) + 0.5)),
        # as the detector found the curve (segment_ridge._to_wire: within its ridge kernel's
        # reach); a curve made by hand: within 0.005 x the diagonal, that reach (3 x 2.6 px)
        # at the detector's 1600 px working size
        "border_ends": float(extra.get("border_ends", border_ends(pts, w, h, 0.005 * diag))),
    }

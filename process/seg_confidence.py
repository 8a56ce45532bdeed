"""The curve classifier: the probability that a detected curve is a wire.

A logistic regression on the curve's features (``FEATURES`` of those ``seg_features`` measures, each
standardised, plus its square so that "too wide" and "too narrow" can both count
against a curve). The coefficients live in ``seg_confidence.json`` beside this
file, written by ``bench/segmentation.py --train`` (which says the data it was
trained on); without that file the detector's own heuristic score is kept.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

# The features the classifier reads (seg_features measures more). Left out, because on
# the three real sets they stand for the sets, not for wires: ``polarity`` and
# ``brightness`` (nearly every wire there is brighter than the ground below it: the fit
# learnt "dark = no wire", false for every wire against the sky) and ``sag_frac`` (their
# wires run nearly straight across the frame, so a sagging catenary seen from the side
# scored 0.02 on a clean synthetic sky; how much a wire sags in a photo is the viewpoint's).
FEATURES = ("length_frac", "span_frac", "coverage", "rms_rel", "snr", "contrast",
            "step_ratio", "steady", "width_rel", "width_growth", "sat_excess",
            "texture_asym", "parallel", "heuristic", "side_var", "plateau", "outer_ratio",
            "side_sat", "side_texture", "width_cv", "border_ends")
CLIP_SIGMA = 3.0  # a feature beyond this many training sigmas counts as this far, no further

MODEL_PATH = Path(__file__).with_name("seg_confidence.json")


@dataclass(frozen=True)
class CurveClassifier:
    features: tuple[str, ...]
    mean: np.ndarray
    scale: np.ndarray
    coef: np.ndarray  # (2 * len(features),): linear terms then squares
    intercept: float
    meta: dict

    def design(self, rows: list[dict[str, float]]) -> np.ndarray:
        x = np.array([[r[f] for f in self.features] for r in rows], float).reshape(-1,
                                                                                     len(self.features))
        z = (x - self.mean) / self.scale
        z = np.clip(z, -CLIP_SIGMA, CLIP_SIGMA)  # far outside the training range: no more say
        return np.hstack([z, z * z])

    def probability(self, rows: list[dict[str, float]]) -> np.ndarray:
        if not rows:
            return np.zeros(0)
        return 1.0 / (1.0 + np.exp(-(self.design(rows) @ self.coef + self.intercept)))

    def to_json(self) -> dict:
        return {"features": list(self.features), "mean": self.mean.tolist(),
                "scale": self.scale.tolist(), "coef": self.coef.tolist(),
                "intercept": self.intercept, "meta": self.meta}

    @classmethod
    def from_json(cls, d: dict) -> CurveClassifier:
        return cls(tuple(d["features"]), np.array(d["mean"]), np.array(d["scale"]),
                   np.array(d["coef"]), float(d["intercept"]), d.get("meta", {}))


def fit(rows: list[dict[str, float]], labels: np.ndarray, l2: float = 1.0,
        features: tuple[str, ...] = FEATURES, meta: dict | None = None,
        weights: np.ndarray | None = None) -> CurveClassifier:
    """L2-regularised logistic regression by Newton's method (IRLS); ``weights`` per
    curve (mean 1), e.g. so that each data set counts alike."""
    x = np.array([[r[f] for f in features] for r in rows], float)
    mean = x.mean(0)
    scale = x.std(0)
    scale = np.where(scale > 1e-9, scale, 1.0)
    model = CurveClassifier(features, mean, scale, np.zeros(2 * len(features)), 0.0, meta or {})
    a = np.hstack([model.design(rows), np.ones((len(rows), 1))])
    y = np.asarray(labels, float)
    sw = np.ones(len(y)) if weights is None else np.asarray(weights, float)
    beta = np.zeros(a.shape[1])
    reg = l2 * np.eye(a.shape[1])
    reg[-1, -1] = 0.0
    for _ in range(50):
        p = 1.0 / (1.0 + np.exp(-np.clip(a @ beta, -30, 30)))
        grad = a.T @ (sw * (p - y)) + reg @ beta
        hess = (a * (sw * p * (1 - p))[:, None]).T @ a + reg
        step = np.linalg.solve(hess + 1e-9 * np.eye(len(beta)), grad)
        beta -= step
        if np.max(np.abs(step)) < 1e-7:
            break
    return CurveClassifier(features, mean, scale, beta[:-1], float(beta[-1]), meta or {})


_cache: dict[str, CurveClassifier | None] = {}


def load(path: str | Path = MODEL_PATH) -> CurveClassifier | None:
    """The stored classifier, or None when there is none (the heuristic score stays)."""
    key = str(path)
    if key not in _cache:
        p = Path(path)
        _cache[key] = CurveClassifier.from_json(json.loads(p.read_text())) if p.exists() \
            else None
    return _cache[key]

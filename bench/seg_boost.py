"""Gradient-boosted trees in numpy: a non-linear curve classifier to set beside the shipped
logistic regression (process/seg_confidence.py) on the same held-back folds.

Logistic loss, Newton boosting (each tree fits gradient over hessian, leaf value
-G / (H + lam)), features cut at their training quantiles (``bins`` per feature), trees of
``depth`` levels. A linear model cannot say "thick *and* smooth-sided = cable, thick and
textured-sided = paint"; a depth-2 tree can. Not shipped: on the held-back folds it did not
beat the logistic regression (bench/segmentation.py --boosted prints both).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class _Tree:
    feature: np.ndarray  # per node: feature index, -1 at a leaf
    bin: np.ndarray  # per node: go left when the sample's bin <= this
    left: np.ndarray
    right: np.ndarray
    value: np.ndarray  # per node: leaf value (margin units)

    def predict(self, xb: np.ndarray) -> np.ndarray:
        node = np.zeros(len(xb), int)
        rows = np.arange(len(xb))
        while True:
            f = self.feature[node]
            inner = f >= 0
            if not inner.any():
                return self.value[node]
            go_left = xb[rows, np.maximum(f, 0)] <= self.bin[node]
            node = np.where(inner, np.where(go_left, self.left[node], self.right[node]), node)


def _grow(xb: np.ndarray, g: np.ndarray, h: np.ndarray, n_bins: int, depth: int, lam: float,
          min_hess: float) -> _Tree:
    feat: list[int] = []
    cut: list[int] = []
    left: list[int] = []
    right: list[int] = []
    value: list[float] = []

    def node(idx: np.ndarray, level: int) -> int:
        k = len(feat)
        gs, hs = float(g[idx].sum()), float(h[idx].sum())
        feat.append(-1)
        cut.append(0)
        left.append(-1)
        right.append(-1)
        value.append(-gs / (hs + lam))
        if level == depth or len(idx) < 2:
            return k
        best_gain, best_f, best_b = 1e-12, -1, 0
        base = gs * gs / (hs + lam)
        for j in range(xb.shape[1]):
            gl = np.cumsum(np.bincount(xb[idx, j], g[idx], n_bins))[:-1]
            hl = np.cumsum(np.bincount(xb[idx, j], h[idx], n_bins))[:-1]
            gr, hr = gs - gl, hs - hl
            gain = gl * gl / (hl + lam) + gr * gr / (hr + lam) - base
            gain[(hl < min_hess) | (hr < min_hess)] = -np.inf
            b = int(np.argmax(gain))
            if gain[b] > best_gain:
                best_gain, best_f, best_b = float(gain[b]), j, b
        if best_f < 0:
            return k
        feat[k], cut[k] = best_f, best_b
        m = xb[idx, best_f] <= best_b
        left[k] = node(idx[m], level + 1)
        right[k] = node(idx[~m], level + 1)
        return k

    node(np.arange(len(g)), 0)
    return _Tree(np.array(feat), np.array(cut), np.array(left), np.array(right),
                 np.array(value))


@dataclass(frozen=True)
class BoostedTrees:
    features: tuple[str, ...]
    edges: np.ndarray  # (bins - 1, features): the quantile cuts
    trees: tuple[_Tree, ...]
    learning_rate: float
    base_margin: float

    def _binned(self, x: np.ndarray) -> np.ndarray:
        return np.stack([np.searchsorted(self.edges[:, j], x[:, j], side="left")
                         for j in range(x.shape[1])], axis=1)

    def probability(self, rows: list[dict[str, float]]) -> np.ndarray:
        if not rows:
            return np.zeros(0)
        x = np.array([[r[f] for f in self.features] for r in rows], float)
        xb = self._binned(x)
        margin = self.base_margin + self.learning_rate * sum(t.predict(xb) for t in self.trees)
        return 1.0 / (1.0 + np.exp(-margin))


def fit_boosted(rows: list[dict[str, float]], labels: np.ndarray,
                features: tuple[str, ...], weights: np.ndarray | None = None,
                rounds: int = 150, learning_rate: float = 0.1, depth: int = 2,
                lam: float = 1.0, min_hess: float = 1.0, bins: int = 24) -> BoostedTrees:
    """Fit on the curves ``rows`` (feature dicts) with 0/1 ``labels`` and per-curve
    ``weights`` (mean 1). The defaults are common textbook values, not tuned here."""
    x = np.array([[r[f] for f in features] for r in rows], float)
    y = np.asarray(labels, float)
    w = np.ones(len(y)) if weights is None else np.asarray(weights, float)
    edges = np.quantile(x, np.linspace(0, 1, bins + 1)[1:-1], axis=0).reshape(bins - 1, -1)
    model = BoostedTrees(tuple(features), edges, (), learning_rate, 0.0)
    xb = model._binned(x)
    p0 = float(np.clip(np.average(y, weights=w), 1e-3, 1 - 1e-3))
    base = float(np.log(p0 / (1 - p0)))
    margin = np.full(len(y), base)
    trees = []
    for _ in range(rounds):
        p = 1.0 / (1.0 + np.exp(-margin))
        tree = _grow(xb, w * (p - y), w * p * (1 - p), bins, depth, lam, min_hess)
        trees.append(tree)
        margin += learning_rate * tree.predict(xb)
    return BoostedTrees(tuple(features), edges, tuple(trees), learning_rate, base)

"""The truth scoring itself: distances are to the true wire, not to its samples."""

from __future__ import annotations

import numpy as np

from sim.score import _Polyline


def test_points_between_samples_are_on_the_wire() -> None:
    s = np.arange(0.0, 80.01, 0.25)  # the truth's sampling
    line = np.column_stack([s, np.zeros_like(s), 10 + (s - 40) ** 2 / 1300])
    mid = 0.5 * (line[:-1] + line[1:])  # half-way between samples: 12 cm from both
    # a chord midpoint lies below the curve by at most curvature * 0.125^2 / 2 (< 1e-5 m)
    assert np.max(_Polyline(line).distance(mid)) < 1e-4


def test_a_known_offset_is_measured() -> None:
    s = np.arange(0.0, 80.01, 0.25)
    line = np.column_stack([s, np.zeros_like(s), np.full_like(s, 10.0)])
    pts = np.column_stack([np.linspace(0.1, 79.9, 300), np.full(300, 0.07), np.full(300, 10.0)])
    assert np.allclose(_Polyline(line).distance(pts), 0.07, atol=1e-9)
    beyond = np.array([[-3.0, 0.0, 14.0]])  # past the end: to the end point
    assert np.isclose(_Polyline(line).distance(beyond)[0], 5.0)


def test_visible_runs_split_a_wire_where_it_leaves_the_frame() -> None:
    import numpy as np

    from sim.truth import visible_runs

    pts = np.arange(20, dtype=float).reshape(10, 2)
    seen = np.array([1, 1, 0, 1, 0, 0, 1, 1, 1, 0], bool)
    runs = visible_runs(pts, seen)
    assert [r.tolist() for r in runs] == [[[0, 1], [2, 3]], [[12, 13], [14, 15], [16, 17]]]
    assert visible_runs(pts, np.zeros(10, bool)) == []

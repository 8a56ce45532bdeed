"""Span jobs pool their plane azimuths where neighbours agree within their sigmas
(process/azimuth_pool.py); the solve with the azimuth held: tests/test_plane_uncertainty.py."""

from __future__ import annotations

import numpy as np
from scipy.stats import t as student_t

from process.azimuth_pool import CONFIDENCE, JobAzimuth, pool

DEG = np.radians(1.0)


def test_agreeing_neighbours_share_one_azimuth_a_turn_keeps_its_own() -> None:
    straight = [JobAzimuth(10.00 * DEG, 0.05 * DEG, 5), JobAzimuth(10.08 * DEG, 0.05 * DEG, 5),
                JobAzimuth(9.97 * DEG, 0.04 * DEG, 6)]
    phis, warnings = pool(straight)
    assert warnings == [] and len({round(p, 12) for p in phis}) == 1
    w = np.array([1 / 0.05 ** 2, 1 / 0.05 ** 2, 1 / 0.04 ** 2])
    assert abs(np.degrees(phis[0]) - (w @ [10.00, 10.08, 9.97]) / w.sum()) < 1e-9
    # a line turning 15 deg at the second support: the third job keeps its own, and says so
    turned = straight[:2] + [JobAzimuth(25.0 * DEG, 0.05 * DEG, 5)]
    phis, warnings = pool(turned)
    assert phis[0] == phis[1] is not None and phis[2] is None
    assert len(warnings) == 1 and "span jobs 1 and 2" in warnings[0]
    # a job with too few wires for a jackknife (sigma None) or without a result breaks
    # the run: nothing pooled across it
    for gap in (JobAzimuth(10.0 * DEG, None, 2), None):
        phis, _ = pool([straight[0], gap, straight[2]])
        assert phis == [None, None, None]


def test_the_tolerance_is_students_quantile_of_the_combined_sigma() -> None:
    s, n = 0.05 * DEG, 5
    tol = student_t.ppf(0.5 + CONFIDENCE / 2, n - 1) * np.hypot(s, s)
    inside = pool([JobAzimuth(0.0, s, n), JobAzimuth(0.99 * tol, s, n)])[0]
    outside = pool([JobAzimuth(0.0, s, n), JobAzimuth(1.01 * tol, s, n)])[0]
    assert inside[0] is not None and outside == [None, None]

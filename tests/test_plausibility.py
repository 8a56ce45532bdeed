"""Every wire carries its catenary's uncertainty; an implausible one is flagged in words."""

from __future__ import annotations

import numpy as np

from process.catenary import Catenary
from process.plausibility import MAX_CATENARY_A_M, catenary_uncertainty, check_wire
from process.wire_fit import WireResult, fit_catenary

ALONG = np.array([0.0, 1.0, 0.0])
NORMAL = np.array([1.0, 0.0, 0.0])


def make_wire(s: np.ndarray, z: np.ndarray, cat: Catenary | None) -> WireResult:
    pts = np.column_stack([np.full_like(s, 5.0), s, z])
    return WireResult(0, NORMAL, 5.0, ALONG, pts, cat, (float(s.min()), float(s.max())),
                      None if cat is None else float(np.sqrt(np.mean((z - cat.z(s)) ** 2))),
                      0.8, [0, 1, 2], len(s), 0)


def fitted_wire(rng: np.random.Generator, true: Catenary, s: np.ndarray, noise_m: float
                ) -> WireResult:
    z = true.z(s) + rng.normal(0, noise_m, len(s))
    return make_wire(s, z, fit_catenary(s, z, np.ones_like(s)))


def test_a_sagging_wire_passes_and_its_sag_sigma_matches_the_scatter_of_refits() -> None:
    rng = np.random.default_rng(3)
    true = Catenary.with_sag(0.0, 20.0, 120.0, 21.0, 2.0)  # a = ~900 m
    s = np.arange(0.0, 120.01, 0.5)
    wire = fitted_wire(rng, true, s, 0.05)
    chk = check_wire(wire)
    assert chk.ok, chk.reasons
    unc = chk.uncertainty
    assert unc.cov is not None and unc.cov.shape == (3, 3)
    assert 0.04 < unc.sigma_point_m < 0.06
    # Monte Carlo: fits on fresh noise scatter as the covariance says (within 35 %)
    sags = [fitted_wire(rng, true, s, 0.05).sag_m for _ in range(60)]
    assert 0.65 < np.std(sags) / unc.sag_m < 1.35, (np.std(sags), unc.sag_m)
    assert abs(wire.sag_m - 2.0) < 4 * unc.sag_m
    js = unc.to_json()
    assert js["sag_sigma_m"] > 0 and len(js["covariance_s0_z0_a"]) == 3


def test_a_straight_wire_read_as_a_catenary_is_flagged_in_words() -> None:
    """The degraded scene's wire: a = 476 874 m, vertex 1 km outside the span, sag 0.00 m."""
    rng = np.random.default_rng(4)
    s = np.arange(0.0, 42.01, 0.5)
    cat = Catenary(476_874.0, 1034.0 + 42.0, 18.0)
    z = cat.z(s) + rng.normal(0, 0.03, len(s))
    chk = check_wire(make_wire(s, z, cat))
    assert not chk.ok
    text = " ".join(chk.reasons)
    assert "476,874 m" in text and "beyond what any metal wire" in text
    assert "1,034 m outside the 42 m" in text
    assert "sag" in text and "not measured" in text
    assert cat.a_m > MAX_CATENARY_A_M


def test_a_wire_without_catenary_is_flagged() -> None:
    s = np.arange(0.0, 10.0, 0.5)
    chk = check_wire(make_wire(s, np.full_like(s, 12.0), None))
    assert not chk.ok and chk.reasons == ["no catenary fits its points"]
    assert catenary_uncertainty(make_wire(s, np.full_like(s, 12.0), None)) is None


def test_a_vertex_outside_the_seen_stretch_by_less_than_its_length_is_fine() -> None:
    """The photos saw the 60 m next to a tower: the lowest point lies 40 m beyond them."""
    rng = np.random.default_rng(5)
    true = Catenary(600.0, 100.0, 15.0)
    s = np.arange(0.0, 60.01, 0.5)
    wire = fitted_wire(rng, true, s, 0.03)
    chk = check_wire(wire)
    assert chk.ok, chk.reasons


def test_a_lowest_point_far_past_a_short_seen_stretch_is_fine_where_the_points_place_it() -> None:
    """40 m seen next to a tower, the lowest point 120 m beyond them, placed within ~4 m by
    the curvature the points show (random-24's good wires were set apart by a distance
    rule); the same geometry with the lowest point undetermined is flagged."""
    rng = np.random.default_rng(1)
    s = np.arange(0.0, 40.01, 0.5)
    chk = check_wire(fitted_wire(rng, Catenary(600.0, 160.0, 15.0), s, 0.03))
    assert chk.ok, chk.reasons
    s = np.arange(0.0, 30.01, 0.5)  # a = 3 km over 30 m: the lowest point is a guess
    chk = check_wire(fitted_wire(rng, Catenary(3000.0, 300.0, 15.0), s, 0.05))
    assert not chk.ok and "outside the 30 m" in " ".join(chk.reasons)

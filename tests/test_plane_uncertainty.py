"""The planes' azimuth and offset sigmas (process/plane_uncertainty.py), the across-line
error they give, and the planes solved again with the azimuth held (a span job taking
the azimuth pooled with its neighbours, process/azimuth_pool.py)."""

from __future__ import annotations

import numpy as np
from test_associate import photos

from process.associate import AssociationConfig, associate, sample_curves
from process.build_problem import build_problem
from process.fast_solver import FastConfig, solve_fast, solve_planes
from process.plane_uncertainty import PlaneSigma, plane_sigma

TRUE_PHI = np.pi / 2  # drone-3wire's line runs east: the planes' normal points north


def _solved(noise_px: float, seed: int, seqs=None):
    cam, poses, segs, truth_of, world = photos("drone-3wire", noise_px=noise_px, seed=seed)
    seqs = sorted(poses) if seqs is None else seqs
    ps = {s: poses[s] for s in seqs}
    assoc = associate(sample_curves({s: segs[s] for s in seqs}, cam, AssociationConfig()),
                      ps, cam, None)
    p = build_problem(cam, ps, assoc, {}, None)
    return p, solve_fast(p, FastConfig(refine_cameras=False)), world, truth_of


def test_the_azimuth_sigma_covers_its_error_under_pixel_noise() -> None:
    """Two jobs of 7 of drone-3wire's 11 photos at 1.5 px of noise (true cameras): the
    azimuth is 0.23-0.29 deg off, the stated sigma 0.2-0.45 deg (the jackknife's; the
    Jacobian's alone said 0.21-0.23)."""
    z = []
    for seqs, seed in ((range(7), 0), (range(4, 11), 1)):
        p, sol, _, _ = _solved(1.5, seed, seqs)
        s = plane_sigma(p, sol)
        assert s is not None and s.azimuth_jackknife_rad is not None
        assert s.azimuth_rad < np.radians(1.0)  # a sigma that says something
        z.append(abs(sol.state.phi - TRUE_PHI) / s.azimuth_rad)
    assert max(z) < 3.0, z


def test_planes_solved_again_with_the_azimuth_held() -> None:
    """Held at the true azimuth (true cameras, 0.25 px), the azimuth stays exactly there
    and each plane's offset comes within 2 cm of its wire's (fails if the azimuth is
    left free or the offsets are not solved again)."""
    p, sol, world, truth_of = _solved(0.25, 0)
    turned = solve_planes(p, sol, FastConfig(), sol.state.phi + np.radians(0.5))
    again = solve_planes(p, turned, FastConfig(), TRUE_PHI)
    assert again.state.phi == TRUE_PHI
    n = again.state.normal
    for track in p.tracks:
        wire = world.wires[truth_of[(track.curves[0].seq, track.curves[0].wire2d_id)]]
        true_offset = float(np.median(wire.points_enu_m @ n))
        assert abs(again.state.offsets[track.plane] - true_offset) < 0.02
        # the turned solve's offsets were off (the 0.5 deg moved them): the test can fail
        assert abs(turned.state.offsets[track.plane] - true_offset) > 0.02


def test_across_line_sigma_is_least_at_the_pivot_and_grows_with_the_turn() -> None:
    s_phi, s_o, pivot = np.radians(0.1), 0.01, 40.0
    # offsets in (phi, o): o = o_pivot + pivot * phi, so that the pivot sits 40 m along
    cov = np.array([[s_phi ** 2, pivot * s_phi ** 2],
                    [pivot * s_phi ** 2, s_o ** 2 + pivot ** 2 * s_phi ** 2]])
    ps = PlaneSigma(s_phi, s_phi, s_phi, 0.0, cov, 3)
    normal = np.array([0.0, 1.0, 0.0])  # along = (-1, 0, 0): s = -x
    at = lambda s: ps.across_m(0, normal, np.array([-s, 0.0, 0.0]))
    assert abs(at(pivot) - s_o) < 1e-12
    assert abs(at(pivot + 100.0) - np.hypot(s_o, 100.0 * s_phi)) < 1e-9
    assert abs(ps.across_m(0, normal, None) - np.hypot(s_o, pivot * s_phi)) < 1e-9
    # a larger reported azimuth sigma (the jackknife's) turns about the same pivot
    wide = PlaneSigma(3 * s_phi, s_phi, 3 * s_phi, 0.0, cov, 3)
    assert abs(wide.across_m(0, normal, np.array([-pivot, 0, 0])) - s_o) < 1e-12

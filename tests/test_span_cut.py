"""process/span_cut.py: a track over two spans of a straight line is cut at the support
between them, and a track of one span is left whole.

Geometry: a vertical plane x = 5 m (normal east, the line runs north), cameras 40 m in
front of it every 20 m along the line, 10 m up, looking east; 0.5 px noise."""

from __future__ import annotations

import numpy as np
import pytest

from process.camera_model import CameraModel, Pose
from process.problem import Curve, Problem, Track
from process.span_cut import split_at_supports

PLANE_X_M = 5.0
FOCAL_PX = 3000.0
CAMERA = CameraModel.simple(4000, 3000, FOCAL_PX)
# forward east, image down = enu down, image right = south
R_ENU_CAMERA = np.column_stack([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])


def _span(s0: float, s1: float, z0: float, z1: float, sag: float):
    """A parabola through (s0, z0) and (s1, z1), ``sag`` below their chord mid-span."""
    def z(s):
        t = (s - s0) / (s1 - s0)
        return z0 + (z1 - z0) * t - 4 * sag * t * (1 - t)
    return z


def _track(spans: list[tuple], rng) -> tuple[Problem, Track]:
    s = np.concatenate([np.linspace(a, b, 400, endpoint=False) for a, b, *_ in spans])
    z = np.concatenate([_span(*sp)(np.linspace(sp[0], sp[1], 400, endpoint=False))
                        for sp in spans])
    pts = np.column_stack([np.full_like(s, PLANE_X_M), s, z])
    poses, curves = [], []
    for i, along in enumerate(np.arange(s.min() - 10, s.max() + 11, 20.0)):
        pose = Pose(R_ENU_CAMERA, np.array([PLANE_X_M - 40.0, along, 10.0]))
        cam = (pts - pose.position_enu_m) @ R_ENU_CAMERA
        seen = np.abs(cam[:, 0] / cam[:, 2]) < 0.6  # about 60 deg across
        rays = cam[seen] / cam[seen, 2:3]
        rays[:, :2] += rng.normal(0, 0.5 / FOCAL_PX, (len(rays), 2))
        px = rays[:, :2] * FOCAL_PX + [2000, 1500]
        poses.append(pose)
        curves.append(Curve(i, 0, px, rays))
    problem = Problem(CAMERA, list(range(len(poses))), poses, [], 1, 0.0,
                      np.array([PLANE_X_M]))
    return problem, Track(curves, 0, 0)


def _along(problem: Problem, curve: Curve) -> np.ndarray:
    pose = problem.poses0[curve.seq]
    d = curve.rays @ pose.R_enu_camera.T
    lam = (PLANE_X_M - pose.position_enu_m[0]) / d[:, 0]
    return pose.position_enu_m[1] + lam * d[:, 1]


@pytest.mark.parametrize("heights", [(20.0, 20.0, 20.0), (26.0, 20.0, 13.0)],
                         ids=["level", "sloping"])
def test_two_spans_are_cut_at_their_support(heights):
    rng = np.random.default_rng(3)
    za, zs, zb = heights
    problem, track = _track([(-100.0, 0.0, za, zs, 3.0), (0.0, 110.0, zs, zb, 2.5)], rng)
    pieces = split_at_supports(problem, track, max_residual_px=5.0)
    assert len(pieces) == 2
    left, right = sorted(pieces, key=lambda t: np.median(_along(problem, t.curves[0])))
    s_left = np.concatenate([_along(problem, c) for c in left.curves])
    s_right = np.concatenate([_along(problem, c) for c in right.curves])
    # the cut within 5 m of the support at s = 0 (the 2 m candidate grid, the noise)
    assert s_left.max() < 5.0 and s_right.min() > -5.0
    assert len(s_left) + len(s_right) == sum(len(c.rays) for c in track.curves)
    assert left.photos >= 3 and right.photos >= 3


def test_one_span_is_not_cut():
    rng = np.random.default_rng(4)
    problem, track = _track([(-100.0, 110.0, 22.0, 18.0, 6.0)], rng)
    assert split_at_supports(problem, track, max_residual_px=5.0) == [track]


def test_a_straight_line_without_sag_is_not_cut():
    """A road edge or a rail: no kink anywhere."""
    rng = np.random.default_rng(5)
    problem, track = _track([(-100.0, 110.0, 2.0, 1.0, 0.0)], rng)
    assert split_at_supports(problem, track, max_residual_px=5.0) == [track]


def test_a_noisy_span_past_the_first_test_is_still_not_cut():
    """A span whose curves scatter (4 px per photo, each photo's curve shifted as a pose
    error would) so that one parabola does not fit it within half the residual limit:
    the kink test itself must find no support (its sigma counts photos, not points)."""
    rng = np.random.default_rng(6)
    problem, track = _track([(-100.0, 110.0, 22.0, 18.0, 6.0)], rng)
    for c in track.curves:
        c.rays[:, 1] += rng.normal(0, 4.0 / FOCAL_PX)  # the whole curve up or down
        c.rays[:, :2] += rng.normal(0, 1.5 / FOCAL_PX, (len(c.rays), 2))
    assert split_at_supports(problem, track, max_residual_px=5.0) == [track]

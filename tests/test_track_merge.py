"""process/track_merge.py: two tracks of one wire, each from its own photos, are joined;
two wires are not, whether a photo shows both (a bundle's sub-conductors), they hang
apart in height, or they are the next span.

Geometry: wires in vertical planes near x = 5 m (normal east, the line runs north), one
span of 100 m hanging 3 m; cameras 30-45 m in front of it every 8 m along the line,
8-18 m up, looking east; 0.4 px noise. The tracks are fitted alone as the checks fit
them (``track_checks._fitted``: cameras fixed, their own azimuth and plane)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from process.camera_model import CameraModel, Pose
from process.problem import Curve, Problem, Track
from process.reconstruct import ProcessConfig
from process.track_checks import _fitted, _passes
from process.track_merge import contradicted, cross_residual, merge_same_wire

FOCAL_PX = 1500.0
CAMERA = CameraModel.simple(2000, 1500, FOCAL_PX)
# forward east, image down = enu down, image right = south
R_ENU_CAMERA = np.column_stack([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
CFG = ProcessConfig()
N_PHOTOS = 13


def _poses() -> list[Pose]:
    return [Pose(R_ENU_CAMERA, np.array([-25.0 - 15.0 * (i % 2), -5.0 + 8.0 * i,
                                         8.0 + 10.0 * ((i // 2) % 2)]))
            for i in range(N_PHOTOS)]


def _wire(x_m: float, z_end_m: float, s0: float = 0.0, s1: float = 100.0,
          sag_m: float = 3.0) -> np.ndarray:
    s = np.linspace(s0, s1, 2000)
    t = (s - s0) / (s1 - s0)
    return np.column_stack([np.full_like(s, x_m), s, z_end_m - 4 * sag_m * t * (1 - t)])


def _curve(pose: Pose, seq: int, wid: int, pts: np.ndarray, rng) -> Curve | None:
    cam = (pts - pose.position_enu_m) @ R_ENU_CAMERA
    seen = (cam[:, 2] > 0) & (np.abs(cam[:, 0] / cam[:, 2]) < 0.6) & (
        np.abs(cam[:, 1] / cam[:, 2]) < 0.45)
    if seen.sum() < 40:
        return None
    rays = cam[seen][::10] / cam[seen][::10, 2:3]
    rays[:, :2] += rng.normal(0, 0.4 / FOCAL_PX, (len(rays), 2))
    return Curve(seq, wid, rays[:, :2] * FOCAL_PX + [1000, 750], rays)


def _problem() -> Problem:
    poses = _poses()
    return Problem(CAMERA, list(range(len(poses))), poses, [], 1, 0.0, np.array([5.0]))


def _track(wire: np.ndarray, seqs, wid: int, rng) -> Track:
    poses = _poses()
    curves = [c for s in seqs if (c := _curve(poses[s], s, wid, wire, rng)) is not None]
    return Track(curves, 0, wid)


def _fits(*tracks: Track):
    problem = _problem()
    return [_fitted(problem, t, CFG) for t in tracks]


def _merge(tracks: list[Track]) -> list[Track]:
    problem = _problem()
    problem.tracks = tracks
    phi = 0.0  # the line's own direction: the normal points east
    return merge_same_wire(tracks, lambda t: _fitted(problem, t, CFG),
                           lambda f: _passes(f, phi, None, CFG),
                           CFG.stray_curve_px, [])


def test_one_wire_in_two_tracks_is_joined() -> None:
    rng = np.random.default_rng(1)
    wire = _wire(5.0, 22.0)
    even = _track(wire, range(0, N_PHOTOS, 2), 0, rng)
    odd = _track(wire, range(1, N_PHOTOS, 2), 1, rng)
    assert even.photos >= 4 and odd.photos >= 4
    out = _merge([even, odd])
    assert len(out) == 1
    assert out[0].photos == even.photos + odd.photos


def test_a_bundle_seen_in_the_same_photos_is_not_joined() -> None:
    """Two sub-conductors 0.4 m apart (12-20 px in these photos), both in every photo."""
    rng = np.random.default_rng(2)
    a = _track(_wire(5.0, 22.0), range(N_PHOTOS), 0, rng)
    b = _track(_wire(5.4, 22.0), range(N_PHOTOS), 1, rng)
    assert contradicted(*_fits(a, b), CFG.stray_curve_px)
    assert len(_merge([a, b])) == 2


def test_the_far_layer_from_other_photos_is_not_joined() -> None:
    """A wire 1 m behind another (two layers), each seen by its own photos: each one's
    curves cast on the other's plane lie 4.8-18 px off its catenary (each alone fits to
    0.4 px: strays either way), while one catenary on some plane between fits the two
    joined to 0.8 px, near the growth limit: the cross residual tells."""
    rng = np.random.default_rng(5)
    near = _track(_wire(5.0, 22.0), range(0, N_PHOTOS, 2), 0, rng)
    far = _track(_wire(6.0, 22.0), range(1, N_PHOTOS, 2), 1, rng)
    fn, ff = _fits(near, far)
    assert min(cross_residual(fn, ff)[1], cross_residual(ff, fn)[1]) > CFG.stray_curve_px
    assert len(_merge([near, far])) == 2


def test_two_wires_from_their_own_photos_are_not_joined() -> None:
    """A wire 1.5 m above another (a vertical arrangement), each seen by its own photos:
    no photo shows both, but one catenary on one plane cannot fit both."""
    rng = np.random.default_rng(3)
    low = _track(_wire(5.0, 22.0), range(0, N_PHOTOS, 2), 0, rng)
    high = _track(_wire(5.0, 23.5), range(1, N_PHOTOS, 2), 1, rng)
    assert not contradicted(*_fits(low, high), CFG.stray_curve_px)
    assert len(_merge([low, high])) == 2


def test_the_next_span_is_not_joined() -> None:
    rng = np.random.default_rng(4)
    one = _track(_wire(5.0, 22.0, 0.0, 50.0, 1.5), range(7), 0, rng)
    two = _track(_wire(5.0, 22.0, 50.0, 100.0, 1.5), range(6, N_PHOTOS), 1, rng)
    assert one.photos >= 3 and two.photos >= 3
    f1, f2 = _fits(one, two)
    assert cross_residual(f1, f2) is None  # they meet at the support only
    assert len(_merge([one, two])) == 2


def test_a_cached_fit_is_used_for_the_same_curves_and_start_only(monkeypatch) -> None:
    """``_fitted``'s cache (shared by _drop_non_parallel and _drop_contradicted): the same
    curves from the same start offset fit once; another start offset, or another track
    with equal-valued but different curves, is fitted again."""
    import process.track_checks as tc

    rng = np.random.default_rng(3)
    track = _track(_wire(5.0, 20.0), range(N_PHOTOS), 0, rng)
    problem = _problem()
    problem.tracks = [track]
    problem.offsets0 = np.array([5.0])
    calls = []
    real = tc._fit_alone
    monkeypatch.setattr(tc, "_fit_alone", lambda *a: calls.append(1) or real(*a))
    cache: dict = {}
    first = _fitted(problem, track, CFG, cache)
    again = _fitted(problem, replace(track), CFG, cache)  # a new Track, the same curves
    assert first is not None and again is not None and len(calls) == 1
    assert again.track is not first.track  # the asking track, with the cached fit
    problem.offsets0 = np.array([6.0])
    _fitted(problem, track, CFG, cache)
    assert len(calls) == 2
    copies = replace(track, curves=[replace(c) for c in track.curves])
    _fitted(problem, copies, CFG, cache)
    assert len(calls) == 3

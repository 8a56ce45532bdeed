"""process/track_checks: a wire the other photos contradict is withheld (_drop_contradicted).

random-10 (oblique, RTK fixed, good SfM) reconstructed 5 wires 70-125 m beyond the line and
13.6 deg off it, each a staircase of curves of different wires in 3-5 consecutive photos,
and none of the 12 true ones: 0/12 + 5 extra. The photos outside such a group look at where
its wire would be and show nothing there; a real wire is shown by most of them.

Synthetic: 12 cameras on a straight pass 40 m beside a wire, looking at it and 30 deg up;
every photo has the true wire's curve. A track of 3 photos is fitted (stand-in for the
fit) either on the true wire or 100 m beyond it, 14 deg off."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from process import reconstruct as R
from process import track_checks as T
from process.camera_model import CameraModel, Pose
from process.problem import Curve, Problem, Track


def _scene():
    K = np.array([[1000.0, 0, 640], [0, 1000.0, 480], [0, 0, 1]])
    cam = CameraModel(1280, 960, K, np.zeros(5))
    z = np.array([0.0, np.cos(np.radians(30)), np.sin(np.radians(30))])
    x = np.array([1.0, 0.0, 0.0])
    Rm = np.column_stack([x, np.cross(z, x), z])
    poses = [Pose(Rm, np.array([8.0 * s, 0.0, 2.0])) for s in range(12)]
    s = np.linspace(-80, 170, 600)
    wire = np.column_stack([s, np.full_like(s, 40.0), 25 + 3e-4 * (s - 45) ** 2])
    curves = []
    for seq, pose in enumerate(poses):
        uv, front = cam.project(pose, wire)
        ok = front & cam.in_image(np.nan_to_num(uv, nan=-1e9))
        curves.append(Curve(seq, 0, uv[ok], np.ones((int(ok.sum()), 3))))
    a = np.radians(14)
    ghost = np.column_stack([s * np.cos(a), 140 + s * np.sin(a), 45 + 2e-4 * (s - 45) ** 2])
    problem = Problem(cam, list(range(12)), poses, [], 0, 0.0, np.zeros(0))
    return problem, curves, wire, ghost


def test_a_real_wire_is_shown_by_the_other_photos():
    problem, curves, wire, _ = _scene()
    track = Track(curves[4:7], 0)
    shown, not_shown = T.photos_against(problem, track, wire, T.PhotoCurves(curves),
                                        R.ProcessConfig(), 0.0)
    assert not_shown == [] and len(shown) >= 6, (shown, not_shown)


def test_a_wire_where_no_photo_shows_one_is_withheld(monkeypatch):
    problem, curves, wire, ghost = _scene()
    real, fake = Track(curves[4:7], 0, group=0), Track(curves[4:7], 0, group=1)
    shown, not_shown = T.photos_against(problem, fake, ghost, T.PhotoCurves(curves),
                                        R.ProcessConfig(), 0.0)
    assert len(not_shown) > fake.photos + len(shown), (shown, not_shown)
    # the rule on the track list: the fit is given (each track's wire points as above)
    placed = {id(real): wire, id(fake): ghost}
    monkeypatch.setattr(T, "_fitted", lambda p, t, cfg, cache=None: SimpleNamespace(
        wire=SimpleNamespace(points_enu=placed[id(t)])))
    problem.tracks = [real, fake]
    assoc = SimpleNamespace(offsets=[40.0, 140.0])
    warnings: list[str] = []
    T._drop_contradicted(problem, assoc, curves, 0.0, R.ProcessConfig(), warnings)
    assert problem.tracks == [real]
    assert len(warnings) == 1 and "withheld" in warnings[0] and "show no curve" in warnings[0]


def test_drop_unchecked_tells_tracks_apart_by_identity():
    """A Track's == compares its curves' pixel arrays: _drop_unchecked's membership test
    raised "operands could not be broadcast" when two tracks' first curves differed in
    length (random-30, SfM failed, the priors' cameras)."""
    problem, curves, _, _ = _scene()
    # a piece of the same Wire2D curve (a curve cut at a gap): same seq and id, fewer px
    short = Curve(0, 0, curves[0].px[:50], curves[0].rays[:50])
    two = Track([short, curves[1], curves[1]], 0, group=1)  # 2 photos: dropped
    three = Track(curves[0:3], 0, group=0)
    problem.tracks = [three, two]
    warnings: list[str] = []
    T._drop_unchecked(problem, SimpleNamespace(offsets=[40.0, 40.0]), 12, R.ProcessConfig(),
                      warnings)
    assert problem.tracks == [three] or problem.tracks[0] is three
    assert len(problem.tracks) == 1 and len(warnings) == 1


def test_glimpses_either_side_of_a_jump_out_of_the_frame_are_no_run():
    """A fitted wire that leaves the frame and comes back: each in-frame stretch is judged
    alone (the run once summed the jump between as image length). Here a ghost's points
    alternate with points far above every camera: no stretch of two points lies in any
    frame, so no photo would see it (before: 9 photos counted as showing no curve)."""
    problem, curves, _, ghost = _scene()
    fake = Track(curves[4:7], 0, group=1)
    broken = ghost.copy()
    broken[1::2, 2] += 1e4  # every other point 10 km up: out of every frame
    shown, not_shown = T.photos_against(problem, fake, broken, T.PhotoCurves(curves),
                                        R.ProcessConfig(), 0.0)
    assert shown == [] and not_shown == [], (shown, not_shown)
    # the stretches themselves: two in-frame runs, one long, one short
    uv = np.column_stack([np.arange(10.0) * 30.0, np.zeros(10)])
    inside = np.array([1, 1, 1, 1, 0, 0, 1, 1, 0, 1], bool)
    assert T._long_stretches(uv, inside, 60.0).tolist() == [1, 1, 1, 1, 0, 0, 0, 0, 0, 0]

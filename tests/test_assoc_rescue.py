"""A track that holds a wire's curves and, from two photos, the curves of another wire
(random-4, a hand-held walk under two layers: the far layer is seen by two photos only,
and the association joined its curves onto a near wire that they do not overlap along
it): the track is kept without the foreign photos, not dropped as "off the wires'
direction" or "fits no catenary".

On projected truth (0.3 px noise) the stray-curve test alone already takes the foreign
curves out, so this guards the outcome, not ``_rescue`` itself: that one was needed on
the rendered random-4, whose segmented curves fit 2.7-31 px with the foreign ones in
(bench/generalise.py --seeds 4: non_parallel 2 bundles lost -> kept)."""

from __future__ import annotations

import numpy as np
from test_associate import random_photos

from process.associate import AssociationConfig, associate, sample_curves
from process.build_problem import build_problem
from process.reconstruct import ProcessConfig
from process.track_checks import _drop_non_parallel


def test_foreign_curves_from_two_photos_are_left_out_and_the_wire_kept() -> None:
    cam, poses, segs, truth_of, world = random_photos(4, 1.0)
    assoc = associate(sample_curves(segs, cam, AssociationConfig()), poses, cam, None)

    def label(c) -> tuple[int, int]:  # a bundle's sub-conductors are one wire here
        w = world.wires[truth_of[(c.seq, c.wire2d_id)]]
        return w.span, w.index

    pure = [g for g in assoc.groups if len({label(c) for c in g}) == 1
            and len({c.seq for c in g}) >= 5]
    assert len(pure) >= 3, [len(g) for g in assoc.groups]
    host = pure[0]
    # another wire's curves from two of the host's photos: the nearest wire there
    def gap(g) -> float:
        d = [abs(np.median(c.px[:, 1]) - np.median(h.px[:, 1])) for c in g for h in host
             if h.seq == c.seq]
        return float(np.median(d)) if d else 0.0

    far = min(pure[1:], key=gap)
    foreign = [c for c in far if c.seq in {h.seq for h in host}][-2:]
    assert len(foreign) == 2
    offset = dict(zip(map(id, assoc.groups), assoc.offsets))
    groups = [host + foreign] + [g for g in assoc.groups if g is not host and g is not far]
    assoc.groups = groups
    assoc.offsets = [offset.get(id(g), offset[id(host)]) for g in groups]
    problem = build_problem(cam, poses, assoc, {}, None)
    warnings: list[str] = []
    _drop_non_parallel(problem, assoc, None, ProcessConfig(), warnings)
    kept = [t for t in problem.tracks if any(c is host[0] for c in t.curves)]
    assert kept, warnings
    labels = {label(c) for c in kept[0].curves}
    assert labels == {label(host[0])}, (labels, warnings)
    assert kept[0].photos >= len({c.seq for c in host}) - 1


def _truth_groups(seed: int):
    """Projected truth of a tuning seed, its curves grouped by the wire they show (a
    bundle's sub-conductors as one), and each group's true plane offset."""
    from process.associate import Association, initial_normal

    cam, poses, segs, truth_of, world = random_photos(seed, 1.0)
    curves = sample_curves(segs, cam, AssociationConfig())
    phi = initial_normal(list(poses.values()))
    normal = np.array([np.cos(phi), np.sin(phi), 0.0])
    by: dict[tuple[int, int], list] = {}
    offset: dict[tuple[int, int], float] = {}
    for c in curves:
        w = world.wires[truth_of[(c.seq, c.wire2d_id)]]
        by.setdefault((w.span, w.index), []).append(c)
        offset[(w.span, w.index)] = float(np.median(w.points_enu_m @ normal))
    return cam, poses, by, offset, phi, Association


def _mixed_problem(seed: int, host_photos, foreign_photos):
    """The two wires seen in most photos: one group of the first's curves in
    ``host_photos(seqs)`` and the second's in ``foreign_photos(seqs)`` (the other wires as
    their own groups)."""
    from process.build_problem import build_problem

    cam, poses, by, offset, phi, Association = _truth_groups(seed)
    ranked = sorted(by, key=lambda k: -len({c.seq for c in by[k]}))
    a, b = ranked[0], ranked[1]
    seq_a = sorted({c.seq for c in by[a]})
    seq_b = sorted({c.seq for c in by[b]})
    host = [c for c in by[a] if c.seq in set(host_photos(seq_a, seq_b))]
    foreign = [c for c in by[b] if c.seq in set(foreign_photos(seq_a, seq_b))]
    groups = [host + foreign] + [by[k] for k in ranked[2:]]
    offsets = [offset[a]] + [offset[k] for k in ranked[2:]]
    assoc = Association(groups, offsets, phi)
    return build_problem(cam, poses, assoc, {}, None), assoc, host, foreign


def test_a_group_of_two_wires_is_split_into_both() -> None:
    """A group that joins a wire's curves from some photos with another wire's from the
    other photos (two passes, each pair of curves agreeing on the plane where their
    interpretation planes meet: random-9's mixes) ends as two tracks, one per wire, not
    as one wire whose foreign photos are thrown away (random-4, a hand-held walk under
    two layers, on projected truth)."""
    import process.track_checks as rc

    def run(split: bool):
        problem, assoc, host, foreign = _mixed_problem(
            4, lambda sa, sb: [s for s in sa if s not in sb[-3:]], lambda sa, sb: sb[-3:])
        assert len({c.seq for c in host}) >= 3 and len({c.seq for c in foreign}) >= 3
        warnings: list[str] = []
        saved = rc._split_off
        if not split:
            rc._split_off = lambda *a, **k: None
        try:
            _drop_non_parallel(problem, assoc, None, ProcessConfig(), warnings)
        finally:
            rc._split_off = saved
        ids_h, ids_f = {id(c) for c in host}, {id(c) for c in foreign}
        pure_h = [t for t in problem.tracks if {id(c) for c in t.curves} <= ids_h]
        pure_f = [t for t in problem.tracks if {id(c) for c in t.curves} <= ids_f]
        mixed = [t for t in problem.tracks if {id(c) for c in t.curves} & ids_h
                 and {id(c) for c in t.curves} & ids_f]
        return pure_h, pure_f, mixed, warnings

    pure_h, pure_f, mixed, warnings = run(split=True)
    assert not mixed, warnings
    assert len(pure_h) == 1 and len(pure_f) == 1, warnings
    assert pure_h[0].photos >= 3 and pure_f[0].photos >= 3
    assert any("held two wires" in w for w in warnings), warnings
    # without the split the foreign wire is thrown away with its photos
    pure_h, pure_f, mixed, _ = run(split=False)
    assert not mixed and len(pure_h) + len(pure_f) == 1


def test_only_the_rescue_keeps_a_wire_with_foreign_curves_from_five_photos() -> None:
    """A wire's curves from all its 9 photos and another wire's from 5 of them (random-4,
    projected truth): the stray-curve test cannot take them out (they are a third of the
    track), the whole runs off the wires' direction, and without ``_rescue`` the wire is
    lost; with it the wire is kept on most of its photos, the foreign ones mostly out."""
    import copy

    import process.track_checks as rc

    def run(rescue: bool):
        problem, assoc, host, foreign = _mixed_problem(4, lambda sa, sb: sa,
                                                       lambda sa, sb: sa[4:9])
        assert len({c.seq for c in foreign}) == 5 and len({c.seq for c in host}) == 9
        problem = copy.deepcopy(problem)

        def key(c) -> tuple:
            return c.seq, c.wire2d_id, float(c.px[0, 0])

        kh, kf = {key(c) for c in host}, {key(c) for c in foreign}
        saved = rc._rescue
        if not rescue:
            rc._rescue = lambda *a, **k: None
        warnings: list[str] = []
        try:
            _drop_non_parallel(problem, assoc, None, ProcessConfig(), warnings)
        finally:
            rc._rescue = saved
        return [({c.seq for c in t.curves if key(c) in kh},
                 {c.seq for c in t.curves if key(c) in kf}) for t in problem.tracks
                if any(key(c) in kh for c in t.curves)], warnings

    kept, warnings = run(rescue=True)
    assert len(kept) == 1, warnings
    host_seqs, foreign_seqs = kept[0]
    assert len(host_seqs) >= 6 and len(foreign_seqs) <= 2, (kept, warnings)
    lost, warnings = run(rescue=False)
    assert not lost, (lost, warnings)

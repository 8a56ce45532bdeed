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
from process.reconstruct import ProcessConfig, _drop_non_parallel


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

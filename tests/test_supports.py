"""Shield wires, supports and the span-vs-supports check, against the simulator's true
line (process/supports.py)."""

from __future__ import annotations

import numpy as np
import pytest
from truth_wires import line_world, seen_points, wire_result

from process.supports import END_MEET_M, line_model
from sim.random_scene import random_scene

# the photos see a wire up to near its towers: its stretch from 1 % to 99 % of the span
SEEN = (0.01, 0.99)


def _model(seed: int, pylons: bool = True, noise_m: float = 0.03):
    world = line_world(random_scene(seed))
    rng = np.random.default_rng(seed)
    wires = [wire_result(tw, SEEN, noise_m, rng, i) for i, tw in enumerate(world.wires)]
    return world, wires, line_model(wires, seen_points(world, rng, pylons),
                                    np.full(len(wires), noise_m))


@pytest.mark.parametrize("seed", [8, 20, 3, 14])  # seeds < 1000 with shield wires
def test_shield_wires_are_the_ones_above_the_circuits(seed) -> None:
    world, _, m = _model(seed)
    true = sorted(i for i, tw in enumerate(world.wires) if tw.kind == "shield")
    assert true, "the scene has shield wires"
    assert m.shield_wires == true


@pytest.mark.parametrize("seed", [1, 2, 7, 0])  # horizontal, two-layer, vertical: none
def test_no_shield_wire_is_made_up(seed) -> None:
    world, _, m = _model(seed)
    assert not any(tw.kind == "shield" for tw in world.wires)
    assert m.shield_wires == []
    assert any("no shield wire told apart" in n or "too few" in n for n in m.notes)


@pytest.mark.parametrize("seed", [3, 6, 17])  # two and three spans
def test_supports_stand_where_the_towers_are(seed) -> None:
    world, _, m = _model(seed)
    found = np.array([s.position_enu_m[:2] for s in m.supports])
    true = np.array([p.base_enu_m[:2] for p in world.pylons])
    assert len(found) == len(true)
    d = np.linalg.norm(found[:, None] - true[None], axis=2).min(axis=1)
    # the wire ends' middle: within the crossarm's reach of the pylon's axis along the
    # line (the seen stretch stops 1 % of the span before it), across it the line's axis
    assert np.all(d < END_MEET_M + 0.01 * max(world.scene.line.span_lengths_m))
    inner = [s for s in m.supports if s.evidence == "spans meet"]
    assert len(inner) == len(true) - 2  # every inner tower: two spans meet there
    assert m.inconsistent == {}


def test_without_the_towers_in_the_points_only_span_joins_are_supports() -> None:
    world, _, m = _model(6, pylons=False)
    assert len(m.supports) == len(world.pylons) - 2
    assert all(s.evidence == "spans meet" and s.top_m is None for s in m.supports)


def _merged_across_a_tower():
    """Seed 3's line (2 spans) with two spans of one wire read as one wire."""
    world = line_world(random_scene(3))
    rng = np.random.default_rng(3)
    wires = [wire_result(tw, SEEN, 0.03, rng, i) for i, tw in enumerate(world.wires)]
    first = [i for i, tw in enumerate(world.wires) if tw.span == 0]
    second = [i for i, tw in enumerate(world.wires) if tw.span == 1]
    a, b = first[0], next(j for j in second if world.wires[j].index == world.wires[first[0]].index
                          and world.wires[j].sub == world.wires[first[0]].sub)
    wa, wb = wires[a], wires[b]
    merged = wire_result(world.wires[a], SEEN, 0.03, rng, a)
    merged.points_enu = np.vstack([wa.points_enu, wb.points_enu])
    s = merged.points_enu @ merged.along
    merged.s_range = (float(s.min()), float(s.max()))
    wires = [w for k, w in enumerate(wires) if k not in (a, b)] + [merged]
    return world, rng, wires


def test_a_wire_read_across_a_tower_is_inconsistent_with_it() -> None:
    """Two spans of one wire read as one (a catenary through both): its stretch runs on
    past the tower where the other wires' spans meet."""
    world, rng, wires = _merged_across_a_tower()
    m = line_model(wires, seen_points(world, rng), np.full(len(wires), 0.03))
    bad = m.inconsistent.get(len(wires) - 1)
    assert bad and "runs" in bad[0] and "two spans read as one catenary" in bad[0]
    assert set(m.inconsistent) == {len(wires) - 1}


def test_a_catenary_above_the_tower_top_is_inconsistent() -> None:
    from process.catenary import Catenary

    world = line_world(random_scene(5))  # one span, a triangle of 3 wires
    rng = np.random.default_rng(5)
    wires = [wire_result(tw, SEEN, 0.03, rng, i) for i, tw in enumerate(world.wires)]
    c = wires[0].catenary
    wires[0].catenary = Catenary(c.a_m / 3, c.s0_m, c.z0_m)  # 3x the sag: ends 2x as high
    m = line_model(wires, seen_points(world, rng), np.full(len(wires), 0.03))
    assert len(m.supports) == 2 and all(s.evidence == "column of points" for s in m.supports)
    assert list(m.inconsistent) == [0]
    assert "above the support's highest point" in m.inconsistent[0][0]


def test_the_las_carries_shield_wires_13_conductors_14_and_towers_15(tmp_path) -> None:
    """The outputs of a reconstruction whose wires are seed 8's true ones (2 shield
    wires over 9 conductors, 2 lattice towers seen in the points): laspy reads back
    class 13 for the shield wires, 14 for the conductors, 15 for the towers' points;
    reconstruction.json says each wire's kind and where the supports stand."""
    import json

    import laspy
    from synthetic_reconstruction import synthetic_reconstruction

    from process.outputs import (
        TOWER_SOURCE_ID,
        OutputOptions,
        assess,
        reconstruction_json,
        write_outputs,
    )

    rec = synthetic_reconstruction(tmp_path)
    world = line_world(random_scene(8))
    rng = np.random.default_rng(8)
    rec.wires = [wire_result(tw, SEEN, 0.03, rng, 0) for tw in world.wires]
    rec.sfm_points = seen_points(world, rng)
    opts = OutputOptions(dense_surface=False)
    a = assess(rec, opts)
    assert all(c.ok and c.supports_checked for c in a.checks)
    write_outputs(tmp_path, rec, opts, a)
    las = laspy.read(tmp_path / "wires.las")
    cls = np.asarray(las.classification)
    src = np.asarray(las.point_source_id)
    shields = {i for i, tw in enumerate(world.wires) if tw.kind == "shield"}
    assert set(np.unique(src[cls == 13])) == shields
    assert set(np.unique(src[cls == 14])) == set(range(len(world.wires))) - shields
    assert set(np.unique(src[cls == 15])) == {TOWER_SOURCE_ID, TOWER_SOURCE_ID + 1}
    data = reconstruction_json(rec, opts, a)
    kinds = [w["kind"] for w in data["wires"]]
    assert kinds == [tw.kind for tw in world.wires]
    assert len(data["line"]["supports"]) == 2
    json.dumps(data)  # plain JSON


def test_a_span_inconsistent_with_the_supports_is_kept_apart_and_said(tmp_path) -> None:
    from synthetic_reconstruction import synthetic_reconstruction

    from process.outputs import OutputOptions, assess, reconstruction_json

    rec = synthetic_reconstruction(tmp_path)
    world, rng, wires = _merged_across_a_tower()
    for w in wires:
        w.track = 0
    rec.wires = wires
    rec.sfm_points = seen_points(world, rng)
    opts = OutputOptions(dense_surface=False)
    a = assess(rec, opts)
    data = reconstruction_json(rec, opts, a)
    bad = len(wires) - 1
    assert [w["id"] for w in data["doubtful_wires"]] == [bad]
    assert "two spans read as one catenary" in " ".join(
        data["doubtful_wires"][0]["plausibility"]["reasons"])
    assert len(data["wires"]) == len(wires) - 1
    assert any(w.startswith(f"wire {bad} is implausible") and "past the support" in w
               for w in data["warnings"])

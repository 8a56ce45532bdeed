"""Scenes load strictly; the catenary of the truth is what the scene asked for."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from process.catenary import Catenary
from sim.scene import SceneError, builtin_scenes, load_scene, scene_from_dict, scene_to_dict
from sim.world import WIRE_STEP_M, build_world


def test_builtin_scenes_load() -> None:
    names = set(builtin_scenes())
    assert {"handheld-6wire", "drone-3wire", "drone-noisy", "corridor"} <= names
    for name in names:
        scene = load_scene(name)
        assert scene.name == name and scene.description


def test_unknown_key_is_an_error(tmp_path: Path) -> None:
    path = tmp_path / "typo.toml"
    path.write_text('[camera]\nwidht = 100\n')
    with pytest.raises(SceneError, match="unknown key.*widht"):
        load_scene(path)


def test_wrong_type_is_an_error() -> None:
    with pytest.raises(SceneError, match="camera.width: expected a whole number"):
        scene_from_dict({"camera": {"width": "big"}})
    with pytest.raises(SceneError, match="line.wires\\[0\\].sag_m: expected a number"):
        scene_from_dict({"line": {"wires": [{"sag_m": "low"}]}})


def test_json_scene(tmp_path: Path) -> None:
    path = tmp_path / "s.json"
    path.write_text(json.dumps({"seed": 4, "line": {"span_lengths_m": [50, 60]}}))
    scene = load_scene(path)
    assert scene.name == "s" and scene.line.span_lengths_m == (50.0, 60.0)


@pytest.mark.parametrize("dz", [0.0, 3.0, -5.0])
def test_catenary_with_sag(dz: float) -> None:
    c = Catenary.with_sag(0.0, 20.0, 250.0, 20.0 + dz, 6.0)
    assert abs(float(c.z(0.0)) - 20.0) < 1e-6
    assert abs(float(c.z(250.0)) - (20.0 + dz)) < 1e-6
    assert abs(c.sag_m(0.0, 250.0) - 6.0) < 1e-6
    # the parabola approximation a ~ L^2 / (8 sag) holds for a shallow span
    assert abs(c.a_m - 250.0**2 / (8 * 6.0)) / c.a_m < 0.02


def test_world_truth_follows_scene() -> None:
    scene = load_scene("corridor")
    world = build_world(scene)
    assert len(world.pylons) == 4
    assert len(world.wires) == 3 * 4
    for wire in world.wires:
        steps = np.linalg.norm(np.diff(wire.points_enu_m, axis=0), axis=1)
        assert steps.max() <= WIRE_STEP_M * 1.05 + 0.02
        spec = scene.line.wires[wire.index]
        assert abs(wire.sag_m - spec.sag_m) < 1e-6
        # the wire lies in its vertical plane
        assert np.allclose(wire.points_enu_m @ wire.plane_normal_enu, wire.plane_offset_m,
                           atol=1e-6)
        # it hangs from the pylons at the specified height above their base
        top = world.pylons[wire.span].base_enu_m[2] + spec.height_m
        assert abs(wire.points_enu_m[0, 2] - top) < 1e-6
        assert wire.vertex_enu_m[2] <= wire.points_enu_m[:, 2].min() + 1e-6


def test_drone_noisy_has_one_photo_that_sees_no_wire() -> None:
    from sim.trajectory import Trajectory
    from sim.truth import visible_wires
    from sim.world_flight import camera_model

    scene = load_scene("drone-noisy")
    world = build_world(scene)
    traj = Trajectory(world, scene.seed)
    camera = camera_model(scene)
    seen = [visible_wires(world, camera, traj.camera_pose(t)) for t in traj.photo_times_s]
    blind = [i for i, ids in enumerate(seen) if not ids]
    assert blind == list(scene.survey.away_photos) == [5]
    assert all(ids == [0, 1, 2] for i, ids in enumerate(seen) if i not in blind)


def test_a_second_pass_flies_back_at_its_offset_and_height() -> None:
    """``extra_passes_m``: the same stretch flown back 12 m farther out and 6 m higher after a
    U-turn: as many photos again, in reverse order along the line, each at the pass's
    offset and height (up to the wobble's lever arm), no jump anywhere in the path, and the
    wires in view from both passes."""
    import dataclasses

    from sim.trajectory import Trajectory
    from sim.truth import visible_wires
    from sim.world_flight import camera_model

    one = load_scene("drone-3wire")
    two = dataclasses.replace(one, survey=dataclasses.replace(one.survey,
                                                              extra_passes_m=((12.0, 6.0),)))
    assert scene_from_dict(json.loads(json.dumps(scene_to_dict(two)))) == two
    assert "extra_passes_m" not in scene_to_dict(one)["survey"]  # one pass: the dict as before
    world = build_world(two)
    t1, t2 = Trajectory(build_world(one), one.seed), Trajectory(world, two.seed)
    n = len(t1.photo_times_s)
    assert len(t2.photo_times_s) == 2 * n and t2.photo_times_s[:n] == t1.photo_times_s
    s = two.survey
    first = np.array([t2.camera_pose(t).position_enu_m for t in t2.photo_times_s[:n]])
    second = np.array([t2.camera_pose(t).position_enu_m for t in t2.photo_times_s[n:]])
    lateral = lambda p: float(-(p[:2] - world.line_origin_enu) @ world.line_left)
    along = lambda p: float((p[:2] - world.line_origin_enu) @ world.line_dir)
    assert all(abs(lateral(p) - s.lateral_m) < 0.2 for p in first)
    assert all(abs(lateral(p) - s.lateral_m - 12.0) < 0.2 for p in second)
    assert np.allclose([along(p) for p in second], [along(p) for p in first[::-1]], atol=0.2)
    # each pass flies level, its height over the ground below its middle
    rise = world.ground_z(second.mean(0)[:2]) - world.ground_z(first.mean(0)[:2])
    assert np.allclose(second[:, 2] - first[::-1, 2], 6.0 + rise, atol=0.2)
    # no jump: the path sampled every 0.1 s never moves more than 1.5 x the pass speed
    ts = np.arange(0.0, t2.duration_s, 0.1)
    path = np.array([t2.state(t).position_enu_m for t in ts])
    assert np.max(np.linalg.norm(np.diff(path, axis=0), axis=1)) < 1.5 * s.speed_m_s * 0.1
    camera = camera_model(two)
    seen = [visible_wires(world, camera, t2.camera_pose(t)) for t in t2.photo_times_s]
    assert all(seen[n:]) and all(seen[:n])


def test_one_pass_draws_are_unchanged() -> None:
    """The second pass is drawn from a stream of its own: seeds that fly one pass draw what
    they drew before passes existed (the benches' kept flights are keyed on the scene;
    these keys were taken from the family before the change, commit 05a367f)."""
    import hashlib

    from sim.random_scene import random_draw

    want = {5: "f5acce302ed58a69ebcb2cbd61b1a6638e13b591",
            24: "a5ba3aff13fcdb36f8525cf9ad7b0435ea4fde5f",
            46: "26943723617daf9c44743cc116780073553c7316",
            1001: "d45ba712ca3d585209dede7f0557f9b660926b3a"}
    for seed, key in want.items():
        scene, kinds = random_draw(seed)
        assert kinds["passes"] == 1 and not scene.survey.extra_passes_m
        assert hashlib.sha1(json.dumps(scene_to_dict(scene), sort_keys=True, default=str)
                            .encode()).hexdigest() == key, seed
    passes = [random_draw(seed)[1]["passes"] for seed in range(60)]
    assert 0.2 <= passes.count(2) / len(passes) <= 0.5  # a share of the seeds flies two

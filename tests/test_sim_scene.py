"""Scenes load strictly; the catenary of the truth is what the scene asked for."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from process.catenary import Catenary
from sim.scene import SceneError, builtin_scenes, load_scene, scene_from_dict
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

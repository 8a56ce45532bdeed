"""The renderer agrees with the ground truth: wires and pylons are where truth says."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from sim.render import Renderer
from sim.scene import load_scene
from sim.trajectory import Trajectory
from sim.world import build_world
from sim.world_flight import camera_model


@pytest.fixture(scope="module")
def drone():
    scene = load_scene("drone-3wire")
    world = build_world(scene)
    camera = camera_model(scene)
    return scene, world, camera, Renderer(world, camera), Trajectory(world, scene.seed)


def grey(img: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(img, cv2.COLOR_BGR2GRAY).astype(np.float32)


def test_projected_wire_points_land_on_dark_wire_pixels(drone) -> None:
    scene, world, camera, renderer, traj = drone
    pose = traj.camera_pose(traj.photo_times_s[3])
    with_wires = grey(renderer.render(pose))
    bare = grey(renderer.render(pose, wires=False))
    darker = bare - with_wires
    checked = 0
    for wire in world.wires:
        uv, front = camera.project(pose, wire.points_enu_m)
        ok = front & camera.in_image(np.nan_to_num(uv, nan=-1e9), margin=-3)
        pts = np.round(uv[ok]).astype(int)
        assert len(pts) > 100, "each wire of drone-3wire crosses the photo"
        on = darker[pts[:, 1], pts[:, 0]]
        assert np.median(on) > 10, f"wire {wire.id}: truth does not fall on its pixels"
        assert np.mean(on > 3) > 0.95
        # 6 px above the wire (perpendicular enough for a near-horizontal wire) nothing changed
        off = darker[np.clip(pts[:, 1] - 6, 0, None), pts[:, 0]]
        assert np.median(np.abs(off)) < 0.5
        checked += len(pts)
    assert checked > 400


def test_pylons_where_truth_says(drone) -> None:
    scene, world, camera, renderer, traj = drone
    pose = traj.camera_pose(traj.photo_times_s[0])  # the first pylon is in view
    full = grey(renderer.render(pose, wires=False))
    bare = grey(renderer.render(pose, objects=False, wires=False))
    seen = 0
    for pylon in world.pylons:
        mid = pylon.base_enu_m + [0, 0, 0.5 * pylon.height_m]
        uv, front = camera.project(pose, mid[None])
        if not (front[0] and camera.in_image(uv, margin=-5)[0]):
            continue
        u, v = np.round(uv[0]).astype(int)
        patch = np.abs(full - bare)[v - 2:v + 3, u - 2:u + 3]
        assert patch.max() > 20, "a pylon must be drawn where truth puts it"
        seen += 1
    assert seen >= 1


def test_distortion_matches_projection() -> None:
    """A scene with strong distortion: truth projection still lands on the wire."""
    from sim.scene import scene_from_dict

    scene = scene_from_dict({"seed": 2, "camera": {"width": 800, "height": 600,
                                                   "focal_px": 600.0, "tilt_deg": -20.0,
                                                   "distortion": [-0.25, 0.08, 0.001, 0.001,
                                                                  0.0]},
                             "line": {"span_lengths_m": [60.0], "start_enu_m": [-30.0, 0.0],
                                      "pylon_height_m": 11.0,
                                      "wires": [{"height_m": 10.0, "sag_m": 1.0,
                                                 "diameter_m": 0.05}]},
                             "terrain": {"trees": 0, "buildings": 0, "fences": 0},
                             "survey": {"lateral_m": 20.0, "height_m": 15.0,
                                        "along_start_m": 30.0, "along_end_m": 30.0}})
    world = build_world(scene)
    camera = camera_model(scene)
    renderer = Renderer(world, camera)
    pose = Trajectory(world, 2).camera_pose(3.0)
    darker = grey(renderer.render(pose, wires=False)) - grey(renderer.render(pose))
    uv, front = camera.project(pose, world.wires[0].points_enu_m)
    ok = front & camera.in_image(np.nan_to_num(uv, nan=-1e9), margin=-3)
    pts = np.round(uv[ok]).astype(int)
    # towards the corners the distortion moves pixels by tens of px: check them too
    r = np.hypot(pts[:, 0] - 400, pts[:, 1] - 300)
    assert r.max() > 300
    assert np.mean(darker[pts[:, 1], pts[:, 0]] > 3) > 0.95

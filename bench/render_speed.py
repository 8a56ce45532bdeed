"""Render time per photo (one core's worth of numpy/OpenCV), per scene and resolution.

    .venv/bin/python bench/render_speed.py [--repeat 3]

Prints a table: scene, resolution, world build, renderer set-up, and seconds
per rendered photo (median of --repeat), sensor effects and JPEG included.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import cv2
import numpy as np

from sim.render import Renderer
from sim.scene import load_scene
from sim.sensor import encode_jpeg, expose
from sim.trajectory import Trajectory
from sim.world import build_world
from sim.world_flight import camera_model

CASES = [
    ("drone-3wire", (1600, 1200)),
    ("drone-3wire", (3000, 2000)),
    ("handheld-6wire", (3000, 2000)),
    ("handheld-6wire", (6000, 4000)),
]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    cv2.setNumThreads(1)
    print(f"{'scene':16s} {'resolution':>11s} {'world s':>8s} {'setup s':>8s} "
          f"{'render s':>9s} {'+sensor+jpeg s':>15s}")
    for name, (w, h) in CASES:
        scene = load_scene(name)
        f = scene.camera.focal_px * w / scene.camera.width
        scene = dataclasses.replace(scene, camera=dataclasses.replace(
            scene.camera, width=w, height=h, focal_px=f))
        t0 = time.perf_counter()
        world = build_world(scene)
        t1 = time.perf_counter()
        renderer = Renderer(world, camera_model(scene))
        t2 = time.perf_counter()
        traj = Trajectory(world, scene.seed)
        rng = np.random.default_rng(0)
        render, total = [], []
        for k in range(args.repeat):
            pose = traj.camera_pose(traj.photo_times_s[k % len(traj.photo_times_s)])
            a = time.perf_counter()
            img = renderer.render(pose)
            b = time.perf_counter()
            encode_jpeg(expose(img, scene.camera, rng), scene.camera.jpeg_quality)
            c = time.perf_counter()
            render.append(b - a)
            total.append(c - a)
        print(f"{name:16s} {w:>5d}x{h:<5d} {t1 - t0:8.2f} {t2 - t1:8.2f} "
              f"{np.median(render):9.2f} {np.median(total):15.2f}")


if __name__ == "__main__":
    main()

"""A small Reconstruction built by hand (real classes, known geometry) for the output tests.

Three cameras over a line running north at x = 5 m; wire 0 a real catenary (a = 500 m,
lowest at 12 m, seen over 60 m), wire 1 a straight wire read as a catenary (a = 476 874 m,
vertex 1 km outside: the degraded scene's case); SfM points on flat ground at z = 0 with
an 8 m tree under wire 0 at s = 10 m.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from conftest import CAL, write_full_log

from capture.rotations import quat_to_matrix
from process.camera_model import CameraModel
from process.catenary import Catenary
from process.fast_solver import Solution
from process.problem import Problem, State, Track
from process.reconstruct import ProcessConfig, Reconstruction
from process.wire_fit import WireResult
from process.wires2d import Wire2D, Wires2D

PLANE_X_M = 5.0
TREE_S_M, TREE_TOP_M = 10.0, 8.0


def _wire(track: int, cat: Catenary, s1: float, s2: float, rng) -> WireResult:
    s = np.arange(s1, s2 + 1e-9, 0.5)
    z = cat.z(s) + rng.normal(0, 0.02, len(s))
    pts = np.column_stack([np.full_like(s, PLANE_X_M), s, z])
    return WireResult(track, np.array([1.0, 0, 0]), PLANE_X_M, np.array([0.0, 1, 0]), pts, cat,
                      (s1, s2), float(np.sqrt(np.mean((z - cat.z(s)) ** 2))), 0.9, [0, 1, 2],
                      len(s), 0)


def ground_points(rng) -> np.ndarray:
    xy = rng.uniform([-20, -40], [30, 40], (4000, 2))
    z = rng.normal(0, 0.05, len(xy))
    tree = np.column_stack([rng.normal(PLANE_X_M, 1.0, 300), rng.normal(TREE_S_M, 1.0, 300),
                            rng.uniform(2, TREE_TOP_M, 300)])
    tree[:20, 2] = TREE_TOP_M + rng.normal(0, 0.03, 20)  # the crown's top
    return np.vstack([np.column_stack([xy, z]), tree])


def synthetic_reconstruction(tmp: Path, seed: int = 1) -> Reconstruction:
    rng = np.random.default_rng(seed)
    log = tmp / "flight.mcap"
    write_full_log(log, photos=3)
    camera = CameraModel.from_calibration(CAL)
    R = quat_to_matrix((0.5, -0.5, 0.5, -0.5))
    c = np.array([[float(i), -4.02, 31.7] for i in range(3)])
    from process.camera_model import Pose

    poses = [Pose(R, ci) for ci in c]
    good = _wire(0, Catenary(500.0, 0.0, 12.0), -30.0, 30.0, rng)
    flat = _wire(1, Catenary(476_874.0, 1076.0, 18.0), 0.0, 42.0, rng)
    problem = Problem(camera, [0, 1, 2], poses, [Track([], 0, 0), Track([], 0, 1)], 1, 0.0,
                      np.array([PLANE_X_M]))
    state = State(np.array([R] * 3), c, 0.0, np.array([PLANE_X_M]))
    sol = Solution(state, [good.catenary, flat.catenary], 10, 0.1, "test", None)
    segs = {i: Wires2D(320, 240, [Wire2D(0, np.array([[10.0, 100 + i], [300.0, 110 + i]]),
                                         np.array([[0, 1.0], [0, 1.0]]), 0.9, 2.0)], 1)
            for i in range(3)}
    metrics = {"eps_P_initial_px": 1.0, "eps_P_final_px": 0.9, "eps_W_initial": 10.0,
               "eps_W_final": 5.0, "lambda": None, "optimizer": "test", "evaluations": 10,
               "solver": "fast", "cameras_refined": True,
               "seconds": {"segmentation": 1.0, "sfm": 2.0, "association": 0.1,
                           "optimization": 0.2, "total": 3.3}}
    from capture.flightlog import FlightLog

    origin = FlightLog.open(log).origin
    return Reconstruction(str(log), camera, origin, 3, segs, {}, problem, sol, [good, flat],
                          metrics, ["photo 2: no wire found", "photo 2: no wire found"],
                          ProcessConfig(), ground_points(rng))

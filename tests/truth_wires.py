"""The simulator's true wires as ``process`` WireResults, and what the photos would see
of the supports: the input the line-model and clearance tests check ``process`` with.

Built from ``sim.world``'s pylons and wires only (no textures: ~0.1 s a scene), but for
``true_reconstruction``, which flies and renders the scene (the dense-surface test and
``bench/clearance.py --true-cameras``)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from process.catenary import Catenary
from process.wire_fit import WireResult
from sim import world as sim_world


def line_world(scene) -> sim_world.World:
    """The scene's terrain, pylons and wires (what build_world makes first)."""
    rng = np.random.default_rng(scene.seed)
    terrain = sim_world.Terrain(sim_world._heights(scene, rng), scene.terrain.extent_m)
    az = math.radians(scene.line.azimuth_deg)
    d = np.array([math.sin(az), math.cos(az)])
    w = sim_world.World(scene, terrain, np.asarray(scene.line.start_enu_m, float), d,
                        np.array([-d[1], d[0]]))
    sim_world._pylons_and_wires(w)
    return w


def wire_result(tw, keep: tuple[float, float] = (0.0, 1.0), noise_m: float = 0.0,
                rng: np.random.Generator | None = None, track: int = 0) -> WireResult:
    """The true wire ``tw`` (a sim WireTruth) as seen over the fraction ``keep`` of its
    span, its points every 0.5 m with ``noise_m`` of height noise, its true catenary in
    the wire's own plane coordinates."""
    pts = np.asarray(tw.points_enu_m, float)
    n = np.asarray(tw.plane_normal_enu, float)
    along = np.array([-n[1], n[0], 0.0])
    s = pts @ along
    if s[-1] < s[0]:
        along, s = -along, -s
    k = np.arange(len(pts))
    sel = (k >= keep[0] * (len(pts) - 1)) & (k <= keep[1] * (len(pts) - 1))
    pts = pts[sel].copy()
    if noise_m:
        pts[:, 2] += (rng or np.random.default_rng(0)).normal(0, noise_m, len(pts))
    s = pts @ along
    cat = tw.catenary
    s_start = float(np.asarray(tw.span_start_enu_m) @ along)
    return WireResult(track, n, float(tw.plane_offset_m), along, pts,
                      Catenary(cat.a_m, cat.s0_m + s_start, cat.z0_m),
                      (float(s.min()), float(s.max())), noise_m, 0.0, [], len(pts), 0)


def seen_points(world, rng: np.random.Generator, pylons: bool = True) -> np.ndarray:
    """Points as SfM gives them: the ground along the line (every ~2 m^2) and, with
    ``pylons``, each support's legs from the ground to its top (a point every ~0.7 m
    of height on each of 4 legs, 3 cm noise)."""
    p0 = world.pylons[0].base_enu_m[:2]
    p1 = world.pylons[-1].base_enu_m[:2]
    length = float(np.linalg.norm(p1 - p0))
    u = rng.uniform(-30, length + 30, 6000)
    v = rng.uniform(-40, 40, 6000)
    xy = p0 + np.outer(u, world.line_dir) + np.outer(v, world.line_left)
    parts = [np.column_stack([xy, world.terrain.height(xy[:, 0], xy[:, 1])])]
    if pylons:
        for p in world.pylons:
            z = np.arange(0.0, p.height_m, 0.7)
            for dx, dy in ((-1, -1), (-1, 1), (1, -1), (1, 1)):
                leg = p.base_enu_m + np.column_stack([np.full_like(z, dx), np.full_like(z, dy),
                                                      z])
                parts.append(leg + rng.normal(0, 0.03, leg.shape))
    return np.vstack(parts)


SFM_SAMPLES = 3000  # true surface points standing in for the SfM points (their density)


def true_reconstruction(scene, out: Path):
    """(rec, truth, world, surface, normals): the scene flown and rendered into ``out``
    (flight.mcap, truth.json), its reconstruction replaced by the truth: the true
    cameras, the true wires the photos see (2 % to 98 % of their span), and, where
    ``process`` has its SfM points (the dense surface's corridor and disparity bounds),
    SFM_SAMPLES samples of the true surface under the line; ``surface``, ``normals``:
    that true surface (sim.truth_surface.true_surface_normals) 8 m around the wires;
    ``world``: the scene's sim World (what truth_surface.photos_seeing paints).
    What the dense surface measures on it is its own error, apart from SfM's and the
    wire fit's."""
    from capture.rotations import quat_to_matrix
    from process.camera_model import CameraModel
    from sim.truth_surface import true_surface_normals
    from sim.world import build_world
    from sim.world_flight import simulate_world_flight

    log, truth_path = simulate_world_flight(scene, out, progress=lambda s: None)
    truth = json.loads(truth_path.read_text())
    world = build_world(scene)
    seen_ids = {i for p in truth["photos"] for i in p["visible_wire_ids"]}
    wires = [wire_result(tw, (0.02, 0.98)) for tw in world.wires if tw.id in seen_ids]
    pts = np.vstack([w.points_enu for w in wires])
    surface, normals = true_surface_normals(world, pts[:, :2].min(axis=0) - 8,
                                            pts[:, :2].max(axis=0) + 8)
    rng = np.random.default_rng(scene.seed)
    sfm = surface[rng.choice(len(surface), min(SFM_SAMPLES, len(surface)), replace=False)]
    photos = sorted(truth["photos"], key=lambda p: p["seq"])
    cam = truth["camera"]
    camera = CameraModel(cam["width"], cam["height"], np.asarray(cam["K"], float).reshape(3, 3),
                         np.asarray(cam["D"], float))
    seqs = [p["seq"] for p in photos]
    state = SimpleNamespace(R=np.array([quat_to_matrix(p["q_enu_camera_xyzw"]) for p in photos]),
                            c=np.array([p["position_enu_m"] for p in photos], float))
    rec = SimpleNamespace(solution=SimpleNamespace(state=state), camera=camera,
                          problem=SimpleNamespace(seqs=seqs,
                                                  cam_index={s: i for i, s in enumerate(seqs)}),
                          wires=wires, sfm_points=sfm, log_path=str(log))
    return rec, truth, world, surface, normals

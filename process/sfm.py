"""Structure from Motion with pycolmap, brought into the log's ``enu`` frame.

SIFT on every photo (``max_image_size`` caps extraction), matching (exhaustive
for a few photos, sequential for long flights), incremental mapping with the
log's calibration held fixed (one camera). The incremental mapper is retried
with smaller initial triangulation angles when it cannot start: a survey's
features are far away compared to its baselines (the paper's situation).
The model is then moved into ``enu`` by a similarity fitted to the priors'
positions (weighted by their sigmas) *and* their gravity directions together:
positions alone leave the roll about a straight flight path free.
"""

from __future__ import annotations

import logging
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from capture.errors import WirescanError
from capture.flightlog import Calibration, CaptureRecord

from .camera_model import Pose

log = logging.getLogger(__name__)


class SfmError(WirescanError):
    """Structure from Motion could not produce a model."""


@dataclass(frozen=True)
class SfmConfig:
    # SIFT extraction size (px, longer side): COLMAP's default; drone-3wire's 2400 px
    # photos at full size gave 0.066-0.081 m wires against 0.076-0.095 m at 2000 px
    # (cameras refined on every SfM point, two SfM runs each)
    max_image_size: int = 3200
    max_num_features: int = 8192
    matching: str = "auto"  # "exhaustive", "sequential" or "auto" (exhaustive up to 40 photos)
    sequential_overlap: int = 6
    init_min_tri_angles_deg: tuple[float, ...] = (16.0, 4.0, 2.0)
    num_threads: int = 2
    gravity_weight: float = 1.0  # of gravity against positions, beyond their sigmas


@dataclass
class Similarity:
    """``p_enu = s R p_sfm + t``."""

    s: float
    R: np.ndarray
    t: np.ndarray

    def point(self, p: np.ndarray) -> np.ndarray:
        return self.s * (np.asarray(p) @ self.R.T) + self.t


@dataclass
class SfmResult:
    poses: dict[int, Pose]  # seq -> camera pose in enu
    points_enu: np.ndarray  # (N, 3)
    observations: list[tuple[int, int, np.ndarray]]  # (point index, seq, pixel xy)
    registered: list[int]
    unregistered: list[int]
    mean_reprojection_px: float
    init_min_tri_angle_deg: float
    alignment: Similarity | None
    warnings: list[str] = field(default_factory=list)
    seconds: float = 0.0


def image_name(seq: int) -> str:
    """The file name of photo ``seq`` in the SfM work folder and database."""
    return f"{seq:06d}.jpg"


def _camera(cal: Calibration) -> tuple[str, str]:
    fx, fy, cx, cy = cal.fx, cal.fy, cal.cx, cal.cy
    D = list(cal.D)
    if cal.distortion_model == "rational_polynomial" or len(D) == 8:
        D += [0.0] * (8 - len(D))
        k1, k2, p1, p2, k3, k4, k5, k6 = D[:8]
        return "FULL_OPENCV", ",".join(str(v) for v in (fx, fy, cx, cy, k1, k2, p1, p2, k3,
                                                          k4, k5, k6))
    if any(D):
        k1, k2, p1, p2 = (D + [0, 0, 0, 0])[:4]
        return "OPENCV", ",".join(str(v) for v in (fx, fy, cx, cy, k1, k2, p1, p2))
    return "PINHOLE", ",".join(str(v) for v in (fx, fy, cx, cy))


def run_sfm(photos: list[tuple[int, bytes]], cal: Calibration,
            priors: dict[int, CaptureRecord], workdir: Path, cfg: SfmConfig = SfmConfig(),
            progress: Callable[[str], None] = lambda s: None) -> SfmResult:
    import pycolmap

    # COLMAP logs every step (hundreds of lines) and its failures (which the run reports
    # in its own words): none of it reaches the terminal unless `wirescan --debug`
    pycolmap.logging.minloglevel = 0 if log.isEnabledFor(logging.DEBUG) else 3
    start = time.monotonic()
    if len(photos) < 2:
        raise SfmError("Structure from Motion needs at least two photos")
    images = workdir / "images"
    shutil.rmtree(workdir, ignore_errors=True)
    images.mkdir(parents=True)
    names = {}
    for seq, data in photos:
        name = image_name(seq)
        (images / name).write_bytes(data)
        names[name] = seq
    db = str(workdir / "database.db")
    reader = pycolmap.ImageReaderOptions()
    reader.camera_model, reader.camera_params = _camera(cal)
    extraction = pycolmap.FeatureExtractionOptions()
    extraction.num_threads = cfg.num_threads
    extraction.max_image_size = cfg.max_image_size
    extraction.sift.max_num_features = cfg.max_num_features
    progress(f"SIFT features of {len(photos)} photos (max {cfg.max_image_size} px)")
    pycolmap.extract_features(db, str(images), camera_mode=pycolmap.CameraMode.SINGLE,
                              reader_options=reader, extraction_options=extraction,
                              device=pycolmap.Device.cpu)
    exhaustive = cfg.matching == "exhaustive" or (cfg.matching == "auto" and len(photos) <= 40)
    progress(f"matching ({'exhaustive' if exhaustive else 'sequential'})")
    if exhaustive:
        pycolmap.match_exhaustive(db, device=pycolmap.Device.cpu)
    else:
        pairing = pycolmap.SequentialPairingOptions()
        pairing.overlap = cfg.sequential_overlap
        pycolmap.match_sequential(db, pairing_options=pairing, device=pycolmap.Device.cpu)
    best = None
    used_angle = cfg.init_min_tri_angles_deg[0]
    for angle in cfg.init_min_tri_angles_deg:
        options = pycolmap.IncrementalPipelineOptions()
        options.ba_refine_focal_length = False
        options.ba_refine_principal_point = False
        options.ba_refine_extra_params = False
        options.mapper.init_min_tri_angle = angle
        out = workdir / f"sparse_{angle:g}"
        out.mkdir()
        progress(f"incremental mapping (initial triangulation angle {angle:g} deg)")
        recs = pycolmap.incremental_mapping(db, str(images), str(out), options=options)
        if recs:
            rec = max(recs.values(), key=lambda r: r.num_reg_images())
            if best is None or rec.num_reg_images() > best.num_reg_images():
                best, used_angle = rec, angle
            if best.num_reg_images() >= max(2, int(0.8 * len(photos))):
                break
    if best is None or best.num_reg_images() < 2:
        raise SfmError("Structure from Motion registered fewer than two photos: the photos "
                       "do not overlap, or show too little texture")
    result = _extract(best, names, used_angle)
    result.unregistered = sorted(set(names.values()) - set(result.registered))
    for seq in result.unregistered:
        result.warnings.append(f"photo {seq}: SfM could not register it; its prior pose is kept")
    result.alignment = align(result, priors, cfg)
    if result.alignment is None:
        result.warnings.append("fewer than 3 registered photos with a position prior: the model "
                               "is not geo-referenced")
    else:
        _apply(result, result.alignment)
        _check_vertical(result, priors)
    result.seconds = time.monotonic() - start
    return result


def _extract(rec, names: dict[str, int], angle: float) -> SfmResult:
    poses: dict[int, Pose] = {}
    by_image: dict[int, int] = {}
    for image_id, image in rec.images.items():
        if not image.has_pose or image.name not in names:
            continue
        seq = names[image.name]
        by_image[image_id] = seq
        cw = image.cam_from_world()
        R_cw = np.asarray(cw.rotation.matrix())
        poses[seq] = Pose(R_cw.T, np.asarray(image.projection_center(), float))
    points, obs = [], []
    for _, p in rec.points3D.items():
        idx = len(points)
        points.append(np.asarray(p.xyz, float))
        for e in p.track.elements:
            seq = by_image.get(e.image_id)
            if seq is not None:
                obs.append((idx, seq, np.asarray(rec.images[e.image_id].points2D[e.point2D_idx].xy,
                                                 float)))
    return SfmResult(poses, np.array(points).reshape(-1, 3), obs, sorted(poses), [],
                     float(rec.compute_mean_reprojection_error()), angle, None)


def align(result: SfmResult, priors: dict[int, CaptureRecord], cfg: SfmConfig
          ) -> Similarity | None:
    """Similarity SfM -> enu from camera centres and gravity directions, each weighted by
    its own sigma: the positions settle the rotation about the axes across the flight path
    (to ~sigma/extent: RTK makes that hundredths of a degree), gravity the roll about it."""
    seqs = [s for s in result.registered if s in priors and not priors[s].extra.get("no_fix")]
    if len(seqs) < 3:
        return None
    a = np.array([result.poses[s].position_enu_m for s in seqs])
    b = np.array([priors[s].position_enu_m for s in seqs])
    sig = np.array([np.mean(priors[s].position_sigma_m or (1.0, 1.0, 1.0)) for s in seqs])
    w = 1.0 / np.maximum(sig, 1e-3) ** 2
    ca, cb = (w @ a) / w.sum(), (w @ b) / w.sum()
    A, B = a - ca, b - cb
    s0 = float(np.sqrt(np.sum(w * np.sum(B * B, axis=1)) / max(np.sum(w * np.sum(A * A, axis=1)),
                                                                1e-12)))
    H = ((s0 * A) * w[:, None]).T @ B  # sum w a b^T, a in metres
    for s in seqs:
        g = priors[s].gravity_camera
        if g is None:
            continue
        sigma_g = np.radians(max(priors[s].attitude_sigma_deg or 2.0, 0.01))
        g_sfm = result.poses[s].R_enu_camera @ np.asarray(g, float)
        H += cfg.gravity_weight / sigma_g ** 2 * np.outer(g_sfm, [0.0, 0.0, -1.0])
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(Vt.T @ U.T))
    R = Vt.T @ np.diag([1.0, 1.0, d]) @ U.T
    s = float(np.sum(w * np.einsum("ij,ij->i", B, A @ R.T)) / np.sum(w * np.sum(A * A, axis=1)))
    t = cb - s * (R @ ca)
    return Similarity(s, R, t)


def _apply(result: SfmResult, sim: Similarity) -> None:
    result.poses = {seq: Pose(sim.R @ p.R_enu_camera, sim.point(p.position_enu_m))
                    for seq, p in result.poses.items()}
    if len(result.points_enu):
        result.points_enu = sim.point(result.points_enu)


def _check_vertical(result: SfmResult, priors: dict[int, CaptureRecord]) -> None:
    errs = []
    for seq, pose in result.poses.items():
        g = priors.get(seq).gravity_camera if seq in priors else None
        if g is not None:
            down = pose.R_enu_camera @ np.asarray(g, float)
            errs.append(np.degrees(np.arccos(np.clip(-down[2], -1, 1))))
    if errs and float(np.median(errs)) > 2.0:
        result.warnings.append(f"the model's vertical disagrees with the priors' gravity by "
                               f"{np.median(errs):.1f} deg (median)")

"""Structure from Motion with pycolmap, brought into the log's ``enu`` frame.

SIFT on every photo (``max_image_size`` caps extraction; no upsampled first
octave), extracted once, a couple of photos per call so that the run can say
how far it is (and kept for the next run on the same photos and options, as are
the matches); the pairs to match chosen from the pose priors (each photo with
its nearest neighbours that look the same way; every pair for a few photos or
when priors are missing), matched a few pairs per call; incremental mapping
with the log's calibration held fixed (one camera), reporting each photo it
registers. The mapper is retried on the same matches with smaller initial
triangulation angles when it cannot start: a survey's features are far away
compared to its baselines (the paper's situation). The model is then moved into
``enu`` by a similarity fitted to the priors' positions (weighted by their
sigmas) *and* their gravity directions together: positions alone leave the
roll about a straight flight path free.
"""

from __future__ import annotations

import hashlib
import json
import logging
import shutil
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from capture.errors import WirescanError
from capture.flightlog import Calibration, CaptureRecord

from .camera_model import Pose
from .progress import ProgressFn, Tracker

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
    # COLMAP's default -1 first doubles the photo: on drone-3wire's 11 photos (2400 px)
    # SIFT took 90.6 s that way and 15.6 s from the photo itself (0), 13.8 k against
    # 14.0 k features per photo. None: from the photo itself, then doubled (while the
    # doubled photo still fits in max_image_size) if the median photo gave fewer than
    # half of max_num_features: lund's 1024 px phone photos gave 2.0 k each from the
    # photo itself and 2-3 of 29 registered, 7.4 k doubled and 24-29/29; drone-3wire at
    # 1 MP (1155 px) 5.6 k from the photo itself, 11/11 registered in 29 s of SfM, where
    # doubled (13.4 k) SfM took 208 s under load
    first_octave: int | None = None
    # "auto": pairs from the pose priors (exhaustive for a few photos or when a photo
    # has no prior), "spatial" (the priors always), "exhaustive", "sequential"
    matching: str = "auto"
    # spatial pairs: each photo with this many nearest photos (by the priors' centres)
    # that look the same way; on a straight pass that is 4 on each side (the corridor's
    # photos 4 apart, 48 m, still share most of their view: its 27 photos are 310 m of
    # a line seen from 40 m off it), about 4 pairs per photo in all
    spatial_neighbours: int = 8
    sequential_overlap: int = 6
    pairs_per_call: int = 8  # matched per pycolmap call, so progress is per few pairs
    init_min_tri_angles_deg: tuple[float, ...] = (16.0, 4.0, 2.0)
    # when those all fail (no model of two photos): one more try whose initial pair,
    # triangulation and filtering all accept points whose rays meet at the angle that
    # gives this parallax (px at the extraction's focal; None: no such try). Why SfM fails
    # on the random family's short hand-held walks: their matches are mostly far
    # landscape. random-45 (6 photos 18 m apart) median matched point 2.7 km away, 85 %
    # of them under 1.5 deg (13 of its 15 pairs verified as planar-or-panoramic), so the
    # initial pair lost 740 of its 772 observations to COLMAP's 1.5 deg filter and the
    # mapper gave up. With 8 px (0.53 deg at its 864 px focal) 6/6 registered (random-34
    # 11/11, random-30 22/22; relative attitude 0.01-0.03 deg against the adjusted
    # priors' 0.03-0.18), but the whole chain from kept SfM (/tmp/ha11/chain2.py, HA
    # session 11) found fewer wires than the adjusted priors: 45 0/12 + 2, 34 3/11 + 5,
    # 30 1/12 + 3 (4 found, 10 extra) against 8 found, 10 extra: SfM's centres end
    # further off than RTK's (random-45 0.13 m against 0.07 m). Off until that is solved.
    last_resort_parallax_px: float | None = None
    num_threads: int = 2
    # threads of the incremental mapper (its RANSAC and bundle adjustment): None is
    # num_threads. 1: with 2 threads the seeded mapper is not repeatable (one database,
    # drone-3wire at 1.1 MP, 7 photos, three runs: 4831/4831/4836 points, cameras 0.065 m
    # apart, wires 12 mm; with 1 thread three runs identical, 1.8-2.3 s against 1.5-1.8 s)
    mapping_threads: int | None = 1
    # the seed of COLMAP's random sampling (RANSAC in matching and mapping, the mapper's
    # choices); None: COLMAP's own (time-seeded, another model every run)
    seed: int | None = 0
    gravity_weight: float = 1.0  # of gravity against positions, beyond their sigmas
    # the priors' positions (with their sigmas) as terms of the mapper's bundle adjustment
    # (COLMAP's use_prior_position): the model's shape then follows RTK-good centres
    # instead of drifting along a straight pass (random-5, 24 photos, RTK: the SfM centres
    # 0.116 m rms off the true ones after the best similarity, the priors 0.049 m)
    prior_positions: bool = False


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
    # what the model cannot pin down, said to the user though nothing failed (the roll
    # about a straight flight path: roll_about_path)
    notes: list[str] = field(default_factory=list)
    seconds: float = 0.0
    # extraction_s, matching_s, mapping_s, pairs, pairs_exhaustive
    stats: dict[str, float] = field(default_factory=dict)


def restricted(result: SfmResult, seqs: set[int], min_photos: int = 2) -> SfmResult:
    """``result`` as a span job sees it (process/spans.py, one SfM shared by the jobs): its
    cameras of ``seqs`` only, the points at least ``min_photos`` of them observe (those a
    model of these photos alone could have triangulated), renumbered. The cameras keep
    the whole model's gauge, which is the point: two jobs' own models of neighbouring
    photos differ by 0.07-0.14 m (tests/test_spans.py), which no merge can undo."""
    obs = [(pt, seq, xy) for pt, seq, xy in result.observations if seq in seqs]
    count = np.bincount(np.array([pt for pt, _, _ in obs], dtype=int),
                        minlength=len(result.points_enu))
    keep = np.nonzero(count >= min_photos)[0]
    new = np.full(len(result.points_enu), -1)
    new[keep] = np.arange(len(keep))
    return replace(
        result, poses={s: p for s, p in result.poses.items() if s in seqs},
        points_enu=result.points_enu[keep],
        observations=[(int(new[pt]), seq, xy) for pt, seq, xy in obs if new[pt] >= 0],
        registered=[s for s in result.registered if s in seqs],
        unregistered=[s for s in result.unregistered if s in seqs],
        warnings=list(result.warnings), notes=list(result.notes),
        stats={**result.stats, "shared": 1.0})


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
            progress: ProgressFn = lambda s: None) -> SfmResult:
    import pycolmap

    # COLMAP logs every step (hundreds of lines) and its failures (which the run reports
    # in its own words): none of it reaches the terminal unless `wirescan --debug`
    pycolmap.logging.minloglevel = 0 if log.isEnabledFor(logging.DEBUG) else 3
    start = time.monotonic()
    if len(photos) < 2:
        raise SfmError("Structure from Motion needs at least two photos")
    images = workdir / "images"
    db = workdir / "database.db"
    names = {image_name(seq): seq for seq, _ in photos}
    features_key = _key(sorted((image_name(s), hashlib.sha1(d).hexdigest()) for s, d in photos),
                        cal, cfg.max_image_size, cfg.max_num_features, cfg.first_octave)
    stats: dict[str, float] = {}
    t = time.monotonic()
    if _reusable(workdir / "features.key", features_key, db):
        progress(f"SfM features of {len(photos)} photos: kept from the last run (same "
                 f"photos, calibration and SIFT options)")
    else:
        shutil.rmtree(workdir, ignore_errors=True)
        images.mkdir(parents=True)
        for seq, data in photos:
            (images / image_name(seq)).write_bytes(data)
        octave = 0 if cfg.first_octave is None else cfg.first_octave
        extract(db, images, list(names), cal, cfg, progress, octave)
        if cfg.first_octave is None and _too_few_features(db, cal, cfg):
            progress("SfM features: too few from the photos themselves; again, doubled")
            db.unlink()
            extract(db, images, list(names), cal, cfg, progress, -1)
        (workdir / "features.key").write_text(features_key)
    stats["extraction_s"] = time.monotonic() - t
    t = time.monotonic()
    pairs, how = choose_pairs([seq for seq, _ in photos], priors, cal, cfg)
    pair_names = [(image_name(a), image_name(b)) for a, b in pairs]
    matches_key = _key(features_key, pair_names, cfg.num_threads, cfg.seed)
    if _reusable(workdir / "matches.key", matches_key, db):
        progress(f"SfM matches of {len(pairs)} pairs: kept from the last run")
    else:
        import pycolmap

        with pycolmap.Database.open(str(db)) as d:  # another pair set: none of the old
            d.clear_matches()
            d.clear_two_view_geometries()
        match_pairs(db, pair_names, cfg, progress, how)
        (workdir / "matches.key").write_text(matches_key)
    stats["matching_s"] = time.monotonic() - t
    stats["pairs"] = len(pairs)
    stats["pairs_exhaustive"] = len(photos) * (len(photos) - 1) // 2
    t = time.monotonic()
    best = None
    used_angle = cfg.init_min_tri_angles_deg[0]
    tries = [(a, None) for a in cfg.init_min_tri_angles_deg]
    if cfg.last_resort_parallax_px:
        low = _parallax_angle_deg(cal, cfg)
        tries.append((min(low, min(cfg.init_min_tri_angles_deg)), low))
    for angle, low_deg in tries:
        # the last try only where there is no model at all: a partial one (random-16 13/24,
        # random-22 15/20 registered) stays as measured (not tried there)
        if low_deg is not None and best is not None and best.num_reg_images() >= 2:
            break
        options = pycolmap.IncrementalPipelineOptions()
        options.num_threads = cfg.num_threads if cfg.mapping_threads is None \
            else cfg.mapping_threads
        if cfg.seed is not None:
            pycolmap.set_random_seed(cfg.seed)
            options.random_seed = options.mapper.random_seed = cfg.seed
            options.triangulation.random_seed = cfg.seed
        options.ba_refine_focal_length = False
        options.ba_refine_principal_point = False
        options.ba_refine_extra_params = False
        options.mapper.init_min_tri_angle = angle
        if low_deg is not None:  # the last try: far points kept (last_resort_parallax_px)
            options.mapper.filter_min_tri_angle = low_deg
            options.triangulation.min_angle = low_deg
        if cfg.prior_positions and _write_position_priors(db, names, priors) >= 3:
            options.use_prior_position = True
        out = workdir / (f"sparse_{angle:g}" if low_deg is None else f"sparse_low_{low_deg:.2f}")
        shutil.rmtree(out, ignore_errors=True)
        out.mkdir()
        # "photos": placed so far while it runs; at its end all were tried, and the note
        # says how many were registered ("10/10 photos registered" read as a success
        # where the mapper could not start)
        tracker = Tracker(progress, "SfM mapping", len(photos), "photos")
        tracker.note = f"initial triangulation angle {angle:g} deg"
        tracker.emit(force=True)
        with tracker.heartbeat():
            recs = pycolmap.incremental_mapping(
                str(db), str(images), str(out), options=options,
                initial_image_pair_callback=lambda t=tracker: t.set(2),
                next_image_callback=lambda t=tracker: t.advance(1))
        if recs:
            rec = max(recs.values(), key=lambda r: r.num_reg_images())
            if best is None or rec.num_reg_images() > best.num_reg_images():
                best, used_angle = rec, angle
            tracker.set(tracker.total, note=f"{rec.num_reg_images()} of {len(photos)} "
                        "registered")
            if best.num_reg_images() >= max(2, int(0.8 * len(photos))):
                break
        else:
            tracker.set(tracker.total, note="the mapper could not start")
    stats["mapping_s"] = time.monotonic() - t
    if best is None or best.num_reg_images() < 2:
        raise SfmError("Structure from Motion registered fewer than two photos: the photos "
                       "do not overlap, or show too little texture")
    result = _extract(best, names, used_angle)
    result.stats = stats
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
        roll = roll_about_path(result.poses, priors, result.points_enu)
        if roll is not None:
            result.stats.update(roll.stats())
            if roll.warning:
                result.notes.append(roll.warning)
    result.seconds = time.monotonic() - start
    return result


def _parallax_angle_deg(cal: Calibration, cfg: SfmConfig) -> float:
    """The ray angle (deg) that shows ``last_resort_parallax_px`` at the focal SIFT ran at
    (the photo scaled to ``max_image_size``)."""
    scale = min(1.0, cfg.max_image_size / max(cal.width, cal.height))
    focal_px = max(min(cal.fx, cal.fy) * scale, 1.0)
    return float(np.degrees(cfg.last_resort_parallax_px / focal_px))


def _write_position_priors(db: Path, names: dict[str, int],
                           priors: dict[int, CaptureRecord]) -> int:
    """The priors' centres and covariances (enu, their sigmas) into the database's pose
    priors, for the mapper's bundle adjustment; how many were written."""
    import pycolmap

    n = 0
    with pycolmap.Database.open(str(db)) as d:
        d.clear_pose_priors()
        for im in d.read_all_images():
            rec = priors.get(names.get(im.name, -1))
            if rec is None or rec.extra.get("no_fix"):
                continue
            pp = pycolmap.PosePrior()
            pp.corr_data_id = im.data_id
            pp.coordinate_system = pycolmap.PosePriorCoordinateSystem.CARTESIAN
            pp.position = np.asarray(rec.position_enu_m, float)
            sig = np.maximum(np.asarray(rec.position_sigma_or_assumed_m, float), 1e-3)
            pp.position_covariance = np.diag(sig ** 2)
            d.write_pose_prior(pp)
            n += 1
    return n


def _key(*parts) -> str:
    """What a stage's output depends on, as a string to compare with the last run's."""
    return json.dumps(parts, default=str, sort_keys=True)


def _reusable(key_file: Path, key: str, db: Path) -> bool:
    """Outputs kept from the last run are used again when they came from the same inputs
    (hloc's rule): a second `process` with another solver skips SIFT and matching."""
    try:
        return db.exists() and key_file.read_text() == key
    except OSError:
        return False


def extract(db: Path, images: Path, names: list[str], cal: Calibration, cfg: SfmConfig,
            progress: ProgressFn = lambda s: None, octave: int = 0) -> None:
    """SIFT into ``db``, ``num_threads`` photos per call (as fast as one call for all:
    15.6 vs 15.5 s on drone-3wire's 11 photos), all of them on one camera."""
    import pycolmap

    reader = pycolmap.ImageReaderOptions()
    reader.camera_model, reader.camera_params = _camera(cal)
    extraction = pycolmap.FeatureExtractionOptions()
    extraction.num_threads = cfg.num_threads
    extraction.max_image_size = cfg.max_image_size
    extraction.sift.max_num_features = cfg.max_num_features
    extraction.sift.first_octave = octave
    size = min(cfg.max_image_size, max(cal.width, cal.height))
    tracker = Tracker(progress, "SfM features", len(names), "photos")
    tracker.note = f"SIFT at {size} px" + (" (doubled)" if octave < 0 else "")
    tracker.emit(force=True)
    batch = max(1, cfg.num_threads)
    # the photos enter the database first, one camera, in name order: extraction on two
    # threads numbered them as they finished (drone-3wire: ids 2,1,3,4 in one run and
    # 2,1,4,3 in the next), and COLMAP's choices follow the ids -- another model each run
    names = sorted(names)
    with pycolmap.Database.open(str(db)):  # created empty: import_images needs the file
        pass
    pycolmap.import_images(str(db), str(images), camera_mode=pycolmap.CameraMode.SINGLE,
                           image_names=names, options=reader)
    with pycolmap.Database.open(str(db)) as d:
        reader.existing_camera_id = d.read_all_cameras()[0].camera_id
    with tracker.heartbeat():
        for i in range(0, len(names), batch):
            pycolmap.extract_features(str(db), str(images), image_names=names[i:i + batch],
                                      camera_mode=pycolmap.CameraMode.SINGLE,
                                      reader_options=reader, extraction_options=extraction,
                                      device=pycolmap.Device.cpu)
            tracker.advance(len(names[i:i + batch]))


def _too_few_features(db: Path, cal: Calibration, cfg: SfmConfig) -> bool:
    """Whether SIFT should run again on the doubled photos: the median photo gave fewer
    than half of ``max_num_features`` and the doubled photo fits in ``max_image_size``."""
    import pycolmap

    if 2 * max(cal.width, cal.height) > cfg.max_image_size:
        return False
    with pycolmap.Database.open(str(db)) as d:
        counts = [d.num_keypoints_for_image(im.image_id) for im in d.read_all_images()]
    return bool(counts) and float(np.median(counts)) < 0.5 * cfg.max_num_features


def choose_pairs(seqs: list[int], priors: dict[int, CaptureRecord], cal: Calibration,
                 cfg: SfmConfig) -> tuple[list[tuple[int, int]], str]:
    """The photo pairs worth matching, and how they were chosen.

    ``spatial``: each photo with its ``spatial_neighbours`` nearest photos by the priors'
    camera centres whose optical axes may differ by less than the camera's diagonal field
    of view (else they cannot see the same ground), none farther than the flight's typical
    distance to that many neighbours -- and, since the priors place the photos only to
    their sigmas, every other photo that could truly be that near: one whose distance is
    within 3 sigmas (of the pair's distance, along the line between them) of the k-th
    neighbour's, and whose axis is within 3 sigmas of the attitudes of the field of view.
    With RTK or metre-level GNSS and photos metres apart that changes nothing; with
    phone GNSS (lund: 7.5-15 m sigmas, photos 2-15 m apart, no attitude) the
    neighbourhoods widen towards every pair as they should. Every pair (``exhaustive``)
    when that would not be fewer pairs anyway, or when some photo has no usable prior;
    ``sequential``: each photo with the next ``sequential_overlap``."""
    seqs = sorted(seqs)
    every = [(a, b) for i, a in enumerate(seqs) for b in seqs[i + 1:]]
    if cfg.matching == "exhaustive":
        return every, "exhaustive"
    if cfg.matching == "sequential":
        return [(a, b) for i, a in enumerate(seqs)
                for b in seqs[i + 1:i + 1 + cfg.sequential_overlap]], "sequential"
    placed = [s for s in seqs if s in priors and not priors[s].extra.get("no_fix")]
    if cfg.matching == "auto" and (len(placed) < len(seqs)
                                   or len(seqs) <= cfg.spatial_neighbours + 1):
        return every, "exhaustive"
    from scipy.spatial.transform import Rotation

    centres = np.array([priors[s].position_enu_m for s in placed], float)
    # a prior without sigmas: the one stand-in (capture.flightlog.records)
    var_m2 = np.array([priors[s].position_sigma_or_assumed_m for s in placed], float) ** 2
    axes = Rotation.from_quat([priors[s].q_enu_camera_xyzw for s in placed]).apply([0, 0, 1])
    # an attitude with no sigma or none at all (import's 180 deg) says nothing of the view
    att_rad = np.radians([180.0 if priors[s].extra.get("no_attitude")
                          or priors[s].attitude_sigma_deg is None
                          else priors[s].attitude_sigma_deg for s in placed])
    half_diag_px = 0.5 * np.hypot(cal.width, cal.height)
    fov_rad = 2.0 * np.arctan(half_diag_px / max(min(cal.fx, cal.fy), 1e-9))
    offsets = centres[:, None] - centres[None]
    dist = np.linalg.norm(offsets, axis=2)
    unit = offsets / np.maximum(dist, 1e-9)[..., None]
    # sigma of each pair's distance: both priors' variances along the line between them
    dist_sigma = np.sqrt(np.einsum("ijk,ijk->ij", unit * unit, var_m2[:, None] + var_m2[None]))
    np.fill_diagonal(dist, np.inf)
    angle_sigma = np.hypot(att_rad[:, None], att_rad[None])
    same_way = np.arccos(np.clip(axes @ axes.T, -1.0, 1.0)) < fov_rad + 3.0 * angle_sigma
    k = min(cfg.spatial_neighbours, len(placed) - 1)
    kth_m = np.array([np.sort(np.where(same_way[i], dist[i], np.inf))[k - 1]
                      for i in range(len(placed))])
    # no farther than a photo's k-th neighbour typically is (a quarter more for uneven
    # spacing): the ends of a pass take no pairs from twice as far
    finite = kth_m[np.isfinite(kth_m)]
    reach_m = 1.25 * float(np.median(finite)) if len(finite) else np.inf
    pairs: set[tuple[int, int]] = set()
    for i in range(len(placed)):
        limit_m = min(kth_m[i], reach_m)
        near = same_way[i] & (dist[i] - 3.0 * dist_sigma[i] <= limit_m)
        for j in np.flatnonzero(near):
            pairs.add((min(placed[i], placed[j]), max(placed[i], placed[j])))
    if cfg.matching == "auto" and len(pairs) >= len(every):
        return every, "exhaustive"
    return sorted(pairs), "spatial"


def match_pairs(db: Path, pairs: list[tuple[str, str]], cfg: SfmConfig,
                progress: ProgressFn = lambda s: None, how: str = "") -> None:
    """SIFT matches and two-view geometry of ``pairs`` (image names), a few pairs per
    pycolmap call (``match_image_pairs`` on a pairs file) so that progress is per pair."""
    import pycolmap

    options = pycolmap.FeatureMatchingOptions()
    options.num_threads = cfg.num_threads
    verification = pycolmap.TwoViewGeometryOptions()
    if cfg.seed is not None:
        pycolmap.set_random_seed(cfg.seed)
        verification.ransac.random_seed = cfg.seed
    tracker = Tracker(progress, "SfM matching", len(pairs), "pairs")
    tracker.note = how
    tracker.emit(force=True)
    pairs_file = db.parent / "pairs.txt"
    step = max(1, cfg.pairs_per_call)
    with tracker.heartbeat():
        for i in range(0, len(pairs), step):
            chunk = pairs[i:i + step]
            pairs_file.write_text("".join(f"{a} {b}\n" for a, b in chunk))
            pairing = pycolmap.ImportedPairingOptions()
            pairing.match_list_path = pairs_file
            pycolmap.match_image_pairs(str(db), matching_options=options,
                                       pairing_options=pairing,
                                       verification_options=verification,
                                       device=pycolmap.Device.cpu)
            tracker.advance(len(chunk))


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
    for p in rec.points3D.values():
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
    sig = np.array([np.mean(priors[s].position_sigma_or_assumed_m) for s in seqs])
    g_model, sig_g = [], []
    for s in seqs:
        g = priors[s].gravity_or_from_attitude_camera  # a straight pass needs it: the
        if g is None:  # centres alone leave the roll about the path free (96 deg seen)
            continue
        g_model.append(result.poses[s].R_enu_camera @ np.asarray(g, float))
        sig_g.append(np.radians(priors[s].attitude_sigma_or_assumed_deg))
    return fit_similarity(a, b, sig, g_model, np.array(sig_g), cfg.gravity_weight)


def fit_similarity(a: np.ndarray, b: np.ndarray, sigma_m: np.ndarray,
                   gravity_model: list[np.ndarray], sigma_gravity_rad: np.ndarray,
                   gravity_weight: float = 1.0) -> Similarity:
    """``b ~ s R a + t``: centres ``a`` (model) onto ``b`` (enu priors), each weighted by
    its sigma, and the priors' down directions (``gravity_model``: each one in the model's
    frame) onto enu's, each by its attitude sigma."""
    w = 1.0 / np.maximum(sigma_m, 1e-3) ** 2
    ca, cb = (w @ a) / w.sum(), (w @ b) / w.sum()
    A, B = a - ca, b - cb
    s0 = float(np.sqrt(np.sum(w * np.sum(B * B, axis=1)) / max(np.sum(w * np.sum(A * A, axis=1)),
                                                                1e-12)))
    H = ((s0 * A) * w[:, None]).T @ B  # sum w a b^T, a in metres
    for g_model, sigma_g in zip(gravity_model, sigma_gravity_rad):
        H += gravity_weight / max(sigma_g, np.radians(0.01)) ** 2 * np.outer(
            g_model, [0.0, 0.0, -1.0])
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


@dataclass
class PathRoll:
    """How well the model's roll about the flight path is known after the alignment."""

    from_positions_deg: float  # 1 sigma, from the centres' spread off the path's axis
    from_gravity_deg: float  # 1 sigma, the attitude priors' gravity (their white part)
    scene_m: float  # median distance from the SfM points to their nearest camera
    position_sigma_m: float  # the priors' median position sigma

    @property
    def sigma_deg(self) -> float:
        return float(1.0 / np.sqrt(self.from_positions_deg ** -2.0
                                   + self.from_gravity_deg ** -2.0))

    @property
    def scene_error_m(self) -> float:
        return float(self.scene_m * np.radians(self.sigma_deg))

    @property
    def warning(self) -> str | None:
        """Said when the attitude priors, not the centres, set the roll and what it leaves
        at the scene's distance exceeds the priors' own position sigma: then the wires'
        georeference is worse than the priors suggest. Measured (bench/accuracy.py): on
        straight passes with RTK priors the common rotation left after the alignment lies
        about the path (random-5: 0.443 of 0.444 deg, random-24: 0.271 of 0.284 deg) and
        makes most of the wires' error (0.44 -> 0.087 m and 0.15 -> 0.079 m once it is
        removed); neither the centres nor the wires' vertical planes pin it down."""
        if (self.from_positions_deg <= self.from_gravity_deg
                or self.scene_error_m <= self.position_sigma_m):
            return None
        return (f"the photos were taken along a straight line: the model's roll about it "
                f"rests on the attitude priors alone (+-{self.sigma_deg:.2f} deg, more if "
                f"they share a bias), which at the scene's {self.scene_m:.0f} m is "
                f"+-{self.scene_error_m:.2f} m, beyond the positions' "
                f"{self.position_sigma_m:.2f} m; a second pass at another height or offset, "
                f"or ground control points (--gcp), would fix it")

    def stats(self) -> dict[str, float]:
        return {"roll_sigma_deg": round(self.sigma_deg, 4),
                "roll_from_positions_deg": round(min(self.from_positions_deg, 180.0), 4),
                "roll_from_gravity_deg": round(min(self.from_gravity_deg, 180.0), 4),
                "roll_scene_error_m": round(self.scene_error_m, 4)}


def roll_about_path(poses: dict[int, Pose], priors: dict[int, CaptureRecord],
                    points_enu: np.ndarray) -> PathRoll | None:
    """The sigma of the model's rotation about the flight path's axis (the centres' main
    direction), from what the alignment used: the priors' centres (each one's distance
    from that axis over its sigma) and their gravity directions (each attitude sigma,
    for the share of the axis across the vertical). Independent errors only: a bias the
    attitude priors share is not averaged away by more photos."""
    seqs = [s for s in poses if s in priors and not priors[s].extra.get("no_fix")]
    if len(seqs) < 3 or not len(points_enu):
        return None
    c = np.array([poses[s].position_enu_m for s in seqs])
    d = c - c.mean(axis=0)
    u = np.linalg.svd(d, full_matrices=False)[2][0]
    r2 = np.sum((d - np.outer(d @ u, u)) ** 2, axis=1)
    sig_p = np.array([np.mean(priors[s].position_sigma_or_assumed_m) for s in seqs])
    info_pos = float(np.sum(r2 / np.maximum(sig_p, 1e-3) ** 2))
    across_vertical = 1.0 - float(u[2]) ** 2
    info_g = sum(across_vertical / np.radians(max(priors[s].attitude_sigma_or_assumed_deg,
                                                   0.01)) ** 2
                 for s in seqs if priors[s].gravity_or_from_attitude_camera is not None)
    pts = np.asarray(points_enu, float)[:: max(1, len(points_enu) // 2000)]
    near = np.min(np.linalg.norm(pts[:, None] - c[None], axis=2), axis=1)
    deg = lambda info: float(np.degrees(1.0 / np.sqrt(info))) if info > 0 else np.inf
    return PathRoll(deg(info_pos), deg(info_g), float(np.median(near)),
                    float(np.median(sig_p)))


def _check_vertical(result: SfmResult, priors: dict[int, CaptureRecord]) -> None:
    errs = []
    for seq, pose in result.poses.items():
        g = priors[seq].gravity_or_from_attitude_camera if seq in priors else None
        if g is not None:
            down = pose.R_enu_camera @ np.asarray(g, float)
            errs.append(np.degrees(np.arccos(np.clip(-down[2], -1, 1))))
    if errs and float(np.median(errs)) > 2.0:
        result.warnings.append(f"the model's vertical disagrees with the priors' gravity by "
                               f"{np.median(errs):.1f} deg (median)")

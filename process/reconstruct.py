"""The whole job on one flight log: segmentation, SfM, association, the minimisation, wires.

Bad input ends in a :class:`ProcessError` with one readable sentence; trouble
that still leaves a result (a photo without wires, a photo SfM could not
register, a curve seen once) becomes a warning in the result.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Collection
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from capture.errors import UndecodableImageError, WirescanError
from capture.flightlog import FlightLog

from .associate import AssociationConfig, sample_curves
from .build_problem import point_observations, prior_pose
from .camera_model import CameraModel, Pose
from .clock_offset import corrected
from .fast_solver import FastConfig, Solution, solve_fast
from .paper_solver import PaperConfig, solve_paper
from .prior_points import adjust_priors, matched_observations
from .problem import Problem, eps_p, eps_w, initial_state
from .progress import Tracker
from .run_record import RunRecord, sfm_summary
from .segment import SegmentConfig, segment
from .segment_ridge import RidgeConfig
from .sfm import SfmConfig, SfmError, SfmResult, image_name, restricted, run_sfm
from .threads import Background, limit_blas_threads
from .track_checks import _members, checked_tracks
from .wire_fit import WireResult, placed_wires
from .wires2d import Wires2D


class ProcessError(WirescanError):
    """The flight cannot be processed (one sentence says why)."""


SOLVERS = ("fast", "paper")


@dataclass(frozen=True)
class ProcessConfig:
    solver: str = "fast"  # "fast" (default) or "paper" (NEWUOA, Section IV as stated)
    planes: int | None = None  # None: one plane per wire; k: k planes (the paper's Fig. 5)
    # "auto": the cameras are refined with the wires where SfM gave them (its points hold
    # their relative poses; drone-3wire 0.088-0.108 -> 0.071-0.085 m), not on the priors
    # alone (there the wires pulled drone-3wire's cameras 3.7 deg off); "yes"; "no"
    refine_cameras: str = "auto"
    # SfM points taking part in eps_P: all of them on a survey of a few dozen photos. They
    # hold the cameras' relative poses while the wires refine them; a random 1500 of
    # drone-3wire's 13-19 k let the refinement wander (0.07-0.17 m from run to run, all:
    # 0.07-0.09 m). Costs 30 ms per eps_P evaluation at 19 k points.
    max_points: int = 50_000
    min_wire_height_m: float = 3.0  # curves lower over the ground are fences, kerbs, rails
    max_azimuth_spread_deg: float = 2.0  # a track this far off the others' direction: no wire
    max_wire_residual_px: float = 5.0  # a track no catenary fits better than this: no wire
    # two curves agree on *some* plane whatever they show: a wire needs a third photo to
    # be checked (fewer only when the flight has fewer photos with wires)
    min_photos_per_wire: int = 3
    stray_curve_px: float = 3.0  # a curve of a track this far off the fit (and 3x the
    # others' median) is not that wire
    # weaker curves than `wirescan segment` reports: what is not a wire is sorted out in 3D
    segmentation: SegmentConfig = field(default_factory=lambda: SegmentConfig(
        ridge=RidgeConfig(min_confidence=0.05)))
    sfm: SfmConfig = field(default_factory=SfmConfig)
    association: AssociationConfig = field(default_factory=AssociationConfig)
    fast: FastConfig = field(default_factory=FastConfig)
    paper: PaperConfig = field(default_factory=PaperConfig)
    # ground control points (OpenDroneMap gcp_list.txt) the model is brought onto after SfM
    gcp_file: str | None = None
    # the segmentation in a thread beside SfM (True), or all of it before SfM (False: what
    # bench/speed.py --sequential compares the overlap with)
    overlap_segmentation: bool = True
    # where SfM failed and the adjustment of the priors on its matches lowered their rms:
    # those cameras treated like SfM's (eps_sfm = the adjustment's rms; no prior doubt in
    # the association, the azimuth and contradiction checks on, cameras refined). Off:
    # whole chain from kept SfM (HA, session 11, /tmp/ha11/chain.py AS_SFM=1) random-45
    # 2/12+5 -> 3/12+0, -34 4/11+4 -> 6/11+1, but oblique -30 2/12+1 -> 0/12+7 (its
    # priors' centres 0.2 m off, beyond their 3-6 cm sigma: a clock offset at 4 m/s)
    adjusted_as_sfm: bool = False

    def to_json(self) -> dict:
        return asdict(self)


@dataclass
class Reconstruction:
    log_path: str
    camera: CameraModel
    origin: object
    photos_total: int
    segs: dict[int, Wires2D]
    priors: dict[int, Pose]
    problem: Problem | None
    solution: Solution | None
    wires: list[WireResult]
    metrics: dict
    warnings: list[str]
    config: ProcessConfig
    sfm_points: np.ndarray | None = None


def _usable_photos(log: FlightLog, camera: CameraModel, photos: Collection[int] | None,
                   warnings: list[str]) -> tuple[list, dict[int, Pose], dict]:
    """The photos (of ``photos`` if given) whose size and calibration match the log's
    calibration, their pose priors and capture records; why each other one was skipped
    goes to ``warnings`` (the JPEGs go to SfM as they are: nothing is decoded here)."""
    cal = log.calibration
    kept: list = []
    priors: dict[int, Pose] = {}
    records = {}
    for photo in log.iter_photos():
        if photos is not None and photo.seq not in photos:
            continue
        try:
            size = _stored_size(photo)
        except UndecodableImageError as exc:
            warnings.append(f"photo {photo.seq}: {exc}; skipped")
            continue
        if size != (camera.width, camera.height):
            warnings.append(f"photo {photo.seq}: {size[0]}x{size[1]} does not "
                            f"match the calibration ({camera.width}x{camera.height}); skipped")
            continue
        if replace(log.calibration_at(photo.stamp_ns), stamp_ns=0) != replace(cal, stamp_ns=0):
            warnings.append(f"photo {photo.seq}: taken under another camera calibration than "
                            f"most photos (the log's calibration changed in flight); skipped")
            continue
        kept.append(photo)
        if photo.capture is not None:
            records[photo.seq] = photo.capture
            priors[photo.seq] = prior_pose(photo.capture)
        else:
            warnings.append(f"photo {photo.seq}: no pose prior in the log")
    return kept, priors, records


def shared_sfm(log_path: str | Path, workdir: Path, cfg: ProcessConfig = ProcessConfig(),
               progress: Callable[[str], None] = print) -> SfmResult | None:
    """One SfM of all the log's usable photos, for span jobs to share
    (``reconstruct(shared=...)``, process/spans.py); None where it fails (each job then
    runs its own, and falls back on the priors as one job does)."""
    log = FlightLog.open(log_path)
    if not log.calibrations:
        raise ProcessError(f"{log_path}: no camera calibration in the log")
    kept, _, records = _usable_photos(log, CameraModel.from_calibration(log.calibration),
                                      None, [])
    try:
        return run_sfm([(p.seq, p.data) for p in kept], log.calibration, records,
                       workdir, cfg.sfm, progress=progress)
    except SfmError as exc:
        progress(f"the shared SfM failed ({exc}); each span job runs its own")
        return None


def reconstruct(log_path: str | Path, workdir: Path, cfg: ProcessConfig = ProcessConfig(),
                progress: Callable[[str], None] = print,
                record: RunRecord | None = None,
                photos: Collection[int] | None = None,
                shared: SfmResult | None = None) -> Reconstruction:
    """``record`` (optional) is filled as the run goes: a run that ends in an error
    still has what it did for its report. ``photos``: only the photos of these seqs (one
    span job of a corridor, process/spans.py); all by default. ``shared``: the SfM of
    the whole log (``shared_sfm``), of which this run takes its photos' cameras and
    points instead of running its own."""
    if cfg.solver not in SOLVERS:
        raise ProcessError(f"unknown solver {cfg.solver!r}; use one of {', '.join(SOLVERS)}")
    t_start = time.monotonic()
    limit_blas_threads()  # small matrices: OpenBLAS's threads only wait on each other
    seconds: dict[str, float] = {}
    warnings: list[str] = []
    rr = record if record is not None else RunRecord(str(log_path))
    rr.seconds, rr.warnings = seconds, warnings
    log = FlightLog.open(log_path)
    if log.recovery is not None:
        lost = log.recovery.photos_lost
        warnings.append(f"the log was {log.recovery.kind} ({log.recovery.reason}); processed "
                        "what it holds" + (f", {lost} photo(s) lost" if lost else ""))
    warnings += log.warnings
    if not log.calibrations:
        raise ProcessError(f"{log_path}: no camera calibration in the log")
    cal = log.calibration
    camera = CameraModel.from_calibration(cal)
    n_total = len(log.photos) if photos is None else len(
        {p.seq for p in log.photos} & set(photos))
    rr.camera, rr.photos_total = camera, n_total
    if n_total == 0:
        raise ProcessError(f"{log_path}: the log holds no photos")
    if n_total == 1:
        raise ProcessError(f"{log_path}: one photo only; a wire in 3D needs at least two "
                           f"photos from different places")

    # 1. the photos: each one's size and calibration checked, its prior (its pixels are
    # decoded by the segmentation, below)
    kept, priors, records = _usable_photos(log, camera, photos, warnings)

    # 2. segmentation in a thread beside SfM, one decoded photo at a time: pycolmap
    # releases the GIL (checked: a Python thread kept running during extract_features),
    # and much of SfM (mapping, bundle adjustment) keeps one core busy only
    segs: dict[int, Wires2D] = {}
    rr.segs = segs
    seg_warnings: list[str] = []
    stop = threading.Event()
    seg_job = Background(_segment_photos, kept, cfg.segmentation, segs, seg_warnings,
                         Tracker(progress, "segmentation", n_total, "photos"), stop,
                         name="segmentation")
    if not cfg.overlap_segmentation:
        seg_job.wait()

    # 3. SfM (the priors stand in where it fails, below)
    jpegs = [(p.seq, p.data) for p in kept]
    t = time.monotonic()
    try:
        sfm: object = (run_sfm(jpegs, cal, records, workdir / "sfm", cfg.sfm,
                               progress=progress) if shared is None
                       else restricted(shared, {p.seq for p in kept}))
    except SfmError as exc:  # handled below, once the segmentation is in
        sfm = exc
    except BaseException:  # Ctrl-C, a bug: the segmentation stops after its photo
        stop.set()
        seg_job.wait()
        raise
    seconds["sfm"] = time.monotonic() - t
    undecoded, seconds["segmentation"] = seg_job.result()  # beside SfM: the two overlap
    warnings += seg_warnings
    # what SfM did, for the report also of a run that ends here
    rr.sfm = ({"failed": str(sfm)} if isinstance(sfm, SfmError)
              else sfm_summary(sfm, [p.seq for p in log.photos], warnings))
    if not any(w.wires for w in segs.values()):
        raise ProcessError(f"{log_path}: no wire found in any of the {n_total} photos")

    # SfM's result, or the priors where it failed
    points_enu = None
    observations: list = []
    eps_sfm = None
    sfm_stats: dict = {}  # pairs matched, seconds of extraction, matching, mapping
    prior_rms_px = None  # SfM failed: the matches' rms on the priors, before and after adjusting
    registered: set[int] | None = None  # the photos SfM placed (None: SfM failed)
    t = time.monotonic()  # what the priors' fallback adds to SfM's seconds
    for seq in undecoded:  # its header read, its pixels not: no camera of it either
        priors.pop(seq, None)
        records.pop(seq, None)
    if not isinstance(sfm, SfmError):
        warnings += sfm.warnings + sfm.notes
        poses = {s: p for s, p in sfm.poses.items() if s not in undecoded}
        registered = set(poses)
        for seq in sfm.unregistered:  # a prior without an attitude places no camera
            if seq in priors and not records[seq].extra.get("no_attitude"):
                poses[seq] = priors[seq]
        points_enu, observations = sfm.points_enu, sfm.observations
        eps_sfm = sfm.mean_reprojection_px
        sfm_stats = sfm.stats
        progress(f"SfM: {len(sfm.registered)}/{len(jpegs)} photos registered, "
                 f"{len(points_enu)} points, {eps_sfm:.2f} px")
    else:
        exc = sfm
        # a prior without an attitude (photos with GPS only, imported) places no camera
        oriented = {s: p for s, p in priors.items() if not records[s].extra.get("no_attitude")}
        if len(oriented) < 2:
            raise ProcessError(f"{log_path}: {exc}, and the log has too few pose priors "
                               f"with an attitude to go on without it") from exc
        # the matches SfM verified before it gave up correct the priors' attitudes, which
        # are off by degrees, independently per photo (process/prior_points.adjust_priors)
        obs = matched_observations(workdir / "sfm" / "database.db",
                                   {image_name(s): s for s in oriented}, oriented)
        poses, points_enu, observations, rms0, rms1 = adjust_priors(
            obs, camera, oriented, records, max_px=3 * _prior_doubt_px(records, camera))
        adjusted = (f"; the priors were adjusted on them ({rms0:.1f} -> {rms1:.1f} px rms)"
                    if rms1 < rms0 else "")
        prior_rms_px = [round(rms0, 3), round(rms1, 3)]
        if cfg.adjusted_as_sfm and rms1 < rms0:
            eps_sfm, registered = rms1, set(poses)
        warnings.append(f"Structure from Motion failed ({exc}); the cameras are the log's "
                        f"pose priors, and {len(points_enu)} matched points were triangulated "
                        f"from them{adjusted}")
    seconds["sfm"] += time.monotonic() - t
    gcp_run = None
    if cfg.gcp_file:  # the GNSS bias corrected: cameras, points and the priors' positions
        from .gcp import bring_onto_gcps

        gcp_run = bring_onto_gcps(cfg.gcp_file, log.origin, camera, poses, points_enu,
                                  records, progress)
        poses, points_enu, records = gcp_run.poses, gcp_run.points_enu, gcp_run.records
        warnings += gcp_run.fit.warnings

    clock = None  # the photos' clock against the priors' (process/clock_offset.py)
    if registered is not None:  # measured on the cameras SfM placed
        poses, points_enu, records, clock = corrected(poses, records, registered, points_enu,
                                                      move_cameras=gcp_run is None)
        if clock is not None and clock.applied:
            warnings.append(clock.note())

    # 4. which curve is which wire
    progress("association: which curve is which wire, checked in 3D")
    t = time.monotonic()
    curves = [c for c in sample_curves(segs, camera, cfg.association) if c.seq in poses]
    doubt = 0.0 if eps_sfm is not None else _prior_doubt_px(records, camera)
    curves, doubt = _registered_curves(curves, registered, doubt, records, camera, cfg,
                                       warnings)
    # points triangulated from the priors tell where the ground is, but they carry the
    # priors' errors: they take no part in refining the cameras
    points = (point_observations(camera, sorted(poses), points_enu, observations,
                                 cfg.max_points) if eps_sfm is not None else None)
    stages: dict[str, list] = {}
    _write_association_input(workdir, segs, poses, points_enu, doubt, eps_sfm, registered)
    assoc, problem = checked_tracks(curves, poses, camera, points_enu, records, points,
                                    doubt, eps_sfm is not None, cfg, warnings, stages)
    _write_stages(workdir, stages)
    if not problem.tracks:
        seen = sum(len({m[0] for m in g}) >= 2 for g in stages.get("association", []))
        if seen:  # curves did meet in two photos or more: the checks withheld each
            raise ProcessError(f"{log_path}: no wire passed the checks: the {seen} group(s) "
                               f"of curves seen in two photos or more were all withheld "
                               f"(the warnings say why each)")
        raise ProcessError(f"{log_path}: no wire was seen in two photos; the photos do not "
                           f"overlap on a wire")
    progress(f"association: {len(problem.tracks)} wire(s) from {len(curves)} curves")
    seconds["association"] = time.monotonic() - t

    # 5. the minimisation
    t = time.monotonic()
    state0 = initial_state(problem)
    e_w0, e_p0 = eps_w(problem, state0), eps_p(problem, state0)
    refine = cfg.refine_cameras == "yes" or (cfg.refine_cameras == "auto"
                                             and eps_sfm is not None)
    progress(f"optimisation ({cfg.solver}): eps_W {e_w0:.2f}, eps_P {e_p0:.2f} px")
    if cfg.solver == "paper":
        sol = solve_paper(problem, cfg.paper, progress=progress)
    else:
        # ground control placed the model better than the priors: no realignment onto them
        sol = solve_fast(problem, replace(cfg.fast, refine_cameras=refine,
                                          realign=cfg.fast.realign and not cfg.gcp_file),
                         eps_s=e_p0)
    e_w1, e_p1 = eps_w(problem, sol.state), eps_p(problem, sol.state)
    progress(f"optimisation done: eps_W {e_w0:.2f} -> {e_w1:.2f}, eps_P {e_p0:.2f} -> "
             f"{e_p1:.2f} px, {sol.evaluations} evaluations, {sol.seconds:.1f} s")
    seconds["optimization"] = time.monotonic() - t

    # 6. per wire
    wires = placed_wires(problem, sol.state, sol.catenaries, warnings)
    stages["wires"] = [_members(problem.tracks[w.track].curves) for w in wires]
    _write_stages(workdir, stages)
    seconds["total"] = time.monotonic() - t_start
    metrics = {"eps_P_initial_px": e_p0, "eps_P_final_px": e_p1, "eps_W_initial": e_w0,
               "eps_W_final": e_w1, "lambda": sol.lambda_, "optimizer": sol.optimizer,
               "evaluations": sol.evaluations, "solver": cfg.solver,
               "cameras_refined": bool(refine or cfg.solver == "paper"),
               "seconds": {k: round(v, 2) for k, v in seconds.items()}, "sfm": sfm_stats}
    if prior_rms_px is not None:
        metrics["prior_adjustment_rms_px"] = prior_rms_px
    if clock is not None and np.isfinite([clock.dt_s, clock.sigma_s]).all():
        # the photos' clock against the priors' (applied or not)
        metrics["clock_offset"] = {"dt_s": round(clock.dt_s, 4),
                                   "sigma_s": round(clock.sigma_s, 4),
                                   "applied": bool(clock.applied)}
    if gcp_run is not None:  # the errors at the GCPs with the refined cameras
        from .gcp import final_metrics

        final = dict(poses)
        final.update({s: Pose(sol.state.R[i], sol.state.c[i])
                      for i, s in enumerate(problem.seqs)})
        metrics["gcp"], line = final_metrics(gcp_run, final, camera, progress)
        warnings.append(line)
    return Reconstruction(str(log_path), camera, log.origin, n_total, segs, priors,
                          problem, sol, wires, metrics, warnings, cfg, points_enu)


def _registered_curves(curves: list, registered: set[int] | None, doubt_px: float,
                       records: dict, camera: CameraModel, cfg: ProcessConfig,
                       warnings: list[str]) -> tuple[list, float]:
    """The curves the association may use, and the pose doubt (px) it allows them.

    A photo SfM could not register keeps its pose prior: with standalone GNSS metres and
    a degree off the model, many px more than any two curves of one wire disagree on the
    SfM cameras. The association judged all curves with the SfM cameras' tolerance, and
    such photos' curves joined the wrong wires: random-16 (oblique, 13 of 24 photos
    registered, priors 2.8 m / 0.6 deg off) had every group mixed and no wire left. So
    when SfM placed enough photos with curves (``min_photos_per_wire``), only theirs are
    associated; when it placed fewer, every photo is taken on its prior with the priors'
    doubt, as when SfM fails."""
    if registered is None:
        return curves, doubt_px
    with_curves = {c.seq for c in curves}
    placed = with_curves & registered
    left = sorted(with_curves - registered)
    if not left:
        return curves, doubt_px
    if len(placed) >= min(cfg.min_photos_per_wire, len(with_curves)):
        warnings.append(f"{len(left)} photo(s) with curves that SfM could not register "
                        f"({', '.join(map(str, left))}) take no part in the association: "
                        f"their pose priors are too far off the model to tell one wire "
                        f"from the next")
        return [c for c in curves if c.seq in registered], doubt_px
    return curves, max(doubt_px, _prior_doubt_px(records, camera))


STAGES_FILE = "stages.json"  # in the work folder: each step's curve groups
ASSOCIATION_INPUT_FILE = "association_input.npz"  # what the association started from


def _write_stages(workdir: Path, stages: dict) -> None:
    import json

    workdir.mkdir(parents=True, exist_ok=True)
    (workdir / STAGES_FILE).write_text(json.dumps(
        {k: [[list(m) for m in g] for g in v] for k, v in stages.items()}))


def _write_association_input(workdir: Path, segs: dict[int, Wires2D], poses: dict[int, Pose],
                             points_enu, doubt_px: float, eps_sfm: float | None,
                             registered: set[int] | None = None) -> None:
    """The curves, cameras and points the association starts from, so that it can be
    run again on them alone (``load_association_input``) without segmentation and SfM."""
    import json

    workdir.mkdir(parents=True, exist_ok=True)
    curves = [{"seq": s, "id": w.id, "confidence": float(w.confidence),
               "width_px": float(w.width_px), "points_px": np.asarray(w.points_px).tolist()}
              for s, ws in segs.items() for w in ws.wires]
    seqs = sorted(poses)
    np.savez_compressed(
        workdir / ASSOCIATION_INPUT_FILE,
        curves=np.array(json.dumps(curves)),
        size=np.array([next(iter(segs.values())).width, next(iter(segs.values())).height]),
        seqs=np.array(seqs, int),
        R=np.array([poses[s].R_enu_camera for s in seqs]).reshape(-1, 3, 3),
        c=np.array([poses[s].position_enu_m for s in seqs]).reshape(-1, 3),
        points_enu=np.zeros((0, 3)) if points_enu is None else np.asarray(points_enu),
        doubt_px=np.array(doubt_px), sfm=np.array(eps_sfm is not None),
        registered=np.array(sorted(registered) if registered is not None else [-1], int))


def load_association_input(path: Path) -> dict:
    """What ``_write_association_input`` kept: segs (Wires2D per seq), poses, points_enu,
    doubt_px, sfm (whether the cameras came from SfM)."""
    import json

    from .wires2d import Wire2D

    z = np.load(path)
    w, h = (int(v) for v in z["size"])
    segs: dict[int, Wires2D] = {}
    for cv in json.loads(str(z["curves"])):
        pts = np.asarray(cv["points_px"], float)
        segs.setdefault(cv["seq"], Wires2D(w, h)).wires.append(Wire2D(
            cv["id"], pts, np.zeros_like(pts), cv["confidence"], cv["width_px"]))
    poses = {int(s): Pose(R, c) for s, R, c in zip(z["seqs"], z["R"], z["c"])}
    reg = [int(v) for v in z["registered"]] if "registered" in z else list(poses)
    return {"segs": segs, "poses": poses, "points_enu": z["points_enu"],
            "doubt_px": float(z["doubt_px"]), "sfm": bool(z["sfm"]),
            "registered": None if reg == [-1] else set(reg)}


def _stored_size(photo) -> tuple[int, int]:
    """The photo's width and height as stored, from its header (Pillow reads no pixels;
    like :meth:`Photo.decode`, no EXIF orientation applied). A photo Pillow cannot
    identify is decoded instead, which says in words what is wrong with it."""
    import io
    import warnings as py_warnings

    from PIL import Image

    try:
        with py_warnings.catch_warnings():  # a 100 MP survey camera is no decompression bomb
            py_warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            with Image.open(io.BytesIO(photo.data)) as im:
                return im.size
    except (OSError, ValueError, Image.DecompressionBombError):  # not identified, too large
        image = photo.decode()
        return image.shape[1], image.shape[0]


def _segment_photos(photos: list, cfg: SegmentConfig, segs: dict[int, Wires2D],
                    warnings: list[str], tracker: Tracker, stop: threading.Event
                    ) -> tuple[set[int], float]:
    """Each photo decoded and segmented into ``segs`` (its warnings into ``warnings``),
    until ``stop`` is set; the seqs of the photos that did not decode, and the seconds."""
    t = time.monotonic()
    undecoded: set[int] = set()
    for photo in photos:
        if stop.is_set():
            break
        try:
            image = photo.decode()
        except UndecodableImageError as exc:
            warnings.append(f"photo {photo.seq}: {exc}; skipped")
            undecoded.add(photo.seq)
            continue
        wires = segment(image, cfg)
        wires.strength = None
        segs[photo.seq] = wires
        if not wires.wires:
            warnings.append(f"photo {photo.seq}: no wire found")
        tracker.advance(1, note=f"photo {photo.seq}: {len(wires.wires)} wire(s)")
    return undecoded, time.monotonic() - t


def _prior_doubt_px(records: dict, camera: CameraModel) -> float:
    sig = [r.attitude_sigma_deg for r in records.values() if r.attitude_sigma_deg]
    return 2.0 * camera.focal_px * np.radians(float(np.median(sig))) if sig else 20.0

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

from .associate import (Association, AssociationConfig, agree_tol_px, associate,
                        sample_curves)
from .build_problem import build_problem, plane_assignment, point_observations, prior_pose
from .camera_model import CameraModel, Pose
from .fast_solver import FastConfig, Solution, solve_fast
from .paper_solver import PaperConfig, solve_paper
from .prior_points import adjust_priors, matched_observations
from .problem import Problem, Track, eps_p, eps_w, initial_state
from .progress import Tracker
from .run_record import RunRecord, sfm_summary
from .segment import SegmentConfig, segment
from .segment_ridge import RidgeConfig
from .sfm import SfmConfig, SfmError, SfmResult, image_name, restricted, run_sfm
from .span_cut import split_at_supports
from .threads import Background, limit_blas_threads
from .track_merge import Fitted, merge_same_wire
from .wire_fit import WireResult, fit_wire, height_above_ground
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
    wires = []
    for ti in range(len(problem.tracks)):
        wr = fit_wire(problem, sol.state, ti, sol.catenaries[ti])
        if len(wr.points_enu) < 2:
            warnings.append(f"a wire seen in {problem.tracks[ti].photos} photos could not "
                            f"be placed on its plane; left out")
            continue
        if wr.catenary is None:
            warnings.append(f"wire {len(wires)}: no catenary fits its points")
        wires.append(wr)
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
    if gcp_run is not None:  # the errors at the GCPs with the refined cameras
        from .gcp import final_metrics

        final = dict(poses)
        final.update({s: Pose(sol.state.R[i], sol.state.c[i])
                      for i, s in enumerate(problem.seqs)})
        metrics["gcp"], line = final_metrics(gcp_run, final, camera, progress)
        warnings.append(line)
    return Reconstruction(str(log_path), camera, log.origin, n_total, segs, priors,
                          problem, sol, wires, metrics, warnings, cfg, points_enu)


def checked_tracks(curves: list, poses: dict[int, Pose], camera: CameraModel, points_enu,
                   records: dict, points, doubt_px: float, sfm_cameras: bool,
                   cfg: ProcessConfig, warnings: list[str], stages: dict | None = None
                   ) -> tuple[Association, Problem]:
    """The association and the checks that sort its curve groups into wires: the
    problem's tracks. ``stages`` (optional) gets each step's groups as lists of
    ``[seq, wire2d_id]`` (``bench/generalise.py`` tells from them where a true wire was
    lost)."""
    stages = {} if stages is None else stages
    assoc = associate(curves, poses, camera, points_enu, cfg.association, doubt_px)
    warnings += assoc.warnings
    stages["association"] = [_members(g) for g in assoc.groups]
    problem = build_problem(camera, poses, assoc, records, points, cfg.planes)
    # on SfM cameras each track is fitted alone next (_drop_non_parallel), where a track
    # placed under the ground gets its foreign photos taken out
    _drop_ground_structures(problem, assoc, points_enu, cfg, warnings,
                            fit_later=sfm_cameras)
    stages["ground"] = [_members(t.curves) for t in problem.tracks]
    # the same conductor of consecutive spans of a straight line: one plane, one track,
    # several catenaries (process/span_cut.py)
    problem.tracks = [piece for t in problem.tracks
                      for piece in split_at_supports(problem, t, cfg.max_wire_residual_px)]
    stages["spans"] = [_members(t.curves) for t in problem.tracks]
    if sfm_cameras:  # on the priors alone every track is off by their doubt
        _drop_non_parallel(problem, assoc, points_enu, cfg, warnings)
    stages["non_parallel"] = [_members(t.curves) for t in problem.tracks]
    _drop_unchecked(problem, assoc, len({c.seq for c in curves}), cfg, warnings)
    stages["unchecked"] = [_members(t.curves) for t in problem.tracks]
    if sfm_cameras:  # on the priors the fit's place is off by their doubt in every photo
        _drop_contradicted(problem, assoc, curves, doubt_px, cfg, warnings)
    stages["contradicted"] = [_members(t.curves) for t in problem.tracks]
    warnings += assoc.ambiguity_warnings({t.group for t in problem.tracks})
    return assoc, problem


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


def _members(curves) -> list[list[int]]:
    """A group's curves as ``[seq, wire2d_id]`` (a curve cut in pieces: once)."""
    return sorted({(int(c.seq), int(c.wire2d_id)) for c in curves})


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


def _keep_tracks(problem: Problem, keep: list, assoc: Association, n_planes: int | None
                 ) -> None:
    """Only ``keep``; with a k-plane configuration the planes are formed again from the
    kept wires (a dropped group must not claim a plane)."""
    labels, offsets = plane_assignment([assoc.offsets[t.group] for t in keep], n_planes)
    for t, lab in zip(keep, labels):
        t.plane = lab
    problem.offsets0 = np.asarray(offsets, float)
    problem.n_planes = len(offsets)
    problem.tracks = keep


def _drop_unchecked(problem: Problem, assoc: Association, photos_with_curves: int,
                    cfg: ProcessConfig, warnings: list[str]) -> None:
    """Tracks seen in fewer photos than ``min_photos_per_wire``: two curves of anything
    meet on some plane, so such a track has passed no test (measured on drone-3wire: two
    curves of 2 of 11 photos agreed 12 m in front of the line, 4 m above it)."""
    need = min(cfg.min_photos_per_wire, photos_with_curves)
    keep = [t for t in problem.tracks if t.photos >= need]
    # by identity: a Track's == compares its curves' pixel arrays (and raised when two
    # tracks' curves differ in length: random-30 on the priors' cameras)
    kept = {id(t) for t in keep}
    for t in problem.tracks:
        if id(t) not in kept:
            warnings.append(f"a curve group seen in only {t.photos} "
                            f"photos cannot be checked (a wire needs {need}); not taken as "
                            f"a wire")
    if len(keep) < len(problem.tracks):
        _keep_tracks(problem, keep, assoc, cfg.planes)


def _drop_non_parallel(problem: Problem, assoc: Association, points_enu, cfg: ProcessConfig,
                       warnings: list[str]) -> None:
    """Each track fitted alone (its own plane azimuth, cameras fixed): the wires of a line
    run parallel, so a track far off the others' median azimuth, or that no catenary fits,
    is a mix of curves of different wires (or another line) and would drag the common
    plane normal: it is left out. So is one that its own fit puts on the ground (road
    edges on drone-noisy started 10 m up on the association's plane and fitted at 0 m).

    A lone track is fitted too (no azimuth to compare with: its own): random-12 (crossing)
    kept one 4-photo track of clutter curves that no test had looked at, and the final
    solve ran off to NaN (a crash). A track whose fit lies under the ground is a mix of
    curves of different things (nothing real lies there) and gets the same rescue as one
    off the wires' direction (random-13, crossing, a triangle of three circuits: pure
    tracks left 1 -> 3 with the association's groups replayed, no track of clutter more
    on random-4/12/13/22)."""
    if not problem.tracks:
        return
    fits = []
    tracks = list(problem.tracks)
    strays_of: dict[int, list] = {}  # per track (id): the curves taken out as stray
    for t in tracks:
        strays: list = []
        try:
            single, sol = _fit_alone(problem, t, cfg)
            for _ in range(3):  # the worst first: the fit that judges the others improves
                bad = _stray_curves(t, sol, cfg)
                if not bad:
                    break
                strays += [c for i, c in enumerate(t.curves) if i in bad]
                t.curves = [c for i, c in enumerate(t.curves) if i not in bad]
                single, sol = _fit_alone(problem, t, cfg)
        except ValueError:  # the fit ran off to infinity (lund's building edges): no catenary
            fits.append((np.nan, np.nan, None))
            continue
        strays_of[id(t)] = strays
        if strays:
            warnings.append(f"{len(strays)} curve(s) taken for one wire lie off it (clutter "
                            f"next to the wire?); left out of it")
        wr = fit_wire(single, sol.state, 0, sol.catenaries[0])
        fits.append((sol.state.phi, wr.residual_px, height_above_ground(wr.points_enu,
                                                                        points_enu)))
    med = wires_azimuth([(phi, res, h, t.photos) for t, (phi, res, h) in zip(tracks, fits)],
                        cfg)
    keep = []
    todo = list(zip(tracks, fits))
    while todo:
        t, (phi, res_px, h) = todo.pop(0)
        off = abs(np.degrees(np.angle(np.exp(1j * (phi - med)))))
        under = h is not None and h < 0  # a mix: no real thing lies under the ground
        out = strays_of.pop(id(t), [])  # the curves taken out of it
        if (h is None or h >= cfg.min_wire_height_m or under) and (under or not (
                off <= cfg.max_azimuth_spread_deg and res_px <= cfg.max_wire_residual_px)):
            rescued = _rescue(problem, t, med, points_enu, cfg)
            if rescued is not None and (rescued[1][2] is None
                                        or rescued[1][2] >= cfg.min_wire_height_m):
                left = t.photos - rescued[0].photos
                kept_ids = {id(c) for c in rescued[0].curves}
                out = out + [c for c in t.curves if id(c) not in kept_ids]
                t.curves = rescued[0].curves
                phi, res_px, h = rescued[1]
                off = abs(np.degrees(np.angle(np.exp(1j * (phi - med)))))
                warnings.append(f"the curves of {left} photo(s) taken for one wire belong "
                                f"to another (the rest fits one catenary); left out of it")
        rest = _split_off(problem, t, out, points_enu, cfg)
        if rest is not None:  # a mix of two wires: the other's curves judged as a wire
            todo.append(rest)
            warnings.append(f"a curve group held two wires: {rest[0].photos} photo(s) of "
                            f"it judged as a wire of their own")
        if h is not None and h < cfg.min_wire_height_m:
            warnings.append(_low_curve(t, h))
        elif off > cfg.max_azimuth_spread_deg:
            warnings.append(f"a curve group seen in {t.photos} photos runs {off:.1f} deg "
                            f"off the other wires' direction; not taken as a wire")
        elif not res_px <= cfg.max_wire_residual_px:  # NaN: no catenary at all
            warnings.append(f"a curve group seen in {t.photos} photos fits no catenary "
                            f"({res_px:.1f} px rms); not taken as a wire")
        else:
            keep.append(t)
    keep = merge_same_wire(keep, lambda t: _fitted(problem, t, cfg),
                           lambda f: _passes(f, med, points_enu, cfg),
                           cfg.stray_curve_px, warnings)
    _keep_tracks(problem, keep, assoc, cfg.planes)


def _fitted(problem: Problem, track: Track, cfg: ProcessConfig) -> Fitted | None:
    """``track`` fitted alone with its wire (None: the fit ran off)."""
    try:
        single, sol = _fit_alone(problem, track, cfg)
    except ValueError:
        return None
    return Fitted(track, single, sol, fit_wire(single, sol.state, 0, sol.catenaries[0]))


def _passes(f: Fitted, wires_phi: float, points_enu, cfg: ProcessConfig) -> bool:
    """Whether a track fitted alone passes ``_drop_non_parallel``'s tests: along the
    wires' direction, a catenary fits it, over the ground as a wire."""
    off = abs(np.degrees(np.angle(np.exp(1j * (f.sol.state.phi - wires_phi)))))
    h = height_above_ground(f.wire.points_enu, points_enu)
    return bool(off <= cfg.max_azimuth_spread_deg
                and f.wire.residual_px <= cfg.max_wire_residual_px
                and (h is None or h >= cfg.min_wire_height_m))


def wires_azimuth(fits: list[tuple[float, float, float | None, int]], cfg: ProcessConfig
                  ) -> float:
    """The wires' common azimuth (rad) from the tracks' own fits ``(azimuth rad, residual
    px, height over the ground m or None, photos)``: the azimuth the most evidence agrees
    on within ``max_azimuth_spread_deg`` (the test each track is judged by next), the
    weighted median of the tracks that agree with it.

    A track votes only when it could be a wire: a catenary fits it within
    ``max_wire_residual_px`` and its fit does not lie under the ground or on it (below
    ``min_wire_height_m``: mixes, fences, road edges, dropped next anyway). Its weight is
    the photos it has beyond two: two curves of anything meet on *some* plane (the reason
    of ``min_photos_per_wire``), so a 2-photo track's azimuth is free, and each further
    photo is one more view that had to agree. The plain median of all azimuths let a few
    clutter tracks tip it: drone-3wire at 7 photos with the first span cut, a 3-photo
    clutter track cut in two pieces next to three 7-photo wires, the median fell between
    the wires and the clutter and all three wires were dropped as off the direction."""
    tol = np.radians(cfg.max_azimuth_spread_deg)
    phi = np.array([f[0] for f in fits], float)
    res = np.array([f[1] for f in fits], float)
    wire_like = np.array([f[2] is None or f[2] >= cfg.min_wire_height_m for f in fits], bool)
    weight = np.array([max(f[3] - 2, 0) for f in fits], float)
    votes = np.isfinite(phi) & (res <= cfg.max_wire_residual_px) & wire_like & (weight > 0)
    if not votes.any():  # nothing checked yet: every finite azimuth, one vote each
        votes, weight = np.isfinite(phi), np.ones(len(fits))
    if not votes.any():
        return 0.0
    phi, w, r = phi[votes], weight[votes], res[votes]
    apart = np.abs(np.angle(np.exp(1j * (phi[:, None] - phi[None, :]))))
    near = apart <= tol
    support = near @ w
    # the most-supported azimuth; of equal ones the cluster that fits best
    fit_cost = near @ (np.where(np.isfinite(r), r, 0.0) * w)
    best = min(range(len(phi)), key=lambda i: (-support[i], fit_cost[i]))
    members = near[best]
    # the weighted median of the cluster, unwrapped around its seed
    d = np.angle(np.exp(1j * (phi[members] - phi[best])))
    order = np.argsort(d)
    cum = np.cumsum(w[members][order])
    mid = d[order][int(np.searchsorted(cum, 0.5 * cum[-1]))]
    return float(np.angle(np.exp(1j * (phi[best] + mid))))


def _rescue(problem: Problem, track: Track, median_phi: float, points_enu,
            cfg: ProcessConfig) -> tuple[Track, tuple] | None:
    """A track that runs off the other wires' direction or fits no catenary, without the
    photos whose curves lie furthest off its fit, one photo at a time, while it keeps
    ``min_photos_per_wire`` photos: the track (and its fit) that passes both tests, or
    None. The association joins the curves of a wire that only two photos see (the far
    layer of a hand-held walk) onto a near wire that they do not overlap along it; then no
    catenary fits the whole and the stray test, which asks 3x the others' median residual,
    cannot tell (random-4: two 9-photo tracks at 14.4 and 10.5 px, the two foreign curves
    at 24.9 and 14.8 px, their own 2.7-31 px)."""
    cur = replace(track, curves=list(track.curves))
    for _ in range(max(0, track.photos - cfg.min_photos_per_wire)):
        try:
            single, sol = _fit_alone(problem, cur, cfg)
        except ValueError:
            return None
        r = np.abs(sol.wire_residuals_px)
        ends = np.cumsum([len(c.rays) for c in cur.curves])
        per_seq: dict[int, list[float]] = {}
        for c, part in zip(cur.curves, np.split(r, ends[:-1])):
            per_seq.setdefault(c.seq, []).extend(part.tolist())
        worst = max(per_seq, key=lambda s: float(np.median(per_seq[s])))
        cur = replace(cur, curves=[c for c in cur.curves if c.seq != worst])
        try:
            single, sol = _fit_alone(problem, cur, cfg)
        except ValueError:
            return None
        wr = fit_wire(single, sol.state, 0, sol.catenaries[0])
        off = abs(np.degrees(np.angle(np.exp(1j * (sol.state.phi - median_phi)))))
        if off <= cfg.max_azimuth_spread_deg and wr.residual_px <= cfg.max_wire_residual_px:
            return cur, (sol.state.phi, wr.residual_px,
                         height_above_ground(wr.points_enu, points_enu))
    return None


def _split_off(problem: Problem, track: Track, out: list, points_enu, cfg: ProcessConfig
               ) -> tuple[Track, tuple] | None:
    """The curves taken out of ``track`` (as stray, by ``_rescue``) as a track of their
    own, with its fit alone (azimuth, residual px, height over the ground), when they
    come from ``min_photos_per_wire`` photos or more: a group that mixes two wires seen
    in three photos or more each (two passes over two wires, or a far wire's curves
    joined to a near one) holds a second wire, and the checks judge it next like any
    track. None when too few photos are left or the fit runs off."""
    rest = replace(track, curves=list(out))
    if rest.photos < cfg.min_photos_per_wire:
        return None
    try:
        single, sol = _fit_alone(problem, rest, cfg)
    except ValueError:
        return None
    wr = fit_wire(single, sol.state, 0, sol.catenaries[0])
    return rest, (sol.state.phi, wr.residual_px, height_above_ground(wr.points_enu,
                                                                     points_enu))


def _fit_alone(problem: Problem, track: Track, cfg: ProcessConfig
               ) -> tuple[Problem, Solution]:
    """One track on its own plane and azimuth, the cameras fixed."""
    single = replace(problem, tracks=[replace(track, plane=0)], n_planes=1,
                     offsets0=np.asarray(problem.offsets0)[[track.plane]], points=None)
    # a lone straight edge (lund) drives the catenary to infinity; numpy's overflow
    # warnings from inside the solver are not for the user: the caller judges the fit
    # (no finite residual -> "fits no catenary")
    with np.errstate(all="ignore"):
        return single, solve_fast(single, replace(cfg.fast, refine_cameras=False))


def _stray_curves(track: Track, sol: Solution, cfg: ProcessConfig) -> set[int]:
    """Curves of a track whose median residual is far above the others' (and above
    ``stray_curve_px``): clutter next to a wire that the association took for it. On
    handheld-6wire four such pieces (8-24 px) had turned a wire 6 deg off the others
    (its own curves: 0.4-2.7 px)."""
    r = np.abs(sol.wire_residuals_px)
    ends = np.cumsum([len(c.rays) for c in track.curves])
    med = np.array([np.median(part) for part in np.split(r, ends[:-1])])
    limit = max(cfg.stray_curve_px, 3.0 * float(np.median(med)))
    bad = {i for i, m in enumerate(med) if m > limit}
    left = {c.seq for i, c in enumerate(track.curves) if i not in bad}
    return bad if len(med) > 2 and len(left) >= 2 else set()


def _drop_ground_structures(problem: Problem, assoc: Association, points_enu, cfg, warnings,
                            fit_later: bool = False) -> None:
    """Fence rails, kerbs and road edges look like wires from above: drop the tracks that
    run less than ``min_wire_height_m`` over the ground the SfM points show. With
    ``fit_later`` (each track is fitted alone next) a track placed *under* the ground on
    the association's plane is kept for that fit: it is a mix of curves of different
    wires (random-12/13, crossing flights: every wire lost here was in such a group), and
    the fit alone can take the foreign photos out (``_rescue``)."""
    if points_enu is None or not len(points_enu):
        return
    state = initial_state(problem)
    keep = []
    for ti, track in enumerate(problem.tracks):
        wr = fit_wire(problem, state, ti)
        if len(wr.points_enu) < 2:
            warnings.append(f"a curve group seen in {track.photos} photos does not meet "
                            f"its plane; not taken as a wire")
            continue
        h = height_above_ground(wr.points_enu, points_enu)
        if h is not None and h < cfg.min_wire_height_m and not (fit_later and h < 0):
            warnings.append(_low_curve(track, h))
            continue
        keep.append(track)
    _keep_tracks(problem, keep, assoc, cfg.planes)


def _low_curve(track: Track, h: float) -> str:
    if h < 0:  # two curves that met on some plane under the ground: no real thing
        return (f"a curve seen in {track.photos} photos would lie {-h:.1f} m under the ground "
                f"the SfM points show (curves of different things matched); not taken as a wire")
    return (f"a curve seen in {track.photos} photos runs {h:.1f} m over the ground (a fence, "
            f"kerb or road edge?); not taken as a wire")


# a photo "shows" a wire where curves of it lie along at least this share of the wire's
# in-frame image (a wire segmented in one piece of two, behind a pylon, still counts)
SHOWN_SHARE = 0.5


def photos_against(problem: Problem, track: Track, wire_points_enu: np.ndarray,
                   curves: list, cfg: ProcessConfig, doubt_px: float
                   ) -> tuple[list[int], list[int]]:
    """The photos outside ``track`` that would see the wire where its own fit puts it
    (``wire_points_enu``), split into those that show a curve there and those that do not.

    "Would see": in front of the camera and inside the frame over a run at least as long
    as the segmentation's shortest curve (``min_length_frac`` of the diagonal: a shorter
    image is never a curve, so its absence says nothing). "Shows": curves of that photo
    lie within the association's own agreement tolerance (``agree_px`` at 2400 px plus the
    pose doubt: what two curves of one wire differ by) along ``SHOWN_SHARE`` of that run.
    Only photos with at least one curve are asked (a photo the segmentation failed on
    tells nothing)."""
    from scipy.spatial import cKDTree

    cam = problem.camera
    own = {c.seq for c in track.curves}
    by_seq: dict[int, list] = {}
    for c in curves:
        by_seq.setdefault(c.seq, []).append(c)
    tol = agree_tol_px(cfg.association, cam, doubt_px)
    min_run = cfg.segmentation.ridge.min_length_frac * float(np.hypot(cam.width, cam.height))
    shown, not_shown = [], []
    for i, seq in enumerate(problem.seqs):
        if seq in own or seq not in by_seq:
            continue
        uv, front = cam.project(problem.poses0[i], wire_points_enu)
        inside = front & cam.in_image(np.nan_to_num(uv, nan=-1e9))
        if inside.sum() < 2:
            continue
        run = uv[inside]
        if float(np.sum(np.linalg.norm(np.diff(run, axis=0), axis=1))) < min_run:
            continue
        near = cKDTree(np.vstack([c.px for c in by_seq[seq]])).query(run)[0] <= tol
        (shown if near.mean() >= SHOWN_SHARE else not_shown).append(seq)
    return shown, not_shown


def _drop_contradicted(problem: Problem, assoc: Association, curves: list, doubt_px: float,
                       cfg: ProcessConfig, warnings: list[str]) -> None:
    """A track is withheld when more photos outside it would see its wire, where its own
    fit puts it, and show no curve there than photos show it at all (its own plus the
    outside ones that show a curve there).

    Why: two curves of different wires in two photos always meet on some plane (each
    curve's cast is its wire scaled about its camera), and a staircase of such pairs along
    a flight that follows the line is a group of 3-5 photos that fits one catenary well:
    random-10 (oblique, RTK fixed, SfM 0.06 m / 0.12 deg) had 5 such groups, one curve of
    a different wire in each photo, placed 70-125 m beyond the line and 13.6 deg off it,
    and they outvoted the true wires' direction: 0/12 found + 5 extra (the support-first
    grouping took it to 5/12 + 1, this check to 5/12 + 0). Such a wire is
    contradicted by the other photos, which look at the place where it would be and show
    nothing; a real wire is shown by most photos that see its place (the segmentation
    misses some, hence the majority, not a unanimity)."""
    keep = []
    for t in problem.tracks:
        f = _fitted(problem, t, cfg)
        if f is None or len(f.wire.points_enu) < 2:
            keep.append(t)
            continue
        shown, not_shown = photos_against(problem, t, f.wire.points_enu, curves, cfg,
                                          doubt_px)
        if len(not_shown) > t.photos + len(shown):
            warnings.append(f"a wire seen in {t.photos} photos is withheld: {len(not_shown)} "
                            f"other photos look at where it would be and show no curve "
                            f"there (two wires' curves that meet on a plane where no wire "
                            f"is)")
        else:
            keep.append(t)
    if len(keep) < len(problem.tracks):
        _keep_tracks(problem, keep, assoc, cfg.planes)

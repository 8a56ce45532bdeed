"""`wirescan process --spans`: a corridor as span jobs on a Dask cluster, merged.

The photos are cut into span jobs along the flight path, each with some photos of its
neighbours (process/span_split.py). One SfM of all the photos runs first (a job on a
worker) and every span job takes its photos' cameras and points from it, so the jobs'
wires sit in one gauge (``--span-sfm own``: each job its own SfM, nothing before the
jobs). Each span job is then the rest of the chain (segmentation, the association, the
solver, the outputs in ``OUT/spans/span-K/``) on one Dask worker: a local cluster of ``--workers`` processes by default, or the
cluster at ``--scheduler`` (its workers must read the log and write ``OUT`` at the
same paths: a shared file system). The jobs' results merge into one
``reconstruction.json``: the log's one enu origin (every job georeferences on the
same priors), each job's wires on its side of the cuts, a wire crossing a cut joined
from its two parts and fitted again, ids unique across jobs, each camera from the job
that holds it as its own (not an overlap photo), and ``spans`` listing each job.
"""

from __future__ import annotations

import json
import logging
import time
from pathlib import Path

import numpy as np

from capture.errors import WirescanError
from capture.flightlog import FlightLog

from .azimuth_pool import JobAzimuth, pool
from .outputs import OutputOptions
from .progress import Tracker
from .reconstruct import ProcessConfig, ProcessError
from .report import write_spans_report
from .span_split import Cuts, join_wires, plan_cuts

TOPIC = "wirescan-progress"  # the workers' progress lines, forwarded to the client
# photos of each neighbour a span job also gets: corridor surveys are flown at 60-80 %
# forward overlap, so a point of the line is in 3-5 consecutive photos; 4 each side
# give the line near a cut as many photos in both jobs as in one (the chain needs a
# wire in 3)
OVERLAP_PHOTOS = 4
# two span jobs' supports closer than this (horizontally) are one support seen by both:
# a support is placed where wire ends meet (the jobs' wires near a cut differ by
# 0.07-0.14 m, tests/test_spans.py), a lattice tower's base is up to ~10 m wide, and
# two supports of one line stand a span apart (the shortest the scene family draws: 60 m)
SAME_SUPPORT_M = 10.0
SFM_MODES = ("shared", "own")


class SpanError(WirescanError):
    """The span options or the cluster are wrong (one sentence says why)."""


def parse_spans(text: str) -> int | None:
    """``auto`` -> None, else a job count >= 1."""
    if text == "auto":
        return None
    try:
        n = int(text)
    except ValueError:
        raise SpanError(f"--spans {text!r}: give 'auto' or a number of span jobs") from None
    if n < 1:
        raise SpanError(f"--spans {n}: at least 1 span job")
    return n


def auto_jobs(photos: int, overlap: int) -> int:
    """As many jobs as keep each job's own photos at least the overlap it adds on both
    sides: at most twice the photos in all, where SfM grows linearly with the photos
    and the association faster (bench/speed.py: 30 -> 60 photos, x3.3)."""
    return max(1, photos // (2 * overlap))


# ---- on the workers -----------------------------------------------------------------


def _worker_progress(prefix: str):
    try:
        from distributed import get_worker

        worker = get_worker()
    except (ImportError, ValueError):
        return lambda text: None
    return lambda text: worker.log_event(TOPIC, f"{prefix}{text}")


def run_shared_sfm(log_path: str, work_dir: str, cfg: ProcessConfig):
    """The corridor's one SfM (``reconstruct.shared_sfm``), on a worker; None if it failed."""
    from .reconstruct import shared_sfm

    return shared_sfm(log_path, Path(work_dir), cfg, _worker_progress("shared SfM: "))


def _seconds_of(result) -> float | None:
    """The shared SfM's seconds (None where it failed), read on the worker."""
    return None if result is None else result.seconds


def solve_span_job(index: int, log_path: str, seqs: list[int], out_dir: str,
                   cfg: ProcessConfig, shared=None) -> dict:
    """One span, its first pass: the chain on its photos up to its wires (kept on the
    worker for :func:`finish_span_job`), with its plane azimuth and that azimuth's sigma
    (process/plane_uncertainty.py). ``shared``: the corridor's SfM (``run_shared_sfm``)
    whose cameras and points the job takes, or None (its own)."""
    from .reconstruct import reconstruct
    from .run_record import RunRecord

    t0 = time.monotonic()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    progress = _worker_progress(f"span {index}: ")
    record = RunRecord(log_path)
    job = {"index": index, "record": record, "out": out_dir}
    try:
        rec = reconstruct(log_path, out / "work", cfg, progress, record=record, photos=seqs,
                          shared=shared)
        job.update(rec=rec, azimuth=_azimuth_of(rec))
    except WirescanError as exc:
        job["error"] = exc
    except Exception as exc:  # a bug in one span loses that span, not the others' wires
        import traceback

        (out / "traceback.txt").write_text(traceback.format_exc())
        job["error"] = ProcessError(
            f"internal error in span job {index}: {type(exc).__name__}: {exc} (traceback "
            f"in {out / 'traceback.txt'})")
    job["seconds"] = time.monotonic() - t0
    return job


def _azimuth_of(rec) -> JobAzimuth | None:
    """A job's plane azimuth and its sigma (the fast solver's only: the paper's NEWUOA
    keeps no Jacobian)."""
    from .plane_uncertainty import plane_sigma

    if rec.problem is None or rec.solution is None or rec.config.solver != "fast":
        return None
    ps = plane_sigma(rec.problem, rec.solution, rec.config.fast,
                     rec.metrics.get("eps_P_initial_px"))
    if ps is None:
        return None
    return JobAzimuth(float(rec.solution.state.phi),
                      None if ps.azimuth_jackknife_rad is None else ps.azimuth_rad,
                      len(rec.problem.tracks))


def azimuth_summary(job: dict) -> JobAzimuth | None:
    """What the client needs of a first pass (its Reconstruction stays on the worker)."""
    return job.get("azimuth")


def with_azimuth(rec, phi: float):
    """``rec`` with its planes and catenaries solved again on its cameras with the
    azimuth held at ``phi`` (rad), its wires fitted again (reconstruct's step 6)."""
    from dataclasses import replace

    from .fast_solver import solve_planes
    from .problem import eps_w
    from .wire_fit import placed_wires

    sol = solve_planes(rec.problem, rec.solution, rec.config.fast, phi)
    new: list[str] = []  # this pass's warnings about its wires, those not said already
    wires = placed_wires(rec.problem, sol.state, sol.catenaries, new)
    warnings = [*rec.warnings, *(w for w in new if w not in rec.warnings)]
    metrics = dict(rec.metrics, eps_W_final=eps_w(rec.problem, sol.state),
                   evaluations=sol.evaluations)
    return replace(rec, solution=sol, wires=wires, metrics=metrics, warnings=warnings)


def finish_span_job(job: dict, cfg: ProcessConfig, opts: OutputOptions,
                    phi: float | None = None, note: str | None = None) -> dict:
    """One span, its second pass: its planes again with the pooled azimuth ``phi`` (None:
    its own kept), its outputs in its folder; returns its reconstruction.json (or the
    error) with its seconds (both passes)."""
    from .outputs import assess, reconstruction_json, write_outputs
    from .report import write_failure_report, write_report

    t0 = time.monotonic()
    out, index, record = Path(job["out"]), job["index"], job["record"]
    try:
        if "error" in job:
            raise job["error"]
        rec = job["rec"]
        if phi is not None:
            rec = with_azimuth(rec, phi)
        if note:  # a copy: the first pass's list stays as it was (a retried job)
            from dataclasses import replace

            rec = replace(rec, warnings=[*rec.warnings, note])
        a = assess(rec, opts)
        data = reconstruction_json(rec, opts, a)
        write_outputs(out, rec, opts, a, data)
        write_report(out, rec, data, a, record, opts)
        return {"index": index, "data": data,
                "seconds": job["seconds"] + time.monotonic() - t0}
    except WirescanError as exc:
        write_failure_report(out, record, exc, cfg, opts.report_assets)
        return {"index": index, "error": str(exc),
                "seconds": job["seconds"] + time.monotonic() - t0}
    except Exception as exc:
        import traceback

        (out / "traceback.txt").write_text(traceback.format_exc())
        err = ProcessError(f"internal error in span job {index}: {type(exc).__name__}: "
                           f"{exc} (traceback in {out / 'traceback.txt'})")
        write_failure_report(out, record, err, cfg, opts.report_assets)
        return {"index": index, "error": str(err),
                "seconds": job["seconds"] + time.monotonic() - t0}


def run_span_job(index: int, log_path: str, seqs: list[int], out_dir: str,
                 cfg: ProcessConfig, opts: OutputOptions, shared=None) -> dict:
    """One span in one go, its own azimuth kept (both passes on one worker)."""
    return finish_span_job(solve_span_job(index, log_path, seqs, out_dir, cfg, shared),
                           cfg, opts)


# ---- on the client ------------------------------------------------------------------


def open_client(workers: int, scheduler: str | None):
    """A Dask client: on the cluster at ``scheduler``, or on a local cluster of
    ``workers`` processes of one thread each (pycolmap runs its own threads)."""
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise SpanError("--spans needs dask.distributed: pip install 'wirescan[process]'"
                        ) from None
    # the scheduler and the nannies run in this process: their INFO lines are not the
    # user's business (the span jobs' progress comes through TOPIC)
    logging.getLogger("distributed").setLevel(logging.WARNING)
    if scheduler:
        try:
            return Client(scheduler, timeout="20s"), None
        except (OSError, TimeoutError, ValueError) as exc:
            raise SpanError(f"--scheduler {scheduler}: no Dask scheduler answered ({exc})"
                            ) from None
    if workers < 1:
        raise SpanError(f"--workers {workers}: at least 1")
    # no memory limit: a worker past Dask's default share (RAM / workers) would be
    # restarted in the middle of SfM, and the job with it
    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                           dashboard_address=None, memory_limit=0,
                           silence_logs=logging.ERROR)
    return Client(cluster), cluster


def process_spans(log_path: str, out: Path, cfg: ProcessConfig, opts: OutputOptions,
                  jobs: int | None, workers: int = 2, scheduler: str | None = None,
                  overlap: int = OVERLAP_PHOTOS, progress=print, sfm: str = "shared",
                  pool_azimuths: bool = True) -> dict:
    """The corridor in span jobs (``jobs`` None: :func:`auto_jobs`); returns the merged
    reconstruction.json (also written to ``out``), its ``spans`` listing each job.
    ``sfm``: "shared", one SfM of all the photos first (one job on a worker) whose
    cameras and points every span job takes, so that the jobs' wires sit in one gauge;
    "own", each job its own SfM of its photos (nothing runs before the jobs, but two
    neighbouring jobs' models differ by their own errors: 0.07-0.14 m at 1.1 MP on
    drone-3wire, tests/test_spans.py). ``pool_azimuths``: the jobs' plane azimuths pooled
    where neighbours agree (process/azimuth_pool.py), each job's planes solved again
    with it; False: each job keeps its own."""
    if sfm not in SFM_MODES:
        raise SpanError(f"--span-sfm {sfm!r}: give one of {', '.join(SFM_MODES)}")
    t0 = time.monotonic()
    log = FlightLog.open(log_path)
    positions = {}
    for ref in log.photos:
        rec = log.capture_for(ref.seq, ref.stamp_ns)
        if rec is not None:
            positions[ref.seq] = np.asarray(rec.position_enu_m, float)
    if len(positions) < 2 or len(positions) < len(log.photos) // 2:
        raise ProcessError(f"{log_path}: span jobs are cut along the photos' pose priors; "
                           f"{len(positions)} of {len(log.photos)} photos have one")
    if jobs is None:
        jobs = auto_jobs(len(positions), overlap)
    try:
        cuts = plan_cuts(positions, jobs, overlap)
    except ValueError as exc:
        raise ProcessError(f"{log_path}: {exc}; no corridor to cut into spans") from None
    # a photo without a prior goes to the job of its neighbour in time
    for ref in log.photos:
        if ref.seq not in positions:
            near = min(positions, key=lambda q: abs(q - ref.seq))
            for p in cuts.photos:
                if near in p:
                    p.append(ref.seq)
    progress(f"spans: {len(cuts.bounds)} span job(s) of "
             + ", ".join(str(len(p)) for p in cuts.photos) + f" photos along "
             f"{cuts.track.length_m:.0f} m of path, cut at "
             + (", ".join(f"{b[0]:.0f} m" for b in cuts.bounds[1:]) or "nowhere"))
    client, cluster = open_client(workers, scheduler)
    try:
        client.subscribe_topic(TOPIC, lambda event: progress(str(event[1])))
        n_workers = max(1, len(client.scheduler_info().get("workers", {})))
        tracker = Tracker(progress, "span jobs", len(cuts.bounds), "spans")
        from distributed import as_completed

        shared = None
        if sfm == "shared":
            progress("spans: one SfM of all the photos, shared by the span jobs")
            shared = client.submit(run_shared_sfm, str(log_path), str(out / "spans" / "sfm"),
                                   cfg, pure=False)
        first = [client.submit(solve_span_job, k, str(log_path), sorted(p),
                               str(out / "spans" / f"span-{k}"), cfg, shared, pure=False)
                 for k, p in enumerate(cuts.photos)]
        asked = {client.submit(azimuth_summary, f, pure=False): k for k, f in enumerate(first)}
        summaries: list[JobAzimuth | None] = [None] * len(first)
        for fut in as_completed(list(asked)):
            k = asked[fut]
            summaries[k] = fut.result()
            tracker.advance(1, note=f"span {k}: solved" + (
                "" if summaries[k] is None else
                f", plane azimuth {np.degrees(summaries[k].phi_rad):.3f} deg"))
        phis, pool_warnings = (pool(summaries) if pool_azimuths
                               else ([None] * len(first), []))
        for k, phi in enumerate(phis):
            if phi is not None:
                progress(f"spans: span {k}'s planes again at the pooled azimuth "
                         f"{np.degrees(phi):.3f} deg (its own "
                         f"{np.degrees(summaries[k].phi_rad):.3f})")
        futures = [client.submit(finish_span_job, f, cfg, opts, phi, _pool_note(phi, s),
                                 pure=False) for f, phi, s in zip(first, phis, summaries)]
        results = []
        for fut in as_completed(futures):
            r = fut.result()
            results.append(r)
            progress(f"spans: span {r['index']}: " + (
                r["error"] if "error" in r else f"{len(r['data']['wires'])} wire(s)"))
        # its seconds only: the model itself stays on the worker
        shared_s = (client.submit(_seconds_of, shared, pure=False).result()
                    if shared is not None else None)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    results.sort(key=lambda r: r["index"])
    data = merge(results, cuts, len(log.photos), overlap)
    data["warnings"] += pool_warnings
    data["split"]["azimuths"] = [None if s is None else {
        "own_deg": round(float(np.degrees(s.phi_rad)), 4),
        "sigma_deg": None if s.sigma_rad is None else round(float(np.degrees(s.sigma_rad)), 4),
        "wires": s.wires,
        "pooled_deg": None if phi is None else round(float(np.degrees(phi)), 4)}
        for s, phi in zip(summaries, phis)]
    data["split"]["sfm"] = ("one SfM of all the photos, shared by the jobs" if sfm == "shared"
                            else "each job its own SfM of its photos")
    data["metrics"]["seconds"] = {"total": round(time.monotonic() - t0, 2),
                                  "span_jobs": [round(r["seconds"], 2) for r in results]}
    if shared_s is not None:
        data["metrics"]["seconds"]["shared_sfm"] = round(shared_s, 2)
    data["metrics"]["workers"] = n_workers
    (out / "reconstruction.json").write_text(json.dumps(data, indent=1))
    write_spans_report(out, data)
    return data


def merge(results: list[dict], cuts: Cuts, photos_total: int, overlap: int) -> dict:
    """The span jobs' reconstruction.json merged into one (see the module's text)."""
    good = [r for r in results if "data" in r]
    if not good:
        raise ProcessError("no span job produced a reconstruction: " + "; ".join(
            f"span {r['index']}: {r['error']}" for r in results))
    first = good[0]["data"]
    warnings, spans, cameras = [], [], {}
    per_job: list[list[dict]] = [[] for _ in results]
    doubtful: list[dict] = []
    for r in results:
        k = r["index"]
        lo, hi = cuts.bounds[k]
        own = cuts.own[k]
        entry = {"index": k, "along_start_m": _num(lo), "along_end_m": _num(hi),
                 "photos": cuts.photos[k], "own_photos": own,
                 "seconds": round(r["seconds"], 2), "report": f"spans/span-{k}/report.html"}
        spans.append(entry)
        if "error" in r:
            entry["error"] = r["error"]
            warnings.append(f"span {k} ({_num(lo)} to {_num(hi)} m along the path): "
                            f"{r['error']}")
            continue
        d = r["data"]
        if d["origin"] != first["origin"]:  # one log, one origin: a mix-up otherwise
            raise ProcessError(f"span {k}: its origin differs from span "
                               f"{good[0]['index']}'s")
        per_job[k] = d["wires"]
        for w in d.get("doubtful_wires", []):  # kept apart, not joined: by its middle
            mid = np.mean(np.asarray(w["points_enu_m"])[:, :2], axis=0)
            if lo <= float(cuts.track.locate(mid[None])[0]) < hi:
                doubtful.append(dict(w, spans=[k]))
        for cam in d["cameras"]:
            if cam["seq"] in own or cam["seq"] not in cameras:
                cameras[cam["seq"]] = cam
        warnings += [f"span {k}: {text}" for text in d["warnings"]]
        entry["metrics"] = d["metrics"]
    wires = join_wires(per_job, cuts)
    for i, w in enumerate(wires + doubtful):
        w["id"] = i
    for entry in spans:
        entry["wires"] = [w["id"] for w in wires if entry["index"] in w["spans"]]
        entry["doubtful_wires"] = [w["id"] for w in doubtful if entry["index"] in w["spans"]]
    used = sorted({s for w in wires for s in w["support_images"]})
    metric_keys = ("eps_P_initial_px", "eps_P_final_px", "eps_W_initial", "eps_W_final")
    metrics = {m: max(g["data"]["metrics"][m] for g in good) for m in metric_keys}
    metrics.update({"lambda": first["metrics"].get("lambda"),
                    "optimizer": first["metrics"].get("optimizer"),
                    "evaluations": sum(g["data"]["metrics"]["evaluations"] for g in good),
                    "eps_over_spans": "the largest of the span jobs' (each in "
                                      "spans[].metrics)"})
    return {"format": "wirescan-reconstruction", "version": "1",
            "source": dict(first["source"], images_used=len(used), images_total=photos_total),
            "origin": first["origin"], "frame": "enu",
            "wires": wires, "doubtful_wires": doubtful,
            "cameras": [cameras[s] for s in sorted(cameras)],
            "metrics": metrics, "warnings": warnings,
            "georeferencing": first.get("georeferencing"),
            "line": merge_supports([g["data"].get("line") for g in good]),
            "clearance": first.get("clearance"),
            "split": {"method": "the photos cut into contiguous groups along the flight "
                                "path (its along-track coordinate), each job with "
                                f"{overlap} photos of each neighbour",
                      "path_length_m": round(cuts.track.length_m, 2),
                      "cuts_along_m": [round(b[0], 2) for b in cuts.bounds[1:]]},
            "spans": spans}


def merge_supports(lines: list[dict | None]) -> dict:
    """The span jobs' supports (towers, poles) as one list, a support that two jobs found
    near their cut kept once (the one with more evidence points). The spans between
    supports and the shield wires stay per job (their wire numbers are the job's own)."""
    merged: list[dict] = []
    for line in lines:
        for sup in (line or {}).get("supports", []):
            xy = np.asarray(sup["position_enu_m"][:2], float)
            twin = next((i for i, m in enumerate(merged) if np.hypot(
                *(np.asarray(m["position_enu_m"][:2]) - xy)) < SAME_SUPPORT_M), None)
            if twin is None:
                merged.append(sup)
            elif sup.get("points", 0) > merged[twin].get("points", 0):
                merged[twin] = sup
    return {"spans": [], "shield_wires": [], "supports": merged,
            "notes": ["merged from the span jobs: the supports once each (within "
                      f"{SAME_SUPPORT_M:g} m); spans and shield wires in each job's own "
                      "result (spans[].report)"]}


def _pool_note(phi: float | None, own: JobAzimuth | None) -> str | None:
    if phi is None or own is None:
        return None
    return (f"the planes were solved again at the azimuth pooled with the neighbouring "
            f"span job(s) ({np.degrees(phi):.3f} deg; this job's own "
            f"{np.degrees(own.phi_rad):.3f} +- {np.degrees(own.sigma_rad):.3f} deg)")


def _num(v: float) -> float | None:
    return round(float(v), 2) if np.isfinite(v) else None


def run_cli(args, out: Path, cfg: ProcessConfig, opts: OutputOptions) -> int:
    """``wirescan process ... --spans``: the span jobs, their merged result, one line per
    wire on stderr as the one-job run prints."""
    import sys

    from .importer.import_cmd import flight_log_for
    from .progress import TerminalProgress

    jobs = parse_spans(args.spans)
    if args.workers < 1:
        raise SpanError(f"--workers {args.workers}: at least 1")
    progress = TerminalProgress(sys.stderr).watch()
    try:
        log = flight_log_for(args, out, progress)
        data = process_spans(log, out, cfg, opts, jobs, args.workers, args.scheduler,
                             progress=progress, sfm=args.span_sfm)
    finally:
        progress.close()
    for w in data["wires"]:
        c = w["catenary"]
        sag = f"sag {c['sag_m']:.2f} m" if c else "no catenary"
        print(f"wire {w['id']} (span job {', '.join(map(str, w['spans']))}): "
              f"{len(w['support_images'])} photos, {sag}", file=sys.stderr)
    for text in data["warnings"]:
        print(f"warning: {text}", file=sys.stderr)
    print(f"{len(data['wires'])} wire(s) from {len(data['spans'])} span job(s) -> "
          f"{out / 'reconstruction.json'}; report: {out / 'report.html'}")
    return 0

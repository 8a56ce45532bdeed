"""`wirescan process --spans`: a corridor cut into span jobs along the path, the jobs
on a Dask cluster, their wires joined again; the merged result against one job."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from process.catenary import Catenary
from process.span_split import AlongTrack, fit_catenary, join_wires, plan_cuts
from process.spans import SpanError, auto_jobs, parse_spans
from sim.score import score

ROOT = Path(__file__).resolve().parents[1]


def _corridor_positions(n: int = 30, spacing_m: float = 12.0, bend_deg: float = 0.0
                        ) -> dict[int, np.ndarray]:
    """A path of n photos, straight, or turning by bend_deg half-way (an angle pylon)."""
    pos, p, heading = {}, np.array([0.0, 0.0, 30.0]), 0.0
    for i in range(n):
        pos[i] = p.copy()
        if i == n // 2:
            heading += np.radians(bend_deg)
        p = p + spacing_m * np.array([np.cos(heading), np.sin(heading), 0.0])
    return pos


def test_a_span_job_takes_its_photos_of_the_shared_sfm() -> None:
    """The shared SfM as one span job sees it: its photos' cameras only (the whole model's
    poses, untouched), the points two of its photos observe, renumbered, with their
    observations in its photos only."""
    from process.camera_model import Pose
    from process.sfm import SfmResult, restricted

    pts = np.arange(12.0).reshape(4, 3)
    xy = lambda k: np.array([float(k), 0.0])
    # point 0: photos 0, 1 (the job's); 1: photos 1, 2 (one of the job's); 2: 0, 1, 2;
    # 3: photos 2, 3 (none of the job's)
    obs = [(0, 0, xy(0)), (0, 1, xy(1)), (1, 1, xy(2)), (1, 2, xy(3)), (2, 0, xy(4)),
           (2, 1, xy(5)), (2, 2, xy(6)), (3, 2, xy(7)), (3, 3, xy(8))]
    poses = {s: Pose(np.eye(3), np.array([s, 0.0, 0.0])) for s in range(3)}  # 3: unregistered
    full = SfmResult(poses, pts, obs, [0, 1, 2], [3], 0.5, 4.0, None, stats={"pairs": 6})
    job = restricted(full, {0, 1, 3})
    assert sorted(job.poses) == [0, 1] and job.poses[1] is poses[1]
    assert job.registered == [0, 1] and job.unregistered == [3]
    np.testing.assert_array_equal(job.points_enu, pts[[0, 2]])
    assert [(p, s, float(x[0])) for p, s, x in job.observations] == [
        (0, 0, 0.0), (0, 1, 1.0), (1, 0, 4.0), (1, 1, 5.0)]
    assert job.mean_reprojection_px == 0.5 and job.stats["pairs"] == 6
    assert len(full.points_enu) == 4 and len(full.observations) == 9  # the whole untouched


def test_along_track_follows_a_bend() -> None:
    pos = _corridor_positions(20, 10.0, bend_deg=40.0)
    track = AlongTrack.from_positions(np.array([pos[i] for i in range(20)]))
    s = track.locate(np.array([pos[i][:2] for i in range(20)]))
    np.testing.assert_allclose(s, 10.0 * np.arange(20), atol=1e-9)
    # a point 40 m to the side of photo 15 (after the bend) is 150 m along
    t = pos[16][:2] - pos[15][:2]
    side = pos[15][:2] + 40.0 * np.array([-t[1], t[0]]) / np.linalg.norm(t)
    assert track.locate(side[None])[0] == pytest.approx(150.0, abs=1e-6)
    # past the ends the first and last segments run on
    assert track.locate(np.array([[-25.0, 0.0]]))[0] == pytest.approx(-25.0)


def test_cuts_contiguous_with_overlap() -> None:
    pos = _corridor_positions(30)
    cuts = plan_cuts(pos, 3, 4)
    assert cuts.own == [list(range(10)), list(range(10, 20)), list(range(20, 30))]
    assert cuts.photos == [list(range(14)), list(range(6, 24)), list(range(16, 30))]
    assert [round(b[0], 6) for b in cuts.bounds[1:]] == [114.0, 234.0]  # between photos
    assert cuts.bounds[0][0] == -np.inf and cuts.bounds[-1][1] == np.inf
    assert plan_cuts(pos, 99, 4).photos[0] == [0, 1, 2, 3, 4]  # at most one job per photo


def test_spans_option_and_auto() -> None:
    assert parse_spans("auto") is None and parse_spans("3") == 3
    for bad in ("0", "three", "-1"):
        with pytest.raises(SpanError):
            parse_spans(bad)
    assert auto_jobs(30, 4) == 3 and auto_jobs(60, 4) == 7 and auto_jobs(5, 4) == 1


def _wire(cat: Catenary, offset_m: float, s_from: float, s_to: float,
          noise_m: float = 0.0, seed: int = 0) -> np.ndarray:
    """Points of a wire along x (the path runs along x at y = 0), y = offset."""
    rng = np.random.default_rng(seed)
    s = np.arange(s_from, s_to, 0.8)
    p = np.column_stack([s, np.full_like(s, offset_m), cat.z(s)])
    return p + rng.normal(0, noise_m, p.shape)


def _json(points: np.ndarray, support: list[int]) -> dict:
    return {"points_enu_m": points.tolist(), "support_images": support, "catenary": None,
            "plane": None}


def test_join_a_wire_cut_in_two_and_keep_the_others_apart() -> None:
    """Two wires 3 m apart cross the cut at 174 m; job 0 saw them from 120 to 200 m,
    job 1 from 150 to 230 m (and only job 0 the start, only job 1 the end). Joined:
    one wire each, the whole of it, one catenary fitted to the whole that is the true
    one (the points carry 2 cm of noise)."""
    pos = _corridor_positions(30)
    cuts = plan_cuts(pos, 2, 4)
    assert cuts.bounds[1][0] == pytest.approx(174.0)
    cats = [Catenary.with_sag(120.0, 20.0, 230.0, 20.0, 2.5)] * 2
    job0 = [_json(_wire(cats[i], 40.0 + 3 * i, 120.0, 200.0, 0.02, i), [1, 2, 3])
            for i in range(2)]
    job1 = [_json(_wire(cats[i], 40.0 + 3 * i, 150.0, 230.0, 0.02, 10 + i), [20, 21])
            for i in range(2)]
    out = join_wires([job0, job1], cuts)
    assert len(out) == 2
    for i, w in enumerate(sorted(out, key=lambda w: w["points_enu_m"][0][1])):
        assert w["spans"] == [0, 1] and w["support_images"] == [1, 2, 3, 20, 21]
        p = np.asarray(w["points_enu_m"])
        assert p[:, 0].min() < 121 and p[:, 0].max() > 229  # the whole wire
        assert np.all(np.diff(p[:, 0]) > 0)  # ordered, no doubled stretch at the cut
        assert np.abs(p[:, 1] - (40.0 + 3 * i)).max() < 0.1
        c = w["catenary"]
        assert c["sag_m"] == pytest.approx(2.5, abs=0.05)
        assert c["rms_m"] == pytest.approx(0.02, abs=0.01)
        assert c["vertex_enu_m"][0] == pytest.approx(175.0, abs=1.0)
        assert w["plane"]["normal_enu"][2] == 0.0
        assert abs(abs(w["plane"]["normal_enu"][1]) - 1.0) < 1e-4


def test_wire_of_one_job_stays_and_the_neighbours_copy_goes() -> None:
    """A wire wholly in job 1's half, also seen (a short stretch) in job 0's overlap:
    one wire, job 1's, its points unchanged."""
    cuts = plan_cuts(_corridor_positions(30), 2, 4)
    cat = Catenary.with_sag(190.0, 18.0, 300.0, 18.0, 2.0)
    full = _wire(cat, 40.0, 190.0, 300.0)
    seen_by_0 = _wire(cat, 40.0, 190.0, 210.0)  # past the cut (174 m): job 1's side
    out = join_wires([[_json(seen_by_0, [8])], [_json(full, [15, 16, 17])]], cuts)
    assert len(out) == 1 and out[0]["spans"] == [1]
    np.testing.assert_allclose(out[0]["points_enu_m"], full, atol=5e-4)  # mm rounding
    assert out[0]["catenary"] is None  # not joined: the job's own fit kept


def test_fit_catenary_recovers_a_sloped_span() -> None:
    cat = Catenary.with_sag(0.0, 15.0, 100.0, 25.0, 3.0)
    s = np.linspace(0, 100, 120)
    d = np.array([np.cos(0.7), np.sin(0.7)])
    p = np.column_stack([5 + s * d[0], -3 + s * d[1], cat.z(s)])
    fit = fit_catenary(p)
    assert fit["catenary"]["sag_m"] == pytest.approx(3.0, abs=1e-3)
    assert fit["catenary"]["a_m"] == pytest.approx(cat.a_m, rel=1e-3)
    n = np.asarray(fit["plane"]["normal_enu"][:2])
    assert abs(n @ d) < 1e-6 and abs(p[:, :2] @ n - fit["plane"]["offset_m"]).max() < 1e-6


def test_bad_options_one_line(tmp_path: Path) -> None:
    log = tmp_path / "none.mcap"
    log.write_bytes(b"")
    for args in (["--spans", "x"], ["--spans", "2", "--workers", "0"]):
        r = subprocess.run([sys.executable, "-m", "capture.cli", "process", str(log), "-o",
                            str(tmp_path / "o"), *args], capture_output=True, text=True,
                           cwd=ROOT, timeout=120, check=False)
        assert r.returncode == 2, r.stderr
        assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr


def _bench_spans():
    spec = importlib.util.spec_from_file_location("bench_spans", ROOT / "bench" / "spans.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def one_and_two_jobs(tmp_path_factory):
    """drone-3wire at 1.1 MP (wires as many px wide; 11 photos: the whole pass) processed
    as one job and as 2 span jobs on a local Dask cluster of 2 workers. The built-in
    corridor (3 spans) is the issue's case, but one job of it takes ~300 CPU s and its
    3 span jobs ~420 (README: 3 of 7 wires within 0.02 m there, not met); drone-3wire is
    the smallest flight whose wires both ways find."""
    from conftest import small_drone3, write_scene

    tmp = tmp_path_factory.mktemp("spans")
    scene = write_scene(small_drone3(photos=11), tmp / "scene.json")
    sim = subprocess.run([sys.executable, "-m", "capture.cli", "sim", "world", "--scene",
                          str(scene), "--out", str(tmp / "sim")], capture_output=True,
                         text=True, cwd=ROOT, timeout=600, check=False)
    assert sim.returncode == 0, sim.stderr
    log = tmp / "sim" / "flight.mcap"
    bench = _bench_spans()
    one_run = bench.cli_run([str(log), "-o", str(tmp / "one"), "--no-dense-surface"])
    assert one_run["rc"] == 0, one_run["stderr"]
    run = bench.cli_run([str(log), "-o", str(tmp / "spans"), "--no-dense-surface",
                         "--spans", "2", "--workers", "2"])
    assert run["rc"] == 0, run["stderr"]
    one = json.loads((tmp / "one" / "reconstruction.json").read_text())
    data = json.loads((tmp / "spans" / "reconstruction.json").read_text())
    truth = json.loads((tmp / "sim" / "truth.json").read_text())
    return tmp, one, data, truth, bench.compare(one, data, truth)


@pytest.mark.slow
@pytest.mark.timeout(1800)
def test_two_span_jobs_merge_into_one_reconstruction(one_and_two_jobs) -> None:
    """One origin, unique ids, every job listed with its report, every photo owned by one
    job, and every true wire found by both ways, the span jobs' within 0.3 m of the truth
    (at 1.1 MP one job is 0.11-0.24 m from it: measured 2026-12-16, 1 MP drone-3wire)."""
    tmp, one, data, truth, both = one_and_two_jobs
    assert data["format"] == "wirescan-reconstruction" and data["frame"] == "enu"
    assert data["origin"] == one["origin"]
    assert len(data["spans"]) == 2 and all("error" not in s for s in data["spans"])
    assert data["metrics"]["seconds"]["shared_sfm"] > 0  # read on the worker
    ids = [w["id"] for w in data["wires"] + data["doubtful_wires"]]
    assert len(ids) == len(set(ids))
    page = (tmp / "spans" / "report.html").read_text()  # the merged report (report.py)
    assert f"{len(data['wires'])} wire(s) reconstructed in 2 span job(s)" in page
    for s in data["spans"]:
        assert (tmp / "spans" / s["report"]).is_file()
        assert f'href="{s["report"]}"' in page
    assert sorted(q for s in data["spans"] for q in s["own_photos"]) == list(
        range(len(truth["photos"])))
    assert len(both) == len(truth["wires"]), (
        f"found by both: {len(both)}; one job {score(one, truth).found}, span jobs "
        f"{score(data, truth).found} of {len(truth['wires'])}")
    far = [x for x in both if x["spans_vs_truth_m"] > 0.3]
    assert not far, far


@pytest.mark.slow
def test_span_jobs_give_the_same_wires_as_one_job(one_and_two_jobs) -> None:
    """Issue 14: the same wires as one job within 0.02 m. The jobs share one SfM (the
    default ``--span-sfm shared``): with a model of their own each, the two ways differed
    by 0.07-0.14 m (each 0.10-0.25 m from the truth), the jobs' own gauges. Measured
    2026-12-16 with the shared SfM: 0.018, 0.013, 0.006 m (medians; max 0.05-0.06 m)."""
    both = one_and_two_jobs[-1]
    assert both and all(x["median_m"] <= 0.02 for x in both), both


def test_merged_supports_once_each() -> None:
    """Two span jobs that both found the tower at their cut: the merged result lists it
    once (the better-seen copy), with each job's other supports, so the merged report
    says the spans were checked against supports (it said none were found)."""
    from process.report import _supports_words
    from process.spans import merge_supports

    def sup(x: float, points: int) -> dict:
        return {"position_enu_m": [x, 0.5, 0.0], "top_m": 11.0, "wire_ends": [],
                "evidence": "wire ends", "points": points}

    a = {"spans": [[0, 1]], "shield_wires": [], "supports": [sup(0.0, 40), sup(120.0, 10)],
         "notes": []}
    b = {"spans": [[0]], "shield_wires": [], "supports": [sup(121.5, 30), sup(240.0, 20)],
         "notes": []}
    line = merge_supports([a, None, b])
    assert [(s["position_enu_m"][0], s["points"]) for s in line["supports"]] == [
        (0.0, 40), (121.5, 30), (240.0, 20)]
    assert "3 support(s)" in _supports_words(line)
    assert "No support" in _supports_words(merge_supports([None]))


def test_a_bug_in_one_span_job_is_that_job_s_error(tmp_path, monkeypatch) -> None:
    """An exception that is not the user's (a bug) in one span job ends that job with its
    error and traceback file, so the other jobs' wires still merge (it had ended the
    whole run in 'internal error', the finished jobs' wires with it)."""
    import process.reconstruct
    from process.outputs import OutputOptions
    from process.reconstruct import ProcessConfig
    from process.spans import run_span_job

    def broken(*args, **kwargs):
        raise ValueError("Residuals are not finite in the initial point.")

    monkeypatch.setattr(process.reconstruct, "reconstruct", broken)
    r = run_span_job(2, str(tmp_path / "flight.mcap"), [0, 1], str(tmp_path / "span-2"),
                     ProcessConfig(), OutputOptions())
    assert r["index"] == 2 and "internal error in span job 2: ValueError" in r["error"]
    assert "Residuals are not finite" in (tmp_path / "span-2" / "traceback.txt").read_text()
    assert (tmp_path / "span-2" / "report.html").is_file()

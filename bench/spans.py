"""A corridor as span jobs on Dask: speed-up with the workers, and the same wires as one job.

    python bench/spans.py [--log FLIGHT.mcap --truth truth.json | --scene corridor]
                          [--spans 3] [--workers 1,2,4] [--out DIR]

Runs ``wirescan process LOG`` once as one job and then ``--spans N --workers K`` for
each K, each as its own process (so the CPU seconds of the Dask workers, its
grandchildren, are counted once they end). Per run: wall and CPU seconds, the load
average, wires found against the simulator's truth (sim.score); then, for every wire
that both the one job and the span jobs found (the same true wire), the distance
between the two reconstructions (median over the span-job wire's points of the
distance to the one job's polyline). On a machine shared with other jobs read the
CPU seconds and the ratios; with 2 cores, 4 workers cannot beat 2.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from sim.score import score


def cli_run(args: list[str]) -> dict:
    """One ``wirescan process`` run: wall, CPU (all descendants), load average."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    load0, t0 = os.getloadavg()[0], time.monotonic()
    r = subprocess.run([sys.executable, "-m", "capture.cli", "process", *args],
                       capture_output=True, text=True, cwd=ROOT, check=False)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return {"rc": r.returncode, "wall_s": time.monotonic() - t0, "cpu_s": cpu,
            "load": (load0 + os.getloadavg()[0]) / 2, "stderr": r.stderr[-2000:]}


def polyline_gap_m(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance from each point of ``b`` to the polyline ``a`` (its segments)."""
    p0, p1 = a[:-1], a[1:]
    d = p1 - p0
    t = np.clip(np.einsum("nkd,kd->nk", b[:, None] - p0[None], d) / np.einsum(
        "kd,kd->k", d, d).clip(1e-12), 0, 1)
    foot = p0[None] + t[..., None] * d[None]
    return np.linalg.norm(b[:, None] - foot, axis=2).min(axis=1)


def compare(one: dict, spans: dict, truth: dict) -> list[dict]:
    """Wires both found (matched to one true wire each): their distance, over the
    stretch both saw."""
    s1, s2 = score(one, truth), score(spans, truth)
    by_true = {w.true_id: w.rec_id for w in s1.wires if w.rec_id is not None}
    # rec_id: the index in the wires list
    wires1 = [np.asarray(w["points_enu_m"]) for w in one["wires"]]
    wires2 = [np.asarray(w["points_enu_m"]) for w in spans["wires"]]
    out = []
    for w in s2.wires:
        if w.rec_id is None or w.true_id not in by_true:
            continue
        a, b = wires1[by_true[w.true_id]], wires2[w.rec_id]
        g = polyline_gap_m(a, b)
        # only where both saw the wire: b's points within the along-wire extent of a
        t = a[-1, :2] - a[0, :2]
        s_a, s_b = a[:, :2] @ t, b[:, :2] @ t
        both = (s_b >= s_a.min()) & (s_b <= s_a.max())
        g = g[both] if both.any() else g
        out.append({"truth": w.true_id, "one": by_true[w.true_id], "spans": w.rec_id,
                    "median_m": float(np.median(g)), "max_m": float(g.max()),
                    "one_vs_truth_m": next(x.median_m for x in s1.wires
                                           if x.true_id == w.true_id),
                    "spans_vs_truth_m": w.median_m})
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--log", type=Path, default=None)
    ap.add_argument("--truth", type=Path, default=None)
    ap.add_argument("--scene", default="corridor", help="rendered when --log is not given")
    ap.add_argument("--spans", default="3")
    ap.add_argument("--workers", default="1,2,4")
    ap.add_argument("--out", type=Path, default=Path("/tmp/wirescan-spans"))
    ap.add_argument("--no-one-job", action="store_true", help="reuse OUT/one")
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    if args.log is None:
        from sim.scene import load_scene
        from sim.world_flight import simulate_world_flight

        sim_dir = args.out / "sim"
        if not (sim_dir / "truth.json").exists():
            simulate_world_flight(load_scene(args.scene), sim_dir, progress=lambda s: None)
        args.log, args.truth = sim_dir / "flight.mcap", sim_dir / "truth.json"
    truth = json.loads(args.truth.read_text())
    print(f"{os.cpu_count()} CPUs; {args.log}", flush=True)
    common = ["--no-dense-surface"]  # the clearance's stereo is the same work either way
    rows = []
    if not args.no_one_job:
        r = cli_run([str(args.log), "-o", str(args.out / "one"), *common])
        (args.out / "one" / "run.json").write_text(json.dumps(r))
        print(f"one job: {r['wall_s']:.1f} s wall, {r['cpu_s']:.1f} CPU s, "
              f"load {r['load']:.1f}, rc {r['rc']}", flush=True)
    one_run = args.out / "one" / "run.json"
    if one_run.exists():  # this run's, or an earlier one's (--no-one-job)
        rows.append(("one job", json.loads(one_run.read_text())))
    one_path = args.out / "one" / "reconstruction.json"
    one = json.loads(one_path.read_text()) if one_path.exists() else None  # failed
    results = {}
    for k in [int(x) for x in args.workers.split(",") if x]:
        out = args.out / f"spans-w{k}"
        r = cli_run([str(args.log), "-o", str(out), "--spans", args.spans,
                     "--workers", str(k), *common])
        rows.append((f"--spans {args.spans} --workers {k}", r))
        print(f"{rows[-1][0]}: {r['wall_s']:.1f} s wall, {r['cpu_s']:.1f} CPU s, load "
              f"{r['load']:.1f}, rc {r['rc']}", flush=True)
        if r["rc"] == 0:
            results[k] = json.loads((out / "reconstruction.json").read_text())
        else:
            print(r["stderr"], flush=True)
    print(f"\n{'run':28s} {'wall_s':>7s} {'cpu_s':>7s} {'load':>5s} {'jobs':>4s} "
          f"{'photos per job':>18s} {'found':>7s} {'med_m':>6s} | seconds per span job")
    if one is None:
        print("\nthe one job ended without a reconstruction: no wire to compare with")
        return
    one_s = score(one, truth)
    for name, r in rows:
        data = one if name == "one job" else results.get(int(name.split()[-1]))
        if data is None:
            print(f"{name:28s} {r['wall_s']:7.1f} {r['cpu_s']:7.1f} {r['load']:5.1f} failed "
                  f"(rc {r['rc']}): {r['stderr'].strip().splitlines()[-1:]}")
            continue
        s = score(data, truth)
        med = [w.median_m for w in s.wires if w.rec_id is not None]
        spans = data.get("spans", [])
        print(f"{name:28s} {r['wall_s']:7.1f} {r['cpu_s']:7.1f} {r['load']:5.1f} "
              f"{max(1, len(spans)):4d} {','.join(str(len(x['photos'])) for x in spans) or '-':>18s} "
              f"{s.found:>3d}/{len(s.wires):<3d} "
              f"{np.median(med) if med else float('nan'):6.3f} | "
              + " ".join(f"{x['seconds']:.0f}" for x in spans))
    print(f"\nthe same wires, span jobs against one job (found by both; one job found "
          f"{one_s.found}/{len(one_s.wires)})")
    for k, data in results.items():
        c = compare(one, data, truth)
        meds = [x["median_m"] for x in c]
        print(f"--workers {k}: {len(c)} wire(s) found by both; median gap per wire "
              + ", ".join(f"{x['median_m']:.3f}" for x in c)
              + f" m (max point gap {max((x['max_m'] for x in c), default=float('nan')):.3f}"
              f" m); within 0.02 m: {sum(m <= 0.02 for m in meds)}/{len(c)}")
        for x in c:
            print(f"   true wire {x['truth']}: one job {x['one_vs_truth_m']:.3f} m from "
                  f"the truth, span jobs {x['spans_vs_truth_m']:.3f} m, apart "
                  f"{x['median_m']:.3f} m")


if __name__ == "__main__":
    main()

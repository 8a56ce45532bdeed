"""Reconstruction accuracy and speed on the built-in scenes, both solvers side by side.

    python bench/reconstruction.py [--scenes drone-3wire,handheld-6wire] [--paper-evals 20000]
                                   [--paper-seconds 600]

Per scene: simulate (``sim world``), process with the default solver, score
against the truth (wires found vs true, median and 95th-percentile 3D
distance, completeness, sag error, plane depth error, camera error vs prior
error), then run the paper's NEWUOA solver on the same problem and compare
(evaluations, seconds, final eps_W and eps_P). NEWUOA runs to convergence
(relative tolerance 1e-7 on its objective) or to the stated cap of evaluations or
seconds, and says which: the ratio of seconds is read at its eps at that point.
Prints tables.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from process.outputs import reconstruction_json
from process.paper_solver import PaperConfig, solve_paper
from process.problem import eps_p, eps_w
from process.reconstruct import ProcessError, reconstruct
from process.wire_fit import fit_wire
from sim.scene import load_scene
from sim.score import score
from sim.world_flight import simulate_world_flight

SCENES = "drone-3wire,drone-noisy,handheld-6wire,corridor,handheld-degraded"


def _f(v, fmt="{:.3f}"):
    return "-" if v is None or (isinstance(v, float) and np.isnan(v)) else fmt.format(v)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenes", default=SCENES)
    ap.add_argument("--paper-evals", type=int, default=PaperConfig().max_evaluations)
    ap.add_argument("--paper-seconds", type=float, default=PaperConfig().max_seconds)
    ap.add_argument("--cache", type=Path, default=None,
                    help="keep the simulated logs in CACHE/SCENE (a second run measures "
                    "the processing only; render 0 then)")
    args = ap.parse_args()
    acc, speed, solvers = [], [], []
    for name in args.scenes.split(","):
        with tempfile.TemporaryDirectory() as tmp:
            t = time.monotonic()
            sim_dir = args.cache / name if args.cache else Path(tmp)
            if (sim_dir / "truth.json").exists():
                log, truth_path = sim_dir / "flight.mcap", sim_dir / "truth.json"
            else:
                log, truth_path = simulate_world_flight(load_scene(name), sim_dir,
                                                        progress=lambda s: None)
            t_sim = time.monotonic() - t
            try:
                rec = reconstruct(log, Path(tmp) / "work", progress=lambda s: None)
            except ProcessError as exc:
                acc.append(f"{name:18s} failed: {exc}")
                continue
            except Exception as exc:  # noqa: BLE001 -- a bug: say which scene, go on with the others
                acc.append(f"{name:18s} crashed: {type(exc).__name__}: {exc}")
                continue
            data = reconstruction_json(rec)
            s = score(data, json.loads(truth_path.read_text()))
            matched = [w for w in s.wires if w.rec_id is not None]
            med = lambda xs: float(np.median(xs)) if xs else None
            acc.append(
                f"{name:18s} {s.found}/{len(s.wires):<3d} {s.extra_wires:5d} "
                f"{_f(med([w.median_m for w in matched]))} "
                f"{_f(med([w.median_rel_m for w in matched if w.median_rel_m is not None]))} "
                f"{_f(med([w.p95_m for w in matched]))} "
                f"{_f(med([w.completeness for w in matched]), '{:.2f}')} "
                f"{_f(med([w.sag_err_m for w in matched if w.sag_err_m is not None]))} "
                f"{_f(med([100 * w.depth_err_rel for w in matched]), '{:.2f}%')} "
                f"{_f(s.camera_err_m)} {_f(s.prior_err_m)} {_f(s.camera_rot_deg)} "
                f"{_f(s.prior_rot_deg)}")
            print(acc[-1], flush=True)
            sec = rec.metrics["seconds"]
            speed.append(f"{name:18s} {t_sim:7.1f} {sec['segmentation']:7.1f} {sec['sfm']:7.1f} "
                         f"{sec['association']:7.1f} {sec['optimization']:7.1f} "
                         f"{sec['total']:7.1f}")
            p = rec.problem
            sol = solve_paper(p, PaperConfig(max_evaluations=args.paper_evals,
                                             max_seconds=args.paper_seconds))
            code = sol.message.split()[-1]
            stop = {"3": "converged", "4": "converged", "5": "eval cap",
                    "6": "time cap"}.get(code, sol.message)
            fw, fp = rec.metrics["eps_W_final"], rec.metrics["eps_P_final_px"]
            pw, pp = eps_w(p, sol.state), eps_p(p, sol.state)
            # the wires each solution places, against the truth (eps_W is not accuracy)
            paper_rec = replace(rec, solution=sol, wires=[
                fit_wire(p, sol.state, i) for i in range(len(p.tracks))])
            ps = score(reconstruction_json(paper_rec), json.loads(truth_path.read_text()))
            pm = med([w.median_m for w in ps.wires if w.rec_id is not None])
            solvers.append(
                f"{name:18s} {rec.metrics['eps_W_initial']:9.2f} {rec.metrics['evaluations']:6d} "
                f"{rec.solution.seconds:7.1f} {fw:9.2f} {fp:6.2f} "
                f"{_f(med([w.median_m for w in matched]))} | {sol.evaluations:6d} "
                f"{sol.seconds:7.1f} {pw:9.2f} {pp:6.2f} {_f(pm)} {stop:9s} | "
                f"{pw / max(fw, 1e-9):6.2f} {sol.seconds / max(rec.solution.seconds, 1e-9):7.1f} "
                f"{'yes' if fw <= pw and fp <= pp + 1e-3 else 'no':>5s}")
    print("\nAccuracy against truth (medians over the matched wires)")
    print(f"{'scene':18s} found extra med_m rel_m   p95_m  compl sag_m  depth  cam_m  "
          f"prior_m cam_deg prior_deg")
    print("\n".join(acc))
    print("\nSeconds per stage")
    print(f"{'scene':18s} {'render':>7s} {'segment':>7s} {'sfm':>7s} {'assoc':>7s} "
          f"{'optim':>7s} {'total':>7s}")
    print("\n".join(speed))
    print("\nSolvers on the same problem: default (fast) | paper (NEWUOA, and why it "
          "stopped) | paper/fast eps_W, paper/fast seconds, fast at equal or lower eps_W "
          "and eps_P")
    print(f"{'scene':18s} {'eps_W_0':>9s} {'evals':>6s} {'s':>7s} {'eps_W':>9s} {'eps_P':>6s} "
          f"{'med_m':>5s} | {'evals':>6s} {'s':>7s} {'eps_W':>9s} {'eps_P':>6s} {'med_m':>5s} "
          f"{'stop':9s} | {'eps_W':>6s} {'s':>7s} {'<=eps':>5s}")
    print("\n".join(solvers))


if __name__ == "__main__":
    main()

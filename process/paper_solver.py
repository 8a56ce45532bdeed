"""The paper's minimisation, as Section IV states it (``solver = "paper"``).

Unknowns: 6 extrinsics per camera (increments from the SfM poses), and the
planes: ``a, b`` shared by the parallel planes and one ``d`` per plane
(``a x + b y + d = 0``), vertical by construction. Objective (2):
``eps_W(C, theta) + lambda |eps_S - eps_P(C)|`` with ``eps_S`` the initial
point reprojection error and every SfM point re-triangulated at every
evaluation; minimised without derivatives by NEWUOA (nlopt ``LN_NEWUOA``).
Kept literal so that it can be compared; the default solver is
:mod:`process.fast_solver`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from .catenary import Catenary
from .fast_solver import Solution, initial_catenary
from .problem import Problem, apply_increments, eps_p, eps_w
from .progress import ProgressFn, Tracker


@dataclass(frozen=True)
class PaperConfig:
    lam: float = 10.0
    max_evaluations: int = 20000
    max_seconds: float = 600.0
    rel_tol: float = 1e-7
    step_rad: float = 0.002  # initial trust-region step of the rotations
    step_m: float = 0.05  # of the camera centres and plane offsets (scaled by depth)


def solve_paper(p: Problem, cfg: PaperConfig = PaperConfig(),
                progress: ProgressFn = lambda s: None) -> Solution:
    import nlopt

    start = time.monotonic()
    C = p.n_cams
    n_par = 6 * C + 2 + p.n_planes
    n0 = np.array([np.cos(p.phi0), np.sin(p.phi0)])
    state0 = apply_increments(p, np.zeros((C, 3)), np.zeros((C, 3)), p.phi0, p.offsets0)
    eps_s = eps_p(p, state0)
    evals = 0
    tracker = Tracker(progress, "optimisation (NEWUOA)", cfg.max_evaluations, "evaluations")
    best = [np.inf]

    def unpack(x: np.ndarray):
        inc = x[:6 * C].reshape(C, 6)
        a, b = x[6 * C], x[6 * C + 1]
        norm = max(np.hypot(a, b), 1e-12)
        d = x[6 * C + 2:]
        # a x + b y + d = 0  <=>  n . p = -d / |(a, b)|
        return apply_increments(p, inc[:, :3], inc[:, 3:], float(np.arctan2(b, a)), -d / norm)

    def objective(x: np.ndarray, grad: np.ndarray) -> float:
        nonlocal evals
        evals += 1
        state = unpack(x)
        value = eps_w(p, state) + cfg.lam * abs(eps_s - eps_p(p, state))
        best[0] = min(best[0], value)
        tracker.advance(1, note=f"objective {best[0]:.3f}")
        return value

    x0 = np.concatenate([np.zeros(6 * C), n0, -np.asarray(p.offsets0, float)])
    depth = float(np.mean(np.abs(np.asarray(p.offsets0)[:, None] - state0.c @ state0.normal))) or 10.0
    step = np.concatenate([np.tile([cfg.step_rad] * 3 + [cfg.step_m] * 3, C),
                           [0.01, 0.01], np.full(p.n_planes, cfg.step_m * max(depth / 10, 1))])
    opt = nlopt.opt(nlopt.LN_NEWUOA, n_par)
    opt.set_min_objective(objective)
    opt.set_initial_step(step)
    opt.set_maxeval(cfg.max_evaluations)
    opt.set_maxtime(cfg.max_seconds)
    opt.set_ftol_rel(cfg.rel_tol)
    try:
        x = opt.optimize(x0)
        message = f"nlopt result {opt.last_optimize_result()}"
    except nlopt.RoundoffLimited:
        x, message = opt.last_optimum_x() if hasattr(opt, "last_optimum_x") else x0, \
            "nlopt: roundoff limited"
    tracker.finish(note=message)
    state = unpack(np.asarray(x))
    cats: list[Catenary] = [initial_catenary(p, state, i) for i in range(len(p.tracks))]
    return Solution(state, cats, evals, time.monotonic() - start, "LN_NEWUOA", cfg.lam, message)

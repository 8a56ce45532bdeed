"""The span jobs of a corridor pool their planes' azimuths where they agree.

Each span job solves one azimuth for all its wires (the paper's IV-E) from its own 3-9
wires; on the straight corridor-30 the three jobs got 9.85-10.10 deg where the one job
got 9.99 (truth 10.0), and the wires differed from the one job's by a linear ramp across
the plane, up to 0.14 m at a span's end (notes/s10_span_azimuth.md). Where neighbouring
jobs agree within their sigmas (process/plane_uncertainty.py) the line runs straight
through the support between them and one azimuth serves both: their inverse-variance
mean, with which each job's planes are solved again. Where they do not agree (a line
that turns at a support, or a job whose wires say something else) each keeps its own,
and the result says so.

The test: jobs ``i`` and ``j`` agree when ``|phi_i - phi_j| <= t * sqrt(s_i^2 + s_j^2)``,
``t`` Student's two-sided 99 % quantile at ``min(n_i, n_j) - 1`` degrees of freedom (the
sigmas are jackknives over ``n`` wires: an estimate of a sigma from 3-9 values is itself
uncertain, by its ``n - 1`` degrees of freedom); a job joins a run of agreeing neighbours
only when it agrees with the run's pooled azimuth as well, so that a line turning slowly
does not chain. A job without a jackknife (fewer than 3 wires) or without a result keeps
its own and breaks the run.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.stats import t as student_t

CONFIDENCE = 0.99  # two-sided: a straight line's pair of jobs is split 1 % of the time


@dataclass(frozen=True)
class JobAzimuth:
    """One span job's plane azimuth (rad), its 1-sigma (rad) and the wires it came from;
    ``sigma_rad`` None where it has no jackknife (too few wires)."""

    phi_rad: float
    sigma_rad: float | None
    wires: int


def _diff(a: float, b: float) -> float:
    """a - b as an angle in (-pi, pi]."""
    return float(np.angle(np.exp(1j * (a - b))))


def _tolerance(a: JobAzimuth, sigma_b: float, wires_b: int) -> float:
    dof = max(min(a.wires, wires_b) - 1, 1)
    return float(student_t.ppf(0.5 + CONFIDENCE / 2, dof)) * float(np.hypot(a.sigma_rad,
                                                                          sigma_b))


def _pooled(jobs: list[JobAzimuth]) -> tuple[float, float]:
    """The inverse-variance mean azimuth and its sigma."""
    w = np.array([1.0 / j.sigma_rad ** 2 for j in jobs])
    d = np.array([_diff(j.phi_rad, jobs[0].phi_rad) for j in jobs])
    return (float(np.angle(np.exp(1j * (jobs[0].phi_rad + w @ d / w.sum())))),
            float(np.sqrt(1.0 / w.sum())))


def pool(jobs: list[JobAzimuth | None]) -> tuple[list[float | None], list[str]]:
    """Per job (in order along the path) the pooled azimuth to solve its planes with, or
    None to keep its own; and the warnings (where neighbours disagreed)."""
    runs: list[list[int]] = []
    warnings: list[str] = []
    for k, job in enumerate(jobs):
        if job is None or job.sigma_rad is None or not job.sigma_rad > 0:
            runs.append([])  # breaks the run
            continue
        run = runs[-1] if runs else []
        prev = jobs[run[-1]] if run else None
        if prev is not None:
            members = [jobs[i] for i in run]
            phi_g, s_g = _pooled(members)
            wires_g = sum(m.wires for m in members)
            ok_next = abs(_diff(job.phi_rad, prev.phi_rad)) <= _tolerance(job, prev.sigma_rad,
                                                                          prev.wires)
            ok_run = abs(_diff(job.phi_rad, phi_g)) <= _tolerance(job, s_g, wires_g)
            if ok_next and ok_run:
                run.append(k)
                continue
            warnings.append(
                f"span jobs {run[-1]} and {k}: plane azimuths "
                f"{np.degrees(prev.phi_rad):.3f} +- {np.degrees(prev.sigma_rad):.3f} and "
                f"{np.degrees(job.phi_rad):.3f} +- {np.degrees(job.sigma_rad):.3f} deg "
                "disagree (the line may turn at a support between them): each keeps its own")
        runs.append([k])
    out: list[float | None] = [None] * len(jobs)
    for run in runs:
        if len(run) >= 2:
            phi, _ = _pooled([jobs[i] for i in run])
            for i in run:
                out[i] = phi
    return out, warnings

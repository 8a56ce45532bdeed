"""Is a reconstructed wire physically possible, and how sure is its catenary?

Every wire gets the covariance of its catenary ``(s0, z0, a)`` from the
Jacobian of the fit at the solution, ``cov = sigma^2 (J^T J)^-1`` with
``sigma^2`` the residual variance of its points (the wire's output points,
taken as independent samples; they are medians of 0.5 m bins, so this is the
fit's own spread and not the placement of the wire's plane), and the standard
deviations of sag, vertex and lowest point propagated from it.

A wire is *implausible* (kept apart in every output and said in words) when:

- its catenary parameter exceeds what any metal wire can hang at: ``a`` is
  horizontal tension over weight per metre, and a wire of strength ``S``
  (Pa) and density ``rho`` breaks under its own weight beyond
  ``a = S / (rho g)``: high-strength steel, 1.8 GPa / (7850 kg/m^3 * 9.81)
  = 23 km; aluminium-steel conductors 8-12 km. Beyond ``MAX_CATENARY_A_M`` a
  fit is not a wire but a straight line read as a catenary;
- the catenary's lowest point lies outside the stretch the photos saw by more
  than that stretch's own length (a vertex so far out is extrapolated, not
  measured);
- its sag is under twice its own standard deviation (not measured);
- no catenary fits it at all.

A wire is also implausible when its span is inconsistent with the supports
found from the wires and the points (``supports.py``: its stretch runs on past
a support, or its catenary reaches a support above the support's top or under
the ground); ``supports_checked`` says whether any support was found to check
it with (where the photos do not reach the towers, none is).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .catenary import Catenary
from .wire_fit import WireResult

MAX_CATENARY_A_M = 23_000.0  # the breaking length of high-strength steel (see above)
SAG_SIGMAS = 2.0  # a sag under this many of its standard deviations is not measured


@dataclass
class CatenaryUncertainty:
    """1-sigma of the catenary's parameters and what follows from them (metres)."""

    cov: np.ndarray | None  # (3, 3) over (s0_m, z0_m, a_m); None when not determined
    sigma_point_m: float  # spread of the points about the curve
    s0_m: float
    z0_m: float
    a_m: float
    sag_m: float
    lowest_m: float

    def to_json(self) -> dict:
        def r(v: float) -> float | None:
            return round(float(v), 4) if np.isfinite(v) else None

        return {"s0_sigma_m": r(self.s0_m), "z0_sigma_m": r(self.z0_m),
                "a_sigma_m": r(self.a_m), "sag_sigma_m": r(self.sag_m),
                "lowest_point_sigma_m": r(self.lowest_m),
                "point_sigma_m": r(self.sigma_point_m),
                "covariance_s0_z0_a": None if self.cov is None
                else np.round(self.cov, 8).tolist(),
                "method": "Jacobian of the catenary fit at its solution, residual variance "
                          "of the wire's points (independent samples)"}


@dataclass
class Plausibility:
    ok: bool
    reasons: list[str] = field(default_factory=list)
    uncertainty: CatenaryUncertainty | None = None
    supports_checked: bool = False  # whether supports were found to check the span with

    def to_json(self) -> dict:
        return {"ok": self.ok, "reasons": self.reasons,
                "supports_checked": self.supports_checked}


def _lowest(cat: Catenary, s1: float, s2: float) -> float:
    s = min(max(cat.s0_m, s1), s2)
    return float(cat.z(s))


def catenary_uncertainty(wire: WireResult) -> CatenaryUncertainty | None:
    cat = wire.catenary
    if cat is None or len(wire.points_enu) < 4:
        return None
    s = wire.points_enu @ wire.along
    z = wire.points_enu[:, 2]
    s1, s2 = wire.s_range
    p = np.array([cat.s0_m, cat.z0_m, cat.a_m])

    def zfun(q: np.ndarray, s: np.ndarray) -> np.ndarray:
        return Catenary(q[2], q[0], q[1]).z(s)

    u = np.clip((s - cat.s0_m) / cat.a_m, -50, 50)
    J = np.column_stack([-np.sinh(u), np.ones_like(s), np.cosh(u) - 1 - u * np.sinh(u)])
    r = z - zfun(p, s)
    dof = max(len(s) - 3, 1)
    sigma = float(np.sqrt(np.sum(r ** 2) / dof))
    # a residual of exactly 0 would claim a perfect wire: one millimetre at least (the
    # output points are rounded to that in reconstruction.json)
    sigma = max(sigma, 1e-3)
    scale = np.maximum(np.linalg.norm(J, axis=0), 1e-300)
    Jn = J / scale
    sv = np.linalg.svd(Jn, compute_uv=False)
    if sv[-1] < 1e-9 * sv[0]:  # a parameter the points do not determine
        cov = None
        inf = float("inf")
        return CatenaryUncertainty(None, sigma, inf, inf, inf, inf, inf)
    cov = sigma ** 2 * np.linalg.inv(Jn.T @ Jn) / np.outer(scale, scale)

    def grad(f) -> np.ndarray:
        g = np.zeros(3)
        for k in range(3):
            h = 1e-6 * max(abs(p[k]), 1.0)
            dp = np.zeros(3)
            dp[k] = h
            g[k] = (f(p + dp) - f(p - dp)) / (2 * h)
        return g

    def sd(f) -> float:
        g = grad(f)
        return float(np.sqrt(max(g @ cov @ g, 0.0)))

    sag_sd = sd(lambda q: Catenary(q[2], q[0], q[1]).sag_m(s1, s2))
    low_sd = sd(lambda q: _lowest(Catenary(q[2], q[0], q[1]), s1, s2))
    sds = np.sqrt(np.clip(np.diag(cov), 0, None))
    return CatenaryUncertainty(cov, sigma, float(sds[0]), float(sds[1]), float(sds[2]),
                               sag_sd, low_sd)


def check_wire(wire: WireResult) -> Plausibility:
    cat = wire.catenary
    if cat is None:
        return Plausibility(False, ["no catenary fits its points"])
    unc = catenary_uncertainty(wire)
    reasons = []
    s1, s2 = wire.s_range
    seen = s2 - s1
    if cat.a_m > MAX_CATENARY_A_M:
        reasons.append(f"its catenary parameter a = {cat.a_m:,.0f} m is beyond what any "
                       f"metal wire can hang at (steel breaks under its own weight beyond "
                       f"about {MAX_CATENARY_A_M / 1000:.0f} km): a straight line read as a "
                       f"catenary")
    # Photos of the stretch next to a tower see a wire whose lowest point lies far
    # beyond them: that is normal (random-24: two good wires, 0.09 and 0.21 m from the
    # truth, had their lowest points 115-185 m past a stretch of ~60 m and were set apart
    # by a distance rule). Implausible is a lowest point that the points do not place:
    # beyond the seen stretch by more than its length and by less than 3 of its own
    # sigmas (its place then is a guess; the degraded scene's straight wire: 1 km out).
    outside = max(s1 - cat.s0_m, cat.s0_m - s2, 0.0)
    s0_sd = float("inf") if unc is None else unc.s0_m
    if outside > max(seen, 1.0) and not outside > 3.0 * s0_sd:
        reasons.append(f"the lowest point of its catenary lies {outside:,.0f} m outside the "
                       f"{seen:.0f} m where the photos saw the wire, placed to no better "
                       f"than {s0_sd:,.0f} m (extrapolated, not measured)")
    sag = float(wire.sag_m)
    if unc is None or not np.isfinite(unc.sag_m):
        reasons.append(f"its sag ({sag:.2f} m) is not determined by its points")
    elif sag < SAG_SIGMAS * unc.sag_m:
        reasons.append(f"its sag {sag:.3f} m is under {SAG_SIGMAS:g} times its own "
                       f"uncertainty ({unc.sag_m:.3f} m): not measured")
    return Plausibility(not reasons, reasons, unc)

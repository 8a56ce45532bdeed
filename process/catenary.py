"""The catenary of a hanging wire, in the wire's vertical plane.

``z(s) = z0 + a * (cosh((s - s0) / a) - 1)`` with ``s`` the horizontal
coordinate along the plane, ``a`` the catenary parameter (horizontal tension
over weight per metre, metres), ``(s0, z0)`` the lowest point (vertex) — the
form of ``shared/contracts/reconstruction.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Catenary:
    a_m: float
    s0_m: float
    z0_m: float

    def z(self, s: np.ndarray | float) -> np.ndarray:
        with np.errstate(over="ignore"):  # far from the vertex: inf, which callers test
            return self.z0_m + self.a_m * (np.cosh((np.asarray(s) - self.s0_m) / self.a_m)
                                           - 1.0)

    def sag_m(self, s1: float, s2: float) -> float:
        """Vertical distance from the chord between s1 and s2 to the curve at mid-span."""
        mid = 0.5 * (s1 + s2)
        chord = 0.5 * (float(self.z(s1)) + float(self.z(s2)))
        return chord - float(self.z(mid))

    @staticmethod
    def through(s1: float, z1: float, s2: float, z2: float, a_m: float) -> Catenary:
        """The catenary of parameter ``a_m`` through both attachment points."""
        h = s2 - s1
        dz = z2 - z1
        shift = a_m * math.asinh(dz / (2 * a_m * math.sinh(h / (2 * a_m))))
        s0 = 0.5 * (s1 + s2) - shift
        z0 = z1 - a_m * (math.cosh((s1 - s0) / a_m) - 1.0)
        return Catenary(a_m, s0, z0)

    @staticmethod
    def with_sag(s1: float, z1: float, s2: float, z2: float, sag_m: float) -> Catenary:
        """The catenary through both attachments whose mid-span sag is ``sag_m``."""
        if sag_m <= 0:
            raise ValueError("sag must be positive")
        lo, hi = 1e-3 * abs(s2 - s1), 1e7  # sag falls as a grows
        for _ in range(200):
            mid = math.sqrt(lo * hi)
            if Catenary.through(s1, z1, s2, z2, mid).sag_m(s1, s2) > sag_m:
                lo = mid
            else:
                hi = mid
        return Catenary.through(s1, z1, s2, z2, math.sqrt(lo * hi))

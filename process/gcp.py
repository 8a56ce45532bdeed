"""Ground control points: the reconstruction brought onto surveyed points.

``--gcp FILE`` takes OpenDroneMap's ``gcp_list.txt``: a first line naming the
projection (``EPSG:4326``, ``EPSG:32633``, ``+proj=utm +zone=16 ...``, or
ODM's ``WGS84 UTM 16N``), then one observation per line::

    geo_x geo_y geo_z px py image_name [gcp_name] [check]

Lines with the same name (or, unnamed, the same coordinates) are one point
seen in several photos. A point is a **check point** -- measured, not used
for the fit, its error reported -- when its name starts with ``chk`` or
``check`` (any case), or when the column after its name reads ``check``.
``image_name`` is the photo's file name as imported (``DJI_0002.JPG``), or
``000012.jpg`` for photo seq 12 of any flight log.

Coordinates go through pyproj into WGS84 and then the log's ``enu``. The z of
a horizontal CRS (EPSG:4326, a UTM zone) is taken in the log's height system
(above mean sea level, as the flight log's altitudes).

Each point is triangulated from its observations with the solved cameras
(rays from undistorted pixels, then Gauss-Newton on the reprojection
error); a similarity (scale, rotation, translation; Umeyama) maps the
control points' triangulated positions onto their surveyed ones and is
applied to the whole reconstruction. The residual of every control point
and the error of every check point are reported in metres.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from capture.errors import WirescanError
from capture.flightlog import CaptureRecord, Origin
from capture.geo import EnuFrame

from .camera_model import CameraModel, Pose
from .sfm import image_name

_ODM_UTM = re.compile(r"^\s*WGS84\s+UTM\s+(\d{1,2})\s*([NS])\s*$", re.IGNORECASE)
MIN_CONTROL_POINTS = 3  # a similarity has 7 degrees of freedom: 3 points fix it


class GcpError(WirescanError):
    """The GCP file cannot be read or used (one sentence says why)."""


@dataclass
class GroundPoint:
    name: str
    enu_m: np.ndarray  # surveyed, in the log's enu
    check: bool
    observations: list[tuple[str, float, float]] = field(default_factory=list)


@dataclass(frozen=True)
class Similarity:
    """``p' = s R p + t``."""

    s: float
    R: np.ndarray
    t: np.ndarray

    def point(self, p: np.ndarray) -> np.ndarray:
        return self.s * (np.asarray(p, float) @ self.R.T) + self.t

    def pose(self, pose: Pose) -> Pose:
        return Pose(self.R @ pose.R_enu_camera, self.point(pose.position_enu_m))

    def record(self, rec: CaptureRecord) -> CaptureRecord:
        """A pose prior's position moved with the model: the GNSS bias is what the GCPs
        correct. Its attitude (and gravity) came from the IMU and stays as it was."""
        return replace(rec, position_enu_m=tuple(float(v) for v in self.point(
            rec.position_enu_m)))


def _crs(text: str):
    from pyproj import CRS
    from pyproj.exceptions import CRSError

    m = _ODM_UTM.match(text)
    if m:
        zone, hemi = int(m.group(1)), m.group(2).upper()
        text = f"EPSG:{32600 + zone if hemi == 'N' else 32700 + zone}"
    try:
        return CRS.from_user_input(text.strip())
    except CRSError as exc:
        raise GcpError(f"the projection line {text!r} is not a CRS pyproj knows ({exc})") \
            from None


def read_gcp_file(path: str | Path, origin: Origin) -> list[GroundPoint]:
    """The points of an ODM ``gcp_list.txt`` in the ``enu`` of ``origin``."""
    from pyproj import Transformer

    path = Path(path)
    try:
        lines = path.read_text().splitlines()
    except FileNotFoundError:
        raise GcpError(f"{path}: no such GCP file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise GcpError(f"{path}: cannot read it ({exc})") from None
    rows = [ln.split("#", 1)[0].strip() for ln in lines]
    rows = [r for r in rows if r]
    if len(rows) < 2:
        raise GcpError(f"{path}: a GCP file is a projection line and at least one point")
    crs = _crs(rows[0])
    to_wgs84 = Transformer.from_crs(crs, "EPSG:4326", always_xy=True)
    frame = EnuFrame(origin.lat_deg, origin.lon_deg, origin.alt_m)
    points: dict[str, GroundPoint] = {}
    for n, row in enumerate(rows[1:], start=2):
        cols = row.split()
        try:
            x, y, z, px, py = (float(v) for v in cols[:5])
            image = cols[5]
        except (ValueError, IndexError):
            raise GcpError(f"{path}: line {n}: expected 'geo_x geo_y geo_z px py image_name "
                           f"[gcp_name]', got {row!r}") from None
        name = cols[6] if len(cols) > 6 else f"{x:.3f},{y:.3f},{z:.3f}"
        check = name.lower().startswith(("chk", "check")) or \
            (len(cols) > 7 and cols[7].lower() == "check")
        p = points.get(name)
        if p is None:
            lon, lat = to_wgs84.transform(x, y)
            if not (np.isfinite(lat) and np.isfinite(lon)):
                raise GcpError(f"{path}: line {n}: ({x}, {y}) is outside {rows[0]!r}")
            p = points[name] = GroundPoint(name, frame.to_enu(lat, lon, z), check)
        p.check = p.check or check
        p.observations.append((image, px, py))
    return list(points.values())


def triangulate(obs: list[tuple[Pose, np.ndarray]], camera: CameraModel) -> np.ndarray | None:
    """The point nearest to every observation's ray, refined on the reprojection error."""
    if len(obs) < 2:
        return None
    rays = []
    for pose, uv in obs:
        xy = camera.undistort_pixels(np.asarray(uv, float).reshape(1, 2))[0]
        d = pose.R_enu_camera @ np.array([xy[0], xy[1], 1.0])
        rays.append((pose.position_enu_m, d / np.linalg.norm(d)))
    A = sum(np.eye(3) - np.outer(d, d) for _, d in rays)
    b = sum((np.eye(3) - np.outer(d, d)) @ c for c, d in rays)
    if np.linalg.cond(A) > 1e8:  # the rays are parallel: no depth
        return None
    X = np.linalg.solve(A, b)
    for _ in range(10):  # Gauss-Newton on the pixels (numeric Jacobian: 3 unknowns)
        r, J = _residuals(X, obs, camera)
        if r is None:
            break
        step = np.linalg.lstsq(J, -r, rcond=None)[0]
        X = X + step
        if np.linalg.norm(step) < 1e-7:
            break
    return X


def _residuals(X, obs, camera) -> tuple[np.ndarray | None, np.ndarray | None]:
    def res(P):
        out = []
        for pose, uv in obs:
            p, front = camera.project(pose, P.reshape(1, 3))
            if not front[0]:
                return None
            out.append(p[0] - uv)
        return np.concatenate(out)

    r = res(X)
    if r is None:
        return None, None
    J = np.empty((len(r), 3))
    for k in range(3):
        h = np.zeros(3)
        h[k] = 1e-5 * max(1.0, float(np.abs(X).max()))
        rk = res(X + h)
        if rk is None:
            return None, None
        J[:, k] = (rk - r) / h[k]
    return r, J


def umeyama(a: np.ndarray, b: np.ndarray) -> Similarity:
    """The least-squares similarity with ``b ~ s R a + t`` (Umeyama 1991)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    ca, cb = a.mean(axis=0), b.mean(axis=0)
    A, B = a - ca, b - cb
    U, S, Vt = np.linalg.svd(B.T @ A / len(a))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    R = U @ D @ Vt
    var_a = float(np.sum(A * A) / len(a))
    s = float(np.trace(np.diag(S) @ D) / var_a)
    return Similarity(s, R, cb - s * (R @ ca))


@dataclass
class GcpResult:
    transform: Similarity
    rows: list[dict]  # per point: name, check, photos, error_m (3D), error_enu_m
    warnings: list[str]

    def summary(self) -> dict:
        ctrl = [r["error_m"] for r in self.rows if not r["check"] and r["error_m"] is not None]
        chk = [r["error_m"] for r in self.rows if r["check"] and r["error_m"] is not None]
        rms = (lambda v: float(np.sqrt(np.mean(np.square(v)))) if v else None)
        return {"control_points": len(ctrl), "check_points": len(chk),
                "control_rms_m": rms(ctrl), "check_rms_m": rms(chk),
                "check_max_m": max(chk) if chk else None,
                "transform": {"scale": self.transform.s,
                              "rotation_deg": float(np.degrees(np.arccos(np.clip(
                                  (np.trace(self.transform.R) - 1) / 2, -1, 1)))),
                              "translation_m": [float(v) for v in self.transform.t]},
                "points": self.rows}

    def lines(self) -> list[str]:
        out = []
        for r in self.rows:
            kind = "check" if r["check"] else "control"
            err = "not triangulated" if r["error_m"] is None else \
                f"{r['error_m']:.3f} m (e/n/u {', '.join(f'{v:+.3f}' for v in r['error_enu_m'])})"
            out.append(f"GCP {r['name']} ({kind}, {r['photos']} photos): {err}")
        return out


def _name_to_seq(records: dict[int, CaptureRecord], seqs) -> dict[str, int]:
    names = {image_name(s).lower(): s for s in seqs}
    for s, rec in records.items():
        f = rec.extra.get("file")
        if f:
            names[str(f).lower()] = s
    return names


def measure(points: list[GroundPoint], poses: dict[int, Pose], camera: CameraModel,
            names: dict[str, int]) -> dict[str, np.ndarray | None]:
    """Each point triangulated with ``poses`` (None where fewer than two photos see it)."""
    out = {}
    for p in points:
        obs = [(poses[names[img.lower()]], np.array([px, py]))
               for img, px, py in p.observations if names.get(img.lower()) in poses]
        out[p.name] = triangulate(obs, camera)
    return out


def errors(points: list[GroundPoint], measured: dict, poses, names) -> list[dict]:
    rows = []
    for p in points:
        X = measured.get(p.name)
        seen = sum(1 for img, *_ in p.observations if names.get(img.lower()) in poses)
        rows.append({"name": p.name, "check": p.check, "photos": seen,
                     "error_m": None if X is None else float(np.linalg.norm(X - p.enu_m)),
                     "error_enu_m": None if X is None else [round(float(v), 4)
                                                           for v in X - p.enu_m]})
    return rows


def align_to_gcps(points: list[GroundPoint], poses: dict[int, Pose], camera: CameraModel,
                  records: dict[int, CaptureRecord]) -> GcpResult:
    """The similarity that puts the control points where they were surveyed."""
    names = _name_to_seq(records, poses)
    warnings = []
    unknown = sorted({img for p in points for img, *_ in p.observations
                      if img.lower() not in names})
    if unknown:
        warnings.append(f"GCP file names photos this flight does not have: "
                        f"{', '.join(unknown[:5])}{' ...' if len(unknown) > 5 else ''}")
    measured = measure(points, poses, camera, names)
    ctrl = [p for p in points if not p.check and measured[p.name] is not None]
    for p in points:
        if measured[p.name] is None:
            warnings.append(f"GCP {p.name}: seen in fewer than two photos with a camera; "
                            f"not used")
    if len(ctrl) < MIN_CONTROL_POINTS:
        raise GcpError(f"{len(ctrl)} control point(s) could be triangulated; bringing the "
                       f"reconstruction onto GCPs needs {MIN_CONTROL_POINTS} (each in two "
                       f"photos or more)")
    sim = umeyama(np.array([measured[p.name] for p in ctrl]), np.array([p.enu_m for p in ctrl]))
    moved = {s: sim.pose(p) for s, p in poses.items()}
    rows = errors(points, measure(points, moved, camera, names), moved, names)
    return GcpResult(sim, rows, warnings)


def evaluate(points: list[GroundPoint], poses: dict[int, Pose], camera: CameraModel,
             records: dict[int, CaptureRecord], transform: Similarity,
             warnings: list[str]) -> GcpResult:
    """The GCP errors with the final (refined) cameras."""
    names = _name_to_seq(records, poses)
    return GcpResult(transform, errors(points, measure(points, poses, camera, names), poses,
                                       names), warnings)


@dataclass
class GcpRun:
    """The GCPs of one `process` run: read, fitted, and the model moved onto them."""

    points: list[GroundPoint]
    fit: GcpResult
    poses: dict[int, Pose]
    points_enu: np.ndarray | None
    records: dict[int, CaptureRecord]


def bring_onto_gcps(path: str | Path, origin: Origin | None, camera: CameraModel,
                    poses: dict[int, Pose], points_enu: np.ndarray | None,
                    records: dict[int, CaptureRecord], progress=lambda s: None) -> GcpRun:
    """Cameras, SfM points and the priors' positions moved by the GCP similarity."""
    if origin is None:
        raise GcpError("the flight log has no origin: GCPs cannot be placed in its frame")
    points = read_gcp_file(path, origin)
    fit = align_to_gcps(points, poses, camera, records)
    sim = fit.transform
    progress(f"GCPs: {sum(not p.check for p in points)} control, "
             f"{sum(p.check for p in points)} check point(s); the model moved "
             f"{np.linalg.norm(sim.t):.2f} m, scale {sim.s:.5f}")
    moved_points = None if points_enu is None or not len(points_enu) else \
        sim.point(points_enu)
    return GcpRun(points, fit, {s: sim.pose(p) for s, p in poses.items()},
                  moved_points if moved_points is not None else points_enu,
                  {s: sim.record(r) for s, r in records.items()})


def final_metrics(run: GcpRun, final_poses: dict[int, Pose], camera: CameraModel,
                  progress=lambda s: None) -> tuple[dict, str]:
    """The GCP errors with the refined cameras: the metrics block and one summary line."""
    res = evaluate(run.points, final_poses, camera, run.records, run.fit.transform,
                   run.fit.warnings)
    for line in res.lines():
        progress(line)
    s = res.summary()
    words = [f"ground control: {s['control_points']} control point(s), residual rms "
             f"{s['control_rms_m']:.3f} m" if s["control_rms_m"] is not None else
             "ground control: no control point triangulated with the final cameras"]
    if s["check_points"]:
        words.append(f"{s['check_points']} check point(s): rms {s['check_rms_m']:.3f} m, "
                     f"worst {s['check_max_m']:.3f} m")
    return s, "; ".join(words)

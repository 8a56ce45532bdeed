"""The photos' clock against the GNSS clock, measured from the cameras SfM placed.

A photo's pose prior is the vehicle's pose at the photo's stamp; when the camera's
clock runs ``dt`` ahead of or behind the autopilot's, the prior is the pose at
another instant: ``prior_i = true_i + v_i dt`` (``v_i`` the vehicle's velocity).
On one straight pass at constant speed that is one common shift along the path,
which no photo can tell from a shifted survey. Where the velocity changes (two
passes flown in opposite directions, a walk that turns, speeds that differ), the
SfM model (rigid, right in shape) disagrees with the priors by ``v_i dt`` photo by
photo, and ``dt`` is measured from that: one linear least-squares fit of a small
similarity (translation, rotation, scale: what the georegistration may still be
off by) together with ``dt``, every row in its own sigma (the priors' position
sigmas; the priors' gravity, i.e. the horizontal part of their attitude, at the
attitude sigma, as process/sfm.align uses it). ``dt`` is applied only where the
fit determines it (``|dt| > SIGNIFICANCE sigma_dt``).

Measured on the random scene family's RTK-fixed tuning seeds (bench notes of issue
#11): the priors' common error along the path was v dt to 1-2 cm on every flight
(13: 0.228 m vs v dt 0.234; 21: 0.312 vs 0.304; 30: -0.202 vs -0.187); on two-pass
flights the passes' opposite shifts left the priors 0.26 m rms off any similarity of
the true centres (seed 10), and the final solve pulled the cameras towards them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from capture.flightlog import CaptureRecord

from .camera_model import Pose

# |dt| must exceed this many of its sigmas to be applied: a 3-sigma test (0.3 % false
# alarms under Gaussian noise); below it the estimate is noise and the priors stay as
# the log states them
SIGNIFICANCE = 3.0
# a gap between consecutive photos longer than this many times the median interval
# ends a run (a U-turn between passes, a pause): the velocity is differenced within
# runs only. 1.5: the family's photo intervals within a pass are equal (constant speed
# and spacing); a U-turn takes at least TURN_MIN_S (sim/trajectory.py), several intervals.
# Chosen from the simulator's flight plans only: irregular intervals (hand-held photos
# taken at will, distance-triggered photos at changing speed) cut more runs, and a photo
# alone in its run gets no velocity and takes no part in the fit (fewer rows, not wrong
# ones)
RUN_GAP = 1.5


@dataclass(frozen=True)
class ClockFit:
    dt_s: float  # the priors were taken this much after the photos (s)
    sigma_s: float  # its 1-sigma from the fit
    applied: bool  # significant: the priors were corrected by it
    rms_before_m: float  # priors - cameras after the fitted similarity, without dt
    rms_after_m: float  # the same with dt
    velocity_spread: float = 0.0  # how much the velocity changes, in its noise's sigmas
    # the point the fitted similarity turns and scales about (the fitted cameras' mean)
    centre_enu_m: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def note(self) -> str:
        return (f"the photos' clock: the priors were taken {self.dt_s * 1e3:+.0f} ms "
                f"(+-{self.sigma_s * 1e3:.0f}) after the photos, measured from the SfM "
                f"cameras; the priors were corrected by it (cameras off the priors "
                f"{self.rms_before_m:.3f} -> {self.rms_after_m:.3f} m rms)")


def prior_velocities(records: dict[int, CaptureRecord]) -> dict[int, np.ndarray]:
    """Each prior's velocity (m/s, enu) from its neighbours' positions and stamps, within
    runs of evenly spaced photos; photos alone in their run get none."""
    seqs = sorted((s for s, r in records.items() if not r.extra.get("no_fix")),
                  key=lambda s: records[s].stamp_ns)
    if len(seqs) < 2:
        return {}
    t = np.array([records[s].stamp_ns for s in seqs], float) * 1e-9
    p = np.array([records[s].position_enu_m for s in seqs], float)
    gaps = np.diff(t)
    med = float(np.median(gaps))
    if med <= 0:
        return {}
    cuts = np.flatnonzero(gaps > RUN_GAP * med) + 1
    out: dict[int, np.ndarray] = {}
    for run in np.split(np.arange(len(seqs)), cuts):
        if len(run) < 2:
            continue
        v = np.gradient(p[run], t[run], axis=0)
        for k, i in enumerate(run):
            out[seqs[i]] = v[k]
    return out


def fit_clock_offset(poses: dict[int, Pose], records: dict[int, CaptureRecord]
                     ) -> tuple[ClockFit, np.ndarray] | None:
    """The fit of ``prior_i - pose_i = t + w x (c_i - m) + k (c_i - m) + v_i dt`` and the
    gravity rows ``horizontal(log(R_prior_i R_i^T)) = horizontal(w)``; returns the fit
    and the 7 similarity unknowns ``(t, w, k)`` (with ``dt`` as fitted), or None where
    fewer than 4 photos have a position prior and a velocity."""
    vel = prior_velocities(records)
    seqs = [s for s in sorted(poses) if s in records and s in vel
            and not records[s].extra.get("no_fix")]
    if len(seqs) < 4:
        return None
    from scipy.spatial.transform import Rotation

    c = np.array([poses[s].position_enu_m for s in seqs])
    m = c.mean(axis=0)
    d = c - m
    prior = np.array([records[s].position_enu_m for s in seqs], float)
    sig = np.array([np.maximum(np.asarray(records[s].position_sigma_or_assumed_m, float),
                               1e-3) for s in seqs])
    # position rows: t + w x d_i + k d_i + v_i dt (w x d = -[d]x w), 3 per photo
    A_pos = np.vstack([np.hstack([np.eye(3), -_cross_matrix(di), di[:, None],
                                  vel[s][:, None]]) for di, s in zip(d, seqs)])
    r_pos = (prior - c).ravel()
    rows, rhs = [A_pos / sig.reshape(-1, 1)], [r_pos / sig.ravel()]
    for s in seqs:  # gravity rows: the east and north components of w, 2 per photo
        rec = records[s]
        if rec.extra.get("no_attitude"):
            continue
        R_prior = Pose.from_quat(rec.q_enu_camera_xyzw, rec.position_enu_m).R_enu_camera
        rv = Rotation.from_matrix(R_prior @ poses[s].R_enu_camera.T).as_rotvec()
        sr = np.radians(max(rec.attitude_sigma_or_assumed_deg, 0.01))
        G = np.zeros((2, 8))
        G[0, 3] = G[1, 4] = 1.0 / sr
        rows.append(G)
        rhs.append(rv[:2] / sr)
    A = np.vstack(rows)
    b = np.concatenate(rhs)
    x = np.linalg.lstsq(A, b, rcond=None)[0]
    try:
        cov = np.linalg.inv(A.T @ A)
    except np.linalg.LinAlgError:
        return None
    # the a-posteriori variance factor: where the SfM model is bent (a hand-held walk
    # registered into a curve: random-46's SfM centres 0.79 m rms off any similarity of
    # the true ones) the rows do not fit within their sigmas, and dt's sigma grows with
    # that misfit instead of taking the bend for a clock offset (random-32: dt -7.9 s at
    # 1.5 s without the factor, 13 s with it; truth -0.09 s)
    dof = max(len(b) - A.shape[1], 1)
    factor = max(1.0, float(np.sqrt(np.sum((A @ x - b) ** 2) / dof)))
    sigma = factor * float(np.sqrt(max(cov[7, 7], 0.0)))
    x0 = np.linalg.lstsq(A[:, :7], b, rcond=None)[0]  # the same fit without dt

    def rms(res: np.ndarray) -> float:
        return float(np.sqrt(np.mean(np.sum(res.reshape(-1, 3) ** 2, axis=1))))

    before, after = rms(r_pos - A_pos[:, :7] @ x0), rms(r_pos - A_pos @ x)
    dt = float(x[7])
    # dt is told apart from a common shift only by how the velocity changes from photo
    # to photo; velocities differenced from noisy priors change by their noise alone
    # (random-12, one crossing pass at constant speed: dt -1.1 +- 0.47 s from RTK noise,
    # 2.3 sigma: applied, it would have moved every camera 4.4 m along the path). The
    # spread must exceed SIGNIFICANCE times that noise: a central difference over the
    # photo interval dt_i has sigma ~ sigma_pos / (sqrt(2) dt_i), an end's one-sided one
    # sqrt(2) sigma_pos / dt_i, the larger taken for all
    v = np.array([vel[s] for s in seqs])
    interval = _intervals(records, seqs)
    noise = np.sqrt(2.0) * sig / interval[:, None]
    spread = float(np.sqrt(np.sum((v - v.mean(axis=0)) ** 2) / np.sum(noise ** 2)))
    applied = bool(np.isfinite(sigma) and sigma > 0 and abs(dt) > SIGNIFICANCE * sigma
                   and spread > SIGNIFICANCE)
    return ClockFit(dt, sigma, applied, before, after, spread,
                    tuple(float(v) for v in m)), x[:7]


def _intervals(records: dict[int, CaptureRecord], seqs: list[int]) -> np.ndarray:
    """Per photo, the time to its nearest neighbour (s): the baseline of its velocity."""
    t_all = np.sort(np.array([r.stamp_ns for r in records.values()], float)) * 1e-9
    out = []
    for s in seqs:
        t = records[s].stamp_ns * 1e-9
        d = np.abs(t_all - t)
        d = d[d > 0]
        out.append(float(d.min()) if len(d) else np.inf)
    return np.array(out)


def _cross_matrix(v: np.ndarray) -> np.ndarray:
    """``[v]x``: ``[v]x u = v x u``."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def corrected(poses: dict[int, Pose], records: dict[int, CaptureRecord],
              registered: set[int], points_enu: np.ndarray | None = None,
              move_cameras: bool = True
              ) -> tuple[dict[int, Pose], np.ndarray | None, dict[int, CaptureRecord],
                         ClockFit | None]:
    """The flight with the clock offset taken out: ``(poses, points_enu, records, fit)``.

    Fitted on the cameras SfM placed (``registered``) only: a photo SfM could not place
    sits at its own prior, where ``prior - pose`` is 0 whatever the clock, and would pull
    ``dt`` towards 0. Where ``dt`` is significant, each record's centre is taken back to
    the photo's instant (``prior - v dt``); with ``move_cameras`` the registered cameras
    and the SfM points are moved together by the similarity fitted with it (one frame for
    wires and ground) and an unregistered photo's camera goes to its corrected prior;
    without (cameras brought onto ground control points, which the priors must not
    move) only the records change. Unchanged where ``dt`` is not significant."""
    fitted = fit_clock_offset({s: p for s, p in poses.items() if s in registered}, records)
    if fitted is None or not fitted[0].applied:
        return poses, points_enu, records, None if fitted is None else fitted[0]
    fit, sim = fitted
    from dataclasses import replace

    from scipy.spatial.transform import Rotation

    vel = prior_velocities(records)
    fixed = {s: replace(r, position_enu_m=tuple(
                 float(v) for v in np.asarray(r.position_enu_m, float) - vel[s] * fit.dt_s))
             if s in vel else r for s, r in records.items()}
    if not move_cameras:
        return poses, points_enu, fixed, fit
    t, w, k = sim[:3], sim[3:6], float(sim[6])
    m = np.asarray(fit.centre_enu_m, float)
    Rw = Rotation.from_rotvec(w).as_matrix()

    def move(x: np.ndarray) -> np.ndarray:  # rows of points
        return m + t + (1.0 + k) * ((np.asarray(x, float) - m) @ Rw.T)

    moved = {}
    for s, q in poses.items():
        if s in registered:
            moved[s] = Pose(Rw @ q.R_enu_camera, move(q.position_enu_m))
        else:  # placed at its prior: at the corrected one
            moved[s] = Pose(q.R_enu_camera, np.asarray(fixed[s].position_enu_m, float)
                            if s in fixed else q.position_enu_m)
    points = None if points_enu is None or len(points_enu) == 0 else move(points_enu)
    return moved, points_enu if points is None else points, fixed, fit

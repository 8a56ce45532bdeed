"""`wirescan sim world`: a flight log written straight from a scene, with its truth.

No autopilot and no capture code run here: the photos are rendered at the
trajectory's photo instants, the pose priors are the true poses plus the
scene's prior noise (the noise applied is recorded in ``truth.json``), and
the telemetry topics are written as an autopilot would have sent them. This
is the fast path for processing tests and the demo.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from capture.flightlog import CameraMount, CaptureRecord, FlightLogWriter, Origin
from capture.geo import EnuFrame
from capture.rotations import axis_angle_matrix, matrix_to_quat, rotation_angle_deg
from process.camera_model import CameraModel, Pose

from . import telemetry
from .render import Renderer
from .scene import Scene
from .sensor import encode_jpeg, expose
from .trajectory import LEVER_ARM_BODY_M, Trajectory
from .truth import PhotoTruth, truth_dict, visible_wires, write_truth
from .world import World, build_world

T0_NS = 1_780_308_000_000_000_000  # 2026-06-01T10:00:00Z: simulated flights start here
ATTITUDE_HZ = 50
POSITION_HZ = 10
GPS_HZ = 5


@dataclass(frozen=True)
class PriorNoise:
    """Noise applied to the priors: a per-flight bias plus per-photo white noise."""

    position_m: np.ndarray  # (n, 3) enu
    rotation_rad: np.ndarray  # (n, 3) rotation vectors, applied in the camera frame

    @classmethod
    def sample(cls, scene: Scene, n: int, rng: np.random.Generator) -> PriorNoise:
        p = scene.priors
        sig = np.array([p.gnss_sigma_h_m, p.gnss_sigma_h_m, p.gnss_sigma_v_m])
        bias = rng.normal(0, 0.8 * sig) if not p.rtk else rng.normal(0, 0.3 * sig)
        white = rng.normal(0, 0.6 if not p.rtk else 0.95, (n, 3)) * sig
        att = math.radians(p.attitude_sigma_deg)
        bias_axis = rng.normal(0, 1, 3)
        att_bias = bias_axis / np.linalg.norm(bias_axis) * math.radians(p.attitude_bias_deg)
        rot = att_bias + rng.normal(0, att / math.sqrt(3), (n, 3))
        return cls(bias + white, rot)


def camera_model(scene: Scene) -> CameraModel:
    c = scene.camera
    return CameraModel.simple(c.width, c.height, c.focal_px, tuple(c.distortion))


def camera_mount(traj: Trajectory) -> CameraMount:
    return CameraMount(tuple(matrix_to_quat(traj.camera_rot)), tuple(LEVER_ARM_BODY_M))


def simulate_world_flight(scene: Scene, out_dir: Path, *, seed: int | None = None,
                          progress: Callable[[str], None] = print) -> tuple[Path, Path]:
    """Write ``out_dir/flight.mcap`` and ``out_dir/truth.json``; return both paths."""
    if seed is not None:
        scene = dataclasses.replace(scene, seed=seed)
    out_dir.mkdir(parents=True, exist_ok=True)
    progress(f"building world {scene.name!r} (seed {scene.seed})")
    world = build_world(scene)
    traj = Trajectory(world, scene.seed)
    camera = camera_model(scene)
    renderer = Renderer(world, camera)
    rng = np.random.default_rng(scene.seed + 101)
    n = len(traj.photo_times_s)
    noise = PriorNoise.sample(scene, n, rng)
    frame = EnuFrame(*scene.origin)
    mount = camera_mount(traj)
    log_path, truth_path = out_dir / "flight.mcap", out_dir / "truth.json"
    now = [T0_NS]
    photos: list[PhotoTruth] = []
    with FlightLogWriter(log_path, vehicle="wirescan sim world (emulated autopilot)",
                         camera=f"{scene.camera.model} {camera.width}x{camera.height}",
                         writer_name="wirescan-sim 0.1.0", origin=Origin(*scene.origin),
                         camera_mount=mount, clock=lambda: now[0], queue_size=100_000) as w:
        w.write_calibration(camera.to_calibration(T0_NS), T0_NS)
        photo_ns = [T0_NS + int(round(t * 1e9)) for t in traj.photo_times_s]
        next_photo = 0
        quality = telemetry.GnssQuality.from_priors(scene.priors)
        steps = int(traj.duration_s * ATTITUDE_HZ) + 1
        for k in range(steps):
            t = k / ATTITUDE_HZ
            stamp = T0_NS + int(round(t * 1e9))
            while next_photo < n and photo_ns[next_photo] <= stamp:
                now[0] = photo_ns[next_photo]
                photos.append(_photo(w, world, traj, renderer, camera, noise, frame, scene,
                                     next_photo, photo_ns[next_photo], rng))
                progress(f"rendered photo {next_photo + 1}/{n}")
                next_photo += 1
            now[0] = stamp
            _telemetry(w, traj, frame, quality, scene, k, t, stamp, rng)
        mount_json = {"q_body_camera_xyzw": list(mount.q_body_camera_xyzw),
                      "t_body_camera_m": list(mount.t_body_camera_m)}
    write_truth(truth_path, truth_dict(scene, world, camera, photos, mount_json))
    return log_path, truth_path


def _telemetry(w: FlightLogWriter, traj: Trajectory, frame: EnuFrame,
               quality: telemetry.GnssQuality, scene: Scene, k: int, t: float, stamp: int,
               rng: np.random.Generator) -> None:
    st = traj.state(t)
    boot_ms = int(t * 1000) + 15_000
    w.write_mavlink("ATTITUDE", telemetry.attitude(st, boot_ms), sysid=1, compid=1)
    if k % (ATTITUDE_HZ // POSITION_HZ) == 0:
        err = rng.normal(0, [scene.priors.gnss_sigma_h_m] * 2 + [scene.priors.gnss_sigma_v_m])
        w.write_mavlink("GLOBAL_POSITION_INT",
                        telemetry.global_position_int(st, frame, boot_ms, err, scene.origin[2]),
                        sysid=1, compid=1)
        w.write_vehicle_pose(stamp, st.position_enu_m, matrix_to_quat(st.R_enu_body))
    if k % (ATTITUDE_HZ // GPS_HZ) == 0:
        err = rng.normal(0, [scene.priors.gnss_sigma_h_m] * 2 + [scene.priors.gnss_sigma_v_m])
        msg = telemetry.gps_raw_int(st, frame, boot_ms * 1000, err, quality)
        w.write_mavlink("GPS_RAW_INT", msg, sysid=1, compid=1)
        lat, lon, alt = msg["lat"] / 1e7, msg["lon"] / 1e7, msg["alt"] / 1000
        sh, sv = scene.priors.gnss_sigma_h_m, scene.priors.gnss_sigma_v_m
        w.write_fix(stamp, lat, lon, alt, [sh**2, 0, 0, 0, sh**2, 0, 0, 0, sv**2])


def _photo(w: FlightLogWriter, world: World, traj: Trajectory, renderer: Renderer,
           camera: CameraModel, noise: PriorNoise, frame: EnuFrame, scene: Scene, seq: int,
           stamp: int, rng: np.random.Generator) -> PhotoTruth:
    t = (stamp - T0_NS) / 1e9
    pose = traj.camera_pose(t)
    img = renderer.render(pose)
    st = traj.state(t)
    exposure_s = 1 / 1000
    # image motion during the exposure, for the scene at the wires' distance
    depth = min(float(np.min(np.linalg.norm(w_.points_enu_m - pose.position_enu_m, axis=1)))
                for w_ in world.wires)
    v_cam = pose.R_enu_camera.T @ st.velocity_enu_m_s
    w_cam = traj.camera_rot.T @ st.omega_body_rad_s
    blur = camera.focal_px * exposure_s * (v_cam[:2] / max(depth, 1.0)
                                           + np.array([w_cam[1], -w_cam[0]]))
    img = expose(img, scene.camera, rng, (float(blur[0]), float(blur[1])))
    jpeg = encode_jpeg(img, scene.camera.jpeg_quality)
    dp, dr = noise.position_m[seq], noise.rotation_rad[seq]
    angle = float(np.linalg.norm(dr))
    R_err = axis_angle_matrix(dr, angle) if angle > 0 else np.eye(3)
    # a clock offset: the prior is the pose at another instant (a common error along the path)
    base = traj.camera_pose(t + scene.priors.clock_offset_s) if scene.priors.clock_offset_s \
        else pose
    prior = Pose(base.R_enu_camera @ R_err, base.position_enu_m + dp)
    dp = prior.position_enu_m - pose.position_enu_m  # the whole prior error, as truth records
    lat, lon, alt = frame.to_geodetic(prior.position_enu_m)
    gravity = prior.R_enu_camera.T @ np.array([0.0, 0.0, -1.0])
    p = scene.priors
    cap = CaptureRecord(
        seq=seq, stamp_ns=stamp, position_enu_m=tuple(prior.position_enu_m.tolist()),
        q_enu_camera_xyzw=tuple(prior.q_enu_camera_xyzw.tolist()),
        position_sigma_m=(p.gnss_sigma_h_m, p.gnss_sigma_h_m, p.gnss_sigma_v_m),
        attitude_sigma_deg=p.attitude_sigma_deg, gravity_camera=tuple(gravity.tolist()),
        lat_deg=lat, lon_deg=lon, alt_m=alt, attitude_age_ms=float(rng.uniform(0, 10)),
        fix_age_ms=float(rng.uniform(0, 100)), extra={"exposure_s": exposure_s})
    w.write_photo(jpeg, cap, seq=seq, stamp_ns=stamp)
    return PhotoTruth(
        seq=seq, stamp_ns=stamp, position_enu_m=pose.position_enu_m.round(5).tolist(),
        q_enu_camera_xyzw=pose.q_enu_camera_xyzw.round(8).tolist(),
        prior_position_error_m=dp.round(5).tolist(),
        prior_rotation_error_rad=dr.round(8).tolist(),
        prior_rotation_error_deg=round(rotation_angle_deg(pose.R_enu_camera, prior.R_enu_camera),
                                       5),
        visible_wire_ids=visible_wires(world, camera, pose))


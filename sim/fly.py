"""`wirescan sim fly`: the real capture code against the emulated autopilot and camera.

The emulated autopilot flies the scene's survey and speaks MAVLink over real
UDP on 127.0.0.1; capture's vehicle link, time sync, pose priors, trigger and
writer run exactly as on the drone, with the simulated camera behind the
camera interface. Writes ``flight.mcap`` (by capture) and ``truth.json``.
"""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Callable
from pathlib import Path

from capture.clock import ScaledClock
from capture.flightlog import FlightLog
from capture.geo import EnuFrame
from capture.link import VehicleLink
from capture.recorder import CaptureSession, Trigger
from capture.rotations import quat_to_matrix, rotation_angle_deg

from .autopilot import EmulatedAutopilot, Faults
from .camera import SimCamera
from .render import Renderer
from .scene import Scene
from .trajectory import LEAD_S, Trajectory
from .truth import PhotoTruth, reframe, truth_dict, visible_wires, write_truth
from .world import build_world
from .world_flight import camera_model, camera_mount


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def fly(scene: Scene, out_dir: Path, *, speed: float = 1.0, faults: Faults | None = None,
        boot_offset_s: float = 321.0, unix_offset_s: float = 0.15, latency_s: float = 0.04,
        progress: Callable[[str], None] = print, session_hook=None,
        trigger: Trigger | None = None) -> tuple[Path, Path]:
    """Fly ``scene`` with capture in the loop; return (flight.mcap, truth.json)."""
    world = build_world(scene)
    traj = Trajectory(world, scene.seed)
    camera = camera_model(scene)
    progress("preparing the renderer")
    renderer = Renderer(world, camera)
    clock = ScaledClock(speed=speed)
    port = free_udp_port()
    start = clock.now_ns() + int(0.5e9)  # the survey's t = 0
    ap = EmulatedAutopilot(traj, f"udpout:127.0.0.1:{port}", frame=EnuFrame(*scene.origin),
                           clock=clock, flight_start_ns=start, boot_offset_s=boot_offset_s,
                           unix_offset_s=unix_offset_s, faults=faults, seed=scene.seed)
    link = VehicleLink(f"udpin:127.0.0.1:{port}", clock=clock)
    cam = SimCamera(traj, camera, scene.camera, clock, start, latency_s=latency_s,
                    renderer=renderer, seed=scene.seed,
                    stamp_offset_s=scene.priors.clock_offset_s)
    s = scene.survey
    period = s.photo_interval_s or s.photo_spacing_m / s.speed_m_s
    mount = camera_mount(traj)
    session = CaptureSession(link, cam, out_dir, clock=clock,
                             trigger=trigger or Trigger("interval", period),
                             mount=mount, max_photos=len(traj.photo_times_s),
                             min_free_bytes=50_000_000)
    if session_hook is not None:
        session_hook(session, ap)
    with ap:
        link.start()
        try:
            if not link.wait_connected(10.0):
                raise RuntimeError("capture did not hear the emulated autopilot")
            # start triggering when the survey pass begins
            clock.sleep(max(0.0, (start - clock.now_ns()) / 1e9 + LEAD_S - latency_s))
            progress(f"flying {scene.name!r}: {len(traj.photo_times_s)} photos every "
                     f"{period:.1f} s at {speed:g}x")
            stop_at = time.monotonic() + (traj.pass_s + 2 * period) / speed + 5
            done = threading.Event()

            def watch() -> None:
                while not done.wait(2.0):
                    progress(session.status_line())

            watcher = threading.Thread(target=watch, daemon=True)
            watcher.start()
            session.run(duration_s=stop_at - time.monotonic())
            done.set()
        finally:
            link.stop()
    log_path = out_dir / "flight.mcap"
    truth_path = out_dir / "truth.json"
    photos = []
    flight = FlightLog.open(log_path)
    captures = {c.seq: c for c in flight.captures}
    # capture anchored its enu frame at the first fix: express the truth in that frame
    if flight.origin is None:
        raise RuntimeError("capture wrote no origin: no GNSS fix during the flight")
    o = flight.origin
    R, t = EnuFrame(*scene.origin).transform_to(EnuFrame(o.lat_deg, o.lon_deg, o.alt_m))
    for seq, e in enumerate(cam.exposures):
        c = captures.get(seq)
        pt = PhotoTruth(seq=seq, stamp_ns=e.reported_mid_ns,
                        position_enu_m=e.pose.position_enu_m.round(5).tolist(),
                        q_enu_camera_xyzw=e.pose.q_enu_camera_xyzw.round(8).tolist(),
                        visible_wire_ids=visible_wires(world, camera, e.pose))
        if c is not None:
            true_p = R @ e.pose.position_enu_m + t
            pt.prior_position_error_m = [round(a - b, 5) for a, b in
                                         zip(c.position_enu_m, true_p)]
            pt.prior_rotation_error_deg = round(rotation_angle_deg(
                quat_to_matrix(c.q_enu_camera_xyzw), R @ e.pose.R_enu_camera), 5)
        photos.append(pt)
    data = truth_dict(scene, world, camera, photos,
                      {"q_body_camera_xyzw": list(mount.q_body_camera_xyzw),
                       "t_body_camera_m": list(mount.t_body_camera_m)})
    data = reframe(data, R, t, {"lat_deg": o.lat_deg, "lon_deg": o.lon_deg, "alt_m": o.alt_m})
    data["exposures"] = [{"seq": i, "true_mid_host_ns": e.true_mid_ns,
                          "true_boot_ns": ap.boot.boot_ns(e.true_mid_ns, e.flight_t_s),
                          "flight_t_s": e.flight_t_s} for i, e in enumerate(cam.exposures)]
    write_truth(truth_path, data)
    return log_path, truth_path

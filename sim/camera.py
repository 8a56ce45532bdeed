"""The simulator's camera: capture's :class:`~capture.camera.Camera`, rendering the world.

On a trigger it waits the trigger-to-exposure latency, renders the scene from
the vehicle's true pose at mid-exposure (through the camera mount), and
reports the exposure instant with the configured timestamp jitter. The true
instants are kept in :attr:`SimCamera.exposures` for the ground truth.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np

from capture.camera import CameraBusy, Frame
from capture.clock import Clock
from capture.flightlog import Calibration
from process.camera_model import CameraModel, Pose

from .render import Renderer
from .scene import CameraSpec
from .sensor import encode_jpeg, expose
from .trajectory import Trajectory


@dataclass(frozen=True)
class Exposure:
    true_mid_ns: int  # host clock
    reported_mid_ns: int
    flight_t_s: float
    pose: Pose


class SimCamera:
    name = "sim"

    def __init__(self, trajectory: Trajectory, camera: CameraModel, spec: CameraSpec,
                 clock: Clock, flight_start_ns: int, *, latency_s: float = 0.05,
                 stamp_jitter_s: float = 0.0, stamp_offset_s: float = 0.0,
                 exposure_s: float = 0.001,
                 renderer: Renderer | None = None, seed: int = 0) -> None:
        self.trajectory = trajectory
        self.model = camera
        self.spec = spec
        self.clock = clock
        self.flight_start_ns = flight_start_ns
        self.latency_s = latency_s
        self.stamp_jitter_s = stamp_jitter_s
        self.stamp_offset_s = stamp_offset_s  # a camera clock that runs off
        self.exposure_s = exposure_s
        self._renderer = renderer
        self._rng = np.random.default_rng(seed)
        self._busy = threading.Lock()
        self.exposures: list[Exposure] = []

    def open(self) -> None:
        if self._renderer is None:
            self._renderer = Renderer(self.trajectory.world, self.model)

    def calibration(self) -> Calibration:
        return self.model.to_calibration()

    def trigger(self) -> Frame:
        if not self._busy.acquire(blocking=False):
            raise CameraBusy("sim camera is still taking the previous photo")
        try:
            return self._take()
        finally:
            self._busy.release()

    def _take(self) -> Frame:
        if self._renderer is None:
            self.open()
        self.clock.sleep(self.latency_s)
        start = self.clock.now_ns()
        mid = start + int(self.exposure_s * 5e8)
        t = (mid - self.flight_start_ns) / 1e9
        pose = self.trajectory.camera_pose(t)
        img = expose(self._renderer.render(pose), self.spec, self._rng)  # type: ignore[union-attr]
        jitter = int(self._rng.normal(0, self.stamp_jitter_s) * 1e9) if self.stamp_jitter_s else 0
        jitter += int(self.stamp_offset_s * 1e9)
        self.exposures.append(Exposure(mid, mid + jitter, t, pose))
        return Frame(encode_jpeg(img, self.spec.jpeg_quality), "jpeg", start + jitter,
                     self.exposure_s, self.model.width, self.model.height)

    def close(self) -> None:
        self._renderer = None


def from_settings(settings: dict, clock: Clock) -> SimCamera:
    """`wirescan capture --camera sim`: ``[camera] scene = NAME``, ``flight_start_ns`` = when
    the emulated autopilot's survey began (it prints it), optional ``latency_s``."""
    from capture.camera import CameraError

    from .scene import load_scene
    from .world import build_world
    from .world_flight import camera_model

    unknown = sorted(set(settings) - {"scene", "flight_start_ns", "latency_s", "seed"})
    if unknown or "scene" not in settings or "flight_start_ns" not in settings:
        raise CameraError("the sim camera needs [camera] scene and flight_start_ns"
                          + (f" (unknown: {', '.join(unknown)})" if unknown else ""))
    scene = load_scene(settings["scene"])
    traj = Trajectory(build_world(scene), scene.seed)
    return SimCamera(traj, camera_model(scene), scene.camera, clock,
                     int(settings["flight_start_ns"]),
                     latency_s=float(settings.get("latency_s", 0.05)),
                     seed=int(settings.get("seed", scene.seed)))

"""Survey trajectories: the vehicle's true state at any time, and when photos are taken.

The vehicle moves along the line at a constant lateral offset, its body x axis
(and so the forward camera) facing the line, with a smooth attitude wobble; further
passes (``extra_passes_m``) go back and forth over the same stretch at other offsets
and heights, a U-turn between two.
Photos that the scene aims away from the line get a yaw turn of 180° around
their instant.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from capture.rotations import (
    R_BODY_CAMERA_FORWARD,
    R_ENU_NED,
    axis_angle_matrix,
    euler_to_matrix,
    matrix_to_euler,
)
from process.camera_model import Pose

from .world import World

LEAD_S = 3.0  # before the pass and after it
RAMP_S = 2.0  # of LEAD_S, spent speeding up to the pass speed (and slowing down after)
TURN_MIN_S = 8.0  # a U-turn between passes takes at least this (~1 m/s^2 at 4 m/s)
LEVER_ARM_BODY_M = np.array([0.08, 0.0, 0.06])


@dataclass(frozen=True)
class VehicleState:
    t_s: float
    position_enu_m: np.ndarray
    R_ned_body: np.ndarray
    velocity_enu_m_s: np.ndarray
    accel_enu_m_s2: np.ndarray
    omega_body_rad_s: np.ndarray

    @property
    def R_enu_body(self) -> np.ndarray:
        return R_ENU_NED @ self.R_ned_body

    @property
    def euler_rad(self) -> tuple[float, float, float]:
        return matrix_to_euler(self.R_ned_body)


class Trajectory:
    def __init__(self, world: World, seed: int = 0) -> None:
        scene = world.scene
        s = scene.survey
        self.world = world
        self.spec = s
        rng = np.random.default_rng(seed + 7919)
        self._start = world.line_point(s.along_start_m, s.lateral_m)
        self._end = world.line_point(s.along_end_m, s.lateral_m if s.lateral_end_m is None
                                     else s.lateral_end_m)
        self.length_m = float(np.linalg.norm(self._end - self._start))
        speed = s.speed_m_s
        self._leg_s = self.length_m / speed if speed > 0 else 0.0
        self._handheld = s.kind == "handheld"
        mid = 0.5 * (self._start + self._end)
        self._altitude = world.ground_z(mid) + s.height_m
        # the further passes (extra_passes_m), each the reverse of the one before, joined by
        # a U-turn: legs of (start xy, end xy, altitude or height above ground, t0)
        self._legs = [(self._start, self._end, s.height_m if self._handheld else self._altitude,
                       LEAD_S)]
        self._turn_s = []
        t0 = LEAD_S + self._leg_s
        lat_end = s.lateral_m if s.lateral_end_m is None else s.lateral_end_m
        for k, (dl, dh) in enumerate(s.extra_passes_m):
            a = world.line_point(s.along_start_m, s.lateral_m + dl)
            b = world.line_point(s.along_end_m, lat_end + dl)
            if k % 2 == 0:
                a, b = b, a
            prev_end = self._legs[-1][1]
            gap = float(np.linalg.norm(np.append(a - prev_end, dh)))
            turn = max(TURN_MIN_S, 2.0 * gap / speed)  # the U-turn at ~half the pass speed
            self._turn_s.append(turn)
            t0 += turn
            z = (s.height_m + dh) if self._handheld else (
                world.ground_z(0.5 * (a + b)) + s.height_m + dh)
            self._legs.append((a, b, z, t0))
            t0 += self._leg_s
        # from the first pass's start to the last one's end
        self.pass_s = self._leg_s if len(self._legs) == 1 else t0 - LEAD_S
        self.duration_s = self.pass_s + 2 * LEAD_S
        # face the line: body x points from the path towards the line axis
        toward = world.line_point(s.along_start_m, 0.0) - self._start
        toward = toward / (np.linalg.norm(toward) or 1.0)
        self._yaw0 = math.atan2(toward[0], toward[1]) + math.radians(s.yaw_offset_deg)
        # (NED yaw: from north, clockwise)
        self._wobble = [(rng.uniform(0.15, 1.2), rng.uniform(0, 2 * math.pi))
                        for _ in range(9)]
        self.camera_rot = _mount(scene.camera.tilt_deg, scene.camera.mount_yaw_deg)
        self.photo_times_s = self._photo_times()
        self._away = [self.photo_times_s[i] for i in s.away_photos if i < len(self.photo_times_s)]

    def _photo_times(self) -> list[float]:
        s = self.spec
        if s.photo_spacing_m > 0:
            n = int(math.floor(self.length_m / s.photo_spacing_m + 1e-9)) + 1
            return [t0 + k * s.photo_spacing_m / s.speed_m_s for *_, t0 in self._legs
                    for k in range(n)]
        n = int(math.floor(self._leg_s / s.photo_interval_s + 1e-9)) + 1
        return [t0 + k * s.photo_interval_s for *_, t0 in self._legs for k in range(n)]

    # ------------------------------------------------------------------ state
    def _along(self, t: float) -> float:
        """Distance along the first pass (m): constant speed inside it, smooth ramps outside
        (the ramp after it ends the flight when there is one pass)."""
        v, T, L = self.spec.speed_m_s, RAMP_S, self.length_m
        if self._leg_s <= 0:
            return 0.0
        tau = t - LEAD_S
        if tau <= -T:
            return -v * T / 2
        if tau < 0:
            u = tau + T
            return -v * T / 2 + v / 2 * (u - T / np.pi * np.sin(np.pi * u / T))
        if tau <= self._leg_s:
            return v * tau
        u = min(tau - self._leg_s, T)
        return L + v / 2 * (u + T / np.pi * np.sin(np.pi * u / T))

    def _position(self, t: float) -> np.ndarray:
        if len(self._legs) > 1 and t > LEAD_S + self._leg_s:
            return self._later_position(t)
        d = self._end - self._start
        n = float(np.linalg.norm(d))
        xy = self._start + (d / n if n > 0 else 0.0) * self._along(t)
        if self._handheld:
            z = self.world.ground_z(xy) + self.spec.height_m
            z += 0.02 * math.sin(2 * math.pi * 1.8 * t)  # steps
        else:
            z = self._altitude
        return np.array([xy[0], xy[1], z])

    def _later_position(self, t: float) -> np.ndarray:
        """After the first pass: the U-turns (cubic Hermite from one pass's end at its
        velocity to the next one's start at its own), the passes, the last ramp."""
        v = self.spec.speed_m_s
        for k in range(1, len(self._legs)):
            a0, b0, z0, _ = self._legs[k - 1]
            a1, b1, z1, t1 = self._legs[k]
            if t < t1:  # in the U-turn before pass k
                turn = self._turn_s[k - 1]
                u = (t - (t1 - turn)) / turn
                v0 = (b0 - a0) / (np.linalg.norm(b0 - a0) or 1.0) * v * turn
                v1 = (b1 - a1) / (np.linalg.norm(b1 - a1) or 1.0) * v * turn
                h00, h10 = 2 * u**3 - 3 * u**2 + 1, u**3 - 2 * u**2 + u
                h01, h11 = -2 * u**3 + 3 * u**2, u**3 - u**2
                xy = h00 * b0 + h10 * v0 + h01 * a1 + h11 * v1
                z = h00 * z0 + h01 * z1  # no vertical speed at either end
                break
            if t <= t1 + self._leg_s or k == len(self._legs) - 1:
                d = b1 - a1
                n = float(np.linalg.norm(d))
                tau = t - t1
                if tau <= self._leg_s:
                    along = v * tau
                else:  # the last ramp, slowing down
                    u_ = min(tau - self._leg_s, RAMP_S)
                    along = n + v / 2 * (u_ + RAMP_S / np.pi * np.sin(np.pi * u_ / RAMP_S))
                xy = a1 + (d / n if n > 0 else 0.0) * along
                z = z1
                break
        if self._handheld:
            z = self.world.ground_z(xy) + z
            z += 0.02 * math.sin(2 * math.pi * 1.8 * t)  # steps
        return np.array([xy[0], xy[1], z])

    def _R_ned_body(self, t: float) -> np.ndarray:
        amp = math.radians(self.spec.wobble_deg)
        w = self._wobble
        roll = amp * sum(math.sin(2 * math.pi * f * t + p) for f, p in w[0:3]) / 2
        pitch = amp * sum(math.sin(2 * math.pi * f * t + p) for f, p in w[3:6]) / 2
        yaw = self._yaw0 + amp * sum(math.sin(2 * math.pi * f * t + p) for f, p in w[6:9]) / 2
        for ta in self._away:
            yaw += math.pi * _bump((t - ta) / 1.2)
        return euler_to_matrix(roll, pitch, yaw)

    def state(self, t: float) -> VehicleState:
        dt = 0.01
        p0, p1, p2 = self._position(t - dt), self._position(t), self._position(t + dt)
        r0, r2 = self._R_ned_body(t - dt), self._R_ned_body(t + dt)
        r1 = self._R_ned_body(t)
        d = r1.T @ r2 - r1.T @ r0  # ~ 2 dt [omega]x
        omega = np.array([d[2, 1] - d[1, 2], d[0, 2] - d[2, 0], d[1, 0] - d[0, 1]]) / (4 * dt)
        return VehicleState(t, p1, r1, (p2 - p0) / (2 * dt), (p2 - 2 * p1 + p0) / dt**2, omega)

    def camera_pose(self, t: float) -> Pose:
        st = self.state(t)
        R_enu_body = st.R_enu_body
        return Pose(R_enu_body @ self.camera_rot, st.position_enu_m + R_enu_body @ LEVER_ARM_BODY_M)


def _mount(tilt_deg: float, yaw_deg: float) -> np.ndarray:
    """R_body_camera for a forward camera tilted up by ``tilt_deg`` and yawed by ``yaw_deg``."""
    tilt = axis_angle_matrix([1, 0, 0], math.radians(tilt_deg))
    yaw = axis_angle_matrix([0, 0, 1], math.radians(yaw_deg))
    return yaw @ R_BODY_CAMERA_FORWARD @ tilt


def _bump(x: float) -> float:
    """Smooth step up to 1 at x = 0 and back to 0 at |x| >= 1."""
    if abs(x) >= 1:
        return 0.0
    return 0.5 * (1 + math.cos(math.pi * x))

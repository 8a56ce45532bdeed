"""Helpers for tests that talk MAVLink over real loopback sockets."""

from __future__ import annotations

import socket
import time
from collections import defaultdict

from capture.geo import EnuFrame
from sim.scene import load_scene
from sim.trajectory import Trajectory
from sim.world import build_world

_WORLDS: dict[str, tuple] = {}


def free_port(kind: int = socket.SOCK_DGRAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def scene_trajectory(name: str = "drone-3wire"):
    """(scene, world, trajectory, frame), built once per scene per test session."""
    if name not in _WORLDS:
        scene = load_scene(name)
        world = build_world(scene)
        _WORLDS[name] = (scene, world, Trajectory(world, scene.seed), EnuFrame(*scene.origin))
    return _WORLDS[name]


def collect(conn, seconds: float, types: set[str] | None = None):
    """Every message received for ``seconds``: {type: [(monotonic_s, msg), ...]}."""
    out: dict[str, list] = defaultdict(list)
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        msg = conn.recv_match(blocking=True, timeout=0.05)
        if msg is None or msg.get_type() == "BAD_DATA":
            continue
        if types is None or msg.get_type() in types:
            out[msg.get_type()].append((time.monotonic(), msg))
    return out


def wait_for(conn, kind: str, timeout: float = 3.0, cond=lambda m: True):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        msg = conn.recv_match(type=kind, blocking=True, timeout=0.1)
        if msg is not None and cond(msg):
            return msg
    return None

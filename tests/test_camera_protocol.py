"""Ground stations trigger capture through the MAVLink camera protocol.

The client side is real third-party code: MAVSDK's Camera plugin (and pymavlink
for the older DO_DIGICAM_CONTROL), over UDP on 127.0.0.1.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

import pytest
from mavlink_helpers import collect, free_port, scene_trajectory, wait_for

from capture.cameras import PatternCamera
from capture.clock import SystemClock
from capture.flightlog import CameraMount, FlightLog
from capture.link import VehicleLink
from capture.mavlink_io import connect
from capture.mavlink_io import mavlink as M
from capture.recorder import CaptureSession, Trigger
from sim.autopilot import EmulatedAutopilot


class Rig:
    """Autopilot -> capture (listening on `port`); ground stations send to `port` too."""

    def __init__(self, out: Path, seconds: float = 14.0) -> None:
        scene, world, traj, frame = scene_trajectory()
        self.port = free_port()
        clock = SystemClock()
        self.ap = EmulatedAutopilot(traj, f"udpout:127.0.0.1:{self.port}", frame=frame, loop=True)
        self.link = VehicleLink(f"udpin:127.0.0.1:{self.port}", clock=clock)
        self.session = CaptureSession(self.link, PatternCamera({}, clock), out, clock=clock,
                                      trigger=Trigger("mavlink"),
                                      mount=CameraMount((0.5, 0.5, 0.5, 0.5)))
        self.seconds = seconds
        self.thread = threading.Thread(target=self.session.run, args=(seconds,))

    def __enter__(self) -> Rig:
        self.ap.start()
        self.link.start()
        assert self.link.wait_connected(10)
        self.thread.start()
        end = time.monotonic() + 10
        while not self.session.ready and time.monotonic() < end:
            time.sleep(0.05)
        assert self.session.ready
        return self

    def __exit__(self, *exc: object) -> None:
        self.session.stop()
        self.thread.join(timeout=30)
        self.link.stop()
        self.ap.stop()


@pytest.mark.slow
def test_mavsdk_discovers_and_triggers_the_camera(tmp_path: Path) -> None:
    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.camera import Camera

    with Rig(tmp_path) as rig:
        sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        sdk.add_any_connection(f"udpout://127.0.0.1:{rig.port}")
        system = None
        end = time.monotonic() + 15
        while time.monotonic() < end and system is None:
            for s in sdk.get_systems():
                if s.has_camera():
                    system = s
            time.sleep(0.2)
        assert system is not None, "MAVSDK did not discover the camera component"
        camera = Camera(system)
        infos = []
        camera.subscribe_capture_info(lambda info, ud: infos.append(info))
        end = time.monotonic() + 10
        while time.monotonic() < end and not camera.camera_list().cameras:
            time.sleep(0.2)
        cid = camera.camera_list().cameras[0].component_id
        assert cid == M.MAV_COMP_ID_CAMERA
        camera.take_photo(cid)
        camera.take_photo(cid)
        end = time.monotonic() + 5
        while time.monotonic() < end and len(infos) < 2:
            time.sleep(0.1)
        assert len(infos) >= 2
        assert infos[0].is_success and infos[1].index == infos[0].index + 1
        assert abs(infos[0].position.latitude_deg - 43.72) < 0.01
        sdk.destroy()
    log = FlightLog.open(tmp_path / "flight.mcap")
    assert len(log.photos) == len(infos) and all(p for p in log.captures)


def test_digicam_control_and_interval_capture(tmp_path: Path) -> None:
    with Rig(tmp_path) as rig:
        gcs = connect(f"udpout:127.0.0.1:{rig.port}", source_system=255, source_component=190)
        gcs.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        gcs.mav.command_long_send(1, M.MAV_COMP_ID_CAMERA, M.MAV_CMD_DO_DIGICAM_CONTROL, 0,
                                  0, 0, 0, 0, 1, 0, 0)
        ack = wait_for(gcs, "COMMAND_ACK", cond=lambda m: m.command == 203)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
        shot = wait_for(gcs, "CAMERA_IMAGE_CAPTURED")
        assert shot is not None and shot.image_index == 0 and shot.capture_result == 1
        # single capture with a sequence number, sent twice: one photo
        for _ in range(2):
            gcs.mav.command_long_send(1, M.MAV_COMP_ID_CAMERA, M.MAV_CMD_IMAGE_START_CAPTURE, 0,
                                      0, 0, 1, 7, 0, 0, 0)
            assert wait_for(gcs, "COMMAND_ACK", cond=lambda m: m.command == 2000).result == 0
        # interval capture of 3 photos
        gcs.mav.command_long_send(1, M.MAV_COMP_ID_CAMERA, M.MAV_CMD_IMAGE_START_CAPTURE, 0,
                                  0, 0.3, 3, 0, 0, 0, 0)
        assert wait_for(gcs, "COMMAND_ACK", cond=lambda m: m.command == 2000).result == 0
        seen = []
        end = time.monotonic() + 5
        while time.monotonic() < end and len(seen) < 4:
            m = wait_for(gcs, "CAMERA_IMAGE_CAPTURED", timeout=1)
            if m is not None:
                seen.append(m.image_index)
        assert seen == [1, 2, 3, 4]
        for msg_id, name in ((259, "CAMERA_INFORMATION"), (260, "CAMERA_SETTINGS"),
                             (261, "STORAGE_INFORMATION"), (262, "CAMERA_CAPTURE_STATUS")):
            gcs.mav.command_long_send(1, M.MAV_COMP_ID_CAMERA, M.MAV_CMD_REQUEST_MESSAGE, 0,
                                      msg_id, 0, 0, 0, 0, 0, 0)
            assert wait_for(gcs, "COMMAND_ACK", cond=lambda m: m.command == 512).result == 0
            assert wait_for(gcs, name) is not None, name
    log = FlightLog.open(tmp_path / "flight.mcap")
    assert len(log.photos) == 5


def test_signing_refuses_unsigned_commands(tmp_path: Path) -> None:
    key = bytes(range(32))
    rig = Rig(tmp_path, seconds=10.0)
    rig.link.signing_key = key
    with rig:
        unsigned = connect(f"udpout:127.0.0.1:{rig.port}", source_system=255,
                           source_component=190)
        unsigned.mav.command_long_send(1, M.MAV_COMP_ID_CAMERA, M.MAV_CMD_DO_DIGICAM_CONTROL,
                                       0, 0, 0, 0, 0, 1, 0, 0)
        assert wait_for(unsigned, "COMMAND_ACK", timeout=1.5) is None  # dropped, not answered
        signed = connect(f"udpout:127.0.0.1:{rig.port}", source_system=254, source_component=190)
        signed.setup_signing(key, sign_outgoing=True)
        signed.mav.command_long_send(1, M.MAV_COMP_ID_CAMERA, M.MAV_CMD_DO_DIGICAM_CONTROL,
                                     0, 0, 0, 0, 0, 1, 0, 0)
        ack = wait_for(signed, "COMMAND_ACK", cond=lambda m: m.command == 203)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
        assert wait_for(signed, "CAMERA_IMAGE_CAPTURED") is not None
    assert len(FlightLog.open(tmp_path / "flight.mcap").photos) == 1


def test_stop_capture_and_refusal_before_ready(tmp_path: Path) -> None:
    with Rig(tmp_path) as rig:
        gcs = connect(f"udpout:127.0.0.1:{rig.port}", source_system=255, source_component=190)
        gcs.mav.command_long_send(1, M.MAV_COMP_ID_CAMERA, M.MAV_CMD_IMAGE_START_CAPTURE, 0,
                                  0, 0.25, 0, 0, 0, 0, 0)  # until stopped
        assert wait_for(gcs, "COMMAND_ACK", cond=lambda m: m.command == 2000).result == 0
        time.sleep(1.1)
        gcs.mav.command_long_send(1, M.MAV_COMP_ID_CAMERA, M.MAV_CMD_IMAGE_STOP_CAPTURE, 0,
                                  0, 0, 0, 0, 0, 0, 0)
        assert wait_for(gcs, "COMMAND_ACK", cond=lambda m: m.command == 2001).result == 0
        time.sleep(0.3)
        taken = rig.session.stats.photos
        time.sleep(1.0)
        assert 3 <= taken <= 6 and rig.session.stats.photos == taken, "stopped means stopped"
        # a camera that has lost its time sync refuses, with the right result, and says so
        rig.session._ready = lambda: False  # as before the first TIMESYNC answer
        gcs.mav.command_long_send(1, M.MAV_COMP_ID_CAMERA, M.MAV_CMD_DO_DIGICAM_CONTROL, 0,
                                  0, 0, 0, 0, 1, 0, 0)
        got = collect(gcs, 1.0, {"COMMAND_ACK", "STATUSTEXT"})
        acks = [m for _, m in got["COMMAND_ACK"] if m.command == 203]
        assert acks and acks[0].result == M.MAV_RESULT_TEMPORARILY_REJECTED
        assert any("trigger refused" in m.text for _, m in got["STATUSTEXT"])
    log = FlightLog.open(tmp_path / "flight.mcap")
    assert any("trigger refused" in e.data.message for e in log.events)

"""The emulated autopilot serves a pymavlink client over real UDP/TCP on 127.0.0.1."""

from __future__ import annotations

import math
import socket
import time

import numpy as np
from mavlink_helpers import collect, free_port, scene_trajectory, wait_for

from capture.clock import ScaledClock
from capture.mavlink_io import connect
from capture.mavlink_io import mavlink as M
from capture.rotations import matrix_to_euler
from sim.autopilot import EmulatedAutopilot, Faults


def client_and_autopilot(**kw):
    scene, world, traj, frame = scene_trajectory()
    port = free_port()
    client = connect(f"udpin:127.0.0.1:{port}", source_system=1, source_component=100)
    ap = EmulatedAutopilot(traj, f"udpout:127.0.0.1:{port}", frame=frame, **kw)
    return client, ap, traj


def rate(samples) -> float:
    times = [t for t, _ in samples]
    return (len(times) - 1) / (times[-1] - times[0])


def command(client, cmd, *params):
    p = list(params) + [0.0] * (7 - len(params))
    client.mav.command_long_send(1, 1, cmd, 0, *p)
    return wait_for(client, "COMMAND_ACK", cond=lambda m: m.command == cmd)


def test_default_streams_and_requested_rates() -> None:
    client, ap, _ = client_and_autopilot()
    with ap:
        assert client.wait_heartbeat(timeout=5) is not None
        assert client.target_system == 1
        ack = command(client, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
                      1e6 / 8)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
        ack = command(client, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_HIGHRES_IMU,
                      1e6 / 100)
        assert ack.result == M.MAV_RESULT_ACCEPTED
        got = collect(client, 3.0)
    for name, want in (("ATTITUDE", 50), ("ATTITUDE_QUATERNION", 50), ("HIGHRES_IMU", 100),
                       ("GLOBAL_POSITION_INT", 8), ("GPS_RAW_INT", 5), ("SYSTEM_TIME", 1),
                       ("HEARTBEAT", 1)):
        assert name in got, name
        if want >= 5:
            assert abs(rate(got[name]) - want) / want < 0.2, (name, rate(got[name]))
    hb = got["HEARTBEAT"][0][1]
    assert hb.type == M.MAV_TYPE_QUADROTOR and hb.autopilot == M.MAV_AUTOPILOT_PX4
    gps = got["GPS_RAW_INT"][-1][1]
    assert gps.fix_type == 6 and gps.h_acc == 20  # RTK fixed, 2 cm
    # the accelerometer's specific force is the trajectory's acceleration minus gravity
    from capture.rotations import GRAVITY_M_S2, R_ENU_NED

    traj = scene_trajectory()[2]
    for _, imu in got["HIGHRES_IMU"][-20:]:
        host = ap.boot.host_ns(imu.time_usec * 1000)
        st = traj.state(ap.flight_time_s(host))
        want = st.R_ned_body.T @ (R_ENU_NED @ st.accel_enu_m_s2 - [0, 0, GRAVITY_M_S2])
        assert np.allclose([imu.xacc, imu.yacc, imu.zacc], want, atol=0.15)


def test_timesync_and_boot_clock_offset() -> None:
    client, ap, _ = client_and_autopilot(boot_offset_s=500.0, drift_ppm=100.0)
    with ap:
        client.wait_heartbeat(timeout=5)
        sent = time.time_ns()
        client.mav.timesync_send(0, sent)
        reply = wait_for(client, "TIMESYNC", cond=lambda m: m.ts1 == sent)
        assert reply is not None
        expected = ap.boot.boot_ns(sent, 0.0)
        assert abs(reply.tc1 - expected) < 50e6  # answered within 50 ms
        assert abs(reply.tc1 / 1e9 - (500.0 + (sent - ap.flight_start_ns) / 1e9)) < 0.2
        st = wait_for(client, "SYSTEM_TIME")
        assert abs(st.time_unix_usec * 1000 - time.time_ns()) < 0.5e9


def test_every_command_is_acked() -> None:
    client, ap, _ = client_and_autopilot(refuse=("ATTITUDE_QUATERNION",))
    with ap:
        client.wait_heartbeat(timeout=5)
        ack = command(client, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        assert ack.result == M.MAV_RESULT_ACCEPTED
        assert wait_for(client, "AUTOPILOT_VERSION") is not None
        ack = command(client, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION)
        assert ack.result == M.MAV_RESULT_ACCEPTED
        home = wait_for(client, "HOME_POSITION")
        assert home is not None and abs(home.latitude / 1e7 - 43.72) < 0.01
        ack = command(client, M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1)
        assert ack.result == M.MAV_RESULT_ACCEPTED
        ack = command(client, M.MAV_CMD_SET_MESSAGE_INTERVAL,
                      M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, 20000)
        assert ack.result == M.MAV_RESULT_UNSUPPORTED  # this autopilot has no quaternion
        ack = command(client, M.MAV_CMD_NAV_TAKEOFF)
        assert ack.result == M.MAV_RESULT_UNSUPPORTED
        got = collect(client, 0.5)
        assert "ATTITUDE_QUATERNION" not in got and "ATTITUDE" in got


def test_attitude_follows_trajectory_with_injected_bias() -> None:
    clock = ScaledClock(speed=1.0)
    faults = Faults(attitude_bias_deg=(2.0, 0.0, 0.0))
    client, ap, traj = client_and_autopilot(clock=clock, faults=faults, boot_offset_s=10.0,
                                            drift_ppm=0.0)
    with ap:
        client.wait_heartbeat(timeout=5)
        got = collect(client, 1.0, {"ATTITUDE"})
    errs = []
    for _, msg in got["ATTITUDE"]:
        host_ns = ap.boot.host_ns(msg.time_boot_ms * 1_000_000)
        truth = traj.state(ap.flight_time_s(host_ns))
        roll, _, _ = matrix_to_euler(truth.R_ned_body)
        errs.append(math.degrees(msg.roll - roll))
    assert len(errs) > 30
    assert abs(np.median(errs) - 2.0) < 0.1


def test_faults_link_drop_loss_gnss_and_clock_jump() -> None:
    faults = Faults(link_drops=[(1.0, 1.0)], packet_loss=0.3, gnss_loss=[(2.5, 1.0)],
                    clock_jumps=[(3.8, 5.0)])
    client, ap, _ = client_and_autopilot(faults=faults)
    with ap:
        got = collect(client, 5.0, {"ATTITUDE", "GPS_RAW_INT"})
    att = [(t, m) for t, m in got["ATTITUDE"]]
    wall = np.array([t for t, _ in att])
    gaps = np.diff(wall)
    assert 0.9 < gaps.max() < 1.2, "a 1 s link drop shows as a 1 s silence"
    # 30 % loss: about 35 of the 50 per second arrive (over the 4 s the link is up)
    assert 0.55 < len(att) / (4.0 * 50) < 0.85
    fixes = [m.fix_type for _, m in got["GPS_RAW_INT"]]
    assert 1 in fixes and 6 in fixes, "GNSS loss shows as fix_type 1 between RTK fixes"
    boot = np.array([m.time_boot_ms for _, m in att]) / 1000.0
    jumps = np.diff(boot)
    assert jumps.max() > 4.5, "the injected 5 s clock jump shows in time_boot_ms"


def test_faster_than_real_time_and_tcp() -> None:
    scene, world, traj, frame = scene_trajectory()
    port = free_port(socket.SOCK_STREAM)
    clock = ScaledClock(speed=4.0)
    ap = EmulatedAutopilot(traj, f"tcpin:127.0.0.1:{port}", frame=frame, clock=clock,
                           drift_ppm=0.0)
    with ap:
        client = connect(f"tcp:127.0.0.1:{port}", source_system=1, source_component=100)
        got = collect(client, 2.0, {"ATTITUDE"})
        client.close()
    boot = np.array([m.time_boot_ms for _, m in got["ATTITUDE"]]) / 1000.0
    wall = np.array([t for t, _ in got["ATTITUDE"]])
    assert len(boot) > 50
    speed = (boot[-1] - boot[0]) / (wall[-1] - wall[0])
    assert 3.2 < speed < 4.8

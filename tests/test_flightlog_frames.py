"""`/tf` in the flight log: Foxglove can place the vehicle and the camera.

Read with the mcap package's reader and the mcap protobuf decoder (Foxglove's
own schemas, as stored in the file), not with wirescan's reader.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from conftest import CAL, MOUNT, T0_NS, capture_record, jpeg, write_full_log
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from capture.flightlog import FlightLogWriter, contract
from capture.rotations import quat_to_matrix


def transforms(path: Path) -> list:
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        out = []
        for schema, channel, _, msg in reader.iter_decoded_messages(topics=[contract.TOPIC_TF]):
            assert schema.name == "foxglove.FrameTransform" and schema.encoding == "protobuf"
            assert channel.message_encoding == "protobuf"
            out.append(msg)
        return out


def stamp(msg) -> int:
    return msg.timestamp.seconds * 10**9 + msg.timestamp.nanos


def pose(msg) -> tuple[np.ndarray, np.ndarray]:
    t, r = msg.translation, msg.rotation
    return np.array([t.x, t.y, t.z]), quat_to_matrix([r.x, r.y, r.z, r.w])


def test_enu_body_camera_chain_places_each_photo(tmp_path: Path) -> None:
    path = tmp_path / "tf.mcap"
    write_full_log(path, photos=3)
    tfs = transforms(path)
    static = [m for m in tfs if m.child_frame_id == "camera"]
    assert len(static) == 1 and static[0].parent_frame_id == "body"
    t_body_cam, R_body_cam = pose(static[0])
    assert np.allclose(t_body_cam, MOUNT.t_body_camera_m)
    assert np.allclose(R_body_cam, quat_to_matrix(MOUNT.q_body_camera_xyzw))
    body = [m for m in tfs if m.child_frame_id == "body"]
    assert all(m.parent_frame_id == "enu" for m in body)
    assert len(body) == 30 + 3  # every vehicle pose, every photo
    by_stamp = {stamp(m): m for m in body}
    for seq in range(3):
        s = T0_NS + seq * 10**9 + 500_000_000
        cap = capture_record(seq, s)
        p_enu_body, R_enu_body = pose(by_stamp[s])
        # composing enu->body with body->camera must give the photo's own prior
        p_cam = p_enu_body + R_enu_body @ t_body_cam
        R_cam = R_enu_body @ R_body_cam
        assert np.allclose(p_cam, cap.position_enu_m, atol=1e-9)
        assert np.allclose(R_cam, quat_to_matrix(cap.q_enu_camera_xyzw), atol=1e-9)
    vehicle = by_stamp[T0_NS + 100_000_000]  # a /vehicle/pose sample of the helper
    assert np.allclose(pose(vehicle)[0], (1.0, 2.0, 30.0))


def test_without_a_mount_the_photo_places_the_camera_directly(tmp_path: Path) -> None:
    path = tmp_path / "nomount.mcap"
    with FlightLogWriter(path) as w:
        w.write_calibration(CAL, T0_NS)
        w.write_photo(jpeg(0), capture_record(0, T0_NS), seq=0, stamp_ns=T0_NS)
    tfs = transforms(path)
    assert [(m.parent_frame_id, m.child_frame_id) for m in tfs] == [("enu", "camera")]
    p, R = pose(tfs[0])
    cap = capture_record(0, T0_NS)
    assert np.allclose(p, cap.position_enu_m)
    assert np.allclose(R, quat_to_matrix(cap.q_enu_camera_xyzw))

"""Photos SfM could not register keep their pose priors: their curves stay out of the
association when SfM placed enough photos (random-16: 13 of 24 registered, the priors
2.8 m / 0.6 deg off the model, every group mixed and no wire left)."""

from __future__ import annotations

import numpy as np

from capture.flightlog import CaptureRecord
from process.camera_model import CameraModel
from process.problem import Curve
from process.reconstruct import ProcessConfig, _prior_doubt_px, _registered_curves

CAMERA = CameraModel.simple(1200, 800, 1000.0)


def _curves(seqs: list[int]) -> list[Curve]:
    return [Curve(s, 0, np.zeros((3, 2)), np.ones((3, 3))) for s in seqs]


def _records(seqs: list[int]) -> dict[int, CaptureRecord]:
    return {s: CaptureRecord(seq=s, stamp_ns=s, position_enu_m=(0.0, 0.0, 0.0),
                             q_enu_camera_xyzw=(0.0, 0.0, 0.0, 1.0), attitude_sigma_deg=0.6)
            for s in seqs}


def test_unregistered_photos_stay_out_when_sfm_placed_enough() -> None:
    warnings: list[str] = []
    curves, doubt = _registered_curves(_curves([0, 1, 2, 3, 4]), {2, 3, 4}, 0.0,
                                       _records(range(5)), CAMERA, ProcessConfig(), warnings)
    assert sorted(c.seq for c in curves) == [2, 3, 4] and doubt == 0.0
    assert len(warnings) == 1 and "(0, 1)" in warnings[0]


def test_too_few_registered_photos_take_every_photo_with_the_priors_doubt() -> None:
    warnings: list[str] = []
    records = _records(range(5))
    curves, doubt = _registered_curves(_curves([0, 1, 2, 3, 4]), {3, 4}, 0.0, records,
                                       CAMERA, ProcessConfig(), warnings)
    assert len(curves) == 5 and not warnings
    assert doubt == _prior_doubt_px(records, CAMERA) > 0


def test_all_registered_or_no_sfm_changes_nothing() -> None:
    c = _curves([0, 1, 2])
    assert _registered_curves(c, {0, 1, 2}, 0.0, {}, CAMERA, ProcessConfig(), []) == (c, 0.0)
    assert _registered_curves(c, None, 7.0, {}, CAMERA, ProcessConfig(), []) == (c, 7.0)

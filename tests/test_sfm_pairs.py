"""SfM pairs chosen from the pose priors: neighbours along a corridor, every pair for a
few photos or when a prior is missing (no pycolmap: the choice alone)."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from capture.flightlog import Calibration, CaptureRecord
from process.sfm import SfmConfig, choose_pairs

CAL = Calibration(2400, 1800, (1900.0, 0, 1199.5, 0, 1900.0, 899.5, 0, 0, 1.0))


def _corridor(n: int, spacing_m: float = 12.0, seed: int = 0) -> dict[int, CaptureRecord]:
    """A pass along a line running east, 40 m south of it, looking north and 18 deg down,
    with a metre of GNSS noise and a degree of wobble."""
    rng = np.random.default_rng(seed)
    look = Rotation.from_euler("x", -90 - 18, degrees=True)  # camera z: north, tilted down
    out = {}
    for i in range(n):
        wobble = Rotation.from_rotvec(np.radians(rng.normal(0, 1.0, 3)))
        q = (wobble * look).as_quat()
        pos = (i * spacing_m + rng.normal(0, 1.0), -40 + rng.normal(0, 1.0), 32.0)
        out[i] = CaptureRecord(i, i, pos, tuple(q), (1.0, 1.0, 2.0), 1.0)
    return out


def test_corridor_pairs_are_neighbours_and_few() -> None:
    priors = _corridor(60)
    pairs, how = choose_pairs(list(priors), priors, CAL, SfmConfig())
    every = 60 * 59 // 2
    assert how == "spatial"
    assert len(pairs) < 0.15 * every, (len(pairs), every)  # issue 13: < 15 %
    gaps = np.array([b - a for a, b in pairs])
    # 4 on each side; the ends take no pairs twice as far (8 photos, 96 m)
    assert gaps.max() <= 5 and np.mean(gaps <= 4) > 0.9
    for i in range(59):  # each photo with its next ones: the chain holds
        assert (i, i + 1) in pairs and (i < 58) <= ((i, i + 2) in pairs)
    # doubling the photos doubles the pairs (linear along a corridor)
    half, _ = choose_pairs(list(range(30)), {i: priors[i] for i in range(30)}, CAL, SfmConfig())
    assert 1.8 <= len(pairs) / len(half) <= 2.2


def test_photos_looking_the_other_way_are_not_paired() -> None:
    priors = _corridor(20)
    r = priors[5]
    back = Rotation.from_euler("z", 180, degrees=True) * Rotation.from_quat(r.q_enu_camera_xyzw)
    priors[5] = CaptureRecord(5, 5, r.position_enu_m, tuple(back.as_quat()), (1.0, 1.0, 2.0), 1.0)
    pairs, how = choose_pairs(list(priors), priors, CAL, SfmConfig())
    assert how == "spatial" and not [p for p in pairs if 5 in p]


def test_every_pair_for_a_few_photos_or_a_missing_prior() -> None:
    priors = _corridor(7)
    pairs, how = choose_pairs(list(priors), priors, CAL, SfmConfig())
    assert how == "exhaustive" and len(pairs) == 21
    priors = _corridor(40)
    del priors[17]
    pairs, how = choose_pairs(list(range(40)), priors, CAL, SfmConfig())
    assert how == "exhaustive" and len(pairs) == 40 * 39 // 2
    pairs, how = choose_pairs(list(range(40)), priors, CAL, SfmConfig(matching="sequential",
                                                                      sequential_overlap=3))
    assert how == "sequential" and len(pairs) == 37 * 3 + 2 + 1


def _walk(n: int, spacing_m: float, sigma_m: float, seed: int = 1) -> dict[int, CaptureRecord]:
    """A walk with a phone: photos ``spacing_m`` apart on a straight path, GNSS noise of
    ``sigma_m`` (stated as such) and no attitude (import's 180 deg, every axis alike)."""
    rng = np.random.default_rng(seed)
    out = {}
    for i in range(n):
        pos = (i * spacing_m + rng.normal(0, sigma_m), rng.normal(0, sigma_m), 0.0)
        out[i] = CaptureRecord(i, i, pos, (0.0, 0.0, 0.0, 1.0), (sigma_m, sigma_m, 1.5 * sigma_m),
                               180.0, extra={"no_attitude": True})
    return out


def test_neighbourhoods_widen_when_the_priors_cannot_order_the_photos() -> None:
    # lund's case: 7.5 m sigmas on photos ~5 m apart; the 8 nearest by the priors are not
    # the 8 nearest in truth, so every photo within 3 sigmas of the 8th is paired too
    sharp, _ = choose_pairs(list(range(29)), _walk(29, 5.0, 0.05), CAL, SfmConfig())
    vague_priors = _walk(29, 5.0, 7.5)
    vague, how = choose_pairs(list(range(29)), vague_priors, CAL, SfmConfig())
    assert how == "spatial" and len(sharp) < 0.5 * 406
    assert len(vague) > 1.5 * len(sharp), (len(vague), len(sharp))
    # the truth's 4 nearest on each side are all there although the priors shuffle them
    truth_pairs = {(a, b) for a in range(29) for b in range(a + 1, min(29, a + 5))}
    assert truth_pairs <= set(vague), sorted(truth_pairs - set(vague))[:5]


def test_an_unknown_attitude_does_not_exclude_pairs() -> None:
    priors = _walk(20, 12.0, 1.0)
    r = priors[5]  # its (meaningless) axis turned round: still paired, the attitude is unknown
    back = Rotation.from_euler("x", 180, degrees=True) * Rotation.from_quat(r.q_enu_camera_xyzw)
    priors[5] = CaptureRecord(5, 5, r.position_enu_m, tuple(back.as_quat()), r.position_sigma_m,
                              180.0, extra={"no_attitude": True})
    pairs, how = choose_pairs(list(priors), priors, CAL, SfmConfig())
    assert how == "spatial" and (4, 5) in pairs and (5, 6) in pairs

"""The wires' common azimuth that ``_drop_non_parallel`` judges each track against
(``process.track_checks.wires_azimuth``): the direction the evidence agrees on, which a
few clutter tracks must not tip (drone-3wire at 7 photos with the first span cut: a
3-photo clutter track cut in two pieces next to three 7-photo wires; the plain median
of the azimuths fell between wires and clutter and all three wires were dropped)."""

from __future__ import annotations

import numpy as np

from process.reconstruct import ProcessConfig
from process.track_checks import wires_azimuth

CFG = ProcessConfig()
LINE_RAD = 1.2  # the wires' true azimuth


def _deg_off(phi: float, ref: float = LINE_RAD) -> float:
    return abs(float(np.degrees(np.angle(np.exp(1j * (phi - ref))))))


def _fits(wires_deg, clutter_deg, clutter_photos):
    """(azimuth, residual px, height m, photos): 7-photo wires fitting to 1.2 px and
    clutter tracks fitting as well (a 2-3 photo track meets some plane and catenary)."""
    wires = [(LINE_RAD + np.radians(d), 1.2, 15.0, 7) for d in wires_deg]
    clutter = [(LINE_RAD + np.radians(d), 0.8, 12.0, n)
               for d, n in zip(clutter_deg, clutter_photos)]
    return wires + clutter


def test_clutter_tracks_do_not_tip_the_wires_direction() -> None:
    fits = _fits([0.0, 0.4, -0.3], [9.0, 11.0, 14.0], [3, 2, 2])
    plain = float(np.median([f[0] for f in fits]))
    # the plain median: between the wires and the clutter, every wire over the 2 deg
    assert all(_deg_off(f[0], plain) > CFG.max_azimuth_spread_deg for f in fits[:3])
    ref = wires_azimuth(fits, CFG)
    assert _deg_off(ref) <= 0.4
    assert all(_deg_off(f[0], ref) <= CFG.max_azimuth_spread_deg for f in fits[:3])
    assert all(_deg_off(f[0], ref) > CFG.max_azimuth_spread_deg for f in fits[3:])


def test_more_clutter_tracks_than_wires_still_give_the_wires_direction() -> None:
    """Four 3-photo clutter tracks scattered over 20 deg against two 6-photo wires: the
    clutter outnumbers the wires, but no two of its tracks agree within the 2 deg."""
    fits = [(LINE_RAD + np.radians(d), 1.0, 20.0, 6) for d in (0.2, -0.5)]
    fits += [(LINE_RAD + np.radians(d), 1.0, 20.0, 3) for d in (-12.0, 5.0, 9.0, 16.0)]
    assert _deg_off(wires_azimuth(fits, CFG)) <= 0.5


def test_tracks_that_cannot_be_wires_do_not_vote() -> None:
    """Tracks fitted under the ground, on it (road edges) or fitting no catenary are
    judged next, but they do not set the direction, however many photos they have."""
    fits = [(LINE_RAD + np.radians(d), 1.0, 20.0, 4) for d in (0.0, 0.5)]
    fits += [(LINE_RAD + np.radians(6.0), 1.0, -4.0, 12),  # under the ground: a mix
             (LINE_RAD + np.radians(6.5), 1.0, 0.3, 12),  # a road edge
             (LINE_RAD + np.radians(7.0), 14.0, 20.0, 12),  # no catenary fits it
             (LINE_RAD + np.radians(7.5), np.nan, 20.0, 12)]
    assert _deg_off(wires_azimuth(fits, CFG)) <= 0.5


def test_the_direction_of_a_lone_track_or_of_unchecked_tracks_is_their_own() -> None:
    lone = [(0.3, 9.0, 20.0, 5)]  # fits no catenary: still judged on its own azimuth
    assert abs(wires_azimuth(lone, CFG) - 0.3) < 1e-12
    pair = [(0.3, 1.0, 20.0, 2), (0.3 + np.radians(0.5), 1.0, 20.0, 2)]
    assert _deg_off(wires_azimuth(pair, CFG), 0.3) <= 0.5
    assert wires_azimuth([(np.nan, np.nan, None, 3)], CFG) == 0.0


def test_the_azimuth_wraps_around() -> None:
    """Azimuths either side of +-pi are one direction."""
    fits = [(np.pi - 0.002, 1.0, 20.0, 6), (-np.pi + 0.004, 1.0, 20.0, 6),
            (np.pi - 0.001, 1.0, 20.0, 6), (0.5, 1.0, 20.0, 3)]
    assert _deg_off(wires_azimuth(fits, CFG), np.pi) <= 0.3


def test_drop_non_parallel_keeps_three_wires_next_to_three_clutter_tracks() -> None:
    """Through ``_drop_non_parallel`` with real fits (tests/test_track_merge.py's
    geometry): three wires of a line seen in 9 photos or more, and three tracks of
    another line 12-16 deg off seen in 3 photos each. With the plain median of the six
    azimuths the reference falls between the two lines and every track is dropped."""
    from test_track_merge import N_PHOTOS, _problem, _track, _wire

    import process.track_checks as rc

    def turned(deg: float, z_m: float) -> np.ndarray:
        """A 60 m wire from (8, 20) turned ``deg`` off north, hanging 1 m."""
        pts = _wire(0.0, z_m, 0.0, 60.0, 1.0)
        a = np.radians(deg)
        return np.column_stack([8.0 + pts[:, 1] * np.sin(a), 20.0 + pts[:, 1] * np.cos(a),
                                pts[:, 2]])

    def run(reference) -> set[int]:
        rng = np.random.default_rng(7)
        wires = [_track(_wire(5.0, 20.0 + 2.5 * k), range(N_PHOTOS), k, rng)
                 for k in range(3)]
        clutter = [_track(turned(d, 14.0 + k), range(2 + 3 * k, 5 + 3 * k), 3 + k, rng)
                   for k, d in enumerate((12.0, 14.0, 16.0))]
        assert all(t.photos == 3 for t in clutter) and all(t.photos >= 9 for t in wires)
        problem = _problem()
        problem.tracks = wires + clutter
        problem.offsets0 = np.array([5.0] * 6)
        for t in problem.tracks:
            t.plane = t.group

        class Assoc:  # what _keep_tracks reads: each group's plane offset
            offsets = [5.0] * 6

        saved = rc.wires_azimuth
        rc.wires_azimuth = reference
        try:
            rc._drop_non_parallel(problem, Assoc(), None, CFG, [])
        finally:
            rc.wires_azimuth = saved
        return {t.group for t in problem.tracks}

    def plain_median(fits, cfg) -> float:
        return float(np.nanmedian([f[0] for f in fits]))

    assert run(wires_azimuth) == {0, 1, 2}
    assert not run(plain_median) & {0, 1, 2}

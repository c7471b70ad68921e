"""The start-up excursion's rules (stereo_vs/control/identification.py): away from the nearer
joint limit, inside the far one, and sized to the Kabsch fit's spread."""

import numpy as np
import pytest

from stereo_vs.control import identification as ident


def _params(direction=(1.0, 1.0, 1.0), amplitude=(0.1, 0.1, 0.1)):
    return ident.IdentificationParams(np.array(amplitude), np.array([0.8, 1.0, 1.2]),
                                      np.full(3, 1000.0), np.full(3, 100.0), np.array(direction))


def test_each_joint_moves_away_from_its_nearer_limit():
    lower, upper = np.radians([-180, -130, -145]), np.radians([180, 147.5, 145])
    q0 = np.radians([170.0, -120.0, 133.3])
    d = ident.direction_away_from_limits(q0, lower, upper)
    np.testing.assert_array_equal(d, [-1.0, 1.0, -1.0])
    p = _params(d)
    for tau in np.linspace(0.0, 3.0, 31):
        q = q0 + ident.posture_offset(p, tau)[0]
        # never closer to any limit than at the start
        assert np.all(np.minimum(q - lower, upper - q) >= np.minimum(q0 - lower, upper - q0)
                      - 1e-12)


def test_room_keeps_the_clearance_from_the_far_limit():
    room = ident.room_rad(np.radians([0.0, 130.0]), np.radians([-10.0, -130.0]),
                          np.radians([20.0, 147.5]), [1.0, -1.0], np.radians(15.0))
    np.testing.assert_allclose(np.degrees(room), [5.0, 245.0])


def test_a_bad_direction_is_refused():
    with pytest.raises(ValueError, match="direction"):
        _params(direction=(1.0, 0.5, 1.0))


def test_the_amplitudes_are_scaled_to_the_spread_and_capped_by_the_room():
    def marker(q):  # a planar 3-link arm's tip, 0.5 m links [m]
        a = np.cumsum(q)
        return 0.5 * np.array([np.cos(a).sum(), np.sin(a).sum(), 0.1 * q[2]])

    q0 = np.array([0.2, 0.5, 1.0])
    small = _params(amplitude=(0.01, 0.01, 0.01))
    assert ident.excursion_spread_m(small, marker, q0, 1.8, 0.03) < 0.01
    sized = ident.amplitude_for_spread(small, marker, q0, 0.02, 1.8, 0.03, np.full(3, 1.0),
                                       margin=1.5)
    assert ident.excursion_spread_m(sized, marker, q0, 1.8, 0.03) == pytest.approx(0.03, rel=0.02)
    capped = ident.amplitude_for_spread(small, marker, q0, 0.02, 1.8, 0.03,
                                        np.array([1.0, 1.0, 0.05]), margin=1.5)
    assert capped.amplitude_rad[2] <= 0.05
    assert ident.path_spread_m([[0, 0, 0], [1, 0, 0], [2, 0, 0]]) == pytest.approx(0.0, abs=1e-9)

"""Tracklet maths on hand-computed cases."""

import numpy as np
import pytest

from socnav_agents.social.tracklets import (
    OBSERVED_POINTS,
    PREDICTED_POINTS,
    TIME_STEP_S,
    TRACKLET_LENGTH,
    candidate_tracklets,
    cut_tracklets,
    extra_distance_ratio,
    finite_difference_velocities,
    normalize,
    segment_extra_distance_ratio,
    social_labels,
)


def test_constants():
    assert (TRACKLET_LENGTH, OBSERVED_POINTS, PREDICTED_POINTS, TIME_STEP_S) == (16, 11, 5, 0.25)


def test_backward_difference_velocities():
    positions = np.array([[0.0, 0.0], [0.25, 0.0], [0.25, 0.5], [0.0, 0.5]])
    v = finite_difference_velocities(positions, dt=0.25)
    # v_k = (p_k - p_{k-1}) / dt, and v_0 = v_1
    np.testing.assert_allclose(v, [[1, 0], [1, 0], [0, 2], [-1, 0]])
    np.testing.assert_array_equal(finite_difference_velocities(np.ones((1, 2))), [[0.0, 0.0]])


def test_cut_tracklets_non_overlapping_and_drops_remainder():
    t = np.arange(40)
    positions = np.stack([0.1 * t, 0.05 * t**2 / 10], axis=1)
    tracklets = cut_tracklets(positions, dt=0.25)
    assert tracklets.shape == (2, 16, 4)
    np.testing.assert_array_equal(tracklets[0, :, :2], positions[:16])
    np.testing.assert_array_equal(tracklets[1, :, :2], positions[16:32])
    # The second tracklet's first velocity comes from the point before it (whole-track diff).
    np.testing.assert_allclose(tracklets[1, 0, 2:], (positions[16] - positions[15]) / 0.25)
    np.testing.assert_allclose(tracklets[0, 0, 2:], tracklets[0, 1, 2:])
    assert cut_tracklets(positions[:15]).shape == (0, 16, 4)


def test_cut_tracklets_rejects_nan():
    positions = np.zeros((20, 2))
    positions[7, 1] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        cut_tracklets(positions)


def test_normalize_per_tracklet_and_idempotent():
    a = np.zeros((2, 16, 4))
    a[0, :, 0] = np.arange(16) + 5.0
    a[1, :, 1] = np.arange(16) - 3.0
    a[..., 2:] = 0.7
    n = normalize(a)
    np.testing.assert_array_equal(n[0, :, 0], np.arange(16))
    np.testing.assert_array_equal(n[1, :, 1], np.arange(16))
    np.testing.assert_array_equal(n[..., 2:], 0.7)  # velocities untouched
    np.testing.assert_array_equal(normalize(n), n)
    assert a[0, 0, 0] == 5.0  # input not modified


def test_candidate_tracklets_match_step_by_step_propagation():
    rng = np.random.default_rng(0)
    history = rng.normal(size=(14, 4))
    velocities = rng.normal(size=(80, 2))
    out = candidate_tracklets(history, velocities, dt=0.25)
    assert out.shape == (80, 16, 4)
    for a, v in enumerate(velocities):
        expected = list(history[-11:])
        p = history[-1, :2].copy()
        for _ in range(5):
            p = p + v * 0.25
            expected.append(np.concatenate([p, v]))
        np.testing.assert_allclose(out[a], np.array(expected), atol=1e-12)


def test_candidate_tracklets_needs_eleven_states():
    with pytest.raises(ValueError, match="needs 11"):
        candidate_tracklets(np.zeros((10, 4)), np.zeros((3, 2)))
    with pytest.raises(ValueError, match="NaN"):
        candidate_tracklets(np.full((11, 4), np.nan), np.zeros((3, 2)))


def test_extra_distance_ratio_hand_cases():
    straight = np.array([[0, 0], [1, 0], [2, 0]], float)
    right_angle = np.array([[0, 0], [3, 0], [3, 4]], float)  # straight 5, path 7
    back_and_forth = np.array([[0, 0], [1, 0], [0, 0]], float)  # straight 0, path 2
    rho = extra_distance_ratio(np.stack([straight, right_angle, back_and_forth]))
    np.testing.assert_allclose(rho, [1.0, 5 / 7, 0.0])
    # Works on (.., 16, 4) tracklets (velocity columns ignored).
    tracklet = np.zeros((16, 4))
    tracklet[:, 0] = np.arange(16)
    tracklet[:, 2:] = 99.0
    assert extra_distance_ratio(tracklet) == pytest.approx(1.0)


def test_stationary_tracklet_counts_as_social():
    still = np.zeros((16, 4))
    still[:, :2] = [2.0, 3.0]
    assert extra_distance_ratio(still) == 1.0
    assert social_labels(still[None])[0] == 1


def test_extra_distance_ratio_rejects_nan():
    points = np.zeros((16, 2))
    points[3] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        extra_distance_ratio(points)


def test_social_labels_threshold():
    base = np.zeros((3, 3, 2))
    base[:, 1, 0] = 3.0
    base[0, 2] = [3.0, 4.0]  # rho 5/7 < 0.9
    base[1, 2] = [6.0, 0.0]  # rho 1
    base[2, 2] = [3.0, 0.0]  # stays at (3, 0): path 3, straight 3 -> 1
    np.testing.assert_array_equal(social_labels(base), [0, 1, 1])
    assert social_labels(base, threshold=1.01).tolist() == [0, 0, 0]


def test_segment_extra_distance_ratio():
    path = np.array([[0, 0], [3, 0], [3, 4], [3, 8], [3, 4]], float)
    rho = segment_extra_distance_ratio(path, np.array([2, 4]))
    # segment 0: points 0..2 -> 5/7; segment 1: points 2..4 -> straight 0, path 8 -> 0
    np.testing.assert_allclose(rho, [5 / 7, 0.0])
    with pytest.raises(ValueError, match="increasing"):
        segment_extra_distance_ratio(path, np.array([3, 2]))

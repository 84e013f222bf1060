"""fill_gaps: short mocap gaps interpolated frame by frame, long ones refused (values by hand)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from learning.demonstration import fill_gaps
from motionmesh.errors import DemonstrationError


def _track(frames: int) -> np.ndarray:
    """(frames, 2, 3): marker a at (t, 10 t, -t), marker b fixed at (1, 2, 3); t the frame index."""
    t = np.arange(frames, dtype=float)
    out = np.empty((frames, 2, 3))
    out[:, 0] = np.stack([t, 10 * t, -t], axis=1)
    out[:, 1] = [1.0, 2.0, 3.0]
    return out


def _fill(x, rate_hz=10.0, max_gap_s=0.3):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        out = fill_gaps(x, rate_hz, ("a", "b"), "clip.bvh", max_gap_s=max_gap_s)
    return out, [str(w.message) for w in caught]


def test_a_gap_inside_is_linear_and_nothing_else_changes():
    x = _track(10)
    x[3:6, 0] = np.nan  # three frames of marker a: 0.3 s at 10 Hz, the longest allowed
    x[7, 0, 1] = np.inf  # one coordinate lost counts as the sample lost
    out, messages = _fill(x.copy())
    np.testing.assert_allclose(out, _track(10))  # a moves linearly, so the fill is exact
    assert messages == ["clip.bvh: interpolated mocap gaps in a (4 frames)"]


def test_gaps_at_the_ends_hold_the_nearest_sample():
    x = _track(6)
    x[:2, 0] = np.nan
    x[5, 1] = np.nan
    out, messages = _fill(x.copy())
    np.testing.assert_allclose(out[:2, 0], [[2.0, 20.0, -2.0]] * 2)
    np.testing.assert_allclose(out[2:, 0], _track(6)[2:, 0])
    np.testing.assert_allclose(out[:, 1], [[1.0, 2.0, 3.0]] * 6)
    assert messages == ["clip.bvh: interpolated mocap gaps in a (2 frames), b (1 frames)"]


def test_each_axis_is_interpolated_between_its_own_neighbours():
    x = np.zeros((5, 1, 3))
    x[0, 0] = [0.0, 4.0, -8.0]
    x[4, 0] = [4.0, 0.0, 8.0]
    x[1:4, 0] = np.nan
    with pytest.warns(UserWarning):
        out = fill_gaps(x, 10.0, ("a",), "clip.bvh", max_gap_s=0.3)
    np.testing.assert_allclose(out[:, 0], [[0, 4, -8], [1, 3, -4], [2, 2, 0], [3, 1, 4], [4, 0, 8]])


def test_the_input_is_not_modified_and_a_clean_clip_passes_silently():
    x = _track(5)
    x[2, 0] = np.nan
    _fill(x)
    assert np.isnan(x[2, 0]).all()
    out, messages = _fill(_track(5))
    np.testing.assert_array_equal(out, _track(5))
    assert messages == []


@pytest.mark.parametrize("rate_hz, max_gap_s, gap, ok", [
    (10.0, 0.3, 3, True), (10.0, 0.3, 4, False),  # 0.3 s at 10 Hz: 3 frames
    (200.0, 0.1, 20, True), (200.0, 0.1, 21, False),  # the default 0.1 s at 200 Hz: 20 frames
])
def test_the_longest_gap_is_max_gap_s_times_the_rate(rate_hz, max_gap_s, gap, ok):
    x = _track(40)
    x[5:5 + gap, 0] = np.nan
    x[30, 0] = np.nan  # a shorter gap later: the longest run decides
    if ok:
        out, _ = _fill(x, rate_hz, max_gap_s)
        np.testing.assert_allclose(out, _track(40))
    else:
        with pytest.raises(DemonstrationError) as exc:
            _fill(x, rate_hz, max_gap_s)
        assert str(exc.value) == (f"clip.bvh: trajectory 'a' has a gap of {gap} frames ({gap / rate_hz:.3f} s), "
                                  f"longer than the {max_gap_s:g} s that can be interpolated")


def test_the_default_allows_a_tenth_of_a_second():
    x = _track(60)
    x[10:30, 0] = np.nan  # 20 frames at 200 Hz
    with pytest.warns(UserWarning):
        np.testing.assert_allclose(fill_gaps(x, 200.0, ("a", "b"), "c"), _track(60))
    x[10:31, 0] = np.nan
    with pytest.raises(DemonstrationError, match=r"^c: trajectory 'a' has a gap of 21 frames"):
        fill_gaps(x, 200.0, ("a", "b"), "c")


def test_a_trajectory_with_no_valid_sample_is_refused():
    x = _track(4)
    x[:, 1] = np.nan
    with pytest.raises(DemonstrationError) as exc:
        _fill(x)
    assert str(exc.value) == "clip.bvh: trajectory 'b' has no valid sample"


def test_integer_positions_come_back_as_float():
    out = fill_gaps(np.arange(6).reshape(2, 1, 3), 10.0, ("a",), "c")
    assert out.dtype == np.float64
    np.testing.assert_array_equal(out, [[[0.0, 1.0, 2.0]], [[3.0, 4.0, 5.0]]])

"""bench/end_ratios.py's interior windows (what an end ratio is compared with), on hand-made profiles."""

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "bench"))
from end_ratios import interior_planes, interior_windows  # noqa: E402  (bench/end_ratios.py)


def test_interior_windows_are_as_deep_as_an_end_and_relative_to_the_interior_mean():
    """20 planes 1 m apart, end depth 3 m: the bottom zone (z <= 3) has 4 planes, the interior (3 < z < 16)
    12, so 3 windows of 4; capacities 1, 2, 3 per window (interior mean 2) give 0.5, 1, 1.5 exactly. The
    end planes' own values (100) take no part."""
    z = np.arange(20.0)
    capacity = np.full(20, 100.0)
    capacity[4:16] = np.repeat([1.0, 2.0, 3.0], 4)
    np.testing.assert_allclose(interior_planes(z, capacity, 3.0), np.repeat([0.5, 1.0, 1.5], 4), rtol=1e-15)
    windows = interior_windows(z, capacity, 3.0)
    np.testing.assert_allclose(windows, [0.5, 1.0, 1.5], rtol=1e-15)
    assert np.std(windows, ddof=1) == pytest.approx(0.5, rel=1e-15)


def test_an_interior_too_short_for_two_windows_is_refused():
    """Depth 8 m of 20 planes: 9 planes per end and 2 in the interior, less than two windows of 9."""
    with pytest.raises(ValueError, match="fewer than two interior windows of 9 planes"):
        interior_windows(np.arange(20.0), np.ones(20), 8.0)

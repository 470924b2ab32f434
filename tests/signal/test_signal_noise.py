"""The estimator's median is numpy's, number for number, NaN included."""

import numpy as np
import pytest

from softcontact.signal.noise import median


@pytest.mark.parametrize("n", [1, 2, 3, 4, 5, 10, 11, 999, 1000, 6001])
def test_median_equals_numpy_median(n):
    rng = np.random.default_rng(n)
    for a in (rng.normal(size=n), np.round(rng.normal(size=n), 1), np.ones(n)):
        assert median(a) == float(np.median(a))


def test_median_of_even_count_is_mean_of_the_two_middle_values():
    assert median(np.array([4.0, 1.0, 3.0, 2.0])) == 2.5


@pytest.mark.parametrize("where", [0, 3, 7])
def test_median_with_a_nan_is_nan(where):
    a = np.arange(8.0)
    a[where] = np.nan
    assert np.isnan(median(a))

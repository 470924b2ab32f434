"""The estimator's median is numpy's, number for number, NaN included."""

import numpy as np
import pytest

from softcontact.signal.noise import median


@pytest.mark.parametrize("few_values", [False, True])
@pytest.mark.parametrize("n", [1, 2, 3, 4, 5, 10, 11, 999, 1000, 6001])
def test_median_equals_numpy_median(n, few_values):
    rng = np.random.default_rng(n)
    for a in (rng.normal(size=n), np.round(rng.normal(size=n), 1), np.ones(n)):
        assert median(a, few_values=few_values) == float(np.median(a))


@pytest.mark.parametrize("t0", [0.0, 391.5, 3302.83144])
def test_median_of_a_fixed_rate_logs_steps_is_numpys(t0):
    # Float time stamps of a 1 kHz log: the steps take a handful of distinct values.
    steps = np.diff(t0 + np.arange(6000) * 1e-3)
    assert np.unique(steps).size <= 16
    assert median(steps, few_values=True) == float(np.median(steps)) == median(steps)


def test_median_of_even_count_is_mean_of_the_two_middle_values():
    assert median(np.array([4.0, 1.0, 3.0, 2.0])) == 2.5


@pytest.mark.parametrize("few_values", [False, True])
@pytest.mark.parametrize("where", [0, 3, 7])
def test_median_with_a_nan_is_nan(where, few_values):
    a = np.arange(8.0)
    a[where] = np.nan
    assert np.isnan(median(a, few_values=few_values))

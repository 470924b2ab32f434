"""Mutation fuzzing in the test suite: about 100 mutants per format (CSV, ROS 2
MCAP, JSON MCAP) through ``softcontact ingest``: no traceback, no warning, an exit code in
{0, 1, 3}, bounded time and no ``ok`` log whose data changed. ``make fuzz`` runs thousands."""

from __future__ import annotations

import pytest

from tests.fuzz.fuzz_run import fuzz
from tests.fuzz.mutate import FORMATS

N_PER_FORMAT = 100


@pytest.mark.parametrize("fmt", FORMATS)
def test_mutants(fmt):
    counts, bad = fuzz(fmt, N_PER_FORMAT, base_seed=10_000)
    assert bad == [], [(seed, o.faults, o.detail) for seed, o in bad[:5]]
    assert counts["max_s"] < 10
    # The mutants reach every outcome: some are read whole, some in part, some not at all.
    assert counts["partial"] > 0 and counts["failed"] + counts["none"] > 0

"""The shortcuts ingest takes on clean logs give what the general paths give: validation
from column extremes, the median step handed to the filter, a single finger's reused id
columns, hashing from the moment the file is read; and a bad cell in the middle of a log
still leaves nothing of it behind."""

from __future__ import annotations

import hashlib

import numpy as np
import pyarrow.parquet as pq
import pytest

from softcontact.ingest import read_log
from softcontact.ingest.commands import run_ingest
from softcontact.ingest.validate import validate_finger
from softcontact.io.stagefolder import partition_name
from softcontact.progress import NULL
from softcontact.signal.actuation import actuation_arrays
from tests.ingest.ingest_helpers import cfg, closing, write_csv


@pytest.mark.parametrize(
    ("column", "value"),
    [(0, np.nan), (1, np.inf), (1, -np.inf), (2, np.nan), (1, 5e3), (2, -2e9), (0, 1e12)],
)
@pytest.mark.parametrize("limit", [1e3, np.inf])
def test_validation_drops_what_the_masks_drop(column, value, limit):
    t, cur, phi = (np.array(a, dtype=np.float64) for a in closing(500))
    cols = [t, cur, phi]
    cols[column][[3, 250]] = value
    clean = validate_finger(
        *cols,
        np.arange(500) + 2,
        unit="line",
        min_samples=10,
        max_gap_s=1.0,
        max_abs_current_a=limit,
    )
    # Every value here is NaN, inf or beyond a range, but 5 kA under no current limit.
    dropped = 0 if (value == 5e3 and limit == np.inf) else 2
    assert len(clean.t_s) == 500 - dropped
    assert bool(clean.problems) == bool(dropped)
    if dropped:
        assert clean.problems[0].startswith("line 5: ")


def test_a_clean_log_passes_whole_with_its_median_step():
    t, cur, phi = closing(1000)
    clean = validate_finger(t, cur, phi, np.arange(1000), unit="line", min_samples=2, max_gap_s=1.0)
    assert clean.problems == () and len(clean.t_s) == 1000
    assert clean.median_step_s == float(np.median(np.diff(t)))


@pytest.mark.parametrize("jitter", [0.0, 2e-4])
def test_filter_with_the_median_step_given_is_the_same(jitter):
    t, cur, phi = closing(3000)
    t = t + np.random.default_rng(1).uniform(0, jitter, len(t)) * (np.arange(len(t)) % 2)
    own = actuation_arrays(t, cur, phi, cfg())
    given = actuation_arrays(t, cur, phi, cfg(), median_step_s=float(np.median(np.diff(t))))
    for name, values in own.items():
        assert np.array_equal(values, given[name]), name


def test_one_finger_column_reads_as_no_finger_column(tmp_path):
    t, cur, phi = closing(1500)
    c = cfg()
    plain = read_log(write_csv(tmp_path / "a.csv", t, cur, phi), c, log_id="x")
    named = read_log(
        write_csv(tmp_path / "b.csv", t, cur, phi, finger=c.finger.name), c, log_id="x"
    )
    (fa,), (fb,) = plain.fingers, named.fingers
    assert fa.status == fb.status == "ok"
    assert fa.samples.equals(fb.samples)


def test_on_read_is_called_once_when_the_file_is_read(tmp_path):
    t, cur, phi = closing(800)
    calls: list[int] = []
    lr = read_log(
        write_csv(tmp_path / "a.csv", t, cur, phi), cfg(), on_read=lambda: calls.append(1)
    )
    assert lr.status == "ok" and calls == [1]
    (tmp_path / "empty.csv").write_text("")
    assert read_log(tmp_path / "empty.csv", cfg(), on_read=lambda: calls.append(2)).status == (
        "failed"
    )
    assert calls == [1]


def test_a_bad_cell_mid_file_fails_the_log_and_leaves_no_samples(tmp_path):
    logs = tmp_path / "logs"
    logs.mkdir()
    t, cur, phi = closing(6000)
    good = write_csv(logs / "good.csv", t, cur, phi)
    bad = write_csv(logs / "bad.csv", t, cur, phi)
    lines = bad.read_text().splitlines()
    lines[3000] = lines[3000].replace(",", ",x", 1)
    bad.write_text("\n".join(lines) + "\n")
    out = tmp_path / "out"
    res = run_ingest([logs], cfg(), out, force=False, progress=NULL, warn=lambda m: None)
    assert res.exit_code == 3
    rows = {r["log_id"]: r for r in pq.read_table(out / "logs.parquet").to_pylist()}
    assert rows["bad"]["status"] == "failed" and "line 3001" in rows["bad"]["message"]
    assert rows["bad"]["sha256"] == hashlib.sha256(bad.read_bytes()).hexdigest()
    assert rows["good"]["sha256"] == hashlib.sha256(good.read_bytes()).hexdigest()
    assert not (out / "samples" / partition_name("bad")).exists()
    assert pq.read_table(out / "samples" / "good" / "part-0.parquet").num_rows == 6000


def _direction_by_loop(v, hi, lo):
    """The Schmitt trigger of motion_direction, one sample at a time (the reference)."""
    out, state = np.zeros(len(v), np.int8), 0
    for i, x in enumerate(v):
        code = 0 if abs(x) <= lo else 1 if x > hi else -1 if x < -hi else None
        if code is None:  # dead band: keep the state unless the velocity disagrees
            out[i] = 0 if state * x < 0 else state
        else:
            out[i] = state = code
    return out


@pytest.mark.parametrize("fraction", [0.5, 1.0, 0.1])
def test_motion_direction_is_the_schmitt_trigger(fraction):
    from softcontact.signal.actuation import motion_direction

    rng = np.random.default_rng(3)
    v = np.concatenate([rng.normal(0, 0.05, 3000), rng.normal(0.3, 0.2, 2000), [np.nan, -0.0]])
    v[rng.integers(0, len(v), 50)] *= -1
    got = motion_direction(v, rest_velocity_rad_s=0.05, release_fraction=fraction)
    assert got.dtype == np.int8
    assert np.array_equal(got, _direction_by_loop(v, 0.05, 0.05 * fraction))

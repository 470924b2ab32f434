"""`calibrate` on the independent engine's free closings: the lag within its reported SD.

A real finger's springs and preloads sit a few per cent off its datasheet, and with 5 mA of
current noise its three breakaways cannot be told apart, so calibrate fits one common
scale and takes the lag from the per-joint fit. That fit bends its breakaways into the
lag's rounding and reads the lag low (here 53–69 ms for 80 ms), beyond the SD of its own
covariance (6–8 ms); the reported SD must cover it. Four fingers drawn ±10 % by the
engine (Kelvin–Voigt joints, its own sensor), one free current ramp each, through the real
`calibrate` stage.
"""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from softcontact.config import load_pipeline
from softcontact.estimate.calibrate import run_calibrate
from tests.engine.contact_engine import ClosingSpec, Effects, Finger, simulate_closing

LAG_S = 0.08
EFFECTS = Effects(lag_s=LAG_S, noise_a=0.005, finger_spread=0.1)
SEEDS = (6, 7, 8, 9)


def _free_closing(args: tuple[int, str]) -> None:
    seed, folder = args
    rng = np.random.default_rng(seed)
    f = Finger.from_pipeline(load_pipeline(), tau=LAG_S).drawn(EFFECTS.finger_spread, rng)
    spec = ClosingSpec(f"free_{seed}", "ramp", seed=int(rng.integers(2**31)))
    simulate_closing(spec, f, EFFECTS, Path(folder))


@pytest.fixture(scope="module")
def lags(tmp_path_factory):
    out = tmp_path_factory.mktemp("calibrate_engine")
    with ProcessPoolExecutor(max_workers=2) as pool:
        list(pool.map(_free_closing, [(s, str(out)) for s in SEEDS]))
    cfg = load_pipeline()
    found = []
    for s in SEEDS:
        r = run_calibrate([out / f"free_{s}.csv"], cfg, out / f"cal_{s}.toml")
        assert r.exit_code == 0
        found.append(r.summary["values"]["lag_time_constant_s"])
    return found


def test_the_lag_of_scattered_fingers_in_noise_is_within_its_sd(lags):
    z = np.array([(v["value"] - LAG_S) / v["sd"] for v in lags])
    assert all(v["determined"] for v in lags), lags
    assert np.all(np.abs(z) <= 2.5), (z, lags)
    assert float(np.sqrt(np.mean(z**2))) <= 1.5, (z, lags)

"""`calibrate` on the independent engine's free closings: the lag within its reported SD,
and several closings' own friction currents.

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


FRICTION_EFFECTS = Effects(lag_s=LAG_S, noise_a=0.002, friction_spread=0.5)


def _free_closing_of_one_finger(args: tuple[int, str]) -> dict:
    k, folder = args
    f = Finger.from_pipeline(load_pipeline(), tau=LAG_S)
    spec = ClosingSpec(f"friction_{k}", "ramp", seed=100 + k)
    return simulate_closing(spec, f, FRICTION_EFFECTS, Path(folder))


def test_closings_whose_friction_differs_give_each_its_own_and_the_lag(tmp_path):
    """Three free closings of one engine finger (lag 80 ms) whose motor friction the engine
    draws ±50 % apart (18, 36 and 39 mA): each log's closing friction comes back within
    0.5 mA (measured: 0.1), and the lag within 2.5 of its SD (measured: 79 ± 2 ms). Fitted
    with one friction shared by the logs, their differences read as lag: it came out
    undetermined, the SDs inflated ×292^½."""
    with ProcessPoolExecutor(max_workers=2) as pool:
        rows = list(pool.map(_free_closing_of_one_finger, [(k, str(tmp_path)) for k in range(3)]))
    logs = [tmp_path / f"{r['log_id']}.csv" for r in rows]
    r = run_calibrate(logs, load_pipeline(), tmp_path / "cal.toml")
    assert r.exit_code == 0
    truth = [row["friction_current_a"] for row in rows]
    assert max(truth) - min(truth) > 0.005, truth  # the draw does differ
    fitted = [c for c, _ in r.summary["friction_per_log_a"]]
    assert np.allclose(fitted, truth, atol=0.0005), (fitted, truth)
    lag = r.summary["values"]["lag_time_constant_s"]
    assert lag["determined"], lag
    assert abs(lag["value"] - LAG_S) <= 2.5 * lag["sd"], lag

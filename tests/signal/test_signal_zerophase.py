"""The numpy Butterworth design and zero-phase filter against scipy's own butter/sosfiltfilt."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from scipy.signal import butter
from scipy.signal import sosfiltfilt as scipy_sosfiltfilt

from softcontact.signal.actuation import lowpass
from softcontact.signal.zerophase import butter_lowpass_sos, sosfiltfilt

#: Cutoffs as fractions of the sample rate: from 25 Hz at 5 kHz to just below Nyquist,
#: on both sides of fs/4 (where scipy pairs an odd order's zeros the other way round).
RATIOS = [0.005, 0.01, 0.025, 0.05, 0.1, 0.2, 0.24, 0.26, 0.3, 0.4, 0.45, 0.49]


def _signal(n: int, seed: int) -> np.ndarray:
    """A random walk with white noise on an offset: slow drift, steps and noise at once."""
    rng = np.random.default_rng(seed)
    return 3.0 + np.cumsum(rng.normal(size=n)) + rng.normal(size=n)


def _padlen(sos: np.ndarray, n: int) -> int:
    """The pad length lowpass asks for: scipy's default, shortened for short signals."""
    ntaps = 2 * len(sos) + 1 - min(int((sos[:, 2] == 0).sum()), int((sos[:, 5] == 0).sum()))
    return min(3 * ntaps, n - 1)


@pytest.mark.parametrize("order", range(1, 9))
@pytest.mark.parametrize("ratio", RATIOS)
def test_design_is_scipys(order, ratio):
    fs = 1000.0
    ours = butter_lowpass_sos(order, ratio * fs, fs)
    ref = butter(order, ratio * fs, btype="low", fs=fs, output="sos")
    assert ours.shape == ref.shape
    np.testing.assert_allclose(ours, ref, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("order", range(1, 9))
@pytest.mark.parametrize("ratio", RATIOS)
def test_filter_is_scipys(order, ratio):
    sos = butter(order, ratio * 1000.0, btype="low", fs=1000.0, output="sos")
    x = _signal(5003, order)
    pad = _padlen(sos, x.size)
    ours = sosfiltfilt(sos, x, padlen=pad)
    ref = scipy_sosfiltfilt(sos, x, padlen=pad)
    assert np.max(np.abs(ours - ref)) <= 1e-12 * np.max(np.abs(x))


@pytest.mark.parametrize("n", [3, 4, 7, 12, 47, 48, 49, 96, 97, 200_001])
def test_any_length_and_block_boundary(n):
    # Lengths around the block size, shorter than the default pad, and a long log.
    sos = butter(2, 25.0, fs=1000.0, output="sos")
    x = _signal(n, n)
    pad = _padlen(sos, n)
    ref = scipy_sosfiltfilt(sos, x, padlen=pad)
    assert np.max(np.abs(sosfiltfilt(sos, x, padlen=pad) - ref)) <= 1e-12 * np.max(np.abs(x))


def test_low_cutoff_of_the_default_order():
    # The default order 2 down to a cutoff of 1/1000 of the sample rate (25 Hz at 25 kHz):
    # the two poles nearly merge at z = 1 and both recursions round more (scipy's direct
    # form by about 5e-13 of the signal's scale against extended precision, ours by 2e-12).
    for ratio in (0.001, 0.002):
        sos = butter(2, ratio * 1000.0, fs=1000.0, output="sos")
        x = _signal(20_000, 5)
        ref = scipy_sosfiltfilt(sos, x, padlen=9)
        assert np.max(np.abs(sosfiltfilt(sos, x, padlen=9) - ref)) <= 5e-12 * np.max(np.abs(x))


def test_lowpass_matches_scipy_on_uniform_and_jittered_samples():
    rng = np.random.default_rng(3)
    t = np.arange(20_000) / 1000.0
    x = _signal(t.size, 9)
    sos = butter(2, 25.0, fs=1000.0, output="sos")
    ref = scipy_sosfiltfilt(sos, x, padlen=_padlen(sos, x.size))
    got = lowpass(x, t_s=t, cutoff_hz=25.0, order=2)
    assert np.max(np.abs(got - ref)) <= 1e-12 * np.max(np.abs(x))
    # Jittered: resampled onto the median step, filtered there, interpolated back.
    tj = t + rng.uniform(-2e-4, 2e-4, t.size)
    tj[0] = 0.0
    dt = float(np.median(np.diff(tj)))
    grid = tj[0] + dt * np.arange(int(np.ceil((tj[-1] - tj[0]) / dt)) + 1)
    ref_j = np.interp(tj, grid, scipy_sosfiltfilt(sos_at(dt), np.interp(grid, tj, x), padlen=9))
    got_j = lowpass(x, t_s=tj, cutoff_hz=25.0, order=2)
    assert np.max(np.abs(got_j - ref_j)) <= 1e-12 * np.max(np.abs(x))


def sos_at(dt: float) -> np.ndarray:
    return butter(2, 25.0, fs=1.0 / dt, output="sos")


def test_bad_arguments():
    with pytest.raises(ValueError, match="between 0 and fs/2"):
        butter_lowpass_sos(2, 500.0, 1000.0)
    with pytest.raises(ValueError, match="at least 1"):
        butter_lowpass_sos(0, 25.0, 1000.0)
    with pytest.raises(ValueError, match="padlen"):
        sosfiltfilt(butter_lowpass_sos(2, 25.0, 1000.0), np.zeros(5), padlen=5)


def _scipy_signal_loaded_after(code: str) -> str:
    """The scipy.signal modules a fresh interpreter has loaded after running ``code``."""
    code += "import sys\nprint(sorted(m for m in sys.modules if m.startswith('scipy.signal')))\n"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return out.stdout.strip()


def test_ingest_path_does_not_import_scipy_signal():
    code = (
        "from softcontact.config import load_pipeline\n"
        "from softcontact.ingest import read_log\n"
        "from softcontact.ingest.commands import run_ingest\n"
        "from softcontact.signal.actuation import actuation_arrays\n"
        "import numpy as np\n"
        "t = np.arange(2000) / 1000.0\n"
        "actuation_arrays(t, np.full(t.size, 0.05), np.linspace(0, 5, t.size), load_pipeline())\n"
    )
    assert _scipy_signal_loaded_after(code) == "[]"


def test_estimate_path_of_a_lag_free_finger_does_not_import_scipy_signal():
    # Its import costs most of the estimate's start-up (each pool worker's too); only the
    # lag filter of a lagged finger needs it.
    code = (
        "from softcontact.config import load_pipeline\n"
        "from softcontact.estimate import EstimatorContext, estimate_finger\n"
        "from softcontact.estimate.commands import run_estimate\n"
        "from softcontact.signal.actuation import actuation_arrays\n"
        "from softcontact.sim.commands import simulate_closing\n"
        "cfg = load_pipeline()\n"
        "assert cfg.finger.lag_time_constant_s == 0\n"
        "log = simulate_closing(\n"
        "    cfg, link=7, fraction=0.5, ta_contact_nmm=17.0, radius_mm=8.0, seed=3)\n"
        "a = actuation_arrays(log.t_s, log.current_a, log.position_rad, cfg)\n"
        "est = estimate_finger(log.t_s, log.current_a, log.position_rad, a['ta_nmm'],\n"
        "    a['theta_a_rad'], a['direction'], ctx=EstimatorContext.from_pipeline(cfg))\n"
        "assert est.phalanx == 'DIP', est.phalanx\n"
    )
    assert _scipy_signal_loaded_after(code) == "[]"

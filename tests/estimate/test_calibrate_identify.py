"""`calibrate` recovers a known finger from simulated free closings, within its SDs.

The logs come from tests/estimate/calib_sim.py (per-joint Kelvin–Voigt lag stepped exactly,
independent of softcontact.sim), are read by the real ingest and identified by
softcontact.estimate.identify. Every determined value must lie within 3 SD of the truth and
within an absolute tolerance; undetermined ones must be flagged and left at nominal.
"""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np
import pytest

from softcontact.errors import InputError
from softcontact.estimate.identify import FreeFingerSpec, identify, prepare_log
from softcontact.ingest import load_log
from tests.estimate.calib_sim import CFG, ELASTIC, NAMES, Truth, simulate_free

SPEC = FreeFingerSpec.from_config(CFG)
SPRINGS = {"k_scale": {"MCP": 0.9, "PIP": 1.1}, "th0_scale": {"MCP": 1.1, "DIP": 0.9}}
CASES = {
    "nominal": (Truth(), {}),
    "springs": (Truth(**SPRINGS), {}),
    "eta": (Truth(eta=0.77), {}),
    "friction": (Truth(i_fc=0.030, i_fo=0.018), {}),
    "tau0": (Truth(tau=0.0), {}),
    "tau08": (Truth(tau=0.08), {}),
    "tau2": (Truth(tau=0.2, **SPRINGS), {}),
    "servo": (Truth(tau=0.08), {"drive": "servo"}),
    "closing_only": (Truth(tau=0.08), {"opening": False}),
}
TOL = {"eta": 0.02, "i_f": 0.002, "tau": 0.01, "k_rel": 0.12, "th0_rel": 0.12}


def _log(tmp: Path, name: str, truth: Truth, seed: int = 1, **kw):
    path = simulate_free(tmp / f"{name}.csv", truth, seed=seed, **kw)
    return prepare_log(name, load_log(path, CFG)["index"], CFG)


@functools.cache
def _identified(name: str, tmp: Path):
    truth, kw = CASES[name]
    return identify([_log(tmp, name, truth, **kw)], SPEC), truth


@pytest.fixture(scope="module")
def tmp(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("calib")


def assert_recovered(v, true: float, tol: float) -> None:
    assert v.determined, v
    err = v.value - true
    assert abs(err) <= 3.0 * v.sd, f"{v.value} vs {true}: {err / v.sd:+.1f} SD"
    assert abs(err) <= tol, f"{v.value} vs {true}"


def assert_finger(ident, truth: Truth, *, joints: bool) -> None:
    assert_recovered(ident.efficiency, truth.eta, TOL["eta"])
    assert_recovered(ident.friction_closing_a, truth.i_fc, TOL["i_f"])
    k, th0 = truth.k(), truth.th0()
    for n, j in zip(NAMES, ELASTIC, strict=True):
        assert_recovered(ident.stiffness[n], k[j], TOL["k_rel"] * k[j])
        assert_recovered(ident.preload[n], th0[j], TOL["th0_rel"] * th0[j])
    assert ident.mode == ("joints" if joints else "common")


def test_nominal_finger_common_scale_only(tmp):
    ident, truth = _identified("nominal", tmp)
    assert_finger(ident, truth, joints=False)
    assert_recovered(ident.friction_opening_a, truth.i_fo, TOL["i_f"])
    assert_recovered(ident.tau_s, 0.0, TOL["tau"])
    assert any("breakpoints too close" in u for u in ident.undetermined)


def test_springs_and_preloads_off_nominal_are_fitted_per_joint(tmp):
    """Every joint is determined. This finger has no lag; with the opening's return onto the
    stops left out, a lag of ~10 ms cannot be told from none: τ may be reported as not
    determined (left at its nominal 0, the truth), but nothing else."""
    ident, truth = _identified("springs", tmp)
    assert_finger(ident, truth, joints=True)
    assert all(note.startswith("lag τ") for note in ident.undetermined), ident.undetermined
    assert ident.tau_s.value == pytest.approx(truth.tau, abs=TOL["tau"])


def test_efficiency_off_by_ten_percent(tmp):
    ident, truth = _identified("eta", tmp)
    assert_finger(ident, truth, joints=False)
    assert ident.efficiency.value == pytest.approx(0.77, abs=0.005)


def test_friction_differs_by_direction(tmp):
    ident, truth = _identified("friction", tmp)
    assert_finger(ident, truth, joints=False)
    assert_recovered(ident.friction_opening_a, 0.018, TOL["i_f"])
    diff = ident.friction_closing_a.value - ident.friction_opening_a.value
    assert diff > 5 * np.hypot(ident.friction_closing_a.sd, ident.friction_opening_a.sd)


@pytest.mark.parametrize("name", ["tau0", "tau08", "tau2", "servo"])
def test_lag_time_constant(tmp, name):
    ident, truth = _identified(name, tmp)
    assert_finger(ident, truth, joints=name == "tau2")
    assert_recovered(ident.tau_s, truth.tau, TOL["tau"])
    assert_recovered(ident.friction_opening_a, truth.i_fo, TOL["i_f"])


def test_closing_only_leaves_the_opening_friction_at_nominal(tmp):
    ident, truth = _identified("closing_only", tmp)
    assert_finger(ident, truth, joints=False)
    v = ident.friction_opening_a
    assert not v.determined and v.value == CFG.actuator.opening_friction_current_a
    assert any("no log opens" in u for u in ident.undetermined)


def test_closing_without_hold_or_opening_leaves_the_lag_at_nominal(tmp):
    """A constant-speed closing only: the lag only shifts the curve, like friction and
    preload do, so τ cannot be told apart."""
    truth = Truth(tau=0.08)
    log = _log(tmp, "servo_short", truth, drive="servo", hold=0.0, opening=False)
    ident = identify([log], SPEC)
    assert not ident.tau_s.determined
    assert ident.tau_s.value == CFG.finger.lag_time_constant_s
    assert any("lag τ: not determined" in u for u in ident.undetermined)


def test_two_logs_are_fitted_jointly(tmp):
    truth = Truth(tau=0.08, eta=0.65, **SPRINGS)
    logs = [
        _log(tmp, "joint_ramp", truth, seed=3),
        _log(tmp, "joint_servo", truth, seed=4, drive="servo", speed=0.6),
    ]
    ident = identify(logs, SPEC)
    assert_finger(ident, truth, joints=True)
    assert_recovered(ident.tau_s, 0.08, TOL["tau"])
    assert len(ident.current_offset_a) == 2
    single = identify(logs[:1], SPEC)
    assert ident.efficiency.sd < single.efficiency.sd


def test_a_friction_that_varies_from_log_to_log_is_fitted_per_log(tmp):
    """Three closings of one finger (lag 80 ms) whose motor friction differs by ±40 %, as a
    real motor's does from closing to closing. Fitted with one shared friction, the
    difference stays in the residual and reads as lag (τ was then not determined, its SD
    inflated ×750). Per log, each log's friction comes back, and the lag with it."""
    frictions = [(0.016, 0.017), (0.027, 0.026), (0.037, 0.036)]
    logs = []
    for k, (i_fc, i_fo) in enumerate(frictions):
        truth = Truth(tau=0.08, i_fc=i_fc, i_fo=i_fo)
        logs.append(_log(tmp, f"friction_log{k}", truth, seed=10 + k))
    ident = identify(logs, SPEC)
    assert_recovered(ident.tau_s, 0.08, TOL["tau"])
    assert_recovered(ident.efficiency, truth.eta, TOL["eta"])
    assert len(ident.friction_per_log_a) == 3
    for (c, o), (tc, to) in zip(ident.friction_per_log_a, frictions, strict=True):
        assert abs(c - tc) <= 0.001 and abs(o - to) <= 0.001, (c, o, tc, to)
    # The written value is the mean, its SD the standard error of the logs' scatter.
    mean_c = float(np.mean([c for c, _ in frictions]))
    assert_recovered(ident.friction_closing_a, mean_c, TOL["i_f"])
    spread = float(np.std([c for c, _ in ident.friction_per_log_a], ddof=1))
    assert ident.friction_closing_a.sd == pytest.approx(spread / np.sqrt(3), rel=0.05)


def test_a_log_without_its_opening_still_gets_its_own_closing_friction(tmp):
    """Of two closings (frictions 20 and 30 mA, lag 80 ms) one does not open: each keeps
    its own closing friction, and the opening one is shared (it comes from the log that
    opens). With one friction for both, the lag came out undetermined."""
    logs = [
        _log(tmp, f"half_open{k}", Truth(tau=0.08, i_fc=i_fc, i_fo=0.020), seed=30 + k, opening=op)
        for k, (i_fc, op) in enumerate([(0.020, True), (0.030, False)])
    ]
    ident = identify(logs, SPEC)
    (c0, o0), (c1, o1) = ident.friction_per_log_a
    assert abs(c0 - 0.020) <= 0.001 and abs(c1 - 0.030) <= 0.001, (c0, c1)
    assert o0 == o1
    assert_recovered(ident.friction_opening_a, 0.020, TOL["i_f"])
    assert_recovered(ident.tau_s, 0.08, TOL["tau"])


def test_logs_that_share_one_friction_give_it_back_per_log_alike(tmp):
    """Per-log friction costs two parameters a log: on logs that share one friction they
    agree with it within the tolerance, and one log alone keeps the shared fit."""
    truth = Truth(tau=0.08, i_fc=0.030, i_fo=0.022)
    logs = [_log(tmp, f"same_friction{k}", truth, seed=20 + k) for k in range(2)]
    ident = identify(logs, SPEC)
    assert_recovered(ident.friction_closing_a, 0.030, TOL["i_f"])
    assert_recovered(ident.friction_opening_a, 0.022, TOL["i_f"])
    for c, o in ident.friction_per_log_a:
        assert abs(c - 0.030) <= 0.001 and abs(o - 0.022) <= 0.001
    assert identify(logs[:1], SPEC).friction_per_log_a == ()


def test_a_closing_that_touches_something_is_refused(tmp):
    log = _log(tmp, "contact", Truth(), contact_at=16.0)
    with pytest.raises(InputError, match=r"touches something near T_a ≈ 1[56]"):
        identify([log], SPEC)


def test_a_finger_that_does_not_move_is_refused(tmp):
    path = simulate_free(tmp / "still.csv", Truth(), peak=0.5, rate=0.5, hold=0.5)
    with pytest.raises(InputError, match="does not move"):
        prepare_log("still", load_log(path, CFG)["index"], CFG)


def test_lag_of_fingers_whose_springs_scatter(tmp):
    """Six fingers whose springs and preloads are each drawn ±10 % around nominal, lag
    80 ms, 5 mA. The lag comes from the hold's creep, which neither the springs nor the
    current noise shape: within 3 SD and 5 ms (measured: 79.9–80.0 ms). From the whole free
    path it was 75–95 ms per joint; a common-scale fit left to find its own lag took the
    breakaways' scatter for lag rounding: 0–144 ms. The springs are fitted at the creep's
    τ: five fingers' breakaways are not separable there (one common scale), one finger's
    are, and its joints come out within 3 SD of their truth (measured: within 0.4 SD).
    Chosen with the whole path's τ, all six had been held to the common scale."""
    rng = np.random.default_rng(5)
    modes = []
    for d in range(6):
        ks = {n: float(rng.uniform(0.9, 1.1)) for n in NAMES}
        ts = {n: float(rng.uniform(0.9, 1.1)) for n in NAMES}
        truth = Truth(tau=0.08, k_scale=ks, th0_scale=ts)
        ident = identify([_log(tmp, f"scatter{d}", truth, seed=d, noise_a=0.005)], SPEC)
        modes.append(ident.mode)
        tau = ident.tau_s
        assert tau.determined and tau.note == "from the hold's creep", tau
        assert abs(tau.value - 0.08) <= min(3.0 * tau.sd, 0.005), (d, tau)
        if ident.mode == "joints":
            assert_finger(ident, truth, joints=True)
    assert "joints" in modes, modes


@pytest.mark.parametrize("fs", [1000.0, 200.0])
def test_no_lag_is_invented_for_undamped_fingers_whose_springs_scatter(tmp, fs):
    """Eight undamped fingers drawn ±10 % (2 mA), sampled at 1 kHz and at 200 Hz: the lag
    must come out not determined or within 3 SD and 25 ms of zero (measured: 7–20 ms), and
    the friction within its tolerance (not within 3 of its SDs: the common scale's misfit
    moves the opening friction by up to 0.5 mA at an SD of 0.07). A common scale whose τ
    was kept although its per-joint fit disagreed took the breakaways' scatter for lag:
    75–281 ms at 1 kHz on four of these fingers, with the friction 17.7–24.5 mA for 27
    (its hysteresis shared with the lag)."""
    rng = np.random.default_rng(11)
    for d in range(8):
        ks = {n: float(rng.uniform(0.9, 1.1)) for n in NAMES}
        ts = {n: float(rng.uniform(0.9, 1.1)) for n in NAMES}
        truth = Truth(tau=0.0, k_scale=ks, th0_scale=ts)
        ident = identify([_log(tmp, f"undamped{d}_{fs:.0f}", truth, seed=d, fs=fs)], SPEC)
        tau = ident.tau_s
        if tau.determined:
            assert abs(tau.value) <= min(3.0 * tau.sd, 0.025), (d, tau)
        else:
            assert tau.value == SPEC.tau_s, (d, tau)
        frictions = (ident.friction_closing_a, truth.i_fc), (ident.friction_opening_a, truth.i_fo)
        for v, true in frictions:
            assert v.determined and abs(v.value - true) <= TOL["i_f"], (d, v)

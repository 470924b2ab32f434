"""Robustness of contact detection and classification.

Every case has a known truth and asserts the physically right outcome: no false alarm on a
closing without contact, the contact found with the right phalanx where the physics allows
it, an honest status where it does not (``ambiguous``, a confidence below
``min_confidence``, ``too_short``, ``no_motion``) — never a confident wrong call — and the
contact instant within a stated tolerance. Seeds are fixed.

Sources of closings (see :mod:`tests.estimate.robust_helpers`): the simulator's physics
(noise-free, cached) with the sensor noise added here, the simulator itself where it samples
differently (rates, jitter, lag, clock origin), and hand-built motor traces from the model
for motions the simulator does not make (pauses, reversals, holds, stalls, partial logs).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from softcontact.model import tangent_stiffness
from tests.estimate.robust_helpers import (
    ACT,
    CFG,
    GAIN_NOMINAL,
    MODEL,
    PHALANX,
    TA_LIMIT_NOMINAL,
    THETA_23,
    Path,
    closing_knots,
    estimate,
    physics_log,
    ramp_trace,
    sensed,
    servo_trace,
    with_simulate,
)

STATUSES = {"ok", "ambiguous", "no_motion", "too_short", "bad_input", "kc_out_of_range"}
MIN_CONF = CFG.estimate.min_confidence
#: Preshaping tangent stiffness once every joint turns, N·mm/rad (docs/model.md §3: 5.52).
KT_MODEL = float(tangent_stiffness(MODEL, 20.0))
#: T_a offset of the motor's Coulomb friction, i_f·gain (3.24 N·mm nominal).
BAND = GAIN_NOMINAL * ACT.friction_current_a

# Simulated contacts (link, fraction, T_c in N·mm); radius 10 mm. DIP fractions far from
# the A/B boundary (0.6) so that A/B is decidable.
NONE = (None, None, None)
MCP = (1, 0.5, 16.0)
PIP5 = (5, 0.6, 17.0)
PIP6 = (6, 0.5, 18.0)
DIP_A = (7, 0.3, 17.5)
DIP_B = (7, 0.85, 19.0)
DRIVES = ("ramp", "servo")
#: Contact-instant tolerance for MCP contacts. Their stiffness jump is the smallest (9.7 vs
#: 5.5 N·mm/rad), so under a position servo (constant speed: no speed drop to time it by)
#: the change point is good to ~0.025 rad of θ_a, 60 ms at 0.4 rad/s.
TOL_MCP_S = 0.06


def _truth_phalanx(case) -> str | None:
    return PHALANX[case[0]] if case[0] else None


def _dip_ab(case) -> str | None:
    return None if case[0] != 7 else ("A" if case[1] < CFG.estimate.dip_ab_boundary else "B")


def assert_honest(e, phalanx: str | None, *, t_contact_s=None, tol_s=None) -> None:
    """What must hold in every case, however hard: a known status, no false alarm, no
    confident wrong phalanx, and (if the contact is found) its instant within ``tol_s``."""
    assert e.status in STATUSES, e.status
    if phalanx is None:
        assert not e.contact_detected, f"false alarm: {e.status} {e.phalanx} {e.message}"
        assert e.kc_measured_nmm_per_rad is None
        return
    if e.contact_detected and e.kc_measured_nmm_per_rad is not None:
        # A contact is a stiffness jump: K_c ≥ 1.76 K_t for every contact of this finger.
        assert e.kc_measured_nmm_per_rad > 1.1 * KT_MODEL, (
            f"contact reported without stiffening: {e.status}, K_c "
            f"{e.kc_measured_nmm_per_rad:.2f} N·mm/rad at {e.t_contact_s:.3f} s"
        )
    if e.contact_detected and e.status == "ok":
        assert e.phalanx == phalanx, (
            f"confident wrong call: {e.phalanx} (confidence {e.confidence:.2f}, "
            f"K_c {e.kc_measured_nmm_per_rad:.2f}) for a {phalanx} contact"
        )
        assert e.confidence >= MIN_CONF
    if e.contact_detected and tol_s is not None and t_contact_s is not None:
        assert abs(e.t_contact_s - t_contact_s) <= tol_s, (
            f"contact at {e.t_contact_s:.4f} s, truth {t_contact_s:.4f} s"
        )


def assert_right(e, case, *, t_contact_s=None, tol_s=None, ab=True) -> None:
    """The full right answer: found, status ok, right phalanx (and DIP A/B), on time."""
    ph = _truth_phalanx(case)
    assert_honest(e, ph, t_contact_s=t_contact_s, tol_s=tol_s)
    if ph is None:
        assert e.status == "ok"
        return
    assert e.contact_detected, f"contact missed: {e.status} {e.message}"
    assert e.status == "ok" or _friction_ambiguous_dip(e), f"{e.status}: {e.message}"
    assert e.phalanx == ph
    if ab:
        assert e.dip_position == _dip_ab(case)


def _friction_ambiguous_dip(e) -> bool:
    """A DIP position left ambiguous because the object's friction is not known: a sticking
    contact at A is as stiff as a sliding one further out, so with the default friction
    hypotheses (μ 0-0.6) a precisely measured position-B K_c keeps p(B) near 0.75. Still
    the right best guess, and more likely than not."""
    mus = CFG.estimate.friction_coefficients
    return (
        e.status == "ambiguous"
        and len(mus) > 1
        and e.message.startswith("DIP position")
        and max(e.p_dip_a, 1.0 - e.p_dip_a) > 0.5
    )


def _sim(case, drive, *, noise_a=0.002, seed=0, efficiency=None, est_cfg=CFG, **kw):
    log = physics_log(*case, drive, **kw)
    e = estimate(*sensed(log, noise_a=noise_a, seed=seed, efficiency=efficiency), cfg=est_cfg)
    return e, log.truth


def _lagged(lag_s):
    """The pipeline of a finger whose lag is known (as ``calibrate`` writes it)."""
    return CFG.replace(finger=dataclasses.replace(CFG.finger, lag_time_constant_s=lag_s))


# --------------------------------------------------------------------------------------
# Current noise
# --------------------------------------------------------------------------------------

ALL = [NONE, MCP, PIP5, PIP6, DIP_A, DIP_B]


@pytest.mark.parametrize("drive", DRIVES)
@pytest.mark.parametrize("case", ALL, ids=lambda c: f"link{c[0]}")
def test_noise_0p5ma_everything_right(drive, case):
    for seed in (0, 1):
        e, tr = _sim(case, drive, noise_a=0.0005, seed=seed)
        assert_right(e, case, t_contact_s=tr.t_contact_s, tol_s=0.02)


@pytest.mark.parametrize("drive", DRIVES)
def test_dip_b_confident_when_the_object_is_known_frictionless(drive):
    """The DIP A/B ambiguity above is the friction's: told that the contact slides
    (``friction_coefficients = [0]``), the same precise K_c gives a confident B."""
    est = dataclasses.replace(CFG.estimate, friction_coefficients=(0.0,), friction_prior=())
    e, _ = _sim(DIP_B, drive, noise_a=0.0005, est_cfg=CFG.replace(estimate=est))
    assert (e.status, e.dip_position) == ("ok", "B"), e.message
    assert e.p_dip_a < 0.05
    e_mu, _ = _sim(DIP_B, drive, noise_a=0.0005)
    assert e_mu.dip_position == "B" and e_mu.p_dip_a > e.p_dip_a


@pytest.mark.parametrize("drive", DRIVES)
@pytest.mark.parametrize("case", ALL, ids=lambda c: f"link{c[0]}")
def test_noise_2ma_default(drive, case):
    """Default noise: every contact found on time; PIP and DIP named (A/B too); the MCP,
    3 % from the PIP range in K_c, named or called ambiguous, never confidently wrong."""
    for seed in (0, 1, 2):
        e, tr = _sim(case, drive, noise_a=0.002, seed=seed)
        if case in (NONE, PIP5, PIP6, DIP_A, DIP_B):
            assert_right(e, case, t_contact_s=tr.t_contact_s, tol_s=0.03)
        else:
            assert e.contact_detected, f"{e.status} {e.message}"
            assert_honest(e, "MCP", t_contact_s=tr.t_contact_s, tol_s=TOL_MCP_S)


#: Contact-instant tolerance where a contact is at the edge of detectability (MCP and
#: link-5 contacts at 4–8 mA): the change point is good to ~0.1 rad of θ_a, 0.25 s.
TOL_WEAK_S = 0.25


@pytest.mark.parametrize("drive", DRIVES)
def test_noise_4ma_pip_and_dip_found_nothing_invented(drive):
    """At 4 mA the distal PIP link and the DIP are still found and named on time."""
    for seed in (0, 1, 2):
        for case in (NONE, PIP6, DIP_A, DIP_B):
            e, tr = _sim(case, drive, noise_a=0.004, seed=seed)
            assert_honest(e, _truth_phalanx(case), t_contact_s=tr.t_contact_s, tol_s=0.06)
            if case is not NONE:
                assert e.contact_detected, f"{case} seed {seed}: {e.status}"
                assert e.phalanx == _truth_phalanx(case)


@pytest.mark.parametrize("drive", DRIVES)
def test_noise_4ma_weak_contacts_found_honestly(drive):
    """MCP and proximal-PIP contacts at 4 mA: found (10/10 seeds in a trial), the phalanx
    named or called ambiguous, never a false certainty."""
    for seed in (0, 1, 2):
        for case in (MCP, PIP5):
            e, tr = _sim(case, drive, noise_a=0.004, seed=seed)
            assert e.contact_detected, f"{case} seed {seed}: {e.status}"
            assert_honest(e, _truth_phalanx(case), t_contact_s=tr.t_contact_s, tol_s=TOL_WEAK_S)


@pytest.mark.parametrize("drive", DRIVES)
def test_noise_8ma_dip_still_found(drive):
    """At 8 mA (≈1 N·mm of T_a per sample) DIP contacts (K_c ≥ 3× the preshaping
    stiffness) are still found, and named in all but at most one of six draws (that one
    flagged, never a confident wrong call); no closing without contact gets one."""
    named = 0
    for seed in (0, 1, 2):
        for case in (NONE, DIP_A, DIP_B):
            e, tr = _sim(case, drive, noise_a=0.008, seed=seed)
            assert_honest(e, _truth_phalanx(case), t_contact_s=tr.t_contact_s, tol_s=0.08)
            if case is not NONE:
                assert e.contact_detected, f"{case} seed {seed}: {e.status}"
                named += e.phalanx == "DIP"
    assert named >= 5


@pytest.mark.parametrize("drive", DRIVES)
def test_noise_8ma_pip_found_honestly(drive):
    """PIP contacts (K_c 1.8–3.5× the preshaping stiffness) at 8 mA: found, and named or
    called ambiguous (6–7 of 10 seeds named in a trial)."""
    for seed in (0, 1, 2):
        for case in (PIP5, PIP6):
            e, tr = _sim(case, drive, noise_a=0.008, seed=seed)
            assert e.contact_detected, f"{case} seed {seed}: {e.status}"
            assert_honest(e, "PIP", t_contact_s=tr.t_contact_s, tol_s=TOL_WEAK_S)


def test_noise_8ma_weak_mcp_found_over_the_long_preshaping_span():
    """An MCP contact near the base of a large object (link 1, the 1.76× jump) at 8 mA: the
    stiffness test over a 3 N·mm preshaping span finds it in 20 of 20 draws (the 1.5 N·mm
    span alone: 18), and still no free closing gets a contact."""
    log = physics_log(1, 0.45, 15.5, "ramp", radius_mm=21.0)
    free = physics_log(None, None, None, "ramp")
    short = CFG.replace(estimate=dataclasses.replace(CFG.estimate, detect_pre_window_nmm=1.5))
    found = {
        name: sum(
            estimate(*sensed(log, noise_a=0.008, seed=s), cfg=cfg).contact_detected
            for s in range(20)
        )
        for name, cfg in (("long", CFG), ("short", short))
    }
    assert found["long"] >= 19 and found["long"] > found["short"], found
    for s in range(10):
        assert not estimate(*sensed(free, noise_a=0.008, seed=s)).contact_detected


@pytest.mark.parametrize("drive", ["ramp", "servo"])
def test_noise_8ma_mcp_honest(drive):
    """The MCP's stiffness jump (1.76×) at 8 mA: missed or found, but never a false
    certainty or a contact without stiffening."""
    for seed in (0, 1, 2):
        e, tr = _sim(MCP, drive, noise_a=0.008, seed=seed)
        assert_honest(e, "MCP", t_contact_s=tr.t_contact_s, tol_s=TOL_WEAK_S)


# --------------------------------------------------------------------------------------
# Efficiency 10 % off (self-calibration)
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("efficiency", [0.63, 0.77])
@pytest.mark.parametrize("case", [NONE, MCP, PIP6, DIP_A, DIP_B], ids=lambda c: f"link{c[0]}")
def test_efficiency_10pct_off(efficiency, case):
    """The true η differs from the pipeline's 0.70 by 10 %. At the default noise the answer
    is right; at 0.5 mA (fit noise ≪ 10 %) the same log gives, after self-calibration, the
    same K_c as with the right η within 3 % (uncorrected it would be 10 % off)."""
    for seed in (0, 1):
        e, tr = _sim(case, "servo", seed=seed, efficiency=efficiency)
        if case is MCP:
            assert e.contact_detected
            assert_honest(e, "MCP", t_contact_s=tr.t_contact_s, tol_s=TOL_MCP_S)
        else:
            assert_right(e, case, t_contact_s=tr.t_contact_s, tol_s=0.03)
    if case is not NONE:
        e, _ = _sim(case, "servo", noise_a=0.0005, efficiency=efficiency)
        e0, _ = _sim(case, "servo", noise_a=0.0005)
        assert e.kc_measured_nmm_per_rad == pytest.approx(e0.kc_measured_nmm_per_rad, rel=0.03)


# --------------------------------------------------------------------------------------
# Sampling: rate, jitter, lag, clock origin
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("drive", DRIVES)
def test_sample_rate_5khz(drive):
    for case in (NONE, MCP, PIP5, DIP_A, DIP_B):
        e, tr = _sim(case, drive, seed=5, sample_rate_hz=5000.0)
        if case is MCP:
            assert e.contact_detected
            assert_honest(e, "MCP", t_contact_s=tr.t_contact_s, tol_s=TOL_MCP_S)
        else:
            assert_right(e, case, t_contact_s=tr.t_contact_s, tol_s=0.03)


@pytest.mark.parametrize("drive", DRIVES)
def test_sample_rate_100hz(drive):
    """Ten times fewer samples: the MCP's small stiffness jump may go unseen, the PIP's and
    DIP's may not; the instant is good to a few samples."""
    for case in (NONE, PIP5, DIP_A, DIP_B):
        e, tr = _sim(case, drive, seed=6, sample_rate_hz=100.0)
        assert_honest(e, _truth_phalanx(case), t_contact_s=tr.t_contact_s, tol_s=0.06)
        if case is not NONE:
            assert e.contact_detected, f"{case}: {e.status}"
            assert e.phalanx == _truth_phalanx(case)
    e, tr = _sim(MCP, drive, seed=6, sample_rate_hz=100.0)
    assert_honest(e, "MCP", t_contact_s=tr.t_contact_s, tol_s=0.06)


@pytest.mark.parametrize("drive", DRIVES)
def test_timing_jitter(drive):
    cfg = with_simulate(jitter_s=0.0003)  # 0.3 ms SD at 1 kHz (clipped to ±0.4 ms)
    for case in (NONE, PIP5, DIP_A, DIP_B):
        e, tr = _sim(case, drive, seed=7, sim_cfg=cfg)
        assert np.std(np.diff(physics_log(*case, drive, sim_cfg=cfg).t_s)) > 1e-4
        assert_right(e, case, t_contact_s=tr.t_contact_s, tol_s=0.03)


@pytest.mark.parametrize("lag_s", [0.02, 0.05, 0.2])
@pytest.mark.parametrize("drive", DRIVES)
def test_first_order_lag(drive, lag_s):
    """A damped finger (joint damping τ·k_j, contact when the lagged finger touches) with its
    lag known to the estimator: contacts found on time, the phalanx named."""
    for case in (NONE, PIP5, DIP_A, DIP_B):
        e, tr = _sim(case, drive, seed=8, lag_s=lag_s, est_cfg=_lagged(lag_s))
        assert_honest(e, _truth_phalanx(case), t_contact_s=tr.t_contact_s, tol_s=0.02)
        if case is not NONE:
            assert e.contact_detected, f"{case}: {e.status}"
            assert e.phalanx == _truth_phalanx(case)


@pytest.mark.parametrize("lag_s", [0.02, 0.05, 0.2])
@pytest.mark.parametrize("drive", DRIVES)
def test_first_order_lag_dip_position(drive, lag_s):
    """DIP contacts keep their position A/B under damping once the lag is known."""
    for case in (DIP_A, DIP_B):
        e, _ = _sim(case, drive, seed=8, lag_s=lag_s, est_cfg=_lagged(lag_s))
        assert e.phalanx == "DIP"
        assert e.dip_position == ("A" if case is DIP_A else "B"), (
            f"K_c {e.kc_measured_nmm_per_rad:.1f}"
        )


def test_epoch_time_origin():
    """UNIX-epoch clocks (≈1.7e9 s) lose no precision: the instant is in the log's clock."""
    for drive in DRIVES:
        for case in (NONE, PIP6, DIP_B):
            e, tr = _sim(case, drive, seed=9, time_origin="epoch")
            if case is not NONE:
                assert tr.t0_s > 1.6e9
            assert_right(e, case, t_contact_s=tr.t_contact_s, tol_s=0.03)


# --------------------------------------------------------------------------------------
# Hand-built motions: pauses, reversals (the friction current switching sign), holds,
# the current limit, the end of travel
# --------------------------------------------------------------------------------------

FREE = Path(None)
P_MCP = Path(1, 0.5, 16.0)
P_PIP = Path(5, 0.6, 17.0)
P_DIP = Path(7, 0.3, 17.5)
HAND_PATHS = {"none": FREE, "mcp": P_MCP, "pip": P_PIP, "dip": P_DIP}
THETA_END = 1.6  # rad: the servo's target with contact (T_a reaches the current limit)

#: Standstill and backward samples inside the closing (detect.py step 1 compensates the
#: friction with a constant forward sign over the whole closing) and the θ_a-on-time hinge
#: of the refinement (step 3, which takes a restart after a stop for a contact).
STANDSTILL = (
    "MCP contact (weak 1.76x stiffness jump) after a standstill or reversal under the servo: "
    "found on the right phalanx, but the instant lands 70-80 ms from the truth (tolerance "
    "60 ms): the restart, where friction returns, sits inside the pre-contact window"
)


def xfail_if(cond: bool, value, reason: str = STANDSTILL):
    """``value`` as a parameter, marked strict-xfail if ``cond``."""
    if cond:
        return pytest.param(*value, marks=pytest.mark.xfail(strict=True, reason=reason))
    return pytest.param(*value)


def _phalanx_of(path: Path) -> str | None:
    return PHALANX[path.link] if path.link else None


def _servo_end(path: Path) -> float:
    return THETA_23 if path.link is None else THETA_END


def _check_hand(e, lg, path, *, tol_s=None):
    ph = _phalanx_of(path)
    if tol_s is None:
        tol_s = TOL_MCP_S if ph == "MCP" else 0.03
    assert_honest(e, ph, t_contact_s=lg.t_contact_s, tol_s=tol_s)
    if ph is None:
        assert e.status == "ok"
    else:
        assert e.contact_detected, f"contact missed: {e.status} {e.message}"
        what = (
            f"{e.status} {e.phalanx} K_c {e.kc_measured_nmm_per_rad} "
            f"(model {lg.kc_nmm_per_rad:.2f}) {e.message}"
        )
        assert e.status in ("ok", "ambiguous"), what
        assert e.phalanx == ph, what


@pytest.mark.parametrize("name", list(HAND_PATHS))
def test_hand_built_baseline(name):
    """The hand-built traces themselves are estimable (the reference for the cases below)."""
    path = HAND_PATHS[name]
    lg = servo_trace(path, closing_knots(_servo_end(path)), ta_limit_nmm=TA_LIMIT_NOMINAL)
    _check_hand(lg.estimate(), lg, path)
    cmd_end = 23.0 + BAND
    lg = ramp_trace(path, [(0.5, 0.0), (cmd_end / 4.0, cmd_end), (0.5, cmd_end)])
    _check_hand(lg.estimate(), lg, path)


def _servo_with(path, *, at_rad, back_rad=0.0, hold_s=0.5, hold_friction="zero", seed=0):
    """Servo closing that stops at ``at_rad`` for ``hold_s``, optionally backs off by
    ``back_rad`` (the friction current switches sign twice), and closes on."""
    end = _servo_end(path)
    knots = [(0.5, 0.0), (at_rad / 0.4, at_rad), (hold_s, at_rad)]
    resume = at_rad
    if back_rad:
        resume = at_rad - back_rad
        knots += [(back_rad / 0.4, resume), (0.3, resume)]
    knots += [((end - resume) / 0.4, end), (0.5, end)]
    return servo_trace(
        path, knots, ta_limit_nmm=TA_LIMIT_NOMINAL, hold_friction=hold_friction, seed=seed
    )


#: θ_a of a stop before contact: every joint turns (T_a ≈ 14.7 N·mm), ≥ 1.2 N·mm before any
#: of the contacts here.
BEFORE_CONTACT_RAD = 0.6


def _after_contact_rad(path: Path) -> float:
    # 2.5 N·mm past the contact: after the K_c window (1.5 N·mm)
    th = path.theta_contact_rad + 2.5 / path.kc_nmm_per_rad if path.link else 1.3
    return min(th, 1.5)


@pytest.mark.parametrize(
    ("name", "hold_friction"),
    [xfail_if((n, h) == ("mcp", "zero"), (n, h)) for n in HAND_PATHS for h in ("zero", "keep")],
)
def test_servo_hold_before_contact(name, hold_friction):
    """The servo stops for 0.5 s at T_a ≈ 14.7 N·mm and resumes. While it stands still the
    current carries anywhere between no friction (``zero``) and the kinetic friction of the
    last motion (``keep``): the standstill says nothing new about the finger's stiffness."""
    path = HAND_PATHS[name]
    lg = _servo_with(path, at_rad=BEFORE_CONTACT_RAD, hold_friction=hold_friction)
    _check_hand(lg.estimate(), lg, path)


@pytest.mark.parametrize("hold_friction", ["zero", "keep"])
@pytest.mark.parametrize("name", ["mcp", "pip", "dip"])
def test_servo_hold_after_contact(name, hold_friction):
    """A stop 2.5 N·mm after contact leaves the contact and its K_c window untouched."""
    path = HAND_PATHS[name]
    lg = _servo_with(path, at_rad=_after_contact_rad(path), hold_friction=hold_friction)
    _check_hand(lg.estimate(), lg, path)


@pytest.mark.parametrize("name", [xfail_if(n == "mcp", (n,)) for n in HAND_PATHS])
def test_servo_reversal_before_contact(name):
    """Pause, open 0.05 rad, close again, before contact: the friction current flips sign
    twice (a 2·i_f = 54 mA swing, 6.5 N·mm of apparent T_a)."""
    path = HAND_PATHS[name]
    lg = _servo_with(path, at_rad=BEFORE_CONTACT_RAD, back_rad=0.05, hold_s=0.3)
    _check_hand(lg.estimate(), lg, path)


@pytest.mark.parametrize("name", ["mcp", "pip", "dip"])
def test_servo_reversal_after_contact(name):
    path = HAND_PATHS[name]
    lg = _servo_with(path, at_rad=_after_contact_rad(path), back_rad=0.05, hold_s=0.3)
    _check_hand(lg.estimate(), lg, path)


def _ramp_with(path, *, at_ta_nmm, back_nmm=0.0, pause_s=0.5, seed=0):
    """Current-driven closing whose command stops at T_a = ``at_ta_nmm`` for ``pause_s``,
    optionally drops until the finger opens by ``back_nmm`` of T_a (the command must fall
    through the whole friction band first), and rises to T_a = 23 N·mm."""
    rate = 4.0
    top = 23.0 + BAND
    c1 = at_ta_nmm + BAND
    knots = [(0.5, 0.0), (c1 / rate, c1), (pause_s, c1)]
    c = c1
    if back_nmm:
        c = c1 - 2.0 * BAND - back_nmm
        knots += [((c1 - c) / rate, c), (0.3, c)]
    knots += [((top - c) / rate, top), (0.5, top)]
    return ramp_trace(path, knots, seed=seed)


@pytest.mark.parametrize("name", list(HAND_PATHS))
def test_ramp_pause_before_contact(name):
    path = HAND_PATHS[name]
    lg = _ramp_with(path, at_ta_nmm=14.5)
    _check_hand(lg.estimate(), lg, path)


@pytest.mark.parametrize("name", list(HAND_PATHS))
def test_ramp_reversal_before_contact(name):
    """The current command drops by 2·i_f·gain + 0.5 N·mm: the finger opens by 0.5 N·mm
    (0.09 rad), the friction current flips sign, then the ramp closes it again."""
    path = HAND_PATHS[name]
    lg = _ramp_with(path, at_ta_nmm=14.5, back_nmm=0.5, pause_s=0.2)
    assert np.any(np.diff(lg.theta_a_rad) < 0)  # it really opens
    _check_hand(lg.estimate(), lg, path)


@pytest.mark.parametrize("name", ["mcp", "pip", "dip"])
def test_ramp_reversal_after_contact(name):
    path = HAND_PATHS[name]
    lg = _ramp_with(path, at_ta_nmm=path.ta_contact_nmm + 2.5, back_nmm=0.5, pause_s=0.2)
    _check_hand(lg.estimate(), lg, path)


@pytest.mark.parametrize("name", list(HAND_PATHS))
def test_stall_at_the_current_limit(name):
    """The servo's current limit at T_a = 21 N·mm: a free closing stalls there (no contact),
    a contact at 16–17.5 N·mm is found before it; a long stall adds nothing."""
    path = HAND_PATHS[name]
    for hold_s in (0.5, 3.0):
        lg = servo_trace(path, closing_knots(THETA_23, hold_s=hold_s), ta_limit_nmm=21.0)
        assert lg.ta_nmm.max() == pytest.approx(21.0)
        _check_hand(lg.estimate(), lg, path)


@pytest.mark.parametrize("link", [6, 7])
def test_stall_just_after_contact_is_too_short(link):
    """Contact at 20 N·mm and the current limit 1 N·mm above it, then a 2 s stall: no K_c
    window — ``too_short``, not a guess. With only 0.6 N·mm before the stall the contact
    may also go unreported, but no phalanx may be named."""
    path = Path(link, 0.5, 20.0)
    lg = servo_trace(path, closing_knots(THETA_23, hold_s=2.0), ta_limit_nmm=21.0)
    e = lg.estimate()
    assert e.status == "too_short", f"{e.status} {e.phalanx} {e.message}"
    assert e.phalanx is None
    assert e.kc_measured_nmm_per_rad is None
    lg = servo_trace(path, closing_knots(THETA_23, hold_s=2.0), ta_limit_nmm=20.6)
    e = lg.estimate()
    assert e.status in ("too_short", "ok"), e.status
    assert e.phalanx is None
    assert e.kc_measured_nmm_per_rad is None


@pytest.mark.parametrize("drive", DRIVES)
def test_end_of_travel_long_hold(drive):
    """A free closing ends in a 4 s hold at the end of its travel (the simulator's hold,
    where the friction current fades out): no contact."""
    cfg = with_simulate(hold_s=4.0)
    for seed in (0, 1):
        e, _ = _sim(NONE, drive, seed=seed, sim_cfg=cfg)
        assert_right(e, NONE)
    lg = servo_trace(FREE, closing_knots(THETA_23, hold_s=4.0), hold_friction="keep")
    assert_right(lg.estimate(), NONE)


# --------------------------------------------------------------------------------------
# Partial logs: no motion, opening only, starting mid-motion, very short
# --------------------------------------------------------------------------------------


def test_no_motion_at_all():
    rng = np.random.default_rng(11)
    t = 100.0 + np.arange(3000) * 1e-3
    cur = np.round((0.03 + rng.normal(0.0, 0.002, t.size)) / 0.001) * 0.001
    q = 2 * np.pi / ACT.counts_per_rev
    for pos in (np.full(t.size, 7.0), 7.0 + q * rng.integers(0, 2, t.size)):  # ±1 count
        e = estimate(t, cur, pos)
        assert e.status == "no_motion"
        assert not e.contact_detected
        assert set(e.traces["segment"]) == {"rest"}


def test_tiny_motion_is_no_motion():
    """0.03 rad of θ_a (under ``min_motion_rad``): the finger twitched, it did not close."""
    lg = servo_trace(FREE, closing_knots(0.03))
    e = lg.estimate()
    assert e.status == "no_motion"
    assert not e.contact_detected


@pytest.mark.parametrize("name", ["none", "dip"])
def test_opening_only(name):
    """A log that starts closed (in contact or not) and only opens: nothing closes, so no
    contact may be reported."""
    path = HAND_PATHS[name]
    th = _servo_end(path)
    knots = [(0.001, th), (0.5, th), (th / 0.4, 0.0), (0.5, 0.0)]
    lg = servo_trace(path, knots).cut(2)
    e = lg.estimate()
    assert not e.contact_detected
    assert e.status in ("no_motion", "ok", "too_short")


@pytest.mark.parametrize("start_s", [0.8, 2.0])
@pytest.mark.parametrize("name", list(HAND_PATHS))
def test_log_starts_mid_motion(name, start_s):
    """No rest at the start: the log begins while the servo closes (T_a ≈ 12 and ≈ 15
    N·mm). The θ_a zero is then unknown; the T_a scale and the stiffness jump are not."""
    path = HAND_PATHS[name]
    lg = servo_trace(path, closing_knots(_servo_end(path)), ta_limit_nmm=TA_LIMIT_NOMINAL)
    lg = lg.cut(int(start_s * 1000))
    _check_hand(lg.estimate(), lg, path)


def test_very_short_logs():
    lg = servo_trace(P_DIP, closing_knots(THETA_END), ta_limit_nmm=TA_LIMIT_NOMINAL)
    for n in (2, 5, 9):
        e = lg.cut(0, n).estimate()
        assert e.status == "bad_input"
        assert not e.contact_detected
    for n in (10, 30, 400):  # rest only
        e = lg.cut(0, n).estimate()
        assert e.status == "no_motion"
        assert not e.contact_detected


def test_closing_cut_before_every_joint_turns():
    """Cut at T_a ≈ 12.5 N·mm (only the flexures and barely the elastic joints moved)."""
    lg = servo_trace(P_DIP, closing_knots(THETA_END), ta_limit_nmm=TA_LIMIT_NOMINAL)
    stop = int(np.argmax(lg.ta_nmm > 12.5))
    e = lg.cut(0, stop).estimate()
    assert not e.contact_detected
    assert e.status in ("too_short", "ok")


@pytest.mark.parametrize("after_nmm", [0.3, 1.0])
def test_cut_just_after_contact(after_nmm):
    """The log ends ``after_nmm`` past contact, short of the 1.5 N·mm K_c window:
    ``too_short`` (0.3 N·mm of stiffening may also go unreported), never a phalanx."""
    for path in (P_PIP, P_DIP):
        lg = servo_trace(path, closing_knots(THETA_END), ta_limit_nmm=TA_LIMIT_NOMINAL)
        stop = int(np.argmax(lg.ta_nmm > path.ta_contact_nmm + after_nmm))
        e = lg.cut(0, stop).estimate()
        allowed = ("too_short",) if after_nmm >= 1.0 else ("too_short", "ok")
        assert e.status in allowed, f"{e.status} {e.phalanx} {e.message}"
        assert e.phalanx is None
        assert e.kc_measured_nmm_per_rad is None


# --------------------------------------------------------------------------------------
# Where K_c cannot decide: next to a joint, and the DIP/PIP overlap above 22 N·mm
# --------------------------------------------------------------------------------------


def _servo_and_ramp(path, seed):
    lg_s = servo_trace(
        path,
        closing_knots(float(path.theta_of_ta(TA_LIMIT_NOMINAL + 1.0))),
        ta_limit_nmm=TA_LIMIT_NOMINAL,
        seed=seed,
    )
    top = path.ta_contact_nmm + 3.0 + BAND
    lg_r = ramp_trace(path, [(0.5, 0.0), (top / 4.0, top), (0.5, top)], seed=seed)
    return lg_s, lg_r


@pytest.mark.parametrize("ta_contact", [16.0, 18.0, 20.0])
def test_contact_next_to_the_pip_joint(ta_contact):
    """Link 5 at 0.05 of its length: K_c 10.6 N·mm/rad, 3 % above the MCP phalanx's range
    (9.70–10.30), inside the 4 % model uncertainty. The estimator must find the contact and
    say it cannot tell: low confidence or ``ambiguous``, never a confident MCP."""
    path = Path(5, 0.05, ta_contact)
    for seed in (0, 1, 2):
        for lg in _servo_and_ramp(path, seed):
            e = lg.estimate()
            assert e.contact_detected
            assert_honest(e, "PIP", t_contact_s=lg.t_contact_s, tol_s=0.05)


@pytest.mark.parametrize(("fraction", "ta_contact"), [(0.03, 22.5), (0.05, 22.8), (0.1, 23.0)])
def test_dip_pip_overlap_is_ambiguous(fraction, ta_contact):
    """Above ~22 N·mm a DIP contact near its joint has the K_c of a PIP contact (docs/model.md
    §5): ``ambiguous``, not a confident PIP."""
    path = Path(7, fraction, ta_contact)
    for seed in (0, 1):
        for lg in _servo_and_ramp(path, seed):
            e = lg.estimate()
            assert e.contact_detected
            assert e.status == "ambiguous", f"{e.status} {e.phalanx} {e.confidence:.2f}"
            # both keep a share of the posterior (the least measured: p_dip 0.048)
            assert e.p_pip > 0.02
            assert e.p_dip > 0.02
            assert_honest(e, "DIP", t_contact_s=lg.t_contact_s, tol_s=0.03)


# --------------------------------------------------------------------------------------
# Calibrated uncertainty
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "drive",
    [
        "ramp",
        pytest.param(
            "servo",
            marks=pytest.mark.xfail(
                strict=True,
                reason="known limit: under a position servo the weak MCP hinge is placed up "
                "to 0.2 s early in 4 of 16 draws and K_c reads up to 23 % low, beyond its SD "
                "(z RMS 1.56, max 4.2); the phalanx call stays MCP",
            ),
        ),
    ],
)
def test_kc_sd_covers_the_error_of_a_weak_hinge(drive):
    """An MCP contact barely stiffens the finger, so at 5 mA its instant is uncertain by a
    good part of the K_c window, and so is K_c. Its reported SD must cover the real error
    (against the model's K_c at the true contact): z-scores of about unit spread, none far
    out over 16 noise draws (measured: ramp RMS 0.91, max 1.9)."""
    z = []
    for seed in range(16):
        e, tr = _sim(MCP, drive, noise_a=0.005, seed=100 + seed)
        assert e.contact_detected, e.message
        z.append((e.kc_measured_nmm_per_rad - tr.kc_model_nmm_per_rad) / e.kc_sd_nmm_per_rad)
    z = np.asarray(z)
    assert np.sqrt(np.mean(z**2)) < 1.3, np.round(z, 2)
    assert np.max(np.abs(z)) < 3.5, np.round(z, 2)

"""The online estimator against the simulator's truth and the offline estimator's own code."""

from __future__ import annotations

import numpy as np
import pytest

from softcontact.errors import ConfigError, InputError
from softcontact.online import OnlineEstimator
from tests.estimate.robust_helpers import (
    ACT,
    GAIN_NOMINAL,
    TA_LIMIT_NOMINAL,
    Path,
    closing_knots,
    ramp_trace,
    servo_trace,
)
from tests.online.online_helpers import CFG, closing, kinds, offline, online

#: The friction band of a current-driven closing, N·mm.
BAND = GAIN_NOMINAL * ACT.friction_current_a
KNOWN = [(7, 0.8, "ramp"), (7, 0.4, "servo"), (6, 0.5, "ramp"), (7, 0.8, "servo")]


@pytest.mark.parametrize(("link", "fraction", "drive"), KNOWN)
def test_known_closing_contact_soon_after_the_true_instant(link, fraction, drive):
    """`contact` comes within 0.15 s of the simulator's contact instant and names it within
    10 ms; `classified` then gives the offline estimator's answer."""
    t, cur, phi, truth = closing(link, fraction, drive)
    events = online(t, cur, phi)
    assert kinds(events)[:2] == ["contact", "classified"], kinds(events)
    contact, cls = events[0], events[1]
    assert 0.0 <= contact.emitted_at_s - truth.t_contact_s <= 0.15
    assert abs(contact.data["t_s"] - truth.t_contact_s) <= 0.01
    assert cls.emitted_at_s >= contact.emitted_at_s
    (off,) = offline(t, cur, phi)
    assert off.contact_detected and cls.data["contact_detected"]
    assert cls.data["phalanx"] == off.phalanx == truth.phalanx
    assert cls.data["dip_position"] == off.dip_position
    assert cls.data["kc_measured_nmm_per_rad"] == pytest.approx(
        off.kc_measured_nmm_per_rad, rel=0.05
    )


def test_classified_before_the_closing_ends():
    """The class is known while the finger still closes, before θ_a's maximum: as soon as
    the longest K_c window the offline estimate may take is complete (5 N·mm for a DIP
    contact: 1.25 s of the ramp, to within 0.1 s, the time the filtered, noisy torque the
    estimator sees may take beyond the true one)."""
    t, cur, phi, truth = closing(7, 0.8, "ramp")
    cls = next(e for e in online(t, cur, phi) if e.kind == "classified")
    assert cls.emitted_at_s < t[int(np.argmax(phi))]
    window_s = CFG.estimate.kc_window_long_nmm / CFG.simulate.ramp_rate_nmm_per_s
    assert cls.emitted_at_s - truth.t_contact_s <= window_s + 0.1


@pytest.mark.parametrize("drive", ["ramp", "servo"])
def test_free_closing_no_event(drive):
    t, cur, phi, _ = closing(None, drive=drive)
    assert not offline(t, cur, phi)[0].contact_detected
    assert not {"contact", "classified"} & set(kinds(online(t, cur, phi)))


FREE = Path(link=None)


def test_ramp_pause_no_event():
    """A current ramp that stops for 0.5 s before resuming: the finger stands still, which
    is no stiffening."""
    top = 23.0 + BAND
    c1 = 15.0 + BAND
    lg = ramp_trace(
        FREE, [(0.5, 0.0), (c1 / 4.0, c1), (0.5, c1), ((top - c1) / 4.0, top), (0.5, top)]
    )
    assert not {"contact", "classified"} & set(kinds(online(lg.t_s, lg.current_a, lg.position_rad)))


def test_ramp_reversal_no_event():
    top, c1 = 23.0 + BAND, 15.0 + BAND
    c = c1 - 2.0 * BAND - 0.5
    knots = [(0.5, 0.0), (c1 / 4.0, c1), (0.2, c1), ((c1 - c) / 4.0, c), (0.3, c)]
    lg = ramp_trace(FREE, [*knots, ((top - c) / 4.0, top), (0.5, top)])
    assert np.any(np.diff(lg.theta_a_rad) < 0)
    assert not {"contact", "classified"} & set(kinds(online(lg.t_s, lg.current_a, lg.position_rad)))


@pytest.mark.parametrize("back_rad", [0.0, 0.05])
def test_servo_pause_and_reversal_no_event(back_rad):
    end = 1.3
    knots = [(0.5, 0.0), (0.6 / 0.4, 0.6), (0.3, 0.6)]
    resume = 0.6 - back_rad
    if back_rad:
        knots += [(back_rad / 0.4, resume), (0.3, resume)]
    knots += [((end - resume) / 0.4, end), (0.5, end)]
    lg = servo_trace(FREE, knots, ta_limit_nmm=TA_LIMIT_NOMINAL)
    assert not {"contact", "classified"} & set(kinds(online(lg.t_s, lg.current_a, lg.position_rad)))


def test_servo_hand_built_contact_found():
    """The hand-built servo trace of a DIP contact (independent of the simulator): the
    current alone shows it, and `contact` names the instant from the few tens of ms of
    torque after it that the test needed (within 15 ms); `classified`, with its K_c window,
    within 5 ms."""
    path = Path(link=7, fraction=0.8, ta_contact_nmm=17.0)
    lg = servo_trace(path, closing_knots(1.2), ta_limit_nmm=TA_LIMIT_NOMINAL)
    events = online(lg.t_s, lg.current_a, lg.position_rad)
    contact = next(e for e in events if e.kind == "contact")
    assert 0.0 <= contact.emitted_at_s - lg.t_contact_s <= 0.06
    assert abs(contact.data["t_s"] - lg.t_contact_s) <= 0.015
    cls = next(e for e in events if e.kind == "classified")
    assert cls.data["phalanx"] == "DIP"
    assert abs(cls.data["t_s"] - lg.t_contact_s) <= 0.005


@pytest.mark.parametrize(
    ("link", "drive"), [(7, "ramp"), (7, "servo"), (2, "ramp"), (None, "ramp")]
)
def test_any_chunking_same_events(link, drive):
    t, cur, phi, _ = closing(link, 0.4 if link == 7 else 0.5, drive)
    one = [e.to_dict() for e in online(t, cur, phi, chunk=1)]
    assert one == [e.to_dict() for e in online(t, cur, phi, chunk=7)]
    assert one == [e.to_dict() for e in online(t, cur, phi, chunk=1000)]


def test_released_when_the_finger_opens_and_several_closings():
    """Two closings in one stream (the second a copy of the first, shifted in time and
    opened in between): each gets its events and a release, as offline cuts them."""
    t, cur, phi, truth = closing(7, 0.8, "ramp")
    top = int(np.argmax(phi))
    # open back along the closing's path (reversed: the friction current flips), then the
    # same closing again from its rest
    back = slice(top, None, -1)
    step = float(t[1] - t[0])
    t1 = t[top] + step * np.arange(1, top + 2)
    t_all = np.r_[t[: top + 1], t1, t1[-1] + step + (t - t[0])]
    cur_all = np.r_[cur[: top + 1], cur[back] - 2.0 * ACT.friction_current_a, cur]
    phi_all = np.r_[phi[: top + 1], phi[back], phi]
    events = online(t_all, cur_all, phi_all)
    rel = [e for e in events if e.kind == "released"]
    assert len(rel) == 1 and rel[0].closing == 0
    assert [e.closing for e in events if e.kind == "contact"] == [0, 1]
    off = offline(t_all, cur_all, phi_all)
    assert len(off) == 2 and off[1].contact_detected
    cls = [e for e in events if e.kind == "classified"]
    assert cls[-1].data["phalanx"] == off[1].phalanx == truth.phalanx


def test_memory_bounded_over_a_long_rest():
    """Hours of rest keep only the last ``max_rest_s`` of samples."""
    on = OnlineEstimator(CFG)
    rng = np.random.default_rng(0)
    n = 200_000
    t = np.arange(n) * 1e-3
    on.update(t, rng.normal(0, 0.002, n), np.full(n, 5.0))
    assert len(on._buf) <= on.settings.max_rest_s * 1000 + 1100


def test_bad_input_one_message():
    on = OnlineEstimator(CFG)
    on.update([0.0, 0.001], [0.0, 0.0], [1.0, 1.0])
    with pytest.raises(InputError, match="sample 2: time does not increase"):
        on.update(0.0005, 0.0, 1.0)
    with pytest.raises(InputError, match="current_a is not finite"):
        on.update([0.01], [float("nan")], [1.0])
    with pytest.raises(ConfigError):
        OnlineEstimator(CFG.replace(joint_map=(), models=(CFG.finger,)), finger="thumb")


@pytest.mark.parametrize("seed", [100, 101])
def test_lagged_free_ramp_creeping_to_a_stop_no_event(seed):
    """A finger with a 40 ms lag (the pipeline knows it) creeps to a stop after a current
    ramp ends: its speed decays by e^(−t/τ) through every ratio a contact gives, but keeps
    decaying, which a contact's speed does not."""
    from dataclasses import replace

    from softcontact.sim.commands import simulate_closing

    cfg = CFG.replace(finger=replace(CFG.finger, lag_time_constant_s=0.04))
    s = simulate_closing(CFG, link=None, drive="ramp", lag_s=0.04, noise_a=0.002, seed=seed)
    on = OnlineEstimator(cfg)
    events = on.update(s.t_s, s.current_a, s.position_rad) + on.finish()
    assert not {"contact", "classified"} & set(kinds(events))


def test_lagged_ramp_contact_found():
    """The same lagged finger touching (DIP): `contact` once its speed has settled, a few
    lag times after the true instant."""
    from dataclasses import replace

    from softcontact.sim.commands import simulate_closing

    cfg = CFG.replace(finger=replace(CFG.finger, lag_time_constant_s=0.04))
    s = simulate_closing(
        CFG, link=7, fraction=0.8, ta_contact_nmm=17.0, radius_mm=8.0, drive="ramp",
        lag_s=0.04, noise_a=0.002, seed=3,
    )  # fmt: skip
    on = OnlineEstimator(cfg)
    events = on.update(s.t_s, s.current_a, s.position_rad) + on.finish()
    contact = next(e for e in events if e.kind == "contact")
    assert contact.data["trigger"] == "slowing"
    assert 0.0 <= contact.emitted_at_s - s.truth.t_contact_s <= 5 * 0.04


@pytest.mark.parametrize(("link", "fraction"), [(1, 0.5), (5, 0.5), (7, 0.8)])
@pytest.mark.parametrize("seed", [0, 1])
def test_ramp_contact_named_by_the_encoder(link, fraction, seed):
    """A current ramp's contact (hand-built, 5 mA of current noise): the finger slows at
    once, so `contact` comes within 40 ms and names the instant to a few samples from the
    encoder alone, however noisy the current."""
    top = 23.0 + BAND
    path = Path(link=link, fraction=fraction, ta_contact_nmm=17.0)
    lg = ramp_trace(path, [(0.5, 0.0), (top / 4.0, top), (0.5, top)], noise_a=0.005, seed=seed)
    contact = next(e for e in online(lg.t_s, lg.current_a, lg.position_rad) if e.kind == "contact")
    assert contact.data["trigger"] == "slowing"
    assert 0.0 <= contact.emitted_at_s - lg.t_contact_s <= 0.04
    assert abs(contact.data["t_s"] - lg.t_contact_s) <= 0.003

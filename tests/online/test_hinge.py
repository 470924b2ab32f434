"""The online trigger's hinge test against direct regression, noise alone, and known contacts."""

from __future__ import annotations

from statistics import NormalDist

import numpy as np
import pytest

from softcontact.online.detector import DetectorSettings
from softcontact.online.hinge import HingeScan, hinge_colour, hinge_z, threshold_z
from softcontact.sim.commands import simulate_closing
from tests.estimate.robust_helpers import (
    ACT,
    GAIN_NOMINAL,
    TA_LIMIT_NOMINAL,
    Path,
    closing_knots,
    ramp_trace,
    servo_trace,
)
from tests.online.online_helpers import CFG, kinds, online

S = DetectorSettings()
#: Samples per grid point at 1 kHz.
GRID = round(S.grid_s / 1e-3)
#: The free curve's tangent stiffness (docs/model.md §3), N·mm/rad.
KT = 5.52
Z_STAR = threshold_z(S.false_alarm_per_s, S.tests_per_s)


def _scan(theta: np.ndarray, ta: np.ndarray) -> HingeScan:
    h = HingeScan()
    for i, (x, y) in enumerate(zip(theta.tolist(), ta.tolist(), strict=True)):
        h.add(x, y, True)
        if i % GRID == 0:
            h.mark(i, x)
    return h


def test_hinge_z_is_the_regression_on_the_samples():
    """The prefix-sum scan gives, at every candidate, the z of the excess over the line
    fitted before it, computed directly from the samples."""
    rng = np.random.default_rng(1)
    theta = 1.0 + 0.0004 * np.arange(1200)
    ta = KT * theta + rng.normal(0.0, 0.6, theta.size)
    ta[900:] += 4.0 * (theta[900:] - theta[900])
    h = _scan(theta, ta)
    r0, lo, hi = 10, 150, h.size - 1
    z, k, excess = hinge_z(h.p, r0, lo, hi, 4)
    zs = []
    for kk in range(lo, hi - 4 + 1):
        a, b, c = h.index[r0] + 1, h.index[kk] + 1, h.index[hi] + 1
        x, y = theta[a:b], ta[a:b]
        slope, icpt = np.polyfit(x, y, 1)
        var = np.sum((y - icpt - slope * x) ** 2) / (x.size - 2)
        u = theta[b:c] - theta[h.index[kk]]
        e = ta[b:c] - icpt - slope * theta[b:c]
        sux = np.sum(u * (theta[b:c] - x.mean()))
        se2 = var * (u @ u + u.sum() ** 2 / x.size + sux**2 / np.sum((x - x.mean()) ** 2))
        zs.append((u @ e / np.sqrt(se2), (u @ e) / (u @ u) / slope))
    j = int(np.argmax([v[0] for v in zs]))
    assert z == pytest.approx(zs[j][0], rel=1e-6)
    assert k == lo + j
    assert excess == pytest.approx(zs[j][1], rel=1e-6)
    # The hinge put in at sample 900 passes; the line alone (before it) does not.
    assert z > Z_STAR and h.index[k] >= 900
    assert hinge_z(h.p, r0, lo, 900 // GRID, 4)[0] < Z_STAR


def _max_z(h: HingeScan, hi: int) -> tuple[float, int, int]:
    r0 = max(0, hi - round(S.hinge_window_s / S.grid_s) - round(S.reference_s / S.grid_s))
    lo = max(hi - round(S.hinge_window_s / S.grid_s), r0 + round(S.reference_min_s / S.grid_s))
    z, _, _ = hinge_z(h.p, r0, lo, hi, round(S.hinge_min_post_s / S.grid_s))
    return z, r0, lo


def test_white_noise_crosses_the_threshold_as_stated():
    """On a free line with white noise the scan's maximum, held for the grid points the
    detector needs, crosses z = 3.5 about as often as ``tests_per_s`` independent z-tests
    would (the rate that sets the threshold; within the Poisson scatter of 60 s), and never
    the threshold itself."""
    rng = np.random.default_rng(7)
    n = 60_000
    theta = 1.0 + 0.4e-3 * np.arange(n)
    ta = KT * theta + rng.normal(0.0, 0.005 * GAIN_NOMINAL, n)
    h = _scan(theta, ta)
    start = round((S.reference_min_s + S.hinge_window_s) / S.grid_s)
    z = np.array([_max_z(h, hi)[0] for hi in range(start, h.size)])
    held = np.lib.stride_tricks.sliding_window_view(z, S.hinge_persist).min(axis=1)
    crossings = int(np.sum((held[1:] > 3.5) & (held[:-1] <= 3.5)))
    stated = S.tests_per_s * (1.0 - NormalDist().cdf(3.5)) * held.size * S.grid_s
    assert 0.1 * stated <= crossings <= stated
    assert held.max() < Z_STAR


def test_coloured_noise_is_no_contact():
    """Current noise correlated over 50 ms (an Ornstein–Uhlenbeck process): its slow
    wander is no hinge. The white-noise z would pass the threshold; the long-run variance
    the reference's block means show takes it back below."""
    rng = np.random.default_rng(3)
    n, a = 20_000, np.exp(-1e-3 / 0.05)
    w = rng.normal(0.0, 0.005 * GAIN_NOMINAL * np.sqrt(1 - a * a), n)
    noise = np.empty(n)
    noise[0] = w[0]
    for i in range(1, n):
        noise[i] = a * noise[i - 1] + w[i]
    theta = 1.0 + 0.4e-3 * np.arange(n)
    h = _scan(theta, KT * theta + noise)
    start = round((S.reference_min_s + S.hinge_window_s) / S.grid_s)
    white, coloured = [], []
    for hi in range(start, h.size):
        z, r0, lo = _max_z(h, hi)
        white.append(z)
        coloured.append(z / np.sqrt(hinge_colour(h.p, r0, lo)))
    assert max(white) > Z_STAR
    assert max(coloured) < Z_STAR


NOISE = 0.005  # A: the heavy current noise the hinge test is for


@pytest.mark.parametrize("drive", ["ramp", "servo"])
@pytest.mark.parametrize("seed", [11, 12, 13])
def test_free_closing_in_5ma_no_event(drive, seed):
    s = simulate_closing(CFG, link=None, drive=drive, noise_a=NOISE, seed=seed)
    assert not {"contact", "classified"} & set(kinds(online(s.t_s, s.current_a, s.position_rad)))


FREE = Path(link=None)
BAND = GAIN_NOMINAL * ACT.friction_current_a


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_pauses_and_reversals_in_5ma_no_event(seed):
    """A servo that pauses and backs up, and a current ramp that pauses and reverses, in
    5 mA of noise: no stiffening."""
    knots = [(0.5, 0.0), (0.6 / 0.4, 0.6), (0.3, 0.6), (0.05 / 0.4, 0.55), (0.3, 0.55)]
    knots += [((1.3 - 0.55) / 0.4, 1.3), (0.5, 1.3)]
    lg = servo_trace(FREE, knots, ta_limit_nmm=TA_LIMIT_NOMINAL, noise_a=NOISE, seed=seed)
    assert not {"contact", "classified"} & set(kinds(online(lg.t_s, lg.current_a, lg.position_rad)))
    top, c1 = 23.0 + BAND, 15.0 + BAND
    c = c1 - 2.0 * BAND - 0.5
    ramp = [(0.5, 0.0), (c1 / 4.0, c1), (0.2, c1), ((c1 - c) / 4.0, c), (0.3, c)]
    lg = ramp_trace(FREE, [*ramp, ((top - c) / 4.0, top), (0.5, top)], noise_a=NOISE, seed=seed)
    assert not {"contact", "classified"} & set(kinds(online(lg.t_s, lg.current_a, lg.position_rad)))


def _expected_z(theta: np.ndarray, k: int, hi: int, kc: float) -> float:
    """E z of the hinge at the true contact sample ``k`` with samples up to ``hi``: the
    excess (K_c − K_t)·u over a reference of ``reference_s`` before it, in 5 mA of noise."""
    x = theta[max(0, k - round(S.reference_s / 1e-3)) : k]
    u = theta[k:hi] - theta[k]
    sux = np.sum(u * (theta[k:hi] - x.mean()))
    var = u @ u + u.sum() ** 2 / x.size + sux**2 / np.sum((x - x.mean()) ** 2)
    return (kc - KT) * (u @ u) / (NOISE * GAIN_NOMINAL * np.sqrt(var))


@pytest.mark.parametrize(("link", "fraction"), [(1, 0.5), (5, 0.5), (7, 0.4)])
@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_servo_contact_in_5ma_when_the_information_allows(link, fraction, seed):
    """A position servo's contact (hand-built, independent of the simulator) shows in the
    current alone. `contact` comes once the expected z of the true hinge has passed the
    threshold: not before it is 3 below (that would be chance), not after it is 3 above
    (plus the grid and the persistence), and its instant within what that z allows."""
    path = Path(link=link, fraction=fraction, ta_contact_nmm=17.0)
    lg = servo_trace(
        path, closing_knots(1.4), ta_limit_nmm=TA_LIMIT_NOMINAL, noise_a=NOISE, seed=seed
    )
    contact = next(e for e in online(lg.t_s, lg.current_a, lg.position_rad) if e.kind == "contact")
    k = int(np.searchsorted(lg.t_s, lg.t_contact_s))
    ez = np.array(
        [_expected_z(lg.theta_a_rad, k, k + m, path.kc_nmm_per_rad) for m in range(5, 600)]
    )
    early = (5 + int(np.argmax(ez > Z_STAR - 3.0))) * 1e-3
    late = (5 + int(np.argmax(ez > Z_STAR + 3.0))) * 1e-3 + (S.hinge_persist + 1) * S.grid_s
    latency = contact.emitted_at_s - lg.t_contact_s
    assert early <= latency <= late
    assert abs(contact.data["t_s"] - lg.t_contact_s) <= latency

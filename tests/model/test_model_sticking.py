"""The sticking (frictional) first-contact K_c held against independent facts.

References written here from scratch: surface-point kinematics from a hand-written forward
kinematics differentiated numerically, a constrained energy minimisation with the contact
point pinned (scipy SLSQP) differentiated in T_a, the contact force recovered from the
torque balance of that equilibrium, and hand-derived 2- and 3-joint fingers.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import minimize

from softcontact.config import load_pipeline
from softcontact.model import (
    FingerModel,
    breakaway_torques,
    contact_rates,
    contact_rates_sticking,
    gamma_row,
    joint_angles,
    kc_first_contact,
    kc_first_contact_friction,
    kc_first_contact_sticking,
    kc_sticking_kkt,
    sticking_friction_ratio,
    tangential_gamma_row,
)
from tests.model.model_helpers import RANDOM_CONTACT, preshape_reference, random_model

NOMINAL = FingerModel.from_config(load_pipeline().finger)
FRACS = (0.2, 0.4, 0.6, 0.8)


# --------------------------------------------------------------------------------------
# Independent references
# --------------------------------------------------------------------------------------


def surface_point(model: FingerModel, theta: np.ndarray, link: int, c: float) -> np.ndarray:
    """Palmar surface point at distance c on ``link``: open along +y, flexing toward +x."""
    alpha = np.cumsum(theta)
    p = np.zeros(2)
    for j in range(link - 1):
        p = p + model.link_length_mm[j] * np.array([np.sin(alpha[j]), np.cos(alpha[j])])
    a = alpha[link - 1]
    u = np.array([np.sin(a), np.cos(a)])
    n = np.array([np.cos(a), -np.sin(a)])
    return p + c * u + model.half_thickness_mm * n


def frame(theta: np.ndarray, link: int) -> tuple[np.ndarray, np.ndarray]:
    a = np.cumsum(theta)[link - 1]
    return np.array([np.sin(a), np.cos(a)]), np.array([np.cos(a), -np.sin(a)])


def point_jacobian(model: FingerModel, theta: np.ndarray, link: int, c: float) -> np.ndarray:
    """(2, n) ∂P/∂θ by central differences."""
    h = 1e-7
    cols = []
    for j in range(theta.size):
        e = np.zeros(theta.size)
        e[j] = h
        cols.append(
            (surface_point(model, theta + e, link, c) - surface_point(model, theta - e, link, c))
            / (2 * h)
        )
    return np.array(cols).T


def pinned_equilibrium(model: FingerModel, ta0: float, link: int, c: float, ta: float):
    """θ minimising spring energy − T_a·θ_a with the first-contact surface point pinned.

    Joints on their stop at ta0 stay there. Returns θ (n,) and the object's force on the
    finger at the contact, (f_n, f_t) along (−n, −u), from the torque balance.
    """
    theta0, moving = preshape_reference(model, ta0)
    idx = np.flatnonzero(moving)
    X, k, pre = model.transmission, model.stiffness_nmm_per_rad, model.preload_rad
    P0 = surface_point(model, theta0, link, c)

    def full(z):
        th = np.zeros(model.n_joints)
        th[idx] = z
        return th

    def energy(z):
        th = full(z)
        return float(0.5 * np.sum(k * (th + pre) ** 2) - ta * X @ th)

    def energy_grad(z):
        th = full(z)
        return (k * (th + pre) - ta * X)[idx]

    cons = {
        "type": "eq",
        "fun": lambda z: surface_point(model, full(z), link, c) - P0,
        "jac": lambda z: point_jacobian(model, full(z), link, c)[:, idx],
    }
    res = minimize(
        energy,
        theta0[idx],
        jac=energy_grad,
        constraints=[cons],
        method="SLSQP",
        options={"ftol": 1e-16, "maxiter": 500},
    )
    th = full(res.x)
    assert np.max(np.abs(surface_point(model, th, link, c) - P0)) < 1e-9
    # Torque balance on the moving joints: X T_a − K(θ+θ0) + J_Pᵀ F = 0, F the object's force.
    tau = (X * ta - k * (th + pre))[idx]
    J = point_jacobian(model, th, link, c)[:, idx]
    F = np.linalg.lstsq(J.T, -tau, rcond=None)[0]
    # stationarity (the minimiser may stop on its iteration limit at ftol 1e-16): the
    # spring/tendon torque left over is carried by a force at the pinned point
    assert np.linalg.norm(J.T @ F + tau) < 1e-7 * ta, res.message
    u, n = frame(th, link)
    return th, float(-F @ n), float(-F @ u)


def flexure_finger(r, k, L, h) -> FingerModel:
    n = len(r)
    return FingerModel(r, k, np.zeros(n), L, np.zeros(n, bool), ("MCP",) * n, half_thickness_mm=h)


# --------------------------------------------------------------------------------------
# Moment arms
# --------------------------------------------------------------------------------------


def test_moment_arm_rows_are_surface_point_motion() -> None:
    rng = np.random.default_rng(11)
    for _ in range(40):
        theta = rng.uniform(-0.2, 1.0, NOMINAL.n_joints)
        link = int(rng.integers(1, NOMINAL.n_joints + 1))
        c = rng.uniform(0, 1) * NOMINAL.link_length_mm[link - 1]
        J = point_jacobian(NOMINAL, theta, link, c)
        u, n = frame(theta, link)
        # the normal arm does not see the surface offset; the tangential one does
        np.testing.assert_allclose(gamma_row(NOMINAL, theta, link, c), n @ J, atol=1e-7)
        np.testing.assert_allclose(tangential_gamma_row(NOMINAL, theta, link, c), u @ J, atol=1e-7)


def test_tangential_row_open_finger_is_minus_half_thickness() -> None:
    # open finger: every link along +y, sin(α_i − α_j) = 0, so only the offset −h remains
    g = tangential_gamma_row(NOMINAL, np.zeros(7), 5, 3.0)
    np.testing.assert_allclose(g, [-4.0] * 5 + [0.0, 0.0])


# --------------------------------------------------------------------------------------
# Two formulations; sticking ≥ sliding
# --------------------------------------------------------------------------------------


@settings(max_examples=150, deadline=None)
@given(**RANDOM_CONTACT)
def test_closed_form_equals_kkt_and_is_stiffer(seed, n, ta_scale, frac, data) -> None:
    rng = np.random.default_rng(seed)
    model = random_model(rng, n, with_thickness=True)
    ta = ta_scale * max(float(breakaway_torques(model).max()), 1.0)
    link = data.draw(st.integers(1, n))
    c = frac * model.link_length_mm[link - 1]
    theta, moving = preshape_reference(model, ta)
    _, dfn, dft, kc = contact_rates_sticking(model, theta, moving & model.elastic, link, c)
    kc, dfn, dft = float(kc), float(dfn), float(dft)
    kc_ref, dfn_ref, dft_ref = kc_sticking_kkt(model, ta, link, c)
    sliding = float(kc_first_contact(model, ta, link, c))
    assert float(kc_first_contact_sticking(model, ta, link, c)) == kc
    if np.isinf(kc_ref) or kc_ref > 1e12:
        assert kc > 1e10
        return
    assert kc == pytest.approx(kc_ref, rel=1e-8)
    assert kc >= sliding * (1 - 1e-10)
    # the forces are determined whenever two independent rows act on the moving joints
    scale = abs(dfn_ref) + abs(dft_ref)
    assert dfn == pytest.approx(dfn_ref, rel=1e-6, abs=1e-9 * scale)
    assert dft == pytest.approx(dft_ref, rel=1e-6, abs=1e-9 * scale)


@pytest.mark.parametrize("ta", [5.0, 12.5, 16.0, 20.0, 24.0])
def test_sticking_stiffer_than_sliding_nominal_everywhere(ta: float) -> None:
    for link in range(1, 8):
        c = np.linspace(0.01, 1.0, 50) * NOMINAL.link_length_mm[link - 1]
        stick = kc_first_contact_sticking(NOMINAL, ta, link, c)
        slide = kc_first_contact(NOMINAL, ta, link, c)
        assert np.all(stick >= slide * (1 - 1e-12))
        if link == 1:  # both rows live on joint 1: the tangential one adds nothing
            np.testing.assert_allclose(stick, slide, rtol=1e-12)
            np.testing.assert_array_equal(sticking_friction_ratio(NOMINAL, ta, 1, c), 0.0)


def test_link1_sticking_equals_sliding_any_finger() -> None:
    rng = np.random.default_rng(5)
    for _ in range(30):
        model = random_model(rng, int(rng.integers(1, 7)), with_thickness=True)
        ta = rng.uniform(0.3, 2.0) * max(float(breakaway_torques(model).max()), 1.0)
        c = np.linspace(0.05, 1, 7) * model.link_length_mm[0]
        np.testing.assert_allclose(
            kc_first_contact_sticking(model, ta, 1, c), kc_first_contact(model, ta, 1, c)
        )


def test_broadcasting_like_kc_first_contact() -> None:
    ta = np.array([[14.0], [18.0], [22.0]])
    c = np.array([2.0, 6.0, 11.0, 20.0])
    got = kc_first_contact_sticking(NOMINAL, ta, 7, c)
    assert got.shape == kc_first_contact(NOMINAL, ta, 7, c).shape == (3, 4)
    for a in range(3):
        for b in range(4):
            assert got[a, b] == pytest.approx(kc_sticking_kkt(NOMINAL, ta[a, 0], 7, c[b])[0])
    assert sticking_friction_ratio(NOMINAL, ta, 7, c).shape == (3, 4)
    assert np.ndim(kc_first_contact_sticking(NOMINAL, 16.0, 5, 3.0)) == 0


# --------------------------------------------------------------------------------------
# Pinned-point energy minimisation, differentiated in T_a; force balance
# --------------------------------------------------------------------------------------

CASES = [
    (16.0, 2, 0.5),
    (16.0, 4, 0.8),
    (16.0, 5, 0.2),
    (18.0, 6, 0.6),
    (16.0, 7, 0.4),
    (20.0, 7, 0.8),
    (10.0, 5, 0.5),  # joints 1, 5, 7 on their stops
    (10.0, 6, 0.5),
    (20.0, 3, 0.3),
]


@pytest.mark.parametrize(("ta", "link", "frac"), CASES)
def test_kc_and_forces_match_pinned_energy_minimum(ta, link, frac) -> None:
    c = frac * NOMINAL.link_length_mm[link - 1]
    dT = 1e-2
    X = NOMINAL.transmission
    th_p, fn_p, ft_p = pinned_equilibrium(NOMINAL, ta, link, c, ta + dT)
    th_m, _, _ = pinned_equilibrium(NOMINAL, ta, link, c, ta - dT)
    kc_fd = 2 * dT / (X @ th_p - X @ th_m)
    assert float(kc_first_contact_sticking(NOMINAL, ta, link, c)) == pytest.approx(kc_fd, rel=1e-4)
    theta, moving = preshape_reference(NOMINAL, ta)
    _, dfn, dft, _ = contact_rates_sticking(NOMINAL, theta, moving & NOMINAL.elastic, link, c)
    assert fn_p > 0
    assert float(dfn) == pytest.approx(fn_p / dT, rel=1e-3)
    assert float(dft) == pytest.approx(ft_p / dT, rel=1e-3)
    ratio = float(sticking_friction_ratio(NOMINAL, ta, link, c))
    assert ratio == pytest.approx(abs(ft_p / fn_p), rel=1e-3)


# --------------------------------------------------------------------------------------
# Hand-derived small fingers
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("c", [3.0, 9.0, 15.0])
def test_two_joint_finger_by_hand(c: float) -> None:
    # Two flexures, contact on link 2: pinning a point of link 2 fixes both joints, so the
    # finger is rigid (K_c = +inf) and X dT = Γ df_n + Γ^t df_t is a 2×2 (Cramer's rule)
    # with Γ = (c + L1 cos θ2, c), Γ^t = (L1 sin θ2 − h, −h).
    r, k, L, h = [4.0, 3.0], [60.0, 40.0], [20.0, 15.0], 3.0
    m = flexure_finger(r, k, L, h)
    ta = 12.0
    X1, X2 = 1.0, 0.75
    th2 = X2 * ta / 40.0
    g1, g2 = c + 20.0 * np.cos(th2), c
    t1, t2 = 20.0 * np.sin(th2) - h, -h
    det = g1 * t2 - g2 * t1
    dfn = (X1 * t2 - X2 * t1) / det
    dft = (g1 * X2 - g2 * X1) / det
    theta = joint_angles(m, ta)
    dth, fn, ft, kc = contact_rates_sticking(m, theta, np.zeros(2, bool), 2, c)
    assert np.isinf(kc)
    np.testing.assert_allclose(dth, 0.0, atol=1e-15)
    assert float(fn) == pytest.approx(dfn, rel=1e-12)
    assert float(ft) == pytest.approx(dft, rel=1e-12)
    assert float(sticking_friction_ratio(m, ta, 2, c)) == pytest.approx(abs(dft / dfn))
    # contact on link 1: joint 1 locked, joint 2 free
    assert float(kc_first_contact_sticking(m, ta, 1, c)) == pytest.approx(40.0 / X2**2)


@pytest.mark.parametrize("c", [2.0, 8.0, 14.0])
def test_three_joint_finger_by_hand(c: float) -> None:
    # Three flexures. Link 3: the two constraints leave one motion, dθ ∝ w = Γ × Γ^t (3-D
    # cross product), so 1/K_c = (X·w)² / (wᵀKw). Link 2: joints 1, 2 locked, 1/K_c = X3²/k3.
    r, k, L, h = [5.0, 3.0, 2.5], [80.0, 50.0, 30.0], [18.0, 12.0, 15.0], 2.5
    m = flexure_finger(r, k, L, h)
    ta = 15.0
    X = np.array(r) / 5.0
    th = X * ta / np.array(k)
    a2, a3 = th[0] + th[1], th.sum()
    a1 = th[0]
    G = np.array(
        [c + L[0] * np.cos(a3 - a1) + L[1] * np.cos(a3 - a2), c + L[1] * np.cos(a3 - a2), c]
    )
    Gt = np.array(
        [L[0] * np.sin(a3 - a1) + L[1] * np.sin(a3 - a2) - h, L[1] * np.sin(a3 - a2) - h, -h]
    )
    w = np.cross(G, Gt)
    expected = (w @ np.diag(k) @ w) / (X @ w) ** 2
    assert float(kc_first_contact_sticking(m, ta, 3, c)) == pytest.approx(expected, rel=1e-10)
    assert float(kc_first_contact_sticking(m, ta, 2, c)) == pytest.approx(
        k[2] / X[2] ** 2, rel=1e-10
    )


# --------------------------------------------------------------------------------------
# Joints on their stops
# --------------------------------------------------------------------------------------


def test_single_compliant_joint_up_to_the_link_adds_nothing() -> None:
    # Below 12 N·mm joint 1 is on its stop: for a contact on link 2 only joint 2 turns up to
    # the link, both rows act through it alone, and sticking equals sliding (ratio 0).
    for ta in (5.0, 11.0):
        c = np.linspace(0.05, 1.0, 9) * 10.0
        np.testing.assert_allclose(
            kc_first_contact_sticking(NOMINAL, ta, 2, c), kc_first_contact(NOMINAL, ta, 2, c)
        )
        np.testing.assert_array_equal(sticking_friction_ratio(NOMINAL, ta, 2, c), 0.0)


def test_rigid_chain_below_every_breakaway() -> None:
    model = FingerModel(
        [5.0, 4.0],
        [10.0, 10.0],
        [1.0, 1.0],
        [20.0, 20.0],
        [True, True],
        ("MCP", "DIP"),
        half_thickness_mm=3.0,
    )
    assert np.isinf(kc_first_contact_sticking(model, 5.0, 2, 10.0))
    assert float(sticking_friction_ratio(model, 5.0, 2, 10.0)) == 0.0
    assert np.isinf(kc_sticking_kkt(model, 5.0, 2, 10.0)[0])


def test_stop_joints_do_not_move() -> None:
    theta, moving = preshape_reference(NOMINAL, 10.0)
    dth, _, _, _ = contact_rates_sticking(NOMINAL, theta, moving & NOMINAL.elastic, 6, 5.0)
    np.testing.assert_array_equal(dth[~moving], 0.0)
    assert np.all(np.isfinite(dth))


# --------------------------------------------------------------------------------------
# Coulomb friction: sliding ↔ slipping on the cone edge ↔ sticking
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("ta", "link", "frac"),
    [(16.0, 5, 0.4), (16.0, 7, 0.6), (20.0, 6, 0.2), (20.0, 3, 0.8), (20.0, 7, 0.4)],
)
def test_friction_interpolates_between_sliding_and_sticking(ta, link, frac) -> None:
    c = frac * NOMINAL.link_length_mm[link - 1]
    slide = float(kc_first_contact(NOMINAL, ta, link, c))
    stick = float(kc_first_contact_sticking(NOMINAL, ta, link, c))
    ratio = float(sticking_friction_ratio(NOMINAL, ta, link, c))
    assert float(kc_first_contact_friction(NOMINAL, ta, link, c, 0.0)) == pytest.approx(slide)
    assert float(kc_first_contact_friction(NOMINAL, ta, link, c, ratio * 1.01)) == stick
    assert float(kc_first_contact_friction(NOMINAL, ta, link, c, 50.0)) == stick
    # continuous where the contact starts to stick
    just_slip = float(kc_first_contact_friction(NOMINAL, ta, link, c, ratio * (1 - 1e-9)))
    assert just_slip == pytest.approx(stick, rel=1e-6)
    mus = np.linspace(0.0, ratio * 0.999, 30)
    kc = kc_first_contact_friction(NOMINAL, ta, link, c, mus)
    assert np.all(np.diff(kc) > 0)
    assert np.all((kc >= slide * (1 - 1e-12)) & (kc <= stick * (1 + 1e-12)))
    # friction opposes slip: the contact point slides along +u_i when the finger is pushed
    # back (f_t > 0), i.e. the slip velocity u·dP has the sign of the sticking df_t
    theta, moving = preshape_reference(NOMINAL, ta)
    _, _, dft, _ = contact_rates_sticking(NOMINAL, theta, moving & NOMINAL.elastic, link, c)
    mu = 0.5 * ratio
    s = np.sign(float(dft))
    C = np.where(moving, 1.0 / NOMINAL.stiffness_nmm_per_rad, 0.0)
    J = point_jacobian(NOMINAL, theta, link, c)
    u, n = frame(theta, link)
    Gn, Gt = n @ J, u @ J
    W = Gn + s * mu * Gt
    X = NOMINAL.transmission
    df = (Gn @ (C * X)) / (Gn @ (C * W))
    dth = C * (X - W * df)
    assert df > 0
    assert np.sign(Gt @ dth) == s
    assert float(kc_first_contact_friction(NOMINAL, ta, link, c, mu)) == pytest.approx(
        1.0 / (X @ dth), rel=1e-6
    )


def test_sliding_rates_unchanged_by_friction_module() -> None:
    # the frictionless rates still come from contact_rates (normal row only)
    theta, moving = preshape_reference(NOMINAL, 16.0)
    _, df, kc = contact_rates(NOMINAL, theta, moving & NOMINAL.elastic, 7, 8.0)
    assert float(kc) == pytest.approx(float(kc_first_contact_friction(NOMINAL, 16.0, 7, 8.0, 0.0)))
    assert float(df) > 0

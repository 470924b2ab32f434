"""Physics of the finger model held against independent facts (docs/model.md §3–5).

The references here are written from scratch in the test: forward kinematics and moment arms
from 2-D cross products, a KKT solve of the constrained linearised equilibrium, a nonlinear
constrained equilibrium solved with scipy and differentiated numerically, and hand-derived
stiffness formulas of a 3-joint toy finger.
"""

from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import fsolve

from softcontact.config import load_pipeline
from softcontact.model import (
    FingerModel,
    actuator_angle,
    breakaway_torques,
    contact_force,
    contact_forces,
    contact_rates,
    gamma_row,
    jacobian,
    joint_angles,
    joint_torque_imbalance,
    kc_at_configuration,
    kc_eq30,
    kc_first_contact,
    tangent_compliance,
    torque_from_actuator_angle,
)
from tests.model.model_helpers import RANDOM_CONTACT, preshape_reference, random_model

NOMINAL = FingerModel.from_config(load_pipeline().finger)


# --------------------------------------------------------------------------------------
# Independent references
# --------------------------------------------------------------------------------------


def fk(model: FingerModel, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Joint positions (n+1, 2) and absolute angles (n,), open finger along +y, flexing to +x."""
    alpha = np.cumsum(theta)
    pts = [np.zeros(2)]
    for j in range(model.n_joints):
        u = np.array([np.sin(alpha[j]), np.cos(alpha[j])])
        pts.append(pts[-1] + model.link_length_mm[j] * u)
    return np.array(pts), alpha


def moment_arms(model: FingerModel, theta: np.ndarray, link: int, c: float) -> np.ndarray:
    """Γ_i,k as the moment about joint k of a unit normal force on link i (2-D cross product).

    The force acts at P = p_i + c·u_i along −n_i (n_i the palmar normal, toward +x when open):
    the object pushes the finger back, and Γ_i,k = (P − p_k) × (−n_i) counts positive when it
    opposes flexion at joint k.
    """
    i = link - 1
    pts, alpha = fk(model, theta)
    u = np.array([np.sin(alpha[i]), np.cos(alpha[i])])
    n = np.array([np.cos(alpha[i]), -np.sin(alpha[i])])
    P = pts[i] + c * u
    g = np.zeros(model.n_joints)
    for k in range(i + 1):
        r = P - pts[k]
        # flexion is clockwise (from +y toward +x); a force opposing it has a positive
        # counter-clockwise moment r × (−n)
        g[k] = r[0] * (-n[1]) - r[1] * (-n[0])
    return g


def kc_kkt(
    model: FingerModel, theta: np.ndarray, moving: np.ndarray, link: int, c: float
) -> tuple[float, np.ndarray, float]:
    """K_c, dθ/dT_a and df/dT_a from the KKT system [[K, Γ], [Γᵀ, 0]] on the moving joints."""
    X = model.transmission
    G = moment_arms(model, theta, link, c)
    idx = np.flatnonzero(moving)
    dtheta = np.zeros(model.n_joints)
    if idx.size == 0:
        return np.inf, dtheta, 0.0
    Gm = G[idx]
    if np.allclose(Gm, 0.0):
        dtheta[idx] = X[idx] / model.stiffness_nmm_per_rad[idx]
        return 1.0 / float(X @ dtheta), dtheta, 0.0
    m = idx.size
    A = np.zeros((m + 1, m + 1))
    A[:m, :m] = np.diag(model.stiffness_nmm_per_rad[idx])
    A[:m, m] = Gm
    A[m, :m] = Gm
    rhs = np.concatenate([X[idx], [0.0]])
    sol = np.linalg.solve(A, rhs)
    dtheta[idx] = sol[:m]
    comp = float(X @ dtheta)
    return (1.0 / comp if comp > 1e-15 else np.inf), dtheta, float(sol[m])


# --------------------------------------------------------------------------------------
# Two forms of K_c, and the KKT reference
# --------------------------------------------------------------------------------------


@settings(max_examples=150, deadline=None)
@given(**RANDOM_CONTACT)
def test_closed_form_equals_eq30_random_fingers(seed, n, ta_scale, frac, data) -> None:
    rng = np.random.default_rng(seed)
    model = random_model(rng, n)
    brk = breakaway_torques(model)
    ta = ta_scale * max(float(brk.max()), 1.0)  # below, between and above breakaways
    link = data.draw(st.integers(1, n))
    c = frac * model.link_length_mm[link - 1]
    closed = float(kc_first_contact(model, ta, link, c))
    eq30 = kc_eq30(model, ta, link, c)
    theta, moving = preshape_reference(model, ta)
    ref, _, _ = kc_kkt(model, theta, moving, link, c)
    assert closed > 0
    if np.isinf(ref):
        # the contact locks every moving joint (e.g. a contact on link 1 of a 1-joint
        # finger): both forms must say "rigid", as +inf or beyond any physical stiffness
        assert closed > 1e12
        assert eq30 > 1e12
        return
    assert closed == pytest.approx(eq30, rel=1e-9)
    assert closed == pytest.approx(ref, rel=1e-9)
    # A contact can only stiffen the finger: K_c ≥ the free tangent stiffness.
    free_tangent = 1.0 / np.sum((model.transmission**2 / model.stiffness_nmm_per_rad)[moving])
    assert closed >= free_tangent * (1 - 1e-12)


@pytest.mark.parametrize("ta", [5.0, 11.0, 11.999])
@pytest.mark.parametrize("link", [1, 3, 5, 6, 7])
def test_two_forms_below_breakaway(ta: float, link: int) -> None:
    # Every elastic joint on its stop: only the flexures move.
    for f in (0.1, 0.5, 0.9):
        c = f * NOMINAL.link_length_mm[link - 1]
        closed = float(kc_first_contact(NOMINAL, ta, link, c))
        assert closed == pytest.approx(kc_eq30(NOMINAL, ta, link, c), rel=1e-9)
        theta, moving = preshape_reference(NOMINAL, ta)
        assert not moving[NOMINAL.elastic].any()
        assert closed == pytest.approx(kc_kkt(NOMINAL, theta, moving, link, c)[0], rel=1e-9)


def test_rigid_finger_has_infinite_kc() -> None:
    # Only preloaded joints, torque below every breakaway: nothing can move.
    model = FingerModel(
        moment_arm_mm=[5.0, 4.0],
        stiffness_nmm_per_rad=[10.0, 10.0],
        preload_rad=[1.0, 1.0],
        link_length_mm=[20.0, 20.0],
        elastic=[True, True],
        phalanx=("MCP", "DIP"),
    )
    assert np.isinf(kc_first_contact(model, 5.0, 2, 10.0))
    assert np.isinf(kc_eq30(model, 5.0, 2, 10.0))


@settings(max_examples=100, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 7), data=st.data())
def test_closed_form_matches_kkt_on_arbitrary_configurations(seed, n, data) -> None:
    rng = np.random.default_rng(seed)
    model = random_model(rng, n)
    theta = rng.uniform(0.0, 0.8, n)
    free = rng.random(n) < 0.7
    link = data.draw(st.integers(1, n))
    c = rng.uniform(0.05, 1.0) * model.link_length_mm[link - 1]
    moving = free | ~model.elastic
    dth, df, kc = contact_rates(model, theta, free, link, c)
    ref_kc, ref_dth, ref_df = kc_kkt(model, theta, moving, link, c)
    assert float(kc) == pytest.approx(ref_kc, rel=1e-9)
    np.testing.assert_allclose(dth, ref_dth, rtol=1e-8, atol=1e-12)
    assert float(df) == pytest.approx(ref_df, rel=1e-8, abs=1e-12)
    assert float(kc_at_configuration(model, theta, free, link, c)) == pytest.approx(
        ref_kc, rel=1e-9
    )


def test_gamma_row_equals_cross_product_moment_arms() -> None:
    rng = np.random.default_rng(7)
    for _ in range(50):
        theta = rng.uniform(-0.3, 1.2, NOMINAL.n_joints)
        link = int(rng.integers(1, NOMINAL.n_joints + 1))
        c = rng.uniform(0, 1) * NOMINAL.link_length_mm[link - 1]
        np.testing.assert_allclose(
            gamma_row(NOMINAL, theta, link, c), moment_arms(NOMINAL, theta, link, c), atol=1e-10
        )


# --------------------------------------------------------------------------------------
# K_c: the paper's qualitative facts on the nominal finger
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("ta", [12.5, 14.0, 16.0, 20.0, 24.0])
def test_kc_link1_independent_of_contact_position(ta: float) -> None:
    c = np.linspace(0.05, 1.0, 40) * NOMINAL.link_length_mm[0]
    kc = kc_first_contact(NOMINAL, ta, 1, c)
    np.testing.assert_allclose(kc, kc[0], rtol=1e-12)
    # and it is the stiffness of the chain with joint 1 locked: 1 / Σ_{j≥2} X_j²/k_j
    X, k = NOMINAL.transmission, NOMINAL.stiffness_nmm_per_rad
    assert kc[0] == pytest.approx(1.0 / np.sum(X[1:] ** 2 / k[1:]), rel=1e-12)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 6), ta_scale=st.floats(0.2, 2.0))
def test_kc_link1_independent_of_c_any_finger(seed, n, ta_scale) -> None:
    model = random_model(np.random.default_rng(seed), n)
    ta = ta_scale * max(float(breakaway_torques(model).max()), 1.0)
    kc = kc_first_contact(model, ta, 1, np.linspace(0.05, 1, 9) * model.link_length_mm[0])
    np.testing.assert_allclose(kc, kc[0], rtol=1e-10)


FR = np.round(np.arange(1, 20) * 0.05, 2)


@pytest.mark.parametrize("ta", np.round(np.arange(14.0, 21.01, 0.5), 2))
def test_kc_rises_mcp_pip_dip(ta: float) -> None:
    def kc_on(links):
        return np.concatenate(
            [kc_first_contact(NOMINAL, ta, k, FR * NOMINAL.link_length_mm[k - 1]) for k in links]
        )

    mcp, pip, dip = kc_on([1, 2, 3, 4]), kc_on([5, 6]), kc_on([7])
    assert mcp.max() < pip.min()
    assert pip.max() < dip.min()


@pytest.mark.parametrize("ta", np.round(np.arange(12.5, 20.01, 0.5), 2))
def test_kc_rises_along_link7(ta: float) -> None:
    c = np.linspace(0.0, 1.0, 51) * NOMINAL.link_length_mm[6]
    assert np.all(np.diff(kc_first_contact(NOMINAL, ta, 7, c)) > 0)


@pytest.mark.parametrize("ta", [12.5, 16.0, 20.0, 22.0])
def test_contact_pressed_harder_as_torque_rises(ta: float) -> None:
    theta = joint_angles(NOMINAL, ta)
    free = NOMINAL.elastic & (theta > 0)
    for link in range(1, 8):
        _, df, _ = contact_rates(NOMINAL, theta, free, link, 0.5 * NOMINAL.link_length_mm[link - 1])
        assert float(df) > 0


# --------------------------------------------------------------------------------------
# Nonlinear constrained equilibrium, differentiated numerically
# --------------------------------------------------------------------------------------


def constrained_theta_a(model: FingerModel, ta0: float, link: int, c: float, ta: float) -> float:
    """θ_a of the finger held by a fixed frictionless edge at the first-contact point.

    The edge sits where link ``link`` touches it at T_a = ta0 (distance c from its joint);
    at T_a = ta the joints satisfy K(θ + θ0) − X T_a + λ ∇g = 0 with g(θ) = 0, g the distance
    of the edge from the link's axis line. Joints on their stop at ta0 stay there.
    """
    i = link - 1
    theta0, moving = preshape_reference(model, ta0)
    pts, alpha = fk(model, theta0)
    P = pts[i] + c * np.array([np.sin(alpha[i]), np.cos(alpha[i])])
    idx = np.flatnonzero(moving)
    X, k, pre = model.transmission, model.stiffness_nmm_per_rad, model.preload_rad

    def full(th_m):
        th = np.zeros(model.n_joints)
        th[idx] = th_m
        return th

    def g(th):
        p, a = fk(model, th)
        n = np.array([np.cos(a[i]), -np.sin(a[i])])
        return float(n @ (P - p[i]))

    def grad_g(th):
        h = 1e-6
        out = np.zeros(model.n_joints)
        for j in range(model.n_joints):
            e = np.zeros(model.n_joints)
            e[j] = h
            out[j] = (g(th + e) - g(th - e)) / (2 * h)
        return out

    def residual(z):
        th = full(z[:-1])
        lam = z[-1]
        r = k * (th + pre) - X * ta + lam * grad_g(th)
        return np.concatenate([r[idx], [g(th)]])

    z0 = np.concatenate([theta0[idx], [0.0]])
    z, _, _ier, msg = fsolve(residual, z0, xtol=1e-12, full_output=True)
    # fsolve may stop short of xtol on the numerical-gradient noise; what matters is that
    # the equilibrium and the constraint hold tightly.
    assert np.max(np.abs(residual(z))) < 1e-10, msg
    return float(X @ full(z[:-1]))


@pytest.mark.parametrize(
    ("ta", "link", "frac"),
    [
        (16.0, 1, 0.5),
        (16.0, 4, 0.8),
        (16.0, 5, 0.2),
        (18.0, 6, 0.6),
        (16.0, 7, 0.4),
        (20.0, 7, 0.8),
        (10.0, 3, 0.5),
        (10.0, 7, 0.9),
    ],
)
def test_kc_equals_finite_difference_of_constrained_equilibrium(ta, link, frac) -> None:
    c = frac * NOMINAL.link_length_mm[link - 1]
    dT = 1e-3
    th_plus = constrained_theta_a(NOMINAL, ta, link, c, ta + dT)
    th_minus = constrained_theta_a(NOMINAL, ta, link, c, ta - dT)
    kc_fd = 2 * dT / (th_plus - th_minus)
    assert float(kc_first_contact(NOMINAL, ta, link, c)) == pytest.approx(kc_fd, rel=1e-5)


# --------------------------------------------------------------------------------------
# Preshaping
# --------------------------------------------------------------------------------------


def test_finite_difference_compliance_matches_tangent_compliance() -> None:
    brk = breakaway_torques(NOMINAL)
    ta = np.linspace(0.3, 40.0, 300)
    ta = ta[np.min(np.abs(ta[:, None] - brk[None, :]), axis=1) > 1e-2]
    h = 1e-5
    fd = (actuator_angle(NOMINAL, ta + h) - actuator_angle(NOMINAL, ta - h)) / (2 * h)
    np.testing.assert_allclose(fd, tangent_compliance(NOMINAL, ta), rtol=1e-7)
    # and it is Σ over moving joints of X_j²/k_j written out by hand
    X, k = NOMINAL.transmission, NOMINAL.stiffness_nmm_per_rad
    soft = np.sum((X**2 / k)[~NOMINAL.elastic])
    allj = np.sum(X**2 / k)
    np.testing.assert_allclose(tangent_compliance(NOMINAL, [5.0, 20.0]), [soft, allj], rtol=1e-12)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 7))
def test_fd_compliance_random_fingers(seed, n) -> None:
    model = random_model(np.random.default_rng(seed), n)
    brk = breakaway_torques(model)
    ta = np.linspace(0.1, 2.5 * max(float(brk.max()), 1.0), 60)
    ta = ta[np.min(np.abs(ta[:, None] - brk[None, :]), axis=1) > 1e-3]
    h = 1e-6
    fd = (actuator_angle(model, ta + h) - actuator_angle(model, ta - h)) / (2 * h)
    np.testing.assert_allclose(fd, tangent_compliance(model, ta), rtol=1e-6)


def test_torque_from_actuator_angle_inverts() -> None:
    ta = np.concatenate([np.linspace(0.0, 40.0, 401), [12.0, 12.0 + 1e-9, 55.0]])
    back = torque_from_actuator_angle(NOMINAL, actuator_angle(NOMINAL, ta))
    np.testing.assert_allclose(back, ta, atol=1e-9)
    # beyond the last breakpoint the curve is extended with the final tangent stiffness
    assert float(torque_from_actuator_angle(NOMINAL, 10.0)) > 55.0
    assert float(torque_from_actuator_angle(NOMINAL, -0.5)) == 0.0


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 7))
def test_torque_from_actuator_angle_inverts_random(seed, n) -> None:
    model = random_model(np.random.default_rng(seed), n, with_flexure=False)
    brk = breakaway_torques(model)
    # Above the first torque at which anything moves, θ_a(T_a) is strictly increasing.
    lo = float(brk.min())
    ta = np.linspace(lo + 1e-3, 3 * max(float(brk.max()), 1.0), 50)
    back = torque_from_actuator_angle(model, actuator_angle(model, ta))
    np.testing.assert_allclose(back, ta, rtol=1e-9, atol=1e-9)


# --------------------------------------------------------------------------------------
# Kinetostatics: Jacobian and contact force (Eqs. 11–12)
# --------------------------------------------------------------------------------------


def test_jacobian_lower_triangular_with_diagonal_c() -> None:
    rng = np.random.default_rng(3)
    for _ in range(20):
        theta = rng.uniform(0, 1, 7)
        c = rng.uniform(0.5, 20, 7)
        J = jacobian(NOMINAL, theta, c)
        assert J.shape == (7, 7)
        np.testing.assert_array_equal(np.triu(J, 1), 0.0)
        np.testing.assert_allclose(np.diag(J), c, rtol=1e-14)
        for m in range(7):
            np.testing.assert_allclose(J[m], moment_arms(NOMINAL, theta, m + 1, c[m]), atol=1e-10)


@pytest.mark.parametrize("link", [1, 2, 4, 5, 6, 7])
def test_contact_force_balances_spring_torques(link: int) -> None:
    """Build an equilibrium with one known force f on ``link``: choose θ, T_a, f, c and set
    each spring stiffness so that X·T_a − K(θ + θ0) = Γ_i f (joints ≤ i) and 0 beyond."""
    rng = np.random.default_rng(link)
    n = 7
    theta = rng.uniform(0.1, 0.6, n)
    preload = np.array([0.9, 0, 0, 0, 0.9, 0, 0.6])
    r = np.array([5.0, 2.5, 2.5, 2.5, 4.0, 2.5, 3.0])
    L = np.array([14.0, 10, 10, 10, 13, 12, 22])
    X = r / r[0]
    base = FingerModel(r, np.ones(n), preload, L, preload > 0, ("MCP",) * n)
    c = 0.55 * L[link - 1]
    G = moment_arms(base, theta, link, c)
    f, ta = 0.35, 40.0
    k = (X * ta - G * f) / (theta + preload)
    assert np.all(k > 0)
    model = FingerModel(r, k, preload, L, preload > 0, ("MCP",) * n)
    assert float(contact_force(model, theta, ta, link, c)) == pytest.approx(f, rel=1e-10)
    tau = joint_torque_imbalance(model, theta, ta)
    np.testing.assert_allclose(tau, G * f, atol=1e-10)
    # every hypothetical contact elsewhere carries nothing, wherever it sits
    cc = rng.uniform(1.0, 9.0, n)
    cc[link - 1] = c
    forces = contact_forces(model, theta, ta, cc)
    expected = np.zeros(n)
    expected[link - 1] = f
    np.testing.assert_allclose(forces, expected, atol=1e-10)
    # and τ = Jᵀ f for that force vector
    np.testing.assert_allclose(jacobian(model, theta, cc).T @ forces, tau, atol=1e-10)


def test_contact_force_zero_on_free_curve_and_stop_takes_backward_torque() -> None:
    for ta in (5.0, 12.5, 16.0, 22.0):
        th = joint_angles(NOMINAL, ta)
        tau = joint_torque_imbalance(NOMINAL, th, ta)
        np.testing.assert_allclose(tau, 0.0, atol=1e-12)
        for link in range(1, 8):
            f = contact_force(NOMINAL, th, ta, link, 0.5 * NOMINAL.link_length_mm[link - 1])
            assert abs(float(f)) < 1e-10


# --------------------------------------------------------------------------------------
# A 3-joint toy finger from its own pipeline file, K_c derived by hand
# --------------------------------------------------------------------------------------

TOY = textwrap.dedent(
    """
    [pipeline]
    name = "toy3"

    [finger]
    name = "toy"

    [[finger.joints]]
    name = "base"
    kind = "elastic"
    phalanx = "MCP"
    moment_arm_mm = 6.0
    stiffness_nmm_per_rad = 20.0
    preload_rad = 0.3
    link_length_mm = 30.0

    [[finger.joints]]
    name = "flex"
    kind = "flexure"
    phalanx = "PIP"
    moment_arm_mm = 3.0
    stiffness_nmm_per_rad = 50.0
    link_length_mm = 20.0

    [[finger.joints]]
    name = "tip"
    kind = "elastic"
    phalanx = "DIP"
    moment_arm_mm = 4.0
    stiffness_nmm_per_rad = 8.0
    preload_rad = 0.6
    link_length_mm = 15.0

    [actuator]
    gear_ratio = 64.0
    efficiency = 0.7
    torque_constant_mnm_per_a = 2.68
    friction_current_a = 0.027
    spool_radius_mm = 6.0
    counts_per_rev = 3000.0
    """
)


@pytest.fixture(scope="module")
def toy(tmp_path_factory: pytest.TempPathFactory) -> FingerModel:
    p: Path = tmp_path_factory.mktemp("toy") / "toy3.toml"
    p.write_text(TOY)
    return FingerModel.from_config(load_pipeline(p).finger)


def test_toy_breakaways(toy: FingerModel) -> None:
    # base: k θ0 / X = 20·0.3/1 = 6; tip: 8·0.6/(4/6) = 7.2
    np.testing.assert_allclose(breakaway_torques(toy), [6.0, 0.0, 7.2], rtol=1e-12)


@pytest.mark.parametrize("c", [3.0, 15.0, 30.0])
def test_toy_link1_by_hand(toy: FingerModel, c: float) -> None:
    # joint 1 locked by the contact, joints 2 and 3 free: 1/K_c = X2²/k2 + X3²/k3
    ta = 10.0
    expected = 1.0 / (0.5**2 / 50.0 + (4 / 6) ** 2 / 8.0)
    assert float(kc_first_contact(toy, ta, 1, c)) == pytest.approx(expected, rel=1e-12)
    assert kc_eq30(toy, ta, 1, c) == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize("c", [2.0, 10.0, 20.0])
def test_toy_link2_by_hand(toy: FingerModel, c: float) -> None:
    # dθ = s·(Γ2, −Γ1) keeps the contact point; minimising spring energy minus T_a·θ_a gives
    # 1/K_c = (X1Γ2 − X2Γ1)² / (k1Γ2² + k2Γ1²) + X3²/k3 with Γ1 = c + L1 cos θ2, Γ2 = c.
    ta = 10.0
    X1, X2, X3 = 1.0, 0.5, 4 / 6
    k1, k2, k3 = 20.0, 50.0, 8.0
    theta2 = X2 * ta / k2
    G1, G2 = c + 30.0 * np.cos(theta2), c
    inv = (X1 * G2 - X2 * G1) ** 2 / (k1 * G2**2 + k2 * G1**2) + X3**2 / k3
    assert float(kc_first_contact(toy, ta, 2, c)) == pytest.approx(1 / inv, rel=1e-12)
    assert kc_eq30(toy, ta, 2, c) == pytest.approx(1 / inv, rel=1e-12)


@pytest.mark.parametrize("c", [1.0, 7.5, 15.0])
def test_toy_link3_tip_on_stop_by_hand(toy: FingerModel, c: float) -> None:
    # At 6.5 N·mm the tip joint is still on its stop (breakaway 7.2): links 2 and 3 are one
    # rigid body. Γ3,1 = c + L2 + L1 cos θ2, Γ3,2 = c + L2, and the tip adds no compliance.
    ta = 6.5
    X1, X2 = 1.0, 0.5
    k1, k2 = 20.0, 50.0
    theta2 = X2 * ta / k2
    Ga, Gb = c + 20.0 + 30.0 * np.cos(theta2), c + 20.0
    inv = (X1 * Gb - X2 * Ga) ** 2 / (k1 * Gb**2 + k2 * Ga**2)
    assert float(kc_first_contact(toy, ta, 3, c)) == pytest.approx(1 / inv, rel=1e-12)
    assert kc_eq30(toy, ta, 3, c) == pytest.approx(1 / inv, rel=1e-12)


def test_toy_below_every_breakaway(toy: FingerModel) -> None:
    # At 4 N·mm only the flexure moves: K_c = k2/X2² = 200 unless the contact locks it.
    assert float(kc_first_contact(toy, 4.0, 1, 10.0)) == pytest.approx(200.0, rel=1e-12)
    # contact beyond the flexure: the flexure is held, nothing else moves → infinite
    assert np.isinf(kc_first_contact(toy, 4.0, 2, 10.0))

"""Kinetostatics of the finger in contact (paper Eqs. 5–13; docs/model.md §4).

Absolute link angles α_m = Σ_{j≤m} θ_j; the open finger points along +y and flexes toward
+x. A frictionless normal force f_m on link m at distance c_m from joint m has the moment
arm about joint k ≤ m

    Γ_{m,k} = c_m + Σ_{j=k}^{m−1} L_j·cos(α_m − α_j),     Γ_{m,k} = 0 for k > m,

and the rows Γ_m stack into the lower-triangular Jacobian J of Eq. 11. The joint torques
the springs leave unbalanced, τ = X·T_a − K(θ + θ_0), are carried by the contacts,
τ = Jᵀ f, so f = J⁻ᵀ τ (Eq. 12). For an elastic joint on its stop the stop takes whatever
backward torque the spring does not.

A contact that sticks (friction) is also held along the link: the tangential moment arms
Γ^t of :func:`tangential_gamma_row` are the motion of the palmar surface point along the
link's axis per joint rotation.

Indices are 0-based in code (joint j = link j), 1-based in the public ``link`` arguments.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from softcontact.model.finger import FingerModel

__all__ = [
    "absolute_angles",
    "contact_force",
    "contact_forces",
    "contact_point",
    "gamma_row",
    "jacobian",
    "joint_positions",
    "joint_torque_imbalance",
    "tangential_gamma_row",
]

FloatArray = NDArray[np.float64]


def absolute_angles(theta_rad: ArrayLike) -> FloatArray:
    """(..., n) absolute link angles α_m = Σ_{j≤m} θ_j."""
    return np.cumsum(np.asarray(theta_rad, dtype=float), axis=-1)


def _lever_sums(model: FingerModel, theta_rad: ArrayLike, i: int, trig) -> FloatArray:
    """(..., n) Σ_{j=k}^{i−1} L_j·trig(α_i − α_j) for each joint k (0 for k ≥ i): the link
    levers between joint k and link i (0-based), projected by ``trig`` (cos: along link i's
    normal moment arm, sin: along its axis), as a reversed cumulative sum."""
    alpha = absolute_angles(theta_rad)
    n = model.n_joints
    lever = np.where(
        np.arange(n) < i, model.link_length_mm * trig(alpha[..., i : i + 1] - alpha), 0.0
    )
    return np.flip(np.cumsum(np.flip(lever, axis=-1), axis=-1), axis=-1)


def gamma_row(model: FingerModel, theta_rad: ArrayLike, link: int, c_mm: ArrayLike) -> FloatArray:
    """(..., n) moment arms Γ_{i,k} of a normal contact on ``link`` (1-based) at distance c.

    Broadcasts over the leading axes of ``theta_rad`` (..., n) and over ``c_mm``.
    """
    i = model.link_index(link)
    c = np.asarray(c_mm, dtype=float)
    # Γ_{i,k} = c + Σ_{j=k}^{i−1} L_j cos(α_i − α_j)
    g = c[..., None] + _lever_sums(model, theta_rad, i, np.cos)
    return np.where(np.arange(model.n_joints) <= i, g, 0.0)


def jacobian(model: FingerModel, theta_rad: ArrayLike, c_mm: ArrayLike) -> FloatArray:
    """(..., n, n) contact Jacobian J of Eq. 11, one contact per link at distances c (n,)."""
    c = np.asarray(c_mm, dtype=float)
    rows = [gamma_row(model, theta_rad, m + 1, c[..., m]) for m in range(model.n_joints)]
    return np.stack(rows, axis=-2)


def joint_torque_imbalance(
    model: FingerModel, theta_rad: ArrayLike, ta_nmm: ArrayLike
) -> FloatArray:
    """(..., n) τ = X·T_a − K(θ + θ_0), the stop's share removed (docs/model.md §4).

    An elastic joint on its stop (θ_j ≤ 0) whose spring out-pulls the tendon has that excess
    taken by the stop, so only a forward (flexing) imbalance remains for a contact to carry.
    """
    th = np.asarray(theta_rad, dtype=float)
    ta = np.asarray(ta_nmm, dtype=float)[..., None]
    tau = model.transmission * ta - model.stiffness_nmm_per_rad * (th + model.preload_rad)
    on_stop = model.elastic & (th <= 0.0)
    return np.where(on_stop, np.maximum(tau, 0.0), tau)


def contact_forces(
    model: FingerModel, theta_rad: ArrayLike, ta_nmm: ArrayLike, c_mm: ArrayLike
) -> FloatArray:
    """(..., n) contact forces f = J⁻ᵀ τ (Eq. 12), N, one contact per link at distances c."""
    J = jacobian(model, theta_rad, c_mm)
    tau = joint_torque_imbalance(model, theta_rad, ta_nmm)
    return np.linalg.solve(np.swapaxes(J, -1, -2), tau[..., None])[..., 0]


def contact_force(
    model: FingerModel, theta_rad: ArrayLike, ta_nmm: ArrayLike, link: int, c_mm: ArrayLike
) -> FloatArray:
    """Normal force (N) of a single contact on ``link`` at c, from Eq. 12.

    The hypothetical contacts on the other links sit mid-link; in an equilibrium with one
    contact their forces are zero and the result does not depend on where they sit.
    """
    i = model.link_index(link)
    th = np.asarray(theta_rad, dtype=float)
    c = np.broadcast_to(
        model.link_length_mm / 2.0, np.broadcast_shapes(th.shape, model.link_length_mm.shape)
    ).copy()
    c[..., i] = c_mm
    return contact_forces(model, th, ta_nmm, c)[..., i]


def joint_positions(model: FingerModel, theta_rad: ArrayLike) -> FloatArray:
    """(..., n+1, 2) positions (x, y) in mm of every joint and of the fingertip."""
    alpha = absolute_angles(theta_rad)
    L = model.link_length_mm
    seg = np.stack([L * np.sin(alpha), L * np.cos(alpha)], axis=-1)
    zero = np.zeros((*seg.shape[:-2], 1, 2))
    return np.concatenate([zero, np.cumsum(seg, axis=-2)], axis=-2)


def contact_point(
    model: FingerModel, theta_rad: ArrayLike, link: int, c_mm: ArrayLike, *, surface: bool = False
) -> FloatArray:
    """(..., 2) point at distance c along ``link`` (Eq. 24); on the palmar surface if asked."""
    i = model.link_index(link)
    th = np.asarray(theta_rad, dtype=float)
    p = joint_positions(model, th)[..., i, :]
    a = absolute_angles(th)[..., i]
    c = np.asarray(c_mm, dtype=float)
    pt = p + c[..., None] * np.stack([np.sin(a), np.cos(a)], axis=-1)
    if surface:
        pt = pt + model.half_thickness_mm * np.stack([np.cos(a), -np.sin(a)], axis=-1)
    return pt


def tangential_gamma_row(
    model: FingerModel, theta_rad: ArrayLike, link: int, c_mm: ArrayLike
) -> FloatArray:
    """(..., n) tangential moment arms Γ^t_{i,k} of a contact on ``link`` (1-based), mm.

    The contact point lies on the palmar surface, P = p_i + c·u_i + h·n_i (u_i the link's
    axis, n_i = (cos α_i, −sin α_i) its palmar normal, h = ``model.half_thickness_mm``).
    Flexing joint k by dθ_k moves P by dθ_k·(r_y, −r_x), r = P − p_k, so its component along
    u_i is

        Γ^t_{i,k} = u_i·∂P/∂θ_k = Σ_{j=k}^{i−1} L_j·sin(α_i − α_j) − h,   0 for k > i,

    (c drops out: the part of r along u_i turns it only normally). With the sign convention
    of :func:`gamma_row` (Γ_{i,k} = n_i·∂P/∂θ_k, the object pushing the finger along −n_i
    with force f_n), a tangential force f_t of the object on the finger along −u_i (toward
    the finger's base) loads the joints with Γ^t_i·f_t. Broadcasts like :func:`gamma_row`.
    """
    i = model.link_index(link)
    c = np.asarray(c_mm, dtype=float)
    # Γ^t_{i,k} = Σ_{j=k}^{i−1} L_j sin(α_i − α_j) − h
    g = np.zeros(c.shape)[..., None] + _lever_sums(model, theta_rad, i, np.sin)
    g = g - model.half_thickness_mm
    return np.where(np.arange(model.n_joints) <= i, g, 0.0)

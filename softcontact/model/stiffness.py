"""Instantaneous stiffness at initial contact, K_c = dT_a/dθ_a (paper Eqs. 16–30; model.md §5).

At the instant of first contact on link i at distance c (f = 0, the preshaping
configuration), raise T_a by dT_a. The joints beyond i stay in spring equilibrium, the
joints up to i take torque only along Γ_i, and the contact point does not move along the
normal, Γ_iᵀ dθ = 0 (Eqs. 22–28). With the diagonal compliance C (C_j = 1/k_j; C_j = 0 for
an elastic joint still held on its stop) the unbalanced torque dτ = Γ_i df gives

    dθ/dT_a = C (X − Γ_i df/dT_a),   df/dT_a = (Γ_iᵀ C X) / (Γ_iᵀ C Γ_i),
    1/K_c   = Xᵀ C X − (Xᵀ C Γ_i)² / (Γ_iᵀ C Γ_i)                (closed form)

and the paper's Eq. 30, 1/K_c = Xᵀ [J_i* K ; −Γ_iᵀ]⁻¹ [J_i* ; 0ᵀ] X, is the same number:
:func:`kc_eq30` evaluates it literally (J_i* is J⁻ᵀ without row i, with hypothetical
contacts mid-link on the other links) on the chain reduced to its turning joints (a joint on
its stop is rigid: its link fuses with the one before). Both are kept so tests can hold one
against the other.

A contact on a part of the chain that cannot move (every joint up to i on its stop) imposes
nothing: Γ_iᵀ C Γ_i = 0 and K_c is the free tangent stiffness.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from softcontact.model.finger import FingerModel
from softcontact.model.kinetostatics import gamma_row
from softcontact.model.preshaping import free_joints, joint_angles

__all__ = [
    "contact_rates",
    "kc_at_configuration",
    "kc_eq30",
    "kc_first_contact",
    "kc_table",
]

FloatArray = NDArray[np.float64]


def _compliance(model: FingerModel, free: NDArray[np.bool_]) -> FloatArray:
    # Flexures are always compliant; elastic joints only once off their stop.
    return np.where(free | ~model.elastic, model.compliance, 0.0)


def contact_rates(
    model: FingerModel,
    theta_rad: ArrayLike,
    free: ArrayLike,
    link: int,
    c_mm: ArrayLike,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Linearised response to dT_a with one contact on ``link`` at c (closed form).

    Parameters
    ----------
    theta_rad : (..., n) configuration at contact.
    free : (..., n) bool, elastic joints off their stop (flexures are always compliant).
    link : 1-based contact link.
    c_mm : (...) contact distance from joint ``link``.

    Returns
    -------
    dtheta_dta : (..., n) rad per N·mm.
    df_dta : (...) N per N·mm (≥ 0: the contact is pressed harder).
    kc : (...) K_c in N·mm/rad.
    """
    X = model.transmission
    C = _compliance(model, np.asarray(free, dtype=bool))
    G = gamma_row(model, theta_rad, link, c_mm)
    xcx = (X * C * X).sum(-1)
    xcg = (X * C * G).sum(-1)
    gcg = (G * C * G).sum(-1)
    safe = gcg > 0
    df = np.where(safe, xcg / np.where(safe, gcg, 1.0), 0.0)
    resid = X - G * df[..., None]
    dtheta = C * resid
    # 1/K_c = XᵀCX − (XᵀCΓ)²/(ΓᵀCΓ) = Σ C_j (X_j − Γ_j df)²: the same number written as a
    # sum of non-negative terms, which cannot cancel to a negative (or a spurious finite
    # huge) K_c when the contact locks nearly every compliant joint.
    inv_kc = (C * resid * resid).sum(-1)
    # A contact that locks every compliant joint leaves only rounding (~eps² of XᵀCX) here:
    # that is a rigid finger, K_c = +inf, not a huge finite number.
    inv_kc = np.where(inv_kc <= 1e-24 * xcx, 0.0, inv_kc)
    with np.errstate(divide="ignore"):
        kc = 1.0 / inv_kc
    return dtheta, df, kc


def kc_at_configuration(
    model: FingerModel, theta_rad: ArrayLike, free: ArrayLike, link: int, c_mm: ArrayLike
) -> FloatArray:
    """K_c (N·mm/rad) of a contact on ``link`` at c in configuration θ (closed form)."""
    return contact_rates(model, theta_rad, free, link, c_mm)[2]


def kc_first_contact(
    model: FingerModel, ta_nmm: ArrayLike, link: int, c_mm: ArrayLike
) -> FloatArray:
    """K_c (N·mm/rad) of a first contact at actuation torque T_a on ``link`` at distance c.

    The configuration is the preshaping equilibrium at T_a (model.md §3). Broadcasts over
    ``ta_nmm`` and ``c_mm``.
    """
    ta = np.asarray(ta_nmm, dtype=float)
    c = np.asarray(c_mm, dtype=float)
    ta, c = np.broadcast_arrays(ta, c)
    theta = joint_angles(model, ta)
    return kc_at_configuration(model, theta, free_joints(model, ta), link, c)


def kc_eq30(model: FingerModel, ta_nmm: float, link: int, c_mm: float) -> float:
    """K_c from the paper's Eq. 30, literally, at one torque and one contact (N·mm/rad).

    1/K_c = Xᵀ [J_i* K ; −Γ_iᵀ]⁻¹ [J_i* ; 0ᵀ] X on the turning joints; J has the real
    contact on link i and hypothetical contacts mid-link elsewhere; a joint on its stop is
    rigid (its column and its hypothetical contact are dropped, and if the contact link's own
    joint is rigid the contact row takes the place of the nearest turning joint before it).
    """
    i = model.link_index(link)
    n = model.n_joints
    theta = joint_angles(model, ta_nmm)
    moving = free_joints(model, ta_nmm) | ~model.elastic
    cols = np.flatnonzero(moving)
    X = model.transmission
    G_i = gamma_row(model, theta, link, c_mm)
    if not np.any(G_i[cols] != 0):
        with np.errstate(divide="ignore"):  # nothing moves at all: K_c = +inf, as closed form
            return float(1.0 / np.sum(X[cols] ** 2 / model.stiffness_nmm_per_rad[cols]))
    owner = cols[cols <= i].max()  # the turning joint whose rigid segment carries link i
    rows = [i if m == owner else m for m in cols]
    J = np.empty((len(rows), len(cols)))
    for r, m in enumerate(rows):
        c = c_mm if m == i else model.link_length_mm[m] / 2.0
        J[r] = gamma_row(model, theta, m + 1, c)[cols]
    J_inv_T = np.linalg.inv(J.T)
    r_i = rows.index(i)
    J_star = np.delete(J_inv_T, r_i, axis=0)
    K = np.diag(model.stiffness_nmm_per_rad[cols])
    A = np.vstack([J_star @ K, -G_i[cols][None, :]])
    B = np.vstack([J_star, np.zeros((1, len(cols)))])
    dtheta = np.linalg.solve(A, B @ X[cols])
    del n
    with np.errstate(divide="ignore"):  # the contact locks every moving joint: K_c = +inf
        return float(1.0 / (X[cols] @ dtheta))


def kc_table(
    model: FingerModel,
    ta_nmm: ArrayLike,
    fractions: ArrayLike,
    links: ArrayLike | None = None,
) -> dict[str, NDArray]:
    """The K_c lookup table on a grid, flat columns (issue 2's ``kc_table.parquet``).

    Rows are ordered by torque, then link, then fraction. Returns a dict of 1-D arrays:
    ``ta_nmm``, ``link`` (1-based), ``phalanx``, ``position_fraction``, ``kc_nmm_per_rad``.
    """
    ta = np.asarray(ta_nmm, dtype=float).reshape(-1)
    fr = np.asarray(fractions, dtype=float).reshape(-1)
    lk = np.arange(1, model.n_joints + 1) if links is None else np.asarray(links, dtype=np.int64)
    blocks = []
    for link in lk:
        L = model.link_length_mm[model.link_index(int(link))]
        kc = kc_first_contact(model, ta[:, None], int(link), fr[None, :] * L)  # (nt, nf)
        blocks.append(kc)
    kc_all = np.stack(blocks, axis=1)  # (nt, nl, nf)
    link_col = np.broadcast_to(lk[None, :, None], kc_all.shape).reshape(-1)
    return {
        "ta_nmm": np.broadcast_to(ta[:, None, None], kc_all.shape).reshape(-1).copy(),
        "link": link_col.astype(np.int64),
        "phalanx": np.array([model.phalanx[k - 1] for k in link_col], dtype=object),
        "position_fraction": np.broadcast_to(fr[None, None, :], kc_all.shape).reshape(-1).copy(),
        "kc_nmm_per_rad": kc_all.reshape(-1),
    }

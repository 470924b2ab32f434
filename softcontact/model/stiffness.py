"""Instantaneous stiffness at initial contact, K_c = dT_a/dθ_a (paper Eqs. 16–30; docs/model.md §5).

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

Sticking contact (friction)
---------------------------
With friction the contact point does not slide along the link either: it stays where it
touched the object, on the palmar surface P = p_i + c·u_i + h·n_i (h the half thickness).
Its first-order motion has a normal part n_i·dP = Γ_iᵀ dθ and a tangential part
u_i·dP = Γ^tᵀ_i dθ, with (:func:`~softcontact.model.kinetostatics.tangential_gamma_row`)

    Γ^t_{i,k} = Σ_{j=k}^{i−1} L_j·sin(α_i − α_j) − h   (k ≤ i),   0 for k > i:

rotating joint k by dθ_k moves P by dθ_k·(r_y, −r_x), r = P − p_k; the proximal links'
share r = L_j u_j gives L_j sin(α_i − α_j) along u_i, the surface offset h·n_i gives −h, and
c·u_i only moves P normally. The normal arm Γ_i does not see h (h·n_i turns along u_i).
By virtual work the object's force on the finger, −f_n n_i − f_t u_i (f_t > 0 pushes the
finger toward its base), loads the joints with Γ_i f_n + Γ^t_i f_t. Pinning P is the pair
of constraints Gᵀ dθ = 0, G = [Γ_i, Γ^t_i] (n × 2), and the linearised equilibrium

    dθ = C (X dT_a − G df),   Gᵀ C G df = Gᵀ C X dT_a,   df = (df_n, df_t)

gives 1/K_c = Xᵀ dθ/dT_a = XᵀCX − XᵀCG (GᵀCG)⁺ GᵀCX, the C-weighted projection of X off
span{Γ_i, Γ^t_i}: a second constraint can only shrink the compliance, so the sticking K_c is
at least the sliding one. GᵀCG is singular when C^½Γ^t_i is parallel to C^½Γ_i — a contact
on link 1 (both rows live on joint 1 only), or any link whose compliant joints up to i are a
single one (the others on their stops, C_j = 0). The tangential constraint then adds nothing
and the force split is statically indeterminate; the code reduces the problem (Gram–Schmidt
in the C inner product, normal row first) and reports the split with df_t = 0, the one
needing the least friction, so K_c equals the frictionless K_c there.

Both forces grow from zero in proportion to dT_a, so the contact sticks from first contact
iff the friction ratio |df_t/df_n| ≤ μ (and df_n > 0). If it does not, it slips on the edge
of the friction cone: the force is f_n (n_i + s μ u_i)-like, the torque Γ_i + s μ Γ^t_i per
unit f_n with s = sign(df_t) of the sticking solution, and only the normal constraint holds,

    df_n = ΓᵀCX / ΓᵀC(Γ + sμΓ^t),   1/K_c = XᵀCX − XᵀC(Γ + sμΓ^t) df_n

(non-symmetric; μ = 0 is the frictionless case, μ = ratio meets the sticking solution):
:func:`kc_first_contact_friction`. :func:`kc_sticking_kkt` solves the sticking case a second
way, the literal KKT system [[K, G], [Gᵀ, 0]] on the turning joints, for the tests.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from softcontact.model.finger import FingerModel
from softcontact.model.kinetostatics import gamma_row, tangential_gamma_row
from softcontact.model.preshaping import free_joints, joint_angles

__all__ = [
    "contact_rates",
    "contact_rates_sticking",
    "kc_at_configuration",
    "kc_eq30",
    "kc_first_contact",
    "kc_first_contact_friction",
    "kc_first_contact_sticking",
    "kc_sticking_kkt",
    "kc_table",
    "sticking_friction_ratio",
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

    The configuration is the preshaping equilibrium at T_a (docs/model.md §3). Broadcasts over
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
    """The K_c lookup table on a grid, flat columns.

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


# --------------------------------------------------------------------------------------
# Sticking contact: the contact point pinned normally and tangentially
# --------------------------------------------------------------------------------------

#: |C^½ Γ^t_⊥|² below this share of |C^½ Γ^t|² counts as "parallel to the normal row".
_RANK_TOL = 1e-20


def _sticking_forces(
    C: FloatArray, X: FloatArray, Gn: FloatArray, Gt: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """(df_n, df_t) per unit dT_a solving GᵀCG df = GᵀCX by C-weighted Gram–Schmidt.

    The normal row first; the tangential row only through its part C-orthogonal to it, and
    not at all where that part vanishes (rank-deficient GᵀCG: df_t = 0, see module doc).
    """
    aa = (Gn * C * Gn).sum(-1)
    ax = (Gn * C * X).sum(-1)
    ab = (Gn * C * Gt).sum(-1)
    bb = (Gt * C * Gt).sum(-1)
    has_n = aa > 0
    proj = np.where(has_n, ab / np.where(has_n, aa, 1.0), 0.0)
    b_perp = Gt - proj[..., None] * Gn
    bpbp = (b_perp * C * b_perp).sum(-1)  # a sum of squares: never negative
    bpx = (b_perp * C * X).sum(-1)
    has_t = (bpbp > _RANK_TOL * bb) & (bb > 0)
    dft = np.where(has_t, bpx / np.where(has_t, bpbp, 1.0), 0.0)
    dfn = np.where(has_n, ax / np.where(has_n, aa, 1.0), 0.0) - proj * dft
    return dfn, dft


def _kc_from_residual(C: FloatArray, X: FloatArray, resid: FloatArray) -> FloatArray:
    # 1/K_c = Σ C_j r_j² with r = X − G df (r ⟂_C the constraint rows): non-negative, and
    # rounding-level values (every compliant joint locked) are a rigid finger, K_c = +inf.
    inv_kc = (C * resid * resid).sum(-1)
    inv_kc = np.where(inv_kc <= 1e-24 * (X * C * X).sum(-1), 0.0, inv_kc)
    with np.errstate(divide="ignore"):
        return 1.0 / inv_kc


def contact_rates_sticking(
    model: FingerModel,
    theta_rad: ArrayLike,
    free: ArrayLike,
    link: int,
    c_mm: ArrayLike,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Linearised response to dT_a with one sticking contact on ``link`` at c (closed form).

    The contact point on the palmar surface is held normally and tangentially (module doc).

    Parameters
    ----------
    theta_rad : (..., n) configuration at contact, rad.
    free : (..., n) bool, elastic joints off their stop (flexures are always compliant).
    link : 1-based contact link.
    c_mm : (...) contact distance from joint ``link``, mm.

    Returns
    -------
    dtheta_dta : (..., n) rad per N·mm.
    dfn_dta : (...) normal force rate, N per N·mm (object pushing the finger along −n_i).
    dft_dta : (...) tangential force rate, N per N·mm (object pushing the finger toward its
        base along −u_i); 0 where the tangential constraint adds nothing.
    kc : (...) K_c in N·mm/rad (≥ the frictionless K_c; +inf for a rigid finger).
    """
    X = model.transmission
    C = _compliance(model, np.asarray(free, dtype=bool))
    Gn = gamma_row(model, theta_rad, link, c_mm)
    Gt = tangential_gamma_row(model, theta_rad, link, c_mm)
    Gn, Gt = np.broadcast_arrays(Gn, Gt)
    dfn, dft = _sticking_forces(C, X, Gn, Gt)
    resid = X - Gn * dfn[..., None] - Gt * dft[..., None]
    return C * resid, dfn, dft, _kc_from_residual(C, X, resid)


def _preshaped(
    model: FingerModel, ta_nmm: ArrayLike, c_mm: ArrayLike
) -> tuple[FloatArray, NDArray[np.bool_], FloatArray]:
    ta, c = np.broadcast_arrays(np.asarray(ta_nmm, dtype=float), np.asarray(c_mm, dtype=float))
    return joint_angles(model, ta), free_joints(model, ta), c


def kc_first_contact_sticking(
    model: FingerModel, ta_nmm: ArrayLike, link: int, c_mm: ArrayLike
) -> FloatArray:
    """Sticking K_c (N·mm/rad) of a first contact at T_a (N·mm) on ``link`` at c (mm).

    As :func:`kc_first_contact`, with the contact point held tangentially too. Broadcasts
    over ``ta_nmm`` and ``c_mm``.
    """
    theta, free, c = _preshaped(model, ta_nmm, c_mm)
    return contact_rates_sticking(model, theta, free, link, c)[3]


def _ratio(dfn: FloatArray, dft: FloatArray) -> FloatArray:
    # |df_t / df_n|; 0 when no tangential force is needed, +inf when the normal force does
    # not grow (the contact cannot hold by friction).
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.abs(dft) / dfn
    return np.where(dft == 0, 0.0, np.where(dfn > 0, r, np.inf))


def sticking_friction_ratio(
    model: FingerModel, ta_nmm: ArrayLike, link: int, c_mm: ArrayLike
) -> FloatArray:
    """|df_t/df_n| a sticking first contact needs at T_a (N·mm) on ``link`` at c (mm).

    Dimensionless; the contact sticks from first contact iff this is ≤ μ. 0 where the
    tangential constraint adds nothing (link 1, a single compliant joint up to the link),
    +inf where the normal force would not grow. Broadcasts like :func:`kc_first_contact`.
    """
    theta, free, c = _preshaped(model, ta_nmm, c_mm)
    _, dfn, dft, _ = contact_rates_sticking(model, theta, free, link, c)
    return _ratio(dfn, dft)


def kc_first_contact_friction(
    model: FingerModel, ta_nmm: ArrayLike, link: int, c_mm: ArrayLike, mu: ArrayLike
) -> FloatArray:
    """K_c (N·mm/rad) of a first contact with Coulomb friction coefficient μ.

    Sticking K_c where :func:`sticking_friction_ratio` ≤ μ; otherwise the contact slips on
    the friction-cone edge, the force along the sticking solution's tangential sign, with
    only the normal constraint (module doc). μ = 0 is :func:`kc_first_contact`. Broadcasts
    over ``ta_nmm``, ``c_mm`` and ``mu``.
    """
    ta, c, m = np.broadcast_arrays(
        np.asarray(ta_nmm, dtype=float), np.asarray(c_mm, dtype=float), np.asarray(mu, float)
    )
    theta, free = joint_angles(model, ta), free_joints(model, ta)
    _, dfn, dft, kc_stick = contact_rates_sticking(model, theta, free, link, c)
    X = model.transmission
    C = _compliance(model, free)
    Gn = gamma_row(model, theta, link, c)
    W = Gn + (np.sign(dft) * m)[..., None] * tangential_gamma_row(model, theta, link, c)
    den = (Gn * C * W).sum(-1)
    ok = den > 0
    df = np.where(ok, (Gn * C * X).sum(-1) / np.where(ok, den, 1.0), 0.0)
    inv_kc = (X * C * (X - W * df[..., None])).sum(-1)
    inv_kc = np.where(inv_kc <= 1e-24 * (X * C * X).sum(-1), 0.0, inv_kc)
    with np.errstate(divide="ignore"):
        kc_slip = 1.0 / inv_kc
    return np.where(_ratio(dfn, dft) <= m, kc_stick, kc_slip)


def kc_sticking_kkt(
    model: FingerModel, ta_nmm: float, link: int, c_mm: float
) -> tuple[float, float, float]:
    """Sticking (K_c, df_n/dT_a, df_t/dT_a) from the literal KKT system, one point.

    [[K, G], [Gᵀ, 0]] (dθ, df) = (X, 0) on the turning joints, G = [Γ_i, Γ^t_i]. A
    tangential column that is (numerically) a multiple of the normal one on the turning
    joints is dropped (df_t = 0); with no constraint left the finger is free. The second,
    independent form of :func:`contact_rates_sticking`.
    """
    theta = joint_angles(model, ta_nmm)
    cols = np.flatnonzero(free_joints(model, ta_nmm) | ~model.elastic)
    X = model.transmission[cols]
    K = np.diag(model.stiffness_nmm_per_rad[cols])
    G = np.stack(
        [
            gamma_row(model, theta, link, c_mm)[cols],
            tangential_gamma_row(model, theta, link, c_mm)[cols],
        ],
        axis=1,
    )
    keep = [j for j in (0, 1) if np.any(G[:, j] != 0)]
    if len(keep) == 2 and np.linalg.matrix_rank(G, tol=1e-10 * np.abs(G).max()) < 2:
        keep = [0]
    G = G[:, keep]
    m, q = len(cols), len(keep)
    A = np.block([[K, G], [G.T, np.zeros((q, q))]])
    sol = np.linalg.lstsq(A, np.concatenate([X, np.zeros(q)]), rcond=None)[0]
    f = dict(zip(keep, sol[m:], strict=True))
    comp = float(X @ sol[:m])
    kc = np.inf if comp <= 1e-12 * float(X @ np.linalg.solve(K, X)) else 1.0 / comp
    return kc, float(f.get(0, 0.0)), float(f.get(1, 0.0))

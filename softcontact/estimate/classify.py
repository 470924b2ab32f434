"""Name the contacting phalanx, link and position from a measured K_c (paper §5.2, §6.2).

The model's first-contact K_c (docs/model.md §5) at the measured contact configuration is
evaluated on a grid of links × fractions; each grid point explains the measured K_c with a
Gaussian likelihood of variance σ_fit² + (ρ·K_model)² (fit uncertainty plus a relative model
uncertainty ρ).

- The **call** (phalanx, link, fraction) maximises the posterior with a uniform prior along
  each phalanx's length and over phalanges: p(P) ∝ Σ_{points on P} w·likelihood. These are
  the reported ``p_mcp``, ``p_pip``, ``p_dip``.
- The **confidence** is that posterior of the call. Where the measured K_c (±1σ) falls in
  the overlap of two phalanges' model ranges (docs/model.md §5: above ~22 N·mm the DIP values
  fall into the PIP ones) the call is structurally ambiguous, whatever the prior says: the
  confidence is then capped by the profile share ℓ_call / Σ_P ℓ_P (ℓ_P the best likelihood
  anywhere on phalanx P, near 1/2 inside an overlap), and ``overlap`` is set so the
  estimate says ``ambiguous`` rather than give a confident guess. The same holds when
  another phalanx's range lies within one total standard error (fit and model) of the K_c:
  MCP and PIP ranges are 3 % apart, less than a typical K_c uncertainty, so contacts next
  to the PIP joint (MCP-like K_c) and MCP contacts at the top of the MCP range are
  ``ambiguous`` too — their phalanx call is still the more probable one.

Two contact hypotheses (``modes``) are weighed together. **Sliding** is the frictionless
contact of the paper (the contact point slides along the link); **sticking** holds it
tangentially too (docs/model.md §5's K_c with the tangential row, :mod:`softcontact.model`),
which stiffens the finger, most on the PIP links. The posterior is joint over (mode, link,
fraction) with a mode prior ``sticking_prior``; a sticking point that needs a friction
ratio |df_t/df_n| above ``max_friction_coefficient`` (or a pulling normal force) is
impossible and dropped. The phalanx probabilities are marginals over modes, the overlap
test and the profile cap run over every (mode, phalanx) range, so a K_c that sliding puts on
one phalanx and sticking on another is ambiguous, and ``p_sticking`` / ``contact_mode``
report the mode. ``modes=("sliding",)`` is the frictionless classifier alone.

Link-level guesses within the MCP phalanx carry little information (links 1–4 differ by
under 6 %), which the fraction interval shows.

Pure numpy.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import ndtr

from softcontact.config import PHALANGES
from softcontact.errors import ModelError
from softcontact.model import (
    FingerModel,
    free_joints,
    gamma_row,
    joint_angles,
    kc_first_contact,
    tangential_gamma_row,
)

__all__ = [
    "DEFAULT_FRACTIONS",
    "MODES",
    "Classification",
    "KcTable",
    "PathRatio",
    "classify_kc",
    "model_kc_grid",
    "model_sticking_grid",
]

#: Contact hypotheses, in the order grids are stacked.
MODES = ("sliding", "sticking")
#: Contact positions considered, as fractions of the link length.
DEFAULT_FRACTIONS = np.linspace(0.01, 0.99, 99)
#: The reported interval of a contact's fraction (``fraction_lo``..``fraction_hi``): these
#: quantiles of the posterior on its link, the central 95 %.
POSITION_INTERVAL = (0.025, 0.975)
#: Gram determinant below this share of |Γ|²|Γ^t|² (C-weighted): rows parallel (the model's
#: criterion in :func:`softcontact.model.contact_rates_sticking`).
_RANK_TOL = 1e-20

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Classification:
    phalanx: str
    link: int  # 1-based
    fraction: float
    fraction_lo: float
    fraction_hi: float
    kc_model_nmm_per_rad: float
    probabilities: dict[str, float]
    confidence: float
    dip_position: str | None
    p_dip_a: float | None
    #: True when the measured K_c lies far outside every phalanx's model range.
    out_of_range: bool
    #: True when K_c falls where two phalanges' model ranges overlap.
    overlap: bool = False
    #: ``sliding`` or ``sticking``: the more probable contact mode given the data. The link
    #: is that of this mode's most likely point on the called phalanx, the fraction the
    #: posterior median on that link over every hypothesis, the model K_c that of the
    #: hypothesis most probable there (:func:`_locate`).
    contact_mode: str = "sliding"
    #: Posterior probability of the sticking hypothesis (0 when it was not considered).
    p_sticking: float = 0.0
    #: Per friction hypothesis, the log of the likelihood of the data summed over the
    #: positions under the position prior (up to one constant), for learning the friction
    #: prior from many contacts (:mod:`softcontact.estimate.pooling`); None without
    #: friction hypotheses.
    friction_log_evidence: tuple[float, ...] | None = None


@dataclass(frozen=True)
class OpeningRatio:
    """The opening's look at a contact (docs/model.md §9.2): the stiffness of the opening
    branch over the closing's, measured over the same stretch of θ_a just above contact,
    ``ratio`` ± ``ratio_sd``, with what each friction hypothesis predicts there
    (``predicted``, (nμ, n_links, nf): 1 where the contact does not slip) and the model's
    error ``model_sd``.

    A contact that slipped while closing slides back on the opening with its friction
    turned round, and reads K_c(−μ)/K_c(+μ) (0.5–0.9 on the DIP) there; a frictionless or
    sticking contact retraces its path and reads 1. A slipping contact may stick again
    before the opening reaches the stretch, so a slipping hypothesis allows anything from
    its ratio to 1."""

    ratio: float
    ratio_sd: float
    predicted: ArrayLike
    model_sd: float
    #: The share of slipping contacts that stick again before the opening reaches the
    #: stretch, and so read what a contact that never slipped reads.
    restick: float = 0.3


@dataclass(frozen=True)
class PathRatio:
    """A longer look at the path after contact (docs/model.md §7): the secant over a longer
    window, ``long_kc`` ± ``long_kc_sd`` (N·mm/rad), and its ratio to the K_c window's,
    ``ratio`` ± ``ratio_sd`` (the two fits' errors are independent: the ratio's is the
    short window's error beyond the long one's), with the ratio each hypothesis predicts,
    sliding and sticking ((n_links,) or (n_links, nf), each with its SD).

    A sticking contact's secants barely rise after contact (about 1.06 from 1.5 to 5 N·mm
    on the DIP), a sliding one's rise by 1.15–1.25: the ratio tells them apart where K_c
    alone cannot (a sticking contact at A reads the K_c of a sliding one at B)."""

    long_kc: float
    long_kc_sd: float
    ratio: float
    ratio_sd: float
    sliding: ArrayLike
    sliding_sd: ArrayLike
    sticking: ArrayLike
    sticking_sd: ArrayLike


def model_kc_grid(
    model: FingerModel, ta_nmm: float, fractions: NDArray[np.float64]
) -> NDArray[np.float64]:
    """(n_links, n_fractions) first-contact K_c at torque T_a (N·mm/rad)."""
    L = model.link_length_mm
    return np.stack(
        [kc_first_contact(model, ta_nmm, j + 1, fractions * L[j]) for j in range(model.n_joints)]
    )


def _sticking_link(
    C: FloatArray, X: FloatArray, e: FloatArray, tn: FloatArray, tt: FloatArray, c: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Sticking (K_c, friction ratio) on one link, (nt, nf), from c-polynomial coefficients.

    The normal row is Γ = c·e + tn (e = 1 for joints up to the link), the tangential row tt
    does not depend on c, so every C-weighted product is a polynomial in c with (nt,)
    coefficients. The Gram determinant D = Σ_{j<k} C_j C_k (Γ_j Γ^t_k − Γ_k Γ^t_j)² is
    summed as squares (exactly 0 when a single compliant joint carries both rows); then
    Cramer's rule solves GᵀCG df = GᵀCX as in :func:`softcontact.model.contact_rates_sticking`.
    """

    def dot(u: FloatArray, v: FloatArray) -> FloatArray:
        return (C * u * v).sum(-1)[:, None]

    aa = c**2 * dot(e, e) + 2 * c * dot(e, tn) + dot(tn, tn)
    ax = c * dot(e, X) + dot(tn, X)
    ab = c * dot(e, tt) + dot(tn, tt)
    bb, bx, xx = dot(tt, tt), dot(tt, X), dot(X, X)
    cc = C[:, :, None] * C[:, None, :]
    p = e[None, :, None] * tt[:, None, :] - e[None, None, :] * tt[:, :, None]
    q = tn[:, :, None] * tt[:, None, :] - tn[:, None, :] * tt[:, :, None]
    P, Q, R = (0.5 * (cc * u * v).sum((-1, -2))[:, None] for u, v in ((p, p), (p, q), (q, q)))
    gram = c**2 * P + 2 * c * Q + R
    full = gram > _RANK_TOL * aa * bb
    Ds = np.where(full, gram, 1.0)
    dfn = np.where(
        full, (bb * ax - ab * bx) / Ds, np.where(aa > 0, ax / np.where(aa > 0, aa, 1), 0)
    )
    dft = np.where(full, (aa * bx - ab * ax) / Ds, 0.0)
    inv_kc = xx - ax * dfn - bx * dft
    inv_kc = np.where(inv_kc <= 1e-13 * xx, 0.0, inv_kc)
    with np.errstate(divide="ignore", invalid="ignore"):
        kc = 1.0 / inv_kc
        ratio = np.abs(dft) / dfn
    return kc, np.where(dft == 0, 0.0, np.where(dfn > 0, ratio, np.inf))


def model_sticking_grid(
    model: FingerModel, ta_nmm: NDArray[np.float64] | float, fractions: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Sticking K_c (N·mm/rad) and friction ratio |df_t/df_n| on links × fractions.

    Returns two arrays of shape (nt, n_links, nf) for a 1-D ``ta_nmm`` (nt,), or (n_links,
    nf) for a scalar. The same numbers as :func:`softcontact.model.kc_first_contact_sticking`
    and :func:`softcontact.model.sticking_friction_ratio`, computed once per torque rather
    than per grid point (the table build runs it on 801 torques). Ratio +inf: the normal
    force would not grow, sticking is impossible.
    """
    scalar = np.ndim(ta_nmm) == 0
    ta = np.atleast_1d(np.asarray(ta_nmm, dtype=float))
    fr = np.asarray(fractions, dtype=float)
    theta = joint_angles(model, ta)
    C = np.where(free_joints(model, ta) | ~model.elastic, model.compliance, 0.0)
    zero = np.zeros(ta.size)
    n = model.n_joints
    kcs, ratios = [], []
    for i in range(n):
        e = (np.arange(n) <= i).astype(float)
        tn = gamma_row(model, theta, i + 1, zero)
        tt = tangential_gamma_row(model, theta, i + 1, zero)
        kc, ratio = _sticking_link(
            C, model.transmission, e, tn, tt, fr[None, :] * model.link_length_mm[i]
        )
        kcs.append(kc)
        ratios.append(ratio)
    kc_all, ratio_all = np.stack(kcs, axis=1), np.stack(ratios, axis=1)
    return (kc_all[0], ratio_all[0]) if scalar else (kc_all, ratio_all)


def _slip_link(
    C: FloatArray,
    X: FloatArray,
    e: FloatArray,
    tn: FloatArray,
    tt: FloatArray,
    c: FloatArray,
    mu: float,
) -> FloatArray:
    """K_c (nt, nf) of a contact slipping on the friction-cone edge with coefficient μ.

    The force acts along W = Γ + s·μ·Γ^t (s the sign of the sticking solution's df_t), the
    constraint is the normal one: df_n = ΓᵀCX / ΓᵀCW, 1/K_c = XᵀCX − df_n·XᵀCW; every
    product is a polynomial in c as in :func:`_sticking_link`.
    """

    def dot(u: FloatArray, v: FloatArray) -> FloatArray:
        return (C * u * v).sum(-1)[:, None]

    aa = c**2 * dot(e, e) + 2 * c * dot(e, tn) + dot(tn, tn)
    ax = c * dot(e, X) + dot(tn, X)
    ab = c * dot(e, tt) + dot(tn, tt)
    bx, xx = dot(tt, X), dot(X, X)
    s = np.sign(aa * bx - ab * ax)  # sign of df_t of the sticking solution (Cramer)
    den = aa + s * mu * ab
    ok = den > 0
    dfn = np.where(ok, ax / np.where(ok, den, 1.0), 0.0)
    inv_kc = xx - dfn * (ax + s * mu * bx)
    inv_kc = np.where(inv_kc <= 1e-13 * xx, 0.0, inv_kc)
    with np.errstate(divide="ignore"):
        return 1.0 / inv_kc


def model_friction_grid(
    model: FingerModel,
    ta_nmm: NDArray[np.float64],
    fractions: NDArray[np.float64],
    friction_coefficients: Sequence[float],
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """K_c (N·mm/rad) of a first contact with friction coefficient μ, for each μ asked for.

    For every (T_a, μ, link, fraction): the sticking K_c where the contact's friction ratio
    is at most μ, else the K_c of a contact slipping on the friction-cone edge — the numbers
    of :func:`softcontact.model.kc_first_contact_friction`, computed per torque rather than
    per point; μ = 0 is the frictionless contact. Returns (nt, nμ, n_links, nf) K_c and the
    matching "sticks" mask (True where the contact sticks and sticking differs from sliding,
    i.e. the ratio is > 0).
    """
    kc, sticks, _ = _friction_tables(model, ta_nmm, fractions, friction_coefficients)
    return kc, sticks


def _friction_tables(
    model: FingerModel,
    ta_nmm: ArrayLike,
    fractions: ArrayLike,
    friction_coefficients: Sequence[float],
    *,
    opening: bool = False,
    sticking: tuple[FloatArray, FloatArray] | None = None,
) -> tuple[FloatArray, NDArray[np.bool_], FloatArray | None]:
    """:func:`model_friction_grid`'s K_c and sticks mask and, with ``opening``,
    :func:`model_opening_ratio_grid`'s ratios, from one sticking grid (``sticking``, if the
    caller has it) and one forward slipping grid."""
    ta = np.atleast_1d(np.asarray(ta_nmm, dtype=float))
    fr = np.asarray(fractions, dtype=float)
    mus = [float(m) for m in friction_coefficients]
    kc_stick, ratio = model_sticking_grid(model, ta, fr) if sticking is None else sticking
    ahead = _slip_grid(model, ta, fr, mus)
    mu_arr = np.asarray(mus)[None, :, None, None]
    held = ratio[:, None] <= mu_arr
    kc = np.where(held, kc_stick[:, None], ahead)
    back_over_ahead = None
    if opening:
        back = _slip_grid(model, ta, fr, [-m for m in mus])
        with np.errstate(divide="ignore", invalid="ignore"):
            r = np.where(ratio[:, None] > mu_arr, back / ahead, 1.0)
        back_over_ahead = np.where(np.isfinite(r) & (r > 0), r, 1.0)
    return kc, held & (ratio[:, None] > 0), back_over_ahead


def _slip_grid(
    model: FingerModel, ta: FloatArray, fr: FloatArray, mus: Sequence[float]
) -> FloatArray:
    """(nt, nμ, n_links, nf) K_c of a first contact slipping on the friction-cone edge with
    each μ; a negative μ turns the friction round (the contact slipping back)."""
    theta = joint_angles(model, ta)
    C = np.where(free_joints(model, ta) | ~model.elastic, model.compliance, 0.0)
    zero = np.zeros(ta.size)
    n = model.n_joints
    slip = np.empty((ta.size, len(mus), n, fr.size))
    for i in range(n):
        e = (np.arange(n) <= i).astype(float)
        tn = gamma_row(model, theta, i + 1, zero)
        tt = tangential_gamma_row(model, theta, i + 1, zero)
        c = fr[None, :] * model.link_length_mm[i]
        for k, mu in enumerate(mus):
            slip[:, k, i] = _slip_link(C, model.transmission, e, tn, tt, c, mu)
    return slip


def model_opening_ratio_grid(
    model: FingerModel,
    ta_nmm: NDArray[np.float64],
    fractions: NDArray[np.float64],
    friction_coefficients: Sequence[float],
) -> NDArray[np.float64]:
    """(nt, nμ, n_links, nf) what the opening's stiffness reads over the closing's just
    above a first contact, per friction hypothesis (docs/model.md §9.2): 1 for a contact
    that does not slip (frictionless, or sticking: both retrace their path), and
    K_c(−μ)/K_c(+μ) for one slipping on the cone's edge, whose friction has turned round
    when it slides back on the opening."""
    ratio = _friction_tables(model, ta_nmm, fractions, friction_coefficients, opening=True)[2]
    assert ratio is not None
    return ratio


def _interp_rows(table: FloatArray, ta_grid: FloatArray, ta_nmm: float) -> FloatArray:
    """Linear interpolation of (nt, ...) rows at T_a, clamped; non-finite entries nearest."""
    step = ta_grid[1] - ta_grid[0]
    x = min(max(float((ta_nmm - ta_grid[0]) / step), 0.0), ta_grid.size - 1.0)
    i = min(int(x), ta_grid.size - 2)
    w = x - i
    out = (1.0 - w) * table[i] + w * table[i + 1]
    # A non-finite entry in either row makes its interpolated value non-finite (inf·0 is
    # NaN), so rows whose blend is finite everywhere have none.
    if np.isfinite(out).all():
        return out
    bad = ~(np.isfinite(table[i]) & np.isfinite(table[i + 1]))
    if np.any(bad):
        out = np.where(bad, table[i + 1] if w >= 0.5 else table[i], out)
    return out


@dataclass(frozen=True, eq=False)
class KcTable:
    """First-contact K_c precomputed on a torque grid, interpolated linearly in T_a.

    The estimator looks K_c up once per contact; computing the 7 × 99 model values afresh
    each time costs more than the rest of the estimate. Holds the sliding (frictionless)
    grid and, from :meth:`build`, the sticking grid and its friction ratio.
    """

    ta_nmm: NDArray[np.float64]  # (nt,) uniform grid
    kc: NDArray[np.float64]  # (nt, n_links, nf), sliding
    fractions: NDArray[np.float64]
    kc_sticking: NDArray[np.float64] | None = None  # (nt, n_links, nf)
    friction_ratio: NDArray[np.float64] | None = None  # (nt, n_links, nf), |df_t/df_n|
    #: Friction coefficients μ of :meth:`at_friction` (empty: none tabulated).
    friction_coefficients: tuple[float, ...] = ()
    kc_friction: NDArray[np.float64] | None = None  # (nt, nμ, n_links, nf)
    sticks_friction: NDArray[np.bool_] | None = None  # (nt, nμ, n_links, nf)
    #: Opening over closing stiffness per friction hypothesis (:func:`model_opening_ratio_grid`).
    opening_ratio: NDArray[np.float64] | None = None  # (nt, nμ, n_links, nf)

    @classmethod
    def build(
        cls,
        model: FingerModel,
        *,
        ta_max_nmm: float = 40.0,
        step_nmm: float = 0.05,
        fractions: NDArray[np.float64] = DEFAULT_FRACTIONS,
        friction_coefficients: Sequence[float] = (),
    ) -> KcTable:
        """Tabulate sliding and sticking K_c, and K_c for each friction coefficient given."""
        ta = np.arange(0.0, ta_max_nmm + step_nmm / 2, step_nmm)
        L = model.link_length_mm
        kc = np.stack(
            [
                kc_first_contact(model, ta[:, None], j + 1, fractions[None, :] * L[j])
                for j in range(model.n_joints)
            ],
            axis=1,
        )
        kc_stick, ratio = model_sticking_grid(model, ta, fractions)
        mus = tuple(float(m) for m in friction_coefficients)
        kc_mu = sticks_mu = opening = None
        if mus:
            kc_mu, sticks_mu, opening = _friction_tables(
                model, ta, fractions, mus, opening=True, sticking=(kc_stick, ratio)
            )
        fr = np.asarray(fractions, dtype=float)
        return cls(ta, kc, fr, kc_stick, ratio, mus, kc_mu, sticks_mu, opening)

    def at(self, ta_nmm: float) -> NDArray[np.float64]:
        """(n_links, nf) sliding K_c at T_a (clamped to the grid)."""
        return _interp_rows(self.kc, self.ta_nmm, ta_nmm)

    def at_sticking(self, ta_nmm: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(n_links, nf) sticking K_c and friction ratio at T_a (clamped to the grid)."""
        if self.kc_sticking is None or self.friction_ratio is None:
            raise ModelError("this KcTable holds no sticking grid (build it with KcTable.build)")
        return (
            _interp_rows(self.kc_sticking, self.ta_nmm, ta_nmm),
            _interp_rows(self.friction_ratio, self.ta_nmm, ta_nmm),
        )

    def at_friction(self, ta_nmm: float) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
        """(nμ, n_links, nf) K_c per friction coefficient and its sticks mask at T_a."""
        if self.kc_friction is None or self.sticks_friction is None:
            raise ModelError("this KcTable holds no friction grid (friction_coefficients)")
        step = self.ta_nmm[1] - self.ta_nmm[0]
        i = min(max(round(float((ta_nmm - self.ta_nmm[0]) / step)), 0), self.ta_nmm.size - 1)
        return _interp_rows(self.kc_friction, self.ta_nmm, ta_nmm), self.sticks_friction[i]

    def at_opening(self, ta_nmm: float) -> NDArray[np.float64]:
        """(nμ, n_links, nf) opening over closing stiffness per friction hypothesis at T_a."""
        if self.opening_ratio is None:
            raise ModelError("this KcTable holds no friction grid (friction_coefficients)")
        return _interp_rows(self.opening_ratio, self.ta_nmm, ta_nmm)


# --------------------------------------------------------------------------------------
# classify_kc, step by step. Arrays are (n_modes, n_links, n_fractions).
# --------------------------------------------------------------------------------------


def _path_loglik(
    r: PathRatio, kc_grid: FloatArray, rel_var: FloatArray, sticks: NDArray[np.bool_], dof: float
) -> FloatArray:
    """Log-likelihood of the longer secant and of the ratio under each hypothesis."""
    pred = _per_hypothesis(r.sliding, r.sticking, sticks)
    pred_sd = _per_hypothesis(r.sliding_sd, r.sticking_sd, sticks)
    long_pred = kc_grid * pred
    long_sd = np.sqrt(r.long_kc_sd**2 + (rel_var + (pred_sd / pred) ** 2) * long_pred**2)
    ratio_sd = np.sqrt(r.ratio_sd**2 + pred_sd**2)
    return log_likelihood((r.long_kc - long_pred) / long_sd, long_sd, dof) + log_likelihood(
        (r.ratio - pred) / ratio_sd, ratio_sd, dof
    )


def _within_dip(
    loglik: FloatArray,
    path_ratio: PathRatio | None,
    opening: OpeningRatio | None,
    kc_grid: FloatArray,
    rel_var: FloatArray,
    sticks: NDArray[np.bool_],
    dof: float,
) -> FloatArray:
    """The log-likelihood the DIP's position and mode are weighed with, once K_c has named
    the DIP: the path shape's in place of K_c's (it holds K_c's information), and the
    opening's beside it. Both are modelled on the last link alone, so they tell where on
    the DIP and in which mode, not which phalanx."""
    if path_ratio is not None:
        loglik = _path_loglik(path_ratio, kc_grid, rel_var, sticks, dof)
    if opening is not None:
        if np.shape(opening.predicted) != kc_grid.shape:
            raise ModelError(
                f"opening.predicted has shape {np.shape(opening.predicted)}, "
                f"the hypotheses {kc_grid.shape}"
            )
        loglik = loglik + _opening_loglik(opening)
    return loglik


def _opening_loglik(op: OpeningRatio) -> FloatArray:
    """Log-likelihood of the opening's ratio under each hypothesis: a Gaussian about 1
    where the contact does not slip. Where it slips, a mixture: with weight ``restick``
    the same Gaussian (it stuck again), else a box from its predicted ratio up to 1 (it
    slides back over some or all of the stretch) blurred by that Gaussian."""
    pred = np.asarray(op.predicted, dtype=float)
    sd = math.hypot(op.ratio_sd, op.model_sd)
    z1 = (op.ratio - 1.0) / sd
    still = math.exp(-0.5 * z1**2) / (sd * math.sqrt(2.0 * math.pi))
    width = np.maximum(1.0 - pred, 1e-9)
    box = (ndtr(-z1) - ndtr((pred - op.ratio) / sd)) / width
    slip = op.restick * still + (1.0 - op.restick) * np.maximum(box, 0.0)
    density = np.where(pred < 1.0 - 1e-9, slip, still)
    return np.log(np.maximum(density, 1e-300))


def _per_hypothesis(
    sliding: ArrayLike, sticking: ArrayLike | None, sticks: NDArray[np.bool_]
) -> FloatArray:
    """(n_modes, n_links, nf) of a per-link (n_links,) or per-point (n_links, nf) quantity
    given for sliding and for sticking contacts, each hypothesis taking its own."""

    def points(a: ArrayLike) -> FloatArray:
        a = np.asarray(a, dtype=float)
        return a[:, None] if a.ndim == 1 else a

    slide = points(sliding)
    stick = slide if sticking is None else points(sticking)
    return np.where(sticks, stick[None], slide[None])


def _mode_grids(
    model: FingerModel,
    ta_nmm: float,
    fr: FloatArray,
    modes: tuple[str, ...],
    grid: FloatArray | None,
    grid_sticking: FloatArray | None,
    friction_ratio: FloatArray | None,
) -> tuple[FloatArray, FloatArray]:
    """Model K_c per mode, stacked, and the friction ratio each point needs (0: sliding)."""
    unknown = [m for m in modes if m not in MODES]
    if unknown or not modes or len(set(modes)) != len(modes):
        raise ModelError(f"modes must be distinct names from {MODES}, got {modes!r}")
    kcs, ratios = [], []
    for mode in modes:
        if mode == "sliding":
            g = model_kc_grid(model, ta_nmm, fr) if grid is None else np.asarray(grid, float)
            kcs.append(g)
            ratios.append(np.zeros_like(g))
        else:
            if grid_sticking is None or friction_ratio is None:
                g_s, r_s = model_sticking_grid(model, ta_nmm, fr)
                grid_sticking = g_s if grid_sticking is None else grid_sticking
                friction_ratio = r_s if friction_ratio is None else friction_ratio
            kcs.append(np.asarray(grid_sticking, dtype=float))
            ratios.append(np.asarray(friction_ratio, dtype=float))
    return np.stack(kcs), np.stack(ratios)


def _log_prior(
    model: FingerModel,
    fr: FloatArray,
    modes: tuple[str, ...],
    ratio: FloatArray,
    sticking_prior: float,
    max_friction_coefficient: float,
) -> FloatArray:
    """log prior weight of each (mode, link, fraction); −inf where impossible.

    Uniform along each phalanx's length and over phalanges; the mode prior (1 − π, π) over
    the modes asked for, renormalised (a single mode has weight 1). A sticking point needing
    a friction ratio above the limit, or a pulling normal force (ratio +inf), is dropped.
    """
    logw = _position_log_prior(
        tuple(model.phalanx), np.asarray(model.link_length_mm, float).tobytes(), fr.size
    )
    prior = np.array([sticking_prior if m == "sticking" else 1.0 - sticking_prior for m in modes])
    with np.errstate(divide="ignore"):
        log_mode = np.log(prior / prior.sum()) if len(modes) > 1 else np.zeros(1)
    possible = np.isfinite(ratio) & (ratio <= max_friction_coefficient)
    return np.where(possible, logw[None] + log_mode[:, None, None], -np.inf)


@functools.lru_cache(maxsize=64)
def _position_log_prior(phalanx: tuple[str, ...], lengths: bytes, nf: int) -> FloatArray:
    """(n_links, nf) log prior, uniform along each phalanx's length (its links weighted by
    their lengths, ``lengths`` their float64 bytes) and over phalanges; the same for every
    contact of a finger, so computed once (read-only)."""
    phal = np.array(phalanx)
    L = np.frombuffer(lengths, dtype=np.float64)
    logw = np.zeros((len(phalanx), nf))
    for p in PHALANGES:
        on = phal == p
        if np.any(on):
            logw[on] = np.log(L[on] / L[on].sum())[:, None] - np.log(nf)
    logw.setflags(write=False)
    return logw


@functools.lru_cache(maxsize=64)
def _phalanx_links(phalanx: tuple[str, ...]) -> dict[str, NDArray[np.int64]]:
    """Link indices (0-based, read-only) of each phalanx the finger has, in
    :data:`PHALANGES` order: the same for every contact of a finger, so computed once."""
    phal = np.array(phalanx)
    links = {p: np.flatnonzero(phal == p) for p in PHALANGES if np.any(phal == p)}
    for on in links.values():
        on.setflags(write=False)
    return links


def _phalanx_posterior(
    lp: FloatArray, links: dict[str, NDArray[np.int64]], present: list[str]
) -> dict[str, float]:
    """p(phalanx | K_c): the joint posterior summed over modes, links and fractions."""
    top = float(lp.max())
    per_phalanx = {
        p: float(np.exp(lp[:, links[p]] - top).sum()) if p in present else 0.0 for p in PHALANGES
    }
    total = sum(per_phalanx.values())
    return {p: v / total for p, v in per_phalanx.items()}


def _mode_ranges(
    kc_grid: FloatArray,
    possible: NDArray[np.bool_],
    links: dict[str, NDArray[np.int64]],
    present: list[str],
) -> list[tuple[str, float, float]]:
    """(phalanx, lo, hi) model K_c range of every mode on every phalanx, possible points."""
    # Every mode and link at once, then per phalanx over its links; the impossible points
    # masked out of min and max.
    lo_l = np.where(possible, kc_grid, np.inf).min(axis=2)
    hi_l = np.where(possible, kc_grid, -np.inf).max(axis=2)
    has_l = possible.any(axis=2)
    per = [
        (lo_l[:, links[p]].min(axis=1), hi_l[:, links[p]].max(axis=1), has_l[:, links[p]].any(1))
        for p in present
    ]
    return [
        (p, float(lo[m]), float(hi[m]))
        for m in range(kc_grid.shape[0])
        for p, (lo, hi, has) in zip(present, per, strict=True)
        if has[m]
    ]


def _overlap(
    ranges: list[tuple[str, float, float]], best_p: str, kc: float, kc_sd: float, k_sd: float
) -> bool:
    """K_c (±k_sd) where two phalanges' ranges overlap, whichever modes they come from, or
    another phalanx's range within one total standard error ``k_sd`` of it (the fit's and
    the model's relative uncertainty together: a K_c measured precisely still rests on a
    model good to a few percent). ``kc_sd`` (the fit's alone) is kept for callers."""
    codes = np.array([PHALANGES.index(r[0]) for r in ranges])
    lo_r = np.array([r[1] for r in ranges])
    hi_r = np.array([r[2] for r in ranges])
    # Every pair a < b at once: their common range, where it is not empty.
    lo, hi = np.maximum.outer(lo_r, lo_r), np.minimum.outer(hi_r, hi_r)
    order = np.arange(codes.size)
    upper = order[:, None] < order[None, :]
    pairs = upper & (codes[:, None] != codes[None, :]) & (lo < hi)
    if np.any(pairs & (kc + k_sd >= lo) & (kc - k_sd <= hi)):
        return True
    return any(q != best_p and max(lo - kc, kc - hi, 0.0) <= k_sd for q, lo, hi in ranges)


def _hypothesis_order(mass: FloatArray, sticks: NDArray[np.bool_], contact_mode: str) -> list[int]:
    """Hypotheses (modes or friction coefficients) by posterior mass of the reported mode's
    points, most probable first: the link reported is taken from the first."""
    own = sticks if contact_mode == "sticking" else ~sticks
    per = np.where(own, mass, 0.0).sum(axis=(1, 2))
    return [int(k) for k in np.argsort(-per, kind="stable")]


def _locate(
    loglik: FloatArray,
    lp: FloatArray,
    on: NDArray[np.int64],
    mode_order: list[int],
    fr: FloatArray,
) -> tuple[int, int, int, float, float]:
    """(hypothesis, link index, fraction index, lo, hi) on the called phalanx (its links
    ``on``).

    - The link: that of the most likely point in the first hypothesis of ``mode_order``
      that has a possible point on the phalanx. (On the MCP, whose links' K_c ranges barely
      overlap, this names the link right more often than the posterior's median along the
      phalanx would: 59 % against 37 % of the right-phalanx MCP calls of the cached
      simulated and engine corpora.)
    - The fraction: the median, on that link, of the log posterior ``lp`` summed over every
      hypothesis. On a DIP of one link (the nominal finger's) it is the point of the same
      posterior that names the DIP position: at or past ``dip_ab_boundary`` exactly when
      p(B) ≥ 0.5. The most likely point of one hypothesis could lie past the boundary of a
      contact named A.
    - lo..hi: the central :data:`POSITION_INTERVAL` of that posterior on that link.
    - The hypothesis: the most probable one at the fraction."""
    m = next((k for k in mode_order if np.isfinite(loglik[k, on]).any()), mode_order[0])
    sub = loglik[m, on]
    link_idx = int(on[int(np.unravel_index(int(np.argmax(sub)), sub.shape)[0])])
    on_link = lp[:, link_idx]
    cum = np.cumsum(np.exp(on_link - float(on_link.max())).sum(axis=0))
    lo_q, hi_q = POSITION_INTERVAL
    at = np.searchsorted(cum, np.multiply((0.5, lo_q, hi_q), cum[-1])).clip(0, fr.size - 1)
    fi, lo_i, hi_i = (int(i) for i in at)
    return int(np.argmax(on_link[:, fi])), link_idx, fi, float(fr[lo_i]), float(fr[hi_i])


def _dip_share(
    lp: FloatArray, dip_links: NDArray[np.int64], fr: FloatArray, boundary: float
) -> tuple[str, float]:
    """DIP position A/B and p(A | DIP), summed over modes (``dip_links``: the DIP's links)."""
    w = np.exp(lp[:, dip_links] - float(lp.max()))
    a = float(w[..., fr < boundary].sum())
    b = float(w[..., fr >= boundary].sum())
    p_a = a / (a + b) if a + b > 0 else 0.5
    return ("A" if p_a >= 0.5 else "B"), p_a


def log_likelihood(z: FloatArray, sd: FloatArray, dof: float) -> FloatArray:
    """Log density, up to a constant, of a measured K_c that lies ``z`` SDs (``sd``) from a
    hypothesis: Student-t with ``dof`` degrees of freedom, Gaussian for ``dof = inf``.

    The t's constant depends on ν alone, so the posterior needs only the kernel; the
    −log(sd) term weighs hypotheses whose SD differs (ρ·K_c grows with K_c).
    """
    if math.isinf(dof):
        return -0.5 * z**2 - np.log(sd)
    return -0.5 * (dof + 1.0) * np.log1p(z**2 / dof) - np.log(sd)


def classify_kc(
    model: FingerModel,
    ta_lookup_nmm: float,
    kc_nmm_per_rad: float,
    kc_sd_nmm_per_rad: float,
    *,
    model_rel_uncertainty: float,
    dip_ab_boundary: float,
    kc_error_dof: float = math.inf,
    fractions: NDArray[np.float64] | None = None,
    grid: NDArray[np.float64] | None = None,
    modes: Sequence[str] = MODES,
    sticking_prior: float = 0.5,
    max_friction_coefficient: float = math.inf,
    grid_sticking: NDArray[np.float64] | None = None,
    friction_ratio: NDArray[np.float64] | None = None,
    friction_hypotheses: tuple[NDArray[np.float64], NDArray[np.bool_]] | None = None,
    friction_prior: Sequence[float] = (),
    kc_excess: NDArray[np.float64] | None = None,
    kc_excess_sd: NDArray[np.float64] | None = None,
    kc_excess_sticking: NDArray[np.float64] | None = None,
    kc_excess_sticking_sd: NDArray[np.float64] | None = None,
    path_ratio: PathRatio | None = None,
    opening: OpeningRatio | None = None,
) -> Classification:
    """Posterior over contact modes, phalanges, best link and fraction for a measured K_c.

    Parameters
    ----------
    ta_lookup_nmm : torque whose preshaping configuration is the contact configuration, N·mm.
    kc_nmm_per_rad, kc_sd_nmm_per_rad : the measured K_c and its 1-σ uncertainty, N·mm/rad.
    model_rel_uncertainty : relative model uncertainty ρ (dimensionless).
    dip_ab_boundary : fraction of link 7 separating DIP positions A and B.
    kc_error_dof : degrees of freedom ν of the Student-t likelihood of K_c about each
        hypothesis (:func:`log_likelihood`); ``inf`` is the Gaussian.
    fractions : (nf,) fractions of the link length to consider (default 0.01..0.99).
    grid : (n_links, nf) sliding model K_c at ``ta_lookup_nmm`` if already known (e.g.
        :meth:`KcTable.at`); computed from the model otherwise.
    modes : contact hypotheses to weigh, from ``("sliding", "sticking")``.
    sticking_prior : prior probability of sticking when both modes are weighed.
    max_friction_coefficient : the largest friction coefficient μ to allow; sticking points
        needing |df_t/df_n| > μ are impossible. Default: no limit.
    grid_sticking, friction_ratio : (n_links, nf) sticking K_c and friction ratio at
        ``ta_lookup_nmm`` if already known (:meth:`KcTable.at_sticking`); else computed.
    friction_hypotheses : (K_c, sticks), each (nμ, n_links, nf), from
        :meth:`KcTable.at_friction`: instead of ``modes``, weigh a contact with each
        tabulated friction coefficient μ, sticking where its friction ratio allows and
        slipping on the friction-cone edge elsewhere. ``p_sticking`` is then the posterior
        mass of the sticking points.
    friction_prior : prior weight of each friction hypothesis (normalised; empty: equal).
    kc_excess, kc_excess_sd : (n_links,) or (n_links, nf) what the measured K_c reads over
        the model's first-contact K_c on each link (and position), and that ratio's SD: a
        secant over a window after contact takes in the stiffening that follows it
        (docs/model.md §7). Default: 1, 0.
    kc_excess_sticking, kc_excess_sticking_sd : the same for the sticking hypotheses
        (default: ``kc_excess``, ``kc_excess_sd``).
    path_ratio : a longer window's secant and its ratio to the K_c one, with each
        hypothesis's ratio. When given and K_c names the DIP, the position, DIP A/B and
        mode are weighed with the likelihood of the longer secant (predicted as the
        hypothesis's K_c times its ratio) and of the ratio, two independent measurements,
        over the DIP's hypotheses (the path is modelled on the last link only); the
        phalanx probabilities are K_c's, and the reported model K_c stays the K_c
        window's.
    opening : the opening's stiffness over the closing's just above contact, with each
        friction hypothesis's prediction ((nμ, n_links, nf), like ``friction_hypotheses``).
        Weighed like ``path_ratio``: within the DIP, once K_c has named it.
    """
    fr = DEFAULT_FRACTIONS if fractions is None else np.asarray(fractions, dtype=float)
    if friction_hypotheses is not None:
        kc_grid = np.asarray(friction_hypotheses[0], dtype=float)
        sticks = np.asarray(friction_hypotheses[1], dtype=bool)
        modes = tuple("sliding" for _ in range(kc_grid.shape[0]))
        w = np.asarray(friction_prior, dtype=float) if len(friction_prior) else np.ones(len(modes))
        if w.shape != (len(modes),) or not np.all(w >= 0) or w.sum() <= 0:
            raise ModelError(f"friction_prior needs {len(modes)} weights >= 0, got {w}")
        with np.errstate(divide="ignore"):
            log_mu = np.log(w / w.sum())[:, None, None]
        # _log_prior of the frictionless mode alone: every point possible, mode weight 1.
        lengths = np.asarray(model.link_length_mm, float).tobytes()
        log_position = _position_log_prior(tuple(model.phalanx), lengths, fr.size)[None]
        logw = np.where(np.isfinite(kc_grid), log_position + log_mu, -np.inf)
    else:
        log_position = None
        modes = tuple(modes)
        kc_grid, ratio = _mode_grids(
            model, ta_lookup_nmm, fr, modes, grid, grid_sticking, friction_ratio
        )
        sticks = np.broadcast_to(
            np.array([m == "sticking" for m in modes])[:, None, None], kc_grid.shape
        )
        logw = _log_prior(model, fr, modes, ratio, sticking_prior, max_friction_coefficient)
    possible = np.isfinite(logw)
    if not possible.any():
        raise ModelError("no contact hypothesis is possible (friction limit too low?)")
    rel_var = model_rel_uncertainty**2
    if kc_excess is not None:
        e = _per_hypothesis(kc_excess, kc_excess_sticking, sticks)
        kc_grid = kc_grid * e
        if kc_excess_sd is not None:
            sd_e = _per_hypothesis(kc_excess_sd, kc_excess_sticking_sd, sticks)
            rel_var = rel_var + (sd_e / e) ** 2
    sd = np.sqrt(kc_sd_nmm_per_rad**2 + rel_var * kc_grid**2)
    z = (kc_nmm_per_rad - kc_grid) / sd
    loglik = np.where(possible, log_likelihood(z, sd, kc_error_dof), -np.inf)
    lp = loglik + logw
    links = _phalanx_links(tuple(model.phalanx))
    present = [p for p, on in links.items() if possible[:, on].any()]
    probs = _phalanx_posterior(lp, links, present)
    best_p = max(present, key=lambda p: probs[p])
    confidence = probs[best_p]
    k_sd = float(np.sqrt(kc_sd_nmm_per_rad**2 + (model_rel_uncertainty * kc_nmm_per_rad) ** 2))
    ranges = _mode_ranges(kc_grid, possible, links, present)
    overlap = _overlap(ranges, best_p, kc_nmm_per_rad, kc_sd_nmm_per_rad, k_sd)
    if overlap:
        profile = {p: float(np.exp(loglik[:, links[p]].max() - loglik.max())) for p in present}
        confidence = min(confidence, profile[best_p] / sum(profile.values()))
    if best_p == "DIP" and (path_ratio is not None or opening is not None):
        on = np.zeros(kc_grid.shape[1], dtype=bool)
        on[links["DIP"]] = True
        loglik = _within_dip(loglik, path_ratio, opening, kc_grid, rel_var, sticks, kc_error_dof)
        loglik = np.where(possible & on[None, :, None], loglik, -np.inf)
        lp = loglik + logw
    mass = np.exp(lp - float(lp.max()))
    p_stick = float(mass[sticks].sum() / mass.sum())
    contact_mode = "sticking" if (p_stick > 0.5 or modes == ("sticking",)) else "sliding"
    order = _hypothesis_order(mass, sticks, contact_mode)
    m, link_idx, fi, lo, hi = _locate(loglik, lp, links[best_p], order, fr)
    dip_pos, p_a = (
        _dip_share(lp, links["DIP"], fr, dip_ab_boundary) if best_p == "DIP" else (None, None)
    )
    return Classification(
        phalanx=best_p,
        link=link_idx + 1,
        fraction=float(fr[fi]),
        fraction_lo=lo,
        fraction_hi=hi,
        kc_model_nmm_per_rad=float(kc_grid[m, link_idx, fi]),
        probabilities=probs,
        confidence=float(confidence),
        dip_position=dip_pos,
        p_dip_a=p_a,
        out_of_range=bool(np.min(np.abs(z[possible])) > 4.0),
        overlap=overlap,
        contact_mode=contact_mode,
        p_sticking=p_stick,
        friction_log_evidence=(
            None if log_position is None else _evidence(loglik + log_position, possible)
        ),
    )


def _evidence(log_joint: FloatArray, possible: NDArray[np.bool_]) -> tuple[float, ...]:
    """log Σ over links and positions of exp(``log_joint``), per hypothesis (first axis),
    over the ``possible`` points (−inf where a hypothesis has none)."""
    x = np.where(possible & np.isfinite(log_joint), log_joint, -np.inf)
    top = x.max(axis=(1, 2))
    safe = np.where(np.isfinite(top), top, 0.0)
    with np.errstate(divide="ignore"):
        total = np.log(np.exp(x - safe[:, None, None]).sum(axis=(1, 2))) + safe
    return tuple(float(v) for v in total)

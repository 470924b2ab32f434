"""Name the contacting phalanx, link and position from a measured K_c (paper §5.2, §6.2).

The model's first-contact K_c (model.md §5) at the measured contact configuration is
evaluated on a grid of links × fractions; each grid point explains the measured K_c with a
Gaussian likelihood of variance σ_fit² + (ρ·K_model)² (fit uncertainty plus a relative model
uncertainty ρ).

- The **call** (phalanx, link, fraction) maximises the posterior with a uniform prior along
  each phalanx's length and over phalanges: p(P) ∝ Σ_{points on P} w·likelihood. These are
  the reported ``p_mcp``, ``p_pip``, ``p_dip``.
- The **confidence** is that posterior of the call. Where the measured K_c (±1σ) falls in
  the overlap of two phalanges' model ranges (model.md §5: above ~22 N·mm the DIP values
  fall into the PIP ones) the call is structurally ambiguous, whatever the prior says: the
  confidence is then capped by the profile share ℓ_call / Σ_P ℓ_P (ℓ_P the best likelihood
  anywhere on phalanx P, near 1/2 inside an overlap), and ``overlap`` is set so the
  estimate says ``ambiguous`` rather than give a confident guess. The same holds when
  another phalanx's range lies within one standard error of the fit from the measured K_c:
  MCP and PIP ranges are 3 % apart, less than a typical K_c uncertainty, so contacts next
  to the PIP joint (MCP-like K_c) and MCP contacts at the top of the MCP range are
  ``ambiguous`` too — their phalanx call is still the more probable one.

Link-level guesses within the MCP phalanx carry little information (links 1–4 differ by
under 6 %), which the fraction interval shows.

Pure numpy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from softcontact.model import FingerModel, kc_first_contact

__all__ = ["DEFAULT_FRACTIONS", "Classification", "KcTable", "classify_kc", "model_kc_grid"]

PHALANGES = ("MCP", "PIP", "DIP")
#: Contact positions considered, as fractions of the link length.
DEFAULT_FRACTIONS = np.linspace(0.01, 0.99, 99)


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


def model_kc_grid(
    model: FingerModel, ta_nmm: float, fractions: NDArray[np.float64]
) -> NDArray[np.float64]:
    """(n_links, n_fractions) first-contact K_c at torque T_a (N·mm/rad)."""
    L = model.link_length_mm
    return np.stack(
        [kc_first_contact(model, ta_nmm, j + 1, fractions * L[j]) for j in range(model.n_joints)]
    )


@dataclass(frozen=True, eq=False)
class KcTable:
    """First-contact K_c precomputed on a torque grid, interpolated linearly in T_a.

    The estimator looks K_c up once per contact; computing the 7 × 99 model values afresh
    each time costs more than the rest of the estimate.
    """

    ta_nmm: NDArray[np.float64]  # (nt,) uniform grid
    kc: NDArray[np.float64]  # (nt, n_links, nf)
    fractions: NDArray[np.float64]

    @classmethod
    def build(
        cls,
        model: FingerModel,
        *,
        ta_max_nmm: float = 40.0,
        step_nmm: float = 0.05,
        fractions: NDArray[np.float64] = DEFAULT_FRACTIONS,
    ) -> KcTable:
        ta = np.arange(0.0, ta_max_nmm + step_nmm / 2, step_nmm)
        L = model.link_length_mm
        kc = np.stack(
            [
                kc_first_contact(model, ta[:, None], j + 1, fractions[None, :] * L[j])
                for j in range(model.n_joints)
            ],
            axis=1,
        )
        return cls(ta, kc, np.asarray(fractions, dtype=float))

    def at(self, ta_nmm: float) -> NDArray[np.float64]:
        """(n_links, nf) K_c at T_a (clamped to the grid)."""
        step = self.ta_nmm[1] - self.ta_nmm[0]
        x = float(np.clip((ta_nmm - self.ta_nmm[0]) / step, 0.0, self.ta_nmm.size - 1.0))
        i = min(int(x), self.ta_nmm.size - 2)
        w = x - i
        return (1.0 - w) * self.kc[i] + w * self.kc[i + 1]


def classify_kc(
    model: FingerModel,
    ta_lookup_nmm: float,
    kc_nmm_per_rad: float,
    kc_sd_nmm_per_rad: float,
    *,
    model_rel_uncertainty: float,
    dip_ab_boundary: float,
    fractions: NDArray[np.float64] | None = None,
    grid: NDArray[np.float64] | None = None,
) -> Classification:
    """Posterior over phalanges, best link and fraction for a measured K_c.

    Parameters
    ----------
    ta_lookup_nmm : torque whose preshaping configuration is the contact configuration.
    kc_nmm_per_rad, kc_sd_nmm_per_rad : the measured K_c and its 1-σ uncertainty.
    fractions : (nf,) fractions of the link length to consider (default 0.01..0.99).
    grid : (n_links, nf) model K_c at ``ta_lookup_nmm`` if already known (e.g. interpolated
        from a precomputed table); computed from the model otherwise.
    """
    fr = DEFAULT_FRACTIONS if fractions is None else np.asarray(fractions, dtype=float)
    if grid is None:
        grid = model_kc_grid(model, ta_lookup_nmm, fr)  # (nl, nf)
    sd = np.sqrt(kc_sd_nmm_per_rad**2 + (model_rel_uncertainty * grid) ** 2)
    z = (kc_nmm_per_rad - grid) / sd
    loglik = -0.5 * z**2 - np.log(sd)
    # Uniform prior along each phalanx's length: weight each point by its share of length.
    phal = np.array(model.phalanx)
    L = model.link_length_mm
    logw = np.zeros_like(loglik)
    present = [p for p in PHALANGES if np.any(phal == p)]
    for p in present:
        on = phal == p
        logw[on] = np.log(L[on] / L[on].sum())[:, None] - np.log(fr.size)
    lp = loglik + logw
    top = float(lp.max())
    per_phalanx = {
        p: float(np.exp(lp[phal == p] - top).sum()) if p in present else 0.0 for p in PHALANGES
    }
    total = sum(per_phalanx.values())
    probs = {p: v / total for p, v in per_phalanx.items()}
    best_p = max(present, key=lambda p: probs[p])
    confidence = probs[best_p]
    k_sd = float(np.sqrt(kc_sd_nmm_per_rad**2 + (model_rel_uncertainty * kc_nmm_per_rad) ** 2))
    ranges = {p: (float(grid[phal == p].min()), float(grid[phal == p].max())) for p in present}
    overlap = False
    for i, p in enumerate(present):
        for q in present[i + 1 :]:
            lo = max(ranges[p][0], ranges[q][0])
            hi = min(ranges[p][1], ranges[q][1])
            if lo < hi and kc_nmm_per_rad + k_sd >= lo and kc_nmm_per_rad - k_sd <= hi:
                overlap = True
    # Near-overlap: another phalanx's range lies within one (fit) standard error of the
    # measured K_c, as for contacts right next to the PIP joint, whose K_c is MCP-like.
    for q in present:
        if q != best_p:
            lo, hi = ranges[q]
            gap = max(lo - kc_nmm_per_rad, kc_nmm_per_rad - hi, 0.0)
            if gap <= kc_sd_nmm_per_rad:
                overlap = True
    if overlap:
        profile = {p: float(np.exp(loglik[phal == p].max() - loglik.max())) for p in present}
        confidence = min(confidence, profile[best_p] / sum(profile.values()))
    on = np.flatnonzero(phal == best_p)
    sub = loglik[on]
    li, fi = np.unravel_index(int(np.argmax(sub)), sub.shape)
    link_idx = int(on[li])
    frac = float(fr[fi])
    near = np.flatnonzero(np.abs(z[link_idx]) <= 2.0)
    lo, hi = (float(fr[near].min()), float(fr[near].max())) if near.size else (frac, frac)
    dip_pos = None
    p_a = None
    if best_p == "DIP":
        on_dip = phal == "DIP"
        w = np.exp(lp[on_dip] - top)
        a = float(w[:, fr < dip_ab_boundary].sum())
        b = float(w[:, fr >= dip_ab_boundary].sum())
        p_a = a / (a + b) if a + b > 0 else 0.5
        dip_pos = "A" if p_a >= 0.5 else "B"
    out_of_range = bool(np.min(np.abs(z)) > 4.0)
    return Classification(
        phalanx=best_p,
        link=link_idx + 1,
        fraction=frac,
        fraction_lo=lo,
        fraction_hi=hi,
        kc_model_nmm_per_rad=float(grid[link_idx, fi]),
        probabilities=probs,
        confidence=float(confidence),
        dip_position=dip_pos,
        p_dip_a=p_a,
        out_of_range=out_of_range,
        overlap=overlap,
    )

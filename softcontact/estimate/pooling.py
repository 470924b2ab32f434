"""The friction prior learned from a run's contacts (docs/model.md §9.3).

Near the DIP's A/B boundary a contact's K_c does not tell the object's friction μ from the
contact's position: each μ puts the same K_c at another place. Alone, such a contact is
called by ``friction_prior``. But the contacts of one run are mostly grasps of the same
objects, and each of them, wherever it lies, says a little about μ through its K_c, its
path and its opening. Together they say much more than one.

:func:`fit_friction_prior` pools them (empirical Bayes). Contact i has the evidence
L_ik = p(data_i | μ_k), summed over its positions under their prior
(``Classification.friction_log_evidence``). The weights w of the μ the run's contacts share
maximise

    F(w) = Σ_i log Σ_k w_k·L_ik + α·Σ_k w0_k·log w_k,   Σ_k w_k = 1,

the marginal log-likelihood of the contacts, with the pipeline's prior w0 counting as α
contacts (``friction_prior_pseudocount``; a Dirichlet prior). Expectation–maximisation
climbs F to its maximum, which is unique since F is concave in w:
w_k ← (Σ_i r_ik + α·w0_k) / (n + α), with r_ik = w_k·L_ik / Σ_j w_j·L_ij the share of
contact i's evidence that falls on μ_k. No contact leaves w = w0; a μ with w0_k = 0 stays
at 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["FrictionPriorFit", "fit_friction_prior"]

#: EM stops when no weight moves by more than this in one step ...
_TOLERANCE = 1e-12
#: ... or after this many steps.
_MAX_STEPS = 10_000


@dataclass(frozen=True)
class FrictionPriorFit:
    """The friction prior learned from ``contacts`` contacts: ``weights`` (normalised, one
    per coefficient), from the normalised pipeline prior ``prior``, in ``steps`` EM steps."""

    coefficients: tuple[float, ...]
    weights: tuple[float, ...]
    prior: tuple[float, ...]
    contacts: int
    steps: int

    @classmethod
    def from_record(cls, record: object) -> FrictionPriorFit | None:
        """The fit from its record in a manifest (``dataclasses.asdict`` of one, read back
        from JSON); None for no record or one that is not a fit's."""
        if not isinstance(record, dict):
            return None
        try:
            return cls(
                tuple(float(m) for m in record["coefficients"]),
                tuple(float(w) for w in record["weights"]),
                tuple(float(w) for w in record["prior"]),
                int(record["contacts"]),
                int(record["steps"]),
            )
        except (TypeError, KeyError, ValueError):
            return None

    def describe(self) -> str:
        """``friction prior from 32 contacts: μ 0 0.83, 0.15 0.09, ...``."""
        pairs = zip(self.coefficients, self.weights, strict=True)
        parts = ", ".join(f"{m:g} {w:.2f}" for m, w in pairs)
        return f"friction prior from {self.contacts} contacts: μ {parts}"


def fit_friction_prior(
    log_evidence: ArrayLike,
    coefficients: tuple[float, ...],
    prior: tuple[float, ...],
    pseudocount: float,
) -> FrictionPriorFit:
    """The friction prior of a run's contacts (see the module docstring).

    Parameters
    ----------
    log_evidence : (n, k) log L_ik up to one constant per contact (rows with no finite
        value are left out).
    coefficients : the k friction coefficients μ_k.
    prior : their pipeline prior weights w0 (any positive scale; empty: equal).
    pseudocount : α > 0, how many contacts the prior counts for.
    """
    k = len(coefficients)
    w0 = np.asarray(prior, dtype=float) if len(prior) else np.ones(k)
    if w0.shape != (k,) or not np.all(w0 >= 0) or w0.sum() <= 0 or not pseudocount > 0:
        raise ValueError(f"need {k} prior weights >= 0 (not all 0) and a pseudocount > 0")
    w0 = w0 / w0.sum()
    ev = np.asarray(log_evidence, dtype=float).reshape(-1, k)
    # Where w0 is 0 so is every w: a contact with evidence only there tells nothing.
    ev = ev[(np.isfinite(ev) & (w0 > 0)).any(axis=1)]
    # Each row scaled to its own maximum: the constant per contact cancels in r_ik.
    top = np.where(np.isfinite(ev) & (w0 > 0), ev, -np.inf).max(axis=1, keepdims=True)
    with np.errstate(invalid="ignore"):
        like = np.where(np.isfinite(ev), np.exp(np.minimum(ev - top, 0.0)), 0.0)
    w, steps = w0.copy(), 0
    while ev.shape[0] and steps < _MAX_STEPS:
        share = like * w
        share /= share.sum(axis=1, keepdims=True)
        new = (share.sum(axis=0) + pseudocount * w0) / (ev.shape[0] + pseudocount)
        steps += 1
        moved = float(np.max(np.abs(new - w)))
        w = new
        if moved <= _TOLERANCE:
            break
    return FrictionPriorFit(
        tuple(float(m) for m in coefficients),
        tuple(float(v) for v in w),
        tuple(float(v) for v in w0),
        int(ev.shape[0]),
        steps,
    )

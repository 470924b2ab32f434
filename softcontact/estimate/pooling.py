"""What a run's contacts share, learned from them all: the friction prior (docs/model.md
§9.3) and the current-to-torque gain (§9.4).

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

import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

__all__ = ["FrictionPriorFit", "GainFit", "fit_friction_prior", "fit_run_gain"]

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


@dataclass(frozen=True)
class GainFit:
    """The gain correction one finger's closings share (docs/model.md §9.4): from
    ``closings`` per-closing corrections, their precision-weighted ``mean`` (± ``mean_sd``)
    and the spread ``tau`` of the true gains between closings beyond their measurement
    error; ``gains`` and ``sds``: each closing's correction pooled with the others'."""

    closings: int
    mean: float
    mean_sd: float
    tau: float
    gains: tuple[float, ...]
    sds: tuple[float, ...]
    #: Closings left out of the fit: their own gain is not the others' (:data:`GAIN_OUTLIER_Z`).
    outliers: int = 0

    def describe(self) -> str:
        """``gain 0.998 ± 0.004 from 32 closings (spread between them 0.000)``."""
        out = f"; {self.outliers} left out, off the straight free curve" if self.outliers else ""
        return (
            f"gain {self.mean:.3f} ± {self.mean_sd:.3f} from {self.closings} closings "
            f"(spread between them {self.tau:.3f}{out})"
        )

    def posterior(self, gain: float, sd: float) -> tuple[float, float]:
        """A closing's gain (value, SD) given its own correction ``gain`` ± ``sd`` and the
        closings of this fit: μ + B (g − μ), variance B s² + (1 − B)² V, B = τ²/(τ² + s²)
        (:func:`fit_run_gain`)."""
        tau2 = self.tau**2
        shrink = tau2 / (tau2 + sd**2)
        var = shrink * sd**2 + (1.0 - shrink) ** 2 * self.mean_sd**2
        return self.mean + shrink * (gain - self.mean), math.sqrt(var)

    @classmethod
    def from_record(cls, record: object) -> GainFit | None:
        """The fit's summary from its :meth:`record` read back from JSON (no per-closing
        values); None for anything else."""
        if not isinstance(record, dict):
            return None
        try:
            return cls(
                int(record["closings"]),
                float(record["mean"]),
                float(record["mean_sd"]),
                float(record["tau"]),
                (),
                (),
                int(record["outliers"]),
            )
        except (TypeError, KeyError, ValueError):
            return None

    def record(self) -> dict[str, float | int]:
        """The fit's summary for a manifest (the per-closing values are in the rows)."""
        return {"closings": self.closings, "mean": self.mean, "mean_sd": self.mean_sd,
                "tau": self.tau, "outliers": self.outliers}  # fmt: skip


#: A closing whose own gain lies further than this many SDs from the others' is not
#: measuring the same gain (its preshaping span is off the straight free curve: a joint
#: still held, a lag's transient): it is left out of the fit (docs/model.md §9.4).
GAIN_OUTLIER_Z = 3.0


def fit_run_gain(gains: ArrayLike, sds: ArrayLike) -> GainFit:
    """The gain correction of a finger's closings, each pooled with the others'
    (random effects, docs/model.md §9.4).

    Closing i measured g_i ± s_i. Its true gain is drawn about a common mean μ with a
    spread τ (τ = 0: one gain for all). τ² is the method-of-moments (DerSimonian–Laird)
    estimate: Q = Σ w_i (g_i − ḡ)², w_i = 1/s_i², and τ² = max(0, (Q − (n − 1)) /
    (Σw − Σw²/Σw)); μ is the mean weighted by 1/(s_i² + τ²), with variance V = 1/Σ 1/(s_i² +
    τ²). Each closing's gain is then its posterior mean μ + B_i (g_i − μ), with
    B_i = τ²/(τ² + s_i²), and variance B_i s_i² + (1 − B_i)² V. A closing further than
    :data:`GAIN_OUTLIER_Z` × √(s_i² + τ² + V) from μ is left out of the fit (repeated until
    the set holds, from the closings near the median, :func:`_robust_start`): what it
    measured is not the gain, which it takes from the others like every closing. The only
    closing keeps its own g_i ± s_i.
    """
    g = np.asarray(gains, dtype=float).ravel()
    s = np.asarray(sds, dtype=float).ravel()
    if g.shape != s.shape or g.size == 0 or not (np.all(np.isfinite(g)) and np.all(s > 0)):
        raise ValueError("need one finite gain and one SD > 0 per closing, at least one")
    keep = _robust_start(g, s)
    for _ in range(g.size):
        mean, var_mean, tau2 = _random_effects(g[keep], s[keep])
        new = np.abs(g - mean) <= GAIN_OUTLIER_Z * np.sqrt(s**2 + tau2 + var_mean)
        if np.array_equal(new, keep) or not new.any():
            break
        keep = new
    else:  # the set never held still: the fit of the last one
        mean, var_mean, tau2 = _random_effects(g[keep], s[keep])
    fit = GainFit(
        int(keep.sum()),
        mean,
        math.sqrt(var_mean),
        math.sqrt(tau2),
        (),
        (),
        int(g.size - keep.sum()),
    )
    post = [fit.posterior(float(gi), float(si)) for gi, si in zip(g, s, strict=True)]
    return replace(fit, gains=tuple(p for p, _ in post), sds=tuple(sd for _, sd in post))


def _robust_start(g: FloatArray, s: FloatArray) -> NDArray[np.bool_]:
    """The closings the fit starts from: within :data:`GAIN_OUTLIER_Z` of the median, in
    SDs of their own error and a spread from the median absolute deviation (an outlier
    would inflate the moment estimate of τ enough to hide itself)."""
    med = float(np.median(g))
    spread2 = max((1.4826 * float(np.median(np.abs(g - med)))) ** 2 - float(np.median(s**2)), 0.0)
    start = np.abs(g - med) <= GAIN_OUTLIER_Z * np.sqrt(s**2 + spread2)
    return start if start.sum() >= 2 else np.ones(g.size, dtype=bool)


def _random_effects(g: FloatArray, s: FloatArray) -> tuple[float, float, float]:
    """(μ, V, τ²) of :func:`fit_run_gain` for the closings given."""
    w = 1.0 / s**2
    fixed = float(np.sum(w * g) / np.sum(w))
    q = float(np.sum(w * (g - fixed) ** 2))
    denom = float(np.sum(w) - np.sum(w**2) / np.sum(w))
    tau2 = max(0.0, (q - (g.size - 1)) / denom) if denom > 0 else 0.0
    w_re = 1.0 / (s**2 + tau2)
    return float(np.sum(w_re * g) / np.sum(w_re)), 1.0 / float(np.sum(w_re)), tau2

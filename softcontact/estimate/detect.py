"""Contact detection and K_c measurement for one finger's closing (docs/model.md §7).

Input is the ingested actuation table of one (log, finger): time, motor current and angle,
and the filtered actuation torque T_a and actuator angle θ_a. The steps:

1. **Closing.** No motion (θ_a span below ``min_motion_rad``) ends here with ``no_motion``.
   The closing runs from motion start to the largest θ_a; the rest before it and any hold
   after it do not take part, nor do pauses and reversals inside it: only samples where the
   motor turns forward at a new maximum of θ_a are used (time in motion collapses the
   pauses). There the motor turns one way, so its friction current is compensated with a
   constant sign (a dead-band flicker of the sign at slow speeds, or a standstill, would
   otherwise shift T_a by i_f·gain at a fixed θ_a).
2. **Detection** on the part of the closing where every elastic joint turns (past the
   model's breakaway angle, so the preload-overcoming kink is not mistaken for contact).
   Every candidate instant k gets a continuous hinge of T_a on θ_a over local windows
   (``pre_window_nmm`` before, ``kc_window_nmm`` after). Contact is the first k whose
   stiffness ratio s_post/s_pre exceeds ``min_stiffness_ratio`` by more than
   ``min_significance`` standard errors and whose departure from the preshaping line, θ_a
   falling behind it, exceeds ``detect_threshold_rad`` once T_a has risen
   ``detect_persist_nmm`` further — persistently, beyond what noise explains. Detection
   compares stiffness over ``detect_window_nmm`` after each candidate and takes the
   strongest candidate of each passing run. Where none holds up and the model's joints
   break away at different torques, a second look on θ_a straightened by the model's free
   curve finds a contact right at the last breakaway (:func:`_straightened`).
3. **Refinement** backwards to where the departure starts: a change-point search in a
   fixed window around the first detection, minimising the profile likelihood of two
   continuous hinges fitted at once — T_a on θ_a (the stiffness jump, seen in any drive) and
   θ_a on time in motion (the speed drop, sharp under a torque ramp because the encoder is
   far less noisy than the current; a speed-up, as at a restart, tells nothing).
4. **K_c** is the robust (Huber) slope of T_a on θ_a over the ``kc_window_nmm`` after the
   refined instant, on unfiltered samples (white noise, honest uncertainty). With
   ``self_calibrate`` it is divided by g = s_pre / K_t,model, the measured over the model
   preshaping tangent stiffness, which cancels gain errors of the current-to-torque
   conversion (efficiency, torque constant) — the slope ratio does not depend on them.
   A g further than ``max_gain_correction`` from 1 is not a gain error but a span off the
   straight free curve (a breakpoint, a lag's transient): K_c is then left uncorrected.
   A detection whose K_c stays below ``min_stiffness_ratio`` × K_t was noise: the next
   candidate is tried.
4b. **The opening** (:func:`_opening_ratio`): where the log opens the finger again, the
   slope of T_a on θ_a on the opening over the closing's, on one stretch of θ_a just above
   contact. A contact that slipped with friction slides back with its friction turned
   round and opens softer; one that did not slip retraces its path (docs/model.md §9.2).
5. **Classification** of K_c against the model tables at the contact configuration — the
   preshaping configuration at the measured θ_a, which the encoder knows better than the
   current knows T_a — in :mod:`softcontact.estimate.classify`; contact force from Eq. 12 at
   the end of the K_c window.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from softcontact.config import PHALANGES, ActuatorConfig, EstimateConfig, PipelineConfig
from softcontact.estimate.classify import (
    Classification,
    KcTable,
    OpeningRatio,
    PathRatio,
    classify_kc,
)
from softcontact.estimate.excess import MAX_EXCESS, DipExcess, lag_factor
from softcontact.estimate.fitting import (
    HingeFit,
    LineFit,
    autocorrelation_inflation,
    hinge_scan,
    hinge_scans,
    kink_fit,
    line_fit,
    noise_sd,
    slope_sd_lagged,
)
from softcontact.estimate.pooling import GainFit
from softcontact.model import (
    FingerModel,
    actuator_angle,
    breakaway_torques,
    contact_rates,
    free_joints,
    joint_angles,
    tangent_stiffness,
    torque_from_actuator_angle,
)
from softcontact.signal.actuation import torque_gain_nmm_per_a
from softcontact.signal.dynamics import first_order_lag
from softcontact.signal.noise import median

__all__ = [
    "SEGMENT_LABELS",
    "ClassifyBasis",
    "EstimatorContext",
    "FingerEstimate",
    "estimate_finger",
    "reclassify",
]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class EstimatorContext:
    """Everything the per-finger estimator needs, derived once from the pipeline."""

    model: FingerModel
    settings: EstimateConfig
    #: N·mm of T_a per A of motor current: N·η·k_M·(r_1/r_s).
    gain_nmm_per_a: float
    friction_current_a: float
    #: Friction current while the motor turns backward (opening), A.
    friction_opening_a: float
    #: The finger's viscoelastic lag τ (s): the estimator works on T_a lagged by it.
    lag_s: float
    #: θ_a per motor radian: (r_s/r_1)/N.
    theta_per_motor_rad: float
    #: Final tangent stiffness of the free curve (every joint turning), N·mm/rad.
    kt_nmm_per_rad: float
    #: θ_a at which the last elastic joint leaves its stop.
    theta_break_rad: float
    ta_break_nmm: float
    kc_table: KcTable
    #: Below this dθ_a/dt (rad/s) a sample of the closing counts as standing still.
    moving_velocity_rad_s: float
    #: Breakpoints of the free curve θ_a(T_a) (piecewise linear), extended to 100 N·mm.
    free_ta_nmm: FloatArray
    free_theta_rad: FloatArray
    #: Per link: the relative stiffening after contact per N·mm and its SD (the settings'
    #: per-phalanx ``kc_stiffening_per_nmm``, ``kc_stiffening_sd_per_nmm``).
    stiffening_per_link: tuple[FloatArray, FloatArray]
    #: The DIP's excess over a longer K_c window, from the model (traced when first needed).
    dip_excess: DipExcess
    #: The gain an earlier run's closings of this finger shared (docs/model.md §9.4): a
    #: closing's own correction is pooled with it (:meth:`.GainFit.posterior`). None: each
    #: closing keeps its own.
    run_gain: GainFit | None = None

    @property
    def breaks_apart(self) -> bool:
        """Whether the model's elastic joints leave their stops at different torques (the
        breakaway second look then has a free curve to straighten)."""
        return bool(self.free_ta_nmm[1] < self.ta_break_nmm - 1e-6)

    @classmethod
    def from_pipeline(cls, cfg: PipelineConfig) -> EstimatorContext:
        """The context of a pipeline: its finger (and lag), actuator and estimate settings."""
        return cls.build(
            FingerModel.from_config(cfg.finger),
            cfg.actuator,
            cfg.estimate,
            rest_velocity_rad_s=cfg.ingest.rest_velocity_rad_s,
            lag_s=cfg.finger.lag_time_constant_s,
        )

    @classmethod
    def build(
        cls,
        model: FingerModel,
        actuator: ActuatorConfig,
        settings: EstimateConfig,
        *,
        rest_velocity_rad_s: float = 0.02,
        lag_s: float = 0.0,
    ) -> EstimatorContext:
        """Derive the context; ``rest_velocity_rad_s`` is ingest's dead band (a quarter of
        it separates slow motion from standstill here), ``lag_s`` the finger's lag time
        constant (``finger.lag_time_constant_s``)."""
        r1 = float(model.moment_arm_mm[0])
        gain = torque_gain_nmm_per_a(
            gear_ratio=actuator.gear_ratio,
            efficiency=actuator.efficiency,
            torque_constant_mnm_per_a=actuator.torque_constant_mnm_per_a,
            r1_mm=r1,
            spool_radius_mm=actuator.spool_radius_mm,
        )
        tb = float(np.max(breakaway_torques(model)))
        return cls(
            model=model,
            settings=settings,
            gain_nmm_per_a=gain,
            friction_current_a=actuator.friction_current_a,
            friction_opening_a=actuator.opening_friction_current_a,
            lag_s=float(lag_s),
            theta_per_motor_rad=(actuator.spool_radius_mm / r1) / actuator.gear_ratio,
            kt_nmm_per_rad=float(tangent_stiffness(model, tb + 1.0)),
            theta_break_rad=float(actuator_angle(model, tb)),
            ta_break_nmm=tb,
            kc_table=KcTable.build(model, friction_coefficients=_weighed_mus(settings)),
            moving_velocity_rad_s=0.25 * rest_velocity_rad_s,
            free_ta_nmm=(fta := np.unique(np.r_[0.0, breakaway_torques(model), 100.0])),
            free_theta_rad=actuator_angle(model, fta),
            stiffening_per_link=tuple(
                np.array([v[PHALANGES.index(p)] for p in model.phalanx], dtype=float)
                for v in (settings.kc_stiffening_per_nmm, settings.kc_stiffening_sd_per_nmm)
            ),
            dip_excess=DipExcess(
                model,
                base_nmm=settings.kc_window_nmm,
                full_nmm=settings.kc_window_long_nmm,
                floor_sd=settings.long_window_excess_sd,
            ),
        )


@dataclass
class FingerEstimate:
    """One row of contacts.parquet (see :data:`softcontact.schema.CONTACTS`) plus traces."""

    contact_detected: bool = False
    status: str = "ok"
    message: str = ""
    t_contact_s: float | None = None
    ta_contact_nmm: float | None = None
    theta_a_contact_rad: float | None = None
    kc_measured_nmm_per_rad: float | None = None
    kc_sd_nmm_per_rad: float | None = None
    kc_model_nmm_per_rad: float | None = None
    phalanx: str | None = None
    link: int | None = None
    position_fraction: float | None = None
    position_fraction_lo: float | None = None
    position_fraction_hi: float | None = None
    dip_position: str | None = None
    confidence: float = 0.0
    p_mcp: float | None = None
    p_pip: float | None = None
    p_dip: float | None = None
    #: ``sliding`` (frictionless, the paper's contact) or ``sticking``: the hypothesis that
    #: explains K_c better (docs/model.md §9); None without contact.
    contact_mode: str | None = None
    p_sticking: float | None = None
    #: The opening's stiffness over the closing's just above contact (docs/model.md §9.2):
    #: 1 for a contact that retraces its path, below 1 for one that slipped; None where the
    #: log has no opening that tells.
    opening_ratio: float | None = None
    p_dip_a: float | None = None
    contact_force_n: float | None = None
    #: Measured over model preshaping stiffness (``self_calibrate``); K_c and T_a at contact
    #: are divided by it. 1 when not corrected.
    gain_correction: float | None = None
    #: Per-sample traces: ka_nmm_per_rad, residual_rad, segment.
    traces: dict[str, Any] = field(default_factory=dict)
    #: What the classification rests on, to classify the contact again under another
    #: friction prior (:func:`reclassify`); None without a classified contact.
    basis: ClassifyBasis | None = None

    def row(self) -> dict[str, Any]:
        return {k: v for k, v in self.__dict__.items() if k not in _NOT_COLUMNS}


#: FingerEstimate attributes that are not contacts.parquet columns.
_NOT_COLUMNS = frozenset({"traces", "basis"})


def _weighed_mus(settings: EstimateConfig) -> tuple[float, ...]:
    """The friction coefficients to tabulate: none when only the frictionless contact is
    weighed (the sliding grid is that hypothesis)."""
    mus = tuple(settings.friction_coefficients)
    return () if all(m == 0 for m in mus) else mus


def _first_at_least(envelope: FloatArray, values: FloatArray) -> NDArray[np.int64]:
    """Index of the first sample whose (non-decreasing) envelope reaches each value."""
    return np.searchsorted(envelope, values, side="left").astype(np.int64)


def _first_reaching(envelope: FloatArray, value: float) -> int:
    """:func:`_first_at_least` of one value."""
    return int(envelope.searchsorted(value, side="left"))


def detection_reach_nmm(cfg: EstimateConfig) -> float:
    """The torque rise after a candidate instant that detection and its K_c window need."""
    return max(cfg.kc_window_nmm, cfg.detect_window_nmm)


def _scan_start(thf: FloatArray, theta_rad: float) -> int:
    """The first forward sample whose θ_a has come ``_BREAK_MARGIN_RAD`` past ``theta_rad``
    (a breakaway angle): where the stiffness scan starts."""
    return int(np.searchsorted(np.maximum.accumulate(thf), theta_rad + _BREAK_MARGIN_RAD))


#: Segment codes inside the estimator; :func:`estimate_finger` returns the labels.
_REST, _PRESHAPING, _CONTACT = 0, 1, 2
#: The labels of ``traces["segment"]``, in code order.
SEGMENT_LABELS = ("rest", "preshaping", "contact")
_SEGMENT_LABELS = np.array(SEGMENT_LABELS, dtype=object)
#: How far past the last breakaway (θ_a, rad) the scan starts: the corner the breakaway
#: leaves in θ_a(T_a), rounded by the filter and the lag, is behind it.
_BREAK_MARGIN_RAD = 0.03
#: A DIP-range contact's path shape is measured over at least this many K_c windows:
#: below twice the window a sticking and a sliding contact's secants differ by under 0.04.
_SHAPE_MIN_WINDOWS = 2.0


def _labelled_segments(fn: Callable[..., FingerEstimate]) -> Callable[..., FingerEstimate]:
    """Turn the integer segment codes used inside the estimator into their labels."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> FingerEstimate:
        est = fn(*args, **kwargs)
        est.traces["segment"] = _SEGMENT_LABELS[est.traces["segment"]]
        return est

    return wrapper


@dataclass(frozen=True, eq=False)
class ForwardMotion:
    """Step 1's result: the samples where the motor turns forward at a new maximum of θ_a
    (indices ``idx`` into the log) and the signals on them, the torques lagged by τ."""

    idx: NDArray[np.int64]
    thraw: FloatArray  # θ_a from the unfiltered encoder, rad
    thf: FloatArray  # filtered θ_a, rad
    tt: FloatArray  # time, s
    tf: FloatArray  # filtered T_a, friction sign +1, lagged, N·mm
    traw: FloatArray  # unfiltered T_a, the same, N·mm
    t_move: FloatArray  # time in motion (pauses collapsed), s
    env: FloatArray  # running maximum of tf, N·mm
    #: First sample past the model's breakaway (every joint turning).
    r0: int
    #: White-noise SD of the unlagged, unfiltered T_a over the closing (N·mm) and the log's
    #: sample step (s): with the lag they fix the noise correlation of ``traw``.
    noise_nmm: float = float("nan")
    step_s: float = float("nan")
    #: The opening after the closing (:func:`_opening_samples`): indices into the log, θ_a
    #: from the encoder and unfiltered T_a (lagged, friction sign −1) where the motor turns
    #: back at a new minimum of θ_a. Empty where the log has no opening.
    back_idx: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    back_th: FloatArray = field(default_factory=lambda: np.zeros(0))
    back_ta: FloatArray = field(default_factory=lambda: np.zeros(0))
    #: Filtered T_a on the forward samples *not* lagged (friction sign +1), for a lagged
    #: finger only (:func:`lag_slopes`); empty without a lag.
    tq: FloatArray = field(default_factory=lambda: np.zeros(0))


@dataclass(frozen=True, eq=False)
class StiffnessScan:
    """Step 2's result: every candidate instant's hinge and its stiffness-jump z score."""

    k: NDArray[np.int64]  # candidate indices into the forward samples
    fit: HingeFit
    z: FloatArray
    passing: NDArray[np.int64]  # positions in ``k`` with a significant jump


@dataclass(frozen=True)
class ContactMeasurement:
    """Step 4's result at one refined instant: K_c with its SD and gain correction, or why
    there is none (``too_short``: the log ends inside the K_c window; ``rejected``: the
    stiffening did not reach the threshold)."""

    kc_idx: int
    theta_c_rad: float
    ta_c_nmm: float  # T_a at contact from the preshaping line (uncorrected)
    rise_nmm: float  # T_a rise over the K_c window
    outcome: str  # ok | too_short | rejected
    kc_nmm_per_rad: float = float("nan")
    kc_sd_nmm_per_rad: float = float("nan")
    gain: float = 1.0
    gain_sd: float = 0.0
    note: str = ""
    #: The window (N·mm of T_a after contact) whose secant K_c stands for: the longer DIP
    #: window's is brought back to ``kc_window_nmm``'s.
    window_nmm: float = float("nan")
    #: A DIP-range contact's longer look at its path (:func:`_path_shape`), or None.
    shape: PathShape | None = None
    #: The window's lag slopes (:func:`lag_slopes`); empty without a lag.
    lag_slopes: tuple[float, ...] = ()


@dataclass(frozen=True)
class PathShape:
    """Step 4's longer look at a DIP-range contact's path: the raw secant over
    ``window_nmm`` after contact (no excess divided out) with its SD, and its ratio to the
    ``kc_window_nmm`` secant with the ratio's SD."""

    window_nmm: float
    kc_nmm_per_rad: float
    kc_sd_nmm_per_rad: float
    ratio: float
    ratio_sd: float
    #: The lag slopes (:func:`lag_slopes`) of the long window and of the short one.
    lag_slopes: tuple[float, ...] = ()
    short_lag_slopes: tuple[float, ...] = ()


@dataclass(frozen=True)
class ChangePoint:
    """Step 3's result: the refined contact instant (index into the forward samples) and the
    first and last candidate instants within one standard error of it (profile likelihood)."""

    idx: int
    lo: int
    hi: int


@_labelled_segments
def estimate_finger(
    t_s: FloatArray,
    current_a: FloatArray,
    motor_position_rad: FloatArray,
    ta_nmm: FloatArray,
    theta_a_rad: FloatArray,
    direction: NDArray[np.integer],
    *,
    ctx: EstimatorContext,
) -> FingerEstimate:
    """Estimate the contact state of one closing. Arrays are per sample, time-ordered.

    The steps of the module docstring, each a function: :func:`_closing_span`,
    :func:`_forward_motion`, :func:`_stiffness_scan`, :func:`_confirmed` and
    :func:`_refine`, :func:`_measure_contact`, then classification. ``traces["segment"]`` of
    the result labels every sample ``rest``, ``preshaping`` or ``contact``.
    """
    t = np.asarray(t_s, dtype=float)
    cur = np.asarray(current_a, dtype=float)
    phi = np.asarray(motor_position_rad, dtype=float)
    ta_f = np.asarray(ta_nmm, dtype=float)
    th_f = np.asarray(theta_a_rad, dtype=float)
    dirn = np.asarray(direction, dtype=float)
    est = FingerEstimate()
    est.traces = _traces(ctx, ta_f, th_f, t.size)
    if t.size < 10 or not all(np.isfinite(a).all() for a in (t, cur, phi, ta_f, th_f)):
        est.status = "bad_input"
        est.message = "fewer than 10 samples or non-finite values"
        return est
    span = _closing_span(ctx, phi, th_f)
    if isinstance(span, str):
        est.status, est.message = "no_motion", span
        est.traces["segment"][:] = _REST
        return est
    i0, i_end, th_raw_all = span
    seg = est.traces["segment"]
    seg[:i0] = _REST
    seg[i0 : i_end + 1] = _PRESHAPING
    seg[i_end + 1 :] = _REST
    fm = _forward_motion(ctx, t, cur, ta_f, th_f, dirn, th_raw_all, i0, i_end)
    if isinstance(fm, str):
        est.status, est.message = "too_short", fm
        return est
    scan = _stiffness_scan(ctx, fm)
    if isinstance(scan, str):
        est.status, est.message = "too_short", scan
        return est
    rejected: list[str] = []
    meas = _first_contact(ctx, fm, scan, rejected)
    early = meas is None and (meas := _early_contact(ctx, fm, rejected)) is not None
    if meas is None:
        _no_contact(est, ctx, fm, scan, rejected)
        return est
    _fill_contact(est, ctx, fm, meas, early=early)
    return est


def _first_contact(
    ctx: EstimatorContext, fm: ForwardMotion, scan: StiffnessScan, rejected: list[str]
) -> ContactMeasurement | None:
    """Steps 2b-4: the first confirmed detection whose K_c holds up, refined and measured;
    the ones that did not hold up are appended to ``rejected``."""
    cfg = ctx.settings
    for found in _confirmed(ctx, fm, scan):
        cp = _refine(
            found, fm.env, fm.thraw, fm.traw, fm.t_move, fm.r0, fm.thf.size,
            cfg.pre_window_nmm, cfg.kc_window_nmm,
        )  # fmt: skip
        meas = _measured_kc(ctx, fm, cp)
        if meas.outcome != "rejected":
            return meas
        rejected.append(f"t = {fm.tt[cp.idx]:.3f} s (K_c {meas.kc_nmm_per_rad:.2f})")
    return None


def _straightened(ctx: EstimatorContext, fm: ForwardMotion) -> ForwardMotion | None:
    """Step 2's second look, for a contact right after the last joint leaves its stop.

    The scan starts ``_BREAK_MARGIN_RAD`` past that breakaway, so a contact within it has
    no preshaping side and its jump goes unseen; before the breakaway the free curve is
    stiffer (a joint still held), so a window reaching back across it sees no jump either.
    Where the model's joints break away at different torques, θ_a is straightened by the
    model's own free curve: each sample moves by θ_line(T_a) − θ_free(T_a), the all-free
    line extended below the breakaway minus the free curve (filtered T_a: no noise in the
    regressor; zero from the breakaway on), and the scan starts past the first breakaway.
    The free path is then one straight line and a contact anywhere on it a kink. ``None``
    where the joints break away together (nothing to straighten).
    """
    fta, fth = ctx.free_ta_nmm, ctx.free_theta_rad
    if not ctx.breaks_apart:
        return None
    tb, th_b = ctx.ta_break_nmm, ctx.theta_break_rad
    below = np.minimum(fm.tf, tb)
    shift = th_b + (below - tb) / ctx.kt_nmm_per_rad - np.interp(below, fta, fth)
    r0 = _scan_start(fm.thf, float(fth[1]))
    if r0 >= fm.r0:
        return None
    return replace(fm, thraw=fm.thraw + shift, thf=fm.thf + shift, r0=r0)


def _early_contact(
    ctx: EstimatorContext, fm: ForwardMotion, rejected: list[str]
) -> ContactMeasurement | None:
    """Steps 2-4 on the straightened closing (:func:`_straightened`), for the contacts the
    first scan could not test: those whose preshaping side it cut short at its start (within
    ``detect_pre_window_nmm`` of it). Later ones the first scan saw with its full windows.
    The straightening must hold: the preshaping side it makes has the model's slope."""
    early = _straightened(ctx, fm)
    if early is None or isinstance(scan := _stiffness_scan(ctx, early), str):
        return None
    meas = _first_contact(ctx, early, scan, rejected)
    limit = _first_reaching(fm.env, fm.env[fm.r0] + ctx.settings.detect_pre_window_nmm)
    if meas is None or meas.kc_idx >= limit:
        return None
    # Straightened by the right free curve, the preshaping side has the model's stiffness
    # (a calibrated finger's gain correction is within a few per cent); a lag's transient at
    # the start of the closing, or breakpoints elsewhere than the model's, bend it.
    pre = _pre_contact(ctx, early, meas.kc_idx).fit.slope / ctx.kt_nmm_per_rad
    if not abs(pre - 1.0) <= ctx.settings.max_gain_correction:
        return None
    # The encoder's own θ_a at the instant, not the straightened one.
    return replace(meas, theta_c_rad=float(fm.thraw[meas.kc_idx]))


def _flag_early(est: FingerEstimate, ctx: EstimatorContext) -> None:
    """A contact found only on the straightened θ_a: say so, and make a contact the fit
    places before the last breakaway ``ambiguous`` (the K_c tables assume every joint
    turning; there one is still held)."""
    note = "found with the model's breakpoints taken out of θ_a (contact at the breakaway)"
    est.message = f"{est.message}; {note}" if est.message else note
    theta_c = est.theta_a_contact_rad
    if (
        est.status == "ok"
        and theta_c is not None
        and theta_c < ctx.theta_break_rad - _BREAK_MARGIN_RAD
    ):
        est.status = "ambiguous"


def _closing_span(
    ctx: EstimatorContext, phi: FloatArray, th_f: FloatArray
) -> tuple[int, int, FloatArray] | str:
    """Step 1a: the closing from motion start to the largest θ_a — (i0, i_end, θ_a from the
    unfiltered encoder) — or why there is none (no motion)."""
    cfg = ctx.settings
    span = float(th_f.max() - th_f.min())
    # The closing ends where the unfiltered angle first reaches its maximum (the filtered
    # one rounds the corner into the hold, where T_a may still wander at a fixed θ_a).
    # The filter keeps the mean, so motor angle minus filtered θ_a is the zero (subsampled:
    # the median of every 4th sample is as good and four times cheaper).
    phi0 = median((phi - th_f / ctx.theta_per_motor_rad)[::4])
    th_raw_all = (phi - phi0) * ctx.theta_per_motor_rad
    i_end = int(np.argmax(th_raw_all >= th_raw_all.max() - 1e-3))
    above = np.flatnonzero(th_f[: i_end + 1] > 0.25 * cfg.min_motion_rad)
    if span < cfg.min_motion_rad:
        return f"actuator moved {span:.4f} rad (< {cfg.min_motion_rad} rad)"
    if above.size == 0 or th_f[i_end] < cfg.min_motion_rad:
        return (
            f"the finger never closes past {cfg.min_motion_rad} rad from its start "
            f"(it moved {span:.3f} rad, opening)"
        )
    return int(above[0]), i_end, th_raw_all


def _forward_motion(
    ctx: EstimatorContext,
    t: FloatArray,
    cur: FloatArray,
    ta_f: FloatArray,
    th_f: FloatArray,
    dirn: FloatArray,
    th_raw_all: FloatArray,
    i0: int,
    i_end: int,
) -> ForwardMotion | str:
    """Step 1b: the forward motion of the closing, with a constant friction sign.

    Standstills (the friction current drops or sticks) and reversals (it flips) inside the
    closing would put T_a off by i_f·gain or 2·i_f·gain at a fixed θ_a; only samples where
    the motor turns forward at a new running maximum of θ_a take part.
    """
    th_c, t_c = th_f[i0 : i_end + 1], t[i0 : i_end + 1]
    vel = np.empty_like(th_c)
    vel[1:] = np.diff(th_c) / np.maximum(np.diff(t_c), 1e-12)
    vel[0] = vel[1] if vel.size > 1 else 0.0
    th_seg = th_raw_all[i0 : i_end + 1]
    forward = (vel > ctx.moving_velocity_rad_s) & (th_seg >= np.maximum.accumulate(th_seg) - 2e-4)
    idx = i0 + np.flatnonzero(forward)
    if idx.size < 30:
        return "too few samples of forward motion in the closing"
    ta_lag, traw_lag, noise = _lagged_torques(ctx, t, cur, ta_f, dirn, i0, i_end)
    # The ingested T_a is filter(current)·gain − gain·i_f·sgn; on the forward samples the
    # motor turns forward, so the friction sign is +1 whatever the dead band said.
    flicker = ctx.gain_nmm_per_a * ctx.friction_current_a * (dirn[idx] - 1.0)
    tf = ta_lag[idx] + flicker
    tt = t[idx]
    thf = th_f[idx]
    # Time in motion: pauses collapse to one sample interval, so θ_a(t) stays one line.
    dt = np.diff(tt)
    step = median(dt, few_values=True) if dt.size else 0.0
    t_move = np.concatenate([[0.0], np.cumsum(np.minimum(dt, 1.5 * step))])
    r0 = _scan_start(thf, ctx.theta_break_rad)
    return ForwardMotion(
        idx=idx,
        thraw=th_raw_all[idx],
        thf=thf,
        tt=tt,
        tf=tf,
        traw=traw_lag[idx - i0] + flicker,
        tq=ta_f[idx] + flicker if ctx.lag_s > 0 else np.zeros(0),
        t_move=t_move,
        env=np.maximum.accumulate(tf),
        r0=r0,
        noise_nmm=noise,
        # Only the lag's noise correlation needs it (a median of every step of the log).
        step_s=median(np.diff(t), few_values=True) if ctx.lag_s > 0 else float("nan"),
        **_opening_samples(ctx, t, th_f, dirn, th_raw_all, traw_lag[i_end - i0 :], i_end),
    )


def _opening_samples(
    ctx: EstimatorContext,
    t: FloatArray,
    th_f: FloatArray,
    dirn: FloatArray,
    th_raw_all: FloatArray,
    traw_after: FloatArray,
    i_end: int,
) -> dict[str, Any]:
    """Step 1c: the opening after the closing's top, for :func:`_opening_ratio` — the
    samples from ``i_end`` on where the motor turns back (friction sign −1) at a new
    minimum of θ_a, as :func:`_forward_motion` takes the closing's."""
    th_b, t_b = th_f[i_end:], t[i_end:]
    if th_b.size < 2:
        return {}
    vel = np.empty_like(th_b)
    vel[1:] = np.diff(th_b) / np.maximum(np.diff(t_b), 1e-12)
    vel[0] = 0.0
    raw = th_raw_all[i_end:]
    back = (vel < -ctx.moving_velocity_rad_s) & (dirn[i_end:] < 0)
    back &= raw <= np.minimum.accumulate(raw) + 2e-4
    k = np.flatnonzero(back)
    return {"back_idx": i_end + k, "back_th": raw[k], "back_ta": traw_after[k]}


def _stiffness_scan(ctx: EstimatorContext, fm: ForwardMotion) -> StiffnessScan | str:
    """Step 2: a continuous hinge of T_a on θ_a at every candidate instant of the
    all-joints-turning region, and the significance of its stiffness ratio above
    ``min_stiffness_ratio``; or why the closing is too short for it.

    The hinge's preshaping side spans ``pre_window_nmm``, whose z score locates the kink;
    a candidate also passes on the z score of a preshaping side of
    ``detect_pre_window_nmm`` (the free curve is straight there, and that slope's error is
    most of the test's), which finds the weak MCP jump in heavy noise but peaks later than
    the kink, so it does not locate it.
    """
    cfg = ctx.settings
    m, r0, env = fm.thf.size, fm.r0, fm.env
    if m - r0 < 30:
        return "the closing ends before every joint turns; nothing to compare"
    k = np.arange(r0 + 3, m - 3, max(1, (m - r0) // 400), dtype=np.int64)
    if k.size == 0:
        return "too few samples in the closing"
    reach = detection_reach_nmm(cfg)
    hi = np.minimum(_first_at_least(env, env[k] + reach), m)
    spans = [cfg.pre_window_nmm]
    if cfg.detect_pre_window_nmm > cfg.pre_window_nmm:
        spans.append(cfg.detect_pre_window_nmm)
    # Both spans' hinges in one scan (the candidates are independent rows).
    lo = np.concatenate([np.maximum(_first_at_least(env, env[k] - w), r0) for w in spans])
    both = hinge_scan(fm.thraw, fm.traw, np.tile(k, len(spans)), lo, np.tile(hi, len(spans)))
    ratio = cfg.min_stiffness_ratio
    se = np.sqrt(np.maximum(both.var_slope_pre * ratio**2 + both.var_slope_post, 1e-300))
    with np.errstate(invalid="ignore", divide="ignore"):
        z_all = (both.slope_post - ratio * both.slope_pre) / se
    z_all = np.where(np.isfinite(z_all) & (both.slope_pre > 0), z_all, -np.inf)
    z = z_all[: k.size]
    ok = (z_all.reshape(len(spans), k.size) > cfg.min_significance).any(axis=0)
    fit = HingeFit(**{f.name: getattr(both, f.name)[: k.size] for f in fields(HingeFit)})
    return StiffnessScan(k, fit, z, np.flatnonzero(ok))


def _confirmed(ctx: EstimatorContext, fm: ForwardMotion, scan: StiffnessScan) -> Iterator[int]:
    """Step 2b: confirmed detections, in time order (indices into the forward samples).

    A long detection window lets candidates well before the kink pass too; within the run
    of passing candidates that follows each first one, the strongest is taken, and it counts
    if θ_a falls persistently behind the preshaping line once T_a has risen further.
    """
    cfg = ctx.settings
    env, k, z, passing = fm.env, scan.k, scan.z, scan.passing
    m = fm.thf.size
    reach = detection_reach_nmm(cfg)
    tried: set[int] = set()
    for first in passing[:200]:
        run = passing[(passing >= first) & (env[k[passing]] <= env[k[first]] + reach)]
        j = int(run[np.argmax(z[run])])
        if j in tried:
            continue
        tried.add(j)
        kk = int(k[j])
        tk, v, sp = env[kk], scan.fit.value[j], scan.fit.slope_pre[j]
        lo_p = _first_reaching(env, tk + cfg.detect_persist_nmm)
        hi_p = _first_reaching(env, tk + cfg.detect_persist_nmm + 0.5)
        if hi_p - lo_p < 5:
            hi_p = min(m, lo_p + 5)
        if lo_p >= m - 2:
            continue
        dep = fm.thraw[kk] + (fm.tf[lo_p:hi_p] - v) / sp - fm.thf[lo_p:hi_p]
        if (
            median(dep) > cfg.detect_threshold_rad
            and np.count_nonzero(dep > 0.5 * cfg.detect_threshold_rad) / dep.size > 0.8
        ):
            yield kk


@dataclass(frozen=True)
class PreContact:
    """Step 4's preshaping side at one refined instant, shared by every K_c window measured
    from it: the samples before it (``pre_window_nmm``), their line, T_a at contact from it
    and the gain correction (± SD, and a note when it is not applied)."""

    kc_idx: int
    pre: slice
    fit: LineFit
    ta_c_nmm: float
    gain: float
    gain_sd: float
    note: str


def _pre_contact(ctx: EstimatorContext, fm: ForwardMotion, kc_idx: int) -> PreContact:
    """The preshaping side of step 4 at ``kc_idx`` (:class:`PreContact`)."""
    env, thraw, traw = fm.env, fm.thraw, fm.traw
    theta_c = float(thraw[kc_idx])
    tk = float(env[kc_idx])
    pre_lo = max(_first_reaching(env, tk - ctx.settings.pre_window_nmm), fm.r0)
    pre = slice(pre_lo, kc_idx + 1)
    pre_fit = line_fit(thraw[pre], traw[pre], x0=theta_c)
    ta_c = float(pre_fit.intercept) if math.isfinite(pre_fit.intercept) else tk
    g, g_sd, note = _preshaping_gain(ctx, fm, pre, pre_fit, tk)
    return PreContact(kc_idx, pre, pre_fit, ta_c, g, g_sd, note)


def _measure_contact(
    ctx: EstimatorContext,
    fm: ForwardMotion,
    kc_idx: int,
    window_nmm: float,
    pre: PreContact | None = None,
) -> ContactMeasurement:
    """Step 4: K_c over ``window_nmm`` of torque rise after the refined instant,
    self-calibrated by the preshaping slope before it (module docstring); ``pre``: that
    instant's :func:`_pre_contact` when already known."""
    cfg = ctx.settings
    env, thraw, traw, m = fm.env, fm.thraw, fm.traw, fm.thf.size
    if pre is None or pre.kc_idx != kc_idx:
        pre = _pre_contact(ctx, fm, kc_idx)
    theta_c = float(thraw[kc_idx])
    tk = float(env[kc_idx])
    post_hi, post = _post_window(fm, kc_idx, window_nmm)
    rise = float(env[min(post_hi, m - 1)] - tk)
    base = ContactMeasurement(kc_idx, theta_c, pre.ta_c_nmm, rise, "too_short")
    if post_hi >= m or rise < 0.95 * window_nmm:
        return base
    post_fit = line_fit(thraw[post], traw[post], x0=theta_c)
    k_meas, k_sd = post_fit.slope, _slope_sd(ctx, fm, post, post_fit)
    if cfg.kc_fit in ("tangent", "hinge"):
        win = slice(pre.pre.start, post.stop)
        kink = kink_fit(thraw[win], traw[win], x0=theta_c, curved=cfg.kc_fit == "tangent")
        k_meas, k_sd = kink.slope_post, kink.slope_post_sd
    g, g_sd = pre.gain, pre.gain_sd
    kc = k_meas / g
    kc_sd = math.hypot(k_sd / g, k_meas * g_sd / g**2)
    # A stiffening that does not hold up over the K_c window is noise, not contact.
    held = math.isfinite(kc) and kc >= cfg.min_stiffness_ratio * ctx.kt_nmm_per_rad
    return replace(
        base,
        outcome="ok" if held else "rejected",
        kc_nmm_per_rad=kc,
        kc_sd_nmm_per_rad=kc_sd,
        gain=g,
        gain_sd=g_sd,
        note=pre.note,
    )


def _post_window(fm: ForwardMotion, kc_idx: int, window_nmm: float) -> tuple[int, slice]:
    """The K_c window of ``window_nmm`` of torque rise after forward sample ``kc_idx``: the
    first sample reaching its end (``fm.thf.size`` or more when the closing ends first) and
    the forward samples it spans."""
    hi = _first_reaching(fm.env, float(fm.env[kc_idx]) + window_nmm)
    return hi, slice(kc_idx, min(hi + 1, fm.thf.size))


#: The powers of ΔT̃_a in the lag's departure from the quasi-static path (docs/model.md §8;
#: :class:`softcontact.estimate.excess.LagCoefficients` has one coefficient per power).
_LAG_POWERS = (1, 2, 3)


def lag_slopes(
    ctx: EstimatorContext, fm: ForwardMotion, kc_idx: int, window_nmm: float, kc: float
) -> tuple[float, ...]:
    """What a lagged finger's K_c window reads off its quasi-static path, from the closing's
    own torques (docs/model.md §8): with T̃_a the lagged torque, ΔT̃ its rise since contact
    and T_a − T̃_a = τ·dT̃_a/dt, the departure of θ_a is Σ_j d_j·Z_j with
    Z_j = lag[(T_a − T̃_a)·ΔT̃^j]; s_j = K_c·(slope of Z_j on T̃_a over the window of
    ``window_nmm`` from forward sample ``kc_idx``), so that the secant reads
    1/(1 + Σ_j d_j·s_j) of the quasi-static one (:func:`.excess.lag_factor`). Empty
    without a lag."""
    if ctx.lag_s <= 0:
        return ()
    _, post = _post_window(fm, kc_idx, window_nmm)
    tl, t = fm.tf[post], fm.tt[post]
    rise = np.maximum(tl - tl[0], 0.0)
    dx = tl - tl.mean()
    var = float(dx @ dx)
    if var <= 0.0:
        return ()
    powers = rise[None, :] ** np.array(_LAG_POWERS, dtype=float)[:, None]
    z = first_order_lag((fm.tq[post] - tl) * powers, t, tau_s=ctx.lag_s)
    return tuple(float(v) for v in kc * (z @ dx) / var)


def _preshaping_gain(
    ctx: EstimatorContext, fm: ForwardMotion, pre: slice, pre_fit: LineFit, tk: float
) -> tuple[float, float, str]:
    """The gain correction g (± SD) of step 4: the preshaping slope before the contact over
    the model's, or 1 with a note when it is further than ``max_gain_correction`` from 1.

    The slope is fitted over ``pre_window_nmm``, and over ``detect_pre_window_nmm`` when
    that is longer, the log has it and the two agree within two standard errors of their
    difference: the free curve is straight with every joint turning, so the longer span
    costs no bias and cuts the slope's noise, which enters every K_c in heavy current noise.
    Where they disagree (a lag's rounded breakpoints, a reversal), the short one is kept.

    A current-gain error moves g by a few per cent (after calibrate, 0.92–1.06 on five of
    an independent engine's corpora; its ±10 % finger has two contacts at 1.18). A g far
    beyond that says the span is not on the
    straight free curve: a contact just past a breakaway, whose corner a lag or a real
    finger's own breakpoints put inside the span, reads 1.3–1.4× stiff there. Scaling K_c
    and T_a by it would move a PIP contact's K_c into the MCP range; they are left as the
    pipeline's gain gives them.
    """
    cfg = ctx.settings
    thraw, traw, kt = fm.thraw, fm.traw, ctx.kt_nmm_per_rad
    pre_span = float(thraw[pre].max() - thraw[pre].min()) if pre.stop > pre.start else 0.0
    if not (cfg.self_calibrate and math.isfinite(pre_fit.slope) and pre_span >= 0.05):
        return 1.0, 0.0, ""
    slope, sd = pre_fit.slope, _slope_sd(ctx, fm, pre, pre_fit)
    if cfg.detect_pre_window_nmm > cfg.pre_window_nmm:
        lo = _first_reaching(fm.env, tk - cfg.detect_pre_window_nmm)
        longer = slice(max(lo, fm.r0), pre.stop)
        if longer.start < pre.start:
            fit = line_fit(thraw[longer], traw[longer], x0=float(thraw[pre.stop - 1]))
            l_sd = _slope_sd(ctx, fm, longer, fit)
            se = math.sqrt(max(sd**2 - l_sd**2, 0.25 * sd**2))
            if math.isfinite(fit.slope) and abs(fit.slope - slope) <= 2.0 * se:
                slope, sd = fit.slope, l_sd
    g = slope / kt
    if not abs(g - 1.0) <= cfg.max_gain_correction:
        off = f"preshaping stiffness is {g:.2f}× the model's (off the straight free curve)"
        return 1.0, 0.0, f"{off}; gain not corrected"
    return g, sd / kt, ""


def _measured_kc(ctx: EstimatorContext, fm: ForwardMotion, cp: ChangePoint) -> ContactMeasurement:
    """Step 4 with the window chosen by what was touched, and with the contact instant's own
    uncertainty in the SD.

    The window: the paper's ``kc_window_nmm``, then a longer one when the log has it and it
    agrees with the short one within two standard errors of their difference
    (√(σ_short² − σ_long²), the short window's samples being part of the long one's): a
    stiffness that changes over the longer window — a contact next to a joint sliding onto
    the link before it, a second contact — is not the first-contact K_c.

    - A contact whose K_c is below ``soft_kc_ratio`` × the preshaping stiffness (an MCP or
      PIP contact: its stiffness barely rises after contact, so a longer secant adds little
      bias but averages far more noise) takes ``kc_window_soft_nmm`` as it is.
    - Any other (the DIP range) takes ``kc_window_long_nmm`` (or what the closing has of
      it) divided by the DIP's stiffening over it at the contact's torque (from the model's
      contact path, :mod:`.excess`, ± its SD), and only where that makes the SD smaller: in
      heavy current noise, not in light.

    The instant: K_c is measured again from the first and the last instant the change
    point's profile likelihood keeps within one standard error (:func:`_refine`); half their
    difference is added in quadrature. Where the hinge is weak (an MCP contact barely
    stiffens the finger) the window's start is uncertain by a good part of the window, and
    the fit's SD alone would make a confident call of a K_c that is not that precise.
    """
    cfg = ctx.settings
    base = _Window(cfg.kc_window_nmm)
    pre = _pre_contact(ctx, fm, cp.idx)  # the same for both windows at the instant
    short = _measure_at(ctx, fm, cp.idx, base, pre)
    meas, window, shape = short, base, None
    if short.outcome == "ok":
        shape = _path_shape(ctx, fm, cp.idx, short, pre)
        longer = _longer_window(ctx, fm, cp.idx, short)
        if longer is not None:
            other = _measure_at(ctx, fm, cp.idx, longer, pre)
            if _agrees(short, other, longer):
                meas, window = other, longer
    if meas.outcome == "ok":
        raw_kc = meas.kc_nmm_per_rad * window.excess  # the window's own secant
        meas = replace(meas, lag_slopes=lag_slopes(ctx, fm, cp.idx, window.nmm, raw_kc))
    if meas.outcome != "ok" or cp.hi <= cp.lo:
        return replace(meas, shape=shape)
    ends = tuple(_pre_contact(ctx, fm, i) for i in (cp.lo, cp.hi))  # shared by the windows
    spread = _instant_spread(ctx, fm, ends, window)
    if shape is not None:
        # The instant moves the short secant more than the long one: both SDs take theirs.
        s_spread = spread if window is base else _instant_spread(ctx, fm, ends, base)
        l_spread = _instant_spread(ctx, fm, ends, _Window(shape.window_nmm))
        shape = replace(
            shape,
            kc_sd_nmm_per_rad=math.hypot(shape.kc_sd_nmm_per_rad, l_spread),
            ratio_sd=math.hypot(shape.ratio_sd, s_spread / short.kc_nmm_per_rad),
        )
    sd = math.hypot(meas.kc_sd_nmm_per_rad, spread)
    return replace(meas, kc_sd_nmm_per_rad=sd, shape=shape)


def _instant_spread(
    ctx: EstimatorContext, fm: ForwardMotion, ends: tuple[PreContact, ...], w: _Window
) -> float:
    """Half the difference of the K_c measured over ``w`` from the first and the last
    candidate instant (``ends``: their :func:`_pre_contact`; 0 where either cannot be
    measured)."""
    meas = [_measure_at(ctx, fm, e.kc_idx, w, e) for e in ends]
    kcs = [e.kc_nmm_per_rad for e in meas if e.outcome != "too_short"]
    if len(kcs) < 2 or not all(math.isfinite(k) for k in kcs):
        return 0.0
    return 0.5 * abs(kcs[1] - kcs[0])


def path_shape_window_nmm(
    ctx: EstimatorContext, fm: ForwardMotion, idx: int, short: ContactMeasurement
) -> float | None:
    """The longer window a contact measured over the short window (``short``, at forward
    sample ``idx``) takes its path shape over: ``kc_window_long_nmm`` or what the closing
    has of it, for a DIP-range contact whose closing has at least twice the K_c window
    after contact; None otherwise (an MCP/PIP-range contact)."""
    cfg = ctx.settings
    if short.outcome != "ok" or short.kc_nmm_per_rad < cfg.soft_kc_ratio * ctx.kt_nmm_per_rad:
        return None
    nmm = longer_window_nmm(cfg, soft=False)
    if nmm is None:
        return None
    nmm = min(nmm, window_room_nmm(fm, idx))
    return nmm if nmm >= _SHAPE_MIN_WINDOWS * cfg.kc_window_nmm else None


def _path_shape(
    ctx: EstimatorContext,
    fm: ForwardMotion,
    idx: int,
    short: ContactMeasurement,
    pre: PreContact | None,
) -> PathShape | None:
    """Step 4's longer look at a DIP-range contact (docs/model.md §7): the raw secant over
    :func:`path_shape_window_nmm` and its ratio to the short one. The long fit's samples
    include the short one's, so the ratio's SD is the short fit's error beyond the long
    one's, √(σ_short² − σ_long²) (at least half σ_short), over K_c."""
    nmm = path_shape_window_nmm(ctx, fm, idx, short)
    if nmm is None:
        return None
    m = _measure_contact(ctx, fm, idx, nmm, pre)
    if m.outcome != "ok" or not math.isfinite(m.kc_nmm_per_rad):
        return None
    s_sd, l_sd = short.kc_sd_nmm_per_rad, m.kc_sd_nmm_per_rad
    ratio_sd = math.sqrt(max(s_sd**2 - l_sd**2, 0.25 * s_sd**2)) / short.kc_nmm_per_rad
    slopes = (
        lag_slopes(ctx, fm, idx, nmm, m.kc_nmm_per_rad),
        lag_slopes(ctx, fm, idx, ctx.settings.kc_window_nmm, short.kc_nmm_per_rad),
    )
    return PathShape(
        nmm, m.kc_nmm_per_rad, l_sd, m.kc_nmm_per_rad / short.kc_nmm_per_rad, ratio_sd, *slopes
    )  # fmt: skip


@dataclass(frozen=True)
class _Window:
    """A K_c window: its torque rise, and how far its secant is expected to read above the
    ``kc_window_nmm`` one (ratio, and that ratio's SD)."""

    nmm: float
    excess: float = 1.0
    excess_sd: float = 0.0


def longer_window_nmm(cfg: EstimateConfig, soft: bool) -> float | None:
    """The full length of the longer window a contact may take (soft: MCP/PIP range), or
    None when it is off."""
    nmm = cfg.kc_window_soft_nmm if soft else cfg.kc_window_long_nmm
    return nmm if nmm > cfg.kc_window_nmm else None


def window_room_nmm(fm: ForwardMotion, idx: int) -> float:
    """The torque rise the closing has after forward sample ``idx``: to its peak, N·mm."""
    return float(fm.env[-1] - fm.env[idx])


def _longer_window(
    ctx: EstimatorContext, fm: ForwardMotion, idx: int, short: ContactMeasurement
) -> _Window | None:
    """The longer window the contact measured at forward sample ``idx`` over the short
    window (``short``) may take, or None.

    An MCP/PIP-range contact takes ``kc_window_soft_nmm`` as it is. A DIP-range one takes
    ``kc_window_long_nmm``, or what the closing has of it, with the DIP's excess over that
    window at the contact's torque from the model's contact path (:mod:`.excess`)."""
    cfg = ctx.settings
    soft = short.kc_nmm_per_rad < cfg.soft_kc_ratio * ctx.kt_nmm_per_rad
    nmm = longer_window_nmm(cfg, soft)
    if nmm is None:
        return None
    if soft:
        return _Window(nmm)
    nmm = min(nmm, window_room_nmm(fm, idx))
    if nmm <= cfg.kc_window_nmm or not long_window_may_win(ctx, short, nmm):
        return None
    excess, sd = ctx.dip_excess.at(float(fm.env[idx]), nmm)
    return _Window(nmm, excess, sd) if math.isfinite(excess) else None


def long_window_may_win(ctx: EstimatorContext, short: ContactMeasurement, nmm: float) -> bool:
    """Whether a DIP window of ``nmm`` could give K_c a smaller SD than the short window's
    measurement ``short``, judged from ``short`` alone (so the online estimator knows it
    once the short window is complete): the longer fit's SD is the short one's scaled as
    white noise scales it, (``kc_window_nmm``/``nmm``)^1.5, and the excess, at most
    ``MAX_EXCESS``, carries at least its model-error part (``DipExcess.floor_sd_at``). Only then
    are the model's paths traced and the long window measured."""
    fit = short.kc_sd_nmm_per_rad * (ctx.settings.kc_window_nmm / nmm) ** 1.5
    floor = short.kc_nmm_per_rad * ctx.dip_excess.floor_sd_at(nmm)
    return math.hypot(fit, floor / MAX_EXCESS) / MAX_EXCESS < short.kc_sd_nmm_per_rad


def _measure_at(
    ctx: EstimatorContext,
    fm: ForwardMotion,
    kc_idx: int,
    w: _Window,
    pre: PreContact | None = None,
) -> ContactMeasurement:
    """:func:`_measure_contact` over window ``w``, brought back to the ``kc_window_nmm``
    secant by the window's excess."""
    m = _measure_contact(ctx, fm, kc_idx, w.nmm, pre)
    if m.outcome != "ok" or (w.excess == 1.0 and w.excess_sd == 0.0):
        return replace(m, window_nmm=w.nmm)
    kc = m.kc_nmm_per_rad / w.excess
    sd = math.hypot(m.kc_sd_nmm_per_rad / w.excess, kc * w.excess_sd / w.excess)
    return replace(
        m, kc_nmm_per_rad=kc, kc_sd_nmm_per_rad=sd, window_nmm=ctx.settings.kc_window_nmm
    )


def _agrees(short: ContactMeasurement, long: ContactMeasurement, w: _Window) -> bool:
    """The longer window's K_c may replace the short one's: it was measured, it agrees
    within two standard errors of the difference, and (where it rests on an excess) it is
    the more precise."""
    if long.outcome != "ok":
        return False
    s_sd, l_sd = short.kc_sd_nmm_per_rad, long.kc_sd_nmm_per_rad
    if w.excess_sd > 0.0 and not l_sd < s_sd:
        return False
    excess_sd = long.kc_nmm_per_rad * w.excess_sd / w.excess  # its part of the long's SD
    fit_sd = math.sqrt(max(l_sd**2 - excess_sd**2, 0.0))
    var = s_sd**2 - fit_sd**2
    se = math.sqrt(max(var, 0.25 * s_sd**2) + excess_sd**2)
    return abs(long.kc_nmm_per_rad - short.kc_nmm_per_rad) <= 2.0 * se


#: The stretch of the contact's θ_a span (from contact to the closing's top) where the
#: opening is held against the closing (:func:`_opening_ratio`): above the contact's
#: corner, below the top's turning point, where a slipping contact slides back.
OPENING_STRETCH = (0.1, 0.45)
#: A lagged finger leaves its contact on the opening τ·|dθ_a/dt| above the closing's
#: contact angle (the contact lets go at the torque, the angle follows with the lag):
#: the stretch starts this many times that above contact, and lapses where that leaves
#: less than a third of it.
OPENING_LAG_SPANS = 3.0
#: Fewest samples on each branch of the stretch.
OPENING_MIN_SAMPLES = 20
#: The model error of the opening ratio: the independent engine's frictionless and
#: sticking DIP contacts read 1.007 ± 0.059, measurement noise included (docs/model.md §9.2).
OPENING_MODEL_SD = 0.06


@dataclass(frozen=True)
class OpeningMeasure:
    """Step 4b's result: the opening branch's stiffness over the closing's on one stretch
    of θ_a above contact, with its SD, the samples on each branch, and how far T_a has
    risen past contact at the middle of the stretch (N·mm, gain-corrected like K_c)."""

    ratio: float
    ratio_sd: float
    n_closing: int
    n_opening: int
    rise_nmm: float = 0.0


def _opening_ratio(
    ctx: EstimatorContext, fm: ForwardMotion, meas: ContactMeasurement
) -> OpeningMeasure | None:
    """Step 4b: the slope of T_a on θ_a on the opening over the closing's, on the stretch
    :data:`OPENING_STRETCH` of the contact's θ_a span (raised past a lagged finger's
    release); None where the log has no opening there, too few samples, or a stretch that
    is not in contact (a contact lost before the top)."""
    th_c = meas.theta_c_rad
    span = float(fm.thraw.max()) - th_c
    if fm.back_th.size < OPENING_MIN_SAMPLES or span <= 0:
        return None
    if window_room_nmm(fm, meas.kc_idx) < 2.0 * ctx.settings.kc_window_nmm:
        return None
    lo, hi = (th_c + f * span for f in OPENING_STRETCH)
    if ctx.lag_s > 0:
        lo = max(lo, th_c + OPENING_LAG_SPANS * ctx.lag_s * _opening_speed(fm, th_c, span))
    if hi - lo < (OPENING_STRETCH[1] - OPENING_STRETCH[0]) / 3.0 * span:
        return None
    on = np.flatnonzero((fm.thraw >= lo) & (fm.thraw <= hi))
    on = on[on >= meas.kc_idx]
    back = np.flatnonzero((fm.back_th >= lo) & (fm.back_th <= hi))
    if min(on.size, back.size) < OPENING_MIN_SAMPLES:
        return None
    closing = line_fit(fm.thraw[on], fm.traw[on])
    opening = line_fit(fm.back_th[back], fm.back_ta[back])
    k_c, k_o = closing.slope, opening.slope
    if not (k_c > ctx.settings.min_stiffness_ratio * ctx.kt_nmm_per_rad and k_o > 0):
        return None
    sd_c = _branch_slope_sd(ctx, fm, fm.thraw[on], fm.idx[on], closing)
    sd_o = _branch_slope_sd(ctx, fm, fm.back_th[back], fm.back_idx[back], opening)
    ratio = k_o / k_c
    rise = (float(np.median(fm.traw[on])) - meas.ta_c_nmm) / meas.gain
    sd = ratio * math.hypot(sd_c / k_c, sd_o / k_o)
    return OpeningMeasure(ratio, sd, int(on.size), int(back.size), rise)


def _opening_speed(fm: ForwardMotion, th_c: float, span: float) -> float:
    """|dθ_a/dt| of the opening across the contact's span (rad/s), from the time it took."""
    mid = (fm.back_th >= th_c + 0.1 * span) & (fm.back_th <= th_c + 0.9 * span)
    if mid.sum() < 2:
        return 0.0
    k, th = fm.back_idx[mid], fm.back_th[mid]
    dt = (k[-1] - k[0]) * fm.step_s  # the log's median step: enough for a bound
    return float((th[0] - th[-1]) / dt) if dt > 0 else 0.0


def _fill_contact(
    est: FingerEstimate,
    ctx: EstimatorContext,
    fm: ForwardMotion,
    meas: ContactMeasurement,
    *,
    early: bool = False,
) -> None:
    """The estimate of a detected contact: instant, torque, K_c and (when measured) the
    classification; ``too_short`` when the log ends inside the K_c window. ``early``: the
    contact was found only on the straightened θ_a (:func:`_early_contact`)."""
    est.contact_detected = True
    est.traces["segment"][fm.idx[meas.kc_idx] :] = _CONTACT
    est.t_contact_s = float(fm.tt[meas.kc_idx])
    est.theta_a_contact_rad = meas.theta_c_rad
    if meas.outcome == "too_short":
        est.ta_contact_nmm = meas.ta_c_nmm
        est.status = "too_short"
        est.message = (
            f"T_a rose only {meas.rise_nmm:.2f} N·mm after contact "
            f"(K_c window {ctx.settings.kc_window_nmm} N·mm)"
        )
        if early:
            _flag_early(est, ctx)
        return
    g = meas.gain
    # T_a at contact, corrected by the same gain as K_c (raw = ta_contact · g).
    est.ta_contact_nmm = meas.ta_c_nmm / g
    est.gain_correction = float(g)
    est.kc_measured_nmm_per_rad = float(meas.kc_nmm_per_rad)
    est.kc_sd_nmm_per_rad = float(meas.kc_sd_nmm_per_rad)
    est.message = meas.note
    opening = _opening_ratio(ctx, fm, meas)
    est.opening_ratio = None if opening is None else opening.ratio
    basis = ClassifyBasis(
        meas.theta_c_rad,
        meas.kc_nmm_per_rad,
        meas.kc_sd_nmm_per_rad,
        meas.rise_nmm / g,
        meas.window_nmm,
        meas.shape,
        opening,
        est.status,
        est.message,
        early,
        gain=g,
        gain_sd=meas.gain_sd,
        lag_slopes=meas.lag_slopes,
    )
    if ctx.run_gain is not None and basis.gain_sd > 0.0:
        est.basis = basis
        reclassify(est, ctx, gain=ctx.run_gain.posterior(g, basis.gain_sd))
        return
    _classify_into(est, ctx, basis)


def _no_contact(
    est: FingerEstimate,
    ctx: EstimatorContext,
    fm: ForwardMotion,
    scan: StiffnessScan,
    rejected: list[str],
) -> None:
    """No contact: name the stiffenings that did not hold up, and one that starts too close
    to the end of the closing to confirm (``too_short``)."""
    cfg = ctx.settings
    if rejected:
        est.message = (
            "stiffening at "
            + ", ".join(rejected[:3])
            + f" did not reach {cfg.min_stiffness_ratio}× the preshaping stiffness "
            "over the K_c window; no contact called"
        )
    passing, k, m = scan.passing, scan.k, fm.thf.size
    tail = passing[k[passing] > m - 0.1 * (m - fm.r0)] if passing.size else passing
    if tail.size:
        j = int(tail[0])
        kk = int(k[j])
        dep_end = fm.thraw[kk] + (fm.tf[-1] - scan.fit.value[j]) / scan.fit.slope_pre[j]
        if dep_end - fm.thf[-1] > cfg.detect_threshold_rad:
            est.status = "too_short"
            est.message = "stiffening at the very end of the closing; too short to confirm"


def _lagged_torques(
    ctx: EstimatorContext,
    t: FloatArray,
    cur: FloatArray,
    ta_f: FloatArray,
    dirn: FloatArray,
    i0: int,
    i_end: int,
) -> tuple[FloatArray, FloatArray, float]:
    """Filtered and unfiltered T_a (N·mm), friction-compensated by direction, each passed
    through the finger's lag (:func:`softcontact.signal.dynamics.first_order_lag`): the
    finger is on its quasi-static curve at the lagged torque. The unfiltered one from
    sample ``i0`` to the log's end (the lag runs from the log's start), and the white-noise
    SD of the unlagged one over the closing ``i0..i_end``."""
    if ctx.lag_s <= 0:
        traw = _raw_torque(ctx, cur[i0:], dirn[i0:])
        return ta_f, traw, noise_sd(traw[: i_end + 1 - i0])
    traw = _raw_torque(ctx, cur, dirn)
    noise = noise_sd(traw[i0 : i_end + 1])
    lagged = first_order_lag(traw, t, tau_s=ctx.lag_s)[i0:]
    return first_order_lag(ta_f, t, tau_s=ctx.lag_s), lagged, noise


def _raw_torque(ctx: EstimatorContext, cur: FloatArray, dirn: FloatArray) -> FloatArray:
    """Unfiltered T_a (N·mm) of the current, friction-compensated by direction."""
    i_f = np.where(dirn > 0, ctx.friction_current_a, ctx.friction_opening_a)
    return ctx.gain_nmm_per_a * (cur - i_f * dirn)


def _slope_sd(ctx: EstimatorContext, fm: ForwardMotion, sl: slice, fit: LineFit) -> float:
    """The SD of a line fit's slope on the forward samples ``sl``: the larger of the fit's
    own (residuals, AR(1)-inflated) and the one the current noise has through the lag
    (:func:`softcontact.estimate.fitting.slope_sd_lagged`): the residuals of a window only
    a few lag times long understate the lagged noise."""
    return _branch_slope_sd(ctx, fm, fm.thraw[sl], fm.idx[sl], fit)


def _branch_slope_sd(
    ctx: EstimatorContext, fm: ForwardMotion, th: FloatArray, idx: NDArray[np.int64], fit: LineFit
) -> float:
    """:func:`_slope_sd` of a fit on any samples (θ_a ``th`` at log indices ``idx``)."""
    known = slope_sd_lagged(th, idx, sigma=fm.noise_nmm, step_s=fm.step_s, tau_s=ctx.lag_s)
    finite = [v for v in (fit.slope_sd, known) if not math.isnan(v)]
    return float(max(finite)) if finite else float("nan")


def _refine(
    found: int,
    env: FloatArray,
    thraw: FloatArray,
    traw: FloatArray,
    t_move: FloatArray,
    r0: int,
    m: int,
    W_pre: float,
    W_post: float,
) -> ChangePoint:
    """Change point near a detection: a joint hinge of T_a(θ_a) and θ_a(time in motion),
    with the candidates its profile likelihood keeps within one standard error."""
    cp = ChangePoint(found, found, found)
    for _ in range(2):
        tk = env[cp.idx]
        reach = env.searchsorted(tk + np.array([-W_pre, W_post, -0.75 * W_pre, 0.5 * W_post]))
        at_lo, at_hi, at_cand_lo, at_cand_hi = reach.tolist()
        wlo = max(at_lo, r0)
        whi = min(at_hi + 1, m)
        cand_lo = max(at_cand_lo, wlo + 5)
        cand_hi = min(at_cand_hi, whi - 5)
        if cand_hi <= cand_lo:
            break
        kk = np.arange(cand_lo, cand_hi, dtype=np.int64) - wlo
        w = slice(wlo, whi)
        score, plane = _hinge_score(thraw[w], traw[w], t_move[w], kk, whi - wlo)
        if not np.any(np.isfinite(score)):
            break
        best = int(np.argmin(score))
        n_eff = _effective_n(thraw[w], traw[w], plane, best, int(kk[best]))
        kept = kk[score <= score[best] + 1.0 / n_eff]
        moved = abs(int(kk[best]) + wlo - cp.idx)
        cp = ChangePoint(int(kk[best]) + wlo, int(kept.min()) + wlo, int(kept.max()) + wlo)
        if moved < 10:  # recentring the windows on a few samples' shift changes nothing
            break
    return cp


def _hinge_score(
    th: FloatArray, ta: FloatArray, t_move: FloatArray, kk: NDArray[np.int64], n: int
) -> tuple[FloatArray, HingeFit]:
    """−2/n × the log-likelihood (up to a constant) of a stiffening hinge at each candidate
    ``kk``: the T_a(θ_a) hinge's and the θ_a(time in motion) hinge's log RSS, summed."""
    plane, timed = hinge_scans([(th, ta), (t_move, th)], kk, variances=False)
    # A contact slows the motion; a hinge where θ_a speeds up (a restart) tells nothing.
    t_rss = timed.rss
    finite = np.isfinite(t_rss)
    if np.any(finite):
        t_rss = np.where(timed.slope_post < timed.slope_pre, t_rss, np.max(t_rss[finite]))
    score = np.log(np.maximum(plane.rss, 1e-300)) + np.log(np.maximum(t_rss, 1e-300))
    # Only stiffening hinges are contacts.
    return np.where(plane.slope_post > plane.slope_pre, score, np.inf), plane


def _effective_n(th: FloatArray, ta: FloatArray, plane: HingeFit, best: int, k: int) -> float:
    """Independent samples behind the best T_a(θ_a) hinge (at sample ``k``): n over the
    AR(1) variance inflation² of its residuals (filtered, lagged signals are strongly
    correlated from sample to sample)."""
    d = th - th[k]
    fit = (
        plane.value[best]
        + plane.slope_pre[best] * np.minimum(d, 0.0)
        + plane.slope_post[best] * np.maximum(d, 0.0)
    )
    return th.size / autocorrelation_inflation(ta - fit) ** 2


@dataclass(frozen=True)
class ClassifyBasis:
    """What a contact's classification rests on: the K_c measured as the secant over
    ``window_nmm`` after contact at ``theta_c_rad``, the torque rise ``d_ta_nmm`` over that
    window, the path shape and the opening where they were measured, the status and
    message the classification starts from, whether the contact was found only on the
    straightened θ_a (then flagged after the classification, :func:`_flag_early`), and the
    friction evidence it gave (``Classification.friction_log_evidence``)."""

    theta_c_rad: float
    kc_nmm_per_rad: float
    kc_sd_nmm_per_rad: float
    d_ta_nmm: float
    window_nmm: float
    shape: PathShape | None
    opening: OpeningMeasure | None
    status: str
    message: str
    early: bool = False
    friction_log_evidence: tuple[float, ...] | None = None
    #: The gain correction K_c, its SD and ``d_ta_nmm`` are divided by, with its SD (0: not
    #: a correction measured on this closing, :func:`_preshaping_gain`).
    gain: float = 1.0
    gain_sd: float = 0.0
    #: The lag slopes of the window K_c was measured over (:func:`lag_slopes`; empty
    #: without a lag).
    lag_slopes: tuple[float, ...] = ()


def reclassify(
    est: FingerEstimate,
    ctx: EstimatorContext,
    friction_prior: Sequence[float] | None = None,
    gain: tuple[float, float] | None = None,
) -> None:
    """Classify ``est``'s contact again from its ``basis`` under ``friction_prior`` (one
    weight per ``friction_coefficients``; None: the pipeline's) and, when given, with
    ``gain`` (value, SD) in place of its own gain correction (:func:`regained`), as if the
    closing had been estimated with them; nothing for an estimate without a classified
    contact."""
    if est.basis is None:
        return
    if gain is not None:
        own = est.basis.gain
        est.basis = regained(est.basis, *gain)
        if est.ta_contact_nmm is not None:
            est.ta_contact_nmm = est.ta_contact_nmm * own / est.basis.gain
        est.gain_correction = est.basis.gain
        est.kc_measured_nmm_per_rad = est.basis.kc_nmm_per_rad
        est.kc_sd_nmm_per_rad = est.basis.kc_sd_nmm_per_rad
    est.status, est.message = est.basis.status, est.basis.message
    prior = None if friction_prior is None else tuple(friction_prior)
    _classify_into(est, ctx, est.basis, prior)


def regained(basis: ClassifyBasis, gain: float, gain_sd: float) -> ClassifyBasis:
    """``basis`` with its K_c (and the path shape's, the torque rises) divided by ``gain`` ±
    ``gain_sd`` instead of its own gain correction: every K_c scales by own/gain, and the
    own correction's share of its variance, (K_c·σ_g/g)², gives way to the new one's."""
    scale = basis.gain / gain

    def rescaled(kc: float, sd: float) -> tuple[float, float]:
        own_sd = kc * basis.gain_sd / basis.gain
        rest = math.sqrt(max(sd**2 - own_sd**2, 0.0)) * scale
        return kc * scale, math.hypot(rest, kc * scale * gain_sd / gain)

    kc, kc_sd = rescaled(basis.kc_nmm_per_rad, basis.kc_sd_nmm_per_rad)
    shape, opening = basis.shape, basis.opening
    if shape is not None:
        long_kc, long_sd = rescaled(shape.kc_nmm_per_rad, shape.kc_sd_nmm_per_rad)
        shape = replace(shape, kc_nmm_per_rad=long_kc, kc_sd_nmm_per_rad=long_sd)
    if opening is not None:
        opening = replace(opening, rise_nmm=opening.rise_nmm * scale)
    return replace(
        basis,
        kc_nmm_per_rad=kc,
        kc_sd_nmm_per_rad=kc_sd,
        d_ta_nmm=basis.d_ta_nmm * scale,
        shape=shape,
        opening=opening,
        gain=gain,
        gain_sd=gain_sd,
    )


def _classify_into(
    est: FingerEstimate,
    ctx: EstimatorContext,
    basis: ClassifyBasis,
    friction_prior: tuple[float, ...] | None = None,
) -> None:
    """Phalanx, link, position and contact force of the K_c of ``basis`` under
    ``friction_prior`` (default the pipeline's), filling ``est`` and its ``basis`` (with
    the friction evidence)."""
    cfg = ctx.settings
    model = ctx.model
    theta_c, kc, kc_sd = basis.theta_c_rad, basis.kc_nmm_per_rad, basis.kc_sd_nmm_per_rad
    window_nmm = basis.window_nmm
    # The contact configuration is the preshaping one at the measured θ_a, with every joint
    # turning (from where the scan starts): a contact found at the last breakaway
    # (:func:`_early_contact`) may sit a little before it, where the model would hold a
    # joint at its stop and give another K_c.
    theta_lookup = max(theta_c, ctx.theta_break_rad + _BREAK_MARGIN_RAD)
    ta_lookup = float(torque_from_actuator_angle(model, theta_lookup))
    cls = classify_kc(
        model,
        ta_lookup,
        kc,
        kc_sd,
        model_rel_uncertainty=cfg.model_rel_uncertainty,
        kc_error_dof=cfg.kc_error_dof,
        dip_ab_boundary=cfg.dip_ab_boundary,
        fractions=ctx.kc_table.fractions,
        **window_excess(ctx, ta_lookup, window_nmm, basis.lag_slopes),
        path_ratio=_path_ratio(ctx, ta_lookup, window_nmm, basis.shape),
        opening=_opening_hypotheses(ctx, ta_lookup, basis.opening),
        **_hypotheses(ctx, ta_lookup, friction_prior),
    )
    est.basis = replace(basis, friction_log_evidence=cls.friction_log_evidence)
    est.phalanx = cls.phalanx
    est.link = cls.link
    est.position_fraction = cls.fraction
    est.position_fraction_lo = cls.fraction_lo
    est.position_fraction_hi = cls.fraction_hi
    est.dip_position = cls.dip_position
    est.kc_model_nmm_per_rad = cls.kc_model_nmm_per_rad
    est.confidence = cls.confidence
    est.p_mcp = cls.probabilities["MCP"]
    est.p_pip = cls.probabilities["PIP"]
    est.p_dip = cls.probabilities["DIP"]
    est.contact_mode = cls.contact_mode
    est.p_sticking = cls.p_sticking
    est.p_dip_a = cls.p_dip_a
    _call_status(est, cls, cfg, kc, ta_lookup)
    # Contact force (Eq. 12) at the end of the K_c window: f = J⁻ᵀτ with the torque
    # imbalance τ = Γ_i·(df/dT_a)·ΔT_a of the linearised equilibrium after first contact.
    c_mm = cls.fraction * float(model.link_length_mm[cls.link - 1])
    _, df_dta, _ = contact_rates(
        model, joint_angles(model, ta_lookup), free_joints(model, ta_lookup), cls.link, c_mm
    )
    est.contact_force_n = float(df_dta * basis.d_ta_nmm)
    if basis.early:
        _flag_early(est, ctx)


def _call_status(
    est: FingerEstimate, cls: Classification, cfg: EstimateConfig, kc: float, ta_lookup: float
) -> None:
    """``kc_out_of_range`` or ``ambiguous`` (with the reason) where the classification
    ``cls`` of K_c ``kc`` at ``ta_lookup`` does not make a confident call."""
    if cls.out_of_range:
        est.status = "kc_out_of_range"
        est.message = (
            f"K_c {kc:.1f} N·mm/rad is outside every phalanx's model range at "
            f"T_a {ta_lookup:.1f} N·mm"
        )
    elif cls.overlap or cls.confidence < cfg.min_confidence:
        est.status = "ambiguous"
        est.message = "K_c fits several phalanges: " + ", ".join(
            f"{p} {v:.2f}" for p, v in cls.probabilities.items() if v > 0.01
        )
    elif cls.p_dip_a is not None and max(cls.p_dip_a, 1.0 - cls.p_dip_a) < cfg.min_dip_confidence:
        est.status = "ambiguous"
        est.message = f"DIP position: p(A) = {cls.p_dip_a:.2f}, p(B) = {1.0 - cls.p_dip_a:.2f}"


def window_excess(
    ctx: EstimatorContext, ta_nmm: float, window_nmm: float, slopes: tuple[float, ...] = ()
) -> dict[str, Any]:
    """What a K_c secant over ``window_nmm`` from a contact at ``ta_nmm`` reads over the
    model's first-contact K_c, per link and position, for sliding and sticking contacts
    (``classify_kc``'s ``kc_excess*`` arguments): ``kc_stiffening_per_nmm`` per phalanx,
    and on the last link the model's own contact paths (:meth:`.DipExcess.short_at`)
    wherever it has them, times what the lag makes the measured window read there
    (:func:`_lag_factors` of its lag ``slopes``)."""
    a, a_sd = ctx.stiffening_per_link
    last = ctx.dip_excess.short_at(ta_nmm, window_nmm, ctx.kc_table.fractions)
    slide, slide_sd, stick, stick_sd = _per_point(
        ctx, 1.0 + a * window_nmm, a_sd * window_nmm, last
    )
    if last is not None:
        _scale_last_link(_lag_factors(ctx, ta_nmm, slopes), (slide, slide_sd), (stick, stick_sd))
    return {
        "kc_excess": slide,
        "kc_excess_sd": slide_sd,
        "kc_excess_sticking": stick,
        "kc_excess_sticking_sd": stick_sd,
    }


def _per_point(
    ctx: EstimatorContext, per_link: FloatArray, per_link_sd: FloatArray, last
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """(sliding, its SD, sticking, its SD), each (n_links, n_fractions): a per-link value and
    SD for every position and both modes, the last link's from the model's paths
    (``last``, a :class:`.WindowExcess`) where there are any."""
    nf = ctx.kc_table.fractions.size
    slide = np.repeat(np.asarray(per_link, dtype=float)[:, None], nf, axis=1)
    slide_sd = np.repeat(np.asarray(per_link_sd, dtype=float)[:, None], nf, axis=1)
    stick, stick_sd = slide.copy(), slide_sd.copy()
    if last is not None:
        slide[-1], slide_sd[-1] = last.sliding, last.sliding_sd
        stick[-1], stick_sd[-1] = last.sticking, last.sticking_sd
    return slide, slide_sd, stick, stick_sd


def _path_ratio(
    ctx: EstimatorContext, ta_nmm: float, window_nmm: float, shape: PathShape | None
) -> PathRatio | None:
    """The path shape with the ratio each hypothesis predicts for it: on the last link the
    model's contact paths (:meth:`.DipExcess.ratio_at`), elsewhere ``kc_stiffening_per_nmm``
    (1 + a·W)/(1 + a·W_short), each with the model error ``DipExcess.floor_sd_at`` in
    quadrature; None without a shape or where the model has no path."""
    if shape is None:
        return None
    last = ctx.dip_excess.ratio_at(ta_nmm, shape.window_nmm, ctx.kc_table.fractions)
    if last is None:
        return None
    a, a_sd = ctx.stiffening_per_link
    short = 1.0 + a * window_nmm
    ratio, ratio_sd, stick, stick_sd = _per_point(
        ctx, (1.0 + a * shape.window_nmm) / short, a_sd * (shape.window_nmm - window_nmm) / short,
        last,
    )  # fmt: skip
    long_lag = _lag_factors(ctx, ta_nmm, shape.lag_slopes)
    short_lag = _lag_factors(ctx, ta_nmm, shape.short_lag_slopes)
    if long_lag is not None and short_lag is not None:
        over = (long_lag[0] / short_lag[0], long_lag[1] / short_lag[1])
        _scale_last_link(over, (ratio, ratio_sd), (stick, stick_sd))
    floor = ctx.dip_excess.floor_sd_at(shape.window_nmm)
    return PathRatio(
        long_kc=shape.kc_nmm_per_rad,
        long_kc_sd=shape.kc_sd_nmm_per_rad,
        ratio=shape.ratio,
        ratio_sd=shape.ratio_sd,
        sliding=ratio,
        sliding_sd=np.hypot(ratio_sd, floor),
        sticking=stick,
        sticking_sd=np.hypot(stick_sd, floor),
    )


def _scale_last_link(
    factors: tuple[FloatArray, FloatArray] | None,
    sliding: tuple[FloatArray, ...],
    sticking: tuple[FloatArray, ...],
) -> None:
    """Multiply the last link's row of each (n_links, n_fractions) array in ``sliding`` and
    ``sticking`` by the per-position ``factors`` of that mode (nothing when None)."""
    if factors is None:
        return
    for f, arrays in zip(factors, (sliding, sticking), strict=True):
        for a in arrays:
            a[-1] *= f


def _lag_factors(
    ctx: EstimatorContext, ta_nmm: float, slopes: tuple[float, ...]
) -> tuple[FloatArray, FloatArray] | None:
    """What the lag makes a secant on the last link read over the quasi-static one, per
    position, sliding and sticking (:func:`.excess.lag_factor`), for a window with lag
    ``slopes``; None without a lag or where the model has no path. The other links are
    left alone: their paths barely stiffen, so the lag barely moves them (docs/model.md §8:
    0.5 % on the PIP, nothing on the MCP)."""
    if not slopes:
        return None
    coeffs = ctx.dip_excess.lag_at(ta_nmm, ctx.kc_table.fractions)
    if coeffs is None:
        return None
    return lag_factor(coeffs.sliding, slopes), lag_factor(coeffs.sticking, slopes)


def _opening_hypotheses(
    ctx: EstimatorContext, ta_nmm: float, op: OpeningMeasure | None
) -> OpeningRatio | None:
    """The opening's ratio with what each friction hypothesis predicts for it; None without
    one, or where only the frictionless contact is weighed (it predicts 1 everywhere).

    The ratio is measured over a stretch past contact, while the model gives it at first
    contact; with the load the ratio falls. The prediction is the lower of the first-contact
    ratio at the contact's torque and at the stretch's (docs/model.md §9.2): the measured
    one lies between the two, and the slipping hypothesis allows anything from it up to 1.
    """
    if op is None or not ctx.kc_table.friction_coefficients:
        return None
    table = ctx.kc_table
    pred = np.minimum(table.at_opening(ta_nmm), table.at_opening(ta_nmm + op.rise_nmm))
    return OpeningRatio(op.ratio, op.ratio_sd, pred, OPENING_MODEL_SD)


def _hypotheses(
    ctx: EstimatorContext, ta_nmm: float, friction_prior: tuple[float, ...] | None
) -> dict[str, Any]:
    """The contact hypotheses K_c is weighed under: the tabulated friction coefficients
    with ``friction_prior`` (None: the pipeline's), or the frictionless contact alone."""
    if ctx.kc_table.friction_coefficients:
        return {
            "friction_hypotheses": ctx.kc_table.at_friction(ta_nmm),
            "friction_prior": (
                ctx.settings.friction_prior if friction_prior is None else friction_prior
            ),
        }
    return {"modes": ("sliding",), "grid": ctx.kc_table.at(ta_nmm)}


def _traces(ctx: EstimatorContext, ta: FloatArray, theta: FloatArray, n: int) -> dict[str, Any]:
    with np.errstate(divide="ignore", invalid="ignore"):
        ka = np.where(theta > 0.02, ta / theta, np.nan)
    # The free curve is piecewise linear in T_a: interpolate between its breakpoints.
    residual = np.interp(ta, ctx.free_ta_nmm, ctx.free_theta_rad) - theta
    return {
        "ka_nmm_per_rad": ka,
        "residual_rad": residual,
        "segment": np.full(n, _PRESHAPING, dtype=np.int8),
    }

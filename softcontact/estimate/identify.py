"""Identify a finger from free closings: the pure, named steps behind `softcontact calibrate`.

The free model (docs/model.md §2–3) with a Kelvin–Voigt finger: every joint follows its static
angle max(0, X_j·T_a/k_j − θ_j0) through a first-order lag τ, so with a_j = X_j²/k_j and the
breakaway torques T_j = k_j·θ_j0/X_j

    θ_a = c_f·LP_τ[T_a] + Σ_elastic a_j·LP_τ[max(0, T_a − T_j)],
    T_a = G·(i − i_f,c·[φ̇ > 0] + i_f,o·[φ̇ < 0] − i_0),        G = N·η·k_M·r_1/r_s,

where LP_τ is the causal first-order low-pass and c_f = Σ_flexure X_j²/k_j. The fit predicts
the measured θ_a from the measured current (output error; residuals expressed as torque,
divided by the local compliance).

Identifiability. θ_a depends on the gain and the stiffnesses only through G·c_f and G·a_j:
an overall stiffness scale and η are confounded. **Convention: the flexures' stiffness is held
at its design value** (c_f fixed), which fixes G and hence η; every elastic joint's a_j and T_j
are then identified from the slopes and breakpoints of θ_a(T_a), and the joints are told apart
by their compliance increments. When the breakpoints cannot be separated (or the increments
cannot be matched to joints) only a common stiffness scale and a common preload scale of the
elastic joints are fitted; when the closing does not pass the breakaway, the elastic joints
stay at design.

The lag. Where a log holds a current ramp's top, τ comes from the hold's creep
(:mod:`softcontact.estimate.creep`: θ_a alone, shaped by τ alone), and every fit of the
springs, and the choice between them, is made at it. Otherwise it comes from the whole
path, from the per-joint fit where the common scale would take the breakaways' scatter for
lag (docs/model.md §10).

Steps, each with its own result type: :func:`segment_log` → :class:`LogSegments`;
:func:`prepare_log` → :class:`FitLog`; :func:`check_free_path` (refuses contact);
:func:`search_tau` → :class:`TauSearch`; :func:`fit_model` → :class:`ModelFit`;
:func:`choose_model` → :class:`ModelFit`; :func:`assemble` → :class:`Identification`;
:func:`identify` runs them all.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares
from scipy.signal import lfilter

from softcontact.errors import InputError, UsageError
from softcontact.estimate.creep import creep_lag
from softcontact.signal.actuation import lowpass, motion_direction, torque_gain_nmm_per_a

if TYPE_CHECKING:
    import pandas as pd

    from softcontact.config import PipelineConfig

__all__ = [
    "FitLog",
    "FreeFingerSpec",
    "Identification",
    "LogSegments",
    "ModelFit",
    "TauSearch",
    "Value",
    "assemble",
    "check_free_path",
    "choose_model",
    "first_order_lowpass",
    "fit_model",
    "identify",
    "prepare_log",
    "search_tau",
    "segment_log",
]

FloatArray = NDArray[np.float64]

#: The fit's uniform sample rate (Hz); the logs are low-passed at 25 Hz before it.
FIT_RATE_HZ = 200.0
#: The 1-D search grid of the lag time constant τ (s).
TAU_GRID_S = (0.0, 0.01, 0.02, 0.035, 0.05, 0.07, 0.09, 0.12, 0.15, 0.2, 0.25, 0.32, 0.4, 0.5)
TAU_MAX_S = 2.0
#: The lag whose stop-return window (:data:`OPENING_STOP_LAGS` of it) the τ search leaves
#: out for every τ it compares.
TAU_SEARCH_MASK_S = 0.25
#: Samples this close (s) to a change of the motion direction are left out of the residual
#: (the friction step, smeared by the zero-phase filter).
REVERSAL_GUARD_S = 0.06
#: Below this |dθ_a/dt| (rad/s) the finger stands still; from it up to ingest's rest velocity
#: it creeps and its friction is neither sliding nor static (left out of the residual).
CREEP_BAND = (0.002,)
#: While a damped finger opens, an elastic joint is driven back onto its stop: its static
#: angle max(0, u_j) is already 0 but u_j < 0 still pulls it, so θ_a + τ·θ̇_a = S(T_a) does
#: not hold until it lands. Those samples — from the opening's crossing of the breakaway
#: angle times this margin, for this many lags — are left out at each τ tried.
OPENING_STOP_MARGIN = 1.2
OPENING_STOP_LAGS = 3.0
#: A hold's creep shorter than this many of ingest's smoothing times 1/(2π·f_c) is the
#: filter's rounding of the ramp's end, not a lag (:func:`_creep_tau`).
CREEP_SMOOTHING_LAGS = 2.0
#: Separation (in standard deviations) that makes a quantity "determined".
SEPARATION_Z = 3.0
#: τ counts as determined when known to max(this, :data:`TAU_REL_SD_MAX` of itself) at 1σ.
TAU_SD_MAX_S = 0.01
TAU_REL_SD_MAX = 0.25
#: A per-joint fit's τ this many SDs above zero shows a lag, where the common scale's τ
#: is confounded with the breakaways' spread (:func:`_lag_of_joints`).
LAG_EVIDENCE_Z = 2.0
#: A fitted compliance increment matches a joint within this |log(a_fit / a_design)|.
ASSIGN_TOLERANCE = 0.25
#: Torque bins (N·mm) of the free-path convexity check, and the compliance drop that is contact.
CONTACT_BIN_NMM = 1.5
CONTACT_DROP = 0.7

PHASE_REST, PHASE_CLOSING, PHASE_HOLD, PHASE_OPENING = 0, 1, 2, 3


# --------------------------------------------------------------------------------------
# Result types
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Value:
    """A fitted value, its 1σ and whether the data determined it (else it is the nominal)."""

    value: float
    sd: float | None
    determined: bool
    nominal: float
    note: str = ""

    def as_dict(self) -> dict[str, object]:
        """JSON-ready form."""
        return {
            "value": self.value,
            "sd": self.sd,
            "determined": self.determined,
            "nominal": self.nominal,
            "note": self.note,
        }


@dataclass(frozen=True)
class FreeFingerSpec:
    """The design values the fit starts from and the convention it keeps.

    Attributes
    ----------
    names : elastic joint names; ``index`` their positions in the chain.
    transmission : X_j of the elastic joints.
    stiffness_nmm_per_rad, preload_rad : design k_j (N·mm/rad) and θ_j0 (rad).
    flexure_compliance : c_f = Σ_flexure X_j²/k_j (rad per N·mm), held at design.
    gain_per_efficiency : N·k_M·r_1/r_s (N·mm/A); G = η × this.
    efficiency, friction_a, friction_opening_a, tau_s : the pipeline's values.
    """

    names: tuple[str, ...]
    index: tuple[int, ...]
    transmission: FloatArray
    stiffness_nmm_per_rad: FloatArray
    preload_rad: FloatArray
    flexure_compliance: float
    gain_per_efficiency: float
    efficiency: float
    friction_a: float
    friction_opening_a: float
    tau_s: float

    @property
    def breakaway_nmm(self) -> FloatArray:
        """Design breakaway torques T_j = k_j θ_j0 / X_j (N·mm)."""
        return self.stiffness_nmm_per_rad * self.preload_rad / self.transmission

    @property
    def increment(self) -> FloatArray:
        """Design compliance increments a_j = X_j²/k_j (rad per N·mm)."""
        return self.transmission**2 / self.stiffness_nmm_per_rad

    @property
    def gain_nmm_per_a(self) -> float:
        """Design current-to-torque gain G (N·mm/A)."""
        return self.efficiency * self.gain_per_efficiency

    @classmethod
    def from_config(cls, cfg: PipelineConfig) -> FreeFingerSpec:
        """The spec of a pipeline's finger and actuator."""
        joints = cfg.finger.joints
        r1 = joints[0].moment_arm_mm
        x = np.array([j.moment_arm_mm / r1 for j in joints])
        k = np.array([j.stiffness for j in joints])
        el = [n for n, j in enumerate(joints) if j.kind == "elastic"]
        flex = [n for n, j in enumerate(joints) if j.kind != "elastic"]
        if not flex:
            raise UsageError(
                "calibrate holds the flexures' stiffness at design to fix the efficiency; "
                "this finger has no flexure"
            )
        a = cfg.actuator
        return cls(
            names=tuple(joints[n].name for n in el),
            index=tuple(el),
            transmission=x[el],
            stiffness_nmm_per_rad=k[el],
            preload_rad=np.array([joints[n].preload_rad for n in el]),
            flexure_compliance=float(np.sum(x[flex] ** 2 / k[flex])),
            gain_per_efficiency=torque_gain_nmm_per_a(
                gear_ratio=a.gear_ratio,
                efficiency=1.0,
                torque_constant_mnm_per_a=a.torque_constant_mnm_per_a,
                r1_mm=r1,
                spool_radius_mm=a.spool_radius_mm,
            ),
            efficiency=a.efficiency,
            friction_a=a.friction_current_a,
            friction_opening_a=a.opening_friction_current_a,
            tau_s=cfg.finger.lag_time_constant_s,
        )


@dataclass(frozen=True)
class LogSegments:
    """Phases of one log: per-sample ``phase`` (0 rest, 1 closing, 2 hold, 3 opening)."""

    phase: NDArray[np.int8]
    closing_s: float
    hold_s: float
    opening_s: float
    theta_span_rad: float

    @property
    def has_opening(self) -> bool:
        """The finger opens for at least 0.2 s."""
        return self.opening_s >= 0.2

    @property
    def has_hold(self) -> bool:
        """The finger stops (after moving) for at least 0.1 s."""
        return self.hold_s >= 0.1


@dataclass(frozen=True)
class FitLog:
    """One finger's log on the fit's uniform grid.

    Attributes
    ----------
    name : the log's label in messages.
    dt_s : grid step (s).
    current_a : low-passed motor current (A).
    theta_a_rad : actuator angle (rad), zero at the initial rest.
    velocity_rad_s : its time derivative (rad/s).
    direction : motion sign used for friction (+1, −1, 0).
    use : samples that enter the residual.
    segments : the phases.
    smoothing_s : the time scale (s) over which ingest's low-pass rounds θ_a, 1/(2π·f_c).
    """

    name: str
    dt_s: float
    current_a: FloatArray
    theta_a_rad: FloatArray
    velocity_rad_s: FloatArray
    direction: NDArray[np.int8]
    use: NDArray[np.bool_]
    segments: LogSegments
    smoothing_s: float = 0.0


@dataclass(frozen=True)
class Params:
    """The model's parameters in physical units (G in N·mm/A, T_j in N·mm, a_j in rad/N·mm)."""

    gain: float
    tau: float
    #: Friction currents (A) closing and opening, one per log (all equal when shared).
    i_fc: FloatArray
    i_fo: FloatArray
    i0: FloatArray
    breaks: FloatArray
    incr: FloatArray


@dataclass(frozen=True)
class Layout:
    """Which parameters are free: ``mode`` ``joints`` (T_j, a_j each), ``common`` (one
    preload-torque scale q and one stiffness scale s) or ``none`` (elastic joints at design);
    the closing and the opening friction current each shared by the logs or one per log
    (``friction_per_log``: closing, opening)."""

    mode: str
    n_logs: int
    opening: bool
    tau_free: bool
    tau_fixed: float
    friction_per_log: tuple[bool, bool] = (False, False)

    def friction_names(self) -> tuple[list[str], list[str]]:
        """The closing and the opening friction entries' names (no opening: none)."""
        closing, opening = self.friction_per_log
        n = range(self.n_logs)
        names_c = [f"i_fc[{k}]" for k in n] if closing else ["i_fc"]
        names_o = [f"i_fo[{k}]" for k in n] if opening else ["i_fo"]
        return names_c, names_o if self.opening else []

    def names(self, spec: FreeFingerSpec) -> list[str]:
        """Parameter names in vector order."""
        closing, opening = self.friction_names()
        out = ["gain_rel"] + (["tau_s"] if self.tau_free else []) + closing + opening
        out += [f"i0[{k}]" for k in range(self.n_logs)]
        if self.mode == "joints":
            out += [f"T[{n}]" for n in spec.names] + [f"a_rel[{n}]" for n in spec.names]
        elif self.mode == "common":
            out += ["q", "s"]
        return out

    def unpack(self, x: FloatArray, spec: FreeFingerSpec) -> Params:
        """Parameters from a vector."""
        k = 0
        gain = x[0] * spec.gain_nmm_per_a
        k = 1
        tau = self.tau_fixed
        if self.tau_free:
            tau, k = float(x[1]), 2
        nc, no = (self.n_logs if per else 1 for per in self.friction_per_log)
        i_fc = np.broadcast_to(np.asarray(x[k : k + nc], dtype=float), (self.n_logs,))
        k += nc
        i_fo = np.full(self.n_logs, spec.friction_opening_a)
        if self.opening:
            i_fo = np.broadcast_to(np.asarray(x[k : k + no], dtype=float), (self.n_logs,))
            k += no
        i0 = np.asarray(x[k : k + self.n_logs], dtype=float)
        k += self.n_logs
        m = len(spec.names)
        if self.mode == "joints":
            breaks, incr = x[k : k + m], x[k + m : k + 2 * m] * spec.increment
        elif self.mode == "common":
            breaks, incr = x[k] * spec.breakaway_nmm, spec.increment / x[k + 1]
        else:
            breaks, incr = spec.breakaway_nmm, spec.increment
        return Params(float(gain), float(tau), i_fc.copy(), i_fo.copy(), i0, breaks, incr)


@dataclass(frozen=True)
class ModelFit:
    """A converged fit: the layout, the vector, its covariance (inflated for autocorrelated
    residuals), the residual RMS (N·mm) and the inflation factor used."""

    layout: Layout
    x: FloatArray
    cov: FloatArray
    cost: float
    rms_nmm: float
    inflation: float
    n_used: int
    notes: tuple[str, ...] = ()
    #: SD of τ when τ is fixed at a value another fit determined (:func:`_with_lag_of`).
    tau_sd_s: float | None = None
    #: The model choice's part of τ's SD (:func:`_with_lag_of`): reported with it, not
    #: weighed in whether τ is determined.
    tau_choice_sd_s: float = 0.0
    #: τ fixed at the per-joint fit's because the common scale's is confounded and the
    #: per-joint fit shows a lag (:func:`_lag_of_joints`), or at the holds' creep
    #: (:func:`_fit_at_creep`): determined whatever its SD.
    tau_evidenced: bool = False
    #: Where a τ fixed at another estimate's came from, for the report ('' for the fit's).
    tau_source: str = ""

    def params(self, spec: FreeFingerSpec) -> Params:
        """The fit's parameters in physical units."""
        return self.layout.unpack(self.x, spec)

    def sd(self, name: str, spec: FreeFingerSpec) -> float:
        """1σ of the named vector entry."""
        i = self.layout.names(spec).index(name)
        return float(math.sqrt(max(self.cov[i, i], 0.0)))


@dataclass(frozen=True)
class TauSearch:
    """The 1-D search: τ grid (s), the best cost at each τ, and the best τ."""

    tau_s: tuple[float, ...]
    cost: tuple[float, ...]
    best_s: float


@dataclass(frozen=True)
class Identification:
    """Everything `calibrate` identified, each with its SD and determined flag.

    ``stiffness`` and ``preload`` are keyed by elastic joint name; ``mode`` is how the elastic
    joints were fitted (``joints``, ``common`` or ``none``); ``undetermined`` lists plain
    sentences on what the data could not determine.
    """

    efficiency: Value
    friction_closing_a: Value
    friction_opening_a: Value
    tau_s: Value
    stiffness: dict[str, Value]
    preload: dict[str, Value]
    mode: str
    current_offset_a: tuple[float, ...]
    residual_rms_nmm: float
    sd_inflation: float
    n_samples: int
    logs: tuple[str, ...]
    phases: tuple[dict[str, float], ...]
    undetermined: tuple[str, ...] = field(default=())
    #: Fitted per log (several logs, each with its rest): each log's friction currents (A),
    #: closing then opening (the opening one shared unless every log opens); the two Values
    #: above are their means.
    friction_per_log_a: tuple[tuple[float, float], ...] = ()
    convention: str = (
        "flexure stiffness held at its design value (η and an overall stiffness scale are "
        "confounded in θ_a(T_a))"
    )


# --------------------------------------------------------------------------------------
# Segmentation and preparation
# --------------------------------------------------------------------------------------


def segment_log(
    t_s: FloatArray, theta_a_rad: FloatArray, direction: NDArray[np.integer]
) -> LogSegments:
    """Label each sample rest (before any motion), closing, hold (stopped after moving) or
    opening, and total the phases' durations (s)."""
    d = np.asarray(direction)
    moving = np.flatnonzero(d != 0)
    start = int(moving[0]) if moving.size else d.size
    phase = np.full(d.size, PHASE_HOLD, dtype=np.int8)
    phase[:start] = PHASE_REST
    phase[d > 0] = PHASE_CLOSING
    phase[d < 0] = PHASE_OPENING
    dt = np.diff(t_s, append=t_s[-1])
    span = float(np.ptp(theta_a_rad)) if theta_a_rad.size else 0.0
    far = theta_a_rad > 0.1 * span  # a hold in the closed position, not back at rest
    return LogSegments(
        phase=phase,
        closing_s=float(dt[phase == PHASE_CLOSING].sum()),
        hold_s=float(dt[(phase == PHASE_HOLD) & far].sum()),
        opening_s=float(dt[phase == PHASE_OPENING].sum()),
        theta_span_rad=span,
    )


def _friction_direction(velocity: FloatArray, rest: NDArray[np.bool_], floor: float) -> NDArray:
    """Motion sign for the friction term: a dead band well below ingest's (a creeping finger
    still slides), above the velocity noise of the initial rest."""
    v0 = velocity[rest] if rest.any() else velocity[:1]
    noise = 1.4826 * float(np.median(np.abs(v0 - np.median(v0)))) if v0.size else 0.0
    return motion_direction(velocity, rest_velocity_rad_s=max(floor, 8.0 * noise))


def _use_mask(direction: NDArray, guard_n: int) -> NDArray[np.bool_]:
    """Residual samples: all but those near a change of the motion direction (at rest the
    friction is taken as zero, the pipeline's convention)."""
    change = np.zeros(direction.size, dtype=float)
    change[1:] = direction[1:] != direction[:-1]
    return ~(np.convolve(change, np.ones(2 * guard_n + 1), mode="same") > 0)


def prepare_log(name: str, df: pd.DataFrame, cfg: PipelineConfig) -> FitLog:
    """One finger's SAMPLES table → a :class:`FitLog` on a uniform grid of ≤ 200 Hz.

    Raises
    ------
    InputError
        The finger does not move (θ_a spans less than ``estimate.min_motion_rad``).
    """
    t = df["t_s"].to_numpy(dtype=float)
    ing = cfg.ingest
    cur = lowpass(
        df["current_a"].to_numpy(dtype=float),
        t_s=t,
        cutoff_hz=ing.filter_cutoff_hz,
        order=ing.filter_order,
    )
    th = df["theta_a_rad"].to_numpy(dtype=float)
    span = float(np.ptp(th))
    if span < cfg.estimate.min_motion_rad:
        raise InputError(f"{name}: the finger does not move (θ_a spans {span:.4f} rad)")
    dt = max(float(np.median(np.diff(t))), 1.0 / FIT_RATE_HZ)
    grid = np.arange(t[0], t[-1], dt)
    vel = np.interp(grid, t, df["theta_a_velocity_rad_s"].to_numpy(dtype=float))
    rest0 = df["direction"].to_numpy() == 0
    rest0 &= np.arange(t.size) < int(np.argmax(~rest0)) if (~rest0).any() else rest0
    d = _friction_direction(vel, np.interp(grid, t, rest0.astype(float)) > 0.5, 2e-3)
    theta = np.interp(grid, t, th)
    seg = segment_log(grid, theta, d)
    use = _use_mask(d, max(1, round(REVERSAL_GUARD_S / dt)))
    # Creeping (a hold's creep dying out, the last of a return to rest): the friction there
    # is passing from sliding to static, neither ±i_f nor 0. At a standstill it is taken as
    # 0 and above the rest velocity as ±i_f; samples between are left out.
    creeping = (np.abs(vel) > CREEP_BAND[0]) & (np.abs(vel) < ing.rest_velocity_rad_s)
    use &= ~(creeping & (seg.phase != PHASE_REST))
    smoothing = 1.0 / (2.0 * math.pi * ing.filter_cutoff_hz)
    return FitLog(name, dt, np.interp(grid, t, cur), theta, vel, d, use, seg, smoothing)


# --------------------------------------------------------------------------------------
# The model
# --------------------------------------------------------------------------------------


def first_order_lowpass(u: FloatArray, tau_s: float, dt_s: float) -> FloatArray:
    """Causal first-order low-pass y + τ·ẏ = u, exact for u linear between samples
    (ramp-invariant discretisation), starting in steady state at u[0]. τ = 0 returns u."""
    if tau_s <= 1e-6:
        return u
    a = math.exp(-dt_s / tau_s)
    c = tau_s / dt_s * (1.0 - a)
    y, _ = lfilter([1.0 - c, c - a], [1.0, -a], u, zi=[c * u[0]])
    return y


def _torque(p: Params, log: FitLog, k: int) -> FloatArray:
    """T_a (N·mm) from the measured current, with the friction of ``p``."""
    d = log.direction
    fr = np.where(d > 0, p.i_fc[k], np.where(d < 0, -p.i_fo[k], 0.0))
    return p.gain * (log.current_a - fr - p.i0[k])


def free_curve_inverse(p: Params, spec: FreeFingerSpec, theta_rad: FloatArray) -> FloatArray:
    """T_a (N·mm) with S(T_a) = θ, S the static free curve c_f·T + Σ a_j·max(0, T − T_j)
    (exact: piecewise linear, strictly increasing; extended linearly beyond its ends)."""
    tb = np.sort(np.concatenate([[-1e4, 0.0], p.breaks, [1e5]]))
    th_b = spec.flexure_compliance * tb + np.maximum(tb[:, None] - p.breaks, 0.0) @ p.incr
    return np.interp(theta_rad, th_b, tb)


def predict_current(p: Params, log: FitLog, k: int, spec: FreeFingerSpec) -> FloatArray:
    """Model current (A) of log ``k`` from its angle.

    Every joint lags its static angle with the same τ, so θ_a + τ·θ̇_a = S(T_a) exactly
    (the sum of the joints' first-order lags) and T_a = S⁻¹(θ_a + τ·θ̇_a).
    """
    ta = free_curve_inverse(p, spec, log.theta_a_rad + p.tau * log.velocity_rad_s)
    d = log.direction
    fr = np.where(d > 0, p.i_fc[k], np.where(d < 0, -p.i_fo[k], 0.0))
    return ta / p.gain + fr + p.i0[k]


def _residuals(
    x: FloatArray, layout: Layout, logs: list[FitLog], spec: FreeFingerSpec
) -> FloatArray:
    """Current residuals of every log's used samples, expressed in N·mm (× design gain)."""
    p = layout.unpack(x, spec)
    g = spec.gain_nmm_per_a
    parts = [
        ((predict_current(p, log, k, spec) - log.current_a) * g)[log.use]
        for k, log in enumerate(logs)
    ]
    return np.concatenate(parts)


def _log_jacobian(
    x: FloatArray, layout: Layout, log: FitLog, k: int, spec: FreeFingerSpec
) -> FloatArray:
    """d residual / d x for log ``k`` (all its samples), analytic: T = S⁻¹(θ + τθ̇) moves
    with a breakpoint by a_j·[T > T_j]/c and with an increment by −(T − T_j)₊/c, c the local
    compliance."""
    p = layout.unpack(x, spec)
    g, g0 = x[0], spec.gain_nmm_per_a
    ta = free_curve_inverse(p, spec, log.theta_a_rad + p.tau * log.velocity_rad_s)
    free = ta[:, None] > p.breaks
    cl = spec.flexure_compliance + free @ p.incr
    over = np.maximum(ta[:, None] - p.breaks, 0.0)
    d = log.direction
    cols = [-ta / g**2] + ([log.velocity_rad_s / (cl * g)] if layout.tau_free else [])
    per_c, per_o = (range(layout.n_logs) if per else [k] for per in layout.friction_per_log)
    cols += [g0 * (d > 0) * (j == k) for j in per_c]
    cols += [-g0 * (d < 0) * (j == k) for j in per_o] if layout.opening else []
    cols += [np.full(ta.size, g0 * (j == k)) for j in range(layout.n_logs)]
    if layout.mode == "joints":
        cols += list((free * p.incr / (cl * g)[:, None]).T)
        cols += list((-over * spec.increment / (cl * g)[:, None]).T)
    elif layout.mode == "common":
        s_ = x[-1]
        cols.append((free * p.incr) @ spec.breakaway_nmm / (cl * g))
        cols.append(over @ spec.increment / (s_**2 * cl * g))
    return np.column_stack(cols)[log.use]


def _jacobian(x: FloatArray, layout: Layout, logs: list[FitLog], spec: FreeFingerSpec):
    return np.vstack([_log_jacobian(x, layout, log, k, spec) for k, log in enumerate(logs)])


# --------------------------------------------------------------------------------------
# Least squares
# --------------------------------------------------------------------------------------


def _bounds(layout: Layout, spec: FreeFingerSpec) -> tuple[FloatArray, FloatArray]:
    nf = sum(map(len, layout.friction_names()))
    lo = [0.05] + ([0.0] if layout.tau_free else []) + [-1.0] * nf
    hi = [20.0] + ([TAU_MAX_S] if layout.tau_free else []) + [1.0] * nf
    lo += [-1.0] * layout.n_logs
    hi += [1.0] * layout.n_logs
    m = len(spec.names)
    if layout.mode == "joints":
        lo += [0.0] * m + [0.0] * m
        hi += [500.0] * m + [50.0] * m
    elif layout.mode == "common":
        lo += [0.01, 0.02]
        hi += [50.0, 50.0]
    return np.array(lo), np.array(hi)


def _pack(layout: Layout, p: Params, spec: FreeFingerSpec, q_s: tuple[float, float]) -> FloatArray:
    """A vector for ``layout`` from physical parameters (``q_s`` for the common mode)."""
    x = [p.gain / spec.gain_nmm_per_a] + ([p.tau] if layout.tau_free else [])
    pairs = zip((p.i_fc, p.i_fo), layout.friction_per_log, strict=True)
    for values, per_log in list(pairs)[: 2 if layout.opening else 1]:
        x += list(values) if per_log else [float(np.mean(values))]
    x += list(p.i0)
    if layout.mode == "joints":
        x += list(p.breaks) + list(p.incr / spec.increment)
    elif layout.mode == "common":
        x += list(q_s)
    return np.array(x, dtype=float)


def _integrated_autocorrelation(r: FloatArray) -> float:
    """1 + 2 Σ ρ_k over lags until the autocorrelation first turns negative (≥ 1)."""
    r = r - r.mean()
    n = r.size
    if n < 8 or not np.any(r):
        return 1.0
    f = np.fft.rfft(r, 2 * n)
    acf = np.fft.irfft(f * np.conj(f))[:n]
    acf = acf / acf[0]
    neg = np.flatnonzero(acf[1:] <= 0)
    stop = int(neg[0]) + 1 if neg.size else n // 10
    return float(max(1.0, 1.0 + 2.0 * acf[1:stop].sum()))


def fit_model(
    layout: Layout,
    x0: FloatArray,
    logs: list[FitLog],
    spec: FreeFingerSpec,
    f_scale: float,
    *,
    with_cov: bool = True,
    max_nfev: int = 200,
) -> ModelFit:
    """Robust (soft-L1) least squares of θ_a on the current, residuals in N·mm.

    The covariance is σ²(JᵀJ)⁻¹ from the plain Jacobian and the inlier residual variance,
    multiplied by the residuals' integrated autocorrelation time (an effective sample size).
    """
    lo, hi = _bounds(layout, spec)
    x0 = np.clip(x0, lo + 1e-9, hi - 1e-9)

    def fun(x: FloatArray) -> FloatArray:
        return _residuals(x, layout, logs, spec)

    def jac(x: FloatArray) -> FloatArray:
        return _jacobian(x, layout, logs, spec)

    res = least_squares(
        fun,
        x0,
        jac=jac,
        bounds=(lo, hi),
        loss="soft_l1",
        f_scale=f_scale,
        x_scale="jac",
        tr_solver="lsmr",
        max_nfev=max_nfev,
    )
    r = res.fun
    n, m = r.size, res.x.size
    cov = np.full((m, m), np.nan)
    infl = 1.0
    if with_cov:
        sd_r = 1.4826 * float(np.median(np.abs(r - np.median(r))))
        inl = np.abs(r) <= 4.0 * max(sd_r, 1e-12)
        sigma2 = float(np.sum(r[inl] ** 2)) / max(int(inl.sum()) - m, 1)
        infl = _integrated_autocorrelation(np.where(inl, r, 0.0))
        jm = jac(res.x)[inl]
        cov = sigma2 * infl * np.linalg.pinv(jm.T @ jm)
    rms = float(np.sqrt(np.mean(r**2)))
    return ModelFit(layout, res.x, cov, float(res.cost), rms, infl, int(n))


def search_tau(
    layout: Layout,
    x0: FloatArray,
    logs: list[FitLog],
    spec: FreeFingerSpec,
    f_scale: float,
) -> tuple[TauSearch, ModelFit, list[FitLog]]:
    """The 1-D search over τ (:data:`TAU_GRID_S`), the other parameters solved at each τ
    from the same start ``x0`` (warm starts can carry a wrong minimum along the grid).

    The opening's return onto the stops is left out (:func:`_without_stop_return`) over
    the window of the longest lag :data:`TAU_SEARCH_MASK_S`, the same samples for every τ;
    the best fit is then redone with the window of its own τ. Returns the search, that fit
    (τ fixed) and the logs masked for its τ.
    """
    searched = [_without_stop_return(log, spec, TAU_SEARCH_MASK_S) for log in logs]
    costs, best = [], None
    for tau in TAU_GRID_S:
        lay = replace(layout, tau_free=False, tau_fixed=tau)
        fit = fit_model(lay, x0, searched, spec, f_scale, with_cov=False, max_nfev=60)
        costs.append(fit.cost)
        if best is None or fit.cost < best.cost:
            best = fit
    assert best is not None
    tau = best.layout.tau_fixed
    masked = [_without_stop_return(log, spec, tau) for log in logs]
    best = fit_model(best.layout, best.x, masked, spec, f_scale, with_cov=False, max_nfev=60)
    return TauSearch(TAU_GRID_S, tuple(costs), tau), best, masked


def _free_tau(fit: ModelFit, spec: FreeFingerSpec) -> FloatArray:
    """The vector of ``fit`` with τ inserted as a free parameter."""
    lay = replace(fit.layout, tau_free=True)
    p = fit.params(spec)
    q_s = tuple(fit.x[-2:]) if fit.layout.mode == "common" else (1.0, 1.0)
    return _pack(lay, p, spec, q_s)  # type: ignore[arg-type]


def fit_joints(
    common: ModelFit,
    logs: list[FitLog],
    spec: FreeFingerSpec,
    f_scale: float,
) -> ModelFit:
    """Per-joint breakpoints and increments, multi-started from the common fit with the
    breakpoints spread in every order (hinge labels are arbitrary until :func:`assign`)."""
    p = common.params(spec)
    m = len(spec.names)
    lay = replace(common.layout, mode="joints")
    spread = max(0.6, 0.06 * float(np.mean(p.breaks))) if m else 0.0
    offsets = np.linspace(-1.0, 1.0, m) * spread if m > 1 else np.zeros(m)
    best = None
    for perm in set(itertools.permutations(range(m))):
        start = replace(p, breaks=p.breaks + offsets[list(perm)])
        x0 = _pack(lay, start, spec, (1.0, 1.0))
        fit = fit_model(lay, x0, logs, spec, f_scale, with_cov=False, max_nfev=40)
        if best is None or fit.cost < best.cost:
            best = fit
    assert best is not None
    return fit_model(lay, best.x, logs, spec, f_scale)


# --------------------------------------------------------------------------------------
# Model choice: what the data determine
# --------------------------------------------------------------------------------------


def _hinge_slots(fit: ModelFit, spec: FreeFingerSpec) -> tuple[int, int]:
    """Index of the first breakpoint and of the first increment in a joints-mode vector."""
    names = fit.layout.names(spec)
    return names.index(f"T[{spec.names[0]}]"), names.index(f"a_rel[{spec.names[0]}]")


def assign(fit: ModelFit, spec: FreeFingerSpec) -> tuple[ModelFit | None, str]:
    """Match the fitted hinges to the elastic joints by compliance increment.

    Returns the fit reordered so that slot j is joint j, or None with the reason when no
    matching, or more than one, lies within :data:`ASSIGN_TOLERANCE` of the design.
    """
    p = fit.params(spec)
    m = len(spec.names)
    ok = []
    for perm in itertools.permutations(range(m)):
        dev = np.log(np.maximum(p.incr[list(perm)], 1e-12) / spec.increment)
        if np.all(np.abs(dev) <= ASSIGN_TOLERANCE):
            ok.append((float(dev @ dev), perm))
    if len(ok) != 1:
        why = "match no joint" if not ok else "match several joints alike"
        return None, f"the breakpoints separate but their compliance increments {why}"
    perm = ok[0][1]
    t0, a0 = _hinge_slots(fit, spec)
    M = np.eye(fit.x.size)
    for j, h in enumerate(perm):
        M[t0 + j] = 0.0
        M[t0 + j, t0 + h] = 1.0
        M[a0 + j] = 0.0
        M[a0 + j, a0 + h] = spec.increment[h] / spec.increment[j]
    return replace(fit, x=M @ fit.x, cov=M @ fit.cov @ M.T), ""


def _max_static_torque(fit: ModelFit, logs: list[FitLog], spec: FreeFingerSpec) -> float:
    """The highest torque (N·mm) on the static curve, S⁻¹(θ_a + τθ̇_a), in the used samples."""
    p = fit.params(spec)
    tops = [
        float(np.max(free_curve_inverse(p, spec, log.theta_a_rad + p.tau * log.velocity_rad_s)))
        for log in logs
    ]
    return max(tops)


def _joints_separable(fit: ModelFit, spec: FreeFingerSpec, top_nmm: float) -> str:
    """'' when every breakpoint is reached, every increment significant and every pair of
    breakpoints separated by :data:`SEPARATION_Z` SDs; else the reason."""
    p = fit.params(spec)
    t0, a0 = _hinge_slots(fit, spec)
    m = len(spec.names)
    c = fit.cov
    if np.any(p.breaks > top_nmm - 1.0):
        return "the closing does not go far enough past every breakaway"
    for i, j in itertools.combinations(range(m), 2):
        var = c[t0 + i, t0 + i] + c[t0 + j, t0 + j] - 2.0 * c[t0 + i, t0 + j]
        if not abs(p.breaks[i] - p.breaks[j]) > SEPARATION_Z * math.sqrt(max(var, 0.0)):
            return (
                f"breakpoints too close to separate the joints "
                f"({p.breaks[i]:.2f} and {p.breaks[j]:.2f} N·mm)"
            )
    sd_a = np.sqrt(np.maximum(np.diag(c)[a0 : a0 + m], 0.0))
    if np.any(fit.x[a0 : a0 + m] <= SEPARATION_Z * sd_a):
        return "a compliance increment is not significant"
    return ""


def choose_model(
    common: ModelFit,
    joints: ModelFit | None,
    logs: list[FitLog],
    spec: FreeFingerSpec,
    f_scale: float,
) -> ModelFit:
    """The most detailed model the data determine: per joint, else a common scale, else
    the elastic joints at design. The returned fit's ``notes`` say why."""
    top = _max_static_torque(common, logs, spec)
    if joints is not None:
        why = _joints_separable(joints, spec, top)
        if not why:
            assigned, why = assign(joints, spec)
            if assigned is not None:
                return assigned
        note = f"per-joint springs and preloads: {why}; only a common scale fitted"
    else:
        note = "per-joint springs and preloads: one elastic joint only; common scale fitted"
    names = common.layout.names(spec)
    q, s = common.x[names.index("q")], common.x[names.index("s")]
    sd_s = common.sd("s", spec)
    reached = float(np.max(q * spec.breakaway_nmm)) < top - 1.0
    if reached and s > SEPARATION_Z * sd_s:
        return replace(common, notes=(note,))
    lay = replace(common.layout, mode="none")
    p = common.params(spec)
    fit = fit_model(lay, _pack(lay, p, spec, (1.0, 1.0)), logs, spec, f_scale)
    return replace(
        fit,
        notes=("elastic joints: the closing does not pass their breakaway; left at design",),
    )


# --------------------------------------------------------------------------------------
# Contact check, assembly, the whole identification
# --------------------------------------------------------------------------------------


def _bin_compliance(tl: FloatArray, th: FloatArray) -> list[tuple[float, float, float]]:
    """(torque at the bin start, dθ/dT, its SE) in bins of :data:`CONTACT_BIN_NMM`.

    T on θ, inverted: θ (the encoder) has next to no noise and T the current's, so θ on T
    would be diluted by the samples of a hold, where T stays put in its noise while θ
    creeps to S(T) (a lagged finger's hold read as a compliance falling ×0.04).
    """
    out = []
    if tl.size < 16:
        return out
    edges = np.arange(float(tl.min()), float(tl.max()) + CONTACT_BIN_NMM, CONTACT_BIN_NMM)
    idx = np.digitize(tl, edges)
    for b in np.unique(idx):
        sel = idx == b
        x, y = tl[sel], th[sel]
        if x.size < 12 or np.ptp(x) < 0.5 * CONTACT_BIN_NMM:
            continue
        A = np.column_stack([y - y.mean(), np.ones(y.size)])
        coef, *_ = np.linalg.lstsq(A, x, rcond=None)
        if not coef[0] > 0:
            continue
        r = x - A @ coef
        se_k = math.sqrt(float(r @ r) / max(x.size - 2, 1) / float(A[:, 0] @ A[:, 0]))
        c = 1.0 / float(coef[0])
        out.append((float(edges[b - 1]), c, c * c * se_k * math.sqrt(x.size / 10.0)))
    return out


def check_free_path(logs: list[FitLog], spec: FreeFingerSpec, p: Params) -> None:
    """Refuse a closing whose compliance dθ_a/dT̃ drops as the torque grows.

    A free finger's θ_a + τθ̇_a = S(T_a) with S convex (joints only ever join in); a
    contact makes the finger stiffer (the model says ×1.76 at least). T_a comes from the
    current with the friction, gain and offset of ``p``.

    Raises
    ------
    InputError
        The compliance falls below :data:`CONTACT_DROP` × its running maximum, by more than
        four standard errors.
    """
    for k, log in enumerate(logs):
        sel = (log.direction > 0) & log.use
        z = log.theta_a_rad + p.tau * log.velocity_rad_s
        peak, peak_se = -math.inf, 0.0
        for t_b, c, se in _bin_compliance(_torque(p, log, k)[sel], z[sel]):
            drop = peak - c
            if c < CONTACT_DROP * peak and drop > 4.0 * math.hypot(se, peak_se):
                raise InputError(
                    f"{log.name}: the closing touches something near T_a ≈ {t_b:.1f} N·mm "
                    f"(compliance falls ×{c / peak:.2f}); calibrate needs a closing "
                    "without contact"
                )
            if c > peak:
                peak, peak_se = c, se


def _value(x: float, sd: float, nominal: float, ok: bool = True, note: str = "") -> Value:
    return (
        Value(float(x), float(sd), True, float(nominal), note)
        if ok
        else Value(float(nominal), None, False, float(nominal), note)
    )


def _delta_sd(grad: FloatArray, idx: list[int], cov: FloatArray) -> float:
    c = cov[np.ix_(idx, idx)]
    return float(math.sqrt(max(float(grad @ c @ grad), 0.0)))


def _elastic_values(fit: ModelFit, spec: FreeFingerSpec) -> tuple[dict, dict]:
    """Per-joint stiffness and preload Values for each mode (k = X²/a, θ0 = T·a/X)."""
    names = fit.layout.names(spec)
    k_nom, th_nom, x_j = spec.stiffness_nmm_per_rad, spec.preload_rad, spec.transmission
    stiff, pre = {}, {}
    for j, n in enumerate(spec.names):
        if fit.layout.mode == "joints":
            it, ia = names.index(f"T[{n}]"), names.index(f"a_rel[{n}]")
            tb, ar = fit.x[it], fit.x[ia]
            k = k_nom[j] / ar
            th = tb * ar * spec.increment[j] / x_j[j]
            sd_k = k * math.sqrt(max(fit.cov[ia, ia], 0.0)) / ar
            g = np.array([ar, tb]) * spec.increment[j] / x_j[j]
            stiff[n] = _value(k, sd_k, k_nom[j])
            pre[n] = _value(th, _delta_sd(g, [it, ia], fit.cov), th_nom[j])
        elif fit.layout.mode == "common":
            iq, is_ = names.index("q"), names.index("s")
            q, s = fit.x[iq], fit.x[is_]
            note = "common scale of every elastic joint"
            stiff[n] = _value(s * k_nom[j], k_nom[j] * fit.sd("s", spec), k_nom[j], note=note)
            g = np.array([1.0 / s, -q / s**2]) * th_nom[j]
            pre[n] = _value(
                q / s * th_nom[j], _delta_sd(g, [iq, is_], fit.cov), th_nom[j], note=note
            )
        else:
            stiff[n] = _value(k_nom[j], 0.0, k_nom[j], ok=False)
            pre[n] = _value(th_nom[j], 0.0, th_nom[j], ok=False)
    return stiff, pre


def _check_physical(ident: Identification) -> None:
    """Raise InputError on an efficiency outside (0.05, 1], clearly negative friction,
    non-positive springs, negative preloads or a lag at the search's bound."""
    bad = []
    if not 0.05 <= ident.efficiency.value <= 1.0:
        bad.append(f"efficiency {ident.efficiency.value:.3f}")
    for lab, v in (("closing", ident.friction_closing_a), ("opening", ident.friction_opening_a)):
        if v.determined and v.value < -max(3.0 * (v.sd or 0.0), 1e-3):
            bad.append(f"{lab} friction current {v.value * 1e3:.1f} mA")
    bad += [f"{n} stiffness {v.value:.3g}" for n, v in ident.stiffness.items() if v.value <= 0]
    bad += [f"{n} preload {v.value:.3g} rad" for n, v in ident.preload.items() if v.value < 0]
    if ident.tau_s.value >= 0.99 * TAU_MAX_S:
        bad.append(f"lag {ident.tau_s.value:.2f} s")
    if bad:
        raise InputError(
            "the fit is not physical (" + ", ".join(bad) + "); is the pipeline's actuator "
            "(gear ratio, torque constant, spool) right for this finger?"
        )


def _lag_confounded(common: ModelFit, per_joint: ModelFit, spec: FreeFingerSpec) -> bool:
    """Whether a common-scale fit's free τ and its per-joint fit's disagree by more than
    :data:`SEPARATION_Z` SDs of their difference. The per-joint fit nests the common one, so
    the common scale is then what is wrong, and its τ is in part the rounding it lends the
    breakaways' spread: a free closing of an undamped finger drawn ±10 %, sampled at 200 Hz,
    gave 259 ± 3 ms by the common scale and 0 ± 10 ms per joint (whose increments were not
    all significant, so the common scale was kept)."""
    if not common.layout.tau_free or per_joint.layout.mode != "joints":
        return False
    tc, tj = common.params(spec).tau, per_joint.params(spec).tau
    sd = math.hypot(common.sd("tau_s", spec), per_joint.sd("tau_s", spec))
    return bool(abs(tc - tj) > SEPARATION_Z * sd)


def _lag_of_joints(common: ModelFit, per_joint: ModelFit, spec: FreeFingerSpec) -> str:
    """Whether the common-scale fit is to take the per-joint fit's τ: ``determined`` where
    the per-joint fit determines it, ``evidenced`` where the common scale's τ is confounded
    (:func:`_lag_confounded`) and the per-joint τ lies over :data:`LAG_EVIDENCE_Z` SDs
    above zero (the lag is there, and lies between the two fits, :func:`_with_lag_of`:
    the same finger with 80 ms of lag and 5 mA of noise at 200 Hz gave 121 ± 18 ms by the
    common scale and 42 ± 14 ms per joint); else ''."""
    if _tau_determined(per_joint, spec):
        return "determined"
    shows_lag = per_joint.params(spec).tau > LAG_EVIDENCE_Z * per_joint.sd("tau_s", spec)
    if shows_lag and _lag_confounded(common, per_joint, spec):
        return "evidenced"
    return ""


def _lag_undetermined(chosen: ModelFit, per_joint: ModelFit | None, spec: FreeFingerSpec) -> str:
    """Why τ is to be left at nominal ('' when the chosen fit determines it): its SD, or a
    common scale's τ confounded with the breakaways' spread (:func:`_lag_confounded`)
    where the per-joint fit shows no lag."""
    p = chosen.params(spec)
    if not _tau_determined(chosen, spec):
        sd = chosen.sd("tau_s", spec) if chosen.layout.tau_free else (chosen.tau_sd_s or math.nan)
        return (
            f"lag τ: not determined (fit {p.tau:.3f} ± {sd:.3f} s; the logs need a hold, an "
            "opening or a change of speed); left at nominal"
        )
    if per_joint is None or not _lag_confounded(chosen, per_joint, spec):
        return ""
    tj, sd_j = per_joint.params(spec).tau, per_joint.sd("tau_s", spec)
    return (
        f"lag τ: not determined (the common scale gives {p.tau:.3f} ± "
        f"{chosen.sd('tau_s', spec):.3f} s and the per-joint fit {tj:.3f} ± {sd_j:.3f} s: the "
        "common scale takes the breakaways' spread for lag, and the per-joint fit finds none "
        "it determines); left at nominal"
    )


def _tau_determined(fit: ModelFit, spec: FreeFingerSpec) -> bool:
    """τ is determined when free (or fixed at another fit's value, :func:`_with_lag_of`) and
    known to max(10 ms, 25 %) at 1σ, or fixed at a per-joint τ that shows a lag the common
    scale confounds (``evidenced``, :func:`_lag_of_joints`)."""
    if fit.tau_evidenced:
        return True
    if not fit.layout.tau_free and fit.tau_sd_s is None:
        return False
    tau = fit.params(spec).tau
    sd = fit.sd("tau_s", spec) if fit.layout.tau_free else float(fit.tau_sd_s or 0.0)
    return _tau_known(tau, sd)


def _tau_known(tau: float, sd: float) -> bool:
    """A τ known to max(:data:`TAU_SD_MAX_S`, :data:`TAU_REL_SD_MAX` of itself) at 1σ."""
    return bool(np.isfinite(sd) and sd <= max(TAU_SD_MAX_S, TAU_REL_SD_MAX * tau))


def assemble(
    fit: ModelFit, logs: list[FitLog], spec: FreeFingerSpec, notes: list[str]
) -> Identification:
    """The parameter set with SDs and determined flags from the chosen fit."""
    p = fit.params(spec)
    lay = fit.layout
    eta = p.gain / spec.gain_per_efficiency
    stiff, pre = _elastic_values(fit, spec)
    tau_sd = fit.sd("tau_s", spec) if lay.tau_free else (fit.tau_sd_s or 0.0)
    tau_sd = math.hypot(tau_sd, fit.tau_choice_sd_s)
    tau_ok = lay.tau_free or fit.tau_sd_s is not None
    closing, opening = lay.friction_names()
    return Identification(
        efficiency=_value(eta, eta * fit.sd("gain_rel", spec) / fit.x[0], spec.efficiency),
        friction_closing_a=_value(*_mean_friction(fit, spec, closing), spec.friction_a),
        friction_opening_a=_value(
            *(_mean_friction(fit, spec, opening) if opening else (spec.friction_opening_a, 0.0)),
            spec.friction_opening_a,
            ok=lay.opening,
        ),
        friction_per_log_a=(
            tuple(zip(p.i_fc.tolist(), p.i_fo.tolist(), strict=True))
            if any(lay.friction_per_log)
            else ()
        ),
        tau_s=_value(p.tau, tau_sd, spec.tau_s, ok=tau_ok, note=fit.tau_source),
        stiffness=stiff,
        preload=pre,
        mode=lay.mode,
        current_offset_a=tuple(float(v) for v in p.i0),
        residual_rms_nmm=fit.rms_nmm,
        sd_inflation=fit.inflation,
        n_samples=fit.n_used,
        logs=tuple(log.name for log in logs),
        phases=tuple(
            {
                "closing_s": log.segments.closing_s,
                "hold_s": log.segments.hold_s,
                "opening_s": log.segments.opening_s,
            }
            for log in logs
        ),
        undetermined=tuple([*notes, *fit.notes]),
    )


def _mean_friction(fit: ModelFit, spec: FreeFingerSpec, names: list[str]) -> tuple[float, float]:
    """The mean of the friction entries ``names`` (one shared, or one per log) and its SD:
    the fit's own, or, where the logs' frictions scatter more than that, the scatter's
    standard error s/√n (a friction that varies from closing to closing)."""
    order = fit.layout.names(spec)
    idx = [order.index(n) for n in names]
    values = fit.x[idx]
    n = len(idx)
    fit_var = float(np.sum(fit.cov[np.ix_(idx, idx)])) / n**2
    scatter_var = float(np.var(values, ddof=1)) / n if n > 1 else 0.0
    return float(np.mean(values)), math.sqrt(max(fit_var, scatter_var, 0.0))


def _friction_per_log(logs: list[FitLog]) -> tuple[bool, bool]:
    """Whether each log gets its own closing and its own opening friction current: a
    motor's friction varies from closing to closing (with temperature, wear, the tendon's
    seat), so several logs that share one would leave the difference in the residual,
    where it reads as lag. The closing friction is each log's when every log has its rest
    (for its current offset), the opening one when every log also opens (else one,
    from the logs that open)."""
    closing = len(logs) > 1 and all(bool(np.any(log.segments.phase == PHASE_REST)) for log in logs)
    return closing, closing and all(log.segments.has_opening for log in logs)


def _nominal(logs: list[FitLog], spec: FreeFingerSpec) -> Params:
    i0 = [
        float(np.mean(log.current_a[log.segments.phase == PHASE_REST]))
        if np.any(log.segments.phase == PHASE_REST)
        else 0.0
        for log in logs
    ]
    return Params(
        spec.gain_nmm_per_a,
        spec.tau_s,
        np.full(len(logs), spec.friction_a),
        np.full(len(logs), spec.friction_opening_a),
        np.array(i0),
        spec.breakaway_nmm,
        spec.increment,
    )


def _refit(
    fit: ModelFit,
    layout: Layout,
    logs: list[FitLog],
    spec: FreeFingerSpec,
    f_scale: float,
    *,
    max_nfev: int = 200,
) -> ModelFit:
    """``fit`` again under another layout (τ fixed or freed), keeping its notes."""
    names = fit.layout.names(spec)
    q_s = (fit.x[names.index("q")], fit.x[names.index("s")]) if "q" in names else (1.0, 1.0)
    x0 = _pack(layout, fit.params(spec), spec, q_s)
    cov = max_nfev >= 200
    refit = fit_model(layout, x0, logs, spec, f_scale, with_cov=cov, max_nfev=max_nfev)
    return replace(refit, notes=fit.notes)


def _retune_tau(
    fit: ModelFit, raw: list[FitLog], spec: FreeFingerSpec, f_scale: float
) -> tuple[ModelFit, list[FitLog]]:
    """The τ search again under the chosen model's layout: a common-scale fit that misses
    separate breakaways takes their spread for lag rounding; the per-joint model does not.
    Each τ of :data:`TAU_GRID_S` is fitted from ``fit`` with τ fixed (same stop-return mask
    for all), then the best is refined with τ free on the logs masked for its τ."""
    searched = [_without_stop_return(log, spec, TAU_SEARCH_MASK_S) for log in raw]
    best = None
    for tau in TAU_GRID_S:
        lay = replace(fit.layout, tau_free=False, tau_fixed=tau)
        trial = _refit(replace(fit, x=fit.x), lay, searched, spec, f_scale, max_nfev=60)
        if best is None or trial.cost < best.cost:
            best = trial
    assert best is not None
    masked = [_without_stop_return(log, spec, best.layout.tau_fixed) for log in raw]
    tuned = _refit(best, replace(best.layout, tau_free=True), masked, spec, f_scale)
    return replace(tuned, notes=fit.notes), masked


def _with_lag_of(
    fit: ModelFit, lag: ModelFit, raw: list[FitLog], spec: FreeFingerSpec, f_scale: float
) -> tuple[ModelFit, list[FitLog]]:
    """``fit`` (a common spring and preload scale) with τ fixed at the per-joint fit's.

    When the joints' breakaways are not separable one common scale is kept, but a real
    finger's breakaways scatter around it, and a common-scale fit whose lag may round them
    takes that scatter for lag (80 ms came out 100–190 ms over ±10 % fingers). The
    per-joint fit lets each breakaway sit where it is, so its τ is the lag's alone; the
    other parameters are the common fit's again at that τ.

    Where current noise blurs the breakaways the per-joint fit errs the other way: it
    bends its breakaways into the rounding and reads τ low (over 10 engine fingers drawn
    ±10 % with 5 mA and 80 ms, per-joint 53–83 ms at SDs of 6–9 ms, common scale 86–147
    ms; the true lag lay between the two every time). τ's SD therefore adds the spread
    of a value uniform between the two fits, |τ_common − τ_joints|/√12; whether τ is
    determined still rests on the per-joint fit's own SD.
    """
    tau = lag.params(spec).tau
    masked = [_without_stop_return(log, spec, tau) for log in raw]
    fixed = replace(fit.layout, tau_free=False, tau_fixed=tau)
    refit = _refit(fit, fixed, masked, spec, f_scale)
    choice = abs(fit.params(spec).tau - tau) / math.sqrt(12.0)
    return replace(refit, tau_sd_s=lag.sd("tau_s", spec), tau_choice_sd_s=choice), masked


def _creep_tau(logs: list[FitLog]) -> tuple[float, float] | None:
    """τ and its SD from the holds' creep (:mod:`softcontact.estimate.creep`) of the logs
    whose creep determines it: their inverse-variance mean, with the larger of its SD and
    the standard error of their scatter; None where no log's does. Creeps no longer than
    :data:`CREEP_SMOOTHING_LAGS` × ingest's smoothing time are the filter's rounding of
    the ramp's end, not a lag (an undamped finger's came out at the 5 ms grid step)."""
    fits = []
    for log in logs:
        t = np.arange(log.theta_a_rad.size) * log.dt_s
        top = int(np.argmax(log.theta_a_rad))
        c = creep_lag(t, log.theta_a_rad, log.velocity_rad_s, log.direction, top)
        if c and _tau_known(c.tau_s, c.sd_s) and c.tau_s > CREEP_SMOOTHING_LAGS * log.smoothing_s:
            fits.append(c)
    if not fits:
        return None
    x = np.array([c.tau_s for c in fits])
    w = 1.0 / np.array([c.sd_s for c in fits]) ** 2
    sd = 1.0 / math.sqrt(float(w.sum()))
    if x.size > 1:
        sd = max(sd, float(np.std(x, ddof=1)) / math.sqrt(x.size))
    return float(w @ x / w.sum()), sd


def _robust_scale(fit: ModelFit, logs: list[FitLog], spec: FreeFingerSpec) -> float:
    r = _residuals(fit.x, fit.layout, logs, spec)
    return max(3.0 * 1.4826 * float(np.median(np.abs(r - np.median(r)))), 1e-3)


def _without_stop_return(log: FitLog, spec: FreeFingerSpec, tau_s: float) -> FitLog:
    """``log`` with the opening samples where a damped joint is still returning to its stop
    left out of the residual: from the first opening sample below the breakaway angle (times
    :data:`OPENING_STOP_MARGIN`, plus one lag's motion) for :data:`OPENING_STOP_LAGS` lags."""
    x, k, th0 = spec.transmission, spec.stiffness_nmm_per_rad, spec.preload_rad
    t_break = float(np.max(k * th0 / x, initial=0.0))
    theta_break = spec.flexure_compliance * t_break + float(
        np.sum(np.maximum(x * x * t_break / k - x * th0, 0.0))
    )
    # The joints reach their static stop angle one lag's motion before θ_a does.
    lead = OPENING_STOP_MARGIN * theta_break + tau_s * np.abs(log.velocity_rad_s)
    after_top = np.arange(log.theta_a_rad.size) > int(np.argmax(log.theta_a_rad))
    below = (log.segments.phase == PHASE_OPENING) & after_top & (log.theta_a_rad < lead)
    start = np.flatnonzero(below & ~np.roll(below, 1))
    n = int(np.ceil(OPENING_STOP_LAGS * tau_s / log.dt_s))
    use = log.use.copy()
    for i in start:
        use[i : i + n] = False
    return replace(log, use=use)


def identify(logs: list[FitLog], spec: FreeFingerSpec) -> Identification:
    """Fit the finger jointly to the logs (one finger, a current offset per log, the
    friction shared or one per log, :func:`_friction_per_log`) and say what the data could
    not determine. Where the holds' creep gives τ (:func:`_creep_tau`) every fit is made at
    that τ; else τ is searched with the springs (:func:`_fit_with_tau`).

    Raises
    ------
    InputError
        Contact in a closing, or an unphysical fit.
    """
    nominal = _nominal(logs, spec)
    check_free_path(logs, spec, nominal)
    opening = any(log.segments.has_opening for log in logs)
    mode = "common" if spec.names else "none"
    lay = Layout(mode, len(logs), opening, False, 0.0, _friction_per_log(logs))
    creep = _creep_tau(logs)
    if creep is not None:
        chosen, used, f_scale, per_joint = _fit_at_creep(lay, nominal, logs, spec, creep)
    else:
        chosen, used, f_scale, per_joint = _fit_with_tau(lay, nominal, logs, spec)
    notes = [] if opening else ["opening friction: no log opens the finger; left at nominal"]
    lag_note = _lag_undetermined(chosen, per_joint, spec)
    if lag_note:
        notes.append(lag_note)
        fixed = replace(chosen.layout, tau_free=False, tau_fixed=spec.tau_s)
        chosen = _refit(chosen, fixed, used, spec, f_scale)
    check_free_path(used, spec, chosen.params(spec))
    ident = assemble(chosen, used, spec, notes)
    _check_physical(ident)
    return ident


def _fit_with_tau(
    lay: Layout, nominal: Params, raw: list[FitLog], spec: FreeFingerSpec
) -> tuple[ModelFit, list[FitLog], float, ModelFit | None]:
    """The springs' model chosen with τ searched and fitted along (no creep gives it): the
    chosen fit, the logs masked for its τ, the residual scale of the robust loss, and the
    per-joint fit where the common scale was chosen over it (for
    :func:`_lag_undetermined`)."""
    _, best, logs = search_tau(lay, _pack(lay, nominal, spec, (1.0, 1.0)), raw, spec, 0.5)
    f_scale = _robust_scale(best, logs, spec)
    common = fit_model(replace(lay, tau_free=True), _free_tau(best, spec), logs, spec, f_scale)
    if not spec.names:
        return common, logs, f_scale, None
    per_joint = None
    joints = fit_joints(common, logs, spec, f_scale) if len(spec.names) > 1 else None
    chosen = choose_model(common, joints, logs, spec, f_scale)
    if joints is not None and chosen.layout.mode == "common":
        per_joint, _ = _retune_tau(joints, raw, spec, f_scale)
    chosen, logs = _retune_tau(chosen, raw, spec, f_scale)
    if per_joint is not None and (use := _lag_of_joints(chosen, per_joint, spec)):
        chosen, logs = _with_lag_of(chosen, per_joint, raw, spec, f_scale)
        chosen = replace(chosen, tau_evidenced=use == "evidenced")
    return chosen, logs, f_scale, per_joint


def _fit_at_creep(
    lay: Layout,
    nominal: Params,
    raw: list[FitLog],
    spec: FreeFingerSpec,
    creep: tuple[float, float],
) -> tuple[ModelFit, list[FitLog], float, ModelFit | None]:
    """The springs' model chosen with τ fixed at the holds' creep (:func:`_creep_tau`):
    the common scale's fit, the per-joint one and the choice between them all at that τ,
    which the creep shows by the encoder alone where the whole-path fit's τ trades with
    the breakaways' scatter and the current noise (the engine's all-effects finger: 67 ± 11
    ms per joint, 80.0 ± 4.0 from its creep, for a true 80; a spring model chosen at a wrong
    τ is chosen for the rounding). As :func:`_fit_with_tau` returns (no per-joint fit:
    the creep's τ is the lag's whichever spring model is chosen)."""
    tau, sd = creep
    logs = [_without_stop_return(log, spec, tau) for log in raw]
    fixed = replace(lay, tau_free=False, tau_fixed=tau)
    x0 = _pack(fixed, nominal, spec, (1.0, 1.0))
    start = fit_model(fixed, x0, logs, spec, 0.5, with_cov=False, max_nfev=60)
    f_scale = _robust_scale(start, logs, spec)
    chosen = fit_model(fixed, start.x, logs, spec, f_scale)
    if spec.names:
        joints = fit_joints(chosen, logs, spec, f_scale) if len(spec.names) > 1 else None
        chosen = choose_model(chosen, joints, logs, spec, f_scale)
    chosen = replace(chosen, tau_sd_s=sd, tau_evidenced=True, tau_source="from the hold's creep")
    return chosen, logs, f_scale, None

"""Pipeline configuration: one tree of frozen dataclasses read from a pipeline TOML file.

A pipeline file describes the finger (a planar tendon chain of any length), the actuator and
its sensors, and the settings of every stage (ingest, estimate, tables, simulate). It is
loaded once by :func:`load_pipeline` and validated at load: an unknown key, a missing key, a
wrong type or an out-of-range number raises :class:`~softcontact.errors.ConfigError` naming
the file and the dotted key. Nothing here does I/O beyond reading that one file.

Units are in the key names (``_mm``, ``_nmm_per_rad``, ``_rad``, ``_a``, ``_hz``, ...).
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import re
import tomllib
import types
import typing
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from softcontact.errors import ConfigError

__all__ = [
    "DEFAULT_PIPELINE",
    "MAX_SIM_SAMPLES",
    "MAX_TABLE_POINTS",
    "RANGES",
    "ActuatorConfig",
    "CsvIngestConfig",
    "EstimateConfig",
    "FingerConfig",
    "IngestConfig",
    "JointConfig",
    "JointMapEntry",
    "McapIngestConfig",
    "PipelineConfig",
    "Range",
    "SimulateConfig",
    "TablesConfig",
    "load_pipeline",
    "pipeline_from_dict",
]

#: The default pipeline file, shipped inside the package (so a plain, non-editable install has
#: it); the repository's ``pipelines/dr_hand_index.toml`` is a link to it.
DEFAULT_PIPELINE = Path(__file__).resolve().parent / "pipelines" / "dr_hand_index.toml"

PHALANGES = ("MCP", "PIP", "DIP")


@dataclass(frozen=True)
class JointConfig:
    """One revolute joint of the chain and the link that follows it (docs/model.md §1).

    ``kind = "elastic"``: a torsion spring with stiffness and preload (the hand's MCP, PIP,
    DIP joints; they cannot turn back past their stop). ``kind = "flexure"``: a soft
    flexure replaced by a pseudo-rigid-body joint with K = E·I/d, I = w·t³/12 (Eq. 1) and no
    preload; give ``youngs_modulus_mpa``, ``width_mm``, ``thickness_mm``,
    ``flexure_length_mm`` (or, instead, ``stiffness_nmm_per_rad``).
    """

    name: str
    kind: Literal["elastic", "flexure"]
    phalanx: str
    moment_arm_mm: float
    link_length_mm: float
    stiffness_nmm_per_rad: float | None = None
    preload_rad: float = 0.0
    youngs_modulus_mpa: float | None = None
    width_mm: float | None = None
    thickness_mm: float | None = None
    flexure_length_mm: float | None = None

    @property
    def stiffness(self) -> float:
        """Torsional stiffness k_j in N·mm/rad (Eq. 1 for a flexure)."""
        if self.stiffness_nmm_per_rad is not None:
            return self.stiffness_nmm_per_rad
        E, w, t, d = (
            self.youngs_modulus_mpa,
            self.width_mm,
            self.thickness_mm,
            self.flexure_length_mm,
        )
        if E is None or w is None or t is None or d is None:  # excluded by validation
            raise ValueError(f"joint {self.name}: flexure geometry incomplete")
        return E * (w * t**3 / 12.0) / d


@dataclass(frozen=True)
class FingerConfig:
    """The finger: its default id in logs, its palmar half-thickness and its joints."""

    name: str
    joints: tuple[JointConfig, ...]
    #: Offset of the palmar contact surface from the link axis (docs/model.md §6), used by the
    #: simulator's circle contact and by plots.
    half_thickness_mm: float = 4.0
    #: The finger's viscoelastic relaxation time τ, s: every joint's damping is τ times its
    #: stiffness (a Kelvin–Voigt finger), so the joints follow their quasi-static angles
    #: through a first-order lag. 0 is the quasi-static finger. ``calibrate`` identifies it.
    lag_time_constant_s: float = 0.0


@dataclass(frozen=True)
class ActuatorConfig:
    """Motor, gearhead and sensors (docs/model.md §2)."""

    gear_ratio: float
    efficiency: float
    torque_constant_mnm_per_a: float
    #: Friction current against the motor while the finger closes (motor turning forward), A.
    friction_current_a: float
    spool_radius_mm: float
    counts_per_rev: float
    #: Current-limit of the servo (A), used by the position-servo drive of the simulator.
    current_limit_a: float = 0.25
    #: Friction current while the finger opens (motor turning backward), A; unset: the same
    #: as ``friction_current_a``. ``calibrate`` fits both when a log opens the finger.
    friction_current_opening_a: float | None = None

    @property
    def opening_friction_current_a(self) -> float:
        """The friction current while opening (``friction_current_a`` when not given)."""
        if self.friction_current_opening_a is None:
            return self.friction_current_a
        return self.friction_current_opening_a


@dataclass(frozen=True)
class CsvIngestConfig:
    """How CSV logs name and scale their columns (docs/formats.md: CSV)."""

    time_column: str = "time_s"
    current_column: str = "current_a"
    position_column: str = "position_rad"
    finger_column: str = "finger"
    current_unit: Literal["A", "mA"] = "A"
    position_unit: Literal["rad", "deg", "counts"] = "rad"
    position_side: Literal["motor", "output"] = "motor"
    #: The one character between fields (``","``, ``";"``, ``"\t"``, ...).
    delimiter: str = ","
    #: The decimal mark of the numbers: ``"."`` or ``","`` (then the delimiter is not ``,``).
    decimal: Literal[".", ","] = "."
    #: Unit of the time column: seconds, milli-, micro-, nanoseconds, or ISO 8601 text
    #: (``2024-05-01T12:00:00.125Z``; no zone means UTC).
    time_unit: Literal["s", "ms", "us", "ns", "iso8601"] = "s"
    #: The encoder wraps at this many counts (e.g. 4096: 4095 → 0), with
    #: ``actuator.counts_per_rev`` counts per revolution of the shaft it reads; the position
    #: is unwrapped. 0: it does not wrap.
    position_wrap_counts: float = 0.0


@dataclass(frozen=True)
class McapIngestConfig:
    """How MCAP logs are read (docs/formats.md: MCAP). An empty topic list reads every channel
    with a JointState or MotorSample schema."""

    topics: tuple[str, ...] = ("/joint_states",)
    #: ``current``: JointState effort is the motor current in A. ``motor_torque``: effort is
    #: the motor shaft torque in N·m (current = effort / k_M).
    effort_meaning: Literal["current", "motor_torque"] = "current"
    json_schema_name: str = "softcontact.MotorSample"
    position_side: Literal["motor", "output"] = "motor"
    #: As ``ingest.csv.position_wrap_counts``, for JointState positions (0: no wrap).
    position_wrap_counts: float = 0.0


@dataclass(frozen=True)
class IngestConfig:
    """Signal conditioning of ingest (docs/model.md §2)."""

    csv: CsvIngestConfig = CsvIngestConfig()
    mcap: McapIngestConfig = McapIngestConfig()
    #: Zero-phase Butterworth low-pass on current and position (scipy sosfiltfilt).
    filter_cutoff_hz: float = 25.0
    filter_order: int = 2
    #: Below this |dθ_a/dt| (rad/s, actuator side) the finger is at rest: no friction sign.
    rest_velocity_rad_s: float = 0.02
    #: Fewer samples than this in a log (per finger) is an error.
    min_samples: int = 50
    #: A gap between samples larger than this (s) is an error for that log.
    max_gap_s: float = 0.25
    #: Duration (s) at the start of the log used as the rest reference for the position zero.
    rest_window_s: float = 0.2
    #: Largest uncompressed MCAP chunk inflated (bytes): a chunk declaring or inflating to
    #: more is skipped with a message (a decompression bomb costs no more memory than this).
    max_chunk_bytes: int = 256 * 2**20


@dataclass(frozen=True)
class EstimateConfig:
    """Contact detection and K_c classification."""

    #: Torque increase after contact over which K_c is fitted (the paper's ΔT_a), N·mm.
    kc_window_nmm: float = 1.5
    #: Longer K_c window (N·mm) for contacts whose K_c over ``kc_window_nmm`` is below
    #: ``soft_kc_ratio`` × the preshaping tangent stiffness: MCP and PIP contacts, whose
    #: stiffness rises by under 6 % over the window (docs/model.md §7), so that the longer
    #: secant cuts the K_c noise (≈ 2.8× over 3 N·mm) at little bias. DIP contacts keep
    #: ``kc_window_nmm``. A value ≤ ``kc_window_nmm`` switches it off.
    kc_window_soft_nmm: float = 3.0
    soft_kc_ratio: float = 3.5
    #: Longer K_c window (N·mm) for the other contacts (DIP range), used where it gives K_c a
    #: smaller SD (or what the closing has of it). The DIP keeps stiffening after contact,
    #: so its secant over this window reads above the one over ``kc_window_nmm`` by an
    #: excess the model's quasi-static contact path gives at the contact's torque
    #: (1.07–1.21 for 5 N·mm on the nominal finger; docs/model.md §7); K_c is that secant
    #: divided by the excess, with the excess's SD in its own: its spread over positions and
    #: object sizes, and ``long_window_excess_sd`` (at the full window, in proportion below)
    #: for what the frictionless path does not know: a sticking contact's excess differs by
    #: up to ±0.1 (μ 0.3–0.6). A value ≤ ``kc_window_nmm`` switches it off.
    kc_window_long_nmm: float = 5.0
    long_window_excess_sd: float = 0.05
    #: ``secant``: the paper's ΔT_a/Δθ_a, a robust straight line over the window (reads a
    #: few % high on the DIP, whose stiffness keeps rising after contact). ``tangent``: the
    #: slope at the contact instant of a parabola joined to the preshaping line: unbiased,
    #: but about twice as noisy (see the README's benchmark).
    kc_fit: Literal["secant", "hinge", "tangent"] = "secant"
    #: Torque rise after a candidate instant over which detection compares stiffness (N·mm);
    #: longer than the K_c window, so weak stiffness jumps stand out of heavy noise.
    detect_window_nmm: float = 3.0
    #: Torque span before a candidate instant over which detection fits the preshaping slope
    #: (N·mm). With every joint turning the free curve is a straight line, so a span longer
    #: than ``pre_window_nmm`` costs no bias and makes the stiffness ratio's test far
    #: stronger (its error is mostly the pre-contact slope's).
    detect_pre_window_nmm: float = 3.0
    #: Minimum persistent departure from the free curve, in θ_a (rad), to call contact.
    detect_threshold_rad: float = 0.02
    #: The departure must persist for this torque increase (N·mm).
    detect_persist_nmm: float = 0.6
    #: Actuator motion below this (rad) over the log means no motion.
    min_motion_rad: float = 0.05
    #: Segmentation of a log into closings (docs/formats.md: Contact estimates): θ_a rising
    #: above ``closing_start_rad`` starts a closing, and only θ_a falling back below
    #: ``closing_end_rad`` (the finger opened, near its rest) ends it, so noise, pauses,
    #: holds and small reversals between the two never split a closing (rad).
    closing_start_rad: float = 0.15
    closing_end_rad: float = 0.05
    #: Post-/pre-contact stiffness ratio that counts as a contact (model: ≥ 1.76).
    min_stiffness_ratio: float = 1.3
    #: The stiffness jump must exceed this many standard errors (noise).
    min_significance: float = 4.0
    #: Torque span before the contact used for the preshaping slope (N·mm).
    pre_window_nmm: float = 1.5
    #: Scale K_c by the ratio of the measured to the model preshaping tangent stiffness, which
    #: cancels a gain error (efficiency, torque constant) of the current-to-torque conversion.
    self_calibrate: bool = True
    #: ... but only where that ratio is within this share of 1: a preshaping slope further
    #: off is not the straight free curve (a breakpoint or a lag's transient inside the
    #: span), so K_c and T_a are left uncorrected. The same bound holds the breakaway
    #: second look's straightened preshaping slope to the model's.
    max_gain_correction: float = 0.2
    #: Phalanx confidence below this makes the status ``ambiguous``.
    min_confidence: float = 0.8
    #: Relative model uncertainty on K_c added in quadrature to the fit's uncertainty.
    model_rel_uncertainty: float = 0.04
    #: The finger keeps stiffening after first contact (docs/model.md §7): a secant over a
    #: window of W N·mm reads 1 + a·W times the first-contact K_c of the model's tables, a
    #: per N·mm of T_a, one value per phalanx of ``PHALANGES`` (MCP, PIP, DIP). Measured on
    #: the quasi-static contact path (§6) and on an independent contact engine alike. On
    #: the last link the estimator takes the rise from the model's own paths, per position
    #: and mode (§9.1); the DIP value stands only where those have no path.
    kc_stiffening_per_nmm: tuple[float, ...] = (0.0, 0.015, 0.065)
    #: ... and the SD of a (object radius and position), per phalanx, per N·mm.
    kc_stiffening_sd_per_nmm: tuple[float, ...] = (0.005, 0.015, 0.016)
    #: Degrees of freedom ν of the Student-t likelihood of a measured K_c about a hypothesis
    #: (docs/model.md §7): the SD is itself estimated from a few independent samples and the
    #: model's errors are not Gaussian, so a K_c a few SDs from a hypothesis does not rule it
    #: out. Large (1e6) is the Gaussian.
    kc_error_dof: float = 5.0
    #: DIP fraction boundary between position A and B (docs/formats.md: 0.6).
    dip_ab_boundary: float = 0.6
    #: DIP position (A/B) posterior below this: status ambiguous (the A/B call is still made).
    #: On the bench's 13 corpora (286 DIP calls after calibrate) the wrong A/B calls had
    #: posteriors up to 0.84: the posterior is overconfident where μ and the finger are
    #: uncertain, so the bar is 0.9.
    min_dip_confidence: float = 0.9
    #: Finger–object friction coefficients μ that K_c is classified under, with equal prior
    #: (docs/model.md §9): at each μ the contact sticks where its friction ratio allows and
    #: slips on the friction-cone edge elsewhere. ``[0.0]`` is the paper's frictionless
    #: contact alone.
    friction_coefficients: tuple[float, ...] = (0.0, 0.15, 0.3, 0.45, 0.6)
    #: Prior weight of each of ``friction_coefficients`` (normalised; [] = equal weights).
    #: The default gives the paper's frictionless contact a third and spreads the rest over
    #: μ 0.15–0.6 (the README's benchmark compares the choices).
    friction_prior: tuple[float, ...] = (2.0, 1.0, 1.0, 1.0, 1.0)
    #: Learn the friction prior from the run's contacts (docs/model.md §9.3): ``estimate``
    #: weighs every contact of the run under each μ, fits the weights of the μ those
    #: contacts share (empirical Bayes, ``friction_prior`` as the Dirichlet prior) and
    #: classifies every contact again under them. False: each closing under
    #: ``friction_prior`` alone, as the online estimator does.
    friction_prior_from_run: bool = True
    #: How many contacts' worth ``friction_prior`` counts for when it is learned from the
    #: run (the Dirichlet prior's total pseudo-count).
    friction_prior_pseudocount: float = 3.0
    #: Pool the gain correction over each finger's closings in the run (docs/model.md
    #: §9.4): the current-to-torque gain is the actuator's, shared by its closings, while
    #: each closing's own preshaping slope measures it with noise. False: each closing
    #: with its own, as the online estimator does.
    gain_from_run: bool = True


@dataclass(frozen=True)
class TablesConfig:
    """The grid of the K_c tables and of the estimator's lookup."""

    ta_min_nmm: float = 12.5
    ta_max_nmm: float = 24.0
    ta_step_nmm: float = 0.25
    fraction_min: float = 0.05
    fraction_max: float = 0.95
    fraction_step: float = 0.05
    #: 1-based links to tabulate; empty means every link.
    links: tuple[int, ...] = ()
    #: Torques (N·mm) of the two K_c-vs-position curves of Fig. 8.
    plot_torques_nmm: tuple[float, ...] = (16.0, 20.0)


@dataclass(frozen=True)
class SimulateConfig:
    """Sensor and drive settings of the simulator."""

    sample_rate_hz: float = 1000.0
    jitter_s: float = 0.0
    current_noise_a: float = 0.002
    adc_step_a: float = 0.001
    #: Torque ramp rate of the current drive (N·mm/s).
    ramp_rate_nmm_per_s: float = 4.0
    #: Motor-side speed of the position servo drive (rad/s at the actuator, θ_a).
    servo_speed_rad_s: float = 0.4
    #: Rest before the motion and hold after it (s).
    rest_s: float = 0.5
    hold_s: float = 0.5
    #: The finger's viscous time constant τ (s): every joint's damping is τ·k_j (a
    #: Kelvin–Voigt finger, simulated in time); 0 is quasi-static.
    lag_s: float = 0.0
    #: Actuation torque at the end of a closing (N·mm).
    final_ta_nmm: float = 23.0
    #: Coulomb friction coefficient μ at the finger–object contact (stick and slip); 0:
    #: frictionless sliding.
    contact_friction: float = 0.0
    #: Each log's friction current is drawn uniformly in i_f·[1 − x, 1 + x] (0: nominal).
    friction_spread: float = 0.0
    #: One "real finger" per run: joint stiffnesses and preloads drawn uniformly within
    #: ±x of nominal (0: the nominal finger); written to ``true_pipeline.toml``.
    finger_spread: float = 0.0
    #: Coloured (Ornstein–Uhlenbeck) current noise: SD (A) and correlation time (s).
    coloured_noise_a: float = 0.0
    coloured_noise_time_s: float = 0.05
    #: Encoder counts per motor revolution of the simulated sensor (0: the actuator's).
    counts_per_rev: float = 0.0
    #: Free closings with their opening written to ``calibration/`` (0: none).
    calibration_logs: int = 0


@dataclass(frozen=True)
class JointMapEntry:
    """One ``[[joint_map]]`` entry: the finger id of a log (a CSV finger cell, a JointState
    name) and the finger model (``finger.name`` or a ``models[].name``) it is estimated
    under."""

    log_name: str
    model: str


@dataclass(frozen=True)
class PipelineConfig:
    """The whole pipeline file.

    ``finger`` is the first finger model (and the id of a log that names none); ``models``
    holds further finger models of a hand (a thumb, other fingers), ``joint_map`` maps the
    finger ids of logs to the models. With neither, every finger id of a log is estimated
    under ``finger``; with either, an id is estimated under the model it maps to, or else
    the model of its own name, or not at all (:meth:`model_for`)."""

    name: str
    finger: FingerConfig
    actuator: ActuatorConfig
    models: tuple[FingerConfig, ...] = ()
    joint_map: tuple[JointMapEntry, ...] = ()
    ingest: IngestConfig = IngestConfig()
    estimate: EstimateConfig = EstimateConfig()
    tables: TablesConfig = TablesConfig()
    simulate: SimulateConfig = SimulateConfig()
    description: str = ""
    #: Where it was read from, and a digest of its bytes (for idempotent reruns).
    source: str = field(default="<dict>", compare=False)
    digest: str = field(default="", compare=False)

    def replace(self, **changes: Any) -> PipelineConfig:
        """A copy with top-level sections replaced (frozen dataclasses are never mutated)."""
        return dataclasses.replace(self, **changes)

    @property
    def finger_models(self) -> tuple[FingerConfig, ...]:
        """Every finger model: ``finger``, then ``models``."""
        return (self.finger, *self.models)

    def model_for(self, log_name: str | None) -> FingerConfig | None:
        """The finger model a log's finger id is estimated under, or None (no model)."""
        if not self.models and not self.joint_map:
            return self.finger
        by_name = {m.name: m for m in self.finger_models}
        for entry in self.joint_map:
            if entry.log_name == log_name:
                return by_name[entry.model]
        return by_name.get(log_name or "")

    def unmapped_reason(self, log_name: str | None) -> str:
        """Why :meth:`model_for` gives no model for ``log_name`` (one phrase)."""
        models = ", ".join(repr(m.name) for m in self.finger_models)
        return (
            f"{log_name!r} has no finger model in {self.source} (not in joint_map, and no "
            f"model of that name among {models})"
        )


# --------------------------------------------------------------------------------------
# Physical ranges
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Range:
    """The accepted closed interval ``[lo, hi]`` of a numeric key, and its unit."""

    lo: float
    hi: float
    unit: str = ""

    def describe(self) -> str:
        """``between 0.01 and 100 mm`` for messages and docs/formats.md."""
        unit = f" {self.unit}" if self.unit else ""
        return f"between {self.lo:g} and {self.hi:g}{unit}"


#: Every numeric key of the pipeline file and the physical range it must lie in, checked at
#: load (exit 2 naming the key). Keys of array items (``finger.joints``) are written with
#: ``[]``; the range of an array of numbers applies to each of its numbers. The bounds are
#: generous for any tendon-driven finger, but keep every quantity finite, away from zero where
#: it divides, and every grid and simulated log of bounded size. docs/formats.md lists them.
_FINGER_RANGES: dict[str, Range] = {
    "finger.half_thickness_mm": Range(0.0, 100.0, "mm"),
    "finger.lag_time_constant_s": Range(0.0, 10.0, "s"),
    "finger.joints[].moment_arm_mm": Range(0.01, 100.0, "mm"),
    "finger.joints[].link_length_mm": Range(0.1, 1000.0, "mm"),
    "finger.joints[].stiffness_nmm_per_rad": Range(1e-3, 1e6, "N·mm/rad"),
    "finger.joints[].preload_rad": Range(0.0, 2.0 * math.pi, "rad"),
    "finger.joints[].youngs_modulus_mpa": Range(1e-3, 1e6, "MPa"),
    "finger.joints[].width_mm": Range(0.01, 1000.0, "mm"),
    "finger.joints[].thickness_mm": Range(0.01, 100.0, "mm"),
    "finger.joints[].flexure_length_mm": Range(0.01, 1000.0, "mm"),
}
RANGES: dict[str, Range] = {
    **_FINGER_RANGES,
    "actuator.gear_ratio": Range(0.1, 1e5),
    "actuator.efficiency": Range(0.01, 1.0),
    "actuator.torque_constant_mnm_per_a": Range(1e-3, 1e5, "mN·m/A"),
    "actuator.friction_current_a": Range(0.0, 100.0, "A"),
    "actuator.spool_radius_mm": Range(0.01, 1000.0, "mm"),
    "actuator.counts_per_rev": Range(1.0, 1e9, "counts"),
    "actuator.current_limit_a": Range(1e-4, 1000.0, "A"),
    "actuator.friction_current_opening_a": Range(0.0, 100.0, "A"),
    "ingest.filter_cutoff_hz": Range(1e-3, 1e6, "Hz"),
    "ingest.filter_order": Range(1, 8),
    "ingest.rest_velocity_rad_s": Range(1e-9, 1000.0, "rad/s"),
    "ingest.min_samples": Range(2, 1e9, "samples"),
    "ingest.max_gap_s": Range(1e-9, 3600.0, "s"),
    "ingest.rest_window_s": Range(1e-6, 3600.0, "s"),
    "ingest.csv.position_wrap_counts": Range(0.0, 1e9, "counts"),
    "ingest.mcap.position_wrap_counts": Range(0.0, 1e9, "counts"),
    "ingest.max_chunk_bytes": Range(1024, 2**32, "bytes"),
    "estimate.kc_window_nmm": Range(1e-3, 1000.0, "N·mm"),
    "estimate.kc_window_soft_nmm": Range(1e-3, 1000.0, "N·mm"),
    "estimate.soft_kc_ratio": Range(1e-3, 1000.0),
    "estimate.kc_window_long_nmm": Range(1e-3, 1000.0, "N·mm"),
    "estimate.long_window_excess_sd": Range(0.0, 1.0),
    "estimate.detect_window_nmm": Range(1e-3, 1000.0, "N·mm"),
    "estimate.detect_pre_window_nmm": Range(1e-3, 1000.0, "N·mm"),
    "estimate.detect_threshold_rad": Range(1e-6, 10.0, "rad"),
    "estimate.detect_persist_nmm": Range(1e-3, 1000.0, "N·mm"),
    "estimate.min_motion_rad": Range(1e-6, 100.0, "rad"),
    "estimate.closing_start_rad": Range(1e-6, 100.0, "rad"),
    "estimate.closing_end_rad": Range(0.0, 100.0, "rad"),
    "estimate.min_stiffness_ratio": Range(1e-3, 1000.0),
    "estimate.min_significance": Range(1e-3, 1000.0, "standard errors"),
    "estimate.pre_window_nmm": Range(1e-3, 1000.0, "N·mm"),
    "estimate.min_confidence": Range(0.0, 1.0),
    "estimate.model_rel_uncertainty": Range(0.0, 10.0),
    "estimate.max_gain_correction": Range(0.0, 0.9),
    "estimate.kc_stiffening_per_nmm": Range(-0.2, 1.0),
    "estimate.kc_stiffening_sd_per_nmm": Range(0.0, 1.0),
    "estimate.kc_error_dof": Range(1.0, 1e6),
    "estimate.dip_ab_boundary": Range(0.0, 1.0),
    "estimate.min_dip_confidence": Range(0.0, 1.0),
    "estimate.friction_coefficients": Range(0.0, 10.0),
    "estimate.friction_prior": Range(0.0, 1e6),
    "estimate.friction_prior_pseudocount": Range(1e-3, 1e6, "contacts"),
    **{"models[]." + key.removeprefix("finger."): rng for key, rng in _FINGER_RANGES.items()},
    "tables.ta_min_nmm": Range(1e-3, 1000.0, "N·mm"),
    "tables.ta_max_nmm": Range(1e-3, 1000.0, "N·mm"),
    "tables.ta_step_nmm": Range(1e-4, 1000.0, "N·mm"),
    "tables.fraction_min": Range(0.0, 1.0),
    "tables.fraction_max": Range(0.0, 1.0),
    "tables.fraction_step": Range(1e-4, 1.0),
    "tables.links": Range(1, 1000),
    "tables.plot_torques_nmm": Range(1e-3, 1000.0, "N·mm"),
    "simulate.sample_rate_hz": Range(1.0, 1e6, "Hz"),
    "simulate.jitter_s": Range(0.0, 1.0, "s"),
    "simulate.current_noise_a": Range(0.0, 10.0, "A"),
    "simulate.adc_step_a": Range(0.0, 10.0, "A"),
    "simulate.ramp_rate_nmm_per_s": Range(1e-3, 1e4, "N·mm/s"),
    "simulate.servo_speed_rad_s": Range(1e-4, 1000.0, "rad/s"),
    "simulate.rest_s": Range(0.0, 3600.0, "s"),
    "simulate.hold_s": Range(0.0, 3600.0, "s"),
    "simulate.lag_s": Range(0.0, 10.0, "s"),
    "simulate.final_ta_nmm": Range(1e-3, 1000.0, "N·mm"),
    "simulate.contact_friction": Range(0.0, 10.0),
    "simulate.friction_spread": Range(0.0, 1.0),
    "simulate.finger_spread": Range(0.0, 1.0),
    "simulate.coloured_noise_a": Range(0.0, 10.0, "A"),
    "simulate.coloured_noise_time_s": Range(1e-6, 1000.0, "s"),
    "simulate.counts_per_rev": Range(0.0, 1e9, "counts"),
    "simulate.calibration_logs": Range(0, 10_000, "logs"),
}
#: Most points (torques × fractions) of the K_c table grid.
MAX_TABLE_POINTS = 1_000_000
#: Most samples (or internal time steps) of one simulated log.
MAX_SIM_SAMPLES = 50_000_000


# --------------------------------------------------------------------------------------
# Loading and validation
# --------------------------------------------------------------------------------------

_INTERNAL = {"source", "digest"}
#: Keys earlier releases wrote that no longer mean anything: a file holding one still
#: loads, with a warning naming the key (a pipeline file from ``calibrate`` keeps working).
_RETIRED = {
    "estimate.long_window_excess": "the DIP's stiffening over the long K_c window now comes "
    "from the model at each contact's torque",
}


def load_pipeline(path: str | Path | None = None) -> PipelineConfig:
    """Read and validate a pipeline TOML file (the default one when ``path`` is None)."""
    p = Path(path) if path is not None else DEFAULT_PIPELINE
    src = str(p)
    try:
        raw = p.read_bytes()
    except FileNotFoundError:
        raise ConfigError("pipeline file not found", source=src) from None
    except OSError as exc:
        raise ConfigError(f"cannot read pipeline file ({exc.strerror})", source=src) from None
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError:
        raise ConfigError("not UTF-8 text", source=src) from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"not valid TOML ({exc})", source=src) from None
    cfg = pipeline_from_dict(data, source=src)
    return dataclasses.replace(cfg, digest=hashlib.sha256(raw).hexdigest())


def pipeline_from_dict(data: dict[str, Any], *, source: str = "<dict>") -> PipelineConfig:
    """Validate a parsed pipeline (TOML tables as dicts) into a :class:`PipelineConfig`."""
    flat = dict(data)
    # The file keeps name/description under [pipeline]; accept them at top level too.
    meta = flat.pop("pipeline", {})
    if not isinstance(meta, dict):
        raise ConfigError("must be a table", source=source, key="pipeline")
    for k in meta:
        if k not in ("name", "description"):
            raise ConfigError("unknown key", source=source, key=f"pipeline.{k}")
    flat = {**meta, **flat}
    try:
        cfg = _build(PipelineConfig, flat, "", source)
    except ConfigError as exc:
        # name and description live under [pipeline] in the file: say so in the key.
        if exc.key in ("name", "description") and exc.key not in data:
            msg = str(exc).removeprefix(f"{source}: {exc.key}: ")
            raise ConfigError(msg, source=source, key=f"pipeline.{exc.key}") from None
        raise
    _check_pipeline(cfg, source)
    return dataclasses.replace(cfg, source=source)


def _type_hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _build(cls: type, table: Any, prefix: str, source: str) -> Any:
    if not isinstance(table, dict):
        raise ConfigError("must be a table", source=source, key=prefix or "<root>")
    hints = _type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.name not in _INTERNAL}
    for key in table:
        if key not in fields and _join(prefix, key) in _RETIRED:
            why = _RETIRED[_join(prefix, key)]
            msg = f"{source}: {_join(prefix, key)} is no longer used ({why}); ignored"
            warnings.warn(msg, UserWarning, stacklevel=2)
        elif key not in fields:
            raise ConfigError("unknown key", source=source, key=_join(prefix, key))
    kwargs: dict[str, Any] = {}
    for name, f in fields.items():
        key = _join(prefix, name)
        if name not in table:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise ConfigError("missing key", source=source, key=key)
            continue
        value = _coerce(hints[name], table[name], key, source)
        _check_range(hints[name], value, key, source)
        kwargs[name] = value
    return cls(**kwargs)


def _join(prefix: str, key: str) -> str:
    return f"{prefix}.{key}" if prefix else key


def _coerce(tp: Any, value: Any, key: str, source: str) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        non_none = [a for a in args if a is not type(None)]
        if value is None:
            return None
        return _coerce(non_none[0], value, key, source)
    if origin is Literal:
        if value not in args:
            choices = ", ".join(repr(a) for a in args)
            raise ConfigError(f"must be one of {choices}, got {value!r}", source=source, key=key)
        return value
    if origin is tuple:
        if not isinstance(value, list):
            raise ConfigError(f"must be an array, got {_tname(value)}", source=source, key=key)
        item_t = args[0]
        return tuple(_coerce(item_t, v, f"{key}[{i}]", source) for i, v in enumerate(value))
    if dataclasses.is_dataclass(tp):
        return _build(tp, value, key, source)
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"must be a number, got {_tname(value)}", source=source, key=key)
        if not math.isfinite(value):
            raise ConfigError(f"must be finite, got {value}", source=source, key=key)
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"must be an integer, got {_tname(value)}", source=source, key=key)
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"must be a string, got {_tname(value)}", source=source, key=key)
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"must be true or false, got {_tname(value)}", source=source, key=key)
        return value
    raise TypeError(f"unsupported config type {tp!r}")  # pragma: no cover - programming error


def _tname(value: Any) -> str:
    return {
        bool: "a boolean",
        int: "an integer",
        float: "a number",
        str: "a string",
        list: "an array",
        dict: "a table",
    }.get(type(value), type(value).__name__) + f" ({value!r})"


def _is_numeric(tp: Any) -> bool:
    """Whether a field holds numbers: float, int, optional or an array of them."""
    if tp in (float, int):
        return True
    args = [a for a in typing.get_args(tp) if a is not type(None) and a is not Ellipsis]
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType, tuple):
        return any(_is_numeric(a) for a in args)
    return False


def _check_range(tp: Any, value: Any, key: str, source: str) -> None:
    """A numeric key's value (each number of an array) inside its :data:`RANGES` entry."""
    if not _is_numeric(tp):
        return
    rng = RANGES.get(re.sub(r"\[\d+\]", "[]", key))
    if rng is None:  # pragma: no cover - programming error, caught by the tests
        raise TypeError(f"numeric pipeline key {key} has no entry in RANGES")
    items = value if isinstance(value, tuple) else (value,)
    for i, v in enumerate(items):
        if v is not None and not rng.lo <= v <= rng.hi:
            where = f"{key}[{i}]" if isinstance(value, tuple) else key
            raise ConfigError(f"must be {rng.describe()}, got {v!r}", source=source, key=where)


def _check_models(cfg: PipelineConfig, source: str) -> None:
    """Every finger model valid, their names distinct, each joint_map entry naming a model
    and each log finger id mapped once."""
    seen: set[str] = set()
    for k, model in enumerate(cfg.finger_models):
        prefix = "finger" if k == 0 else f"models[{k - 1}]"
        if model.name in seen:
            raise ConfigError(
                f"duplicate finger model name {model.name!r}", source=source, key=prefix + ".name"
            )
        seen.add(model.name)
        _check_joints(model.joints, prefix, source)
    mapped: set[str] = set()
    for i, entry in enumerate(cfg.joint_map):
        if entry.model not in seen:
            raise ConfigError(
                f"no finger model named {entry.model!r} (models: {', '.join(sorted(seen))})",
                source=source,
                key=f"joint_map[{i}].model",
            )
        if entry.log_name in mapped:
            raise ConfigError(
                f"{entry.log_name!r} is mapped twice", source=source, key=f"joint_map[{i}].log_name"
            )
        mapped.add(entry.log_name)


def _check_pipeline(cfg: PipelineConfig, source: str) -> None:
    _check_models(cfg, source)
    joints = cfg.finger.joints
    _finish_checks(cfg, joints, source)


def _check_joints(joints: tuple[JointConfig, ...], prefix: str, source: str) -> None:
    """One finger model's joints: at least one, distinct names, known phalanges, complete
    elastic or flexure parameters."""
    if not joints:
        raise ConfigError("at least one joint is needed", source=source, key=prefix + ".joints")
    names = set()
    for i, j in enumerate(joints):
        key = f"{prefix}.joints[{i}]"
        if j.name in names:
            raise ConfigError(f"duplicate joint name {j.name!r}", source=source, key=key + ".name")
        names.add(j.name)
        if j.phalanx not in PHALANGES:
            raise ConfigError(
                f"must be one of 'MCP', 'PIP', 'DIP', got {j.phalanx!r}",
                source=source,
                key=key + ".phalanx",
            )
        geometry = (j.youngs_modulus_mpa, j.width_mm, j.thickness_mm, j.flexure_length_mm)
        if j.kind == "elastic":
            if j.stiffness_nmm_per_rad is None:
                raise ConfigError(
                    "missing key (an elastic joint needs its spring stiffness)",
                    source=source,
                    key=key + ".stiffness_nmm_per_rad",
                )
        else:
            if j.preload_rad != 0:
                raise ConfigError(
                    "a flexure has no preload; must be 0", source=source, key=key + ".preload_rad"
                )
            if j.stiffness_nmm_per_rad is None and any(g is None for g in geometry):
                missing = [
                    n
                    for n, g in zip(
                        ("youngs_modulus_mpa", "width_mm", "thickness_mm", "flexure_length_mm"),
                        geometry,
                        strict=True,
                    )
                    if g is None
                ]
                raise ConfigError(
                    "missing key (a flexure needs E, w, t, d or a stiffness)",
                    source=source,
                    key=f"{key}.{missing[0]}",
                )
            if j.stiffness_nmm_per_rad is not None and any(g is not None for g in geometry):
                raise ConfigError(
                    "give either the stiffness or the flexure's E, w, t, d, not both",
                    source=source,
                    key=key + ".stiffness_nmm_per_rad",
                )


def _finish_checks(cfg: PipelineConfig, joints: tuple[JointConfig, ...], source: str) -> None:
    t = cfg.tables
    if t.ta_max_nmm <= t.ta_min_nmm:
        raise ConfigError(
            f"must be > tables.ta_min_nmm ({t.ta_min_nmm})", source=source, key="tables.ta_max_nmm"
        )
    if t.fraction_max < t.fraction_min:
        raise ConfigError(
            f"must be >= tables.fraction_min ({t.fraction_min})",
            source=source,
            key="tables.fraction_max",
        )
    for i, link in enumerate(t.links):
        if not 1 <= link <= len(joints):
            raise ConfigError(
                f"link {link} out of range 1..{len(joints)}",
                source=source,
                key=f"tables.links[{i}]",
            )
        if link in t.links[:i]:
            raise ConfigError(f"link {link} listed twice", source=source, key=f"tables.links[{i}]")
    e = cfg.estimate
    if e.closing_end_rad >= e.closing_start_rad:
        raise ConfigError(
            f"must be < estimate.closing_start_rad ({e.closing_start_rad})",
            source=source,
            key="estimate.closing_end_rad",
        )
    if e.friction_prior and (
        len(e.friction_prior) != len(e.friction_coefficients)
        or any(not w >= 0 for w in e.friction_prior)
        or sum(e.friction_prior) <= 0
    ):
        raise ConfigError(
            f"needs one weight >= 0 per friction coefficient ({len(e.friction_coefficients)}), "
            f"not all 0; got {list(e.friction_prior)}",
            source=source,
            key="estimate.friction_prior",
        )
    for key in ("kc_stiffening_per_nmm", "kc_stiffening_sd_per_nmm"):
        if len(getattr(e, key)) != len(PHALANGES):
            raise ConfigError(
                f"needs one value per phalanx ({', '.join(PHALANGES)}); "
                f"got {list(getattr(e, key))}",
                source=source,
                key=f"estimate.{key}",
            )
    if not e.friction_coefficients or any(not m >= 0 for m in e.friction_coefficients):
        raise ConfigError(
            f"needs at least one coefficient, each >= 0; got {list(e.friction_coefficients)}",
            source=source,
            key="estimate.friction_coefficients",
        )
    _check_columns(cfg.ingest.csv, source)
    _check_sizes(cfg, source)


def _check_columns(c: CsvIngestConfig, source: str) -> None:
    """The CSV columns of time, current, position (and finger) are four different columns;
    the delimiter is one character other than the decimal mark, a quote or a line end."""
    if len(c.delimiter) != 1 or c.delimiter in '"\r\n':
        raise ConfigError(
            f"must be one character other than a quote or a line end, got {c.delimiter!r}",
            source=source,
            key="ingest.csv.delimiter",
        )
    if c.delimiter == c.decimal:
        raise ConfigError(
            f"the decimal mark {c.decimal!r} cannot also be the delimiter; set "
            'ingest.csv.delimiter (e.g. ";")',
            source=source,
            key="ingest.csv.decimal",
        )
    seen: dict[str, str] = {}
    for role in ("time", "current", "position", "finger"):
        col = getattr(c, f"{role}_column")
        if col in seen:
            raise ConfigError(
                f"{col!r} is already ingest.csv.{seen[col]}_column; each must be its own column",
                source=source,
                key=f"ingest.csv.{role}_column",
            )
        seen[col] = role


def _check_sizes(cfg: PipelineConfig, source: str) -> None:
    """Derived quantities stay in range: flexure stiffness, table grid, simulated log length."""
    stiff = RANGES["finger.joints[].stiffness_nmm_per_rad"]
    for k, model in enumerate(cfg.finger_models):
        prefix = "finger" if k == 0 else f"models[{k - 1}]"
        for i, j in enumerate(model.joints):
            if j.stiffness_nmm_per_rad is None and not stiff.lo <= j.stiffness <= stiff.hi:
                raise ConfigError(
                    f"the flexure's stiffness E·w·t³/(12·d) = {j.stiffness:.3g} N·mm/rad must "
                    f"be {stiff.describe()}",
                    source=source,
                    key=f"{prefix}.joints[{i}].youngs_modulus_mpa",
                )
    t = cfg.tables
    n_ta = (t.ta_max_nmm - t.ta_min_nmm) / t.ta_step_nmm + 1
    n_fr = (t.fraction_max - t.fraction_min) / t.fraction_step + 1
    if n_ta * n_fr > MAX_TABLE_POINTS:
        raise ConfigError(
            f"the K_c grid would have {n_ta * n_fr:.3g} points (torques × fractions; at most "
            f"{MAX_TABLE_POINTS}); use a larger step",
            source=source,
            key="tables.ta_step_nmm",
        )
    sim = cfg.simulate
    ramp_s = sim.final_ta_nmm / sim.ramp_rate_nmm_per_s
    longest = 2 * (sim.rest_s + ramp_s) + sim.hold_s + 3 * sim.lag_s
    n_sim = longest * max(sim.sample_rate_hz, 1000.0)
    if n_sim > MAX_SIM_SAMPLES:
        raise ConfigError(
            f"a simulated closing ({longest:.3g} s) would have {n_sim:.3g} samples (at most "
            f"{MAX_SIM_SAMPLES}); lower it or the durations",
            source=source,
            key="simulate.sample_rate_hz",
        )

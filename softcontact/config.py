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
import tomllib
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from softcontact.errors import ConfigError

__all__ = [
    "DEFAULT_PIPELINE",
    "ActuatorConfig",
    "CsvIngestConfig",
    "EstimateConfig",
    "FingerConfig",
    "IngestConfig",
    "JointConfig",
    "McapIngestConfig",
    "PipelineConfig",
    "SimulateConfig",
    "TablesConfig",
    "load_pipeline",
    "pipeline_from_dict",
]

#: The default pipeline file, shipped inside the package (so a plain, non-editable install has
#: it); the repository's ``pipelines/dr_hand_index.toml`` is a link to it.
DEFAULT_PIPELINE = Path(__file__).resolve().parent / "pipelines" / "dr_hand_index.toml"

PHALANGES = ("MCP", "PIP", "DIP")


def _pos(**kw: Any) -> Any:
    """A field that must be > 0."""
    return field(metadata={"check": "pos"}, **kw)


def _nonneg(**kw: Any) -> Any:
    """A field that must be >= 0."""
    return field(metadata={"check": "nonneg"}, **kw)


def _frac(**kw: Any) -> Any:
    """A field that must lie in [0, 1]."""
    return field(metadata={"check": "frac"}, **kw)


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
    moment_arm_mm: float = _pos()
    link_length_mm: float = _pos()
    stiffness_nmm_per_rad: float | None = _pos(default=None)
    preload_rad: float = _nonneg(default=0.0)
    youngs_modulus_mpa: float | None = _pos(default=None)
    width_mm: float | None = _pos(default=None)
    thickness_mm: float | None = _pos(default=None)
    flexure_length_mm: float | None = _pos(default=None)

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
    half_thickness_mm: float = _nonneg(default=4.0)
    #: The finger's viscoelastic relaxation time τ, s: every joint's damping is τ times its
    #: stiffness (a Kelvin–Voigt finger), so the joints follow their quasi-static angles
    #: through a first-order lag. 0 is the quasi-static finger. ``calibrate`` identifies it.
    lag_time_constant_s: float = _nonneg(default=0.0)


@dataclass(frozen=True)
class ActuatorConfig:
    """Motor, gearhead and sensors (docs/model.md §2)."""

    gear_ratio: float = _pos()
    efficiency: float = _pos()
    torque_constant_mnm_per_a: float = _pos()
    #: Friction current against the motor while the finger closes (motor turning forward), A.
    friction_current_a: float = _nonneg()
    spool_radius_mm: float = _pos()
    counts_per_rev: float = _pos()
    #: Current-limit of the servo (A), used by the position-servo drive of the simulator.
    current_limit_a: float = _pos(default=0.25)
    #: Friction current while the finger opens (motor turning backward), A; unset: the same
    #: as ``friction_current_a``. ``calibrate`` fits both when a log opens the finger.
    friction_current_opening_a: float | None = _nonneg(default=None)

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


@dataclass(frozen=True)
class IngestConfig:
    """Signal conditioning of ingest (docs/model.md §2)."""

    csv: CsvIngestConfig = CsvIngestConfig()
    mcap: McapIngestConfig = McapIngestConfig()
    #: Zero-phase Butterworth low-pass on current and position (scipy sosfiltfilt).
    filter_cutoff_hz: float = _pos(default=25.0)
    filter_order: int = _pos(default=2)
    #: Below this |dθ_a/dt| (rad/s, actuator side) the finger is at rest: no friction sign.
    rest_velocity_rad_s: float = _pos(default=0.02)
    #: Fewer samples than this in a log (per finger) is an error.
    min_samples: int = _pos(default=50)
    #: A gap between samples larger than this (s) is an error for that log.
    max_gap_s: float = _pos(default=0.25)
    #: Duration (s) at the start of the log used as the rest reference for the position zero.
    rest_window_s: float = _pos(default=0.2)


@dataclass(frozen=True)
class EstimateConfig:
    """Contact detection and K_c classification."""

    #: Torque increase after contact over which K_c is fitted (the paper's ΔT_a), N·mm.
    kc_window_nmm: float = _pos(default=1.5)
    #: Longer K_c window (N·mm) for contacts whose K_c over ``kc_window_nmm`` is below
    #: ``soft_kc_ratio`` × the preshaping tangent stiffness: MCP and PIP contacts, whose
    #: stiffness rises by under 6 % over the window (docs/model.md §7), so that the longer
    #: secant cuts the K_c noise (≈ 2.8× over 3 N·mm) at little bias. DIP contacts keep
    #: ``kc_window_nmm``. A value ≤ ``kc_window_nmm`` switches it off.
    kc_window_soft_nmm: float = _pos(default=3.0)
    soft_kc_ratio: float = _pos(default=3.5)
    #: ``secant``: the paper's ΔT_a/Δθ_a, a robust straight line over the window (reads a
    #: few % high on the DIP, whose stiffness keeps rising after contact). ``tangent``: the
    #: slope at the contact instant of a parabola joined to the preshaping line: unbiased,
    #: but about twice as noisy (see the README's benchmark).
    kc_fit: Literal["secant", "hinge", "tangent"] = "secant"
    #: Torque rise after a candidate instant over which detection compares stiffness (N·mm);
    #: longer than the K_c window, so weak stiffness jumps stand out of heavy noise.
    detect_window_nmm: float = _pos(default=3.0)
    #: Minimum persistent departure from the free curve, in θ_a (rad), to call contact.
    detect_threshold_rad: float = _pos(default=0.02)
    #: The departure must persist for this torque increase (N·mm).
    detect_persist_nmm: float = _pos(default=0.6)
    #: Actuator motion below this (rad) over the log means no motion.
    min_motion_rad: float = _pos(default=0.05)
    #: Post-/pre-contact stiffness ratio that counts as a contact (model: ≥ 1.76).
    min_stiffness_ratio: float = _pos(default=1.3)
    #: The stiffness jump must exceed this many standard errors (noise).
    min_significance: float = _pos(default=4.0)
    #: Torque span before the contact used for the preshaping slope (N·mm).
    pre_window_nmm: float = _pos(default=1.5)
    #: Scale K_c by the ratio of the measured to the model preshaping tangent stiffness, which
    #: cancels a gain error (efficiency, torque constant) of the current-to-torque conversion.
    self_calibrate: bool = True
    #: Phalanx confidence below this makes the status ``ambiguous``.
    min_confidence: float = _frac(default=0.8)
    #: Relative model uncertainty on K_c added in quadrature to the fit's uncertainty.
    model_rel_uncertainty: float = _nonneg(default=0.04)
    #: DIP fraction boundary between position A and B (docs/formats.md: 0.6).
    dip_ab_boundary: float = _frac(default=0.6)
    #: DIP position (A/B) posterior below this: status ambiguous (the A/B call is still made).
    min_dip_confidence: float = _frac(default=0.8)
    #: Finger–object friction coefficients μ that K_c is classified under, with equal prior
    #: (docs/model.md §9): at each μ the contact sticks where its friction ratio allows and
    #: slips on the friction-cone edge elsewhere. ``[0.0]`` is the paper's frictionless
    #: contact alone.
    friction_coefficients: tuple[float, ...] = (0.0, 0.15, 0.3, 0.45, 0.6)
    #: Prior weight of each of ``friction_coefficients`` (normalised; [] = equal weights).
    #: The default gives the paper's frictionless contact a third and spreads the rest over
    #: μ 0.15–0.6 (the README's benchmark compares the choices).
    friction_prior: tuple[float, ...] = (2.0, 1.0, 1.0, 1.0, 1.0)


@dataclass(frozen=True)
class TablesConfig:
    """The grid of the K_c tables and of the estimator's lookup."""

    ta_min_nmm: float = _pos(default=12.5)
    ta_max_nmm: float = _pos(default=24.0)
    ta_step_nmm: float = _pos(default=0.25)
    fraction_min: float = _frac(default=0.05)
    fraction_max: float = _frac(default=0.95)
    fraction_step: float = _pos(default=0.05)
    #: 1-based links to tabulate; empty means every link.
    links: tuple[int, ...] = ()
    #: Torques (N·mm) of the two K_c-vs-position curves of Fig. 8.
    plot_torques_nmm: tuple[float, ...] = (16.0, 20.0)


@dataclass(frozen=True)
class SimulateConfig:
    """Sensor and drive settings of the simulator."""

    sample_rate_hz: float = _pos(default=1000.0)
    jitter_s: float = _nonneg(default=0.0)
    current_noise_a: float = _nonneg(default=0.002)
    adc_step_a: float = _nonneg(default=0.001)
    #: Torque ramp rate of the current drive (N·mm/s).
    ramp_rate_nmm_per_s: float = _pos(default=4.0)
    #: Motor-side speed of the position servo drive (rad/s at the actuator, θ_a).
    servo_speed_rad_s: float = _pos(default=0.4)
    #: Rest before the motion and hold after it (s).
    rest_s: float = _nonneg(default=0.5)
    hold_s: float = _nonneg(default=0.5)
    #: The finger's viscous time constant τ (s): every joint's damping is τ·k_j (a
    #: Kelvin–Voigt finger, simulated in time); 0 is quasi-static.
    lag_s: float = _nonneg(default=0.0)
    #: Actuation torque at the end of a closing (N·mm).
    final_ta_nmm: float = _pos(default=23.0)
    #: Coulomb friction coefficient μ at the finger–object contact (stick and slip); 0:
    #: frictionless sliding.
    contact_friction: float = _nonneg(default=0.0)
    #: Each log's friction current is drawn uniformly in i_f·[1 − x, 1 + x] (0: nominal).
    friction_spread: float = _frac(default=0.0)
    #: One "real finger" per run: joint stiffnesses and preloads drawn uniformly within
    #: ±x of nominal (0: the nominal finger); written to ``true_pipeline.toml``.
    finger_spread: float = _frac(default=0.0)
    #: Coloured (Ornstein–Uhlenbeck) current noise: SD (A) and correlation time (s).
    coloured_noise_a: float = _nonneg(default=0.0)
    coloured_noise_time_s: float = _pos(default=0.05)
    #: Encoder counts per motor revolution of the simulated sensor (0: the actuator's).
    counts_per_rev: float = _nonneg(default=0.0)
    #: Free closings with their opening written to ``calibration/`` (0: none).
    calibration_logs: int = _nonneg(default=0)


@dataclass(frozen=True)
class PipelineConfig:
    """The whole pipeline file."""

    name: str
    finger: FingerConfig
    actuator: ActuatorConfig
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


# --------------------------------------------------------------------------------------
# Loading and validation
# --------------------------------------------------------------------------------------

_INTERNAL = {"source", "digest"}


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
        if key not in fields:
            raise ConfigError("unknown key", source=source, key=_join(prefix, key))
    kwargs: dict[str, Any] = {}
    for name, f in fields.items():
        key = _join(prefix, name)
        if name not in table:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise ConfigError("missing key", source=source, key=key)
            continue
        value = _coerce(hints[name], table[name], key, source)
        check = f.metadata.get("check")
        if check and value is not None:
            _check_range(check, value, key, source)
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


def _check_range(check: str, value: Any, key: str, source: str) -> None:
    if check == "pos" and not value > 0:
        raise ConfigError(f"must be > 0, got {value}", source=source, key=key)
    if check == "nonneg" and not value >= 0:
        raise ConfigError(f"must be >= 0, got {value}", source=source, key=key)
    if check == "frac" and not 0 <= value <= 1:
        raise ConfigError(f"must be between 0 and 1, got {value}", source=source, key=key)


def _check_pipeline(cfg: PipelineConfig, source: str) -> None:
    joints = cfg.finger.joints
    if not joints:
        raise ConfigError("at least one joint is needed", source=source, key="finger.joints")
    names = set()
    for i, j in enumerate(joints):
        key = f"finger.joints[{i}]"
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
    if cfg.actuator.efficiency > 1:
        raise ConfigError(
            f"must be <= 1, got {cfg.actuator.efficiency}", source=source, key="actuator.efficiency"
        )
    e = cfg.estimate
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
    if not e.friction_coefficients or any(not m >= 0 for m in e.friction_coefficients):
        raise ConfigError(
            f"needs at least one coefficient, each >= 0; got {list(e.friction_coefficients)}",
            source=source,
            key="estimate.friction_coefficients",
        )
    if cfg.ingest.filter_order > 8:
        raise ConfigError(
            f"must be <= 8, got {cfg.ingest.filter_order}", source=source, key="ingest.filter_order"
        )

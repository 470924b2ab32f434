"""``softcontact simulate``: closings with known truth, as a servo controller logs them.

The Python API:

- :func:`simulate_closing` — one finger closing, with contact on a chosen link at a chosen
  fraction and actuation torque on a circle of chosen radius (or ``link=None``: no contact),
  driven by a current ramp or a position servo; returns a :class:`SimulatedLog` (the logged
  arrays, the true T_a and θ_a, and a :class:`ClosingTruth`).
- :func:`simulate_hand` — several fingers sampled together (one log).
- :func:`plan_simulation` / :func:`write_simulation` — the default mix of closings and the
  folder ``OUT/logs/*``, ``OUT/labels.csv``, ``OUT/truth.csv``; :func:`run_simulate` is what
  the CLI calls.

The physics is in :mod:`~softcontact.sim.contact` (docs/model.md §6), the drives in
:mod:`~softcontact.sim.drives` and the actuator/sensor model in :mod:`~softcontact.sim.sensor`
(docs/model.md §2). Randomness comes from ``numpy.random.Generator``s seeded from the seed and the
log's index, so the same seed gives the same bytes.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from softcontact.config import MAX_SIM_SAMPLES, PipelineConfig
from softcontact.errors import ConfigError, ModelError, OutputError, UsageError
from softcontact.io.stagefolder import clean_stale, staged
from softcontact.model.finger import FingerModel
from softcontact.model.preshaping import actuator_angle
from softcontact.model.stiffness import kc_first_contact, kc_first_contact_sticking
from softcontact.progress import NULL, Progress
from softcontact.results import CommandResult
from softcontact.sim.contact import ContactPath, closing_curve, place_object
from softcontact.sim.drives import (
    DRIVES,
    DriveSeries,
    current_ramp,
    dynamic_series,
    position_servo,
)
from softcontact.sim.dynamics import DriveProfile, simulate_dynamics
from softcontact.sim.sensor import SensorModel, sample_times
from softcontact.sim.truefinger import draw_finger, pipeline_toml, true_pipeline
from softcontact.sim.writers import (
    write_csv,
    write_labels,
    write_mcap_json,
    write_mcap_ros2,
    write_truth,
)

__all__ = [
    "FINGER_NAMES",
    "FORMATS",
    "Closing",
    "ClosingTruth",
    "LogPlan",
    "SimulatedLog",
    "plan_simulation",
    "run_simulate",
    "simulate_closing",
    "simulate_grasps",
    "simulate_hand",
    "simulate_settings",
    "write_simulation",
]

FloatArray = NDArray[np.float64]

#: Log formats of ``--format`` and their file extensions.
FORMATS = {"csv": ".csv", "mcap": ".mcap", "json": ".mcap"}
#: Names of the fingers of a multi-finger log (after the pipeline's own finger).
FINGER_NAMES = ("index", "middle", "ring", "little")
_OWNED = {"logs", "labels.csv", "truth.csv", "true_pipeline.toml", "calibration"}
_EPOCH_BASE_S = 1_700_000_000.0


@dataclass(frozen=True)
class Closing:
    """One finger's closing: the contact asked for (``link`` None: no contact) and the drive.

    ``fraction`` is the contact distance from the link's joint over its length,
    ``ta_contact_nmm`` the actuation torque at first contact, ``radius_mm`` the object's.
    """

    finger: str
    link: int | None
    fraction: float | None = None
    ta_contact_nmm: float | None = None
    radius_mm: float | None = None
    drive: str = "ramp"


@dataclass(frozen=True)
class ClosingTruth:
    """What the simulator knows about one finger's closing (times in the log's clock)."""

    finger: str
    contact: bool
    link: int | None
    phalanx: str
    position_fraction: float | None
    dip_position: str | None
    drive: str
    t_contact_s: float
    ta_contact_nmm: float  # applied T_a at the contact instant
    ta_contact_static_nmm: float  # T_c of the quasi-static curve
    theta_a_contact_rad: float
    kc_model_nmm_per_rad: float
    radius_mm: float
    object_center_mm: tuple[float, float]
    ta_final_nmm: float
    stalled: bool
    ta_first_event_nmm: float  # first change of the contact set after first contact
    final_link: int | None
    final_fraction: float | None
    max_contacts: int
    noise_a: float
    lag_s: float
    sample_rate_hz: float
    t0_s: float
    phi0_rad: float
    contact_mode: str = ""  # sticking / sliding at first contact ("" without contact)
    contact_friction: float = 0.0
    kc_frictionless_nmm_per_rad: float = float("nan")
    friction_current_a: float = float("nan")
    coloured_noise_a: float = 0.0
    coloured_noise_time_s: float = float("nan")
    counts_per_rev: float = float("nan")
    opening: bool = False


@dataclass(frozen=True)
class SimulatedLog:
    """One finger of a simulated log.

    Attributes
    ----------
    finger : finger id.
    t_s : (k,) sample times in the log's clock, s.
    current_a : (k,) logged motor current, A (noise, ADC steps).
    position_rad : (k,) logged motor shaft angle, rad (counts, arbitrary zero).
    ta_nmm : (k,) true actuation torque, N·mm.
    theta_a_rad : (k,) true actuator angle from rest, rad.
    truth : the closing's truth.
    """

    finger: str
    t_s: FloatArray
    current_a: FloatArray
    position_rad: FloatArray
    ta_nmm: FloatArray
    theta_a_rad: FloatArray
    truth: ClosingTruth = field(repr=False)


def _dip_position(
    model: FingerModel, cfg: PipelineConfig, link: int, fraction: float
) -> str | None:
    dip_links = model.links_of("DIP")
    if dip_links.size and link == int(dip_links.max()):
        return "A" if fraction < cfg.estimate.dip_ab_boundary else "B"
    return None


def _first_event(path: ContactPath | None) -> float:
    if path is None:
        return float("nan")
    first = path.in_contact[0]
    changed = np.flatnonzero(np.any(path.in_contact != first, axis=1))
    return float(path.ta_nmm[changed[0]]) if changed.size else float("nan")


@dataclass(frozen=True)
class _Effects:
    """The per-log realism settings of :func:`simulate_hand` (resolved)."""

    lag_s: float
    mu: float
    opening: bool


def _sensor(
    cfg: PipelineConfig,
    noise_a: float | None,
    friction_current_a: float | None,
    coloured_noise_a: float | None,
    coloured_noise_time_s: float | None,
    counts_per_rev: float | None,
) -> SensorModel:
    s = SensorModel.from_config(cfg, noise_a=noise_a)
    ch: dict[str, Any] = {}
    if friction_current_a is not None:
        # the opening friction keeps its ratio to the closing one
        ratio = (s.friction_current_opening_a or s.friction_current_a) / max(
            s.friction_current_a, 1e-300
        )
        ch["friction_current_a"] = float(friction_current_a)
        ch["friction_current_opening_a"] = float(friction_current_a) * ratio
    if coloured_noise_a is not None:
        ch["coloured_noise_a"] = float(coloured_noise_a)
    if coloured_noise_time_s is not None:
        ch["coloured_noise_time_s"] = float(coloured_noise_time_s)
    if counts_per_rev is not None and counts_per_rev > 0:
        ch["counts_per_rev"] = float(counts_per_rev)
    for k, v in ch.items():
        if not np.isfinite(v) or v < 0:
            raise ModelError(f"{k} must be a finite number >= 0, got {v}")
    return dataclasses.replace(s, **ch) if ch else s


def _plan_finger(cfg, model, sensor, c: Closing, theta_target: float):
    """(closing, object, quasi-static curve, contact path, motion duration) of one finger."""
    sim = cfg.simulate
    if c.drive not in DRIVES:
        raise ModelError(f"unknown drive {c.drive!r}; expected one of {', '.join(DRIVES)}")
    ta_end = (
        sim.final_ta_nmm if c.drive == "ramp" else max(sensor.ta_limit_nmm, sim.final_ta_nmm) + 0.05
    )
    obj = None
    if c.link is not None:
        if c.fraction is None or c.ta_contact_nmm is None or c.radius_mm is None:
            raise ModelError(f"finger {c.finger}: a contact needs fraction, torque and radius")
        if c.ta_contact_nmm >= ta_end:
            raise ModelError(
                f"finger {c.finger}: contact torque {c.ta_contact_nmm} N·mm is not reached "
                f"by the {c.drive} drive (up to {ta_end:.2f} N·mm)"
            )
        obj = place_object(
            model,
            link=c.link,
            fraction=c.fraction,
            ta_contact_nmm=c.ta_contact_nmm,
            radius_mm=c.radius_mm,
        )
    # Far past first contact the finger may slip off or be ejected (no quasi-static
    # equilibrium): the closing then ends there, as if the drive stalled.
    curve, path = closing_curve(
        model,
        obj,
        link=c.link,
        ta_contact_nmm=c.ta_contact_nmm,
        ta_end_nmm=ta_end,
        stop_on_loss_after_nmm=2.0 * cfg.estimate.kc_window_nmm,
    )
    if c.drive == "ramp":
        motion = sim.final_ta_nmm / sim.ramp_rate_nmm_per_s
    else:
        th_stop = min(theta_target, float(curve.theta_a_at(sensor.ta_limit_nmm)))
        motion = th_stop / sim.servo_speed_rad_s
    return c, obj, curve, path, motion


def _quasi_static_drive(sim, sensor, c, curve, t_rel, theta_target, sign_v) -> DriveSeries:
    if c.drive == "ramp":
        return current_ramp(
            curve,
            t_rel,
            rate_nmm_per_s=sim.ramp_rate_nmm_per_s,
            final_ta_nmm=min(sim.final_ta_nmm, float(curve.ta_nmm[-1])),
            rest_s=sim.rest_s,
            sign_velocity_rad_s=sign_v,
        )
    return position_servo(
        curve,
        t_rel,
        speed_rad_s=sim.servo_speed_rad_s,
        ta_limit_nmm=min(sensor.ta_limit_nmm, float(curve.ta_nmm[-1])),
        theta_target_rad=theta_target,
        rest_s=sim.rest_s,
        sign_velocity_rad_s=sign_v,
    )


def _dynamic_drive(sim, sensor, model, c, obj, curve, t_rel, theta_target, sign_v, fx: _Effects):
    """The damped/frictional closing (:mod:`~softcontact.sim.dynamics`) at the samples."""
    prof = DriveProfile(
        drive=c.drive,
        rest_s=sim.rest_s,
        hold_s=sim.hold_s,
        t_end_s=float(t_rel[-1]) + 1e-3,
        rate_nmm_per_s=sim.ramp_rate_nmm_per_s,
        final_ta_nmm=min(sim.final_ta_nmm, float(curve.ta_nmm[-1])),
        speed_rad_s=sim.servo_speed_rad_s,
        theta_target_rad=theta_target,
        ta_limit_nmm=sensor.ta_limit_nmm if c.drive == "servo" else np.inf,
        opening=fx.opening,
    )
    p = simulate_dynamics(model, obj, prof, tau_s=fx.lag_s, mu=fx.mu)
    tn = prof.nodes()[0]
    d = dynamic_series(
        p,
        t_rel,
        drive=c.drive,
        rest_s=sim.rest_s,
        t_motion_end_s=float(tn[2]),
        ta_final_nmm=float(np.interp(tn[3], p.t_s, p.ta_nmm)),
        sign_velocity_rad_s=sign_v,
    )
    return d, p


def _clock(rng: np.random.Generator, time_origin: str | float) -> float:
    if not isinstance(time_origin, str):
        return float(time_origin)
    if time_origin == "epoch":
        return round(_EPOCH_BASE_S + rng.uniform(0.0, 1e8), 3)
    if time_origin == "power_on":
        return round(rng.uniform(5.0, 5000.0), 3)
    raise ModelError(f"unknown time origin {time_origin!r}; expected power_on or epoch")


def _contact_truth(model, c: Closing, d: DriveSeries, p, fx: _Effects):
    """(contact, link, fraction, mode, K_c truth, frictionless K_c) of one finger."""
    if p is None:
        contact = c.link is not None and np.isfinite(d.t_contact_s)
        link, frac, mode = c.link, c.fraction, "sliding"
    else:
        contact = p.contact_link is not None
        link, frac, mode = p.contact_link, p.contact_fraction, p.contact_mode
    if not contact or link is None or frac is None or c.ta_contact_nmm is None:
        return False, None, None, "", float("nan"), float("nan")
    if p is not None:
        frac = float(np.round(frac, 6))
    cm = frac * model.link_length_mm[link - 1]
    kc0 = float(kc_first_contact(model, c.ta_contact_nmm, link, cm))
    kc = float(kc_first_contact_sticking(model, c.ta_contact_nmm, link, cm))
    return True, link, frac, mode, kc if mode == "sticking" and fx.mu > 0 else kc0, kc0


def simulate_hand(
    cfg: PipelineConfig,
    closings: Sequence[Closing],
    *,
    noise_a: float | None = None,
    seed: int = 0,
    lag_s: float | None = None,
    sample_rate_hz: float | None = None,
    jitter_s: float | None = None,
    time_origin: str | float = "power_on",
    quantised: bool = True,
    contact_friction: float | None = None,
    friction_current_a: float | None = None,
    coloured_noise_a: float | None = None,
    coloured_noise_time_s: float | None = None,
    counts_per_rev: float | None = None,
    opening: bool = False,
) -> tuple[SimulatedLog, ...]:
    """Several fingers closing together, sampled on one clock (one log).

    Parameters
    ----------
    cfg : pipeline (finger, actuator, ``[simulate]``): the true finger of the log.
    closings : one :class:`Closing` per finger (distinct finger ids).
    noise_a : white current noise SD in A (default ``cfg.simulate.current_noise_a``).
    seed : seed of the log's random generator (sample jitter, clock origin, position zero,
        noise).
    lag_s : the finger's viscous time constant τ, s (default ``simulate.lag_s``); > 0
        simulates the damped finger in time (:mod:`~softcontact.sim.dynamics`).
    sample_rate_hz, jitter_s : override ``[simulate]``.
    time_origin : ``power_on`` (seconds since power-on), ``epoch`` (UNIX seconds) or a number
        (the log's clock at its first sample).
    quantised : apply the ADC and position-count quantisation.
    contact_friction : Coulomb μ at the contact (default ``simulate.contact_friction``).
    friction_current_a : the motor's friction current while closing, A (default the
        actuator's; the opening one keeps its ratio to it).
    coloured_noise_a, coloured_noise_time_s : Ornstein–Uhlenbeck current noise SD (A) and
        correlation time (s) (default ``[simulate]``).
    counts_per_rev : encoder counts per motor revolution (default ``simulate.counts_per_rev``
        or the actuator's).
    opening : after the hold, open back to rest (ramp down, or servo back to 0) and rest.

    Raises
    ------
    ModelError
        If a contact cannot be the first one or its continuation fails (see
        :func:`~softcontact.sim.contact.place_object`), or a setting is out of range.
    """
    if not closings:
        raise ModelError("no closing to simulate")
    names = [c.finger for c in closings]
    if len(set(names)) != len(names):
        raise ModelError(f"finger ids repeat in one log: {names}")
    sim = cfg.simulate
    model = FingerModel.from_config(cfg.finger)
    sensor = _sensor(
        cfg, noise_a, friction_current_a, coloured_noise_a, coloured_noise_time_s, counts_per_rev
    )
    fx = _Effects(
        lag_s=sim.lag_s if lag_s is None else float(lag_s),
        mu=sim.contact_friction if contact_friction is None else float(contact_friction),
        opening=bool(opening),
    )
    if not (fx.lag_s >= 0 and fx.mu >= 0 and np.isfinite(fx.lag_s + fx.mu)):
        raise ModelError(f"lag {fx.lag_s} s and friction {fx.mu} must be finite and >= 0")
    rate = sim.sample_rate_hz if sample_rate_hz is None else float(sample_rate_hz)
    jitter = sim.jitter_s if jitter_s is None else float(jitter_s)
    sign_v = 0.25 * cfg.ingest.rest_velocity_rad_s
    theta_target = float(actuator_angle(model, sim.final_ta_nmm))
    plans = [_plan_finger(cfg, model, sensor, c, theta_target) for c in closings]
    motion = max(p[4] for p in plans)
    duration = sim.rest_s + motion + sim.hold_s + 3.0 * fx.lag_s
    if fx.opening:
        duration += motion + sim.rest_s
    if not duration * max(rate, 1000.0) <= MAX_SIM_SAMPLES:
        raise ConfigError(
            f"a simulated closing of {duration:.3g} s at {rate:g} Hz exceeds {MAX_SIM_SAMPLES} "
            "samples; lower it or the durations (simulate.servo_speed_rad_s, ramp_rate_nmm_per_s)",
            key="simulate.sample_rate_hz",
        )
    rng = np.random.default_rng(seed)
    t_rel = sample_times(duration, rate, jitter, rng)
    t0 = _clock(rng, time_origin)
    dynamic = fx.lag_s > 0 or fx.mu > 0 or fx.opening
    out = []
    for c, obj, curve, path, _ in plans:
        phi0 = float(rng.uniform(-400.0, 400.0))
        p = None
        if dynamic:
            d, p = _dynamic_drive(
                sim, sensor, model, c, obj, curve, t_rel, theta_target, sign_v, fx
            )
        else:
            d = _quasi_static_drive(sim, sensor, c, curve, t_rel, theta_target, sign_v)
        current, position = sensor.log(
            d.ta_nmm,
            d.theta_a_rad,
            d.friction_sign,
            phi0_rad=phi0,
            rng=rng,
            quantised=quantised,
            t_s=t_rel,
        )
        truth = _truth(cfg, model, sensor, c, obj, curve, path, d, p, fx, rate, t0, phi0)
        out.append(
            SimulatedLog(c.finger, t0 + t_rel, current, position, d.ta_nmm, d.theta_a_rad, truth)
        )
    return tuple(out)


def _closing_and_opening(d: DriveSeries) -> tuple[FloatArray, FloatArray, FloatArray]:
    """T_a, θ_a and friction sign of a quasi-static closing (rest, closing, hold) followed
    by its opening: the same samples backwards with the motor's friction reversed. The
    frictionless quasi-static contact is elastic, so the finger opens along the path it
    closed on and ends at rest."""
    return (
        np.r_[d.ta_nmm, d.ta_nmm[::-1]],
        np.r_[d.theta_a_rad, d.theta_a_rad[::-1]],
        np.r_[d.friction_sign, -d.friction_sign[::-1]],
    )


def simulate_grasps(
    cfg: PipelineConfig,
    grasps: Sequence[Sequence[Closing]],
    *,
    noise_a: float | None = None,
    seed: int = 0,
    sample_rate_hz: float | None = None,
    time_origin: str | float = "power_on",
    friction_current_a: float | None = None,
    quantised: bool = True,
) -> tuple[tuple[SimulatedLog, ...], tuple[tuple[ClosingTruth, ...], ...]]:
    """One log of several grasps: each grasp closes (quasi-static, frictionless contact, no
    lag), holds, opens back to rest (:func:`_closing_and_opening`) and rests, then the next
    follows; every grasp names the same fingers in the same order.

    Returns the log per finger (its ``truth`` that of the first grasp) and, per grasp, the
    fingers' truths in the log's clock. Samples are uniform at the rate (no jitter).
    """
    if not grasps or not grasps[0]:
        raise ModelError("no grasp to simulate")
    names = [c.finger for c in grasps[0]]
    if any([c.finger for c in g] != names for g in grasps) or len(set(names)) != len(names):
        raise ModelError("every grasp of a log must name the same distinct fingers")
    sim, model = cfg.simulate, FingerModel.from_config(cfg.finger)
    sensor = _sensor(cfg, noise_a, friction_current_a, None, None, None)
    fx = _Effects(lag_s=0.0, mu=0.0, opening=True)
    rate = sim.sample_rate_hz if sample_rate_hz is None else float(sample_rate_hz)
    theta_target = float(actuator_angle(model, sim.final_ta_nmm))
    sign_v = 0.25 * cfg.ingest.rest_velocity_rad_s
    rng = np.random.default_rng(seed)
    t0 = _clock(rng, time_origin)
    phi0 = [float(rng.uniform(-400.0, 400.0)) for _ in names]
    series: list[list[tuple[FloatArray, ...]]] = [[] for _ in names]
    truths, start = [], 0
    for g in grasps:
        plans = [_plan_finger(cfg, model, sensor, c, theta_target) for c in g]
        duration = sim.rest_s + max(p[4] for p in plans) + sim.hold_s
        n = int(np.floor(duration * rate)) + 1
        if (start + 2 * n) > MAX_SIM_SAMPLES:
            raise ConfigError(
                f"the grasps exceed {MAX_SIM_SAMPLES} samples", key="simulate.sample_rate_hz"
            )
        t_rel = np.arange(n) / rate
        row = []
        for f, (c, obj, curve, path, _) in enumerate(plans):
            d = _quasi_static_drive(sim, sensor, c, curve, t_rel, theta_target, sign_v)
            series[f].append(_closing_and_opening(d))
            row.append(
                _truth(cfg, model, sensor, c, obj, curve, path, d, None, fx, rate,
                       t0 + start / rate, phi0[f])
            )  # fmt: skip
        truths.append(tuple(row))
        start += 2 * n
    t = t0 + np.arange(start) / rate
    logs = []
    for f, name in enumerate(names):
        ta, th, sg = (np.concatenate([s[k] for s in series[f]]) for k in range(3))
        cur, pos = sensor.log(ta, th, sg, phi0_rad=phi0[f], rng=rng, quantised=quantised, t_s=t)
        logs.append(SimulatedLog(name, t, cur, pos, ta, th, truths[0][f]))
    return tuple(logs), tuple(truths)


def _truth(cfg, model, sensor, c, obj, curve, path, d, p, fx, rate, t0, phi0) -> ClosingTruth:
    contact, link, frac, mode, kc, kc0 = _contact_truth(model, c, d, p, fx)
    if contact:
        final_link = int(curve.link_at(d.ta_final_nmm))
        final_frac = float(curve.fraction_at(d.ta_final_nmm))
    else:
        final_link, final_frac = 0, float("nan")
    return ClosingTruth(
        finger=c.finger,
        contact=bool(contact),
        link=link if contact else None,
        phalanx=model.phalanx[link - 1] if contact and link else "none",
        position_fraction=frac if contact else None,
        dip_position=_dip_position(model, cfg, link, frac)
        if contact and link and frac is not None
        else None,
        drive=c.drive,
        t_contact_s=t0 + d.t_contact_s if contact else float("nan"),
        ta_contact_nmm=d.ta_contact_nmm if contact else float("nan"),
        ta_contact_static_nmm=float(c.ta_contact_nmm) if contact else float("nan"),
        theta_a_contact_rad=d.theta_a_contact_rad if contact else float("nan"),
        kc_model_nmm_per_rad=kc,
        radius_mm=float(c.radius_mm) if obj is not None else float("nan"),
        object_center_mm=obj.center_mm if obj is not None else (float("nan"), float("nan")),
        ta_final_nmm=d.ta_final_nmm,
        stalled=d.stalled,
        ta_first_event_nmm=_first_event(path) if contact else float("nan"),
        final_link=final_link or None,
        final_fraction=final_frac if final_link else None,
        max_contacts=int(curve.n_contacts.max()),
        noise_a=sensor.current_noise_a,
        lag_s=fx.lag_s,
        sample_rate_hz=rate,
        t0_s=t0,
        phi0_rad=phi0,
        contact_mode=mode,
        contact_friction=fx.mu,
        kc_frictionless_nmm_per_rad=kc0,
        friction_current_a=sensor.friction_current_a,
        coloured_noise_a=sensor.coloured_noise_a,
        coloured_noise_time_s=sensor.coloured_noise_time_s,
        counts_per_rev=sensor.counts_per_rev,
        opening=fx.opening,
    )


def simulate_closing(
    cfg: PipelineConfig,
    *,
    link: int | None,
    fraction: float | None = None,
    ta_contact_nmm: float | None = None,
    radius_mm: float | None = None,
    drive: str = "ramp",
    noise_a: float | None = None,
    seed: int = 0,
    finger: str | None = None,
    lag_s: float | None = None,
    sample_rate_hz: float | None = None,
    jitter_s: float | None = None,
    time_origin: str | float = "power_on",
    quantised: bool = True,
    **effects: Any,
) -> SimulatedLog:
    """One finger closing, with contact on ``link`` (1-based) or none (``link=None``).

    Parameters
    ----------
    cfg : pipeline.
    link, fraction, ta_contact_nmm, radius_mm : the first contact: link, distance from its
        joint over its length, actuation torque T_c (N·mm) and object radius (mm).
    drive : ``ramp`` (current ramp) or ``servo`` (position servo with current limit).
    noise_a : current noise SD, A (default: pipeline; 0: off).
    seed : random seed.
    finger : finger id (default: the pipeline's finger name).
    effects : ``contact_friction``, ``friction_current_a``, ``coloured_noise_a``,
        ``coloured_noise_time_s``, ``counts_per_rev``, ``opening``.
    Other arguments as :func:`simulate_hand`.
    """
    c = Closing(finger or cfg.finger.name, link, fraction, ta_contact_nmm, radius_mm, drive)
    return simulate_hand(
        cfg,
        [c],
        noise_a=noise_a,
        seed=seed,
        lag_s=lag_s,
        sample_rate_hz=sample_rate_hz,
        jitter_s=jitter_s,
        time_origin=time_origin,
        quantised=quantised,
        **effects,
    )[0]


# --------------------------------------------------------------------------------------
# The default mix and the output folder
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class LogPlan:
    """One log to write: its id, format, closings (one per finger) and generator seed."""

    log_id: str
    fmt: str
    closings: tuple[Closing, ...]
    seed: int
    time_origin: str = "power_on"
    #: Override ``[simulate]`` for this log (None: the pipeline's).
    sample_rate_hz: float | None = None
    jitter_s: float | None = None
    #: This log's motor friction current while closing, A (None: the actuator's).
    friction_current_a: float | None = None
    #: The grasps after the first (``closings``), each one closing per finger: the log
    #: then holds every grasp in turn, each opening back to rest (:func:`simulate_grasps`).
    later_grasps: tuple[tuple[Closing, ...], ...] = ()


def _finger_names(cfg: PipelineConfig, k: int) -> list[str]:
    names = [cfg.finger.name] + [f for f in FINGER_NAMES if f != cfg.finger.name]
    names += [f"finger{j}" for j in range(len(names) + 1, k + 1)]
    return names[:k]


def _draw_closing(
    cfg: PipelineConfig,
    model: FingerModel,
    rng: np.random.Generator,
    kind: Any,
    finger: str,
    drive: str,
) -> Closing:
    """A feasible closing of the requested kind (``None``: no contact; a link; ``7A``/``7B``).

    Resamples torque, radius and fraction until the contact is the first one and stays on
    its link for 2·``kc_window_nmm`` after contact (so the label describes the slope an
    estimator measures).
    """
    if kind is None:
        return Closing(finger, None, drive=drive)
    n = model.n_joints
    last = int(model.links_of("DIP").max()) if model.links_of("DIP").size else n
    if isinstance(kind, str):
        link, lo, hi = last, *((0.35, 0.45) if kind.endswith("A") else (0.75, 0.85))
    else:
        link, lo, hi = int(kind), 0.3, 0.8
    sim = cfg.simulate
    sensor = SensorModel.from_config(cfg)
    ta_end = sim.final_ta_nmm if drive == "ramp" else max(sensor.ta_limit_nmm, sim.final_ta_nmm)
    window = 2.0 * cfg.estimate.kc_window_nmm
    last_err = ""
    for _ in range(60):
        ta_c = float(np.round(rng.uniform(14.0, 21.0), 3))
        radius = float(np.round(rng.uniform(3.0, 25.0), 2))
        frac = float(np.round(rng.uniform(lo, hi), 3))
        try:
            obj = place_object(
                model, link=link, fraction=frac, ta_contact_nmm=ta_c, radius_mm=radius
            )
            _, path = closing_curve(
                model,
                obj,
                link=link,
                ta_contact_nmm=ta_c,
                ta_end_nmm=min(ta_end, ta_c + window) + 0.05,
            )
        except ModelError as exc:
            last_err = str(exc)
            continue
        if _first_event(path) < ta_c + window:
            last_err = "contact leaves its link too soon"
            continue
        return Closing(finger, link, frac, ta_c, radius, drive)
    raise ModelError(f"no feasible contact on link {link} found ({last_err})")


def _draw_friction(i_f: float, spread: float, seed: int, idx: int) -> float | None:
    """A log's friction current, uniform in i_f·[1 − x, 1 + x] (None without spread)."""
    if spread <= 0:
        return None
    rng = np.random.default_rng(np.random.SeedSequence([seed, idx, 0xF1C7]))
    return float(np.round(i_f * rng.uniform(1.0 - spread, 1.0 + spread), 9))


def plan_simulation(
    cfg: PipelineConfig,
    *,
    n: int,
    seed: int,
    fmt: str,
    fingers: int = 1,
    first_index: int = 1,
    prefix: str | None = None,
    grasps: int = 1,
) -> list[LogPlan]:
    """The default mix of ``n`` logs (deterministic for a seed).

    All links, DIP contacts near A (≈0.4) and B (≈0.8), about 15 % closings without contact,
    contact torques 14–21 N·mm, radii 3–25 mm, both drives alternating; ``fmt`` ``mixed``
    cycles CSV, MCAP-ROS 2 and MCAP-JSON. ``grasps`` > 1 puts that many closings of each
    finger into every log, drawn from the same mix (one grasp gives the same plans as ever).
    """
    if fmt not in (*FORMATS, "mixed"):
        raise UsageError(f"unknown format {fmt!r}; expected csv, mcap, json or mixed")
    if n < 1 or fingers < 1 or grasps < 1:
        raise UsageError("--n, --fingers and --grasps must be at least 1")
    model = FingerModel.from_config(cfg.finger)
    rng = np.random.default_rng(np.random.SeedSequence([seed, 0x51C0]))
    last = int(model.links_of("DIP").max()) if model.links_of("DIP").size else model.n_joints
    cycle: list[Any] = [f"{last}A", f"{last}B"] + [
        j for j in range(1, model.n_joints + 1) if j != last
    ]
    total = n * fingers * grasps
    n_none = round(0.15 * total)
    kinds: list[Any] = [None] * n_none + [cycle[k % len(cycle)] for k in range(total - n_none)]
    order = rng.permutation(total)
    kinds = [kinds[k] for k in order]
    names = _finger_names(cfg, fingers)
    fmts = ["csv", "mcap", "json"] if fmt == "mixed" else [fmt]
    pre = prefix or ("closing" if fingers == 1 else "hand")
    plans = []
    i_f, spread = cfg.actuator.friction_current_a, cfg.simulate.friction_spread
    for k in range(n):
        each = [
            tuple(
                _draw_closing(
                    cfg, model, rng, kinds[(g * n + k) * fingers + f], names[f],
                    DRIVES[(k + g) % 2],
                )
                for f in range(fingers)
            )
            for g in range(grasps)
        ]  # fmt: skip
        closings = each[0]
        idx = first_index + k
        plans.append(
            LogPlan(
                log_id=f"{pre}_{idx:03d}",
                fmt=fmts[k % len(fmts)],
                closings=closings,
                seed=int(np.random.SeedSequence([seed, idx]).generate_state(1)[0]),
                time_origin="epoch" if k % 3 == 2 else "power_on",
                friction_current_a=_draw_friction(i_f, spread, seed, idx),
                later_grasps=tuple(each[1:]),
            )
        )
    return plans


def _truth_row(log_id: str, fmt: str, t: ClosingTruth) -> dict[str, Any]:
    return {
        "log_id": log_id,
        "finger": t.finger,
        "format": {"csv": "csv", "mcap": "mcap-ros2", "json": "mcap-json"}[fmt],
        "drive": t.drive,
        "contact": t.contact,
        "link": t.link,
        "phalanx": t.phalanx,
        "position_fraction": t.position_fraction,
        "dip_position": t.dip_position,
        "t_contact_s": t.t_contact_s,
        "ta_contact_nmm": t.ta_contact_nmm,
        "ta_contact_static_nmm": t.ta_contact_static_nmm,
        "theta_a_contact_rad": t.theta_a_contact_rad,
        "kc_model_nmm_per_rad": t.kc_model_nmm_per_rad,
        "radius_mm": t.radius_mm,
        "object_x_mm": t.object_center_mm[0],
        "object_y_mm": t.object_center_mm[1],
        "ta_final_nmm": t.ta_final_nmm,
        "stalled": t.stalled,
        "ta_first_event_nmm": t.ta_first_event_nmm,
        "final_link": t.final_link,
        "final_fraction": t.final_fraction,
        "max_contacts": t.max_contacts,
        "noise_a": t.noise_a,
        "lag_s": t.lag_s,
        "sample_rate_hz": t.sample_rate_hz,
        "t0_s": t.t0_s,
        "phi0_rad": t.phi0_rad,
        "contact_mode": t.contact_mode,
        "contact_friction": t.contact_friction,
        "kc_frictionless_nmm_per_rad": t.kc_frictionless_nmm_per_rad,
        "friction_current_a": t.friction_current_a,
        "coloured_noise_a": t.coloured_noise_a,
        "coloured_noise_time_s": t.coloured_noise_time_s,
        "counts_per_rev": t.counts_per_rev,
        "opening": t.opening,
    }


def _write_log(
    path: Path, plan: LogPlan, logs: Sequence[SimulatedLog], cfg: PipelineConfig
) -> None:
    t = logs[0].t_s
    names = [lg.finger for lg in logs]
    cur = np.stack([lg.current_a for lg in logs])
    pos = np.stack([lg.position_rad for lg in logs])
    meta = {
        "generator": "softcontact simulate",
        "pipeline": cfg.name,
        "log_id": plan.log_id,
        "fingers": " ".join(names),
        "drive": plan.closings[0].drive,
        "sample_rate_hz": f"{logs[0].truth.sample_rate_hz:g}",
    }
    if plan.fmt == "csv":
        write_csv(path, t, names, cur, pos, comments=meta)
        return
    t0 = logs[0].truth.t0_s
    # the recorder's clock: epoch seconds, whatever the controller's stamp origin
    log_time = t if t0 > 1e9 else _EPOCH_BASE_S + (plan.seed % 10**7) + (t - t0)
    if plan.fmt == "mcap":
        write_mcap_ros2(path, t, names, cur, pos, log_time_s=log_time, metadata=meta)
    else:
        write_mcap_json(path, t, names, cur, pos, log_time_s=log_time, metadata=meta)


def _write_calibration(cfg: PipelineConfig, stage: Path, noise_a: float | None, seed: int) -> int:
    """``calibration/free_NNN.csv``: free closings with their opening, drives alternating,
    and ``calibration/truth.csv``; returns how many."""
    n = cfg.simulate.calibration_logs
    if n <= 0:
        return 0
    (stage / "calibration").mkdir()
    rows = []
    i_f, spread = cfg.actuator.friction_current_a, cfg.simulate.friction_spread
    for k in range(n):
        plan = LogPlan(
            log_id=f"free_{k:03d}",
            fmt="csv",
            closings=(Closing(cfg.finger.name, None, drive=DRIVES[k % 2]),),
            seed=int(np.random.SeedSequence([seed, k, 0xCA1]).generate_state(1)[0]),
            friction_current_a=_draw_friction(i_f, spread, seed, 100_000 + k),
        )
        logs = simulate_hand(
            cfg,
            plan.closings,
            noise_a=noise_a,
            seed=plan.seed,
            friction_current_a=plan.friction_current_a,
            opening=True,
        )
        _write_log(stage / "calibration" / f"{plan.log_id}.csv", plan, logs, cfg)
        rows.append(_truth_row(plan.log_id, "csv", logs[0].truth))
    write_truth(stage / "calibration" / "truth.csv", rows)
    return n


def _simulate_plan(
    cfg: PipelineConfig, stage: Path, plan: LogPlan, noise_a: float | None
) -> tuple[tuple[ClosingTruth, ...], ...]:
    """Simulate one plan, write its log into ``stage/logs``; the truths, per grasp."""
    if plan.later_grasps:
        logs, truths = simulate_grasps(
            cfg,
            (plan.closings, *plan.later_grasps),
            noise_a=noise_a,
            seed=plan.seed,
            time_origin=plan.time_origin,
            sample_rate_hz=plan.sample_rate_hz,
            friction_current_a=plan.friction_current_a,
        )
    else:
        logs = simulate_hand(
            cfg,
            plan.closings,
            noise_a=noise_a,
            seed=plan.seed,
            time_origin=plan.time_origin,
            sample_rate_hz=plan.sample_rate_hz,
            jitter_s=plan.jitter_s,
            friction_current_a=plan.friction_current_a,
        )
        truths = (tuple(lg.truth for lg in logs),)
    _write_log(stage / "logs" / f"{plan.log_id}{FORMATS[plan.fmt]}", plan, logs, cfg)
    return truths


def write_simulation(
    cfg: PipelineConfig,
    out: Path,
    plans: Sequence[LogPlan],
    *,
    noise_a: float | None = None,
    progress: Progress = NULL,
    seed: int = 0,
) -> dict[str, Any]:
    """Simulate ``plans`` and write ``out/logs/*``, ``out/labels.csv``, ``out/truth.csv``.

    ``cfg`` is the true pipeline (see :func:`run_simulate`), written to
    ``out/true_pipeline.toml``; ``simulate.calibration_logs`` free closings with their
    opening go to ``out/calibration/`` (with their ``truth.csv``; ``seed`` seeds them).
    ``out`` must be new, empty, or a previous simulate output (only what simulate writes);
    it is replaced whole, atomically.
    """
    out = Path(out)
    if out.exists():
        if not out.is_dir():
            raise OutputError(f"{out}: exists and is not a folder")
        clean_stale(out.parent)
        foreign = sorted(p.name for p in out.iterdir() if p.name not in _OWNED)
        if foreign:
            raise OutputError(
                f"{out}: holds files simulate did not write ({foreign[0]}); "
                "choose a new or empty folder"
            )
    ids = [p.log_id for p in plans]
    if len(set(ids)) != len(ids):
        raise UsageError("log ids repeat")
    labels, truth = [], []
    counts = {"csv": 0, "mcap": 0, "json": 0}
    n_contact = 0
    with staged(out) as stage:
        (stage / "logs").mkdir()
        for plan in progress.track(plans, total=len(plans), description="simulate"):
            truths = _simulate_plan(cfg, stage, plan, noise_a)
            counts[plan.fmt] += 1
            for j, grasp in enumerate(truths):
                for t in grasp:
                    n_contact += int(t.contact)
                    label = {
                        "log_id": plan.log_id,
                        "finger": t.finger,
                        "contact": t.contact,
                        "link": t.link,
                        "phalanx": t.phalanx,
                        "position_fraction": t.position_fraction,
                        "dip_position": t.dip_position,
                    }
                    row = _truth_row(plan.log_id, plan.fmt, t)
                    if plan.later_grasps:
                        label["closing"] = row["closing"] = j
                    labels.append(label)
                    truth.append(row)
        write_labels(stage / "labels.csv", labels)
        write_truth(stage / "truth.csv", truth)
        n_cal = _write_calibration(cfg, stage, noise_a, seed=seed)
        (stage / "true_pipeline.toml").write_text(
            pipeline_toml(
                true_pipeline(cfg),
                "The true finger, actuator and lag of this simulate run (softcontact simulate).",
            ),
            encoding="utf-8",
        )
    size = sum(p.stat().st_size for p in (out / "logs").iterdir())
    return {
        "out": str(out),
        "logs": len(plans),
        "closings": len(labels),
        "contacts": n_contact,
        "formats": {"csv": counts["csv"], "mcap-ros2": counts["mcap"], "mcap-json": counts["json"]},
        "bytes": size,
        "calibration_logs": n_cal,
        "true_pipeline": str(out / "true_pipeline.toml"),
    }


_EFFECTS = {
    "lag_s": "--lag-ms",
    "contact_friction": "--mu",
    "friction_spread": "--friction-spread",
    "finger_spread": "--finger-spread",
    "coloured_noise_a": "--coloured-noise-ma",
    "coloured_noise_time_s": "--coloured-noise-ms",
    "counts_per_rev": "--counts-per-rev",
    "calibration_logs": "--calibration-logs",
}


def simulate_settings(cfg: PipelineConfig, **changes: Any) -> PipelineConfig:
    """``cfg`` with ``[simulate]`` keys replaced (None: kept), each checked (UsageError
    naming the CLI option)."""
    ch = {k: v for k, v in changes.items() if v is not None}
    for k, v in ch.items():
        opt = _EFFECTS.get(k, k)
        if not isinstance(v, int | float) or not np.isfinite(v) or v < 0:
            raise UsageError(f"{opt} must be a finite number >= 0, got {v}")
        if k in ("friction_spread", "finger_spread") and v >= 1:
            raise UsageError(f"{opt} must be below 1, got {v}")
        if k == "coloured_noise_time_s" and v <= 0:
            raise UsageError(f"{opt} must be > 0, got {v}")
    return cfg.replace(simulate=dataclasses.replace(cfg.simulate, **ch)) if ch else cfg


def run_simulate(
    cfg: PipelineConfig,
    out: Path,
    *,
    n: int,
    seed: int,
    fmt: str,
    noise_ma: float | None,
    fingers: int,
    grasps: int = 1,
    **effects: Any,
) -> CommandResult:
    """``softcontact simulate``: ``n`` logs of the default mix into ``out`` (see
    :func:`plan_simulation`), each with ``grasps`` closings per finger; ``noise_ma``
    overrides the pipeline's current noise (mA).

    ``effects`` override ``[simulate]`` keys (:func:`simulate_settings`): ``lag_s``,
    ``contact_friction``, ``friction_spread``, ``finger_spread``, ``coloured_noise_a``,
    ``coloured_noise_time_s``, ``counts_per_rev``, ``calibration_logs``. With a finger
    spread, one finger is drawn for the run (seeded) and every log and label uses it.
    """
    if noise_ma is not None and noise_ma < 0:
        raise UsageError(f"--noise-ma must be >= 0, got {noise_ma}")
    noise_a = None if noise_ma is None else noise_ma / 1000.0
    cfg = simulate_settings(cfg, **effects)
    if cfg.simulate.finger_spread > 0:
        rng = np.random.default_rng(np.random.SeedSequence([seed, 0xF1A6]))
        cfg = draw_finger(cfg, cfg.simulate.finger_spread, rng)
    if grasps > 1 and (cfg.simulate.lag_s > 0 or cfg.simulate.contact_friction > 0):
        raise UsageError("--grasps simulates the quasi-static finger; drop --lag-ms and --mu")
    plans = plan_simulation(cfg, n=n, seed=seed, fmt=fmt, fingers=fingers, grasps=grasps)
    summary = write_simulation(cfg, Path(out), plans, noise_a=noise_a, seed=seed)
    summary.update({"seed": seed, "fingers": fingers, "grasps": grasps, "pipeline": cfg.name})
    f = summary["formats"]
    text = (
        f"simulated {summary['logs']} logs ({summary['closings']} closings, "
        f"{summary['contacts']} with contact) into {out}/logs: {f['csv']} CSV, "
        f"{f['mcap-ros2']} MCAP-ROS 2, {f['mcap-json']} MCAP-JSON; labels in {out}/labels.csv"
    )
    if summary["calibration_logs"]:
        text += f"; {summary['calibration_logs']} free closings in {out}/calibration"
    return CommandResult(exit_code=0, summary=summary, text=text)

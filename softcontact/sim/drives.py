"""How a servo controller drives the finger: a current ramp or a position servo.

Both drives turn a quasi-static closing curve θ_a(T_a) (:class:`~softcontact.sim.contact.
QuasiStaticCurve`) into a time series T_a(t), θ_a(t) as a controller would run it:

- **current ramp** (torque-controlled closing): T_a rises at a constant rate from 0 to a
  final torque, after a rest lead-in, and is then held.
- **position servo**: θ_a rises at a constant speed toward a target (the free-curve angle
  of the final torque) while the torque follows the finger's stiffness, T_a = T_qs(θ_a);
  when the motor current reaches the servo's current limit (torque ``ta_limit_nmm``) the
  position stalls and the current stays at the limit (the gearhead's static friction holds
  the difference), until the end of the hold.

:func:`current_ramp` and :func:`position_servo` are the quasi-static finger. A damped or
frictional finger is simulated in time by :mod:`~softcontact.sim.dynamics` and sampled by
:func:`dynamic_series`, where contact begins when the lagged finger touches.

Besides T_a and θ_a each series carries dθ_a/dt and the sign of the friction the motor
works against (smooth, ``tanh(v / v_s)``, so that it vanishes at rest; +1 while the servo is
stalled against its current limit). Pure numpy/scipy; no I/O.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from softcontact.errors import ModelError
from softcontact.sim.contact import QuasiStaticCurve
from softcontact.sim.dynamics import DynamicPath

__all__ = [
    "DRIVES",
    "DriveSeries",
    "current_ramp",
    "dynamic_series",
    "motion_duration",
    "position_servo",
]

FloatArray = NDArray[np.float64]
DRIVES = ("ramp", "servo")
Drive = Literal["ramp", "servo"]


@dataclass(frozen=True)
class DriveSeries:
    """What the drive did, sampled at the requested times.

    Attributes
    ----------
    t_s : (k,) time since the start of the rest lead-in, s.
    ta_nmm : (k,) actuation torque T_a, N·mm.
    theta_a_rad : (k,) actuator angle θ_a from the open rest, rad.
    velocity_rad_s : (k,) dθ_a/dt, rad/s.
    friction_sign : (k,) sign (−1..1) of the motor's motion the friction opposes.
    drive : ``ramp`` or ``servo``.
    t_motion_start_s, t_motion_end_s : when the drive starts and stops moving, s.
    t_contact_s : when θ_a reaches the contact angle (NaN without contact), s.
    ta_contact_nmm : applied T_a at that instant (NaN without contact), N·mm.
    theta_a_contact_rad : θ_a at that instant (NaN without contact), rad.
    ta_final_nmm : T_a at the end of the motion, N·mm.
    stalled : True if the servo stopped at its current limit.
    """

    t_s: FloatArray
    ta_nmm: FloatArray
    theta_a_rad: FloatArray
    velocity_rad_s: FloatArray
    friction_sign: FloatArray
    drive: str
    t_motion_start_s: float
    t_motion_end_s: float
    t_contact_s: float
    ta_contact_nmm: float
    theta_a_contact_rad: float
    ta_final_nmm: float
    stalled: bool = False


def motion_duration(
    curve: QuasiStaticCurve,
    drive: Drive,
    *,
    rate_nmm_per_s: float,
    final_ta_nmm: float,
    speed_rad_s: float,
    ta_limit_nmm: float,
    theta_target_rad: float,
) -> float:
    """Seconds from the start of the motion to its stop (without rest, hold or lag)."""
    if drive == "ramp":
        return final_ta_nmm / rate_nmm_per_s
    if drive == "servo":
        theta_stop = min(theta_target_rad, float(curve.theta_a_at(ta_limit_nmm)))
        return theta_stop / speed_rad_s
    raise ModelError(f"unknown drive {drive!r}; expected one of {', '.join(DRIVES)}")


def _internal_grid(t_end: float) -> FloatArray:
    dt = 1e-3
    return np.arange(0.0, t_end + 2 * dt, dt)


def _contact_instant(
    curve: QuasiStaticCurve, tg: FloatArray, theta: FloatArray, ta: FloatArray
) -> tuple[float, float, float]:
    if not np.isfinite(curve.ta_contact_nmm):
        return float("nan"), float("nan"), float("nan")
    th_c = float(curve.theta_a_at(curve.ta_contact_nmm))
    k = int(np.searchsorted(np.maximum.accumulate(theta), th_c))
    if k >= theta.size:
        return float("nan"), float("nan"), float("nan")
    if k == 0:
        return float(tg[0]), float(ta[0]), float(theta[0])
    w = (th_c - theta[k - 1]) / (theta[k] - theta[k - 1]) if theta[k] > theta[k - 1] else 1.0
    t_c = tg[k - 1] + w * (tg[k] - tg[k - 1])
    return float(t_c), float(ta[k - 1] + w * (ta[k] - ta[k - 1])), th_c


def _sign(v: FloatArray, v_s: float) -> FloatArray:
    return np.tanh(v / v_s) if v_s > 0 else np.sign(v)


def current_ramp(
    curve: QuasiStaticCurve,
    t_s: ArrayLike,
    *,
    rate_nmm_per_s: float,
    final_ta_nmm: float,
    rest_s: float,
    sign_velocity_rad_s: float = 0.005,
) -> DriveSeries:
    """Torque-controlled closing: T_a = rate·(t − rest) up to ``final_ta_nmm``, then held.

    Parameters
    ----------
    curve : quasi-static θ_a(T_a), defined up to at least ``final_ta_nmm``.
    t_s : (k,) sample times since the start of the rest lead-in, s.
    rate_nmm_per_s, final_ta_nmm : ramp rate (N·mm/s) and final torque (N·mm).
    rest_s : rest lead-in before the ramp, s.
    sign_velocity_rad_s : |dθ_a/dt| scale of the smooth friction sign, rad/s.
    """
    t = np.asarray(t_s, dtype=float)
    if final_ta_nmm > curve.ta_nmm[-1] + 1e-9:
        raise ModelError(f"final torque {final_ta_nmm} beyond the closing curve")
    t_end_motion = rest_s + final_ta_nmm / rate_nmm_per_s
    tg = _internal_grid(max(float(t.max(initial=0.0)), t_end_motion) + 1e-3)
    ta_g = np.clip(rate_nmm_per_s * (tg - rest_s), 0.0, final_ta_nmm)
    t_c, ta_c, th_c = _contact_instant(curve, tg, curve.theta_a_at(ta_g), ta_g)
    ta = np.clip(rate_nmm_per_s * (t - rest_s), 0.0, final_ta_nmm)
    theta = curve.theta_a_at(ta)
    moving = (t > rest_s) & (t < t_end_motion)
    # exact slope of the piecewise-linear curve while ramping
    d = 1e-7
    slope = (curve.theta_a_at(ta + d) - curve.theta_a_at(np.maximum(ta - d, 0.0))) / (
        ta + d - np.maximum(ta - d, 0.0)
    )
    v = np.where(moving, slope * rate_nmm_per_s, 0.0)
    return DriveSeries(
        t_s=t,
        ta_nmm=ta,
        theta_a_rad=theta,
        velocity_rad_s=v,
        friction_sign=_sign(v, sign_velocity_rad_s),
        drive="ramp",
        t_motion_start_s=rest_s,
        t_motion_end_s=t_end_motion,
        t_contact_s=t_c,
        ta_contact_nmm=ta_c,
        theta_a_contact_rad=th_c,
        ta_final_nmm=final_ta_nmm,
    )


def position_servo(
    curve: QuasiStaticCurve,
    t_s: ArrayLike,
    *,
    speed_rad_s: float,
    ta_limit_nmm: float,
    theta_target_rad: float,
    rest_s: float,
    sign_velocity_rad_s: float = 0.005,
) -> DriveSeries:
    """Constant-speed position servo with a current limit.

    θ_a = speed·(t − rest) until the target ``theta_target_rad`` or until the torque the
    finger needs reaches ``ta_limit_nmm`` (the current limit less the friction current); then
    the position stalls.

    Parameters
    ----------
    curve : quasi-static θ_a(T_a), defined up to at least ``ta_limit_nmm``.
    t_s : (k,) sample times since the start of the rest lead-in, s.
    speed_rad_s : servo speed on θ_a, rad/s.
    ta_limit_nmm : actuation torque at the current limit while moving, N·mm.
    theta_target_rad : commanded final θ_a, rad.
    rest_s : rest lead-in, s.
    sign_velocity_rad_s : |dθ_a/dt| scale of the smooth friction sign, rad/s.
    """
    t = np.asarray(t_s, dtype=float)
    th_stall = float(curve.theta_a_at(ta_limit_nmm))
    if ta_limit_nmm > curve.ta_nmm[-1] + 1e-9 and theta_target_rad > curve.theta_a_rad[-1]:
        raise ModelError(f"current-limit torque {ta_limit_nmm} beyond the closing curve")
    stalled = th_stall < theta_target_rad
    th_stop = max(th_stall if stalled else theta_target_rad, 0.0)
    t_stop = rest_s + th_stop / speed_rad_s
    tr = t - rest_s
    moving = (tr > 0) & (t < t_stop)
    theta = np.clip(speed_rad_s * tr, 0.0, th_stop)
    v = np.where(moving, speed_rad_s, 0.0)
    ta = curve.ta_at(theta)
    if stalled:
        ta = np.where(t >= t_stop, ta_limit_nmm, ta)
    sign = _sign(v, sign_velocity_rad_s)
    if stalled:
        sign = np.where(t >= t_stop, 1.0, sign)
    # contact instant: θ_a(t) reaching θ_c, on a fine grid of the same law
    if np.isfinite(curve.ta_contact_nmm):
        th_c = float(curve.theta_a_at(curve.ta_contact_nmm))
        if th_c <= th_stop:
            t_c = rest_s + th_c / speed_rad_s
            ta_c = float(curve.ta_at(th_c))
        else:
            t_c = ta_c = th_c = float("nan")
    else:
        t_c = ta_c = th_c = float("nan")
    return DriveSeries(
        t_s=t,
        ta_nmm=ta,
        theta_a_rad=theta,
        velocity_rad_s=v,
        friction_sign=sign,
        drive="servo",
        t_motion_start_s=rest_s,
        t_motion_end_s=t_stop,
        t_contact_s=t_c,
        ta_contact_nmm=ta_c,
        theta_a_contact_rad=th_c,
        ta_final_nmm=float(ta_limit_nmm if stalled else curve.ta_at(theta_target_rad)),
        stalled=bool(stalled),
    )


def dynamic_series(
    path: DynamicPath,
    t_s: ArrayLike,
    *,
    drive: str,
    rest_s: float,
    t_motion_end_s: float,
    ta_final_nmm: float,
    sign_velocity_rad_s: float = 0.005,
) -> DriveSeries:
    """A :class:`DriveSeries` at the sample times from a damped/frictional closing
    (:func:`~softcontact.sim.dynamics.simulate_dynamics`), linear between its nodes."""
    t = np.asarray(t_s, dtype=float)
    ta = np.interp(t, path.t_s, path.ta_nmm)
    theta = np.interp(t, path.t_s, path.theta_a_rad)
    v = np.interp(t, path.t_s, np.gradient(path.theta_a_rad, path.t_s))
    sign = _sign(v, sign_velocity_rad_s)
    if path.stalled:
        on = (t >= path.t_stall_s) & (v > -sign_velocity_rad_s)
        sign = np.where(on, 1.0, sign)
    return DriveSeries(
        t_s=t,
        ta_nmm=ta,
        theta_a_rad=theta,
        velocity_rad_s=v,
        friction_sign=sign,
        drive=drive,
        t_motion_start_s=rest_s,
        t_motion_end_s=float(path.t_stall_s) if path.stalled else t_motion_end_s,
        t_contact_s=path.t_contact_s,
        ta_contact_nmm=path.ta_contact_nmm,
        theta_a_contact_rad=path.theta_a_contact_rad,
        ta_final_nmm=float(ta_final_nmm),
        stalled=path.stalled,
    )

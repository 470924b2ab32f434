"""Preshaping, the finger closing with no contact (paper Eqs. 2–4, 14, 15; docs/model.md §3).

Every joint is in spring equilibrium, θ_j = max(0, X_j·T_a/k_j − θ_j0): elastic joints stay
on their stop until their preload is overcome, flexures (θ_j0 = 0) bend from the start. The
actuator angle is θ_a = Σ_j X_j θ_j (tendon displacement l = r_1·θ_a, the linear form of
Eqs. 2–4 that keeps the virtual-work balance of Eq. 5 exact). θ_a(T_a) is piecewise linear
and increasing, so its inverse T_a(θ_a) is exact by interpolation between breakpoints.

All functions broadcast over ``ta_nmm`` (any shape); joint-indexed outputs add a trailing
axis of length n.
"""

from __future__ import annotations

import functools

import numpy as np
from numpy.typing import ArrayLike, NDArray

from softcontact.model.finger import FingerModel

__all__ = [
    "actuator_angle",
    "breakaway_torques",
    "free_joints",
    "joint_angles",
    "secant_stiffness",
    "tangent_compliance",
    "tangent_stiffness",
    "tendon_displacement",
    "torque_from_actuator_angle",
]

FloatArray = NDArray[np.float64]


def breakaway_torques(model: FingerModel) -> FloatArray:
    """(n,) actuation torque T_a (N·mm) at which each joint leaves its stop: k_j θ_j0 / X_j.

    Zero for flexures (no preload: they bend from the first newton).
    """
    return model.stiffness_nmm_per_rad * model.preload_rad / model.transmission


def free_joints(model: FingerModel, ta_nmm: ArrayLike) -> NDArray[np.bool_]:
    """(..., n) True where joint j turns at T_a (off its stop). Exactly at the breakaway
    torque a joint is still on its stop (docs/model.md: C_j = 0 while held by its preload)."""
    ta = np.asarray(ta_nmm, dtype=float)[..., None]
    return ta * model.transmission > model.stiffness_nmm_per_rad * model.preload_rad


def joint_angles(model: FingerModel, ta_nmm: ArrayLike) -> FloatArray:
    """(..., n) joint angles θ_j (rad) in preshaping equilibrium at actuation torque T_a."""
    ta = np.asarray(ta_nmm, dtype=float)[..., None]
    return np.maximum(
        0.0, model.transmission * ta / model.stiffness_nmm_per_rad - model.preload_rad
    )


def actuator_angle(model: FingerModel, ta_nmm: ArrayLike) -> FloatArray:
    """Actuator angle θ_a = Σ X_j θ_j (rad) on the free-closing curve."""
    return joint_angles(model, ta_nmm) @ model.transmission


def tendon_displacement(model: FingerModel, ta_nmm: ArrayLike) -> FloatArray:
    """Tendon displacement l = Σ r_j θ_j = r_1·θ_a (mm), Eq. 4 in linear form."""
    return joint_angles(model, ta_nmm) @ model.moment_arm_mm


def secant_stiffness(model: FingerModel, ta_nmm: ArrayLike) -> FloatArray:
    """System stiffness K_a = T_a / θ_a (Eq. 15), N·mm/rad. Defined for T_a > 0."""
    ta = np.asarray(ta_nmm, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        return ta / actuator_angle(model, ta)


def tangent_compliance(model: FingerModel, ta_nmm: ArrayLike) -> FloatArray:
    """dθ_a/dT_a = Σ_free X_j² / k_j (rad per N·mm), from the right (joints just released
    count as free above their breakaway torque)."""
    x2c = model.transmission**2 * model.compliance
    return np.where(free_joints(model, ta_nmm), x2c, 0.0).sum(axis=-1)


def tangent_stiffness(model: FingerModel, ta_nmm: ArrayLike) -> FloatArray:
    """dT_a/dθ_a on the free curve (N·mm/rad); 1/Σ_all X_j²/k_j once every joint turns."""
    with np.errstate(divide="ignore"):
        return 1.0 / tangent_compliance(model, ta_nmm)


def _breakpoints(model: FingerModel) -> tuple[FloatArray, FloatArray]:
    tb = np.unique(np.concatenate([[0.0], breakaway_torques(model)]))
    return tb, actuator_angle(model, tb)


@functools.lru_cache(maxsize=32)
def _inverse_breakpoints(model: FingerModel) -> tuple[FloatArray, FloatArray, float]:
    """The breakpoints of :func:`_breakpoints` and the final tangent stiffness: what
    :func:`torque_from_actuator_angle` needs of the model, the same for every angle of a
    finger (read-only; a model is immutable and hashed by identity)."""
    tb, ab = _breakpoints(model)
    tb.setflags(write=False)
    ab.setflags(write=False)
    return tb, ab, float(tangent_stiffness(model, tb[-1] + 1.0))


def torque_from_actuator_angle(model: FingerModel, theta_a_rad: ArrayLike) -> FloatArray:
    """Inverse of :func:`actuator_angle`: T_a (N·mm) on the free curve for θ_a (rad).

    Exact (the curve is piecewise linear). θ_a ≤ 0 gives T_a = 0 if no joint bends at zero
    torque; beyond the last breakpoint the final tangent stiffness extends the curve.
    A finger whose every joint is preloaded has a vertical segment at θ_a = 0; the inverse
    returns the lowest torque there.
    """
    th = np.asarray(theta_a_rad, dtype=float)
    tb, ab, k_end = _inverse_breakpoints(model)
    # Extend beyond the last breakpoint with the final tangent stiffness.
    t_hi = tb[-1] + k_end * (max(float(np.max(th, initial=0.0)), float(ab[-1])) + 1.0 - ab[-1])
    tb = np.append(tb, t_hi)
    ab = np.append(ab, actuator_angle(model, t_hi))
    # np.interp needs strictly increasing x. Flats (nothing moves) only occur at the start,
    # θ_a = 0, where every torque up to the first breakaway holds the finger open. Keep the
    # last torque of each run of equal angles so that the segment after a flat starts at
    # the right breakaway torque, and answer the lowest torque (the first breakpoint) on
    # the flat itself.
    keep = np.concatenate([np.diff(ab) > 0, [True]])
    a = np.maximum(th, 0.0)
    t = np.interp(a, ab[keep], tb[keep])
    return np.where(a <= ab[0], tb[0], t)

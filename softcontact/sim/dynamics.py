"""A damped (Kelvin–Voigt) finger with Coulomb friction at the contact, in time.

Every joint has a damper of coefficient d_j = τ·k_j in parallel with its spring, so

    τ·K·θ̇ = X·T_a − K(θ + θ_0) − Σ_m (normal and friction forces of contact m) − μ_stop,

with the stops θ_j ≥ 0 of the elastic joints and no penetration of the object (gap_m ≥ 0).
τ = 0 is the quasi-static finger of :mod:`~softcontact.sim.contact`.

**Free phase.** Without contact the joints decouple: joint j lags its quasi-static target
q_j(t) = X_j·T_a(t)/k_j − θ_j0 through τ·θ̇_j = q_j − θ_j, held at 0 by its stop while
q_j ≤ 0. With T_a(t) piecewise linear the exact solution is stepped node to node
(:func:`lag_response`). The ramp gives T_a(t) directly; for the position servo, Xᵀθ = θ_a
with θ_a(t) the command gives exactly T_a = T_qs(θ_a + τ·θ̇_a) (T_qs the free static curve),
so the servo's free closing is the same per-joint lag. First contact is where the gap of
the lagged finger's palmar surface to the circle reaches 0 (found by root finding inside
the step).

**Contact phase.** Implicit Euler as an incremental potential: each step of Δt minimises

    U(θ) − T_a·Xᵀθ + (τ/2Δt)(θ − θ_prev)ᵀK(θ − θ_prev)

under the same constraints, solved by Newton on its KKT system with an active set
(contacts, stops). The servo prescribes Xᵀθ = θ_a(t) (T_a is its multiplier) until T_a
reaches the current-limit torque; from then T_a stays there.

**Friction** (coefficient μ): a sticking contact rolls without slip on the circle: the
palmar edge is flat, so the material point under the contact has zero velocity exactly when
the tangent point s along the link and the link angle α_m keep s − R·α_m constant (the arc
rolled on the circle equals the arc rolled on the link; for R = 0 the point does not move
at all). That holonomic constraint h_m = s_m − s_ref − R(α_m − α_ref) = 0 has multiplier
λ_m, the tangential force on the finger being −λ_m along the link. It sticks while
|λ_m| ≤ μ·f_m; otherwise it slips with λ_m = ±μ·f_m against the slip, and sticks again
when the slip would reverse. Contacts at a link's corner (the tangent point at an end of
the segment) are frictionless.

Pure numpy (scipy's brentq for the contact instant); no I/O.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import brentq

from softcontact.errors import ModelError
from softcontact.model.finger import FingerModel
from softcontact.model.kinetostatics import absolute_angles, joint_positions
from softcontact.model.preshaping import torque_from_actuator_angle
from softcontact.sim.contact import CircleObject, palmar_gaps

__all__ = [
    "DynamicPath",
    "contact_geometry",
    "lag_response",
    "lag_step",
    "simulate_dynamics",
]

FloatArray = NDArray[np.float64]
_FD_EPS = 1e-6
_TOL_RES = 1e-10
_TOL = 1e-9
_CORNER = 1e-9  # mm: a tangent point this close to a link end is a corner contact


# --------------------------------------------------------------------------------------
# Free phase: the exact per-joint lag
# --------------------------------------------------------------------------------------


def lag_step(
    theta: FloatArray, q0: FloatArray, q1: FloatArray, h: float, tau: float, elastic: NDArray
) -> FloatArray:
    """Exact step of τ·θ̇ = q − θ over h (s) with q linear from q0 to q1; stops θ ≥ 0.

    Elastic joints on their stop (θ = 0, q0 ≤ 0) start moving when q crosses 0 inside the
    step; a joint reaching 0 while q < 0 stays there. τ = 0 gives θ = q (clipped).
    """
    if tau <= 0 or h <= 0:
        out = q1.copy() if tau <= 0 else theta.copy()
        return np.where(elastic, np.maximum(out, 0.0), out)
    a = np.exp(-h / tau)
    s = (q1 - q0) / h
    out = q1 - s * tau + (theta - q0 + s * tau) * a
    # joints still held on the stop at the step's start: release at the crossing of q = 0
    held = elastic & (theta <= 0.0) & (q0 <= 0.0)
    cross = held & (q1 > 0.0)
    if np.any(cross):
        w = np.where(cross, q0 / np.where(cross, q0 - q1, 1.0), 0.0)  # fraction before release
        hr = (1.0 - w) * h
        ar = np.exp(-hr / tau)
        rel = q1 - s * tau + (0.0 + s * tau) * ar
        out = np.where(cross, rel, out)
    out = np.where(held & ~cross, 0.0, out)
    return np.where(elastic, np.maximum(out, 0.0), out)


def lag_response(
    model: FingerModel, t_s: FloatArray, ta_nmm: FloatArray, tau_s: float, theta_start: FloatArray
) -> FloatArray:
    """(k, n) joint angles of the free finger under T_a(t), piecewise linear between ``t_s``.

    Parameters
    ----------
    t_s : (k,) nodes, s, non-decreasing. ta_nmm : (k,) T_a at the nodes, N·mm.
    tau_s : lag time constant τ, s. theta_start : (n,) θ at ``t_s[0]``, rad.
    """
    q = ta_nmm[:, None] * (model.transmission / model.stiffness_nmm_per_rad) - model.preload_rad
    if tau_s <= 0:
        return np.where(model.elastic, np.maximum(q, 0.0), q)
    out = np.empty_like(q)
    out[0] = theta_start
    th = np.asarray(theta_start, dtype=float)
    dt = np.diff(t_s)
    for k in range(1, t_s.size):
        th = lag_step(th, q[k - 1], q[k], float(dt[k - 1]), tau_s, model.elastic)
        out[k] = th
    return out


# --------------------------------------------------------------------------------------
# Geometry with the tangential (rolling) constraint
# --------------------------------------------------------------------------------------


def contact_geometry(
    model: FingerModel, theta_rad: FloatArray, obj: CircleObject
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Gaps, their gradients, tangent points s (mm) and ∂s/∂θ (mm/rad; 0 at a corner).

    Shapes as :func:`~softcontact.sim.contact.palmar_gaps`: (..., n), (..., n, n), (..., n),
    (..., n, n). ∂s_m/∂θ_k = −u_m·ṙ_k + (O − q_m)·ν_m for k ≤ m, ṙ_k the velocity of the
    material point under the contact for a unit flexion of joint k.
    """
    gap, grad, s = palmar_gaps(model, theta_rad, obj)
    th = np.asarray(theta_rad, dtype=float)
    n = model.n_joints
    alpha = absolute_angles(th)
    u = np.stack([np.sin(alpha), np.cos(alpha)], axis=-1)
    nv = np.stack([np.cos(alpha), -np.sin(alpha)], axis=-1)
    P = joint_positions(model, th)
    q = P[..., :n, :] + model.half_thickness_mm * nv + s[..., None] * u
    O = np.asarray(obj.center_mm, dtype=float)
    r = q[..., :, None, :] - P[..., None, :n, :]
    u_dot_r = u[..., :, None, 0] * r[..., 1] - u[..., :, None, 1] * r[..., 0]
    normal = ((O - q) * nv).sum(-1)
    gs = -u_dot_r + normal[..., :, None]
    lower = np.arange(n)[None, :] <= np.arange(n)[:, None]
    inside = (s > _CORNER) & (s < model.link_length_mm - _CORNER)
    gs = np.where(lower & inside[..., :, None], gs, 0.0)
    return gap, grad, s, gs


# --------------------------------------------------------------------------------------
# One implicit step
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Step:
    """The state after a step (or at a node)."""

    theta: FloatArray
    force: FloatArray  # (n,) normal force per link
    lam: FloatArray  # (n,) tangential multiplier per link (sticking or slipping)
    ta: float
    active: frozenset[int]
    stick: frozenset[int]  # active links that stick
    slip: tuple[tuple[int, float], ...]  # (link, sign σ) of slipping links: λ = σ·μ·f
    stops: frozenset[int]
    ref: tuple[tuple[int, float], ...]  # (link, s_ref − R·α_ref) of sticking links


class _Spec(NamedTuple):
    """One step's active set and inputs."""

    free: list[int]
    act: list[int]
    stick: list[int]
    slip: tuple[tuple[int, float], ...]
    servo: bool
    c: float  # τ/Δt
    th_prev: FloatArray
    ta: float
    tha_cmd: float | None
    refs: dict[int, float]


class _StepSolver:
    """Newton on the KKT system of one implicit-Euler step for a fixed active set."""

    def __init__(self, model: FingerModel, obj: CircleObject | None, tau: float, mu: float):
        self.m, self.obj, self.tau, self.mu = model, obj, tau, mu
        self.K = model.stiffness_nmm_per_rad
        self.X = model.transmission
        self.th0 = model.preload_rad

    def geometry(self, theta: FloatArray):
        if self.obj is None:
            n = self.m.n_joints
            shape = theta.shape[:-1]
            z = np.zeros((*shape, n, n))
            return np.full((*shape, n), np.inf), z, np.zeros((*shape, n)), z
        return contact_geometry(self.m, theta, self.obj)

    def _h_grad(self, gs: FloatArray) -> FloatArray:
        R = self.obj.radius_mm if self.obj is not None else 0.0
        n = self.m.n_joints
        lower = (np.arange(n)[None, :] <= np.arange(n)[:, None]).astype(float)
        return gs - R * lower

    def residual(self, z, spec):
        """Residual and Jacobian of the KKT system at the unknowns ``z``."""
        theta, force, lam, ta = self.unpack(z, spec)
        free, act, stick, slip, servo = spec.free, spec.act, spec.stick, spec.slip, spec.servo
        c, th_prev, tha_cmd, refs = spec.c, spec.th_prev, spec.tha_cmd, spec.refs
        nF = len(free)
        eps = _FD_EPS
        pert = np.repeat(theta[None, :], 2 * nF + 1, axis=0)
        idx = np.arange(nF)
        if act:
            pert[1 + idx, free] += eps
            pert[1 + nF + idx, free] -= eps
            gap, gg, s, gs = self.geometry(pert)
        else:
            gap, gg, s, gs = self.geometry(theta[None, :])
        hg = self._h_grad(gs)
        sig = np.zeros(self.m.n_joints)
        for m, sg in slip:
            sig[m] = sg * self.mu
        # generalised contact force: Σ f_m (∇g_m + σμ∇h_m) + Σ_stick λ_m ∇h_m
        w_g = force
        w_h = force * sig + lam
        contact = w_g @ gg[0] + w_h @ hg[0]
        r_full = (
            self.K * (theta + self.th0) + c * self.K * (theta - th_prev) - ta * self.X - contact
        )
        alpha = absolute_angles(theta)
        R = self.obj.radius_mm if self.obj is not None else 0.0
        cons = [gap[0][act]]
        cons.append(np.array([s[0][m] - R * alpha[m] - refs[m] for m in stick]))
        if servo:
            cons.append(np.array([self.X @ theta - tha_cmd]))
        res = np.concatenate([r_full[free], *cons])
        # Jacobian
        H = np.diag(self.K * (1.0 + c))[np.ix_(free, free)]
        if act:
            dg = (gg[1 : 1 + nF] - gg[1 + nF :]) / (2 * eps)  # (nF, m, k)
            dh = (hg[1 : 1 + nF] - hg[1 + nF :]) / (2 * eps)
            H = H - (np.einsum("m,lmk->kl", w_g, dg) + np.einsum("m,lmk->kl", w_h, dh))[free, :]
        cols = [-(gg[0][m] + sig[m] * hg[0][m])[free] for m in act]
        cols += [-hg[0][m][free] for m in stick]
        if servo:
            cols.append(-self.X[free])
        nc = len(cols)
        J = np.zeros((nF + nc, nF + nc))
        J[:nF, :nF] = H
        if nc:
            C = np.stack(cols, axis=1)
            J[:nF, nF:] = C
            rows = [gg[0][m][free] for m in act] + [hg[0][m][free] for m in stick]
            if servo:
                rows.append(self.X[free])
            J[nF:, :nF] = np.stack(rows)
        return res, J, r_full, gap[0], s[0]

    @staticmethod
    def unpack(z, spec):
        free, act, stick, servo, ta_fix = spec.free, spec.act, spec.stick, spec.servo, spec.ta
        nF, nA, nS = len(free), len(act), len(stick)
        theta = z[0].copy()
        theta[free] = z[1][:nF]
        force = np.zeros_like(theta)
        force[act] = z[1][nF : nF + nA]
        lam = np.zeros_like(theta)
        lam[stick] = z[1][nF + nA : nF + nA + nS]
        ta = z[1][-1] if servo else ta_fix
        return theta, force, lam, ta

    def solve(self, st: _Step, spec_args: dict) -> tuple[_Step, FloatArray, FloatArray] | None:
        """Solve the step for ``st``'s active set; None if Newton fails."""
        n = self.m.n_joints
        free = [j for j in range(n) if j not in st.stops]
        act, stick = sorted(st.active), sorted(st.stick)
        refs = dict(st.ref)
        servo = spec_args["tha_cmd"] is not None
        spec = _Spec(
            free,
            act,
            stick,
            st.slip,
            servo,
            spec_args["c"],
            spec_args["th_prev"],
            spec_args["ta"],
            spec_args["tha_cmd"],
            refs,
        )
        base = st.theta.copy()
        base[list(st.stops)] = 0.0
        x = np.concatenate(
            [base[free], st.force[act], st.lam[stick], [st.ta] if servo else []]
        ).astype(float)
        for _ in range(30):
            res, J, r_full, gap, _ = self.residual((base, x), spec)
            if np.max(np.abs(res), initial=0.0) < _TOL_RES:
                theta, force, lam, ta = self.unpack((base, x), spec)
                for m, sg in st.slip:
                    lam[m] = sg * self.mu * force[m]
                new = _Step(
                    theta, force, lam, float(ta), st.active, st.stick, st.slip, st.stops, st.ref
                )
                return new, r_full, gap
            try:
                dx = np.linalg.solve(J, -res)
            except np.linalg.LinAlgError:
                return None
            step = np.max(np.abs(dx[: len(free)]), initial=0.0)
            if step > 0.2:
                dx *= 0.2 / step
            x = x + dx
            base[free] = x[: len(free)]
            if not np.all(np.isfinite(x)):
                return None
        return None


def _hval(s: FloatArray, theta: FloatArray, R: float) -> FloatArray:
    """s_m − R·α_m per link: constant while a contact rolls without slip."""
    return s - R * absolute_angles(theta)


def _advance(sv: _StepSolver, st: _Step, args: dict) -> _Step | None:
    """One implicit step from ``st`` (the previous state) with active-set changes."""
    n = sv.m.n_joints
    R = sv.obj.radius_mm if sv.obj is not None else 0.0
    L = sv.m.link_length_mm
    h_prev = _hval(sv.geometry(args["th_prev"])[2], args["th_prev"], R)
    cur = _demote_locked(sv, st)
    for _ in range(16):
        out = sv.solve(cur, args)
        if out is None:
            return None
        new, r_full, gap = out
        s = sv.geometry(new.theta)[2]
        hv = _hval(s, new.theta, R)
        drop = {m for m in new.active if new.force[m] < -_TOL}
        add = {m for m in range(n) if m not in new.active and gap[m] < -_TOL}
        release = {j for j in new.stops if r_full[j] < -_TOL}
        land = {
            j for j in range(n) if sv.m.elastic[j] and j not in new.stops and new.theta[j] < -_TOL
        }
        to_slip = {
            m for m in new.stick if abs(new.lam[m]) > sv.mu * new.force[m] + 1e-9 and m not in drop
        }
        corner = {
            m for m in new.stick | {k for k, _ in new.slip} if not _CORNER < s[m] < L[m] - _CORNER
        }
        to_stick = {m for m, sg in new.slip if sg * (hv[m] - h_prev[m]) > 1e-12}
        if not (drop or add or release or land or to_slip or corner or to_stick):
            return new
        active = (new.active - drop) | add
        fric = sv.mu > 0
        stick = (new.stick - drop - to_slip - corner) | {m for m in add if fric} | to_stick
        slip = tuple(
            (m, sg) for m, sg in new.slip if m in active and m not in to_stick and m not in corner
        ) + tuple((m, float(np.sign(new.lam[m]))) for m in sorted(to_slip))
        stick = stick - corner
        ref = dict(new.ref)
        for m in stick - set(new.stick):
            ref[m] = float(h_prev[m])
        force = np.where(np.isin(np.arange(n), list(drop)), 0.0, np.maximum(new.force, 0.0))
        theta = new.theta.copy()
        theta[list(land)] = 0.0
        cur = _Step(
            theta,
            force,
            np.where(np.isin(np.arange(n), list(stick)), new.lam, 0.0),
            new.ta,
            frozenset(active),
            frozenset(stick),
            tuple(sorted(slip)),
            frozenset((new.stops - release) | land),
            tuple(sorted((m, v) for m, v in ref.items() if m in stick)),
        )
        cur = _demote_locked(sv, cur)
    return None


def _demote_locked(sv: _StepSolver, st: _Step) -> _Step:
    """Sticking contacts with fewer than two turning joints up to their link: the normal
    constraint alone locks them, so friction has nothing to hold (frictionless)."""
    locked = {m for m in st.stick if sum(1 for j in range(m + 1) if j not in st.stops) < 2}
    if not locked:
        return st
    lam = st.lam.copy()
    lam[list(locked)] = 0.0
    ref = tuple((m, v) for m, v in st.ref if m not in locked)
    return dataclasses.replace(st, stick=st.stick - locked, lam=lam, ref=ref)


# --------------------------------------------------------------------------------------
# Drive profiles and the whole closing
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class DriveProfile:
    """What the controller commands.

    Attributes
    ----------
    drive : ``ramp`` (T_a commanded) or ``servo`` (θ_a commanded, current-limited).
    rest_s, hold_s : rest before the motion and hold after it, s.
    rate_nmm_per_s, final_ta_nmm : the ramp (N·mm/s) and its final torque (N·mm).
    speed_rad_s, theta_target_rad, ta_limit_nmm : the servo's speed (rad/s), target (rad)
        and the T_a of its current limit (N·mm).
    opening : after the hold, drive back to rest at the same rate or speed.
    t_end_s : end of the simulation, s.
    """

    drive: str
    rest_s: float
    hold_s: float
    t_end_s: float
    rate_nmm_per_s: float = 4.0
    final_ta_nmm: float = 23.0
    speed_rad_s: float = 0.4
    theta_target_rad: float = 0.0
    ta_limit_nmm: float = np.inf
    opening: bool = False

    def nodes(self) -> tuple[FloatArray, FloatArray]:
        """Times (s) and values (T_a in N·mm, or θ_a in rad) of the piecewise-linear command."""
        top = self.final_ta_nmm if self.drive == "ramp" else self.theta_target_rad
        rate = self.rate_nmm_per_s if self.drive == "ramp" else self.speed_rad_s
        t1 = self.rest_s + top / rate
        t = [0.0, self.rest_s, t1, t1 + self.hold_s]
        v = [0.0, 0.0, top, top]
        if self.opening:
            t.append(t1 + self.hold_s + top / rate)
            v.append(0.0)
        t.append(max(self.t_end_s, t[-1]) + 1.0)
        v.append(v[-1])
        return np.array(t), np.array(v)

    def command(self, t: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Command and its left-limit slope at times t."""
        tn, vn = self.nodes()
        val = np.interp(t, tn, vn)
        k = np.clip(np.searchsorted(tn, t, side="left") - 1, 0, tn.size - 2)
        slope = (vn[k + 1] - vn[k]) / (tn[k + 1] - tn[k])
        return val, slope


@dataclass(frozen=True)
class DynamicPath:
    """A simulated closing on an internal time grid (s from the start of the rest).

    Attributes
    ----------
    t_s : (k,) times. ta_nmm : (k,) T_a. theta_rad : (k, n). theta_a_rad : (k,) Xᵀθ.
    force_n : (k, n) normal forces. in_contact, sticking : (k, n) bool.
    t_contact_s, ta_contact_nmm, theta_a_contact_rad : first contact (NaN: none).
    contact_link : 1-based link of the first contact (None). contact_fraction : its tangent
    point over the link length. contact_mode : ``sticking``, ``sliding`` or ``""``.
    stalled : the servo reached its current limit; t_stall_s : when (NaN).
    """

    t_s: FloatArray
    ta_nmm: FloatArray
    theta_rad: FloatArray
    theta_a_rad: FloatArray
    force_n: FloatArray
    in_contact: NDArray[np.bool_]
    sticking: NDArray[np.bool_]
    t_contact_s: float = float("nan")
    ta_contact_nmm: float = float("nan")
    theta_a_contact_rad: float = float("nan")
    contact_link: int | None = None
    contact_fraction: float = float("nan")
    contact_mode: str = ""
    stalled: bool = False
    t_stall_s: float = float("nan")


def _free_torque(model: FingerModel, prof: DriveProfile, t: FloatArray, tau: float):
    """T_a(t) of the free closing and the servo stall time (inf: none)."""
    cmd, slope = prof.command(t)
    if prof.drive == "ramp":
        return cmd, np.inf
    ta = torque_from_actuator_angle(model, cmd + tau * slope)
    over = np.flatnonzero(ta >= prof.ta_limit_nmm)
    t_stall = float(t[over[0]]) if over.size else np.inf
    return np.where(t >= t_stall, prof.ta_limit_nmm, ta), t_stall


def _free_grid(prof: DriveProfile, dt: float, t_stop: float) -> FloatArray:
    tn, _ = prof.nodes()
    tn = tn[tn <= t_stop]
    grid = np.concatenate([np.arange(0.0, t_stop, dt), [t_stop], tn, tn + 1e-7])
    return np.unique(grid[grid <= t_stop])


def _signed_gaps(model: FingerModel, theta: FloatArray, obj: CircleObject) -> FloatArray:
    """Gaps with the distance signed by the side of the palmar edge the centre is on (an
    edge, R = 0, inside the finger has a negative gap)."""
    gap, _, s = palmar_gaps(model, theta, obj)
    alpha = absolute_angles(theta)
    nv = np.stack([np.cos(alpha), -np.sin(alpha)], axis=-1)
    u = np.stack([np.sin(alpha), np.cos(alpha)], axis=-1)
    P = joint_positions(model, theta)[..., :-1, :]
    q = P + model.half_thickness_mm * nv + s[..., None] * u
    side = ((np.asarray(obj.center_mm) - q) * nv).sum(-1)
    dist = gap + obj.radius_mm
    return np.where(side >= 0, dist, -dist) - obj.radius_mm


def _first_contact(
    model: FingerModel,
    obj: CircleObject,
    tg: FloatArray,
    ta_g: FloatArray,
    th_g: FloatArray,
    tau: float,
) -> tuple[float, FloatArray, int] | None:
    """(t_c, θ at t_c, index of the first grid node past t_c) of the free closing, or None."""
    gaps = _signed_gaps(model, th_g, obj).min(axis=1)
    below = np.flatnonzero(gaps <= 0.0)
    if not below.size:
        return None
    k = int(below[0])
    if k == 0:
        return float(tg[0]), th_g[0].copy(), 0
    c = model.transmission / model.stiffness_nmm_per_rad
    q0 = ta_g[k - 1] * c - model.preload_rad
    q1 = ta_g[k] * c - model.preload_rad
    h = float(tg[k] - tg[k - 1])

    def at(hp: float) -> FloatArray:
        return lag_step(th_g[k - 1], q0, q0 + (q1 - q0) * hp / h, hp, tau, model.elastic)

    hp = brentq(lambda x: float(_signed_gaps(model, at(x), obj).min()), 0.0, h, xtol=1e-13)
    return float(tg[k - 1] + hp), at(hp), k


def _step_args(prof: DriveProfile, st: _Step, t1: float, h: float, tau: float, stalled: bool):
    cmd = float(prof.command(np.array([t1]))[0][0])
    args = {"c": tau / h, "th_prev": st.theta, "tha_cmd": None, "ta": st.ta}
    if prof.drive == "ramp":
        args["ta"] = cmd
    elif stalled:
        args["ta"] = prof.ta_limit_nmm
    else:
        args["tha_cmd"] = cmd
    return args


def _one_step(sv: _StepSolver, prof: DriveProfile, st: _Step, t: float, h: float, stalled: bool):
    """(new state, t1, stalled) of one step of at most h, halving it on failure; None."""
    for _ in range(8):
        t1 = t + h
        new = _advance(sv, st, _step_args(prof, st, t1, h, sv.tau, stalled))
        over = new is not None and new.ta > prof.ta_limit_nmm + 1e-9
        if over and prof.drive == "servo" and not stalled:
            stalled = True
            st = dataclasses.replace(st, ta=prof.ta_limit_nmm)
            new = _advance(sv, st, _step_args(prof, st, t1, h, sv.tau, True))
        if new is not None:
            if stalled and prof.opening:
                cmd = float(prof.command(np.array([t1]))[0][0])
                stalled = cmd >= float(sv.X @ new.theta)
            return new, t1, stalled
        h /= 2
    return None


def _step_loop(sv: _StepSolver, prof: DriveProfile, st: _Step, t0: float, dt: float, stalled: bool):
    """Implicit steps from ``st`` at ``t0`` to the end; lists of times and states."""
    times, states = [], []
    tn, vn = prof.nodes()
    t_quiet = float(tn[np.flatnonzero(np.diff(vn) != 0)[-1] + 1])
    t, t_stall = t0, float("nan")
    while t < prof.t_end_s - 1e-12:
        out = _one_step(sv, prof, st, t, min(dt, prof.t_end_s - t), stalled)
        if out is None:  # no equilibrium: the finger is held where it was
            break
        new, t, now_stalled = out
        if now_stalled and not stalled:
            t_stall = t
        stalled = now_stalled
        times.append(t)
        states.append(new)
        quiet = t > t_quiet and np.max(np.abs(new.theta - st.theta)) < 1e-11
        st = new
        if quiet:
            break
    if not times or times[-1] < prof.t_end_s:
        times.append(prof.t_end_s)
        states.append(st)
    return times, states, stalled, t_stall


def simulate_dynamics(
    model: FingerModel,
    obj: CircleObject | None,
    prof: DriveProfile,
    *,
    tau_s: float,
    mu: float = 0.0,
    dt_free_s: float | None = None,
    dt_contact_s: float | None = None,
) -> DynamicPath:
    """A closing of the damped finger (τ = ``tau_s``, s) with friction ``mu`` on ``obj``.

    The free phase is exact on a grid of ``dt_free_s`` (default min(1 ms, τ/20)) plus the
    command's corners; after first contact (or, for a servo that opens, from the start of
    the opening) implicit steps of ``dt_contact_s`` (default min(2 ms, max(τ/10, 0.25 ms))).
    """
    if tau_s < 0 or mu < 0:
        raise ModelError(f"lag {tau_s} s and friction coefficient {mu} must be >= 0")
    dt_f = dt_free_s or (min(1e-3, tau_s / 20.0) if tau_s > 0 else 1e-3)
    dt_c = dt_contact_s or (min(2e-3, max(tau_s / 10.0, 2.5e-4)) if tau_s > 0 else 2e-3)
    t_stop = prof.t_end_s
    if prof.drive == "servo" and prof.opening:
        tn, _ = prof.nodes()
        t_stop = min(t_stop, float(tn[3]))
    tg = _free_grid(prof, dt_f, t_stop)
    ta_g, t_stall = _free_torque(model, prof, tg, tau_s)
    th_g = lag_response(model, tg, ta_g, tau_s, np.zeros(model.n_joints))
    first = _first_contact(model, obj, tg, ta_g, th_g, tau_s) if obj is not None else None
    n = model.n_joints
    if first is None and t_stop >= prof.t_end_s:
        zero = np.zeros_like(th_g)
        return DynamicPath(
            tg,
            ta_g,
            th_g,
            th_g @ model.transmission,
            zero,
            zero > 0,
            zero > 0,
            stalled=bool(np.isfinite(t_stall)),
            t_stall_s=t_stall if np.isfinite(t_stall) else np.nan,
        )
    if first is None:
        k, t0, th0 = tg.size - 1, float(tg[-1]), th_g[-1]
    else:
        t0, th0, k = first
    ta0 = float(np.interp(t0, tg, ta_g))
    stops = frozenset(int(j) for j in np.flatnonzero(model.elastic & (th0 <= 0.0)))
    st = _Step(th0, np.zeros(n), np.zeros(n), ta0, frozenset(), frozenset(), (), stops, ())
    sv = _StepSolver(model, obj, tau_s, mu)
    info: dict = {}
    if first is not None:
        st, info = _touch(sv, st, th0)
    times, states, stalled, t_st = _step_loop(sv, prof, st, t0, dt_c, bool(np.isfinite(t_stall)))
    if info and states:
        info["s"] = (sv.geometry(st.theta)[2], sv.geometry(states[0].theta)[2])
    return _assemble(
        model,
        tg[:k],
        ta_g[:k],
        th_g[:k],
        t0,
        st,
        times,
        states,
        info,
        stalled,
        t_stall if np.isfinite(t_stall) else t_st,
    )


def _touch(sv: _StepSolver, st: _Step, theta: FloatArray) -> tuple[_Step, dict]:
    """The state at first contact (force 0; sticking when μ > 0 and not at a corner)."""
    gap, _, s, _ = sv.geometry(theta)
    m = int(np.argmin(gap))
    L = sv.m.link_length_mm
    inside = _CORNER < s[m] < L[m] - _CORNER
    stick = frozenset([m]) if sv.mu > 0 and inside else frozenset()
    R = sv.obj.radius_mm if sv.obj is not None else 0.0
    ref = ((m, float(_hval(s, theta, R)[m])),) if stick else ()
    new = dataclasses.replace(st, active=frozenset([m]), stick=stick, ref=ref)
    info = {"link": m + 1, "fraction": float(s[m] / L[m]), "mu": sv.mu, "radius_mm": R}
    return new, info


def _assemble(model, tg, ta_g, th_g, t0, st0, times, states, info, stalled, t_stall) -> DynamicPath:
    n = model.n_joints
    t = np.concatenate([tg, [t0], times])
    ta = np.concatenate([ta_g, [st0.ta], [s.ta for s in states]])
    th = np.vstack([th_g.reshape(-1, n), st0.theta[None, :], [s.theta for s in states]])
    f = np.vstack([np.zeros((tg.size, n)), st0.force[None, :], [s.force for s in states]])
    sets = [frozenset()] * tg.size + [st0.active] + [s.active for s in states]
    sticks = [frozenset()] * tg.size + [st0.stick] + [s.stick for s in states]
    act = np.array([[j in a for j in range(n)] for a in sets])
    stk = np.array([[j in a for j in range(n)] for a in sticks])
    keep = np.concatenate([[True], np.diff(t) > 0])
    mode = "sliding" if info else ""
    if info and info["mu"] > 0 and len(states) > 1:
        m, R = info["link"] - 1, info["radius_mm"]
        hv = [
            _hval(s, th, R)[m]
            for s, th in zip(info["s"], (st0.theta, states[0].theta), strict=True)
        ]
        mode = "sticking" if abs(hv[1] - hv[0]) < 1e-9 and m in states[0].active else "sliding"
    return DynamicPath(
        t_s=t[keep],
        ta_nmm=ta[keep],
        theta_rad=th[keep],
        theta_a_rad=th[keep] @ model.transmission,
        force_n=f[keep],
        in_contact=act[keep],
        sticking=stk[keep],
        t_contact_s=t0 if info else np.nan,
        ta_contact_nmm=float(st0.ta) if info else np.nan,
        theta_a_contact_rad=float(st0.theta @ model.transmission) if info else np.nan,
        contact_link=info.get("link"),
        contact_fraction=info.get("fraction", np.nan),
        contact_mode=mode,
        stalled=bool(stalled),
        t_stall_s=float(t_stall),
    )

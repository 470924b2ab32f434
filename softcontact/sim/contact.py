"""Quasi-static contact of the finger with a rigid circle (docs/model.md §6; paper Sections 2–5).

The object is a circle of radius R (mm) in the finger's plane, fixed relative to the palm (a
cylinder seen end-on; R = 0 is an edge). :func:`place_object` puts it where a chosen link at
a chosen fraction of its length touches it at a chosen actuation torque T_c: the finger is in
its preshaping configuration at T_c (docs/model.md §3) and the circle is tangent to the link's
palmar surface (the line offset ``half_thickness_mm`` from the link axis, toward +x when the
link is straight) at that point, on the palmar side.

After contact :func:`trace_contact` follows the equilibrium by continuation in T_a. The
finger's surface toward the object is the union of the links' palmar edges (segments offset
h from each link axis); the gap of link m is the distance from the circle's centre to that
segment minus R. The state minimises the spring energy minus the actuator work,

    U(θ) = ½ Σ_j k_j (θ_j + θ_j0)² − T_a Xᵀθ,

subject to g_m(θ) ≥ 0 for every link (no penetration) and θ_j ≥ 0 for the elastic joints
(their stops). The KKT conditions are

    K(θ + θ_0) − T_a X − Σ_m f_m ∇g_m − μ = 0,   g_m = 0 for the links in contact,

with normal forces f_m ≥ 0 and stop reactions μ_j ≥ 0. For a contact inside the segment,
−∇g_m is exactly the row Γ_m of docs/model.md §4 at c = the tangent point (so f_m is Eq. 12's
force); at a segment's end the contact is a corner (the fingertip's palmar corner for the
last link) and ∇g_m is the same virtual-work expression with the corner's normal.
Frictionless contact lets the tangent point slide. Newton's method solves the KKT system
for a fixed active set (contacts and stops); the Hessian of each gap comes from central
differences of its analytic gradient. When a step would make a force negative (contact
lost), a gap negative (a new contact, e.g. the tangent point running off a link's end onto
the next link), a stop reaction negative or an elastic joint go below its stop, the step is
halved down to 1e-6 N·mm to locate the event and the active set changes there. θ_a(T_a) is
continuous and increasing through every event.

Choices the model leaves open, made here: only the palmar edges touch (the dorsal side and
the link ends are never in contact); the palm is the fixed ray x = h, y ≤ 0 and an object
may not cross it; a first contact must lie on the visible part of the palmar edge (not
inside the neighbouring link's body at a flexed joint).

Pure numpy; no I/O.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from softcontact.errors import ModelError
from softcontact.model.finger import FingerModel
from softcontact.model.kinetostatics import absolute_angles, joint_positions
from softcontact.model.preshaping import actuator_angle, breakaway_torques, joint_angles

__all__ = [
    "CircleObject",
    "ContactPath",
    "QuasiStaticCurve",
    "closing_curve",
    "free_curve",
    "palmar_gaps",
    "place_object",
    "trace_contact",
    "trace_single_contact",
    "trace_single_contacts",
]

FloatArray = NDArray[np.float64]

_FD_EPS = 1e-6  # rad, central-difference step of the gap Hessian
_TOL_RES = 1e-10  # Newton tolerance (N·mm and mm)
_TOL_EVENT = 1e-9  # sign tolerance of forces (N), gaps (mm), reactions (N·mm), angles (rad)
_EVENT_DT = 1e-6  # N·mm, precision of an event's torque
_TOL_CHORD = 1e-8  # chord-iteration tolerance of trace_single_contact (θ to ~1e-9 rad)


@dataclass(frozen=True)
class CircleObject:
    """A rigid circle fixed relative to the palm.

    Attributes
    ----------
    center_mm : (2,) centre (x, y) in mm, finger frame (+y along the open finger, +x palmar).
    radius_mm : radius R in mm (0 is an edge).
    """

    center_mm: tuple[float, float]
    radius_mm: float


def palmar_gaps(
    model: FingerModel, theta_rad: ArrayLike, obj: CircleObject
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Gap of every link's palmar edge to the circle, its gradient and the closest point.

    Parameters
    ----------
    model : the finger.
    theta_rad : (..., n) joint angles.
    obj : the circle.

    Returns
    -------
    gap_mm : (..., n) distance from the circle to link m's palmar segment (negative inside).
    grad_mm_per_rad : (..., n, n) ∂gap_m/∂θ_k (zero for k > m); −Γ_m,k for a contact
        inside the segment.
    tangent_mm : (..., n) position s of the closest point along link m, clipped to [0, L_m].
    """
    th = np.asarray(theta_rad, dtype=float)
    n = model.n_joints
    alpha = absolute_angles(th)
    u = np.stack([np.sin(alpha), np.cos(alpha)], axis=-1)  # (..., n, 2) link direction
    nv = np.stack([np.cos(alpha), -np.sin(alpha)], axis=-1)  # palmar normal
    P = joint_positions(model, th)  # (..., n+1, 2)
    start = P[..., :n, :] + model.half_thickness_mm * nv
    O = np.asarray(obj.center_mm, dtype=float)
    s = np.clip(((O - start) * u).sum(-1), 0.0, model.link_length_mm)
    q = start + s[..., None] * u
    d = q - O
    dist = np.sqrt((d * d).sum(-1))
    safe = dist > 1e-12
    nu = np.where(safe[..., None], d / np.where(safe, dist, 1.0)[..., None], -nv)
    gap = dist - obj.radius_mm
    # Virtual displacement of q_m for a flexion dθ_k of joint k <= m: (r_y, -r_x) dθ_k,
    # r = q_m - P_k. ∂g_m/∂θ_k = ν_m · (r_y, -r_x).
    r = q[..., :, None, :] - P[..., None, :n, :]  # (..., m, k, 2)
    grad = nu[..., :, None, 0] * r[..., 1] - nu[..., :, None, 1] * r[..., 0]
    lower = np.arange(n)[None, :] <= np.arange(n)[:, None]
    return gap, np.where(lower, grad, 0.0), s


def _palm_clearance(model: FingerModel, obj: CircleObject) -> float:
    """Distance (mm) from the circle to the palm's palmar surface, the ray x = h, y ≤ 0."""
    ox, oy = obj.center_mm
    dx = ox - model.half_thickness_mm
    dist = abs(dx) if oy <= 0 else float(np.hypot(dx, oy))
    return dist - obj.radius_mm


def place_object(
    model: FingerModel,
    *,
    link: int,
    fraction: float,
    ta_contact_nmm: float,
    radius_mm: float,
    margin_mm: float = 0.05,
) -> CircleObject:
    """The circle that ``link`` (1-based) touches first, at ``fraction`` of its length, at T_c.

    The finger is in its preshaping configuration at T_c; the circle is tangent to the
    link's palmar surface at c = fraction·L on the palmar side.

    Raises
    ------
    ModelError
        If the contact would not be the first one: another link, the palm, or the same link
        elsewhere meets the circle at or before T_c (closer than ``margin_mm``), or the point
        is hidden inside the neighbouring link's body at a flexed joint.
    """
    i = model.link_index(link)
    if not 0.0 <= fraction <= 1.0:
        raise ModelError(f"contact fraction {fraction} outside 0..1")
    if radius_mm < 0:
        raise ModelError(f"object radius {radius_mm} mm is negative")
    if ta_contact_nmm <= 0:
        raise ModelError(f"contact torque {ta_contact_nmm} N·mm must be > 0")
    h = model.half_thickness_mm
    L = model.link_length_mm
    theta = joint_angles(model, ta_contact_nmm)
    alpha = absolute_angles(theta)[i]
    c = fraction * L[i]
    P = joint_positions(model, theta)[i]
    u = np.array([np.sin(alpha), np.cos(alpha)])
    nv = np.array([np.cos(alpha), -np.sin(alpha)])
    surface = P + c * u + h * nv
    center = surface + radius_mm * nv
    obj = CircleObject(center_mm=(float(center[0]), float(center[1])), radius_mm=float(radius_mm))
    where = (
        f"link {link} at fraction {fraction:.3f}, T_c {ta_contact_nmm:.3f} N·mm, R {radius_mm} mm"
    )
    hidden_lo = h * np.tan(max(theta[i], 0.0) / 2.0)
    hidden_hi = L[i] - (h * np.tan(max(theta[i + 1], 0.0) / 2.0) if i + 1 < model.n_joints else 0.0)
    if not hidden_lo <= c <= hidden_hi:
        raise ModelError(
            f"{where}: the point is hidden inside a neighbouring link at a flexed joint"
        )
    if _palm_clearance(model, obj) < margin_mm:
        raise ModelError(f"{where}: the object would cross the palm")
    # The free closing up to T_c must not meet the circle anywhere else.
    tb = breakaway_torques(model)
    grid = np.unique(
        np.concatenate([np.linspace(0.0, ta_contact_nmm, 401), tb[tb < ta_contact_nmm]])
    )
    gaps = palmar_gaps(model, joint_angles(model, grid), obj)[0]  # (g, n)
    others = np.delete(gaps, i, axis=1)
    if others.size and others.min() < margin_mm:
        m = int(np.argmin(others.min(axis=0)))
        m = m + 1 if m < i else m + 2
        raise ModelError(f"{where}: link {m} would touch the object first")
    early = gaps[grid < ta_contact_nmm - 0.05, i]
    if early.size and early.min() <= 0.0:
        raise ModelError(f"{where}: the link would touch the object earlier elsewhere")
    return obj


# --------------------------------------------------------------------------------------
# Continuation
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _State:
    ta: float
    theta: FloatArray  # (n,)
    force: FloatArray  # (n,) per link, 0 off contact
    active: frozenset[int]  # 0-based links in contact
    stops: frozenset[int]  # 0-based elastic joints held on their stop
    #: (KKT Jacobian, gaps, full torque residual) at this state, when the solver made it
    cache: tuple[FloatArray, FloatArray, FloatArray] | None = None


class _Solver:
    """Newton on the KKT system of one active set."""

    def __init__(self, model: FingerModel, obj: CircleObject):
        self.m = model
        self.obj = obj
        self.K = model.stiffness_nmm_per_rad
        self.X = model.transmission
        self.theta0 = model.preload_rad

    def geometry(self, theta: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        return palmar_gaps(self.m, theta, self.obj)

    def kkt(
        self, ta: float, theta: FloatArray, force: FloatArray, active: list[int], free: list[int]
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """Residual and Jacobian of the reduced KKT system, plus gaps and full residual."""
        nF, nA = len(free), len(active)
        if nA:
            # one batch: θ itself, then θ ± ε on every free joint (gap Hessian by differences)
            eps = _FD_EPS
            pert = np.repeat(theta[None, :], 2 * nF + 1, axis=0)
            idx = np.arange(nF)
            pert[1 + idx, np.array(free)] += eps
            pert[1 + nF + idx, np.array(free)] -= eps
            gaps, grads, _ = self.geometry(pert)
            gap, grad = gaps[0], grads[0]
            g_p = grads[1:]
            dgrad = (g_p[:nF] - g_p[nF:]) / (2 * eps)  # (nF, m, k): ∂grad_{m,k}/∂θ_free
        else:
            gap, grad, _ = self.geometry(theta)
        r_full = self.K * (theta + self.theta0) - ta * self.X - force @ grad
        res = np.concatenate([r_full[free], gap[active]])
        H = np.diag(self.K).astype(float)
        if nA:
            fa = force[active]
            # H_{k,l} -= Σ_m f_m ∂²g_m/∂θ_k∂θ_l  (columns l = free)
            H_free = np.einsum("m,lmk->kl", fa, dgrad[:, active, :])
            Hr = H[np.ix_(free, free)] - H_free[free, :]
        else:
            Hr = H[np.ix_(free, free)]
        Jm = np.zeros((nF + nA, nF + nA))
        Jm[:nF, :nF] = Hr
        if nA:
            G = grad[np.ix_(active, free)]  # (nA, nF)
            Jm[:nF, nF:] = -G.T
            Jm[nF:, :nF] = G
        return res, Jm, gap, r_full

    def solve(
        self, ta: float, guess: _State, active: frozenset[int], stops: frozenset[int]
    ) -> _State | None:
        n = self.m.n_joints
        free = [j for j in range(n) if j not in stops]
        act = sorted(active)
        theta = guess.theta.copy()
        theta[list(stops)] = 0.0
        force = np.zeros(n)
        force[act] = guess.force[act]
        for _ in range(40):
            res, Jm, gap, r_full = self.kkt(ta, theta, force, act, free)
            if np.max(np.abs(res), initial=0.0) < _TOL_RES:
                return _State(ta, theta, force, active, stops, (Jm, gap, r_full))
            try:
                delta = np.linalg.solve(Jm, -res)
            except np.linalg.LinAlgError:
                return None
            step = np.max(np.abs(delta[: len(free)]), initial=0.0)
            if step > 0.2:  # keep Newton local
                delta *= 0.2 / step
            theta[free] += delta[: len(free)]
            force[act] += delta[len(free) :]
            if not np.all(np.isfinite(theta)):
                return None
        return None

    def tangent(self, st: _State) -> tuple[FloatArray, FloatArray]:
        """dθ/dT_a and df/dT_a along the current active set."""
        n = self.m.n_joints
        free = [j for j in range(n) if j not in st.stops]
        act = sorted(st.active)
        if st.cache is not None:
            Jm = st.cache[0]
        else:
            _, Jm, _, _ = self.kkt(st.ta, st.theta, st.force, act, free)
        rhs = np.concatenate([self.X[free], np.zeros(len(act))])
        sol = np.linalg.solve(Jm, rhs)
        dth = np.zeros(n)
        dth[free] = sol[: len(free)]
        df = np.zeros(n)
        df[act] = sol[len(free) :]
        return dth, df

    def violations(self, st: _State) -> tuple[set[int], set[int], set[int], set[int]]:
        """(contacts to drop, contacts to add, stops to release, stops to land)."""
        if st.cache is not None:
            _, gap, r_full = st.cache
        else:
            gap, grad, _ = self.geometry(st.theta)
            r_full = self.K * (st.theta + self.theta0) - st.ta * self.X - st.force @ grad
        drop = {m for m in st.active if st.force[m] < -_TOL_EVENT}
        add = {m for m in range(self.m.n_joints) if m not in st.active and gap[m] < -_TOL_EVENT}
        # μ_j = r_full_j on a stop (the stop pushes forward): must be ≥ 0
        release = {j for j in st.stops if r_full[j] < -_TOL_EVENT}
        land = {
            j
            for j in range(self.m.n_joints)
            if self.m.elastic[j] and j not in st.stops and st.theta[j] < -_TOL_EVENT
        }
        return drop, add, release, land


@dataclass(frozen=True)
class ContactPath:
    """The post-contact equilibrium as a function of T_a, sampled at continuation nodes.

    Attributes
    ----------
    ta_nmm : (m,) actuation torque of each node, increasing.
    theta_rad : (m, n) joint angles.
    theta_a_rad : (m,) actuator angle θ_a = Xᵀθ.
    force_n : (m, n) normal force on each link (0 off contact).
    tangent_mm : (m, n) position of each link's closest point to the circle along the link.
    in_contact : (m, n) bool, link in the active contact set.
    residual : (m,) max |KKT residual| at the node (N·mm, mm).
    """

    ta_nmm: FloatArray
    theta_rad: FloatArray
    theta_a_rad: FloatArray
    force_n: FloatArray
    tangent_mm: FloatArray
    in_contact: NDArray[np.bool_]
    residual: FloatArray

    @property
    def contact_link(self) -> NDArray[np.int64]:
        """(m,) 1-based link carrying the largest force, 0 when nothing touches."""
        f = np.where(self.in_contact, self.force_n, -1.0)
        k = np.argmax(f, axis=1)
        return np.where(self.in_contact.any(axis=1), k + 1, 0).astype(np.int64)


def trace_contact(
    model: FingerModel,
    obj: CircleObject,
    *,
    link: int,
    ta_start_nmm: float,
    ta_end_nmm: float,
    step_nmm: float = 0.05,
    stop_on_loss_after_nmm: float | None = None,
) -> ContactPath:
    """Continuation of the contact equilibrium from first contact at T_c to ``ta_end_nmm``.

    The start is the preshaping configuration at ``ta_start_nmm`` touching ``link`` (1-based)
    with zero force (as :func:`place_object` built it). With ``stop_on_loss_after_nmm`` set,
    a loss of quasi-static equilibrium (the finger would snap or be ejected, paper Fig. 14)
    that happens more than that torque after first contact ends the path there instead of
    raising: the drive then cannot push past it.

    Raises
    ------
    ModelError
        If Newton fails to converge even on tiny steps, or the active set cycles.
    """
    i = model.link_index(link)
    if ta_end_nmm < ta_start_nmm:
        raise ModelError(f"end torque {ta_end_nmm} below the contact torque {ta_start_nmm}")
    n = model.n_joints
    sv = _Solver(model, obj)
    th = joint_angles(model, ta_start_nmm)
    stops = frozenset(int(j) for j in np.flatnonzero(model.elastic & (th <= 0.0)))
    st = sv.solve(
        ta_start_nmm,
        _State(ta_start_nmm, th, np.zeros(n), frozenset([i]), stops),
        frozenset([i]),
        stops,
    )
    if st is None:
        raise ModelError(f"contact on link {link}: no equilibrium at first contact")
    nodes = [st]
    h = step_nmm
    changes_here = 0
    while st.ta < ta_end_nmm - 1e-12:
        t1 = min(st.ta + h, ta_end_nmm)
        dth, df = sv.tangent(st)
        guess = _State(
            t1,
            st.theta + dth * (t1 - st.ta),
            np.maximum(st.force + df * (t1 - st.ta), 0.0),
            st.active,
            st.stops,
        )
        new = sv.solve(t1, guess, st.active, st.stops)
        if new is None:
            h /= 2
            if h < _EVENT_DT / 4:
                snapped = _snap(sv, st, t1)
                if (
                    snapped is None
                    and stop_on_loss_after_nmm is not None
                    and st.ta >= ta_start_nmm + stop_on_loss_after_nmm
                    and len(nodes) > 1
                ):
                    break
                if snapped is None:
                    raise ModelError(
                        f"contact on link {link}: the equilibrium was lost at T_a {st.ta:.4f} N·mm"
                    )
                st = snapped
                nodes.append(st)
                h = step_nmm / 8
            continue
        drop, add, release, land = sv.violations(new)
        if drop or add or release or land:
            if t1 - st.ta > _EVENT_DT:
                h = (t1 - st.ta) / 2
                continue
            changes_here += 1
            if changes_here > 12:
                raise ModelError(f"contact on link {link}: the contact set cycles at T_a {t1:.4f}")
            active = (st.active - drop) | add
            stops = (st.stops - release) | land
            force = st.force.copy()
            force[list(drop)] = 0.0
            th = st.theta.copy()
            th[list(land)] = 0.0
            st = _State(st.ta, th, force, frozenset(active), frozenset(stops))
            again = sv.solve(st.ta, st, st.active, st.stops)
            if again is None:
                raise ModelError(
                    f"contact on link {link}: no equilibrium after an event at T_a {st.ta:.4f} N·mm"
                )
            st = again
            h = step_nmm / 8
            continue
        changes_here = 0
        st = new
        nodes.append(st)
        h = min(step_nmm, 2 * h)
    return _path_from_nodes(sv, nodes)


def _snap(sv: _Solver, st: _State, ta: float) -> _State | None:
    """The finger slips off a corner (the fingertip or a link's end) where the contact
    equilibrium ends (a fold): drop the corner contacts and find the equilibrium at ``ta``
    without them; None if that does not give a valid state."""
    model = sv.m
    _, _, s = sv.geometry(st.theta)
    L = model.link_length_mm
    corner = {m for m in st.active if s[m] <= 1e-9 or s[m] >= L[m] - 1e-9}
    if not corner:
        return None
    active = st.active - corner
    if active:
        guess = _State(ta, st.theta, st.force, active, st.stops)
    else:
        th = joint_angles(model, ta)
        stops = frozenset(int(j) for j in np.flatnonzero(model.elastic & (th <= 0.0)))
        guess = _State(ta, th, np.zeros(model.n_joints), active, stops)
    new = sv.solve(ta, guess, guess.active, guess.stops)
    if new is None or any(sv.violations(new)):
        return None
    return new


def _path_from_nodes(sv: _Solver, nodes: list[_State]) -> ContactPath:
    model = sv.m
    n = model.n_joints
    ta = np.array([s.ta for s in nodes])
    theta = np.stack([s.theta for s in nodes])
    force = np.stack([s.force for s in nodes])
    active = np.zeros((len(nodes), n), dtype=bool)
    for k, s in enumerate(nodes):
        active[k, list(s.active)] = True
    gap, grad, tangent = palmar_gaps(model, theta, sv.obj)
    r_full = sv.K * (theta + sv.theta0) - ta[:, None] * sv.X - np.einsum("bm,bmk->bk", force, grad)
    stops = np.zeros_like(active)
    for k, s in enumerate(nodes):
        stops[k, list(s.stops)] = True
    res = np.maximum(
        np.max(np.where(stops, 0.0, np.abs(r_full)), axis=1),
        np.max(np.where(active, np.abs(gap), 0.0), axis=1),
    )
    return ContactPath(
        ta_nmm=ta,
        theta_rad=theta,
        theta_a_rad=theta @ model.transmission,
        force_n=force,
        tangent_mm=tangent,
        in_contact=active,
        residual=res,
    )


# --------------------------------------------------------------------------------------
# One contact, sliding or sticking (the link rolls on the circle without slipping)
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Circles:
    """Circles as arrays, for batches: centres (..., 2) and radii (...), in mm."""

    center_mm: FloatArray
    radius_mm: FloatArray


def _rolling_geometry(
    model: FingerModel, theta: FloatArray, obj, i: int
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """For (..., n) configurations and link index i: the signed gap g of the circle to the
    link's palmar line (g = (O − a)·n − R, a the line's start, n its palmar normal), the
    tangent point's position s = (O − a)·u along it, the link's absolute angle α, and
    ∂g/∂θ, ∂s/∂θ (..., n; zero for joints beyond i). Flexing joint k by dθ moves a point
    r by dθ·(r_y, −r_x) about joint k and turns u into n and n into −u. ``obj`` is a
    :class:`CircleObject` or :class:`_Circles` broadcasting with ``theta[..., 0]``."""
    alpha = absolute_angles(theta)[..., i]
    u = np.stack([np.sin(alpha), np.cos(alpha)], axis=-1)
    nv = np.stack([np.cos(alpha), -np.sin(alpha)], axis=-1)
    P = joint_positions(model, theta)[..., : i + 1, :]  # joints 1..i+1
    start = P[..., i, :] + model.half_thickness_mm * nv
    rel = np.asarray(obj.center_mm, dtype=float) - start
    s = (rel * u).sum(-1)
    r = start[..., None, :] - P  # (..., i+1, 2)
    # ∂a/∂θ_k = (r_y, −r_x); its components along u and n:
    da_u = r[..., 1] * u[..., None, 0] - r[..., 0] * u[..., None, 1]
    da_n = r[..., 1] * nv[..., None, 0] - r[..., 0] * nv[..., None, 1]
    grads = np.zeros((2, *theta.shape))
    grads[0, ..., : i + 1] = -da_n - s[..., None]
    grads[1, ..., : i + 1] = -da_u + (rel * nv).sum(-1)[..., None]
    return (rel * nv).sum(-1) - obj.radius_mm, s, alpha, grads[0], grads[1]


def trace_single_contact(
    model: FingerModel,
    obj: CircleObject,
    *,
    link: int,
    ta_start_nmm: float,
    ta_end_nmm: float,
    sticking: bool,
    step_nmm: float = 1.0,
    stop_at_event: bool = False,
) -> ContactPath:
    """Continuation of one first contact from T_c to ``ta_end_nmm``, sliding or sticking,
    while nothing else happens (no event: the estimator's K_c windows). With
    ``stop_at_event`` the path ends at the last node before an event instead of raising.

    A *sliding* (frictionless) contact keeps only the gap g(θ) = 0 of the link's palmar
    line to the circle, as :func:`trace_contact` does. A *sticking* one rolls on the circle
    without slipping: the contact point travels R·dα along the circle and the same along
    the line, so the tangent point's position s along the link also obeys
    h(θ) = s − s_c − R·(α_i − α_i,c) = 0 (α_i the link's absolute angle; c: at contact).
    Both constraints are holonomic, so the normal and friction forces are their
    multipliers:

        K(θ + θ_0) − T_a X − f_n ∇g − f_t ∇h = 0,   g = 0   (and h = 0 when sticking),

    solved by Newton for the compliant joints (those held on their stop at T_c stay there)
    and the forces, each node predicted from the last one's tangent. At contact ∇g is −Γ
    and ∇h is −Γ^t, the rows of docs/model.md §5, for every R: the path starts with the
    first-contact K_c of its mode; R = 0 holds the material point itself (an edge). The
    friction a sticking contact needs is not checked: which contacts can stick is the
    caller's question. :func:`trace_single_contacts` follows many objects at once.

    Raises
    ------
    ModelError
        On an event: the normal force turns to a pull, a joint returns to its stop, the
        contact runs off the link, another link touches; or if Newton does not converge.
    """
    path, event = _trace_batch(model, [obj], link, ta_start_nmm, ta_end_nmm, sticking, step_nmm)
    if event[0] and not stop_at_event:
        raise ModelError(f"contact on link {link} at T_a {event[0][0]:.4f} N·mm: {event[0][1]}")
    return path[0]


def trace_single_contacts(
    model: FingerModel,
    objs: list[CircleObject],
    *,
    link: int,
    ta_start_nmm: float,
    ta_end_nmm: float,
    sticking: bool,
    step_nmm: float = 1.0,
) -> list[ContactPath]:
    """:func:`trace_single_contact` with ``stop_at_event`` for several objects touching
    ``link`` first at the same T_c (one batched Newton: the same start configuration and
    compliant joints); each path ends at its own first event."""
    return _trace_batch(model, objs, link, ta_start_nmm, ta_end_nmm, sticking, step_nmm)[0]


def _trace_batch(model, objs, link, ta_start, ta_end, sticking, step):
    """(paths, events): each object's path up to its first event, and that event as
    (T_a, what) or None; only the objects still in single contact are stepped on."""
    if ta_end < ta_start:
        raise ModelError(f"end torque {ta_end} below the contact torque {ta_start}")
    sys_ = _OneContact(model, objs, model.link_index(link), sticking, ta_start)
    z = sys_.start()
    nodes, event = [(ta_start, z)], [None] * len(objs)
    n_steps = max(int(np.ceil((ta_end - ta_start) / step - 1e-9)), 0)
    jac = sys_.jacobian(z)
    for ta in np.linspace(ta_start, ta_end, n_steps + 1)[1:]:
        on = np.array([e is None for e in event])
        t_prev, z = nodes[-1][0], nodes[-1][1].copy()
        z[on] += _solve(jac[on], sys_.rhs) * (ta - t_prev)  # the last node's tangent
        jac = sys_.jacobian(z)  # chord iterations: one Jacobian per node
        for _ in range(30):
            err = np.max(np.abs(sys_.residual(z, ta)), axis=1)
            step_on = on & (err >= _TOL_CHORD)
            if not step_on.any():
                break
            z[step_on] -= _solve(jac[step_on], sys_.residual(z, ta)[step_on])
        failed = on & ~(np.max(np.abs(sys_.residual(z, ta)), axis=1) < _TOL_CHORD)
        for b, what in enumerate(sys_.events(z)):
            what = "no convergence" if failed[b] else what
            if on[b] and what:
                event[b] = (float(ta), what)
        nodes.append((float(ta), z))
        if all(event):
            break
    return sys_.paths(nodes, event), event


def _solve(jac: FloatArray, rhs: FloatArray) -> FloatArray:
    """Batched solve: (B, m, m) and (B, m) or (m,) to (B, m)."""
    rhs = np.broadcast_to(rhs, jac.shape[:-1])
    return np.linalg.solve(jac, rhs[..., None])[..., 0]


class _OneContact:
    """The equations of :func:`trace_single_contact` for a batch of B objects, in z = (θ of
    the compliant joints, f_n[, f_t]) per object: residual, Jacobian (the constraint
    Hessians by central differences of their analytic gradients), events and paths."""

    def __init__(self, model, objs, i, sticking, ta_start):
        self.m, self.i = model, i
        self.obj = _Circles(
            np.array([o.center_mm for o in objs], dtype=float)[:, None, :],
            np.array([o.radius_mm for o in objs], dtype=float)[:, None],
        )
        self.th = joint_angles(model, ta_start)
        self.free = np.flatnonzero(~model.elastic | (self.th > 0.0))
        start = np.repeat(self.th[None, None, :], len(objs), axis=0)
        _, s_c, a_c, _, _ = _rolling_geometry(model, start, self.obj, i)
        self.s_c, self.a_c = s_c, a_c  # (B, 1)
        self.nf, self.nc = self.free.size, 2 if sticking else 1
        self.below = np.arange(model.n_joints) <= i
        self.rhs = np.zeros(self.nf + self.nc)
        self.rhs[: self.nf] = model.transmission[self.free]

    def start(self) -> FloatArray:
        z = np.concatenate([self.th[self.free], np.zeros(self.nc)])
        return np.repeat(z[None, :], self.obj.radius_mm.shape[0], axis=0)

    def _theta(self, z: FloatArray, perturb: bool) -> FloatArray:
        nf = self.nf
        k = 2 * nf + 1 if perturb else 1
        theta = np.repeat(np.repeat(self.th[None, None, :], z.shape[0], axis=0), k, axis=1)
        theta[:, :, self.free] = z[:, None, :nf]
        if perturb:
            theta[:, 1 + np.arange(nf), self.free] += _FD_EPS
            theta[:, 1 + nf + np.arange(nf), self.free] -= _FD_EPS
        return theta  # (B, K, n)

    def _parts(self, z: FloatArray, perturb: bool):
        theta = self._theta(z, perturb)
        g, s, a, dg, ds = _rolling_geometry(self.m, theta, self.obj, self.i)
        R = self.obj.radius_mm[..., None]  # (B, 1, 1)
        rows = np.stack([dg, ds - R * self.below][: self.nc])  # (nc, B, K, n): ∇g, ∇h
        grad = -np.einsum("bc,cbkn->bkn", z[:, self.nf :], rows)  # the contact's ∂U/∂θ
        h = s[:, 0] - self.s_c[:, 0] - self.obj.radius_mm[:, 0] * (a[:, 0] - self.a_c[:, 0])
        gaps = np.stack([g[:, 0], h][: self.nc], axis=1)  # (B, nc)
        return theta, rows, grad, gaps

    def residual(self, z: FloatArray, ta: float) -> FloatArray:
        theta, _, grad, gaps = self._parts(z, perturb=False)
        m = self.m
        r = m.stiffness_nmm_per_rad * (theta[:, 0] + m.preload_rad) - ta * m.transmission
        return np.concatenate([(r + grad[:, 0])[:, self.free], gaps], axis=1)

    def jacobian(self, z: FloatArray) -> FloatArray:
        _, rows, grad, _ = self._parts(z, perturb=True)
        nf, nc, free = self.nf, self.nc, self.free
        jac = np.zeros((z.shape[0], nf + nc, nf + nc))
        hess = (grad[:, 1 : 1 + nf] - grad[:, 1 + nf :]) / (2 * _FD_EPS)  # (B, nf, n)
        jac[:, :nf, :nf] = np.diag(self.m.stiffness_nmm_per_rad[free]) + np.swapaxes(
            hess[:, :, free], 1, 2
        )
        jac[:, :nf, nf:] = -np.moveaxis(rows[:, :, 0][..., free], 0, -1)
        jac[:, nf:, :nf] = np.moveaxis(rows[:, :, 0][..., free], 0, 1)
        return jac

    def events(self, z: FloatArray) -> list[str]:
        """Per object, what ended its single contact at z ('' while it holds): the normal
        force turning to a pull, a joint back on its stop, the contact off the link,
        another link touching."""
        m, i = self.m, self.i
        theta = self._theta(z, perturb=False)[:, 0]
        gaps = palmar_gaps(m, theta, _Circles(self.obj.center_mm, self.obj.radius_mm))[0]
        s = _rolling_geometry(
            m, theta, _Circles(self.obj.center_mm[:, 0], self.obj.radius_mm[:, 0]), i
        )[1]
        out = []
        for b in range(z.shape[0]):
            out.append(
                "the normal force turns to a pull" if z[b, self.nf] < -_TOL_EVENT
                else "a joint returns to its stop" if np.any(m.elastic & (theta[b] < -_TOL_EVENT))
                else "the contact runs off the link" if not 0.0 < s[b] < m.link_length_mm[i]
                else "another link touches the object" if np.any(np.delete(gaps[b], i) < 0.0)
                else ""
            )  # fmt: skip
        return out

    def paths(self, nodes, event) -> list[ContactPath]:
        out = []
        for b in range(len(event)):
            keep = [(t, z[b]) for t, z in nodes if event[b] is None or t < event[b][0]]
            out.append(self._path(keep, b))
        return out

    def _path(self, nodes, b: int) -> ContactPath:
        m, i, nf, n = self.m, self.i, self.nf, self.m.n_joints
        theta = np.repeat(self.th[None, :], len(nodes), axis=0)
        force = np.zeros((len(nodes), n))
        for k, (_, z) in enumerate(nodes):
            theta[k, self.free] = z[:nf]
            force[k, i] = z[nf]
        one = _Circles(self.obj.center_mm[b], self.obj.radius_mm[b])
        tangent = np.zeros((len(nodes), n))
        tangent[:, i] = _rolling_geometry(m, theta, one, i)[1]
        in_contact = np.zeros((len(nodes), n), dtype=bool)
        in_contact[:, i] = True
        return ContactPath(
            ta_nmm=np.array([t for t, _ in nodes]),
            theta_rad=theta,
            theta_a_rad=theta @ m.transmission,
            force_n=force,
            tangent_mm=tangent,
            in_contact=in_contact,
            residual=np.zeros(len(nodes)),
        )


# --------------------------------------------------------------------------------------
# The whole quasi-static closing
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class QuasiStaticCurve:
    """θ_a(T_a) of a whole closing, open finger to ``ta_nmm[-1]``, piecewise linear.

    Attributes
    ----------
    ta_nmm : (m,) nodes, increasing from 0.
    theta_a_rad : (m,) actuator angle at the nodes, increasing.
    contact_link : (m,) 1-based link carrying the largest force (0: no contact).
    contact_fraction : (m,) tangent point over link length on that link (NaN: no contact).
    force_n : (m,) largest normal force (0 without contact).
    n_contacts : (m,) number of links touching.
    ta_contact_nmm : torque of first contact (NaN for a closing that never touches).
    """

    ta_nmm: FloatArray
    theta_a_rad: FloatArray
    contact_link: NDArray[np.int64]
    contact_fraction: FloatArray
    force_n: FloatArray
    n_contacts: NDArray[np.int64]
    ta_contact_nmm: float

    def theta_a_at(self, ta_nmm: ArrayLike) -> FloatArray:
        """Quasi-static θ_a (rad) at T_a (N·mm); clamped to the curve's range."""
        return np.interp(np.asarray(ta_nmm, dtype=float), self.ta_nmm, self.theta_a_rad)

    def ta_at(self, theta_a_rad: ArrayLike) -> FloatArray:
        """Inverse: T_a (N·mm) at θ_a (rad); clamped to the curve's range."""
        return np.interp(np.asarray(theta_a_rad, dtype=float), self.theta_a_rad, self.ta_nmm)

    def _node(self, ta_nmm: ArrayLike) -> NDArray[np.int64]:
        k = np.searchsorted(self.ta_nmm, np.asarray(ta_nmm, dtype=float), side="right") - 1
        return np.clip(k, 0, self.ta_nmm.size - 1)

    def link_at(self, ta_nmm: ArrayLike) -> NDArray[np.int64]:
        """1-based contact link at T_a (0: none), from the node at or below T_a."""
        return self.contact_link[self._node(ta_nmm)]

    def fraction_at(self, ta_nmm: ArrayLike) -> FloatArray:
        """Contact position fraction at T_a (NaN: none)."""
        return self.contact_fraction[self._node(ta_nmm)]

    def force_at(self, ta_nmm: ArrayLike) -> FloatArray:
        """Largest contact force (N) at T_a, interpolated."""
        return np.interp(np.asarray(ta_nmm, dtype=float), self.ta_nmm, self.force_n)


def free_curve(model: FingerModel, ta_end_nmm: float) -> QuasiStaticCurve:
    """The no-contact closing (docs/model.md §3) from 0 to ``ta_end_nmm``; exact at its nodes."""
    tb = breakaway_torques(model)
    ta = np.unique(np.concatenate([[0.0, ta_end_nmm], tb[tb < ta_end_nmm]]))
    m = ta.size
    return QuasiStaticCurve(
        ta_nmm=ta,
        theta_a_rad=actuator_angle(model, ta),
        contact_link=np.zeros(m, dtype=np.int64),
        contact_fraction=np.full(m, np.nan),
        force_n=np.zeros(m),
        n_contacts=np.zeros(m, dtype=np.int64),
        ta_contact_nmm=float("nan"),
    )


def closing_curve(
    model: FingerModel,
    obj: CircleObject | None,
    *,
    link: int | None,
    ta_contact_nmm: float | None,
    ta_end_nmm: float,
    step_nmm: float = 0.05,
    stop_on_loss_after_nmm: float | None = None,
) -> tuple[QuasiStaticCurve, ContactPath | None]:
    """The quasi-static closing: the free curve up to T_c, then the contact continuation.

    With ``obj`` None (no contact) the whole curve is the free one. ``ta_end_nmm`` is the
    highest torque the drive will apply; the curve may end below it when the equilibrium is
    lost (see :func:`trace_contact`'s ``stop_on_loss_after_nmm``).
    """
    if obj is None or link is None or ta_contact_nmm is None or ta_contact_nmm >= ta_end_nmm:
        return free_curve(model, ta_end_nmm), None
    free = free_curve(model, ta_contact_nmm)
    path = trace_contact(
        model,
        obj,
        link=link,
        ta_start_nmm=ta_contact_nmm,
        ta_end_nmm=ta_end_nmm,
        step_nmm=step_nmm,
        stop_on_loss_after_nmm=stop_on_loss_after_nmm,
    )
    link_k = path.contact_link
    rows = np.arange(link_k.size)
    s = path.tangent_mm[rows, np.maximum(link_k - 1, 0)]
    frac = np.where(link_k > 0, s / model.link_length_mm[np.maximum(link_k - 1, 0)], np.nan)
    fmax = np.where(path.in_contact, path.force_n, 0.0).max(axis=1)
    # Drop repeated θ_a (events add no new angle) so that the inverse is well defined.
    ta = np.concatenate([free.ta_nmm[:-1], path.ta_nmm])
    tha = np.concatenate([free.theta_a_rad[:-1], path.theta_a_rad])
    keep = np.concatenate([[True], (np.diff(tha) > 0) & (np.diff(ta) > 0)])
    nf = free.ta_nmm.size - 1
    return (
        QuasiStaticCurve(
            ta_nmm=ta[keep],
            theta_a_rad=tha[keep],
            contact_link=np.concatenate([free.contact_link[:-1], link_k])[keep],
            contact_fraction=np.concatenate([free.contact_fraction[:-1], frac])[keep],
            force_n=np.concatenate([np.zeros(nf), fmax])[keep],
            n_contacts=np.concatenate([np.zeros(nf, dtype=np.int64), path.in_contact.sum(axis=1)])[
                keep
            ],
            ta_contact_nmm=float(ta_contact_nmm),
        ),
        path,
    )

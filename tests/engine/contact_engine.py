"""A time-stepping planar finger-object contact engine, independent of softcontact.sim.

It is written from the physics and reads only the pipeline's *parameters*
(``softcontact.config.load_pipeline``): no function of softcontact.model, .sim or .estimate
is called, so it can judge where the estimator leans on our own simulator's quirks.

Physics (units mm, N, N·mm, rad, s):

- **Chain.** Revolute joints from the palm, joint 1 at the origin; the open finger points
  along +y and flexes toward +x. Absolute link angle α_m = Σ_{j≤m} θ_j, link axis
  u_m = (sin α_m, cos α_m), palmar normal n_m = (cos α_m, −sin α_m). Joint m+1 sits at
  p_m + L_m·u_m. The palmar surface is the axis offset by the half thickness h along n_m.
- **Joints.** Elastic joints: torque −k_j(θ_j + θ_j0) from a preloaded spring and a stiff
  penalty stop k_stop·max(0, −θ_j) (θ_j ≥ 0 up to k·θ0/k_stop ≈ 1e-5 rad). Flexures:
  −k_j·θ_j with k_j = E·I/d, I = w·t³/12, no preload, no stop. Kelvin–Voigt damping
  −τ·k_j·θ̇_j per joint (τ = 0: quasi-static). Tendon: X_j·T_a with X_j = r_j/r_1, and
  θ_a = Σ X_j θ_j. No inertia (the finger is overdamped or quasi-static).
- **Object.** A rigid circle (centre c, radius R) fixed in the palm frame. Every link's
  palmar surface segment gets a penalty normal force f_n = k_pen·δ, δ the penetration of
  the circle past the closest surface point, along the line to the centre. Coulomb
  friction with stick and slip: on first touch a tangential anchor ties the link's
  material point to a point fixed on the object by a spring k_t along the link; when
  |k_t·stretch| exceeds μ·f_n the contact slips with force μ·f_n against the slip, and
  the anchor is moved so that the spring sits on the cone's edge.
- **Integration.** Backward Euler on the joint angles: each step solves
  X·T_a − K(θ + θ0) + stop(θ) − (τK/Δt)(θ − θ_prev) + Jᵀf(θ) = 0 by Newton's method
  (finite-difference Jacobian, evaluated in one batched call; backtracking), so a stiff
  penalty is stable at any step. A free finger is solved in closed form per joint.
  The friction state is updated once per step by a stick trial and a slip re-solve.
- **Drives.** A torque (current) ramp up, hold, ramp down; a constant-speed position
  servo on θ_a whose torque is the equilibrium's (the servo is stiff), stalling at the
  current limit, hold, opening back to rest.
- **Sensor.** i = T_a/G + i_f·sgn(θ̇_a) + noise, rounded to the ADC step, with
  G = N·η·k_M·r_1/r_s; the motor angle φ = θ_a·N·r_1/r_s + φ_0 rounded to the encoder
  counts.

Penalty compliance (why the measured K_c reads low). Linearise at first contact with the
joint compliance C (1/k_j, 0 on a stop) and the normal moment-arm row Γ of the contact:
K·dθ = X·dT_a − Γ·df and df = k_pen·Γᵀdθ. Eliminating df,

    1/K_pen = XᵀCX − (XᵀCΓ)² / (ΓᵀCΓ + 1/k_pen)
            ≈ 1/K_c + (df/dT_a)² / k_pen,        df/dT_a = ΓᵀCX / ΓᵀCΓ,

the series compliance of the penalty spring seen through the contact's force rate (its
stored energy f²/2k_pen). With k_pen = 100 N/mm this lowers K_c by 0.1–0.3 % on the
nominal finger (``test_contact_engine`` holds the measured deficit to this formula).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from softcontact.config import PipelineConfig, load_pipeline

#: Default penalty normal stiffness (N/mm) and tangential anchor stiffness (N/mm).
K_PEN = 100.0
K_TAN = 100.0
#: Penalty stiffness of the elastic joints' stops (N·mm/rad).
K_STOP = 1e6
#: |θ̇_a| (rad/s) below which the motor is at rest: the friction current has no sign.
REST_VELOCITY = 2e-3


@dataclass(frozen=True)
class Finger:
    """The true finger: link lengths L, transmission X, stiffness k, preload θ0 (per joint),
    which joints are elastic (preload and stop), half thickness h, lag τ and the actuator
    gain G (N·mm of T_a per A)."""

    L: np.ndarray
    X: np.ndarray
    k: np.ndarray
    th0: np.ndarray
    elastic: np.ndarray
    phalanx: tuple[str, ...]
    h: float
    tau: float = 0.0
    gain: float = 1.0
    motor_ratio: float = 1.0

    @classmethod
    def from_pipeline(cls, cfg: PipelineConfig | None = None, *, tau: float = 0.0) -> Finger:
        """The nominal finger of a pipeline (flexure stiffness E·(w·t³/12)/d from its fields)."""
        cfg = cfg or load_pipeline()
        J = cfg.finger.joints
        k = []
        for j in J:
            if j.stiffness_nmm_per_rad is not None:
                k.append(j.stiffness_nmm_per_rad)
            else:
                k.append(
                    j.youngs_modulus_mpa
                    * j.width_mm
                    * j.thickness_mm**3
                    / 12.0
                    / j.flexure_length_mm
                )
        r = np.array([j.moment_arm_mm for j in J])
        a = cfg.actuator
        return cls(
            L=np.array([j.link_length_mm for j in J]),
            X=r / r[0],
            k=np.array(k, dtype=float),
            th0=np.array([j.preload_rad for j in J]),
            elastic=np.array([j.kind == "elastic" for j in J]),
            phalanx=tuple(j.phalanx for j in J),
            h=cfg.finger.half_thickness_mm,
            tau=tau,
            gain=a.gear_ratio
            * a.efficiency
            * a.torque_constant_mnm_per_a
            * r[0]
            / a.spool_radius_mm,
            motor_ratio=a.gear_ratio * r[0] / a.spool_radius_mm,
        )

    def drawn(self, spread: float, rng: np.random.Generator) -> Finger:
        """A real finger around this one: every stiffness and every elastic preload times
        an independent U(1 − spread, 1 + spread)."""
        ks = rng.uniform(1 - spread, 1 + spread, self.k.size)
        ps = rng.uniform(1 - spread, 1 + spread, self.k.size)
        return replace(self, k=self.k * ks, th0=np.where(self.elastic, self.th0 * ps, 0.0))

    @property
    def n(self) -> int:
        return self.k.size

    def free_static(self, ta: np.ndarray) -> np.ndarray:
        """(m, n) quasi-static free angles at torques ``ta`` (stops as penalties)."""
        num = self.X * np.asarray(ta, float)[:, None] - self.k * self.th0
        th = num / self.k
        return np.where(self.elastic & (th < 0), num / (self.k + K_STOP), th)


def kinematics(f: Finger, th: np.ndarray):
    """Joint positions p, link axes u and palmar normals n, each (B, n, 2), for θ (B, n)."""
    alpha = np.cumsum(th, axis=-1)
    s, c = np.sin(alpha), np.cos(alpha)
    u = np.stack([s, c], axis=-1)
    nv = np.stack([c, -s], axis=-1)
    seg = f.L[:, None] * u
    p = np.cumsum(seg, axis=-2) - seg
    return p, u, nv


@dataclass
class Friction:
    """Per-link contact state: mode 0 free/frictionless, 1 stick (anchor spring), 2 slip
    (force μ·f_n against ``sigma``); the anchor's material coordinate s_a along the link and
    its fixed point w_a on the object."""

    mode: np.ndarray
    s_a: np.ndarray
    w_a: np.ndarray
    sigma: np.ndarray

    @classmethod
    def none(cls, n: int) -> Friction:
        return cls(np.zeros(n, int), np.zeros(n), np.zeros((n, 2)), np.zeros(n))

    def copy(self) -> Friction:
        return Friction(self.mode.copy(), self.s_a.copy(), self.w_a.copy(), self.sigma.copy())


@dataclass
class Contact:
    """Contact quantities of a batch of configurations, each (B, n): penetration, normal
    force, surface coordinate of the closest point, anchor stretch, gap, the generalised
    contact torques Q (B, n) the forces exert on the joints, and (B, n, 2) the closest
    surface points q and the link axes u."""

    pen: np.ndarray
    fn: np.ndarray
    s: np.ndarray
    stretch: np.ndarray
    gap: np.ndarray
    Q: np.ndarray
    q: np.ndarray
    u: np.ndarray


def _moments(F: np.ndarray, a: np.ndarray) -> np.ndarray:
    """F·perp(a), perp(a) = (a_y, −a_x): the generalised force of F at a about the origin
    for a clockwise (+x-ward) rotation."""
    return F[..., 0] * a[..., 1] - F[..., 1] * a[..., 0]


@dataclass
class Engine:
    """A finger, an object (centre, radius; None: free) and the contact law."""

    finger: Finger
    center: np.ndarray | None = None
    radius: float = 0.0
    mu: float = 0.0
    k_pen: float = K_PEN
    k_tan: float = K_TAN

    def contact(self, th: np.ndarray, fr: Friction) -> Contact:
        """Penalty normal and anchor/slip friction forces for θ (B, n) and their joint torques
        Q_j = Σ_{m≥j} F_m·perp(a_m − p_j), a_m the point of application and
        perp(a) = (a_y, −a_x) the displacement per unit (+x-ward) rotation about the origin.
        Written in x/y components (this is the engine's inner loop)."""
        f = self.finger
        alpha = np.cumsum(th, axis=-1)
        ux, uy = np.sin(alpha), np.cos(alpha)  # link axis; palmar normal (uy, -ux)
        px = np.cumsum(f.L * ux, axis=-1) - f.L * ux
        py = np.cumsum(f.L * uy, axis=-1) - f.L * uy
        rx, ry = self.center[0] - px, self.center[1] - py
        s = np.clip(rx * ux + ry * uy, 0.0, f.L)
        qx, qy = px + s * ux + f.h * uy, py + s * uy - f.h * ux
        dx, dy = self.center[0] - qx, self.center[1] - qy
        dist = np.maximum(np.sqrt(dx * dx + dy * dy), 1e-12)
        palmar = rx * uy - ry * ux > f.h
        gap = np.where(palmar, dist - self.radius, np.inf)
        pen = np.maximum(0.0, -gap)
        fn = self.k_pen * pen
        Fx, Fy = -fn * dx / dist, -fn * dy / dist
        M = Fx * qy - Fy * qx
        stretch = np.zeros_like(th)
        if fr.mode.any():
            Px, Py = px + fr.s_a * ux + f.h * uy, py + fr.s_a * uy - f.h * ux
            stretch = (Px - fr.w_a[:, 0]) * ux + (Py - fr.w_a[:, 1]) * uy
            ft = np.where(fr.mode == 1, -self.k_tan * stretch, 0.0)
            ft = np.where(fr.mode == 2, -self.mu * fn * fr.sigma, ft)
            ax, ay = np.where(fr.mode == 1, Px, qx), np.where(fr.mode == 1, Py, qy)
            Fx, Fy = Fx + ft * ux, Fy + ft * uy
            M = M + ft * (ux * ay - uy * ax)
        Mc = np.cumsum(M[..., ::-1], axis=-1)[..., ::-1]
        Sx = np.cumsum(Fx[..., ::-1], axis=-1)[..., ::-1]
        Sy = np.cumsum(Fy[..., ::-1], axis=-1)[..., ::-1]
        Q = Mc - (Sx * py - Sy * px)
        q, u = np.stack([qx, qy], axis=-1), np.stack([ux, uy], axis=-1)
        return Contact(pen, fn, s, stretch, gap, Q, q, u)

    def residual(self, th, ta, th_prev, dt, fr):
        """Joint torque balance (B, n) of the backward-Euler step (see the module doc)."""
        f = self.finger
        r = f.X * np.asarray(ta)[..., None] - f.k * (th + f.th0)
        r = r + np.where(f.elastic, K_STOP * np.maximum(0.0, -th), 0.0)
        if f.tau > 0:
            r = r - (f.tau * f.k / dt) * (th - th_prev)
        if self.center is not None:
            r = r + self.contact(th, fr).Q
        return r

    def free_step(self, th_prev, dt, ta=None, cmd=None):
        """Closed-form step of the free finger: per joint (X_j T − k_j θ0_j + a_j θp_j)/(k_j +
        a_j [+ k_stop]), a = τk/Δt; with a position command, the T whose θ_a is ``cmd``
        (θ_a(T) is piecewise linear: exact by interpolation between its breakpoints)."""
        f = self.finger
        a = f.tau * f.k / dt if f.tau > 0 else np.zeros(f.n)

        def theta(T):
            num = f.X * np.asarray(T, float)[..., None] - f.k * f.th0 + a * th_prev
            stop = f.elastic & (num < 0)
            return num / (f.k + a + np.where(stop, K_STOP, 0.0))

        if cmd is not None:
            bp = (f.k * f.th0 - a * th_prev) / f.X
            grid = np.sort(np.concatenate([bp, [-1e4, 1e4]]))
            ta = float(np.interp(cmd, theta(grid) @ f.X, grid))
        return theta(np.array([ta]))[0], ta

    def _newton(self, z, fun, tol=1e-8, max_iter=40):
        """Solve fun(Z) = 0 (batched, Z (B, m)) from z by Newton with a forward-difference
        Jacobian (the point and its m perturbations in one call). A step is halved only
        where it makes the residual a thousand times worse: crossing a penalty's kink the
        residual may rise on the way to the root."""
        m = z.size
        eps = 1e-10
        E = np.vstack([np.zeros(m), eps * np.eye(m)])
        F = fun(z[None] + E)
        nr = np.max(np.abs(F[0]))
        for _ in range(max_iter):
            if nr < tol:
                return z
            dz = np.linalg.solve((F[1:] - F[0]).T / eps, -F[0])
            lam = 1.0
            while True:
                zn = z + lam * dz
                Fn = fun(zn[None] + E)
                nn = np.max(np.abs(Fn[0]))
                if nn < 1e3 * nr + 1.0 or lam < 1e-3:
                    break
                lam *= 0.5
            z, F, nr = zn, Fn, nn
            if np.max(np.abs(lam * dz)) < 1e-12:
                return z
        return z

    def solve(self, th_prev, dt, fr, ta=None, cmd=None, guess=None):
        """θ (and T_a) of one step at torque ``ta`` or position command ``cmd``."""
        th, T = self.free_step(th_prev, dt, ta=ta, cmd=cmd)
        if self.center is None:
            return th, T
        if not (fr.mode > 0).any():
            gaps = self.contact(np.stack([th, th_prev]), fr).gap
            if np.all(gaps > 0):  # free now and before: no pass-through within a step
                return th, T
        z0, T0 = (th, T) if guess is None else guess
        X = self.finger.X
        if cmd is None:
            th = self._newton(z0, lambda Z: self.residual(Z, ta, th_prev, dt, fr))
            return th, ta

        def fun(Z):
            r = self.residual(Z[:, :-1], Z[:, -1], th_prev, dt, fr)
            return np.concatenate([r, (Z[:, :-1] @ X - cmd)[:, None]], axis=1)

        z = self._newton(np.append(z0, T0), fun)
        return z[:-1], float(z[-1])

    def _drive_solve(self, th_prev, dt, fr, ta, cmd, ta_limit, guess):
        """The step's solve under the drive: torque, or position within the current limit
        (T_a above the limit: torque-driven at the limit, stalled; below 0: a slack tendon)."""
        if cmd is None:
            th, T = self.solve(th_prev, dt, fr, ta=ta, guess=guess)
            return th, T, False
        th, T = self.solve(th_prev, dt, fr, cmd=cmd, guess=guess)
        if ta_limit < T or T < 0:
            lim = ta_limit if T > 0 else 0.0
            th, T = self.solve(th_prev, dt, fr, ta=lim, guess=(th, lim))
            return th, T, lim > 0
        return th, T, False

    def step(self, th_prev, dt, fr, *, ta=None, cmd=None, ta_limit=np.inf, guess=None, far=False):
        """One backward-Euler step with the friction update: a stick trial (a contact new in
        this step anchored where it began, the closest points at the step's start);
        contacts whose anchor force exceeds μ·f_n slip (re-solved with the cone-edge
        force). Returns θ, T_a, the new friction state, whether the servo stalled, and the
        step's Contact (None when ``far``: the caller knows the object cannot be reached)."""
        args = (ta, cmd, ta_limit)
        if far or self.center is None:
            th, T = self.free_step(th_prev, dt, ta=ta, cmd=cmd)
            if cmd is not None and (ta_limit < T or T < 0):
                th, T = self.free_step(th_prev, dt, ta=ta_limit if T > 0 else 0.0)
                return th, T, fr, T > 0, None
            return th, T, fr, False, None
        th, T, stalled = self._drive_solve(th_prev, dt, fr, *args, guess)
        c = self.contact(th[None], fr)
        fresh = (c.pen[0] > 0) & (fr.mode == 0) & (self.mu > 0)
        if fresh.any():  # a touch in this step sticks from where it began (the step's start)
            cp = self.contact(th_prev[None], fr)
            d = self.center - cp.q[0]
            w = self.center - self.radius * d / np.linalg.norm(d, axis=1)[:, None]
            fr = fr.copy()
            fr.mode[fresh], fr.s_a[fresh], fr.w_a[fresh] = 1, cp.s[0][fresh], w[fresh]
            th, T, stalled = self._drive_solve(th_prev, dt, fr, *args, (th, T))
            c = self.contact(th[None], fr)
        slip = (fr.mode == 1) & (self.k_tan * np.abs(c.stretch[0]) > self.mu * c.fn[0])
        if slip.any():
            fr = fr.copy()
            fr.mode[slip] = 2
            fr.sigma[slip] = np.sign(c.stretch[0][slip])
            th, T, stalled = self._drive_solve(th_prev, dt, fr, *args, (th, T))
            c = self.contact(th[None], fr)
        return th, T, self._update_friction(c, fr), stalled, c

    def _update_friction(self, c: Contact, fr: Friction) -> Friction:
        """Anchors after a step: new touches stick where they touched (zero stretch, μ > 0),
        slipping contacts re-anchor at the cone's edge, lost contacts are dropped."""
        new = fr.copy()
        touching = c.pen[0] > 0
        P, u = c.q[0], c.u[0]
        fresh = touching & (fr.mode == 0) & (self.mu > 0)
        slip = touching & (fr.mode == 2)
        shift = np.where(slip, fr.sigma * self.mu * c.fn[0] / self.k_tan, 0.0)
        reset = fresh | slip
        new.s_a[reset] = c.s[0][reset]
        new.w_a[reset] = (P - shift[:, None] * u)[reset]
        new.mode[reset] = 1
        new.mode[~touching] = 0
        return new


# --------------------------------------------------------------------------------------
# drives
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Drive:
    """A closing with its opening. ``ramp``: T_a at ``rate`` (N·mm/s) up to ``final_ta``,
    held ``hold_s``, down at ``open_factor`` × the rate. ``servo``: θ_a at ``speed`` (rad/s)
    up to ``theta_top`` or a stall at ``ta_limit`` (N·mm), held, back at ``open_factor`` ×
    the speed. Both start and end with ``rest_s`` at rest."""

    kind: str = "ramp"
    rest_s: float = 0.5
    hold_s: float = 0.5
    rate: float = 4.0
    final_ta: float = 23.0
    speed: float = 0.4
    theta_top: float = 2.2
    ta_limit: float = 26.77
    open_factor: float = 2.0


@dataclass
class Trace:
    """Engine output per step: time, T_a, θ_a, the smallest gap, and per link (k, n) the
    penetration, contact coordinate s, friction mode after the step and whether the
    contact slipped in it (its anchor moved)."""

    t: np.ndarray
    ta: np.ndarray
    theta_a: np.ndarray
    pen: np.ndarray
    s: np.ndarray
    mode: np.ndarray
    gap: np.ndarray
    slipped: np.ndarray


def _ramp_schedule(d: Drive, dt: float) -> np.ndarray:
    """T_a per step of the ramp drive (rest, up, hold, down, rest)."""
    t_up = d.final_ta / d.rate
    t_dn = t_up / d.open_factor
    t = np.arange(0.0, 2 * d.rest_s + t_up + d.hold_s + t_dn + dt / 2, dt)
    s = t - d.rest_s
    up = np.clip(s * d.rate, 0.0, d.final_ta)
    down = d.final_ta - (s - t_up - d.hold_s) * d.rate * d.open_factor
    return np.clip(np.where(s > t_up + d.hold_s, down, up), 0.0, None)


def run(engine: Engine, drive: Drive, fs: float = 1000.0) -> Trace:
    """Step the engine through a drive at ``fs`` (one backward-Euler step per sample).

    Far from the object the free closed form is used: after each contact check the
    clearance (smallest gap) is known, and no point of the finger moves more than
    Σ|Δθ_j|·(L_total + h) in a step, so the check is repeated only once that bound has
    used up the clearance."""
    f = engine.finger
    dt = 1.0 / fs
    reach = f.L.sum() + f.h
    th = f.free_static(np.zeros(1))[0]
    fr = Friction.none(f.n)
    T, clearance = 0.0, -1.0
    rec: list[tuple] = []
    if drive.kind == "ramp":
        inputs = ({"ta": x} for x in _ramp_schedule(drive, dt))
    else:
        inputs = _servo_commands(drive, dt, rec)
    zero = np.zeros(f.n)
    for inp in inputs:
        far = clearance > 0.05 and not fr.mode.any()
        old = fr
        th_new, T, fr, stalled, c = engine.step(
            th, dt, fr, guess=(th, T), ta_limit=drive.ta_limit, far=far, **inp
        )
        if far:
            clearance -= np.abs(th_new - th).sum() * reach
            pen, s, gap = zero, zero, np.inf
        elif c is not None:
            pen, s, gap = c.pen[0], c.s[0], float(np.min(c.gap[0]))
            clearance = gap
        else:
            pen, s, gap, clearance = zero, zero, np.inf, np.inf
        th = th_new
        slipped = (fr.mode == 1) & (old.mode == 1) & np.any(fr.w_a != old.w_a, axis=1)
        rec.append((T, th @ f.X, stalled, fr.mode.copy(), pen, s, gap, slipped))
    return _trace(rec, dt, f.n)


def _trace(rec, dt, n) -> Trace:
    k = len(rec)
    return Trace(
        t=np.arange(k) * dt,
        ta=np.array([r[0] for r in rec]),
        theta_a=np.array([r[1] for r in rec]),
        mode=np.array([r[3] for r in rec]).reshape(k, n),
        pen=np.array([r[4] for r in rec]).reshape(k, n),
        s=np.array([r[5] for r in rec]).reshape(k, n),
        gap=np.array([r[6] for r in rec]),
        slipped=np.array([r[7] for r in rec]).reshape(k, n),
    )


def _servo_commands(d: Drive, dt: float, rec: list):
    """Position commands of the servo: rest, close until ``theta_top`` or a stall (the
    command then freezes at the reached θ_a), hold, open, rest. Reads the last step's
    record (θ_a, stalled) from ``rec``."""
    for _ in range(round(d.rest_s / dt)):
        yield {"cmd": 0.0}
    cmd = 0.0
    while cmd < d.theta_top:
        cmd = min(cmd + d.speed * dt, d.theta_top)
        yield {"cmd": cmd}
        if rec[-1][2]:
            cmd = float(rec[-1][1])
            break
    for _ in range(round(d.hold_s / dt)):
        yield {"cmd": cmd}
    while cmd > 0:
        cmd = max(cmd - d.speed * d.open_factor * dt, 0.0)
        yield {"cmd": cmd}
    for _ in range(round(d.rest_s / dt)):
        yield {"cmd": 0.0}


# --------------------------------------------------------------------------------------
# placing the object, the engine's own K at contact
# --------------------------------------------------------------------------------------


def place_object(f: Finger, link: int, fraction: float, ta_contact: float, radius: float):
    """Centre of a circle of ``radius`` tangent to link ``link``'s (1-based) palmar surface at
    ``fraction`` of its length in the free configuration at ``ta_contact``; None when the
    finger would touch it earlier or elsewhere (any link's axis within R + h of the centre
    before 0.3 N·mm short of ``ta_contact``, another link within 0.2 mm at it)."""
    i = link - 1
    th = f.free_static(np.array([ta_contact]))
    p, u, nv = kinematics(f, th)
    q = p[0, i] + fraction * f.L[i] * u[0, i] + f.h * nv[0, i]
    center = q + radius * nv[0, i]
    grid = np.linspace(0.0, ta_contact, 400)
    p, u, nv = kinematics(f, f.free_static(grid))
    rel = center - p
    s = np.clip((rel * u).sum(-1), 0.0, f.L)
    axis = np.hypot(*np.moveaxis(rel - s[..., None] * u, -1, 0)) - radius - f.h
    early = grid < ta_contact - 0.3
    if np.any(axis[early] < 0):
        return None
    others = np.delete(axis[-1], i)
    return None if np.any(others < 0.2) else center


def engine_path(engine: Engine, ta_contact: float, span: float, step: float = 0.05):
    """The engine's own quasi-static path after contact (no lag): T_a from one ``step``
    before ``ta_contact`` to ``span`` N·mm after it, and θ_a there; the continuation
    carries the friction state."""
    eng = replace(engine, finger=replace(engine.finger, tau=0.0))
    f = eng.finger
    fr = Friction.none(f.n)
    th = f.free_static(np.array([ta_contact - step]))[0]
    tas = ta_contact + np.arange(-step, span + step / 2, step)
    ths = []
    for T in tas:
        th, _, fr, _, _ = eng.step(th, 1.0, fr, ta=T, guess=(th, T))
        ths.append(th @ f.X)
    return tas, np.array(ths)


def engine_loop(engine: Engine, ta_contact: float, span: float, step: float = 0.05):
    """The engine's quasi-static closing past contact by ``span`` N·mm and its opening back
    to below contact, carrying the friction state: (T_a, θ_a) up, then (T_a, θ_a) down."""
    eng = replace(engine, finger=replace(engine.finger, tau=0.0))
    f = eng.finger
    fr = Friction.none(f.n)
    th = f.free_static(np.array([ta_contact - step]))[0]
    up = ta_contact + np.arange(-step, span + step / 2, step)
    down = up[::-1][1:]
    ths = []
    for T in np.concatenate([up, down]):
        th, _, fr, _, _ = eng.step(th, 1.0, fr, ta=T, guess=(th, T))
        ths.append(th @ f.X)
    ths = np.array(ths)
    return (up, ths[: up.size]), (down, ths[up.size :])


def engine_kc(engine: Engine, ta_contact: float, span: float = 1.5, step: float = 0.05):
    """The engine's own quasi-static dT_a/dθ_a after contact (no lag): the secant over
    ``span`` N·mm from ``ta_contact`` and the tangent over its first ``step``."""
    _, ths = engine_path(engine, ta_contact, span, step)
    return span / (ths[-1] - ths[1]), step / (ths[2] - ths[1])


# --------------------------------------------------------------------------------------
# sensor, closings, corpora
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Sensor:
    """Motor current and encoder: i = T_a/G + i_f·sgn(θ̇_a) + N(0, noise²), rounded to
    ``adc_a``; φ = θ_a·N·r_1/r_s + φ_0 rounded to ``counts_per_rev``."""

    friction_a: float = 0.027
    noise_a: float = 0.002
    adc_a: float = 0.001
    counts_per_rev: float = 3000.0

    def read(self, f: Finger, tr: Trace, rng: np.random.Generator):
        """(current A, motor position rad) of a trace; the zero and the clock are arbitrary."""
        v = np.gradient(tr.theta_a, tr.t)
        sgn = np.where(v > REST_VELOCITY, 1.0, np.where(v < -REST_VELOCITY, -1.0, 0.0))
        cur = tr.ta / f.gain + self.friction_a * sgn + rng.normal(0.0, self.noise_a, tr.t.size)
        if self.adc_a > 0:
            cur = np.round(cur / self.adc_a) * self.adc_a
        q = 2 * np.pi / self.counts_per_rev
        phi = tr.theta_a * f.motor_ratio + rng.uniform(-50.0, 50.0)
        return cur, np.round(phi / q) * q


def write_log(path, t, cur, pos) -> None:
    """CSV as docs/formats.md: time_s, current_a, position_rad."""
    body = "\n".join(f"{a:.6f},{b:.6f},{c:.8f}" for a, b, c in zip(t, cur, pos, strict=True))
    path.write_text("time_s,current_a,position_rad\n" + body + "\n")


@dataclass(frozen=True)
class Effects:
    """Effect sizes of a corpus: lag τ (s), current noise SD (A), contact μ, friction current
    spread per closing (i_f·U(1 ± x)), spring/preload spread of the real finger (±x)."""

    lag_s: float = 0.0
    noise_a: float = 0.002
    mu: float = 0.0
    friction_spread: float = 0.0
    finger_spread: float = 0.0


@dataclass(frozen=True)
class ClosingSpec:
    """One closing: log id, drive, and the object (link 0: none)."""

    log_id: str
    drive: str
    link: int = 0
    fraction: float = 0.0
    ta_contact: float = 0.0
    radius: float = 0.0
    seed: int = 0


def draw_specs(
    f: Finger, n: int, rng: np.random.Generator, p_none: float = 0.15, links: tuple = ()
):
    """``n`` closings: drives alternating ramp/servo; contacts on links 1–n (uniform; or on
    ``links``) at fractions 0.1–0.9, radii 4–25 mm, contact torques 14–20 N·mm (redrawn
    until the object is first touched there), or no contact with probability ``p_none``."""
    specs = []
    for k in range(n):
        drive = ("ramp", "servo")[k % 2]
        seed = int(rng.integers(2**31))
        if rng.random() < p_none:
            specs.append(ClosingSpec(f"e{k:03d}", drive, seed=seed))
            continue
        while True:
            link = int(rng.choice(links)) if links else int(rng.integers(1, f.n + 1))
            fr, R, T = rng.uniform(0.1, 0.9), rng.uniform(4.0, 25.0), rng.uniform(14.0, 20.0)
            if place_object(f, link, fr, T, R) is not None:
                break
        specs.append(ClosingSpec(f"e{k:03d}", drive, link, fr, T, R, seed))
    return specs


def first_contact(tr: Trace, f: Finger, mu: float) -> dict | None:
    """The engine's first contact: link, fraction, instant, T_a and θ_a (the gap's zero
    crossing interpolated between steps) and the mode: ``sliding`` where the contact's
    anchor moved in most steps of its first 300 (or μ = 0), else ``sticking``."""
    touching = tr.pen.max(axis=1) > 0
    if not touching.any():
        return None
    k = int(np.argmax(touching))
    i = int(np.argmax(tr.pen[k]))
    g0, g1 = tr.gap[k - 1], tr.gap[k]
    w = g0 / (g0 - g1) if np.isfinite(g0) and g0 > g1 else 1.0
    lerp = lambda a: float(a[k - 1] + w * (a[k] - a[k - 1]))  # noqa: E731
    held = tr.pen[k : k + 300, i] > 0
    slid = tr.slipped[k : k + 300, i][held]
    sliding = mu <= 0 or slid.size == 0 or slid.mean() > 0.5
    return {
        "link": i + 1,
        "fraction": float(tr.s[k, i] / f.L[i]),
        "t": lerp(tr.t),
        "ta": lerp(tr.ta),
        "theta_a": lerp(tr.theta_a),
        "mode": "sliding" if sliding else "sticking",
    }


def simulate_closing(spec: ClosingSpec, f: Finger, fx: Effects, logs_dir, cfg=None) -> dict:
    """Run one closing through the engine, write its CSV log; returns its truth row."""
    cfg = cfg or load_pipeline()
    rng = np.random.default_rng(spec.seed)
    a = cfg.actuator
    i_f = a.friction_current_a * rng.uniform(1 - fx.friction_spread, 1 + fx.friction_spread)
    center = None
    if spec.link:
        center = place_object(f, spec.link, spec.fraction, spec.ta_contact, spec.radius)
    eng = Engine(f, center, spec.radius, mu=fx.mu)
    theta_top = float(f.free_static(np.array([cfg.simulate.final_ta_nmm]))[0] @ f.X)
    drive = Drive(
        kind=spec.drive,
        theta_top=theta_top,
        ta_limit=f.gain * (a.current_limit_a - i_f),
        final_ta=cfg.simulate.final_ta_nmm,
    )
    tr = run(eng, drive, cfg.simulate.sample_rate_hz)
    sensor = Sensor(i_f, fx.noise_a, cfg.simulate.adc_step_a, a.counts_per_rev)
    cur, pos = sensor.read(f, tr, rng)
    t0 = float(rng.uniform(10.0, 5000.0))
    write_log(logs_dir / f"{spec.log_id}.csv", tr.t + t0, cur, pos)
    fc = first_contact(tr, f, fx.mu) if center is not None else None
    row = {"log_id": spec.log_id, "finger": cfg.finger.name, "drive": spec.drive}
    row.update(contact=fc is not None, friction_current_a=i_f, t0_s=t0)
    if fc is None:
        return row
    kc_sec, kc_tan = engine_kc(eng, spec.ta_contact)
    row.update(
        link=fc["link"],
        position_fraction=fc["fraction"],
        t_contact_s=fc["t"] + t0,
        ta_contact_nmm=fc["ta"],
        ta_contact_static_nmm=spec.ta_contact,
        theta_a_contact_rad=fc["theta_a"],
        contact_mode=fc["mode"],
        planned_link=spec.link,
        planned_fraction=spec.fraction,
        radius_mm=spec.radius,
        object_x_mm=float(center[0]),
        object_y_mm=float(center[1]),
        kc_engine_nmm_per_rad=kc_sec,
        kc_engine_tangent_nmm_per_rad=kc_tan,
    )
    return row


def true_pipeline_text(cfg: PipelineConfig, nominal: Finger, true: Finger, lag_s: float) -> str:
    """The pipeline file with the real finger's springs, preloads and lag written in (a
    flexure's stiffness through its Young's modulus): for scoring the estimator alone."""
    import re
    from pathlib import Path

    lines, j = [], -1
    for line in Path(cfg.source).read_text().splitlines():
        if line.strip() == "[[finger.joints]]":
            j += 1
        scale = true.k[j] / nominal.k[j] if j >= 0 else 1.0
        new = {"stiffness_nmm_per_rad": scale, "youngs_modulus_mpa": scale, "preload_rad": None}
        for key, factor in new.items():
            m = re.match(rf"^{key}\s*=\s*([-+0-9.eE]+)(.*)$", line)
            if m and j >= 0:
                v = true.th0[j] if factor is None else float(m.group(1)) * factor
                line = f"{key} = {v:.9g}{m.group(2)}"
        m = re.match(r"^lag_time_constant_s\s*=\s*([-+0-9.eE]+)(.*)$", line)
        if m:
            line = f"lag_time_constant_s = {lag_s:.9g}{m.group(2)}"
        lines.append(line)
    return "\n".join(lines) + "\n"


LABEL_COLUMNS = ("log_id", "finger", "contact", "link", "phalanx", "position_fraction",
                 "dip_position")  # fmt: skip
TRUTH_COLUMNS = (*LABEL_COLUMNS, "drive", "t_contact_s", "ta_contact_nmm",
                 "ta_contact_static_nmm", "theta_a_contact_rad", "contact_mode", "planned_link",
                 "planned_fraction", "radius_mm", "object_x_mm", "object_y_mm",
                 "kc_engine_nmm_per_rad", "kc_engine_tangent_nmm_per_rad",
                 "friction_current_a", "t0_s")  # fmt: skip


def _labelled(row: dict, f: Finger, boundary: float) -> dict:
    """A truth row with its label columns (phalanx, DIP position)."""
    out = dict(row)
    out["contact"] = "true" if row["contact"] else "false"
    if row["contact"]:
        ph = f.phalanx[row["link"] - 1]
        out["phalanx"] = ph
        dip = ph == "DIP" and row["link"] == f.n
        out["dip_position"] = ("A" if row["position_fraction"] < boundary else "B") if dip else ""
    else:
        out["phalanx"] = "none"
    return out


def _write_rows(path, columns, rows) -> None:
    def cell(v):
        if v is None or v == "":
            return ""
        return f"{v:.9g}" if isinstance(v, float | np.floating) else str(v)

    text = [",".join(columns)] + [",".join(cell(r.get(c)) for c in columns) for r in rows]
    path.write_text("\n".join(text) + "\n")


def _closing_job(args):
    spec, f, fx, logs = args
    return simulate_closing(spec, f, fx, logs)


def write_corpus(out, n: int, seed: int, fx: Effects, workers: int = 2, links: tuple = ()) -> None:
    """A corpus from the engine: ``logs/*.csv``, ``labels.csv``, ``truth.csv``,
    ``true_pipeline.toml`` and one free ramp closing with its opening,
    ``calibration/free_000.csv``, all of one real finger drawn around the nominal. With
    ``links``, every closing touches one of them (no closing without contact)."""
    from concurrent.futures import ProcessPoolExecutor
    from pathlib import Path

    out = Path(out)
    cfg = load_pipeline()
    rng = np.random.default_rng(seed)
    nominal = Finger.from_pipeline(cfg, tau=fx.lag_s)
    f = nominal.drawn(fx.finger_spread, rng) if fx.finger_spread > 0 else nominal
    specs = draw_specs(f, n, rng, links=links, p_none=0.0 if links else 0.15)
    free = ClosingSpec("free_000", "ramp", seed=int(rng.integers(2**31)))
    for d in ("logs", "calibration"):
        (out / d).mkdir(parents=True, exist_ok=True)
    jobs = [(s, f, fx, out / "logs") for s in specs] + [(free, f, fx, out / "calibration")]
    if workers > 1:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            rows = list(pool.map(_closing_job, jobs))
    else:
        rows = [_closing_job(j) for j in jobs]
    rows = [_labelled(r, f, cfg.estimate.dip_ab_boundary) for r in rows[:-1]]
    _write_rows(out / "labels.csv", LABEL_COLUMNS, rows)
    _write_rows(out / "truth.csv", TRUTH_COLUMNS, rows)
    (out / "true_pipeline.toml").write_text(true_pipeline_text(cfg, nominal, f, fx.lag_s))

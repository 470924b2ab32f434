"""How far the DIP stiffens over a K_c window, from the model's quasi-static contact paths.

After first contact a DIP contact keeps stiffening, so a K_c secant over a window after
contact reads above the first-contact K_c the classifier's tables hold, and a longer window
reads above a shorter one. That *excess* depends on where the contact is, on the object's
radius, on the contact torque T_c (the finger's configuration at contact) and on whether
the contact slides or sticks (docs/model.md §7). On the nominal finger the 1.5 N·mm secant
reads 1.05–1.10× the first-contact K_c of a sliding contact at T_c = 14 N·mm, 1.08–1.15× at
17, and falls from the link's base to its tip; a sticking one reads only 1.01–1.05×. A
single ratio for every contact moved contacts near the A/B boundary to A, and put every
sticking hypothesis at the wrong place.

So the excess is taken from the model itself, at contact torques on a 2 N·mm grid
(interpolated between):

- :meth:`DipExcess.short_at`, the short windows' excess over first contact, per position
  along the last link: the frictionless path (:func:`softcontact.sim.contact.trace_contact`,
  docs/model.md §6) for a sliding contact, the rolling one for a sticking one
  (:func:`softcontact.sim.contact.trace_single_contact` both), each the mean
  over the object radii ``RADII_MM`` with their spread as SD (an object's radius is not
  known; its excess is nearly linear in it, so a uniform radius between the two gives
  SD = range/√12).
- :meth:`DipExcess.at`, the long window's excess over the short one: the frictionless paths
  of a few positions and radii, their spread with the settings' ``long_window_excess_sd``
  (what the path does not know: the real finger's damping, friction and springs) in
  quadrature.

- :meth:`DipExcess.lag_at`, how a lagged finger's path departs from those quasi-static
  ones (docs/model.md §8): along each short path, D(ΔT) = (1/K_lin − 1/K_path)·K_lin/K_path,
  with K_path the path's own dT_a/dθ_a and K_lin the first-contact K_c of the same mode at
  the path's configuration and contact point (the contact's normal frozen there), as
  d_1·ΔT + d_2·ΔT² + d_3·ΔT³; the mean over the radii. :func:`lag_factor` turns them and a
  closing's own lag slopes (:func:`softcontact.estimate.detect.lag_slopes`) into what the
  lag makes a secant read over the quasi-static one.

The paths of a grid torque are traced the first time a contact needs them and kept in the
:class:`DipExcess` for the rest of the run. Pure numpy; no I/O.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from softcontact.errors import ModelError
from softcontact.model import (
    FingerModel,
    breakaway_torques,
    kc_first_contact,
    kc_first_contact_sticking,
)
from softcontact.model.stiffness import contact_rates, contact_rates_sticking

__all__ = ["MAX_EXCESS", "DipExcess", "LagCoefficients", "WindowExcess", "lag_factor"]

#: Positions along the last link (fractions of its length) and object radii (mm) whose
#: paths the excess is the mean of: the DIP's A and B ranges, small to large objects.
FRACTIONS = (0.3, 0.55, 0.8)
RADII_MM = (4.0, 25.0)
#: Grid of contact torques (N·mm; interpolated, it is within 0.015 of a 1 N·mm grid) and
#: the continuation step (N·mm; the ratios agree with a 0.05 N·mm step to 0.003).
GRID_NMM = 2.0
STEP_NMM = 1.0
#: Positions along the last link whose paths give the excess per position, sliding and
#: sticking (interpolated between, held beyond), and the continuation step of those paths
#: (N·mm; the 1.5 N·mm excess agrees with a 0.05 N·mm step to 0.0015).
SHORT_FRACTIONS = (0.05, 0.25, 0.45, 0.6, 0.75, 0.95)
SHORT_STEP_NMM = 1.0
#: Points of the line fits along a path.
_POINTS = 60
#: No DIP window's excess is above this (1.0–1.21 over 5 N·mm on the nominal finger's
#: frictionless paths, up to 0.12 more where a sticking contact slips inside the window):
#: a bound that lets the estimator skip the long window where it cannot win.
MAX_EXCESS = 1.35

#: How many statistics per (grid torque, window) each store of a :class:`DipExcess` keeps.
_STATS_KEPT = 4096

FloatArray = NDArray[np.float64]
#: The contact modes of :class:`WindowExcess`, in the order its paths are traced.
_MODES = ("sliding", "sticking")


def _secant(path, tc: float, rise_nmm: float) -> float:
    """dT_a/dθ_a of a least-squares line over ``rise_nmm`` of torque after T_c on a path."""
    ta = np.linspace(tc, tc + rise_nmm, _POINTS)
    th = np.interp(ta, path.ta_nmm, path.theta_a_rad)
    dth = th - th.mean()
    return float((dth @ (ta - ta.mean())) / (dth @ dth))


@dataclass(frozen=True)
class WindowExcess:
    """What a K_c secant over a window reads over the first-contact K_c, per position along
    the last link (arrays over the fractions asked for), for a sliding and a sticking
    contact, each with its SD."""

    sliding: FloatArray
    sliding_sd: FloatArray
    sticking: FloatArray
    sticking_sd: FloatArray


@dataclass(frozen=True)
class LagCoefficients:
    """How a lagged finger's last-link path departs from the quasi-static one, per position
    along the link (rows over the fractions asked for): d_1..d_3 (columns, rad/(N·mm)^(j+1))
    of D(ΔT) = Σ_j d_j·ΔT^j, for a sliding and a sticking contact (module docstring)."""

    sliding: FloatArray
    sticking: FloatArray


def lag_factor(coefficients: FloatArray, slopes: tuple[float, ...]) -> FloatArray:
    """What the lag makes a K_c secant read over the quasi-static one, 1/(1 + Σ_j d_j·s_j),
    per row of ``coefficients`` (d_1..d_3), with ``slopes`` s_j the closing's K·ζ_j of the
    window (:func:`softcontact.estimate.detect.lag_slopes`): docs/model.md §8."""
    return 1.0 / (1.0 + np.asarray(coefficients, dtype=float) @ np.asarray(slopes, dtype=float))


@dataclass(eq=False)
class DipExcess:
    """The excess of the last link's K_c windows, grid torque by grid torque, on demand."""

    model: FingerModel
    #: The short window (``kc_window_nmm``) and the longest window asked for, N·mm.
    base_nmm: float
    full_nmm: float
    #: Model error of the excess beyond its spread (``long_window_excess_sd``).
    floor_sd: float
    _paths: dict[int, list] = field(default_factory=dict, repr=False)
    _short: dict[tuple, tuple] = field(default_factory=dict, repr=False)
    _long: dict[tuple[int, float], tuple[float, float]] = field(default_factory=dict, repr=False)
    _lag: dict[int, tuple] = field(default_factory=dict, repr=False)
    _lag_at: dict[tuple, LagCoefficients | None] = field(default_factory=dict, repr=False)

    def short_at(
        self, tc_nmm: float, window_nmm: float, fractions: FloatArray
    ) -> WindowExcess | None:
        """What a secant over ``window_nmm`` (at most ``full_nmm``) after first contact at
        ``tc_nmm`` on the last link reads over the first-contact K_c, at ``fractions`` of
        its length; None where the model has no path there (no grid torque on either side
        above the finger's last breakaway)."""
        return self._by_position(tc_nmm, window_nmm, None, fractions)

    def ratio_at(
        self, tc_nmm: float, window_nmm: float, fractions: FloatArray
    ) -> WindowExcess | None:
        """What a secant over ``window_nmm`` reads over the ``base_nmm`` one, as
        :meth:`short_at`: the path's shape after contact, which tells a sticking contact
        (its secants barely rise) from a sliding one."""
        return self._by_position(tc_nmm, window_nmm, self.base_nmm, fractions)

    def lag_at(self, tc_nmm: float, fractions: FloatArray) -> LagCoefficients | None:
        """The lag coefficients of a contact at ``tc_nmm`` at ``fractions`` of the last link
        (module docstring), as :meth:`short_at` interpolates; None where the model has no
        path there (kept: a contact asks once per window)."""
        fr = np.asarray(fractions, dtype=float)
        key = (float(tc_nmm), fr.tobytes())
        return _kept(self._lag_at, key, _STATS_KEPT, lambda: self._lag_interpolated(tc_nmm, fr))

    def _lag_interpolated(self, tc_nmm: float, fractions: FloatArray) -> LagCoefficients | None:
        lo = math.floor(tc_nmm / GRID_NMM)
        rows = [
            _kept(self._lag, k, _STATS_KEPT, lambda k=k: self._lag_stats(k)) for k in (lo, lo + 1)
        ]
        out = _interpolated(rows, (tc_nmm / GRID_NMM) - lo, fractions, 3)
        return None if out is None else LagCoefficients(*out)

    def _lag_stats(self, k: int) -> tuple:
        """Per mode, (fractions traced, then each coefficient's mean over the radii) at grid
        torque ``k`` from the paths that reach the longest window (a fit over a shorter
        path would be extrapolated over it), or None where no path of that mode does."""
        tc = k * GRID_NMM
        paths = _short_paths_at(self.model, tc, self.full_nmm + 0.1)
        link = len(self.model.link_length_mm)
        stats = []
        for mode in _MODES:
            fr, mean = [], []
            for fraction, by_mode in paths.items():
                ds = [
                    _lag_coefficients(self.model, p, tc, link, mode == "sticking")
                    for p, _ in by_mode[mode]
                    if p.ta_nmm[-1] >= tc + self.full_nmm - 1e-6
                ]
                if ds:
                    fr.append(fraction)
                    mean.append(np.mean(ds, axis=0))
            stats.append((np.array(fr), *np.array(mean).T) if fr else None)
        return tuple(stats)

    def _by_position(
        self, tc_nmm: float, window_nmm: float, over_nmm: float | None, fractions: FloatArray
    ) -> WindowExcess | None:
        if not 0.0 < window_nmm <= self.full_nmm + 1e-9:
            return None
        lo = math.floor(tc_nmm / GRID_NMM)
        rows = [self._position_stats(k, window_nmm, over_nmm) for k in (lo, lo + 1)]
        out = _interpolated(rows, (tc_nmm / GRID_NMM) - lo, fractions, 2)
        if out is None:
            return None
        (slide, slide_sd), (stick, stick_sd) = (o.T for o in out)
        return WindowExcess(slide, slide_sd, stick, stick_sd)

    def _position_stats(self, k: int, window_nmm: float, over_nmm: float | None) -> tuple:
        """Per mode, (fractions traced, mean ratio, SD) at grid torque ``k`` of the secant
        over ``window_nmm`` to the one over ``over_nmm`` (None: to the first-contact K_c),
        or None where no path of that mode was traced."""
        key = (k, round(window_nmm, 9), over_nmm)
        return _kept(
            self._short, key, _STATS_KEPT, lambda: self._traced_stats(k, window_nmm, over_nmm)
        )

    def _traced_stats(self, k: int, window_nmm: float, over_nmm: float | None) -> tuple:
        tc = k * GRID_NMM
        paths = _short_paths_at(self.model, tc, self.full_nmm + 0.1)
        stats = []
        for mode in _MODES:
            fr, mean, sd = [], [], []
            for fraction, by_mode in paths.items():
                ratios = [
                    _secant(p, tc, window_nmm)
                    / (kc0 if over_nmm is None else _secant(p, tc, over_nmm))
                    for p, kc0 in by_mode[mode]
                    if p.ta_nmm[-1] >= tc + window_nmm - 1e-6
                ]
                if ratios:
                    fr.append(fraction)
                    mean.append(float(np.mean(ratios)))
                    sd.append((max(ratios) - min(ratios)) / math.sqrt(12.0))
            stats.append((np.array(fr), np.array(mean), np.array(sd)) if fr else None)
        return tuple(stats)

    def at(self, tc_nmm: float, window_nmm: float) -> tuple[float, float]:
        """(excess, SD) of a window of ``window_nmm`` for a contact at ``tc_nmm``; (nan, nan)
        when the model has no path there."""
        lo = math.floor(tc_nmm / GRID_NMM)
        w = (tc_nmm / GRID_NMM) - lo
        a, b = self._stats(lo, window_nmm), self._stats(lo + 1, window_nmm)
        if not (math.isfinite(a[0]) and math.isfinite(b[0])):
            a = b = a if math.isfinite(a[0]) else b
        mean = (1.0 - w) * a[0] + w * b[0]
        spread = (1.0 - w) * a[1] + w * b[1]
        return mean, math.hypot(spread, self.floor_sd_at(window_nmm))

    def floor_sd_at(self, window_nmm: float) -> float:
        """The model-error part of the excess's SD over a window of ``window_nmm``:
        ``floor_sd`` at the full window, in proportion to the extension below it."""
        share = (window_nmm - self.base_nmm) / max(self.full_nmm - self.base_nmm, 1e-9)
        return share * self.floor_sd

    def _stats(self, k: int, window_nmm: float) -> tuple[float, float]:
        """(mean, SD) over the paths at grid torque ``k`` of the secant over ``window_nmm``
        to the ``base_nmm`` one; kept, as the paths are (most contacts take the full
        window, so a run meets a few dozen keys)."""

        def traced() -> tuple[float, float]:
            tc = k * GRID_NMM
            paths = self._traced(k)
            ratios = [_secant(p, tc, window_nmm) / _secant(p, tc, self.base_nmm) for p in paths]
            return (float(np.mean(ratios)), float(np.std(ratios))) if ratios else (math.nan,) * 2

        return _kept(self._long, (k, round(window_nmm, 9)), _STATS_KEPT, traced)

    def _traced(self, k: int) -> list:
        if k not in self._paths:
            self._paths[k] = _paths_at(self.model, k * GRID_NMM, self.full_nmm + 0.1)
        return self._paths[k]


def _interpolated(rows: list, w: float, fractions: FloatArray, n: int) -> list | None:
    """Per mode, an (nf, n) array: the ``n`` statistics of ``rows`` (two grid torques, each
    per mode (fractions traced, statistic, ...) or None) interpolated at ``fractions`` and
    between the two torques with weight ``w`` on the second; None where a mode has neither."""
    fr = np.asarray(fractions, dtype=float)
    out = []
    for mode in range(len(_MODES)):
        ends = [r[mode] for r in rows]
        if ends[0] is None and ends[1] is None:
            return None
        a, b = (ends[0] or ends[1]), (ends[1] or ends[0])
        out.append(
            np.stack(
                [
                    (1.0 - w) * np.interp(fr, a[0], a[j]) + w * np.interp(fr, b[0], b[j])
                    for j in range(1, n + 1)
                ],
                axis=-1,
            )
        )
    return out


def _lag_coefficients(model: FingerModel, path, tc: float, link: int, sticking: bool) -> FloatArray:
    """d_1..d_3 of one path (module docstring): D at its nodes, 1/K_path from a polynomial
    through θ_a(T_a) (degree 4 at most), K_lin from the first-contact rates of the mode at
    each node's configuration and tangent point; a least-squares fit with D(0) = 0."""
    dt = path.ta_nmm - tc
    poly = np.polyfit(dt, path.theta_a_rad, min(4, dt.size - 1))
    compliance = np.polyval(np.polyder(poly), dt)
    free = (path.theta_rad > 0.0) | ~model.elastic
    c = path.tangent_mm[:, link - 1]
    if sticking:
        k_lin = contact_rates_sticking(model, path.theta_rad, free, link, c)[3]
    else:
        k_lin = contact_rates(model, path.theta_rad, free, link, c)[2]
    d = (1.0 / k_lin - compliance) * k_lin * compliance
    powers = np.stack([dt, dt**2, dt**3], axis=-1)
    return np.linalg.lstsq(powers, d, rcond=None)[0]


def _paths_at(model: FingerModel, tc: float, rise_nmm: float) -> list:
    """The contact paths on the last link from first contact at ``tc`` over ``rise_nmm``:
    one per (fraction, radius) the model can trace that far."""
    from softcontact.sim.contact import place_object, trace_contact

    link = len(model.link_length_mm)
    paths = []
    if tc <= 0.0:
        return paths
    for fraction in FRACTIONS:
        for radius in RADII_MM:
            try:
                obj = place_object(
                    model, link=link, fraction=fraction, ta_contact_nmm=tc, radius_mm=radius
                )
                p = trace_contact(
                    model, obj, link=link, ta_start_nmm=tc, ta_end_nmm=tc + rise_nmm,
                    step_nmm=STEP_NMM,
                )  # fmt: skip
            except ModelError:
                continue
            if p.ta_nmm[-1] >= tc + rise_nmm - 1e-6:
                paths.append(p)
    return paths


def _short_paths_at(model: FingerModel, tc: float, rise_nmm: float) -> dict:
    """{fraction: {mode: [(path, first-contact K_c), ...]}} on the last link from first
    contact at ``tc`` over ``rise_nmm`` (or up to the first event: a window over one is no
    first-contact window), sliding (frictionless) and sticking (rolling), one per radius
    the model can place there; empty at or below the finger's last breakaway torque (the
    estimator's contact configuration is never there). Shared by every estimator of the
    same finger in the process."""
    key = (tc, rise_nmm, *(np.asarray(getattr(model, f), dtype=float).tobytes() for f in (
        "moment_arm_mm", "stiffness_nmm_per_rad", "preload_rad", "link_length_mm", "elastic"
    )), model.half_thickness_mm)  # fmt: skip
    return _kept(_SHORT_PATHS, key, 64, lambda: _trace_short_paths(model, tc, rise_nmm))


def _kept(store: dict, key: Any, limit: int, make: Callable[[], Any]) -> Any:
    """``store[key]``, made by ``make()`` the first time; the oldest entry is dropped first
    when ``store`` holds ``limit`` of them."""
    if key not in store:
        if len(store) >= limit:
            store.pop(next(iter(store)))
        store[key] = make()
    return store[key]


#: The short paths per finger and grid torque, oldest first (at most 64 kept).
_SHORT_PATHS: dict[tuple, dict] = {}


def _trace_short_paths(model: FingerModel, tc: float, rise_nmm: float) -> dict:
    from softcontact.sim.contact import trace_single_contacts

    link = len(model.link_length_mm)
    length = float(model.link_length_mm[-1])
    out: dict = {fraction: {mode: [] for mode in _MODES} for fraction in SHORT_FRACTIONS}
    if tc <= float(np.max(breakaway_torques(model))):
        return {}
    placed = [(f, obj) for f in SHORT_FRACTIONS for obj in _objects(model, link, f, tc)]
    if not placed:
        return out
    first = {"sliding": kc_first_contact, "sticking": kc_first_contact_sticking}
    for mode in _MODES:
        try:
            paths = trace_single_contacts(
                model, [obj for _, obj in placed], link=link, ta_start_nmm=tc,
                ta_end_nmm=tc + rise_nmm, sticking=mode == "sticking", step_nmm=SHORT_STEP_NMM,
            )  # fmt: skip
        except ModelError:
            continue
        for (fraction, _), p in zip(placed, paths, strict=True):
            kc0 = float(first[mode](model, tc, link, fraction * length))
            out[fraction][mode].append((p, kc0))
    return out


def _objects(model: FingerModel, link: int, fraction: float, tc: float) -> list:
    """The smallest and the largest circle of ``RADII_MM`` the link can touch first at
    ``fraction`` at ``tc``: where a large object would meet another link first, the
    largest that does not (to 2 mm), so the radii span what can touch there."""
    from softcontact.sim.contact import place_object

    def placed(radius: float):
        try:
            return place_object(
                model, link=link, fraction=fraction, ta_contact_nmm=tc, radius_mm=radius
            )
        except ModelError:
            return None

    lo, hi = RADII_MM
    small = placed(lo)
    if small is None:
        return []
    large, fits, fails = placed(hi), lo, hi
    if large is None:
        while fails - fits > 2.0:
            mid = 0.5 * (fits + fails)
            fits, fails = (mid, fails) if placed(mid) is not None else (fits, mid)
        large = placed(fits) if fits > lo else None
    return [small] if large is None else [small, large]

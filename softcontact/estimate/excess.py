"""How far the DIP stiffens over a K_c window, from the model's quasi-static contact path.

After first contact a DIP contact keeps stiffening, so the K_c secant over a longer window
reads above the one over ``kc_window_nmm``. Their ratio (the window's *excess*) is nearly
linear in the window, but its rate depends on the contact torque T_c, i.e. on the finger's
configuration at contact: on the nominal finger a 5 N·mm window reads 1.13–1.16× the
1.5 N·mm one at T_c = 14 N·mm, 1.16–1.21× at 17 and 1.07–1.12× at 20.5 (docs/model.md §7).
A single ratio for every contact read K_c up to 10 % low on contacts met late in a closing.

So the excess is taken from the model itself: the frictionless contact path
(:func:`softcontact.sim.contact.trace_contact`, docs/model.md §6) from first contact on the
last link, for a few positions along it and object radii, at contact torques on a 2 N·mm
grid; the excess at a contact's T_c is interpolated between its two grid torques, and its
SD is the spread over positions and radii with the settings' ``long_window_excess_sd`` (what
the path does not know: the real finger's damping, friction and springs) in quadrature.

The paths of a grid torque are traced the first time a contact needs them (6 paths, about
30 ms) and kept in a :class:`DipExcess` for the rest of the run. Pure numpy; no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from softcontact.errors import ModelError
from softcontact.model import FingerModel

__all__ = ["MAX_EXCESS", "DipExcess"]

#: Positions along the last link (fractions of its length) and object radii (mm) whose
#: paths the excess is the mean of: the DIP's A and B ranges, small to large objects.
FRACTIONS = (0.3, 0.55, 0.8)
RADII_MM = (4.0, 25.0)
#: Grid of contact torques (N·mm; interpolated, it is within 0.015 of a 1 N·mm grid) and
#: the continuation step (N·mm; the ratios agree with a 0.05 N·mm step to 0.003).
GRID_NMM = 2.0
STEP_NMM = 1.0
#: Points of the line fits along a path.
_POINTS = 60
#: No DIP window's excess is above this (1.0–1.21 over 5 N·mm on the nominal finger's
#: frictionless paths, up to 0.12 more where a sticking contact slips inside the window):
#: a bound that lets the estimator skip the long window where it cannot win.
MAX_EXCESS = 1.35


def _secant(path, tc: float, rise_nmm: float) -> float:
    """dT_a/dθ_a of a least-squares line over ``rise_nmm`` of torque after T_c on a path."""
    ta = np.linspace(tc, tc + rise_nmm, _POINTS)
    return float(np.polyfit(np.interp(ta, path.ta_nmm, path.theta_a_rad), ta, 1)[0])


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
        tc = k * GRID_NMM
        ratios = [
            _secant(p, tc, window_nmm) / _secant(p, tc, self.base_nmm) for p in self._traced(k)
        ]
        if not ratios:
            return math.nan, math.nan
        return float(np.mean(ratios)), float(np.std(ratios))

    def _traced(self, k: int) -> list:
        if k not in self._paths:
            self._paths[k] = _paths_at(self.model, k * GRID_NMM, self.full_nmm + 0.1)
        return self._paths[k]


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

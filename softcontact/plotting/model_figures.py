"""The paper's model figures redrawn from our finger model (paper Figs. 4, 6, 8, 9).

- :func:`plot_preshaping` — Fig. 4: joint angles (a) and tendon displacement (b) against the
  tendon force T = T_a / r_1 during free closing (docs/model.md §3, Eqs. 2–4, 14);
- :func:`plot_system_stiffness` — Fig. 6: the secant system stiffness K_a = T_a/θ_a
  (Eq. 15) and the tangent stiffness dT_a/dθ_a against T_a, breakaway torques marked;
- :func:`plot_kc_vs_position` — Fig. 8: first-contact K_c (docs/model.md §5) against the contact
  position along the finger, coloured by phalanx, one line style per torque;
- :func:`plot_kc_dip` — Fig. 9: K_c along the DIP phalanx against c/L at several torques,
  positions A and B marked.

Matplotlib's object API on a bare :class:`~matplotlib.figure.Figure` (Agg canvas): no
pyplot state, no screen. Each function writes one PNG to a path or a binary file object.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import IO

import numpy as np
from matplotlib.figure import Figure
from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter
from numpy.typing import ArrayLike

from softcontact.model import (
    FingerModel,
    breakaway_torques,
    joint_angles,
    kc_first_contact,
    secant_stiffness,
    tangent_stiffness,
    tendon_displacement,
)

__all__ = [
    "PHALANX_COLOURS",
    "plot_kc_dip",
    "plot_kc_vs_position",
    "plot_preshaping",
    "plot_system_stiffness",
]

#: One colour per phalanx, the same in every figure.
PHALANX_COLOURS: Mapping[str, str] = {"MCP": "#1f77b4", "PIP": "#ff7f0e", "DIP": "#2ca02c"}
_LINESTYLES = ("-", "--", ":", "-.")
_DPI = 130

Target = str | Path | IO[bytes]


def _save(fig: Figure, out: Target) -> None:
    fig.savefig(out, format="png", dpi=_DPI)


def _groups(curves: np.ndarray, names: Sequence[str]) -> list[tuple[list[int], str]]:
    """Group columns of (m, n) ``curves`` that coincide, so overlapping lines share a label."""
    groups: list[list[int]] = []
    for j in range(curves.shape[1]):
        for g in groups:
            if np.allclose(curves[:, g[0]], curves[:, j], rtol=1e-9, atol=1e-12):
                g.append(j)
                break
        else:
            groups.append([j])
    return [(g, ", ".join(names[k] for k in g)) for g in groups]


def _breakaways(model: FingerModel) -> list[tuple[float, str]]:
    """(T_a, 'MCP, PIP') of each distinct breakaway torque of the preloaded joints."""
    brk = breakaway_torques(model)
    out: dict[float, list[str]] = {}
    for b, name, e in zip(brk, model.names, model.elastic, strict=True):
        if e and b > 0:
            out.setdefault(round(float(b), 9), []).append(name)
    return [(b, ", ".join(n)) for b, n in sorted(out.items())]


def _leave(names: str) -> str:
    return f"{names} leave their stops" if "," in names else f"{names} leaves its stop"


def plot_preshaping(model: FingerModel, ta_nmm: ArrayLike, out: Target) -> None:
    """Fig. 4: joint angles and tendon displacement against tendon force, free closing.

    Parameters
    ----------
    model : the finger.
    ta_nmm : (m,) increasing actuation torques T_a (N·mm); the x axis is T = T_a / r_1 (N).
    out : PNG path or binary file object.
    """
    ta = np.asarray(ta_nmm, dtype=float).reshape(-1)
    force_n = ta / model.moment_arm_mm[0]
    theta_deg = np.degrees(joint_angles(model, ta))
    disp_mm = tendon_displacement(model, ta)

    fig = Figure(figsize=(11, 4.6), layout="constrained")
    ax_a, ax_b = fig.subplots(1, 2)
    groups = _groups(theta_deg, model.names)
    for n_line, (cols, label) in enumerate(groups):
        j = cols[0]
        style = "-" if model.elastic[j] else "--"
        kind = "elastic joint" if model.elastic[j] else "flexure"
        plural = "s" if len(cols) > 1 else ""
        ax_a.plot(
            force_n,
            theta_deg[:, j],
            style,
            lw=2,
            color=f"C{n_line % 10}",
            label=f"{label} ({kind}{plural})",
        )
    ax_b.plot(force_n, disp_mm, "k-", lw=2, label="tendon displacement l")
    for n_b, (b, names) in enumerate(_breakaways(model)):
        for ax in (ax_a, ax_b):
            ax.axvline(b / model.moment_arm_mm[0], color="grey", ls=":", lw=1)
        ax_b.annotate(
            f"{_leave(names)}\nT = {b / model.moment_arm_mm[0]:.3g} N",
            xy=(b / model.moment_arm_mm[0], float(np.interp(b, ta, disp_mm))),
            xytext=(-20, 60 + 32 * n_b),
            textcoords="offset points",
            ha="right",
            fontsize=9,
            arrowprops={"arrowstyle": "->", "color": "grey"},
        )
    ax_a.set(
        xlabel="tendon force T = T_a / r_1 (N)",
        ylabel="joint angle θ_j (deg)",
        title="(a) joint angles during free closing",
    )
    ax_b.set(
        xlabel="tendon force T = T_a / r_1 (N)",
        ylabel="tendon displacement l (mm)",
        title="(b) tendon displacement",
    )
    for ax in (ax_a, ax_b):
        ax.grid(alpha=0.3)
        ax.set_xlim(force_n[0], force_n[-1])
        ax.set_ylim(bottom=0)
    ax_a.legend(fontsize=9, loc="upper left")
    ax_b.legend(fontsize=9, loc="upper left")
    fig.suptitle("Preshaping (no contact): model Fig. 4")
    _save(fig, out)


def plot_system_stiffness(model: FingerModel, ta_nmm: ArrayLike, out: Target) -> None:
    """Fig. 6: secant K_a = T_a/θ_a and tangent dT_a/dθ_a against T_a, during preshaping.

    Parameters
    ----------
    model : the finger.
    ta_nmm : (m,) increasing actuation torques T_a > 0 (N·mm).
    out : PNG path or binary file object.
    """
    ta = np.asarray(ta_nmm, dtype=float).reshape(-1)
    ka = secant_stiffness(model, ta)
    kt = tangent_stiffness(model, ta)
    fig = Figure(figsize=(8, 5), layout="constrained")
    ax = fig.subplots()
    ok = np.isfinite(ka)
    ax.plot(ta[ok], ka[ok], "-", color="C0", lw=2.2, label="system stiffness K_a = T_a / θ_a")
    okt = np.isfinite(kt)
    ax.plot(ta[okt], kt[okt], "--", color="C3", lw=1.6, label="tangent stiffness dT_a / dθ_a")
    k_end = float(tangent_stiffness(model, float(np.max(breakaway_torques(model))) + 1.0))
    for n_b, (b, names) in enumerate(_breakaways(model)):
        ax.axvline(b, color="grey", ls=":", lw=1.2)
        ax.annotate(
            f"breakaway {b:.3g} N·mm\n({_leave(names)})",
            xy=(b, 0.78 - 0.12 * n_b),
            xycoords=("data", "axes fraction"),
            xytext=(24, 0),
            textcoords="offset points",
            va="center",
            ha="left",
            fontsize=9,
            arrowprops={"arrowstyle": "->", "color": "grey"},
        )
    ax.axhline(k_end, color="C3", ls=":", lw=0.8)
    ax.annotate(
        f"all joints turning: {k_end:.2f} N·mm/rad",
        xy=(ta[-1], k_end),
        xytext=(-5, 9),
        textcoords="offset points",
        ha="right",
        fontsize=9,
        color="C3",
    )
    ax.set(
        xlabel="actuation torque T_a (N·mm)",
        ylabel="stiffness (N·mm/rad)",
        title="System stiffness during preshaping: model Fig. 6",
        xlim=(0, ta[-1]),
        ylim=(0, None),
    )
    ax.grid(alpha=0.3)
    ax.legend(loc="center left", fontsize=9)
    _save(fig, out)


def plot_kc_vs_position(
    model: FingerModel,
    torques_nmm: Sequence[float],
    fractions: ArrayLike,
    links: ArrayLike,
    out: Target,
) -> None:
    """Fig. 8: first-contact K_c against the contact position along the finger.

    The x axis runs along the finger: link k covers [k − 1, k] and a contact at c = f·L_k
    sits at k − 1 + f. Colour is the phalanx, line style the torque.

    Parameters
    ----------
    model : the finger.
    torques_nmm : actuation torques T_a (N·mm), one curve set each.
    fractions : (m,) contact fractions c/L in [0, 1].
    links : 1-based links to draw.
    out : PNG path or binary file object.
    """
    fr = np.asarray(fractions, dtype=float).reshape(-1)
    lk = [int(k) for k in np.asarray(links).reshape(-1)]
    fig = Figure(figsize=(11, 5.2), layout="constrained")
    ax = fig.subplots()
    seen_ph: set[str] = set()
    for n_t, t in enumerate(torques_nmm):
        ls = _LINESTYLES[n_t % len(_LINESTYLES)]
        for k in lk:
            ph = model.phalanx[k - 1]
            kc = kc_first_contact(model, t, k, fr * model.link_length_mm[k - 1])
            ax.plot(k - 1 + fr, kc, ls, color=PHALANX_COLOURS.get(ph, "k"), lw=2)
            seen_ph.add(ph)
    for k in lk:
        if k % 2 == 0:
            ax.axvspan(k - 1, k, color="0.93", zorder=0)
    ax.set_xticks([k - 0.5 for k in lk], [f"link {k}\n{model.phalanx[k - 1]}" for k in lk])
    ax.set_xlim(min(lk) - 1, max(lk))
    ax.set_yscale("log")
    lo, hi = ax.get_ylim()
    subs = (1.0, 2.0, 5.0) if hi / lo < 1e3 else (1.0,)
    ax.yaxis.set_major_locator(LogLocator(base=10.0, subs=subs))
    ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _pos: f"{v:g}"))
    ax.yaxis.set_minor_formatter(NullFormatter())
    ax.set(
        xlabel="contact position: link number − 1 + c/L (each band is one link, joint at its left)",
        ylabel="first-contact stiffness K_c (N·mm/rad, log scale)",
        title="K_c against the initial contact position: model Fig. 8",
    )
    ax.grid(alpha=0.3, which="both", axis="y")
    from matplotlib.lines import Line2D

    handles = [
        Line2D([], [], color=PHALANX_COLOURS.get(ph, "k"), lw=3, label=f"{ph} phalanx")
        for ph in PHALANX_COLOURS
        if ph in seen_ph
    ] + [
        Line2D(
            [], [], color="k", ls=_LINESTYLES[n % len(_LINESTYLES)], lw=2, label=f"T_a = {t:g} N·mm"
        )
        for n, t in enumerate(torques_nmm)
    ]
    ax.legend(handles=handles, loc="upper left", fontsize=9)
    _save(fig, out)


def plot_kc_dip(
    model: FingerModel,
    link: int,
    torques_nmm: Sequence[float],
    fractions: ArrayLike,
    out: Target,
    *,
    positions: Mapping[str, float] | None = None,
    boundary: float | None = None,
) -> None:
    """Fig. 9: K_c along one link (the DIP phalanx) against c/L, one curve per torque.

    Parameters
    ----------
    model : the finger.
    link : 1-based link (the last link of the DIP phalanx).
    torques_nmm : actuation torques T_a (N·mm).
    fractions : (m,) contact fractions c/L in [0, 1].
    out : PNG path or binary file object.
    positions : named fractions to mark (the paper's A = 0.4 and B = 0.8).
    boundary : fraction separating positions A and B, shaded as two zones.
    """
    fr = np.asarray(fractions, dtype=float).reshape(-1)
    positions = dict(positions or {})
    fig = Figure(figsize=(8.5, 5.2), layout="constrained")
    ax = fig.subplots()
    from matplotlib import colormaps

    colours = colormaps["viridis"](np.linspace(0.0, 0.9, max(len(torques_nmm), 1)))
    L = model.link_length_mm[link - 1]
    for n, t in enumerate(torques_nmm):
        kc = kc_first_contact(model, t, link, fr * L)
        ax.plot(fr, kc, "-", color=colours[n], lw=2, label=f"T_a = {t:g} N·mm")
        for p in positions.values():
            kp = float(kc_first_contact(model, t, link, p * L))
            ax.plot([p], [kp], "o", color=colours[n], ms=5, zorder=3)
    if boundary is not None:
        ax.axvspan(0, boundary, color="C2", alpha=0.06, zorder=0)
        ax.axvspan(boundary, 1, color="C3", alpha=0.06, zorder=0)
        ax.axvline(boundary, color="grey", ls=":", lw=1)
        for x, ha, label in (
            (boundary, "right", f"zone A: c/L < {boundary:g} "),
            (boundary, "left", f" zone B: c/L ≥ {boundary:g}"),
        ):
            ax.text(
                x,
                0.02,
                label,
                transform=ax.get_xaxis_transform(),
                ha=ha,
                va="bottom",
                fontsize=9,
                color="0.35",
            )
    for name, p in positions.items():
        ax.axvline(p, color="k", ls="--", lw=1)
        ax.text(
            p,
            0.98,
            f" {name} (c/L = {p:g})",
            transform=ax.get_xaxis_transform(),
            va="top",
            ha="left",
            fontsize=10,
            weight="bold",
        )
    ax.set(
        xlabel=f"contact position along link {link} ({model.phalanx[link - 1]} phalanx), "
        f"c/L (0 = joint {model.names[link - 1]}, 1 = tip)",
        ylabel="first-contact stiffness K_c (N·mm/rad)",
        title="K_c along the distal phalanx: model Fig. 9",
        xlim=(0, 1),
    )
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", fontsize=9)
    _save(fig, out)

"""The report's pictures (matplotlib, Agg, no pyplot state): the paper's Figs. 11, 13b, 15b, 17.

- :func:`plot_success_rates` — Fig. 17: the three groups' success rates with n/N on the bars;
- :func:`plot_kc_scatter` — Figs. 13b and 15b: measured against analytical K_c, ideal line,
  coloured by the labelled phalanx, MAE and SD per phalanx in the legend;
- :func:`plot_confusion` — labelled against estimated phalanx;
- :func:`plot_kc_distribution` — measured K_c per estimated phalanx against the model's range
  (works without labels);
- :func:`plot_trace` — Fig. 11: T_a and K_a against θ_a and time, segments coloured, the
  detected contact marked, the model's free-closing curve (Eqs. 14, 15) overlaid.

Each function takes tables and writes one PNG to the path it is given; nothing else.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from softcontact.model import (
    FingerModel,
    actuator_angle,
    kc_table,
    secant_stiffness,
    torque_from_actuator_angle,
)

__all__ = [
    "PHALANX_COLOURS",
    "plot_confusion",
    "plot_kc_distribution",
    "plot_kc_scatter",
    "plot_success_rates",
    "plot_trace",
]

#: Colour-blind safe (Okabe–Ito) colours per phalanx and per trace segment.
PHALANX_COLOURS = {"MCP": "#0072B2", "PIP": "#009E73", "DIP": "#D55E00"}
SEGMENT_COLOURS = {"rest": "#999999", "preshaping": "#0072B2", "contact": "#D55E00"}
_DPI = 110
_MAX_POINTS = 4000


def _save(fig: Figure, path: Path) -> None:
    fig.savefig(path, format="png", dpi=_DPI)


# --------------------------------------------------------------------------------------
# Fig. 17
# --------------------------------------------------------------------------------------

_GROUPS = (
    ("contact_detection", "Contact detection", "all labelled closings"),
    ("phalanx", "Phalanx", "true contacts detected"),
    ("dip_position", "DIP position A/B", "true DIP contacts\ndetected and called DIP"),
)


def plot_success_rates(summary: pd.DataFrame, path: Path) -> None:
    """Fig. 17: one bar per group (success rate in %), with the rate and n/N written on it.

    ``summary`` is :func:`softcontact.report.metrics.summary_table`'s output; a group with
    no case (N = 0) is drawn as an empty frame marked "no cases".
    """
    fig = Figure(figsize=(7.0, 4.4))
    ax = fig.add_subplot()
    sel = summary[(summary["section"] == "success") & (summary["metric"] == "success_rate")]
    for x, (group, _title, _basis) in enumerate(_GROUPS):
        row = sel[sel["group"] == group]
        n = int(row["n"].iloc[0]) if len(row) else 0
        k = int(row["count"].iloc[0]) if len(row) else 0
        if n == 0:
            ax.bar(x, 100, width=0.6, color="none", edgecolor="#bbbbbb", linestyle="--")
            ax.text(x, 50, "no cases", ha="center", va="center", color="#777777")
        else:
            rate = 100.0 * k / n
            ax.bar(x, rate, width=0.6, color="#0072B2")
            inside = rate > 25
            y = rate - 3 if inside else rate + 3
            ax.text(
                x,
                y,
                f"{rate:.1f} %\n{k}/{n}",
                ha="center",
                va="top" if inside else "bottom",
                color="white" if inside else "black",
                fontsize=12,
                fontweight="bold",
            )
    ax.set_xticks(range(len(_GROUPS)))
    ax.set_xticklabels([f"{t}\n({b})" for _, t, b in _GROUPS], fontsize=9)
    ax.set_ylim(0, 105)
    ax.set_ylabel("success rate (%)")
    ax.set_title("Success rate of contact state estimation (cf. paper Fig. 17)")
    ax.grid(axis="y", alpha=0.3)
    ax.set_axisbelow(True)
    fig.tight_layout()
    _save(fig, path)


# --------------------------------------------------------------------------------------
# Figs. 13b / 15b
# --------------------------------------------------------------------------------------


def _needs_log(values: np.ndarray, ratio: float = 6.0) -> bool:
    v = values[np.isfinite(values) & (values > 0)]
    return v.size > 1 and v.max() / v.min() > ratio


def plot_kc_scatter(per_log: pd.DataFrame, summary: pd.DataFrame, path: Path) -> None:
    """Figs. 13b/15b: measured K_c against the model's at the label, with the ideal line.

    Points are coloured by labelled phalanx; DIP contacts are circles at position A and
    triangles at B; error bars are the estimator's 1-σ K_c uncertainty when present. The
    legend gives n, MAE and SD per phalanx (``summary`` rows of section ``kc``). Axes are
    logarithmic when the values span more than a factor 6.
    """
    fig = Figure(figsize=(6.4, 5.6))
    ax = fig.add_subplot()
    x = per_log["kc_label_model_nmm_per_rad"].to_numpy(dtype=float)
    y = per_log["kc_measured_nmm_per_rad"].to_numpy(dtype=float)
    sd = per_log["kc_sd_nmm_per_rad"].to_numpy(dtype=float)
    ok = np.isfinite(x) & np.isfinite(y)
    kc = summary[summary["section"] == "kc"]

    def stat(group: str, metric: str) -> float:
        r = kc[(kc["group"] == group) & (kc["metric"] == metric)]
        return float(r["value"].iloc[0]) if len(r) else math.nan

    if not ok.any():
        ax.text(
            0.5,
            0.5,
            "no labelled contact with link and fraction\nwas detected: nothing to compare",
            ha="center",
            va="center",
            transform=ax.transAxes,
            color="#777777",
        )
        ax.set_xticks([])
        ax.set_yticks([])
    else:
        tph = per_log["true_phalanx"].astype(object).to_numpy()
        tdip = per_log["true_dip_position"].astype(object).to_numpy()
        for ph, colour in PHALANX_COLOURS.items():
            sel = ok & (tph == ph)
            if not sel.any():
                continue
            label = f"{ph}: n={int(sel.sum())}, MAE {stat(ph, 'mae'):.2f}, SD {stat(ph, 'sd'):.2f}"
            markers = [("o", sel & (tdip != "B"))]
            if ph == "DIP":
                markers = [("o", sel & (tdip != "B")), ("^", sel & (tdip == "B"))]
            first = True
            for marker, s in markers:
                if not s.any():
                    continue
                yerr = np.where(np.isfinite(sd[s]), sd[s], 0.0)
                ax.errorbar(
                    x[s],
                    y[s],
                    yerr=yerr if np.any(yerr > 0) else None,
                    fmt=marker,
                    color=colour,
                    ecolor=colour,
                    elinewidth=0.8,
                    alpha=0.85,
                    markersize=6,
                    label=label if first else None,
                )
                first = False
        lo = float(min(x[ok].min(), y[ok].min()))
        hi = float(max(x[ok].max(), y[ok].max()))
        use_log = _needs_log(np.concatenate([x[ok], y[ok]]))
        if use_log:
            lo, hi = lo / 1.15, hi * 1.15
            ax.set_xscale("log")
            ax.set_yscale("log")
        else:
            pad = 0.08 * (hi - lo) if hi > lo else 1.0
            lo, hi = lo - pad, hi + pad
        ax.plot([lo, hi], [lo, hi], color="black", lw=1, ls="--", label="ideal (measured = model)")
        ax.set_xlim(lo, hi)
        ax.set_ylim(lo, hi)
        ax.set_aspect("equal", adjustable="box")
        ax.plot(
            [],
            [],
            " ",
            label=f"all: MAE {stat('all', 'mae'):.2f}, SD {stat('all', 'sd'):.2f} N·mm/rad",
        )
        if np.any(ok & (tph == "DIP")):
            ax.plot([], [], "o", color="#555555", label="DIP position A (circle)")
            ax.plot([], [], "^", color="#555555", label="DIP position B (triangle)")
        ax.legend(fontsize=8, loc="upper left", framealpha=0.9)
        ax.grid(alpha=0.3, which="both")
    ax.set_xlabel("analytical K_c at the labelled contact (N·mm/rad)")
    ax.set_ylabel("estimated K_c (N·mm/rad)")
    ax.set_title("Estimated vs analytical K_c (cf. Figs. 13b, 15b)")
    fig.tight_layout()
    _save(fig, path)


# --------------------------------------------------------------------------------------
# confusion matrix
# --------------------------------------------------------------------------------------


def plot_confusion(confusion: pd.DataFrame, path: Path) -> None:
    """Labelled (rows) against estimated (columns) phalanx: counts, shaded by row share."""
    trues = list(dict.fromkeys(confusion["true_phalanx"]))
    ests = list(dict.fromkeys(confusion["estimated_phalanx"]))
    m = np.zeros((len(trues), len(ests)), dtype=np.int64)
    for r in confusion.itertuples(index=False):
        m[trues.index(r.true_phalanx), ests.index(r.estimated_phalanx)] = r.count
    row_tot = m.sum(axis=1, keepdims=True)
    share = np.divide(m, row_tot, out=np.zeros(m.shape), where=row_tot > 0)
    fig = Figure(figsize=(1.3 * len(ests) + 2.2, 1.0 * len(trues) + 1.8))
    ax = fig.add_subplot()
    ax.imshow(share, cmap="Blues", vmin=0, vmax=1, aspect="auto")
    for i in range(len(trues)):
        for j in range(len(ests)):
            dark = share[i, j] > 0.55
            txt = f"{m[i, j]}" if row_tot[i, 0] == 0 else f"{m[i, j]}\n{100 * share[i, j]:.0f} %"
            ax.text(
                j,
                i,
                txt,
                ha="center",
                va="center",
                color="white" if dark else "black",
                fontsize=10,
                fontweight="bold" if i < len(trues) and trues[i] == ests[j] else "normal",
            )
    ax.set_xticks(range(len(ests)))
    ax.set_xticklabels([("none\n(not detected)" if e == "none" else e) for e in ests])
    ax.set_yticks(range(len(trues)))
    ax.set_yticklabels(
        [
            f"{t}{' (no contact)' if t == 'none' else ''}  n={row_tot[i, 0]}"
            for i, t in enumerate(trues)
        ]
    )
    ax.set_xlabel("estimated phalanx")
    ax.set_ylabel("labelled phalanx")
    ax.set_title("Phalanx confusion (count, share of the row)")
    fig.tight_layout()
    _save(fig, path)


# --------------------------------------------------------------------------------------
# K_c distribution (no labels needed)
# --------------------------------------------------------------------------------------


def plot_kc_distribution(
    per_log: pd.DataFrame,
    model: FingerModel,
    path: Path,
    *,
    ta_range_nmm: tuple[float, float],
    fraction_range: tuple[float, float],
) -> None:
    """Strip plot of measured K_c per estimated phalanx, over the model's K_c range.

    The grey band behind each phalanx is the model's first-contact K_c over every link of that
    phalanx, fraction in ``fraction_range`` and T_a in ``ta_range_nmm`` (the pipeline's
    ``[tables]`` grid): where a measured value may fall for that phalanx.
    """
    fig = Figure(figsize=(6.4, 4.6))
    ax = fig.add_subplot()
    est = per_log["estimated"].to_numpy(dtype=bool)
    kc = per_log["kc_measured_nmm_per_rad"].to_numpy(dtype=float)
    eph = per_log["phalanx"].astype(object).to_numpy()
    ta = np.linspace(ta_range_nmm[0], ta_range_nmm[1], 24)
    fr = np.linspace(fraction_range[0], fraction_range[1], 10)
    tab = kc_table(model, ta, fr)
    rng = np.random.default_rng(0)
    allv = []
    for x, ph in enumerate(PHALANX_COLOURS):
        band = tab["kc_nmm_per_rad"][(tab["phalanx"] == ph) & np.isfinite(tab["kc_nmm_per_rad"])]
        if band.size:
            ax.fill_between(
                [x - 0.35, x + 0.35],
                band.min(),
                band.max(),
                color="#dddddd",
                zorder=0,
                label="model range" if x == 0 else None,
            )
            allv.extend([band.min(), band.max()])
        v = kc[est & (eph == ph) & np.isfinite(kc)]
        if v.size:
            jitter = rng.uniform(-0.18, 0.18, v.size)
            ax.scatter(
                x + jitter,
                v,
                s=22,
                color=PHALANX_COLOURS[ph],
                alpha=0.8,
                zorder=2,
                label=f"{ph} (n={v.size}, median {np.median(v):.1f})",
            )
            allv.extend(v.tolist())
    other = est & ~np.isin(eph, list(PHALANX_COLOURS)) & np.isfinite(kc)
    if other.any():
        v = kc[other]
        ax.scatter(
            3 + rng.uniform(-0.18, 0.18, v.size),
            v,
            s=22,
            color="#555555",
            alpha=0.8,
            zorder=2,
            label=f"unclassified (n={v.size})",
        )
        allv.extend(v.tolist())
    names = [*PHALANX_COLOURS, *(["unclassified"] if other.any() else [])]
    ax.set_xticks(range(len(names)))
    ax.set_xticklabels(names)
    ax.set_xlim(-0.6, len(names) - 0.4)
    if _needs_log(np.asarray(allv, dtype=float)):
        ax.set_yscale("log")
    ax.set_xlabel("estimated phalanx")
    ax.set_ylabel("measured K_c (N·mm/rad)")
    ax.set_title("Measured K_c per estimated phalanx")
    if not np.isfinite(kc[est]).any():
        ax.text(
            0.5, 0.5, "no contact with a K_c", transform=ax.transAxes, ha="center", color="#777777"
        )
    ax.legend(fontsize=8, loc="upper left")
    ax.grid(axis="y", alpha=0.3, which="both")
    fig.tight_layout()
    _save(fig, path)


# --------------------------------------------------------------------------------------
# Fig. 11 — one trace
# --------------------------------------------------------------------------------------


def _decimate(n: int, keep: int | None) -> np.ndarray:
    """Indices of at most ~_MAX_POINTS evenly spaced samples, plus ``keep``."""
    if n <= _MAX_POINTS:
        idx = np.arange(n)
    else:
        idx = np.unique(np.linspace(0, n - 1, _MAX_POINTS).round().astype(np.int64))
    if keep is not None and 0 <= keep < n:
        idx = np.union1d(idx, [keep])
    return idx


@dataclass(frozen=True)
class _ContactMark:
    """The detected contact in the units of the plotted trace: the trace's own θ_a and T_a
    at ``t_contact_s`` (so the star sits on the curve), and the K_c slopes multiplied back
    by the gain correction (the trace's T_a is not divided by it; the stated K_c is)."""

    t_s: float
    theta_rad: float
    ta_nmm: float
    gain: float
    kc_meas: float
    kc_model: float
    kc_model_src: str

    @classmethod
    def of(cls, trace: pd.DataFrame, row: pd.Series) -> _ContactMark | None:
        t_c = _f(row.get("t_contact_s"))
        t = trace["t_s"].to_numpy(dtype=float)
        if not (math.isfinite(t_c) and t.size and t[0] <= t_c <= t[-1]):
            return None
        g = _f(row.get("gain_correction"))
        kc_model, src = _f(row.get("kc_label_model_nmm_per_rad")), "model at label"
        if not math.isfinite(kc_model):
            kc_model, src = _f(row.get("kc_model_nmm_per_rad")), "model at estimate"
        return cls(
            t_s=t_c,
            theta_rad=float(np.interp(t_c, t, trace["theta_a_rad"].to_numpy(dtype=float))),
            ta_nmm=float(np.interp(t_c, t, trace["ta_nmm"].to_numpy(dtype=float))),
            gain=g if math.isfinite(g) and g > 0 else 1.0,
            kc_meas=_f(row.get("kc_measured_nmm_per_rad")),
            kc_model=kc_model,
            kc_model_src=src,
        )


def plot_trace(
    trace: pd.DataFrame,
    row: pd.Series,
    model: FingerModel,
    path: Path,
    *,
    kc_window_nmm: float,
    t0_s: float | None = None,
) -> None:
    """Fig. 11 for one closing: T_a and K_a against θ_a (left) and time (right), and the
    logged motor current and position against time (bottom).

    Parameters
    ----------
    trace : TRACES rows of this closing, sorted by ``t_s``.
    row : this closing's :func:`~softcontact.report.metrics.per_log_table` row.
    model : the finger, for the free-closing curve θ_a(T_a) (Eq. 14) and K_a = T_a/θ_a (Eq. 15);
        on the time axes the free curve is T_a,free(θ_a(t)).
    path : PNG to write.
    kc_window_nmm : the estimator's ΔT_a after contact; the measured K_c is drawn over it.
    t0_s : the log's first sample (s, its clock): time axes start there (default: the
        trace's first sample).
    """
    t = trace["t_s"].to_numpy(dtype=float)
    t0 = t0_s if t0_s is not None and math.isfinite(t0_s) else (float(t[0]) if t.size else 0.0)
    mark = _ContactMark.of(trace, row)
    keep = int(np.argmin(np.abs(t - mark.t_s))) if mark is not None else None
    idx = _decimate(t.size, keep)
    fig = Figure(figsize=(11.0, 10.0))
    axes = fig.subplots(3, 2)
    inset = _trace_curves(axes, trace, model, idx, t - t0, mark)
    if mark is not None:
        _trace_contact(axes, inset, mark, kc_window_nmm, t0)
    _raw_panels(axes[2], trace, idx, t - t0)
    for ax in axes.flat:
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=7, loc="lower right")
    axes[0, 1].legend(fontsize=7, loc="upper left")
    fig.suptitle(_trace_title(row), fontsize=10)
    # fixed margins: tight_layout costs a full extra draw per trace
    fig.subplots_adjust(left=0.07, right=0.985, bottom=0.055, top=0.95, wspace=0.2, hspace=0.3)
    _save(fig, path)


def _trace_curves(axes, trace: pd.DataFrame, model: FingerModel, idx, tt, mark):
    """The model's free closing and the measured T_a and K_a, coloured by segment; the
    inset around the contact (returned, or None)."""
    (a_ta_th, a_ta_t), (a_ka_th, a_ka_t) = axes[0], axes[1]
    ta = trace["ta_nmm"].to_numpy(dtype=float)
    th = trace["theta_a_rad"].to_numpy(dtype=float)
    ka = trace["ka_nmm_per_rad"].to_numpy(dtype=float)
    seg = trace["segment"].astype(str).to_numpy()
    ta_max = float(np.nanmax(ta)) if np.isfinite(ta).any() else 20.0
    grid = np.linspace(0.0, max(ta_max, 1.0) * 1.02, 400)
    th_free = actuator_angle(model, grid)
    with np.errstate(divide="ignore", invalid="ignore"):
        ka_free = secant_stiffness(model, grid[1:])
    free_kw = {"color": "black", "lw": 1.0, "ls": "--", "label": "model, free closing", "zorder": 3}
    a_ta_th.plot(th_free, grid, **free_kw)
    a_ka_th.plot(th_free[1:], ka_free, **free_kw)
    ta_free_t = torque_from_actuator_angle(model, th[idx])
    free_t_kw = {**free_kw, "zorder": 1, "label": "model, free closing at θ_a(t)"}
    a_ta_t.plot(tt[idx], ta_free_t, **free_t_kw)
    with np.errstate(divide="ignore", invalid="ignore"):
        a_ka_t.plot(tt[idx], np.where(th[idx] > 1e-3, ta_free_t / th[idx], np.nan), **free_t_kw)
    inset = None
    if mark is not None and math.isfinite(mark.kc_meas) and mark.kc_meas > 0:
        # upper left, where the free curve leaves room (it rises steeply, then flattens)
        inset = a_ta_th.inset_axes((0.1, 0.5, 0.38, 0.4))
        inset.plot(th_free, grid, color="black", lw=1.0, ls="--", zorder=1)
    for name, colour in SEGMENT_COLOURS.items():
        s = idx[seg[idx] == name]
        if not s.size:
            continue
        kw = {"s": 3, "color": colour, "rasterized": True, "linewidths": 0, "zorder": 2}
        a_ta_th.scatter(th[s], ta[s], **kw)
        a_ta_t.scatter(tt[s], ta[s], **kw)
        ks = s[np.isfinite(ka[s]) & (ka[s] > 0)]
        a_ka_th.scatter(th[ks], ka[ks], **kw)
        a_ka_t.scatter(tt[ks], ka[ks], **kw)
        if inset is not None:
            inset.scatter(th[s], ta[s], **kw)
        for ax in (a_ta_th, a_ta_t):
            ax.plot([], [], "o", ms=4, color=colour, label=name)
    _trace_limits(axes, ta, th, ka, seg, ka_free, grid)
    return inset


def _trace_limits(axes, ta, th, ka, seg, ka_free, grid) -> None:
    """Axis scales, limits and labels of the four T_a/K_a panels."""
    (a_ta_th, a_ta_t), (a_ka_th, a_ka_t) = axes[0], axes[1]
    ta_max = float(np.nanmax(ta)) if np.isfinite(ta).any() else 20.0
    # K_a axes: log scale, limited to what the measured segments reach past rest
    moving = (seg != "rest") & np.isfinite(ka) & (ka > 0) & (th > 0.02)
    if moving.any():
        lo = float(np.percentile(ka[moving], 0.5))
        hi = float(np.percentile(ka[moving], 99.5))
        lo = min(lo, float(np.nanmin(ka_free[grid[1:] > ta_max * 0.5])))
        for ax in (a_ka_th, a_ka_t):
            ax.set_yscale("log")
            ax.set_ylim(lo / 1.3, hi * 1.3)
    th_hi = float(np.nanmax(th)) if np.isfinite(th).any() else 1.0
    for ax in (a_ta_th, a_ka_th):
        ax.set_xlim(min(-0.02, float(np.nanmin(th))), th_hi * 1.05 + 0.02)
        ax.set_xlabel("actuator angle θ_a (rad)")
    for ax in (a_ta_th, a_ta_t):
        ax.set_ylim(min(0.0, float(np.nanmin(ta))), ta_max * 1.08 + 0.2)
        ax.set_ylabel("actuation torque T_a (N·mm)")
    a_ka_th.set_ylabel("system stiffness K_a = T_a/θ_a (N·mm/rad)")
    a_ka_t.set_ylabel("K_a (N·mm/rad)")
    for ax in (a_ta_t, a_ka_t):
        ax.set_xlabel(_TIME_LABEL)


_TIME_LABEL = "time since the log's first sample (s)"


def _trace_contact(axes, inset, mark: _ContactMark, kc_window_nmm: float, t0: float) -> None:
    """The star on the curve at the contact, the contact time, and the measured and model
    K_c over the ΔT_a window, drawn as slopes in the trace's (uncorrected) torque."""
    a_ta_th, a_ka_th = axes[0, 0], axes[1, 0]
    th_c, ta_c, g = mark.theta_rad, mark.ta_nmm, mark.gain
    mk = {"marker": "*", "s": 160, "color": "#CC79A7", "edgecolor": "black", "zorder": 5}
    a_ta_th.scatter([th_c], [ta_c], **mk)
    a_ta_th.plot([], [], "*", ms=11, color="#CC79A7", mec="black", label="detected contact")
    if th_c > 0:
        a_ka_th.scatter([th_c], [ta_c / th_c], **mk)
    for ax in (a_ta_th, a_ka_th):
        ax.axvline(th_c, color="#CC79A7", lw=1, ls=":")
    for ax in (axes[0, 1], axes[1, 1], *axes[2]):
        ax.axvline(mark.t_s - t0, color="#CC79A7", lw=1.2, ls=":", label="detected contact")
    dta = np.array([0.0, kc_window_nmm])
    drawn = f" (drawn ×{g:.3g}, in the plotted torque)" if abs(g - 1.0) > 1e-9 else ""
    meas = f"measured K_c = {mark.kc_meas:.2f} N·mm/rad"
    lines = [
        (mark.kc_meas, {"color": "#CC79A7", "lw": 3}, meas),
        (mark.kc_model, {"color": "black", "lw": 1.5, "ls": "-."},
         f"{mark.kc_model_src}: K_c = {mark.kc_model:.2f}"),
    ]  # fmt: skip
    for k, ax in enumerate([a_ta_th] + ([inset] if inset is not None else [])):
        for kc, style, label in lines:
            if math.isfinite(kc) and kc > 0:
                ax.plot(th_c + dta / (kc * g), ta_c + dta, zorder=4, **style,
                        label=label + drawn if k == 0 else None)  # fmt: skip
    if inset is not None:
        inset.scatter([th_c], [ta_c], **{**mk, "s": 90})
        span = max(kc_window_nmm / (mark.kc_meas * g), 0.02)
        inset.set_xlim(th_c - 1.2 * span, th_c + 2.2 * span)
        inset.set_ylim(ta_c - 1.2 * kc_window_nmm, ta_c + 2.2 * kc_window_nmm)
        inset.tick_params(labelsize=7)
        inset.set_title("around the contact", fontsize=7)
        inset.grid(alpha=0.3)


def _raw_panels(row_axes, trace: pd.DataFrame, idx, tt) -> None:
    """The logged motor current and motor position against time, coloured by segment."""
    seg = trace["segment"].astype(str).to_numpy()
    panels = (
        ("current_a", "motor current as logged (A)"),
        ("motor_position_rad", "motor position as logged (rad)"),
    )
    for ax, (col, label) in zip(row_axes, panels, strict=True):
        v = trace[col].to_numpy(dtype=float) if col in trace else np.full(tt.size, np.nan)
        ax.set_xlabel(_TIME_LABEL)
        ax.set_ylabel(label)
        if not np.isfinite(v).any():
            ax.text(0.5, 0.5, "not in this trace", ha="center", va="center",
                    transform=ax.transAxes)  # fmt: skip
            continue
        for name, colour in SEGMENT_COLOURS.items():
            s = idx[seg[idx] == name]
            ax.scatter(tt[s], v[s], s=3, color=colour, rasterized=True, linewidths=0, zorder=2)
        ax.ticklabel_format(axis="y", useOffset=False)


def _f(v: object) -> float:
    try:
        x = float(v)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return math.nan
    return x


def _s(v: object) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)) or v is pd.NA:
        return "–"
    return str(v)


def _truthy(v: object) -> bool:
    """True for a true boolean cell (numpy, pandas or Python); False for false or null."""
    if v is None or v is pd.NA:
        return False
    try:
        return bool(v)
    except (TypeError, ValueError):
        return False


def _trace_title(row: pd.Series) -> str:
    est = "no contact detected"
    if _truthy(row.get("contact_detected")):
        est = f"contact on {_s(row.get('phalanx'))}"
        if row.get("phalanx") == "DIP":
            est += f" {_s(row.get('dip_position'))}"
        est += f", link {_s(row.get('link'))}, status {_s(row.get('status'))}"
    else:
        est += f", status {_s(row.get('status'))}"
    lab = ""
    if _truthy(row.get("labelled")):
        if _truthy(row.get("true_contact")):
            lab = f" | label: {_s(row.get('true_phalanx'))}, link {_s(row.get('true_link'))}"
            fr = _f(row.get("true_position_fraction"))
            if math.isfinite(fr):
                lab += f" at {fr:.2f}"
        else:
            lab = " | label: no contact"
        lab += f" → {_s(row.get('verdict'))}"
    k = row.get("closing")
    closing = f" · closing {int(k)}" if k is not None and not pd.isna(k) and int(k) else ""
    return f"{row.get('log_id')} / {row.get('finger')}{closing}: {est}{lab}"

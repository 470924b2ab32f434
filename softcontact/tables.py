"""``softcontact tables``: the model's K_c lookup table, the preshaping curve and the figures.

Evaluates the finger model of docs/model.md on the grid of the pipeline's ``[tables]`` section and
writes, into the output folder,

- ``kc_table.parquet`` — first-contact stiffness K_c (docs/model.md §5, the closed form of
  Eqs. 16–30) for every tabulated torque T_a, link and contact fraction c/L;
- ``preshaping.parquet`` — the free-closing curve (docs/model.md §3, Eqs. 2–4, 14, 15): θ_a, the
  secant K_a = T_a/θ_a, every joint angle, the tendon displacement and the tangent stiffness
  dT_a/dθ_a, from the first torque step up to ``ta_max_nmm``;
- ``fig4_preshaping.png``, ``fig6_system_stiffness.png``, ``fig8_kc_vs_position.png`` and
  (when the finger has a DIP phalanx) ``fig9_kc_dip.png`` — the paper's Figs. 4, 6, 8, 9
  redrawn from this model.

Everything is computed and rendered in memory first; then each file is written atomically
(:func:`softcontact.io.stagefolder.atomic_file`), so a failed run leaves no half-written file and
files of an earlier run are replaced, never mixed with partial ones. Other files in the output
folder are left alone. Grids are built from integer step counts, so 12.5..24 in 0.25 steps is
exactly 47 torques with exact decimal values; a range that is not a whole number of steps
stops at the last grid point not beyond the maximum.
"""

from __future__ import annotations

import io
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from numpy.typing import NDArray

from softcontact.config import PipelineConfig, TablesConfig
from softcontact.errors import EXIT_OK, OutputError
from softcontact.io.stagefolder import atomic_file
from softcontact.model import (
    FingerModel,
    actuator_angle,
    breakaway_torques,
    joint_angles,
    kc_table,
    secant_stiffness,
    tangent_stiffness,
    tendon_displacement,
)
from softcontact.results import CommandResult

__all__ = [
    "KC_TABLE_FILE",
    "KC_TABLE_SCHEMA",
    "PRESHAPING_FILE",
    "ModelTables",
    "build_tables",
    "fraction_grid",
    "grid",
    "preshaping_columns",
    "preshaping_torque_grid",
    "run_tables",
    "torque_grid",
]

KC_TABLE_FILE = "kc_table.parquet"
PRESHAPING_FILE = "preshaping.parquet"
FIG4_FILE = "fig4_preshaping.png"
FIG6_FILE = "fig6_system_stiffness.png"
FIG8_FILE = "fig8_kc_vs_position.png"
FIG9_FILE = "fig9_kc_dip.png"

#: Columns and types of ``kc_table.parquet``.
KC_TABLE_SCHEMA = pa.schema(
    [
        ("ta_nmm", pa.float64()),
        ("link", pa.int64()),
        ("phalanx", pa.string()),
        ("position_fraction", pa.float64()),
        ("kc_nmm_per_rad", pa.float64()),
    ]
)

# Decimal places grid values are rounded to (removes float accumulation, keeps 0.05 exact).
_GRID_DECIMALS = 10


def grid(start: float, stop: float, step: float) -> NDArray[np.float64]:
    """Values start, start+step, ... up to stop inclusive, from integer step counts.

    The count is ``floor((stop − start)/step)`` + 1 with a tolerance of 1e-9 steps, and each
    value is ``start + k·step`` rounded to 10 decimals, so decimal grids are exact
    (``grid(12.5, 24, 0.25)`` has 47 values, ``grid(0.05, 0.95, 0.05)`` 19).

    Parameters
    ----------
    start, stop : first and last value (stop ≥ start), any unit.
    step : spacing (> 0), same unit.

    Returns
    -------
    (m,) float64 array, m ≥ 1.
    """
    if not step > 0:
        raise ValueError(f"step must be > 0, got {step}")
    n = math.floor((stop - start) / step + 1e-9) + 1
    n = max(n, 1)
    return np.round(start + step * np.arange(n, dtype=float), _GRID_DECIMALS)


def torque_grid(tables: TablesConfig) -> NDArray[np.float64]:
    """(m,) actuation torques T_a (N·mm) of the K_c table: ta_min..ta_max in ta_step."""
    return grid(tables.ta_min_nmm, tables.ta_max_nmm, tables.ta_step_nmm)


def fraction_grid(tables: TablesConfig) -> NDArray[np.float64]:
    """(m,) contact fractions c/L of the K_c table: fraction_min..fraction_max."""
    return grid(tables.fraction_min, tables.fraction_max, tables.fraction_step)


def preshaping_torque_grid(tables: TablesConfig) -> NDArray[np.float64]:
    """(m,) torques (N·mm) of the preshaping curve: one step, two steps, ... up to ta_max.

    T_a = 0 is left out: K_a = T_a/θ_a is undefined there.
    """
    return grid(tables.ta_step_nmm, tables.ta_max_nmm, tables.ta_step_nmm)


def preshaping_columns(model: FingerModel, ta_nmm: NDArray[np.float64]) -> dict[str, Any]:
    """The columns of ``preshaping.parquet`` on a torque grid (pure).

    Parameters
    ----------
    model : the finger.
    ta_nmm : (m,) actuation torques, N·mm, all > 0.

    Returns
    -------
    dict of (m,) float64 arrays, in column order: ``ta_nmm``, ``tendon_force_n``
    (T = T_a/r_1), ``theta_a_rad``, ``ka_nmm_per_rad`` (secant, Eq. 15; +inf while every
    joint is still on its stop), ``tangent_stiffness_nmm_per_rad`` (dT_a/dθ_a from the
    right; +inf while nothing moves), ``tendon_displacement_mm`` (l = r_1·θ_a) and one
    ``theta_<joint>_rad`` per joint.
    """
    ta = np.asarray(ta_nmm, dtype=float)
    theta = joint_angles(model, ta)
    cols: dict[str, Any] = {
        "ta_nmm": ta,
        "tendon_force_n": ta / model.moment_arm_mm[0],
        "theta_a_rad": actuator_angle(model, ta),
        "ka_nmm_per_rad": secant_stiffness(model, ta),
        "tangent_stiffness_nmm_per_rad": tangent_stiffness(model, ta),
        "tendon_displacement_mm": tendon_displacement(model, ta),
    }
    for j, name in enumerate(model.names):
        cols[f"theta_{name}_rad"] = theta[:, j]
    return cols


@dataclass(frozen=True)
class ModelTables:
    """The two tables of ``softcontact tables``, as pyarrow tables, and their grids."""

    kc: pa.Table
    preshaping: pa.Table
    ta_nmm: NDArray[np.float64]
    fractions: NDArray[np.float64]
    links: NDArray[np.int64]


def build_tables(cfg: PipelineConfig) -> ModelTables:
    """Evaluate the K_c table and the preshaping curve of a pipeline (pure, no I/O)."""
    model = FingerModel.from_config(cfg.finger)
    ta = torque_grid(cfg.tables)
    fr = fraction_grid(cfg.tables)
    links = (
        np.asarray(cfg.tables.links, dtype=np.int64)
        if cfg.tables.links
        else np.arange(1, model.n_joints + 1, dtype=np.int64)
    )
    cols = kc_table(model, ta, fr, links)
    kc = pa.table(
        {
            "ta_nmm": pa.array(cols["ta_nmm"], pa.float64()),
            "link": pa.array(cols["link"], pa.int64()),
            "phalanx": pa.array(cols["phalanx"].tolist(), pa.string()),
            "position_fraction": pa.array(cols["position_fraction"], pa.float64()),
            "kc_nmm_per_rad": pa.array(cols["kc_nmm_per_rad"], pa.float64()),
        },
        schema=KC_TABLE_SCHEMA,
    )
    pre_cols = preshaping_columns(model, preshaping_torque_grid(cfg.tables))
    pre = pa.table({k: pa.array(v, pa.float64()) for k, v in pre_cols.items()})
    return ModelTables(kc=kc, preshaping=pre, ta_nmm=ta, fractions=fr, links=links)


def _parquet_bytes(table: pa.Table) -> bytes:
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink)
    return sink.getvalue().to_pybytes()


def _render(fn: Any, *args: Any, **kwargs: Any) -> bytes:
    buf = io.BytesIO()
    fn(*args, buf, **kwargs)
    return buf.getvalue()


def _fmt(x: float) -> str:
    return f"{x:g}"


def _kc_ranges(model: FingerModel, tables: ModelTables, torques: list[float]) -> dict[str, Any]:
    """K_c range per phalanx at each plot torque (on the table's fractions)."""
    from softcontact.model import kc_first_contact

    out: dict[str, Any] = {}
    for t in torques:
        per: dict[str, list[float]] = {}
        for phalanx in dict.fromkeys(model.phalanx[k - 1] for k in tables.links):
            vals = [
                kc_first_contact(model, t, int(k), tables.fractions * model.link_length_mm[k - 1])
                for k in tables.links
                if model.phalanx[k - 1] == phalanx
            ]
            per[phalanx] = _finite_range(np.concatenate(vals))
        out[_fmt(t)] = per
    return out


def run_tables(cfg: PipelineConfig, out: Path) -> CommandResult:
    """Write the K_c table, the preshaping table and the model figures into ``out``.

    Parameters
    ----------
    cfg : a validated pipeline.
    out : output folder (created if missing; other files in it are left alone).

    Returns
    -------
    CommandResult with exit code 0, a summary dict (files, row counts, key figures) and the
    same as text.

    Raises
    ------
    OutputError
        ``out`` exists and is not a folder, or a file cannot be written.
    """
    from softcontact.plotting import (
        plot_kc_dip,
        plot_kc_vs_position,
        plot_preshaping,
        plot_system_stiffness,
    )

    out = Path(out)
    if out.exists() and not out.is_dir():
        raise OutputError(f"{out}: exists and is not a folder")
    model = FingerModel.from_config(cfg.finger)
    tables = build_tables(cfg)
    t = cfg.tables
    fine_fr = np.round(np.linspace(0.0, 1.0, 101), _GRID_DECIMALS)
    plot_torques = list(t.plot_torques_nmm)

    payload: dict[str, bytes] = {
        KC_TABLE_FILE: _parquet_bytes(tables.kc),
        PRESHAPING_FILE: _parquet_bytes(tables.preshaping),
    }
    ta_pre = np.round(np.linspace(0.0, t.ta_max_nmm, 401), _GRID_DECIMALS)
    payload[FIG4_FILE] = _render(plot_preshaping, model, ta_pre)
    payload[FIG6_FILE] = _render(plot_system_stiffness, model, ta_pre[1:])
    fr8 = np.round(np.linspace(t.fraction_min, t.fraction_max, 91), _GRID_DECIMALS)
    payload[FIG8_FILE] = _render(plot_kc_vs_position, model, plot_torques, fr8, tables.links)
    dip_links = model.links_of("DIP")
    dip_link = int(dip_links[-1]) if dip_links.size else None
    dip_torques: list[float] = []
    if dip_link is not None:
        dip_torques = [float(x) for x in _dip_torques(t)]
        payload[FIG9_FILE] = _render(
            plot_kc_dip,
            model,
            dip_link,
            dip_torques,
            fine_fr,
            positions={"A": 0.4, "B": 0.8},
            boundary=cfg.estimate.dip_ab_boundary,
        )

    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{out}: cannot create output folder ({exc.strerror})") from None
    for name, data in payload.items():
        with atomic_file(out / name) as tmp:
            tmp.write_bytes(data)

    kc_vals = tables.kc.column("kc_nmm_per_rad").to_numpy()
    n_inf = int(np.sum(~np.isfinite(kc_vals)))
    ranges = _kc_ranges(model, tables, plot_torques)
    brk = breakaway_torques(model)
    pre = tables.preshaping
    ta_last = float(pre.column("ta_nmm")[-1].as_py()) if pre.num_rows else float("nan")
    summary: dict[str, Any] = {
        "command": "tables",
        "pipeline": cfg.source,
        "out": str(out),
        "files": sorted(payload),
        "kc_table": {
            "file": str(out / KC_TABLE_FILE),
            "rows": tables.kc.num_rows,
            "n_torques": int(tables.ta_nmm.size),
            "ta_nmm": [float(tables.ta_nmm[0]), float(tables.ta_nmm[-1])],
            "n_fractions": int(tables.fractions.size),
            "fractions": [float(tables.fractions[0]), float(tables.fractions[-1])],
            "links": [int(k) for k in tables.links],
            "kc_range_nmm_per_rad": _finite_range(kc_vals),
            "n_infinite": n_inf,
        },
        "preshaping": {
            "file": str(out / PRESHAPING_FILE),
            "rows": pre.num_rows,
            "theta_a_at_ta_max_rad": float(pre.column("theta_a_rad")[-1].as_py()),
            "ta_max_nmm": ta_last,
        },
        "breakaway_torques_nmm": {
            name: float(b) for name, b, e in zip(model.names, brk, model.elastic, strict=True) if e
        },
        "final_tangent_stiffness_nmm_per_rad": float(
            tangent_stiffness(model, float(np.max(brk)) + 1.0)
        ),
        "kc_range_per_phalanx_nmm_per_rad": ranges,
        "dip_figure": (
            {"link": dip_link, "torques_nmm": dip_torques} if dip_link is not None else None
        ),
    }
    return CommandResult(exit_code=EXIT_OK, summary=summary, text=_text(summary))


def _finite_range(v: NDArray[np.float64]) -> list[float] | None:
    """[min, max] of the finite values (JSON has no infinity), None if there are none."""
    f = v[np.isfinite(v)]
    return [float(f.min()), float(f.max())] if f.size else None


def _dip_torques(t: TablesConfig) -> NDArray[np.float64]:
    """Four to seven round torques spread over the table's range, for Fig. 9."""
    lo, hi = t.ta_min_nmm, t.ta_max_nmm
    for step in (0.1, 0.2, 0.25, 0.5, 1.0, 2.0, 2.5, 5.0, 10.0, 20.0, 25.0, 50.0, 100.0):
        vals = grid(math.ceil(lo / step - 1e-9) * step, hi, step)
        if vals[-1] <= hi + 1e-9 and vals.size <= 7:
            return vals
    return np.array([lo, hi])


def _text(s: dict[str, Any]) -> str:
    k = s["kc_table"]
    p = s["preshaping"]
    lines = [f"softcontact tables: wrote {len(s['files'])} files to {s['out']}"]
    for name in s["files"]:
        lines.append(f"  {name}")
    lines.append(
        f"K_c table: {k['rows']} rows = {k['n_torques']} torques "
        f"({_fmt(k['ta_nmm'][0])}-{_fmt(k['ta_nmm'][1])} N·mm) x {len(k['links'])} links x "
        f"{k['n_fractions']} fractions ({_fmt(k['fractions'][0])}-{_fmt(k['fractions'][1])}); "
        f"K_c {_range_text(k['kc_range_nmm_per_rad'])} N·mm/rad"
    )
    if k["n_infinite"]:
        lines.append(f"  {k['n_infinite']} rows have K_c = inf (no joint can move at that torque)")
    lines.append(
        f"preshaping: {p['rows']} rows up to {_fmt(p['ta_max_nmm'])} N·mm, "
        f"theta_a there {p['theta_a_at_ta_max_rad']:.4f} rad"
    )
    if s["breakaway_torques_nmm"]:
        brk = ", ".join(f"{n} {b:.3f}" for n, b in s["breakaway_torques_nmm"].items())
        lines.append(f"breakaway torques (N·mm): {brk}")
    if s["dip_figure"] is None:
        lines.append("no DIP phalanx in this finger: fig9_kc_dip.png not drawn")
    lines.append(
        f"tangent stiffness with every joint turning: "
        f"{s['final_tangent_stiffness_nmm_per_rad']:.3f} N·mm/rad"
    )
    for t, per in s["kc_range_per_phalanx_nmm_per_rad"].items():
        parts = ", ".join(f"{ph} {_range_text(r)}" for ph, r in per.items())
        lines.append(f"K_c at {t} N·mm (N·mm/rad): {parts}")
    return "\n".join(lines) + "\n"


def _range_text(r: list[float] | None) -> str:
    return "inf (rigid)" if r is None else f"{r[0]:.3f}-{r[1]:.3f}"

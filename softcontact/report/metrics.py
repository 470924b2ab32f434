"""The report's numbers: the paper's evaluation (Section 6, Figs. 13b, 15b, 17) as pure functions.

DataFrames in, DataFrames out; no file, no printing. Three steps:

1. :func:`per_log_table` joins the estimates (contacts.parquet) with the labels (and the
   simulator's truth, when there is one) into one row per (log_id, finger, closing), with
   the model's K_c at the labelled contact and a correct/wrong verdict per group.
2. :func:`summary_table` turns it into tidy rows ``section, group, metric, value, count, n,
   unit, definition`` (schema :data:`SUMMARY`).
3. :func:`confusion_table` counts true against estimated phalanx (schema :data:`CONFUSION`).

Definitions (each is also written into the ``definition`` column of the summary):

- **contact detection success rate** (Fig. 17, group 1): over every labelled closing that has
  an estimate, the share whose ``contact_detected`` equals the label's ``contact``.
- **phalanx success rate** (Fig. 17, group 2): over labelled true contacts whose contact was
  detected, the share whose estimated phalanx equals the label's (a detected contact with no
  phalanx call counts as wrong). Its ``end_to_end_rate`` divides the same count by every
  labelled true contact (missed contacts count as wrong).
- **DIP position success rate** (Fig. 17, group 3): over labelled true DIP contacts with an
  A/B label that were detected *and* called DIP, the share whose A/B call equals the label.
  This isolates the A/B decision, like the paper's group of DIP-only grasps; its
  ``end_to_end_rate`` divides by every labelled true DIP contact with an A/B label.
- **K_c against the model** (Figs. 13b, 15b): for a labelled contact that was detected, the
  model K_c is :func:`softcontact.model.kc_first_contact` at the labelled link and fraction
  and at the *measured* ``ta_contact_nmm``; the error is e = K_c,measured − K_c,model.
  Per true phalanx (and DIP A, DIP B, all): ``mae`` = mean |e|; ``sd`` = sample standard
  deviation (ddof = 1) of |e|, the spread that the paper pairs with its MAE
  (0.37 ± 0.22 and 0.53 ± 0.45 N·mm/rad); ``bias`` = mean e; ``rel_mae`` = mean |e| / K_c,model.
- **contact-time error** (only with truth.csv): Δt = t_contact,estimated − t_contact,true over
  detected true contacts with a true time; ``median_abs_error`` and ``p90_abs_error`` (numpy's
  linear-interpolation percentile) of |Δt|, ``max_abs_error``, ``median_error``. The same for
  the contact torque ΔT_a when truth.csv has ``ta_contact_nmm``.
- **false alarms**: over labelled no-contact closings with an estimate, the share with
  ``contact_detected``.
- **outcomes**: count of estimates per ``status``, over every estimate (labelled or not).
- **K_c distribution** (no labels needed): median, min and max of the measured K_c per
  estimated phalanx.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pyarrow as pa

from softcontact.model import FingerModel, kc_first_contact
from softcontact.schema import CLOSING_KEY

__all__ = [
    "CONFUSION",
    "ESTIMATED_CLASSES",
    "PER_LOG",
    "SUMMARY",
    "TRUE_CLASSES",
    "confusion_table",
    "model_kc_at_labels",
    "per_log_table",
    "summary_table",
]

#: summary.parquet: one tidy row per (section, group, metric).
SUMMARY = pa.schema(
    [
        ("section", pa.string()),  # success | detection | kc | timing | outcome | coverage | ...
        ("group", pa.string()),  # e.g. contact_detection, phalanx, MCP, DIP-A, all, ok
        ("metric", pa.string()),  # e.g. success_rate, mae, sd, median_abs_error, count
        ("value", pa.float64()),  # NaN when nothing was measured (n = 0)
        ("count", pa.int64()),  # successes for a rate; items measured otherwise
        ("n", pa.int64()),  # denominator of a rate; items measured otherwise
        ("unit", pa.string()),  # "1" (fraction), "N·mm/rad", "s", "N·mm", "" (a count)
        ("definition", pa.string()),
    ]
)

#: confusion.parquet: the full grid of true × estimated phalanx, zeros included.
CONFUSION = pa.schema(
    [
        ("true_phalanx", pa.string()),  # MCP | PIP | DIP | none (no contact)
        ("estimated_phalanx", pa.string()),  # MCP | PIP | DIP | none (not detected) | unclassified
        ("count", pa.int64()),
    ]
)

TRUE_CLASSES = ("MCP", "PIP", "DIP", "none")
ESTIMATED_CLASSES = ("MCP", "PIP", "DIP", "none", "unclassified")

#: per_log.parquet: estimates beside labels, one row per (log_id, finger, closing).
PER_LOG = pa.schema(
    [
        ("log_id", pa.string()),
        ("finger", pa.string()),
        ("closing", pa.int64()),  # 0-based index of the closing in its log
        ("labelled", pa.bool_()),
        ("estimated", pa.bool_()),
        ("verdict", pa.string()),
        ("label_line", pa.int64()),
        ("true_contact", pa.bool_()),
        ("true_link", pa.int64()),
        ("true_phalanx", pa.string()),
        ("true_position_fraction", pa.float64()),
        ("true_dip_position", pa.string()),
        ("contact_detected", pa.bool_()),
        ("t_contact_s", pa.float64()),
        ("ta_contact_nmm", pa.float64()),
        ("theta_a_contact_rad", pa.float64()),
        ("kc_measured_nmm_per_rad", pa.float64()),
        ("kc_sd_nmm_per_rad", pa.float64()),
        ("kc_model_nmm_per_rad", pa.float64()),  # the estimator's, at its own best guess
        ("phalanx", pa.string()),
        ("link", pa.int64()),
        ("position_fraction", pa.float64()),
        ("dip_position", pa.string()),
        ("confidence", pa.float64()),
        ("contact_mode", pa.string()),
        ("status", pa.string()),
        ("message", pa.string()),
        ("gain_correction", pa.float64()),  # measured / model preshaping stiffness
        ("kc_label_model_nmm_per_rad", pa.float64()),  # the model at the label (this report)
        ("kc_error_nmm_per_rad", pa.float64()),  # measured − label model
        ("true_t_contact_s", pa.float64()),
        ("dt_contact_s", pa.float64()),
        ("true_ta_contact_nmm", pa.float64()),
        ("dta_contact_nmm", pa.float64()),
        ("true_contact_mode", pa.string()),  # the simulator's, at first contact
        ("detection_correct", pa.bool_()),  # null when not in the detection group
        ("phalanx_correct", pa.bool_()),  # null when not in the phalanx group
        ("dip_correct", pa.bool_()),  # null when not in the DIP position group
    ]
)

_EST_COLS = (
    "contact_detected",
    "t_contact_s",
    "ta_contact_nmm",
    "theta_a_contact_rad",
    "kc_measured_nmm_per_rad",
    "kc_sd_nmm_per_rad",
    "kc_model_nmm_per_rad",
    "phalanx",
    "link",
    "position_fraction",
    "dip_position",
    "confidence",
    "contact_mode",
    "status",
    "message",
    "gain_correction",
)

DEFINITIONS = {
    ("success", "contact_detection", "success_rate"): (
        "labelled closings whose contact_detected equals the label's contact"
    ),
    ("success", "phalanx", "success_rate"): (
        "true contacts that were detected, with the right phalanx"
    ),
    ("success", "phalanx", "end_to_end_rate"): (
        "all true contacts, detected with the right phalanx (misses count as wrong)"
    ),
    ("success", "contact_mode", "success_rate"): (
        "detected true contacts whose contact_mode (sliding/sticking) is the simulator's at "
        "first contact (truth.csv)"
    ),
    ("success", "dip_position", "success_rate"): (
        "true DIP contacts detected and called DIP, with the right A/B position"
    ),
    ("success", "dip_position", "end_to_end_rate"): (
        "all true DIP contacts, detected, called DIP and with the right A/B position"
    ),
    ("detection", "true_contact", "detected_rate"): "true contacts that were detected",
    ("detection", "no_contact", "false_alarm_rate"): (
        "no-contact closings on which a contact was reported"
    ),
    ("kc", "*", "mae"): "mean |K_c,measured − K_c,model(label link, fraction, measured T_a)|",
    ("kc", "*", "sd"): "sample SD (ddof 1) of |K_c,measured − K_c,model|",
    ("kc", "*", "bias"): "mean (K_c,measured − K_c,model)",
    ("kc", "*", "rel_mae"): "mean |K_c,measured − K_c,model| / K_c,model",
    ("timing", "contact_time", "median_abs_error"): "median |t_est − t_true| (truth.csv)",
    ("timing", "contact_time", "p90_abs_error"): "90th percentile |t_est − t_true|",
    ("timing", "contact_time", "max_abs_error"): "max |t_est − t_true|",
    ("timing", "contact_time", "median_error"): "median (t_est − t_true): + means late",
    ("timing", "contact_torque", "median_abs_error"): "median |T_a,est − T_a,true| at contact",
    ("timing", "contact_torque", "p90_abs_error"): "90th percentile |T_a,est − T_a,true|",
    ("outcome", "*", "count"): "estimates with this status (labelled or not)",
    ("coverage", "estimates", "count"): "rows of contacts.parquet",
    ("coverage", "labelled", "count"): "estimates with a label",
    ("coverage", "unlabelled", "count"): "estimates with no label (not in any rate)",
    ("coverage", "labels_without_estimate", "count"): (
        "label rows with no estimate (not in any rate)"
    ),
    ("kc_distribution", "*", "median"): "median measured K_c of detected contacts",
    ("kc_distribution", "*", "min"): "smallest measured K_c",
    ("kc_distribution", "*", "max"): "largest measured K_c",
}


def _definition(section: str, group: str, metric: str) -> str:
    for key in ((section, group, metric), (section, "*", metric)):
        if key in DEFINITIONS:
            return DEFINITIONS[key]
    if section == "success" and group.startswith("phalanx."):
        return f"detected true {group.split('.', 1)[1]} contacts called {group.split('.', 1)[1]}"
    return ""


# --------------------------------------------------------------------------------------
# 1. the per-log table
# --------------------------------------------------------------------------------------


def model_kc_at_labels(
    model: FingerModel,
    ta_nmm: np.ndarray,
    link: np.ndarray,
    fraction: np.ndarray,
) -> np.ndarray:
    """Model K_c (N·mm/rad) of first contact at each labelled link and fraction.

    Parameters
    ----------
    model : the pipeline's finger.
    ta_nmm : (m,) actuation torque at contact (the measured one), N·mm.
    link : (m,) 1-based labelled link; values ≤ 0 mean unknown.
    fraction : (m,) labelled position fraction along that link (NaN when unknown).

    Returns
    -------
    (m,) K_c, NaN where torque, link or fraction is unknown or the torque is not > 0.
    """
    ta = np.asarray(ta_nmm, dtype=float)
    lk = np.asarray(link, dtype=np.int64)
    fr = np.asarray(fraction, dtype=float)
    out = np.full(ta.shape, np.nan)
    ok = np.isfinite(ta) & (ta > 0) & np.isfinite(fr) & (lk >= 1) & (lk <= model.n_joints)
    for k in np.unique(lk[ok]):
        sel = ok & (lk == k)
        c_mm = fr[sel] * model.link_length_mm[int(k) - 1]
        out[sel] = kc_first_contact(model, ta[sel], int(k), c_mm)
    out[~np.isfinite(out)] = np.nan
    return out


def per_log_table(
    contacts: pd.DataFrame,
    labels: pd.DataFrame | None,
    truth: pd.DataFrame | None,
    model: FingerModel,
) -> pd.DataFrame:
    """Estimates beside labels, one row per (log_id, finger, closing), columns of
    :data:`PER_LOG`.

    Parameters
    ----------
    contacts : :func:`softcontact.report.inputs.read_contacts` output.
    labels : :func:`softcontact.report.inputs.read_labels` output, or None.
    truth : :func:`softcontact.report.inputs.read_truth` output, or None.
    model : the finger, for the model K_c at the labelled contact.

    Rows: every estimate (``labelled`` False when no label names it) and every label with no
    estimate (``estimated`` False). The correctness columns are null outside their group
    (module docstring); ``verdict`` is one word for people: ``correct``, ``missed``,
    ``false alarm``, ``wrong phalanx``, ``unclassified``, ``wrong DIP position``,
    ``unlabelled`` or ``no estimate``.
    """
    est = contacts[[*CLOSING_KEY, *_EST_COLS]].copy()
    est["estimated"] = True
    if labels is not None:
        lab = labels.rename(
            columns={
                "line": "label_line",
                "contact": "true_contact",
                "link": "true_link",
                "phalanx": "true_phalanx",
                "position_fraction": "true_position_fraction",
                "dip_position": "true_dip_position",
            }
        ).copy()
        lab["labelled"] = True
        df = est.merge(lab, on=list(CLOSING_KEY), how="outer", sort=False)
    else:
        df = est.copy()
        for col in ("label_line", "true_link"):
            df[col] = pd.array([pd.NA] * len(df), dtype="Int64")
        df["true_contact"] = pd.array([pd.NA] * len(df), dtype="boolean")
        df["true_phalanx"] = None
        df["true_position_fraction"] = np.nan
        df["true_dip_position"] = None
        df["labelled"] = False
    df["estimated"] = df["estimated"].fillna(False).astype(bool)
    df["labelled"] = df["labelled"].fillna(False).astype(bool)
    df = df.sort_values(list(CLOSING_KEY), kind="stable").reset_index(drop=True)

    # model K_c at the label, with the measured contact torque
    true_link = pd.array(df["true_link"], dtype="Int64")
    link_np = np.asarray(true_link.fillna(0), dtype=np.int64)
    detected = _bool(df["contact_detected"])[0] & df["estimated"].to_numpy(dtype=bool)
    in_kc = df["labelled"].to_numpy(dtype=bool) & detected
    in_kc &= pd.array(df["true_contact"], dtype="boolean").fillna(False).to_numpy(dtype=bool)
    kc_lab = model_kc_at_labels(
        model,
        np.where(in_kc, df["ta_contact_nmm"].astype(float), np.nan),
        link_np,
        df["true_position_fraction"].astype(float).to_numpy(),
    )
    df["kc_label_model_nmm_per_rad"] = kc_lab
    df["kc_error_nmm_per_rad"] = df["kc_measured_nmm_per_rad"].astype(float) - kc_lab

    # truth (simulator): contact time and torque
    if truth is not None and len(truth):
        tr = truth.rename(
            columns={
                "t_contact_s": "true_t_contact_s",
                "ta_contact_nmm": "true_ta_contact_nmm",
                "contact_mode": "true_contact_mode",
            }
        )
        if "true_contact_mode" not in tr.columns:
            tr["true_contact_mode"] = None
        cols = [*CLOSING_KEY, "true_t_contact_s", "true_ta_contact_nmm", "true_contact_mode"]
        df = df.merge(tr[cols], on=list(CLOSING_KEY), how="left", sort=False)
    else:
        df["true_t_contact_s"] = np.nan
        df["true_ta_contact_nmm"] = np.nan
        df["true_contact_mode"] = None
    true_contact = pd.array(df["true_contact"], dtype="boolean")
    with_truth = in_kc  # detected true contacts
    df["dt_contact_s"] = np.where(
        with_truth, df["t_contact_s"].astype(float) - df["true_t_contact_s"].astype(float), np.nan
    )
    df["dta_contact_nmm"] = np.where(
        with_truth,
        df["ta_contact_nmm"].astype(float) - df["true_ta_contact_nmm"].astype(float),
        np.nan,
    )

    # correctness per group
    both = (df["labelled"] & df["estimated"]).to_numpy()
    tc = true_contact.fillna(False).to_numpy(dtype=bool)
    det = detected
    est_ph = df["phalanx"].astype(object)
    tru_ph = df["true_phalanx"].astype(object)
    est_dip = df["dip_position"].astype(object)
    tru_dip = df["true_dip_position"].astype(object)

    det_ok = pd.array([pd.NA] * len(df), dtype="boolean")
    det_ok[both] = det[both] == tc[both]
    in_ph = both & tc & det
    ph_ok = pd.array([pd.NA] * len(df), dtype="boolean")
    ph_ok[in_ph] = (est_ph[in_ph] == tru_ph[in_ph]).to_numpy(dtype=bool)
    in_dip = in_ph & (tru_ph == "DIP").to_numpy() & tru_dip.notna().to_numpy()
    in_dip &= (est_ph == "DIP").to_numpy()
    dip_ok = pd.array([pd.NA] * len(df), dtype="boolean")
    dip_ok[in_dip] = (est_dip[in_dip] == tru_dip[in_dip]).to_numpy(dtype=bool)
    df["detection_correct"] = det_ok
    df["phalanx_correct"] = ph_ok
    df["dip_correct"] = dip_ok

    verdict = np.full(len(df), "correct", dtype=object)
    verdict[~df["estimated"].to_numpy()] = "no estimate"
    verdict[~df["labelled"].to_numpy() & df["estimated"].to_numpy()] = "unlabelled"
    verdict[both & tc & ~det] = "missed"
    verdict[both & ~tc & det] = "false alarm"
    wrong_ph = in_ph & ~ph_ok.fillna(True).to_numpy(dtype=bool)
    verdict[wrong_ph & est_ph.notna().to_numpy()] = "wrong phalanx"
    verdict[wrong_ph & est_ph.isna().to_numpy()] = "unclassified"
    verdict[in_dip & ~dip_ok.fillna(True).to_numpy(dtype=bool)] = "wrong DIP position"
    df["verdict"] = verdict

    for col in ("label_line", "true_link", "link"):
        df[col] = pd.array(df[col], dtype="Int64")
    for col in ("true_contact", "contact_detected"):
        df[col] = pd.array(df[col], dtype="boolean")
    return df[PER_LOG.names]


# --------------------------------------------------------------------------------------
# 2. the summary
# --------------------------------------------------------------------------------------


def _rate(mask_ok: np.ndarray, mask_in: np.ndarray) -> tuple[float, int, int]:
    n = int(mask_in.sum())
    k = int((mask_ok & mask_in).sum())
    return (k / n if n else float("nan")), k, n


def _bool(col: pd.Series) -> tuple[np.ndarray, np.ndarray]:
    """(value, present) of a nullable boolean column."""
    arr = pd.array(col, dtype="boolean")
    return arr.fillna(False).to_numpy(dtype=bool), ~np.asarray(arr.isna(), dtype=bool)


def summary_table(per_log: pd.DataFrame) -> pd.DataFrame:
    """Tidy summary rows (schema :data:`SUMMARY`) from :func:`per_log_table`'s output.

    Without any labelled row, the success, detection, K_c-error and timing sections are
    left out (no rates are made up); outcomes, coverage and the K_c distribution remain.
    """
    rows: list[tuple] = []

    def add(section: str, group: str, metric: str, value: float, count: int, n: int, unit: str):
        rows.append(
            (
                section,
                group,
                metric,
                float(value),
                int(count),
                int(n),
                unit,
                _definition(section, group, metric),
            )
        )

    est = per_log["estimated"].to_numpy(dtype=bool)
    lab = per_log["labelled"].to_numpy(dtype=bool)
    both = est & lab
    if both.any():
        det_ok, det_in = _bool(per_log["detection_correct"])
        add("success", "contact_detection", "success_rate", *_rate(det_ok, det_in), "1")
        ph_ok, ph_in = _bool(per_log["phalanx_correct"])
        add("success", "phalanx", "success_rate", *_rate(ph_ok, ph_in), "1")
        tc, _ = _bool(per_log["true_contact"])
        _, k, _ = _rate(ph_ok, ph_in)
        n_tc = int((both & tc).sum())
        add("success", "phalanx", "end_to_end_rate", k / n_tc if n_tc else np.nan, k, n_tc, "1")
        dip_ok, dip_in = _bool(per_log["dip_correct"])
        add("success", "dip_position", "success_rate", *_rate(dip_ok, dip_in), "1")
        true_dip = both & tc & (per_log["true_phalanx"] == "DIP").to_numpy()
        true_dip &= per_log["true_dip_position"].notna().to_numpy()
        _, k, _ = _rate(dip_ok, dip_in)
        n_td = int(true_dip.sum())
        add(
            "success", "dip_position", "end_to_end_rate", k / n_td if n_td else np.nan, k, n_td, "1"
        )
        for ph in ("MCP", "PIP", "DIP"):
            sel = ph_in & (per_log["true_phalanx"] == ph).to_numpy()
            add("success", f"phalanx.{ph}", "success_rate", *_rate(ph_ok, sel), "1")
        mode_in = ph_in & per_log["true_contact_mode"].notna().to_numpy()
        mode_ok = (per_log["contact_mode"] == per_log["true_contact_mode"]).to_numpy(dtype=bool)
        if mode_in.any():
            add("success", "contact_mode", "success_rate", *_rate(mode_ok, mode_in), "1")

        det, _ = _bool(per_log["contact_detected"])
        add("detection", "true_contact", "detected_rate", *_rate(det, both & tc), "1")
        add("detection", "no_contact", "false_alarm_rate", *_rate(det, both & ~tc), "1")

        err = per_log["kc_error_nmm_per_rad"].to_numpy(dtype=float)
        kc_model = per_log["kc_label_model_nmm_per_rad"].to_numpy(dtype=float)
        has = np.isfinite(err) & np.isfinite(kc_model)
        tph = per_log["true_phalanx"].astype(object)
        tdip = per_log["true_dip_position"].astype(object)
        groups = {
            "MCP": (tph == "MCP").to_numpy(),
            "PIP": (tph == "PIP").to_numpy(),
            "DIP": (tph == "DIP").to_numpy(),
            "DIP-A": ((tph == "DIP") & (tdip == "A")).to_numpy(),
            "DIP-B": ((tph == "DIP") & (tdip == "B")).to_numpy(),
            "all": np.ones(len(per_log), dtype=bool),
        }
        for g, sel in groups.items():
            e = err[has & sel]
            m = kc_model[has & sel]
            n = e.size
            if g in ("DIP-A", "DIP-B") and n == 0:
                continue
            a = np.abs(e)
            add("kc", g, "mae", a.mean() if n else np.nan, n, n, "N·mm/rad")
            add("kc", g, "sd", a.std(ddof=1) if n > 1 else np.nan, n, n, "N·mm/rad")
            add("kc", g, "bias", e.mean() if n else np.nan, n, n, "N·mm/rad")
            add("kc", g, "rel_mae", (a / m).mean() if n else np.nan, n, n, "1")

        dt = per_log["dt_contact_s"].to_numpy(dtype=float)
        dt = dt[np.isfinite(dt)]
        if dt.size:
            a = np.abs(dt)
            n = dt.size
            add("timing", "contact_time", "median_abs_error", np.median(a), n, n, "s")
            add("timing", "contact_time", "p90_abs_error", np.percentile(a, 90), n, n, "s")
            add("timing", "contact_time", "max_abs_error", a.max(), n, n, "s")
            add("timing", "contact_time", "median_error", np.median(dt), n, n, "s")
        dta = per_log["dta_contact_nmm"].to_numpy(dtype=float)
        dta = dta[np.isfinite(dta)]
        if dta.size:
            a = np.abs(dta)
            n = dta.size
            add("timing", "contact_torque", "median_abs_error", np.median(a), n, n, "N·mm")
            add("timing", "contact_torque", "p90_abs_error", np.percentile(a, 90), n, n, "N·mm")

    n_est = int(est.sum())
    status = per_log.loc[est, "status"].astype(str)
    for s, c in sorted(status.value_counts().items(), key=lambda kv: (-kv[1], kv[0])):
        add("outcome", str(s), "count", c, c, n_est, "")
    det_all = per_log.loc[est, "contact_detected"].fillna(False).astype(bool)
    add("outcome", "contact_detected", "count", det_all.sum(), det_all.sum(), n_est, "")

    add("coverage", "estimates", "count", n_est, n_est, n_est, "")
    add("coverage", "labelled", "count", both.sum(), both.sum(), n_est, "")
    add("coverage", "unlabelled", "count", (est & ~lab).sum(), (est & ~lab).sum(), n_est, "")
    n_lwe = int((lab & ~est).sum())
    add("coverage", "labels_without_estimate", "count", n_lwe, n_lwe, int(lab.sum()), "")

    kc = per_log["kc_measured_nmm_per_rad"].to_numpy(dtype=float)
    eph = per_log["phalanx"].astype(object)
    for ph in ("MCP", "PIP", "DIP"):
        v = kc[est & (eph == ph).to_numpy() & np.isfinite(kc)]
        if v.size:
            n = v.size
            add("kc_distribution", ph, "median", np.median(v), n, n, "N·mm/rad")
            add("kc_distribution", ph, "min", v.min(), n, n, "N·mm/rad")
            add("kc_distribution", ph, "max", v.max(), n, n, "N·mm/rad")
    return pd.DataFrame(rows, columns=SUMMARY.names)


# --------------------------------------------------------------------------------------
# 3. the confusion matrix
# --------------------------------------------------------------------------------------


def confusion_table(per_log: pd.DataFrame) -> pd.DataFrame:
    """True against estimated phalanx over labelled closings with an estimate.

    ``true_phalanx`` is the label's (``none`` for no contact); ``estimated_phalanx`` is the
    call, ``none`` when no contact was detected and ``unclassified`` when one was detected
    without a phalanx. The full grid is returned (zeros included; the ``unclassified``
    column only when it occurs), schema :data:`CONFUSION`.
    """
    both = per_log["estimated"].to_numpy(dtype=bool) & per_log["labelled"].to_numpy(dtype=bool)
    sub = per_log[both]
    tc = pd.array(sub["true_contact"], dtype="boolean").fillna(False).to_numpy(dtype=bool)
    true_ph = np.where(tc, sub["true_phalanx"].astype(object), "none")
    det = pd.array(sub["contact_detected"], dtype="boolean").fillna(False).to_numpy(dtype=bool)
    est_ph = np.where(
        det, sub["phalanx"].astype(object).where(sub["phalanx"].notna(), "unclassified"), "none"
    )
    est_classes = [c for c in ESTIMATED_CLASSES if c != "unclassified"]
    if np.any(est_ph == "unclassified"):
        est_classes.append("unclassified")
    rows = []
    for t in TRUE_CLASSES:
        for e in est_classes:
            rows.append((t, e, int(np.sum((true_ph == t) & (est_ph == e)))))
    return pd.DataFrame(rows, columns=CONFUSION.names)

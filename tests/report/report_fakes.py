"""Fake estimates folders for the report tests (CONTACTS / TRACES schemas), built from the model.

A closing ramps T_a at 4 N·mm/s after a rest; it follows the model's free curve until the
contact torque, then the first-contact K_c slope of the labelled link and fraction. The
"estimate" is whatever the test says it is (detected, phalanx, K_c error), so that every
metric can be computed by hand.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from softcontact.config import load_pipeline
from softcontact.ingest.settings import ingest_settings, settings_digest
from softcontact.io.stagefolder import partition_name, write_manifest
from softcontact.model import FingerModel, actuator_angle, kc_first_contact
from softcontact.schema import CONTACTS, TRACES

CFG = load_pipeline()
MODEL = FingerModel.from_config(CFG.finger)
PHALANX_OF_LINK = MODEL.phalanx


@dataclass(frozen=True)
class Case:
    """One (log, finger): the truth and what the estimator said."""

    log_id: str
    contact: bool
    link: int | None = None
    fraction: float | None = None
    ta_contact_nmm: float = 16.0
    detected: bool | None = None  # default: = contact
    phalanx: str | None = "auto"  # "auto": the true phalanx
    dip_position: str | None = "auto"
    kc_error: float = 0.0  # measured − model
    status: str = "ok"
    dt_s: float = 0.0  # estimated − true contact time
    finger: str = "index"
    labelled: bool = True
    trace: bool = True


def true_phalanx(c: Case) -> str:
    return PHALANX_OF_LINK[c.link - 1] if c.contact else "none"


def true_dip(c: Case) -> str | None:
    if c.contact and c.link == 7:
        return "A" if c.fraction < 0.6 else "B"
    return None


def model_kc(c: Case) -> float:
    L = MODEL.link_length_mm[c.link - 1]
    return float(kc_first_contact(MODEL, c.ta_contact_nmm, c.link, c.fraction * L))


def _trace(c: Case, rate_hz: float = 200.0):
    rest_s, ramp = 0.5, 4.0
    t_end_ta = 22.0
    t = np.arange(0, rest_s + t_end_ta / ramp, 1.0 / rate_hz)
    ta = np.clip((t - rest_s) * ramp, 0.0, None)
    theta = actuator_angle(MODEL, ta)
    seg = np.where(t < rest_s, "rest", "preshaping").astype(object)
    t_c = math.nan
    if c.contact:
        kc = model_kc(c)
        th_c = float(actuator_angle(MODEL, c.ta_contact_nmm))
        after = ta > c.ta_contact_nmm
        theta = np.where(after, th_c + (ta - c.ta_contact_nmm) / kc, theta)
        t_c = rest_s + c.ta_contact_nmm / ramp
        seg[after] = "contact"
    rng = np.random.default_rng(abs(hash(c.log_id)) % 2**32)
    theta = theta + rng.normal(0, 0.002, t.size)
    ta_n = ta + rng.normal(0, 0.05, t.size)
    with np.errstate(divide="ignore", invalid="ignore"):
        ka = np.where(theta > 1e-6, ta_n / theta, np.nan)
    resid = actuator_angle(MODEL, np.clip(ta_n, 0, None)) - theta
    t0 = 1000.0  # an arbitrary clock origin
    return t + t0, ta_n, theta, ka, resid, seg, t_c + t0


def build(root: Path, cases: list[Case], *, truth: bool = True) -> tuple[Path, Path]:
    """Write ESTIMATES (contacts.parquet, traces/) and labels.csv (+ truth.csv) under root."""
    est = root / "estimates"
    (est / "traces").mkdir(parents=True)
    rows = {name: [] for name in CONTACTS.names}
    for c in cases:
        detected = c.contact if c.detected is None else c.detected
        tt, ta, th, ka, resid, seg, t_c = _trace(c)
        if c.trace:
            d = est / "traces" / partition_name(c.log_id)
            d.mkdir()
            tbl = pa.table(
                {
                    "log_id": [c.log_id] * tt.size,
                    "finger": [c.finger] * tt.size,
                    "closing": [0] * tt.size,
                    "t_s": tt,
                    "current_a": ta / 60.0,
                    "motor_position_rad": 3.0 + 160.0 * th,
                    "ta_nmm": ta,
                    "theta_a_rad": th,
                    "ka_nmm_per_rad": ka,
                    "residual_rad": resid,
                    "segment": list(seg),
                },
                schema=TRACES,
            )
            pq.write_table(tbl, d / "part-0.parquet")
        ph = true_phalanx(c) if c.phalanx == "auto" else c.phalanx
        if ph == "none":
            ph = None
        dip = (true_dip(c) if c.dip_position == "auto" else c.dip_position) if ph == "DIP" else None
        if detected and c.contact:
            kc = model_kc(c) + c.kc_error
            ta_c = c.ta_contact_nmm
            th_c = float(actuator_angle(MODEL, ta_c))
            t_est = t_c + c.dt_s
        elif detected:  # false alarm
            kc, ta_c, th_c, t_est = 12.0, 18.0, float(actuator_angle(MODEL, 18.0)), 1005.0
        else:
            kc = ta_c = th_c = t_est = None
            ph = dip = None
        vals = {
            "log_id": c.log_id,
            "finger": c.finger,
            "closing": 0,
            "t_start_s": float(tt[0]),
            "t_end_s": float(tt[-1]),
            "contact_detected": bool(detected),
            "t_contact_s": t_est,
            "ta_contact_nmm": ta_c,
            "theta_a_contact_rad": th_c,
            "kc_measured_nmm_per_rad": kc,
            "phalanx": ph,
            "link": c.link if detected and c.contact else None,
            "position_fraction": c.fraction if detected and c.contact else None,
            "dip_position": dip,
            "confidence": 0.9 if detected else 1.0,
            "status": c.status,
            "kc_sd_nmm_per_rad": 0.3 if kc is not None else None,
            "kc_model_nmm_per_rad": kc,
            "position_fraction_lo": None,
            "position_fraction_hi": None,
            "p_mcp": None,
            "p_pip": None,
            "p_dip": None,
            "p_dip_a": None,
            "contact_mode": "sliding" if detected else None,
            "p_sticking": 0.0 if detected else None,
            "opening_ratio": None,
            "contact_force_n": None,
            "gain_correction": 1.0 if kc is not None else None,
            "message": "",
        }
        for k, v in vals.items():
            rows[k].append(v)
    pq.write_table(pa.table(rows, schema=CONTACTS), est / "contacts.parquet")
    write_estimate_manifest(est)

    labels = root / "labels.csv"
    lines = ["log_id,finger,contact,link,phalanx,position_fraction,dip_position"]
    truth_lines = ["log_id,finger,t_contact_s,ta_contact_nmm,contact_mode"]
    for c in cases:
        if not c.labelled:
            continue
        if c.contact:
            lines.append(
                f"{c.log_id},{c.finger},true,{c.link},{true_phalanx(c)},{c.fraction},"
                f"{true_dip(c) or ''}"
            )
            t_c = 1000.0 + 0.5 + c.ta_contact_nmm / 4.0
            # The estimates all say sliding; the truth says sticking for the DIP-B contacts.
            mode = "sticking" if true_dip(c) == "B" else "sliding"
            truth_lines.append(f"{c.log_id},{c.finger},{t_c!r},{c.ta_contact_nmm!r},{mode}")
        else:
            lines.append(f"{c.log_id},{c.finger},false,,none,,")
            truth_lines.append(f"{c.log_id},{c.finger},,,")
    labels.write_text("\n".join(lines) + "\n")
    if truth:
        (root / "truth.csv").write_text("\n".join(truth_lines) + "\n")
    return est, labels


def write_estimate_manifest(est: Path, cfg=CFG) -> None:
    """The manifest ``estimate`` writes, so that ``report`` takes ``est`` as an estimate."""
    settings = ingest_settings(cfg)
    write_manifest(
        est,
        stage="estimate",
        cfg=cfg,
        inputs=[],
        ingest_settings=settings,
        ingest_settings_digest=settings_digest(settings),
    )

"""The tables that cross stage boundaries, as pyarrow schemas (docs/formats.md).

Readers, writers and stages import these so that a column is named and typed in one place.

Folder layouts::

    INGESTED/logs.parquet                  one row per (log, finger): LOGS
    INGESTED/samples/<partition>/*.parquet  per-sample actuation table: SAMPLES
    ESTIMATES/contacts.parquet             one row per (log, finger, closing): CONTACTS
    ESTIMATES/traces/<partition>/*.parquet  per-sample traces, every closing: TRACES

``<partition>`` is :func:`softcontact.io.stagefolder.partition_name` of the log id; every
table holds the id itself as its ``log_id`` string column.
"""

from __future__ import annotations

import pyarrow as pa

__all__ = [
    "CANONICAL",
    "CLOSING_COLUMNS",
    "CLOSING_KEY",
    "CONTACTS",
    "LABELS_COLUMNS",
    "LOGS",
    "SAMPLES",
    "STATUSES",
    "TRACES",
    "TRACES_ADDED",
]

#: What every reader backend returns (before signal conditioning), one row per sample.
CANONICAL = pa.schema(
    [
        ("log_id", pa.string()),
        ("finger", pa.string()),
        ("t_s", pa.float64()),  # the log's own clock
        ("current_a", pa.float64()),  # motor current, A, signed
        ("motor_position_rad", pa.float64()),  # motor shaft angle before the gearhead, rad
    ]
)

#: The ingested per-sample table, one file per log.
SAMPLES = pa.schema(
    [
        ("log_id", pa.string()),
        ("finger", pa.string()),
        ("t_s", pa.float64()),
        ("current_a", pa.float64()),
        ("motor_position_rad", pa.float64()),
        ("ta_nmm", pa.float64()),  # actuation torque T_a, filtered, friction-compensated
        ("theta_a_rad", pa.float64()),  # actuator angle θ_a, filtered, zero at initial rest
        ("theta_a_velocity_rad_s", pa.float64()),  # dθ_a/dt, filtered
        ("direction", pa.int8()),  # −1 opening, 0 rest (dead band), +1 closing
    ]
)

#: One row per (log, finger) in INGESTED/logs.parquet.
LOGS = pa.schema(
    [
        ("log_id", pa.string()),
        ("finger", pa.string()),
        ("source_path", pa.string()),
        ("format", pa.string()),  # csv | mcap-ros2 | mcap-json
        ("sha256", pa.string()),
        ("pipeline_digest", pa.string()),
        ("n_samples", pa.int64()),
        ("rate_hz", pa.float64()),
        ("t_start_s", pa.float64()),
        ("t_end_s", pa.float64()),
        ("status", pa.string()),  # ok | partial | failed | unmapped (no finger model)
        ("message", pa.string()),
    ]
)

#: Estimate statuses: ``ok`` and machine-readable reasons.
STATUSES = ("ok", "ambiguous", "no_motion", "too_short", "kc_out_of_range", "bad_input")

#: The columns that say which closing of a log a contacts or traces row belongs to
#: (:mod:`softcontact.estimate.segment`): its 0-based index and the time span of its
#: segment of the log (s, the log's clock). Older estimates without them are closing 0.
CLOSING_COLUMNS = ("closing", "t_start_s", "t_end_s")
#: The key of one closing in contacts.parquet, labels, truth and the report's tables.
CLOSING_KEY = ("log_id", "finger", "closing")

#: ESTIMATES/contacts.parquet: docs/formats.md's columns first, then ours.
CONTACTS = pa.schema(
    [
        ("log_id", pa.string()),
        ("finger", pa.string()),
        ("closing", pa.int64()),  # 0-based index of the closing in the log
        ("t_start_s", pa.float64()),  # the closing's segment of the log, s
        ("t_end_s", pa.float64()),
        ("contact_detected", pa.bool_()),
        ("t_contact_s", pa.float64()),
        ("ta_contact_nmm", pa.float64()),
        ("theta_a_contact_rad", pa.float64()),
        ("kc_measured_nmm_per_rad", pa.float64()),
        ("phalanx", pa.string()),
        ("link", pa.int64()),
        ("position_fraction", pa.float64()),
        ("dip_position", pa.string()),
        ("confidence", pa.float64()),
        ("status", pa.string()),
        # ---- beyond docs/formats.md
        ("kc_sd_nmm_per_rad", pa.float64()),  # 1-sigma uncertainty of the measured K_c
        ("kc_model_nmm_per_rad", pa.float64()),  # model K_c at the best link and fraction
        ("position_fraction_lo", pa.float64()),  # central 95 % of the position posterior
        ("position_fraction_hi", pa.float64()),
        ("p_mcp", pa.float64()),  # phalanx probabilities
        ("p_pip", pa.float64()),
        ("p_dip", pa.float64()),
        ("p_dip_a", pa.float64()),  # p(position A | DIP) (null unless the call is DIP)
        ("contact_mode", pa.string()),  # sliding | sticking (null without contact)
        ("p_sticking", pa.float64()),  # posterior probability of the sticking hypothesis
        ("opening_ratio", pa.float64()),  # opening / closing stiffness above contact
        ("contact_force_n", pa.float64()),  # Eq. 12 at the end of the K_c window
        # measured / model preshaping stiffness: K_c and ta_contact are divided by it
        ("gain_correction", pa.float64()),
        ("message", pa.string()),
    ]
)

#: ESTIMATES/traces/<partition>/: what the estimate used, per sample. Traces written before
#: ``closing``, ``current_a`` and ``motor_position_rad`` existed read as closing 0 and NaN.
TRACES_ADDED = ("closing", "current_a", "motor_position_rad")
TRACES = pa.schema(
    [
        ("log_id", pa.string()),
        ("finger", pa.string()),
        ("closing", pa.int64()),  # the closing whose segment holds the sample
        ("t_s", pa.float64()),
        ("current_a", pa.float64()),  # the motor current as logged (A)
        ("motor_position_rad", pa.float64()),  # the motor angle as logged (rad, motor side)
        ("ta_nmm", pa.float64()),
        ("theta_a_rad", pa.float64()),
        ("ka_nmm_per_rad", pa.float64()),  # secant system stiffness T_a/θ_a (Eq. 15)
        ("residual_rad", pa.float64()),  # θ_a,free(T_a) − θ_a: lag behind the free curve
        ("segment", pa.string()),  # rest | preshaping | contact
    ]
)

#: labels.csv columns (docs/formats.md).
LABELS_COLUMNS = (
    "log_id",
    "finger",
    "contact",
    "link",
    "phalanx",
    "position_fraction",
    "dip_position",
)

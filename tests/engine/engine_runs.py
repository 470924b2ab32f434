"""Engine closings through softcontact's real stages, for the engine tests.

Kept apart from :mod:`tests.engine.contact_engine`, the independent judge: this module is
the user's side (write the logs, ingest, estimate with a pipeline file).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd

from softcontact.config import PipelineConfig, load_pipeline
from softcontact.estimate.commands import run_estimate
from softcontact.ingest.commands import run_ingest
from softcontact.progress import NULL
from tests.engine.contact_engine import ClosingSpec, Effects, Finger, simulate_closing

#: Preload factors per joint (1 for the joints without one): the three elastic joints break
#: away at 11.4, 12.5 and 13.4 N·mm, as in a real finger 10 % off its datasheet.
PRELOAD_SCALE = (1.04, 1.0, 1.0, 1.0, 1.12, 1.0, 0.95)


def staggered_finger(lag_s: float = 0.0) -> tuple[Finger, Finger, float]:
    """(nominal, the finger with :data:`PRELOAD_SCALE`, its last breakaway T_a in N·mm)."""
    nominal = Finger.from_pipeline(load_pipeline(), tau=lag_s)
    f = replace(nominal, th0=nominal.th0 * np.array(PRELOAD_SCALE))
    return nominal, f, float(np.where(f.elastic, f.k * f.th0 / f.X, 0.0).max())


def estimated(
    out: Path, specs: list[ClosingSpec], finger: Finger, effects: Effects, pipeline_text: str
) -> tuple[pd.DataFrame, pd.DataFrame, Path, PipelineConfig]:
    """The closings written by the engine into ``out/logs``, ingested and estimated with the
    pipeline ``pipeline_text``: (contacts, the engine's truth, the logs' folder, pipeline)."""
    logs = out / "logs"
    logs.mkdir()
    rows = [simulate_closing(s, finger, effects, logs) for s in specs]
    (out / "pipeline.toml").write_text(pipeline_text)
    cfg = load_pipeline(out / "pipeline.toml")
    assert run_ingest([logs], cfg, out / "ing", force=True, progress=NULL).exit_code == 0
    assert run_estimate(out / "ing", cfg, out / "est", force=True).exit_code == 0
    contacts = pd.read_parquet(out / "est" / "contacts.parquet").set_index("log_id")
    return contacts, pd.DataFrame(rows).set_index("log_id"), logs, cfg

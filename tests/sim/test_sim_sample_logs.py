"""The shipped ``sample_logs/`` folder (made by bench/make_sample_logs.py)."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

ROOT = Path(__file__).resolve().parents[2] / "sample_logs"


def test_sample_logs_layout_and_size():
    logs = sorted((ROOT / "logs").iterdir())
    assert 20 <= len(logs) <= 30
    assert sum(p.stat().st_size for p in logs) < 5 * 1024 * 1024
    labels = pd.read_csv(ROOT / "labels.csv", dtype=str, keep_default_na=False)
    assert set(labels.log_id) == {p.stem for p in logs}
    assert {p.suffix for p in logs} == {".csv", ".mcap"}
    assert set(labels.contact) == {"true", "false"}
    assert set(labels.dip_position) == {"", "A", "B"}
    multi = labels.groupby("log_id").finger.nunique()
    multi_ids = list(multi[multi > 1].index)
    assert multi_ids
    with open(ROOT / "logs" / f"{multi_ids[0]}.mcap", "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        _, _, _, ros = next(iter(reader.iter_decoded_messages()))
    assert sorted(ros.name) == sorted(labels[labels.log_id == multi_ids[0]].finger)

"""A contact just past the last breakaway, under a lag, estimated with the datasheet finger.

The gain correction divides K_c by the preshaping slope over the model's. A real finger's
joints break away elsewhere than the pipeline's model says, and a lag rounds each corner;
a contact a few tenths of a N·mm past the last breakaway then has a preshaping span that
still holds the stiffer part of the corner (1.3–1.6× the model's slope on these closings).
That is no gain error: taking it for one divided a PIP contact's K_c into the MCP range.

The closings come from the independent engine (80 ms lag, staggered breakaways at 11.4,
12.5 and 13.4 N·mm), through the real ingest and estimate stages with the nominal
pipeline and the engine's lag, and are judged by the engine's first contact.
"""

from __future__ import annotations

import pytest

from softcontact.config import load_pipeline
from tests.engine.contact_engine import ClosingSpec, Effects, true_pipeline_text
from tests.engine.engine_runs import estimated, staggered_finger

LAG_S = 0.08
CASES = [  # (drive, PIP link, fraction, T_a past the last breakaway, N·mm)
    ("ramp", 5, 0.6, 0.3),
    ("servo", 6, 0.5, 0.3),
    ("ramp", 5, 0.6, 0.6),
    ("servo", 6, 0.5, 0.6),
]


@pytest.fixture(scope="module")
def contacts(tmp_path_factory):
    out = tmp_path_factory.mktemp("gain_off")
    nominal, f, tb = staggered_finger(LAG_S)
    specs = [
        ClosingSpec(f"c{k}", d, link, fr, tb + past, 6.0, seed=300 + k)
        for k, (d, link, fr, past) in enumerate(CASES)
    ]
    # The datasheet finger with the engine's lag: the breakaways are the model's, not f's.
    text = true_pipeline_text(load_pipeline(), nominal, nominal, LAG_S)
    est, truth, _, _ = estimated(out, specs, f, Effects(lag_s=LAG_S), text)
    return est, truth


@pytest.mark.parametrize("log_id", [f"c{k}" for k in range(len(CASES))])
def test_a_corner_in_the_preshaping_span_is_not_taken_for_a_gain_error(contacts, log_id):
    est, truth = contacts
    row = est.loc[log_id]
    assert truth.loc[log_id, "link"] in (5, 6)  # the engine met the PIP phalanx first
    assert row["contact_detected"], row["message"]
    assert abs(row["gain_correction"] - 1.0) <= load_pipeline().estimate.max_gain_correction
    assert row["phalanx"] == "PIP", row.to_dict()

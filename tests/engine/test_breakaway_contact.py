"""A contact just after the last joint leaves its stop, on the independent contact engine.

When a real finger's joints break away at different torques, an object can be met a few
hundredths of a N·mm after the last breakaway. The estimator's scan starts past that
breakaway, so such a contact had no preshaping side and went unseen; before it the free
curve is stiffer (a joint still held), so no window reaching back across it sees a jump.
These closings come from the engine (not our simulator), are estimated with the engine's
true finger through the real ingest and estimate stages, and are judged by the engine's
first contact. Free closings of the same finger must stay free.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from softcontact.config import load_pipeline
from softcontact.online import OnlineEstimator
from tests.engine.contact_engine import ClosingSpec, Effects, true_pipeline_text
from tests.engine.engine_runs import estimated, staggered_finger

CASES = [  # (drive, link, fraction, radius mm)
    ("ramp", 7, 0.8, 14.0),
    ("servo", 5, 0.3, 5.0),
    ("ramp", 1, 0.4, 24.0),
    ("servo", 7, 0.3, 9.0),
]


@pytest.fixture(scope="module")
def corpus(tmp_path_factory):
    """The engine's closings of one finger with staggered breakaways, the true pipeline,
    ingested and estimated; (contacts, truth, last breakaway T_a, the logs' folder, the
    true pipeline)."""
    out = tmp_path_factory.mktemp("breakaway")
    nominal, f, tb = staggered_finger()
    breakaway = np.where(f.elastic, f.k * f.th0 / f.X, 0.0)
    assert np.sort(breakaway[f.elastic])[-2] < tb - 0.5  # staggered, as the test needs
    specs = [
        ClosingSpec(f"c{k}", d, link, fr, tb + 0.05, r, seed=100 + k)
        for k, (d, link, fr, r) in enumerate(CASES)
    ] + [ClosingSpec(f"free_{d}", d, seed=200 + k) for k, d in enumerate(("ramp", "servo"))]
    text = true_pipeline_text(load_pipeline(), nominal, f, 0.0)
    contacts, truth, logs, true = estimated(out, specs, f, Effects(), text)
    return contacts, truth, tb, logs, true


@pytest.mark.parametrize("log_id", [f"c{k}" for k in range(len(CASES))])
def test_a_contact_at_the_last_breakaway_is_found_at_its_instant(corpus, log_id):
    contacts, truth, tb, _, _ = corpus
    row, true = contacts.loc[log_id], truth.loc[log_id]
    assert true["ta_contact_nmm"] == pytest.approx(tb + 0.05, abs=0.1)  # where it was placed
    assert row["contact_detected"], row["message"]
    assert abs(row["t_contact_s"] - true["t_contact_s"]) < 0.05
    phalanx = {1: "MCP", 5: "PIP", 7: "DIP"}[int(true["link"])]
    # Right, or not confident: never a confident wrong call.
    assert row["phalanx"] == phalanx or row["status"] != "ok", row.to_dict()


@pytest.mark.parametrize("log_id", [f"c{k}" for k in range(len(CASES))])
def test_the_run_says_how_it_found_the_contact_after_learning_its_friction_prior(corpus, log_id):
    """The run classifies every contact again under the friction prior it learned from
    them (docs/model.md §9.3); the note that the contact was found on the straightened
    θ_a, which the first classification carried, is still there."""
    contacts, *_ = corpus
    assert "breakpoints taken out" in contacts.loc[log_id, "message"]


@pytest.mark.parametrize("log_id", ["free_ramp", "free_servo"])
def test_a_free_closing_of_that_finger_stays_free(corpus, log_id):
    contacts, *_ = corpus
    assert not contacts.loc[log_id, "contact_detected"], contacts.loc[log_id, "message"]


@pytest.mark.parametrize("log_id", [f"c{k}" for k in range(len(CASES))])
def test_online_the_contact_at_the_breakaway_is_named_while_the_finger_closes(corpus, log_id):
    """The online detector cannot see these either; the offline second look, run on the
    closing so far, names the instant before the finger opens, and the class is offline's."""
    contacts, truth, _, logs, true = corpus
    log = pd.read_csv(logs / f"{log_id}.csv")
    t, cur, phi = (log.iloc[:, j].to_numpy() for j in range(3))
    online = OnlineEstimator(true)
    events = online.update(t, cur, phi) + online.finish()
    kinds = [e.kind for e in events]
    assert kinds == ["contact", "classified", "released"], kinds
    contact, classified, released = events
    assert abs(contact.data["t_s"] - truth.loc[log_id, "t_contact_s"]) < 0.05
    assert contact.data["trigger"] == "breakaway"
    assert contact.emitted_at_s < released.emitted_at_s - 0.5  # not at the release
    offline = contacts.loc[log_id]
    assert classified.data["phalanx"] == offline["phalanx"]
    assert classified.data["t_s"] == pytest.approx(offline["t_contact_s"], abs=1e-6)

"""The opening's stiffness over the closing's, from softcontact's model and through the
estimator, against the independent engine.

A contact that slipped while the finger closed slides back on the opening with its
friction turned round: just above contact the opening is softer than the closing by
K_c(−μ)/K_c(+μ). A frictionless or a sticking contact retraces its path (docs/model.md
§9.2). The estimator weighs that ratio within the DIP: it tells a contact slipping with
friction at A from a frictionless one at B, which read the same K_c.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from softcontact.config import load_pipeline
from softcontact.estimate.classify import model_opening_ratio_grid
from softcontact.estimate.detect import OPENING_STRETCH
from softcontact.model import FingerModel
from softcontact.online import OnlineEstimator
from tests.engine.contact_engine import (
    ClosingSpec,
    Effects,
    Engine,
    Finger,
    engine_loop,
    place_object,
    true_pipeline_text,
)
from tests.engine.engine_runs import estimated

CFG = load_pipeline()
MODEL = FingerModel.from_config(CFG.finger)
FINGER = Finger.from_pipeline(CFG, tau=0.0)


def _engine_ratio(fraction: float, radius: float, tc: float, mu: float) -> float:
    """The engine's quasi-static opening over closing slope on the estimator's stretch."""
    return _engine_stretch(fraction, radius, tc, mu)[0]


def _engine_stretch(fraction: float, radius: float, tc: float, mu: float) -> tuple[float, float]:
    """The engine's quasi-static opening over closing slope on the estimator's stretch, and
    the median T_a of the closing branch there."""
    eng = Engine(FINGER, place_object(FINGER, 7, fraction, tc, radius), radius, mu=mu)
    (t_up, th_up), (t_dn, th_dn) = engine_loop(eng, tc, 5.0)
    th_c = float(np.interp(tc, t_up, th_up))
    span = float(th_up.max()) - th_c
    lo, hi = (th_c + f * span for f in OPENING_STRETCH)
    up = (th_up >= lo) & (th_up <= hi)
    dn = (th_dn >= lo) & (th_dn <= hi)
    assert up.sum() >= 10 and dn.sum() >= 10
    ratio = np.polyfit(th_dn[dn], t_dn[dn], 1)[0] / np.polyfit(th_up[up], t_up[up], 1)[0]
    return float(ratio), float(np.median(t_up[up]))


def _model_ratio(fraction: float, tc: float, mu: float) -> float:
    grid = model_opening_ratio_grid(MODEL, np.array([tc]), np.array([fraction]), [mu])
    return float(grid[0, 0, 6, 0])


@pytest.mark.parametrize(
    ("fraction", "radius", "tc", "mu"),
    [(0.4, 12.0, 15.0, 0.6), (0.3, 15.0, 16.0, 0.3), (0.7, 10.0, 16.0, 0.6)],
)
def test_a_slipping_contact_opens_softer_as_the_model_says(fraction, radius, tc, mu):
    """The engine's slipping contacts read 0.55–0.8, and the model's first-contact
    K_c(−μ)/K_c(+μ) within the model error the estimator allows (0.06) plus a little: the
    engine's stretch lies past first contact, where the ratio has moved by 0.03–0.05."""
    engine, model = _engine_ratio(fraction, radius, tc, mu), _model_ratio(fraction, tc, mu)
    assert engine < 0.85
    assert engine == pytest.approx(model, abs=0.08)


@pytest.mark.parametrize(
    ("fraction", "radius", "tc", "mu"),
    [
        (0.4, 12.0, 15.0, 0.6),
        (0.3, 15.0, 16.0, 0.3),
        (0.7, 10.0, 16.0, 0.6),
        (0.6, 9.0, 17.0, 0.3),
        (0.5, 20.0, 16.5, 0.45),
    ],
)
def test_the_ratio_on_the_stretch_lies_between_the_model_at_contact_and_at_the_stretch(
    fraction, radius, tc, mu
):
    """The stretch lies past first contact, and with the load the model's first-contact
    ratio falls: the engine's ratio there lies between the model's at the contact's torque
    and at the stretch's, the range the estimator's prediction spans (the lower of the two,
    docs/model.md §9.2), and nearer neither end than 0.015 beyond it."""
    engine, t_stretch = _engine_stretch(fraction, radius, tc, mu)
    at_contact, at_stretch = _model_ratio(fraction, tc, mu), _model_ratio(fraction, t_stretch, mu)
    assert t_stretch > tc + 0.5
    assert at_stretch < at_contact
    assert at_stretch - 0.015 <= engine <= at_contact + 0.015


@pytest.mark.parametrize(
    ("fraction", "radius", "tc", "mu"), [(0.5, 10.0, 17.0, 0.0), (0.25, 17.0, 18.4, 0.6)]
)
def test_a_frictionless_or_sticking_contact_retraces_its_path(fraction, radius, tc, mu):
    """No slip, no hysteresis: the engine reads 1, and so does the model."""
    assert _engine_ratio(fraction, radius, tc, mu) == pytest.approx(1.0, abs=0.02)
    assert _model_ratio(fraction, tc, mu) == 1.0


@pytest.fixture(scope="module")
def corpus(tmp_path_factory):
    """Two engine ramp logs with their openings, ingested and estimated: a contact
    slipping with μ 0.6 at A and a frictionless one at B (the true finger's pipeline)."""
    root = tmp_path_factory.mktemp("opening")
    text = true_pipeline_text(CFG, FINGER, FINGER, 0.0)
    out = {}
    for name, spec, fx in (
        ("slip", ClosingSpec("slip_a", "ramp", 7, 0.4, 15.0, 12.0, seed=1), Effects(mu=0.6)),
        ("free", ClosingSpec("free_b", "ramp", 7, 0.75, 16.0, 10.0, seed=2), Effects()),
    ):
        (root / name).mkdir()
        contacts, truth, logs, cfg = estimated(root / name, [spec], FINGER, fx, text)
        out[spec.log_id] = (contacts.loc[spec.log_id], truth.loc[spec.log_id], logs, cfg)
    return out


def test_the_estimator_reads_the_opening_and_places_a_slipping_contact(corpus):
    """Through ingest and estimate: the contact slipping at A reads well below 1 and is
    called A; the frictionless one at B reads about 1 and is called B. μ 0.6 at A reads a
    K_c close to a frictionless contact further along the link, so without the opening
    this pair is where calls went wrong."""
    slip, truth, _, _ = corpus["slip_a"]
    free, _, _, _ = corpus["free_b"]
    assert truth["contact_mode"] == "sliding"
    assert slip["opening_ratio"] < 0.8
    assert slip["dip_position"] == "A"
    assert free["opening_ratio"] == pytest.approx(1.0, abs=0.1)
    assert free["dip_position"] == "B"


@pytest.mark.parametrize("log_id", ["slip_a", "free_b"])
def test_online_the_final_call_is_offlines(corpus, log_id):
    """Online, ``classified`` comes before the opening (its row has no opening ratio); the
    opening is weighed at the release, and where it changes the call ``reclassified``
    carries offline's row. The last call of the stream is offline's either way."""
    offline, _, logs, cfg = corpus[log_id]
    log = pd.read_csv(logs / f"{log_id}.csv")
    t, cur, phi = (log.iloc[:, j].to_numpy() for j in range(3))
    online = OnlineEstimator(cfg)
    events = online.update(t, cur, phi) + online.finish()
    kinds = [e.kind for e in events]
    assert kinds in (
        ["contact", "classified", "released"],
        ["contact", "classified", "reclassified", "released"],
    ), kinds
    classified = events[1]
    assert classified.data["opening_ratio"] is None
    last = events[-2].data
    assert last["dip_position"] == offline["dip_position"]
    assert last["phalanx"] == offline["phalanx"]
    if kinds[2] == "reclassified":
        assert last["opening_ratio"] == pytest.approx(offline["opening_ratio"], rel=1e-9)
        call = ("contact_detected", "phalanx", "link", "dip_position", "contact_mode", "status")
        assert [last[k] for k in call] != [classified.data[k] for k in call]

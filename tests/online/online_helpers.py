"""Closings with known truth for the online tests, and the offline estimate of them."""

from __future__ import annotations

from functools import cache

import numpy as np

from softcontact.config import load_pipeline
from softcontact.estimate.commands import estimate_closings
from softcontact.estimate.detect import EstimatorContext
from softcontact.online import OnlineEstimator
from softcontact.signal.actuation import actuation_table

CFG = load_pipeline()


@cache
def context() -> EstimatorContext:
    return EstimatorContext.from_pipeline(CFG)


@cache
def closing(link: int | None, fraction: float | None = None, drive: str = "ramp", seed: int = 3):
    """A simulated closing (2 mA noise): (t, current, position, truth)."""
    from softcontact.sim.commands import simulate_closing

    s = simulate_closing(
        CFG,
        link=link,
        fraction=fraction if link else None,
        ta_contact_nmm=17.0 if link else None,
        radius_mm=8.0 if link else None,
        drive=drive,
        noise_a=0.002,
        seed=seed,
    )
    return s.t_s, s.current_a, s.position_rad, s.truth


def offline(t: np.ndarray, cur: np.ndarray, phi: np.ndarray):
    """The offline estimate of each closing of a log (ingest's conversion, segmentation)."""
    import pandas as pd

    raw = pd.DataFrame({"t_s": t, "current_a": cur, "motor_position_rad": phi})
    return [c.estimate for c in estimate_closings(actuation_table(raw, CFG), context())]


def online(t: np.ndarray, cur: np.ndarray, phi: np.ndarray, chunk: int = 1) -> list:
    """The events of the online estimator fed ``chunk`` samples at a time (1: scalars)."""
    on = OnlineEstimator(CFG)
    events = []
    if chunk == 1:
        for a, b, c in zip(t.tolist(), cur.tolist(), phi.tolist(), strict=True):
            events += on.update(a, b, c)
    else:
        for i in range(0, t.size, chunk):
            sl = slice(i, i + chunk)
            events += on.update(t[sl], cur[sl], phi[sl])
    return events + on.finish()


def kinds(events: list) -> list[str]:
    return [e.kind for e in events]

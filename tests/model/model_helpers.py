"""Shared references of the model tests: the preshaping configuration written out, random
fingers, and the random-contact strategy of the property tests."""

from __future__ import annotations

import numpy as np
from hypothesis import strategies as st

from softcontact.model import FingerModel

#: Keyword strategies of a random first contact: a seed for the finger, its joint count, a
#: torque as a multiple of its last breakaway, a fraction along the link, and ``data`` to
#: draw the link.
RANDOM_CONTACT = {
    "seed": st.integers(0, 2**32 - 1),
    "n": st.integers(1, 8),
    "ta_scale": st.floats(0.2, 2.0),
    "frac": st.floats(0.02, 1.0),
    "data": st.data(),
}


def preshape_reference(model: FingerModel, ta: float) -> tuple[np.ndarray, np.ndarray]:
    """θ_j = max(0, X_j T_a/k_j − θ_j0) and the moving-joint mask (flexures, released joints)."""
    X = model.transmission
    theta = np.maximum(0.0, X * ta / model.stiffness_nmm_per_rad - model.preload_rad)
    moving = ~model.elastic | (X * ta > model.stiffness_nmm_per_rad * model.preload_rad)
    return theta, moving


def random_model(
    rng: np.random.Generator, n: int, *, with_flexure: bool = True, with_thickness: bool = False
) -> FingerModel:
    """A random chain of ``n`` joints, about half elastic (at least one flexure unless
    ``with_flexure`` is False); ``with_thickness`` draws a palmar half-thickness 0–6 mm too."""
    elastic = rng.random(n) < 0.5
    if with_flexure and elastic.all():
        elastic[rng.integers(n)] = False
    model = {
        "moment_arm_mm": rng.uniform(1.5, 6.0, n),
        "stiffness_nmm_per_rad": np.where(elastic, rng.uniform(5, 30, n), rng.uniform(40, 300, n)),
        "preload_rad": np.where(elastic, rng.uniform(0.1, 1.2, n), 0.0),
        "link_length_mm": rng.uniform(5, 30, n),
    }
    h = float(rng.uniform(0.0, 6.0)) if with_thickness else 0.0
    return FingerModel(**model, elastic=elastic, phalanx=tuple(["MCP"] * n), half_thickness_mm=h)

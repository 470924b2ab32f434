"""One contact followed by continuation, sliding or sticking (rolling without slipping):
``softcontact.sim.contact.trace_single_contact`` against independent facts.

- Its first slope is the first-contact K_c of its mode, from the closed forms of
  docs/model.md §5 (``kc_first_contact``, ``kc_first_contact_sticking``).
- A sliding path is the general contact tracer's (``trace_contact``: another formulation,
  an active-set KKT solver) wherever nothing else happens.
- Along a sticking path the constraints hold: the palmar line stays tangent to the circle,
  and the tangent point has moved along the link by R times the link's rotation (rolling);
  for R = 0 the material point itself stays put.
- Every node is an equilibrium: the joint torques balance the contact force's moments,
  taken here from the link geometry, not from the tracer's gradients.
"""

from __future__ import annotations

import numpy as np
import pytest

from softcontact.errors import ModelError
from softcontact.model import kc_first_contact, kc_first_contact_sticking
from softcontact.model.kinetostatics import absolute_angles, contact_point, joint_positions
from softcontact.sim.contact import (
    palmar_gaps,
    place_object,
    trace_contact,
    trace_single_contact,
)

CASES = [(7, 0.3, 4.0, 15.0), (7, 0.7, 20.0, 18.0), (5, 0.5, 10.0, 16.0), (2, 0.5, 8.0, 17.0)]


def _path(model, link, fraction, radius, tc, rise, sticking, step=0.5):
    obj = place_object(model, link=link, fraction=fraction, ta_contact_nmm=tc, radius_mm=radius)
    p = trace_single_contact(
        model, obj, link=link, ta_start_nmm=tc, ta_end_nmm=tc + rise, sticking=sticking,
        step_nmm=step,
    )  # fmt: skip
    return obj, p


@pytest.mark.parametrize(("link", "fraction", "radius", "tc"), CASES)
@pytest.mark.parametrize("sticking", [False, True])
def test_first_slope_is_the_modes_first_contact_kc(model, link, fraction, radius, tc, sticking):
    _, p = _path(model, link, fraction, radius, tc, 1e-3, sticking, step=1e-3)
    slope = 1e-3 / (p.theta_a_rad[1] - p.theta_a_rad[0])
    c = fraction * model.link_length_mm[link - 1]
    first = kc_first_contact_sticking if sticking else kc_first_contact
    assert slope == pytest.approx(float(first(model, tc, link, c)), rel=1e-3)


@pytest.mark.parametrize(("link", "fraction", "radius", "tc"), CASES)
def test_sliding_path_is_the_general_tracers(model, link, fraction, radius, tc):
    obj, p = _path(model, link, fraction, radius, tc, 2.0, sticking=False)
    ref = trace_contact(model, obj, link=link, ta_start_nmm=tc, ta_end_nmm=tc + 2.0, step_nmm=0.05)
    assert np.allclose(p.theta_a_rad, np.interp(p.ta_nmm, ref.ta_nmm, ref.theta_a_rad), atol=1e-7)


@pytest.mark.parametrize(("link", "fraction", "radius", "tc"), CASES)
def test_sticking_path_rolls_without_slipping(model, link, fraction, radius, tc):
    obj, p = _path(model, link, fraction, radius, tc, 3.0, sticking=True)
    i = link - 1
    gap = palmar_gaps(model, p.theta_rad, obj)[0][:, i]
    assert np.max(np.abs(gap)) < 1e-9
    turned = absolute_angles(p.theta_rad)[:, i] - absolute_angles(p.theta_rad)[0, i]
    travelled = p.tangent_mm[:, i] - p.tangent_mm[0, i]
    assert np.all(turned[1:] >= 0)  # the link never opens (on link 2 it is held still)
    assert np.allclose(travelled, radius * turned, atol=1e-9)
    # Sticking is stiffer than sliding at every torque of the window.
    _, slide = _path(model, link, fraction, radius, tc, 3.0, sticking=False)
    assert np.all(np.diff(p.theta_a_rad) < np.diff(slide.theta_a_rad))


def test_an_edge_holds_its_material_point(model):
    _, p = _path(model, 7, 0.5, 0.0, 16.0, 3.0, sticking=True)
    c = 0.5 * model.link_length_mm[6]
    pts = contact_point(model, p.theta_rad, 7, np.full(len(p.ta_nmm), c), surface=True)
    assert np.max(np.linalg.norm(pts - pts[0], axis=1)) < 1e-9


@pytest.mark.parametrize("sticking", [False, True])
def test_every_node_is_an_equilibrium(model, sticking):
    """K(θ + θ0) − T_a X = Σ_k F·∂q/∂θ_k for the contact force F at the tangent point q:
    the normal force along the circle's normal, the friction force along the link."""
    _, p = _path(model, 7, 0.6, 12.0, 17.0, 3.0, sticking)
    th = p.theta_rad
    resid = model.stiffness_nmm_per_rad * (th + model.preload_rad) - np.outer(
        p.ta_nmm, model.transmission
    )
    free = (~model.elastic) | (th[0] > 0)
    P = joint_positions(model, th)
    alpha = absolute_angles(th)[:, 6]
    u = np.stack([np.sin(alpha), np.cos(alpha)], -1)
    q = contact_point(model, th, 7, p.tangent_mm[:, 6], surface=True)
    arms = q[:, None, :] - P[:, :7, :]  # (m, 7, 2): q − joint k
    moment_n = arms[..., 1] * np.cos(alpha)[:, None] - arms[..., 0] * -np.sin(alpha)[:, None]
    moment_t = arms[..., 1] * u[:, None, 0] - arms[..., 0] * u[:, None, 1]
    # Solve for the normal and tangential force magnitudes from the free joints; the
    # balance must then hold on every free joint (7 equations, 2 unknowns).
    for k in range(1, len(p.ta_nmm)):
        rows = [moment_n[k], moment_t[k]] if sticking else [moment_n[k]]
        A = np.stack(rows, axis=1)[free]
        f, *_ = np.linalg.lstsq(A, -resid[k][free], rcond=None)
        assert np.max(np.abs(A @ f + resid[k][free])) < 1e-7
        assert f[0] > 0  # the object pushes the finger (along −n)


def test_an_event_raises_or_ends_the_path(model):
    """At 24 N·mm a contact at 0.3 of the last link slides back toward its joint until the
    middle link touches too: an event the single-contact path does not cross."""
    obj = place_object(model, link=7, fraction=0.3, ta_contact_nmm=24.0, radius_mm=4.0)
    kw = dict(link=7, ta_start_nmm=24.0, ta_end_nmm=28.0, sticking=False, step_nmm=0.25)
    with pytest.raises(ModelError, match=r"another link touches|runs off"):
        trace_single_contact(model, obj, **kw)
    p = trace_single_contact(model, obj, stop_at_event=True, **kw)
    assert 24.0 < p.ta_nmm[-1] < 28.0
    general = trace_contact(model, obj, link=7, ta_start_nmm=24.0, ta_end_nmm=28.0, step_nmm=0.05)
    changed = np.any(general.in_contact != general.in_contact[0], axis=1)
    first_event = general.ta_nmm[np.argmax(changed)]
    assert p.ta_nmm[-1] <= first_event + 1e-9

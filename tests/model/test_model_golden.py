"""Golden values of the nominal finger (docs/model.md §1, §3, §5), from the shipped pipeline file.

The expected numbers are docs/model.md's own table, not outputs of the code.
"""

from __future__ import annotations

import numpy as np
import pytest

from softcontact.config import load_pipeline
from softcontact.model import (
    FingerModel,
    actuator_angle,
    breakaway_torques,
    flexure_stiffness,
    joint_angles,
    kc_eq30,
    kc_first_contact,
    secant_stiffness,
    tangent_stiffness,
)

# docs/model.md §5: (T_a, link) -> K_c at c/L = 0.2, 0.4, 0.6, 0.8
GOLDEN_KC = {
    (16.0, 1): (9.701, 9.701, 9.701, 9.701),
    (16.0, 4): (10.174, 10.220, 10.254, 10.280),
    (16.0, 5): (11.418, 12.558, 13.692, 14.799),
    (16.0, 6): (17.118, 18.142, 19.103, 19.996),
    (16.0, 7): (28.012, 35.758, 45.011, 55.818),
    (20.0, 7): (38.648, 53.936, 72.237, 92.836),
}
FRACTIONS = (0.2, 0.4, 0.6, 0.8)
# docs/model.md §1: link lengths L_j (mm)
LENGTHS = (14.0, 10.0, 10.0, 10.0, 13.0, 12.0, 22.0)


@pytest.fixture(scope="module")
def model() -> FingerModel:
    return FingerModel.from_config(load_pipeline().finger)


def test_nominal_parameters_match_model_md(model: FingerModel) -> None:
    np.testing.assert_allclose(model.moment_arm_mm, [5.0, 2.5, 2.5, 2.5, 4.0, 2.5, 3.0])
    np.testing.assert_allclose(
        model.stiffness_nmm_per_rad, [12.8, 107.1875, 107.1875, 107.1875, 10.24, 107.1875, 11.52]
    )
    np.testing.assert_allclose(model.preload_rad, [0.9375, 0, 0, 0, 0.9375, 0, 0.625])
    np.testing.assert_allclose(model.link_length_mm, LENGTHS)
    assert list(model.elastic) == [True, False, False, False, True, False, True]
    assert model.phalanx == ("MCP", "MCP", "MCP", "MCP", "PIP", "PIP", "DIP")


@pytest.mark.parametrize(("ta", "link"), sorted(GOLDEN_KC))
def test_kc_golden_closed_form(model: FingerModel, ta: float, link: int) -> None:
    c = np.array(FRACTIONS) * LENGTHS[link - 1]
    got = kc_first_contact(model, ta, link, c)
    np.testing.assert_allclose(got, GOLDEN_KC[(ta, link)], atol=1e-3, rtol=0)


@pytest.mark.parametrize(("ta", "link"), sorted(GOLDEN_KC))
def test_kc_golden_eq30(model: FingerModel, ta: float, link: int) -> None:
    got = [kc_eq30(model, ta, link, f * LENGTHS[link - 1]) for f in FRACTIONS]
    np.testing.assert_allclose(got, GOLDEN_KC[(ta, link)], atol=1e-3, rtol=0)


@pytest.mark.parametrize(
    ("ta", "theta_a", "ka"), [(16.0, 0.83677, 19.121), (20.0, 1.56159, 12.807)]
)
def test_preshaping_golden(model: FingerModel, ta: float, theta_a: float, ka: float) -> None:
    assert float(actuator_angle(model, ta)) == pytest.approx(theta_a, abs=1e-3)
    assert float(secant_stiffness(model, ta)) == pytest.approx(ka, abs=1e-3)


def test_stage_one_and_final_stiffness(model: FingerModel) -> None:
    # Stage 1 (preload overcoming): only the flexures bend, K_a = 107.19 constant, and the
    # tangent equals the secant there.
    ta = np.array([0.5, 3.0, 7.0, 11.9])
    np.testing.assert_allclose(secant_stiffness(model, ta), 107.19, atol=5e-3)
    np.testing.assert_allclose(tangent_stiffness(model, ta), 107.19, atol=5e-3)
    # Stage 2: every joint turns; the tangent is 1/Σ X²/k = 5.52 N·mm/rad.
    np.testing.assert_allclose(tangent_stiffness(model, [12.5, 16.0, 24.0]), 5.52, atol=5e-3)
    # The secant falls toward the tangent from above.
    ka = secant_stiffness(model, np.linspace(12.5, 60.0, 50))
    assert np.all(np.diff(ka) < 0)
    assert np.all(ka > 5.52)


def test_breakaway_torques_all_twelve(model: FingerModel) -> None:
    brk = breakaway_torques(model)
    np.testing.assert_allclose(brk[model.elastic], 12.0, atol=1e-12)
    np.testing.assert_allclose(brk[~model.elastic], 0.0, atol=0)
    # Just below 12 the elastic joints are on their stops, just above they turn.
    below = joint_angles(model, 12.0 - 1e-9)
    above = joint_angles(model, 12.0 + 1e-6)
    assert np.all(below[model.elastic] == 0)
    assert np.all(above[model.elastic] > 0)


@pytest.mark.parametrize("ta", [12.5, 14.0, 16.0, 20.0, 24.0, 40.0])
def test_human_like_angle_ratio(model: FingerModel, ta: float) -> None:
    th = joint_angles(model, ta)
    mcp, pip, dip = th[0], th[4], th[6]
    assert pip / mcp == pytest.approx(1.0, rel=1e-12)
    assert dip / mcp == pytest.approx(2.0 / 3.0, rel=1e-12)


def test_flexure_stiffness_eq1() -> None:
    # K = E·I/d, I = w·t³/12: 10 MPa · (12 · 3.5³ / 12) mm⁴ / 4 mm = 107.1875 N·mm/rad.
    assert float(flexure_stiffness(10.0, 12.0, 3.5, 4.0)) == pytest.approx(107.1875, rel=1e-14)
    assert 10.0 * 12.0 * 3.5**3 / 12.0 / 4.0 == 107.1875

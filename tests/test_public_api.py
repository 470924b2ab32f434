"""The public surface is a decision: pin the names :mod:`softcontact.model` exports."""

from __future__ import annotations

import softcontact.model as model
import softcontact.plotting as plotting
import softcontact.tables as tables

MODEL_API = {
    "FingerModel",
    "absolute_angles",
    "actuator_angle",
    "breakaway_torques",
    "contact_force",
    "contact_forces",
    "contact_point",
    "contact_rates",
    "contact_rates_sticking",
    "flexure_bending_angle",
    "flexure_stiffness",
    "free_joints",
    "gamma_row",
    "jacobian",
    "joint_angles",
    "joint_positions",
    "joint_torque_imbalance",
    "kc_at_configuration",
    "kc_eq30",
    "kc_first_contact",
    "kc_first_contact_friction",
    "kc_first_contact_sticking",
    "kc_sticking_kkt",
    "kc_table",
    "secant_stiffness",
    "sticking_friction_ratio",
    "tangent_compliance",
    "tangent_stiffness",
    "tangential_gamma_row",
    "tendon_displacement",
    "torque_from_actuator_angle",
}


def test_model_all_is_pinned() -> None:
    assert set(model.__all__) == MODEL_API
    assert len(model.__all__) == len(MODEL_API)  # no duplicates
    for name in MODEL_API:
        assert callable(getattr(model, name)), name


def test_tables_and_plotting_entry_points() -> None:
    assert "run_tables" in tables.__all__
    assert set(plotting.__all__) == {
        "PHALANX_COLOURS",
        "plot_kc_dip",
        "plot_kc_vs_position",
        "plot_preshaping",
        "plot_system_stiffness",
    }

"""The soft-finger model of docs/model.md: pure numpy, no I/O.

- :mod:`~softcontact.model.finger` — the chain as arrays, flexure stiffness (Eq. 1).
- :mod:`~softcontact.model.preshaping` — free closing θ(T_a), θ_a(T_a), K_a (Eqs. 2–4, 14, 15).
- :mod:`~softcontact.model.kinetostatics` — Γ, J, contact force (Eqs. 5–13).
- :mod:`~softcontact.model.stiffness` — first-contact K_c, closed form and Eq. 30 (Eqs. 16–30),
  frictionless, sticking and slipping on the friction cone.
"""

from softcontact.model.finger import FingerModel, flexure_bending_angle, flexure_stiffness
from softcontact.model.kinetostatics import (
    absolute_angles,
    contact_force,
    contact_forces,
    contact_point,
    gamma_row,
    jacobian,
    joint_positions,
    joint_torque_imbalance,
    tangential_gamma_row,
)
from softcontact.model.preshaping import (
    actuator_angle,
    breakaway_torques,
    free_joints,
    joint_angles,
    secant_stiffness,
    tangent_compliance,
    tangent_stiffness,
    tendon_displacement,
    torque_from_actuator_angle,
)
from softcontact.model.stiffness import (
    contact_rates,
    contact_rates_sticking,
    kc_at_configuration,
    kc_eq30,
    kc_first_contact,
    kc_first_contact_friction,
    kc_first_contact_sticking,
    kc_sticking_kkt,
    kc_table,
    sticking_friction_ratio,
)

__all__ = [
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
]

"""Signal conditioning: motor current and position → actuation torque and actuator angle.

See :mod:`softcontact.signal.actuation` (docs/model.md §2).
"""

from softcontact.signal.actuation import (
    actuation_arrays,
    actuation_table,
    actuation_torque_nmm,
    actuator_angle_rad,
    lowpass,
    motion_direction,
    rest_motor_position,
    velocity,
)

__all__ = [
    "actuation_arrays",
    "actuation_table",
    "actuation_torque_nmm",
    "actuator_angle_rad",
    "lowpass",
    "motion_direction",
    "rest_motor_position",
    "velocity",
]

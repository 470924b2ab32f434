"""The simulator: finger closings with known truth, as a servo controller logs them.

- :mod:`~softcontact.sim.contact` — quasi-static contact with a rigid circle (docs/model.md §6).
- :mod:`~softcontact.sim.drives` — current ramp and position servo with current limit.
- :mod:`~softcontact.sim.sensor` — motor current and angle, noise, quantisation (docs/model.md §2).
- :mod:`~softcontact.sim.writers` — CSV, MCAP-ROS 2, MCAP-JSON, labels.csv, truth.csv.
- :mod:`~softcontact.sim.commands` — :func:`simulate_closing` and ``softcontact simulate``.
"""

from softcontact.sim.commands import (
    Closing,
    ClosingTruth,
    SimulatedLog,
    run_simulate,
    simulate_closing,
    simulate_hand,
)

__all__ = [
    "Closing",
    "ClosingTruth",
    "SimulatedLog",
    "run_simulate",
    "simulate_closing",
    "simulate_hand",
]

"""softcontact: contact state of tendon-driven soft fingers from motor current and position.

The pipeline: :mod:`softcontact.ingest` (motor logs → actuation torque T_a and actuator
angle θ_a), :mod:`softcontact.estimate` (contact, phalanx, DIP position from the jump in
stiffness), :mod:`softcontact.report` (success rates, K_c against the model, plots);
:mod:`softcontact.sim` makes logs with known truth; :mod:`softcontact.model` is the physics.
"""

__version__ = "0.1.0"

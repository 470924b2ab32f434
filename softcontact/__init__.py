"""softcontact: contact state of tendon-driven soft fingers from motor current and position.

The pipeline: :mod:`softcontact.ingest` (motor logs → actuation torque T_a and actuator
angle θ_a), :mod:`softcontact.estimate` (contact, phalanx, DIP position from the jump in
stiffness), :mod:`softcontact.report` (success rates, K_c against the model, plots);
:mod:`softcontact.sim` makes logs with known truth; :mod:`softcontact.model` is the physics.

The notebook API (:mod:`softcontact.api`), imported on first use so that ``import
softcontact`` stays cheap::

    pipeline = softcontact.load_pipeline()                 # or load_pipeline("my.toml")
    fingers = softcontact.read_log("closing.csv", pipeline)  # {finger: DataFrame}
    est = softcontact.estimate_closing(fingers["index"], pipeline)
    contacts = softcontact.estimate_logs(["logs/"], pipeline)  # DataFrame of contacts
"""

from __future__ import annotations

from typing import Any

__version__ = "0.1.0"

__all__ = ["__version__", "estimate_closing", "estimate_logs", "load_pipeline", "read_log"]

_API = frozenset(__all__) - {"__version__"}


def __getattr__(name: str) -> Any:
    if name in _API:
        from softcontact import api

        return getattr(api, name)
    raise AttributeError(f"module 'softcontact' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | _API)

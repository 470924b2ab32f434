"""Online estimation: the contact state of a finger while it is still closing.

- :mod:`~softcontact.online.estimator` — :class:`OnlineEstimator`, one finger's stream;
- :mod:`~softcontact.online.causal` — the causal signal conditioning, per sample;
- :mod:`~softcontact.online.detector` — the cheap stiffness-jump trigger;
- :mod:`~softcontact.online.buffer` — the bounded sample buffer;
- :mod:`~softcontact.online.events` — :class:`Event`;
- :mod:`~softcontact.online.watch` — ``softcontact watch``: logs read as they grow.
"""

from softcontact.online.detector import DetectorSettings
from softcontact.online.estimator import OnlineEstimator, OnlineSettings
from softcontact.online.events import Event

__all__ = ["DetectorSettings", "Event", "OnlineEstimator", "OnlineSettings"]

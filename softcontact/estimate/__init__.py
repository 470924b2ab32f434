"""Estimation: contact, phalanx and DIP position from the actuation table (paper §5–6).

- :mod:`~softcontact.estimate.fitting` — vectorised line and hinge least squares.
- :mod:`~softcontact.estimate.detect` — per-finger segmentation, change point and K_c.
- :mod:`~softcontact.estimate.classify` — K_c against the model tables.
- :mod:`~softcontact.estimate.calibrate` — efficiency and friction from a free closing.
- :mod:`~softcontact.estimate.commands` — the ``estimate`` command.
"""

from softcontact.estimate.classify import Classification, KcTable, classify_kc
from softcontact.estimate.detect import EstimatorContext, FingerEstimate, estimate_finger

__all__ = [
    "Classification",
    "EstimatorContext",
    "FingerEstimate",
    "KcTable",
    "classify_kc",
    "estimate_finger",
]

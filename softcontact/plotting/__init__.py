"""Plots of softcontact (matplotlib, Agg backend: no screen needed).

- :mod:`~softcontact.plotting.model_figures` — the paper's Figs. 4, 6, 8 and 9 redrawn from
  the finger model (used by ``softcontact tables``).

Every function takes arrays or a :class:`~softcontact.model.FingerModel` and a path (or a
binary file object) and writes one PNG; none reads files or keeps global state.
"""

from softcontact.plotting.model_figures import (
    PHALANX_COLOURS,
    plot_kc_dip,
    plot_kc_vs_position,
    plot_preshaping,
    plot_system_stiffness,
)

__all__ = [
    "PHALANX_COLOURS",
    "plot_kc_dip",
    "plot_kc_vs_position",
    "plot_preshaping",
    "plot_system_stiffness",
]

"""Results a person can read at a glance: the paper's evaluation of contact estimates.

- :mod:`~softcontact.report.inputs` — read contacts.parquet, traces, labels.csv, truth.csv;
- :mod:`~softcontact.report.metrics` — success rates (Fig. 17), K_c against the model
  (Figs. 13b, 15b), contact-time errors, false alarms, confusion, outcomes: pure functions;
- :mod:`~softcontact.report.plots` — the PNGs (Figs. 11, 13b, 15b, 17);
- :mod:`~softcontact.report.html` — the static index.html;
- :mod:`~softcontact.report.commands` — :func:`run_report`, what ``softcontact report`` calls.
"""

from softcontact.report.commands import run_report

__all__ = ["run_report"]

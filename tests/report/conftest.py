"""Fixtures of the report tests: one hand-made estimates folder, reported once per module."""

from __future__ import annotations

from pathlib import Path

import pytest

from softcontact.report.commands import run_report
from tests.report.report_fakes import CFG, Case, build

# Torques and places chosen on docs/model.md's golden table, so that the model K_c at each label
# is a published number (the K_c column of the comment).
CASES = [
    Case("c01", True, 1, 0.5, kc_error=0.2, dt_s=0.01),  # MCP, 9.701, correct
    Case("c02", True, 4, 0.2, kc_error=-0.4, dt_s=-0.02),  # MCP, 10.174, correct
    Case("c03", True, 5, 0.6, kc_error=0.3, dt_s=0.03),  # PIP, 13.692, correct
    Case("c04", True, 6, 0.8, phalanx="MCP", kc_error=-1.0, dt_s=0.04),  # PIP 19.996 → MCP
    Case("c05", True, 7, 0.4, kc_error=0.5, dt_s=-0.05),  # DIP A, 35.758, correct
    Case("c06", True, 7, 0.8, ta_contact_nmm=20.0, dip_position="A", kc_error=-0.6),  # B → A
    Case("c07", True, 7, 0.6, ta_contact_nmm=20.0, dt_s=0.1),  # DIP B, 72.237, correct
    Case("c08", True, 1, 0.5, detected=False),  # missed
    Case("n09", False),  # correct no-contact
    Case("n10", False, detected=True, phalanx="MCP", status="ambiguous"),  # false alarm
    Case("u11", True, 3, 0.5, labelled=False),  # estimate without a label
]
GOLDEN_KC = {
    "c01": 9.701,
    "c02": 10.174,
    "c03": 13.692,
    "c04": 19.996,
    "c05": 35.758,
    "c06": 92.836,
    "c07": 72.237,
}


@pytest.fixture(scope="session")
def folder(tmp_path_factory) -> tuple[Path, Path, Path]:
    """(root, estimates, labels) with a label row m12 that has no estimate."""
    root = tmp_path_factory.mktemp("rep")
    est, labels = build(root, CASES)
    with open(labels, "a") as fh:
        fh.write("m12,index,true,5,PIP,0.4,\n")
    return root, est, labels


@pytest.fixture(scope="session")
def report(folder):
    """The labelled report: (out folder, CommandResult)."""
    root, est, labels = folder
    out = root / "report"
    return out, run_report(est, CFG, out, labels=labels, max_traces=12)


@pytest.fixture(scope="session")
def report_nolabels(folder):
    root, est, _ = folder
    out = root / "report_nolabels"
    return out, run_report(est, CFG, out, labels=None, max_traces=2)

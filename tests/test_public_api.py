"""The public surface is a decision: pin the names :mod:`softcontact` and
:mod:`softcontact.model` export, and run the README's example."""

from __future__ import annotations

import dataclasses
import re
import subprocess
import sys
from pathlib import Path

import softcontact.model as model
import softcontact.plotting as plotting
import softcontact.tables as tables

MODEL_API = {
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
}


def test_model_all_is_pinned() -> None:
    assert set(model.__all__) == MODEL_API
    assert len(model.__all__) == len(MODEL_API)  # no duplicates
    for name in MODEL_API:
        assert callable(getattr(model, name)), name


def test_tables_and_plotting_entry_points() -> None:
    assert "run_tables" in tables.__all__
    assert set(plotting.__all__) == {
        "PHALANX_COLOURS",
        "plot_kc_dip",
        "plot_kc_vs_position",
        "plot_preshaping",
        "plot_system_stiffness",
    }


TOP_LEVEL_API = {"__version__", "estimate_closing", "estimate_logs", "load_pipeline", "read_log"}
ROOT = Path(__file__).resolve().parents[1]


def test_top_level_all_is_pinned() -> None:
    import softcontact

    assert set(softcontact.__all__) == TOP_LEVEL_API
    assert len(softcontact.__all__) == len(TOP_LEVEL_API)
    for name in TOP_LEVEL_API - {"__version__"}:
        assert callable(getattr(softcontact, name)), name


def test_import_softcontact_is_cheap() -> None:
    code = "import sys, softcontact; print(sorted(m for m in ('numpy', 'pandas', 'pyarrow', "
    code += "'scipy', 'typer') if m in sys.modules))"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "[]"


def test_the_readme_example_runs(monkeypatch, capsys) -> None:
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    block = re.search(r"## From Python\n.*?```python\n(.*?)```", readme, re.S)
    assert block, "README: no python block under '## From Python'"
    code = block.group(1)
    for name in TOP_LEVEL_API - {"__version__"}:
        assert f"softcontact.{name}(" in code, name
    monkeypatch.chdir(ROOT)
    namespace: dict = {}
    exec(compile(code, "README.md", "exec"), namespace)
    est, contacts = namespace["est"], namespace["contacts"]
    assert dataclasses.is_dataclass(est) and est.to_dict()["contact_detected"] is True
    assert "traces" not in est.to_dict()
    assert len(contacts) == 30 and contacts["log_id"].str.startswith(("closing_", "hand_")).all()
    assert "closing_001" in capsys.readouterr().out

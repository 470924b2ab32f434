"""A plain install works: build the wheel, install it into a fresh venv (offline: no
dependencies downloaded, the test environment's site-packages lent to it) and run
``softcontact run`` on the sample logs from another folder."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.install


def _run(args: list[str | Path], **kw) -> subprocess.CompletedProcess:
    done = subprocess.run([str(a) for a in args], capture_output=True, text=True, **kw)
    assert done.returncode == 0, f"{args}\n{done.stdout}\n{done.stderr}"
    return done


def _wheel(tmp: Path) -> Path:
    src = tmp / "src"
    shutil.copytree(
        ROOT / "softcontact", src / "softcontact", ignore=shutil.ignore_patterns("__pycache__")
    )
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, src / name)
    code = "import sys; from setuptools import build_meta as b; print(b.build_wheel(sys.argv[1]))"
    name = _run([sys.executable, "-c", code, tmp / "dist"], cwd=src).stdout.split()[-1]
    return tmp / "dist" / name


def _fresh_venv(tmp: Path, wheel: Path) -> Path:
    venv = tmp / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", venv])
    py = venv / "bin" / "python"
    _run(
        [
            sys.executable,
            "-m",
            "pip",
            "--python",
            py,
            "install",
            "-q",
            "--no-index",
            "--no-deps",
            wheel,
        ]
    )
    purelib = _run([py, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"])
    # The dependencies: this environment's site-packages as a plain path (its .pth files,
    # the editable softcontact among them, are not processed).
    deps = Path(purelib.stdout.strip()) / "_test_deps.pth"
    deps.write_text(sysconfig.get_paths()["purelib"] + "\n", encoding="utf-8")
    return venv


def test_wheel_in_a_fresh_venv_runs_the_pipeline(tmp_path):
    venv = _fresh_venv(tmp_path, _wheel(tmp_path))
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    code = "import softcontact; print(softcontact.__file__)"
    where = _run([venv / "bin" / "python", "-c", code], cwd=elsewhere, env=env)
    assert Path(where.stdout.strip()).is_relative_to(venv)
    logs = ROOT / "sample_logs"
    done = _run(
        [
            venv / "bin" / "softcontact",
            "run",
            logs,
            "--labels",
            logs / "labels.csv",
            "--out",
            "out",
        ],
        cwd=elsewhere,
        env=env,
    )
    assert "Report:" in done.stdout
    out = elsewhere / "out"
    for name in ("ingested/manifest.json", "estimates/contacts.parquet", "report/index.html"):
        assert (out / name).is_file(), name

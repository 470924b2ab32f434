"""Shared fixtures of the simulator tests."""

from __future__ import annotations

import pytest

from softcontact.config import PipelineConfig, load_pipeline
from softcontact.model import FingerModel


@pytest.fixture(scope="session")
def cfg() -> PipelineConfig:
    return load_pipeline()


@pytest.fixture(scope="session")
def model(cfg: PipelineConfig) -> FingerModel:
    return FingerModel.from_config(cfg.finger)

"""Where the tests find the repository and the benchmarks' public copies."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from gala_core.scratch import shared_data_root

REPO_ROOT = Path(__file__).resolve().parents[2]


def actplan_root_path() -> Path:
    """``$ACTPLAN1K_ROOT`` or ``../shared/actplan1k`` beside the repo root."""
    return shared_data_root("actplan1k", "ACTPLAN1K_ROOT")


def alfred_root_path() -> Path:
    """``$ALFRED_ROOT`` or ``../shared/alfred`` beside the repo root."""
    return shared_data_root("alfred", "ALFRED_ROOT")


def missing_data(message: str):
    """Skip a test whose data copy is missing; under ``CI=true`` that is a failure."""
    if os.environ.get("CI") == "true":
        pytest.fail(message)
    pytest.skip(message)

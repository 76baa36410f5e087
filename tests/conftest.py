"""Shared fixtures: the real ActPlan-1K and ALFRED copies; support code is in tests/support/."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from tests.support.paths import actplan_root_path, alfred_root_path, missing_data

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("YOLO_OFFLINE", "true")


@pytest.fixture(scope="session")
def actplan_root() -> Path:
    root = actplan_root_path()
    if not (root / "bleu-cls").is_dir() and not (root / "annotation").is_dir():
        missing_data(f"ActPlan-1K data not found at {root} (set ACTPLAN1K_ROOT)")
    return root


@pytest.fixture(scope="session")
def alfred_root() -> Path:
    root = alfred_root_path()
    if not (root / "json_2.1.0").is_dir():
        missing_data(f"ALFRED data not found at {root} (set ALFRED_ROOT)")
    return root

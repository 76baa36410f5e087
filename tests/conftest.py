"""Shared fixtures: the real ActPlan-1K copy and the offline embedding model."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("YOLO_OFFLINE", "true")


def actplan_root_path() -> Path:
    """``$ACTPLAN1K_ROOT`` or ``../shared/actplan1k`` beside the repo root."""
    return Path(os.environ.get("ACTPLAN1K_ROOT", REPO_ROOT.parent / "shared" / "actplan1k"))


@pytest.fixture(scope="session")
def actplan_root() -> Path:
    root = actplan_root_path()
    if not (root / "bleu-cls").is_dir() and not (root / "annotation").is_dir():
        message = f"ActPlan-1K data not found at {root} (set ACTPLAN1K_ROOT)"
        if os.environ.get("CI") == "true":
            pytest.fail(message)
        pytest.skip(message)
    return root


def alfred_root_path() -> Path:
    """``$ALFRED_ROOT`` or ``../shared/alfred`` beside the repo root."""
    return Path(os.environ.get("ALFRED_ROOT", REPO_ROOT.parent / "shared" / "alfred"))


@pytest.fixture(scope="session")
def alfred_root() -> Path:
    root = alfred_root_path()
    if not (root / "json_2.1.0").is_dir():
        message = f"ALFRED data not found at {root} (set ALFRED_ROOT)"
        if os.environ.get("CI") == "true":
            pytest.fail(message)
        pytest.skip(message)
    return root

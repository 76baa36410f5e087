"""The environment of launched CPU process groups (``accelerate launch``, two 'nodes')."""

from __future__ import annotations

import os

from tests.support.paths import REPO_ROOT


def cpu_launch_env(**extra: str) -> dict[str, str]:
    """This environment for training processes on CPU: the checkout importable, one thread
    each, accelerate told there is no GPU, nothing fetched."""
    return {**os.environ, "PYTHONPATH": str(REPO_ROOT), "OMP_NUM_THREADS": "1",
            "HF_HUB_OFFLINE": "1", "ACCELERATE_USE_CPU": "true", "CUDA_VISIBLE_DEVICES": "",
            **extra}

"""Dataset adapters, selected by ``dataset.name``."""

from __future__ import annotations

from pathlib import Path

from gala_core.errors import ConfigError

DATASETS = ("actplan1k", "alfred", "demo")


def detect_dataset(root: str | Path) -> str:
    """The adapter that reads ``root``, recognised by its layout (ALFRED: ``json_2.1.0/``)."""
    from gala_core.benchmarks.alfred.dataset import is_alfred_root

    return "alfred" if is_alfred_root(root) else "actplan1k"


def load_dataset(name: str, root: str | Path, **kwargs):
    """Return (samples rows, dataset-level notes) for dataset ``name`` at ``root``."""
    if name == "actplan1k":
        from gala_core.benchmarks.actplan1k.dataset import load_instances

        return load_instances(root, **kwargs)
    if name == "alfred":
        from gala_core.benchmarks.alfred.dataset import load_instances as load_alfred

        return load_alfred(root, **kwargs)
    if name == "demo":
        from gala_core.benchmarks.demo.dataset import load_instances as load_demo

        return load_demo(root, **kwargs)
    raise ConfigError(f"unknown dataset.name {name!r}; known: {', '.join(DATASETS)}",
                      path="params.yaml")

"""Generated-household adapter (``dataset.name=demo``).

The data under ``dataset.root`` is written by the ``demo-data`` stage or ``gala demo-data``
(:mod:`gala_core.benchmarks.demo`) in the ActPlan-1K annotation layout, so the ActPlan-1K reader does
the reading; this adapter only checks that the root really is a generated dataset (its
``manifest.json``) and says how to make one when it is not.
"""

from __future__ import annotations

import json
from pathlib import Path

from gala_core.benchmarks.actplan1k.dataset import load_instances as load_annotation_tree
from gala_core.errors import DatasetError

MANIFEST = "manifest.json"
DATASET_NAME = "demo"
HOW_TO = "generate it with `dvc repro demo-data` or `gala demo-data --n 40 --out DIR`"


def load_instances(root: str | Path, **kwargs) -> tuple[list[dict], list[str]]:
    """Rows of every generated instance under ``root`` (see the ActPlan-1K adapter)."""
    root = Path(root)
    manifest = root / MANIFEST
    if not manifest.is_file():
        raise DatasetError(f"no generated demo dataset here (no {MANIFEST}); {HOW_TO}",
                           path=root)
    try:
        info = json.loads(manifest.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise DatasetError(f"unreadable manifest ({exc}); {HOW_TO}", path=manifest) from None
    if not isinstance(info, dict) or info.get("generator") != "gala demo-data":
        raise DatasetError(f"not a manifest written by gala demo-data; {HOW_TO}", path=manifest)
    rows, notes = load_annotation_tree(root, **kwargs)
    for row in rows:  # read by the ActPlan-1K reader, scored as generated (CORR_IS_GOAL)
        row["dataset"] = DATASET_NAME
    if len(rows) != info.get("n"):
        notes.append(f"{manifest}: lists {info.get('n')} instances, {len(rows)} found")
    return rows, notes


def twist_texts(root: str | Path) -> dict[str, str]:
    """``{sample_id prefix "<house>/<activity>/<variant>": what the twist is}`` from the
    manifest (generator version 2 on; empty for an older or missing manifest)."""
    try:
        info = json.loads((Path(root) / MANIFEST).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    twists = info.get("twists") if isinstance(info, dict) else None
    return {k: v["text"] for k, v in (twists or {}).items() if isinstance(v, dict) and v.get("text")}


def twist_of(texts: dict[str, str], sample_id: str) -> str:
    """The twist sentence of a sample id ``<house>/<activity>/<variant>/sample_<k>``."""
    return texts.get(sample_id.rsplit("/", 1)[0], "")

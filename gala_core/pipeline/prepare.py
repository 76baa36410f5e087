"""Stage prepare: a benchmark's release (benchmarks.<name>.root) -> samples.parquet."""

from __future__ import annotations

import collections
import logging
from pathlib import Path
from typing import Any

from gala_core.config import require, section
from gala_core.data import schema
from gala_core.data.io import write_json, write_table
from gala_core.pipeline.common import summarise_problems, summary

log = logging.getLogger("gala")


def prepare(params: dict[str, Any], out: str | Path, summary_out: str | Path | None = None,
            progress: bool = True) -> dict:
    from gala_core.benchmarks.registry import load_dataset

    cfg = section(params, "dataset")
    name = require(cfg, "name", str, "dataset")
    root = require(cfg, "root", str, f"benchmarks.{name}")
    prepare_cfg = section(params, "dataset.prepare")
    limit = require(prepare_cfg, "max_per_split", int, f"benchmarks.{name}.prepare")
    rows, notes = load_dataset(name, root, prepare_cfg, progress=progress)
    if limit > 0:  # test sizes: the first instances of each split, in sample_id order
        rows = first_per_split(rows, limit)
    for note in notes:
        log.warning(note)
    write_table(rows, out, schema.SAMPLES)
    counts = {
        "instances": len(rows),
        "split": dict(sorted(collections.Counter(r["split"] for r in rows).items())),
        "variant": dict(sorted(collections.Counter(r["variant"] for r in rows).items())),
        "with_frames": sum(1 for r in rows if r["frames"]),
        "with_problems": sum(1 for r in rows if r["problems"]),
        "with_repairs": sum(1 for r in rows if r["warnings"]),
        "skipped_records": len(notes),
    }
    if summary_out:
        write_json(counts, summary_out)
    split = ", ".join(f"{k} {v}" for k, v in counts["split"].items())
    variant = ", ".join(f"{k} {v}" for k, v in counts["variant"].items())
    summary("prepare", f"{counts['instances']} instances ({split}; {variant}); "
                        f"{counts['with_frames']} with frames; {counts['with_repairs']} repaired; "
                        f"{summarise_problems({r['sample_id']: r['problems'] for r in rows})}")
    return counts


def first_per_split(rows: list[dict], limit: int) -> list[dict]:
    """The first ``limit`` rows of each split, in sample_id order (deterministic subsets)."""
    kept: collections.Counter = collections.Counter()
    out = []
    for row in sorted(rows, key=lambda r: r["sample_id"]):
        if kept[row["split"]] < limit:
            kept[row["split"]] += 1
            out.append(row)
    return out

"""Stage prepare: dataset.root -> samples.parquet."""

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
    root = require(cfg, "root", str, "dataset")
    seed = require(cfg, "seed", int, "dataset")
    fractions = cfg.get("fallback_split") or None
    extra = {k: cfg[k] for k in ("step_instructions", "annotation") if k in cfg}
    rows, notes = load_dataset(name, root, seed=seed, fallback_fractions=fractions,
                               progress=progress, **extra)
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

"""Stage report: every enabled benchmark's Table 1 cells -> data/report/table1.{md,json}."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

from gala_core.config import section
from gala_core.data.io import read_json, write_json, write_text
from gala_core.errors import GalaError
from gala_core.pipeline.common import summary


def params_hash(params: dict[str, Any]) -> str:
    """sha256 (first 16 hex digits) of the params, canonical JSON: which settings made a table."""
    blob = json.dumps(params, sort_keys=True, default=str).encode()
    return hashlib.sha256(blob).hexdigest()[:16]


def report(params: dict[str, Any], parts_dir: str | Path, out_dir: str | Path) -> dict:
    """Join ``parts_dir/<benchmark>.json`` of the benchmarks enabled in ``benchmarks`` (parts of
    benchmarks no longer enabled are ignored) into Table 1, markdown and JSON."""
    from gala_core.evaluation.table1 import joint_table

    enabled = list(section(params, "benchmarks"))
    parts = []
    for name in enabled:
        path = Path(parts_dir) / f"{name}.json"
        if not path.is_file():
            raise GalaError(f"no Table 1 cells for benchmark {name!r}; run "
                            f"`dvc repro evaluate@{name}`", path=path)
        parts.append(read_json(path))
    markdown, data = joint_table(parts)
    data["params_hash"] = params_hash(params)
    out_dir = Path(out_dir)
    write_text(f"# Table 1\n\nBenchmarks: {', '.join(p['title'] for p in parts)}; params hash "
               f"{data['params_hash']} (gala_core.pipeline.report.params_hash of params.yaml)."
               f"\n\n{markdown}\n", out_dir / "table1.md")
    write_json(data, out_dir / "table1.json")
    summary("report", f"Table 1 over {', '.join(enabled)}: {len(data['cells'])} cells -> "
                      f"{out_dir}/table1.md")
    return data

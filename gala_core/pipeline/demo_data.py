"""Stage demo-data: params demo_data.{n, seed, frames}, evaluate.simulator -> data/households."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from gala_core.config import require, section
from gala_core.data.io import write_json
from gala_core.pipeline.common import summary


def demo_data(params: dict[str, Any], out: str | Path, summary_out: str | Path | None = None,
              progress: bool = True) -> dict:
    from gala_core.benchmarks.demo.generate import generate
    from gala_core.evaluation.simulator import sim_config_from

    cfg = section(params, "demo_data")
    n = require(cfg, "n", int, "demo_data")
    seed = require(cfg, "seed", int, "demo_data")
    frames = require(cfg, "frames", bool, "demo_data")
    # the gold plans are checked under the evaluator's own reading
    manifest = generate(out, n, seed, evaluation=sim_config_from(section(params, "evaluate")),
                        frames=frames, progress=progress)
    stats = {k: manifest[k] for k in ("n", "seed", "households", "gold_steps",
                                      "instances_per_split")}
    if summary_out:
        write_json(stats, summary_out)
    split = ", ".join(f"{k} {v}" for k, v in manifest["instances_per_split"].items())
    summary("demo-data", f"wrote {n} instances ({split}) in {manifest['households']} households "
                         f"to {out}; {manifest['gold_steps']} gold steps, every gold plan "
                         f"simulated to its goal; seed {seed}")
    return stats

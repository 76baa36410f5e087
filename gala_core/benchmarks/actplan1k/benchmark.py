"""What ActPlan-1K hands the pipeline (:class:`~gala_core.benchmarks.registry.Benchmark`)."""

from __future__ import annotations

from pathlib import Path

from gala_core.benchmarks.registry import Benchmark
from gala_core.config import require


def _recognises(root):
    from gala_core.benchmarks.actplan1k.dataset import ANNOTATION, JSONL

    return (Path(root) / JSONL).is_file() or (Path(root) / ANNOTATION).is_dir()


def _load(root, cfg, progress):
    from gala_core.benchmarks.actplan1k.dataset import load_instances

    where = f"benchmarks.{BENCHMARK.name}.prepare"
    return load_instances(root, seed=require(cfg, "seed", int, where),
                          fallback_fractions=require(cfg, "fallback_split", dict, where),
                          progress=progress)


BENCHMARK = Benchmark(name="actplan1k", title="ActPlan-1K", load=_load, recognises=_recognises,
                      corr="judge")

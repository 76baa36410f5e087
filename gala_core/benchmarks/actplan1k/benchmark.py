"""What ActPlan-1K hands the pipeline (:class:`~gala_core.benchmarks.registry.Benchmark`)."""

from __future__ import annotations

from pathlib import Path

from gala_core.benchmarks.registry import Benchmark


def _recognises(root):
    from gala_core.benchmarks.actplan1k.dataset import ANNOTATION, JSONL

    return (Path(root) / JSONL).is_file() or (Path(root) / ANNOTATION).is_dir()


def _load(root, cfg, progress):
    from gala_core.benchmarks.actplan1k.dataset import load_instances

    return load_instances(root, seed=int(cfg.get("seed", 0)),
                          fallback_fractions=cfg.get("fallback_split"), progress=progress)


BENCHMARK = Benchmark(name="actplan1k", title="ActPlan-1K", load=_load, recognises=_recognises,
                      corr="judge")

"""What the generated households hand the pipeline
(:class:`~gala_core.benchmarks.registry.Benchmark`)."""

from __future__ import annotations

from pathlib import Path

from gala_core.benchmarks.registry import Benchmark
from gala_core.config import require


def _recognises(root):
    from gala_core.benchmarks.demo.dataset import MANIFEST

    return (Path(root) / MANIFEST).is_file()


def _load(root, cfg, progress):
    from gala_core.benchmarks.demo.dataset import load_instances

    where = f"benchmarks.{BENCHMARK.name}.prepare"
    return load_instances(root, seed=require(cfg, "seed", int, where),
                          fallback_fractions=require(cfg, "fallback_split", dict, where),
                          progress=progress)


def _twists(root, sample_ids):
    from gala_core.benchmarks.demo.dataset import twist_of, twist_texts

    texts = twist_texts(root)
    return {sid: twist_of(texts, sid) for sid in sample_ids}


# Corr is the exact goal check: a generated household's goal is true by construction, so there
# is nothing for a judge to estimate (the learned judge stays ActPlan-1K's)
BENCHMARK = Benchmark(name="demo", title="Generated households", load=_load,
                      recognises=_recognises, corr="goal", twists=_twists)

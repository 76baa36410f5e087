"""What ALFRED hands the pipeline (:class:`~gala_core.benchmarks.registry.Benchmark`)."""

from __future__ import annotations

from gala_core.benchmarks.registry import Benchmark


def _recognises(root):
    from gala_core.benchmarks.alfred.dataset import is_alfred_root

    return is_alfred_root(root)


def _load(root, cfg, progress):
    from gala_core.benchmarks.alfred.dataset import load_instances

    return load_instances(root, step_instructions=bool(cfg.get("step_instructions", True)),
                          annotation=int(cfg.get("annotation", 0)), progress=progress)


def _object_rows(sample):
    import json

    from gala_core.benchmarks.alfred.scene import object_rows

    return object_rows(sample["sample_id"], json.loads(sample["meta_json"]))


def _score_sample(sample, plan, executor_cfg):
    from gala_core.benchmarks.alfred.executor import score_sample

    return score_sample(sample, plan, executor_cfg)


def _gold_failures(samples, rows):
    from gala_core.benchmarks.alfred.executor import gold_failures

    return gold_failures(samples, rows)


BENCHMARK = Benchmark(name="alfred", title="ALFRED", load=_load, recognises=_recognises,
                      object_rows=_object_rows, score_sample=_score_sample, corr="goal",
                      variants=False, gold_failures=_gold_failures)

"""What ALFRED hands the pipeline (:class:`~gala_core.benchmarks.registry.Benchmark`)."""

from __future__ import annotations

from gala_core.benchmarks.alfred.scene import ATTRIBUTE_RULE_TEXT
from gala_core.benchmarks.registry import Benchmark, PlannerHooks
from gala_core.config import require


def _recognises(root):
    from gala_core.benchmarks.alfred.dataset import is_alfred_root

    return is_alfred_root(root)


def _load(root, cfg, progress):
    from gala_core.benchmarks.alfred.dataset import load_instances

    where = "benchmarks.alfred.prepare"
    return load_instances(root, step_instructions=require(cfg, "step_instructions", bool, where),
                          annotation=require(cfg, "annotation", int, where), progress=progress)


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


def _area_truth(sample):
    from gala_core.benchmarks.alfred.dataset import area_truth

    return area_truth(sample)


def _attribute_scores(objects):
    from gala_core.benchmarks.alfred.scene import attribute_scores

    return attribute_scores(objects)


def _planner_inputs(sample, objects, target):
    from gala_core.benchmarks.alfred.planner import planner_inputs

    return planner_inputs(sample, objects, target)


def _from_canonical(plan):
    from gala_core.benchmarks.alfred.planner import from_canonical

    return from_canonical(plan)


def _select(record, objects, candidates, params):
    from gala_core.benchmarks.alfred import planner

    meta = planner.perceived_meta(record, objects)
    return planner.select_candidate(candidates, meta, planner.executor_config(params))


def _goal_sentence(task):
    from gala_core.benchmarks.alfred.planner import goal_sentence

    return goal_sentence(task)


def _failure_causes(samples, plans, rows):
    from gala_core.benchmarks.alfred.planner import failure_causes

    return failure_causes(samples, plans, rows)


BENCHMARK = Benchmark(name="alfred", title="ALFRED", load=_load, recognises=_recognises,
                      object_rows=_object_rows, score_sample=_score_sample, corr="goal",
                      variants=False, gold_failures=_gold_failures, area_truth=_area_truth,
                      attribute_rule=(_attribute_scores, ATTRIBUTE_RULE_TEXT),
                      planner=PlannerHooks(inputs=_planner_inputs, output=_from_canonical,
                                           select=_select, goal_sentence=_goal_sentence),
                      failure_causes=_failure_causes)

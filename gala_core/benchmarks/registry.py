"""Benchmarks by name: the one place that dispatches on a sample's ``dataset`` column.

Each benchmark package (``gala_core/benchmarks/<name>/``) exposes ``benchmark.BENCHMARK``, a
:class:`Benchmark` that hands the pipeline what is specific to it: how its release is read, its
own scene or executor where it has one (ALFRED), and what its Corr column means. The shared
machinery (BDDL scene graph, BDDL simulator, LCS, the judge) serves the benchmarks that bring
none of their own. Packages are imported by name, so a stage run for one benchmark
(``prepare@alfred``) runs, and DVC tracks, only that benchmark's package.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from gala_core.errors import ConfigError

BENCHMARKS = ("actplan1k", "alfred", "demo")
CORR_KINDS = ("judge", "goal")


@dataclass(frozen=True)
class PlannerHooks:
    """How the planner reads and writes a benchmark with its own action language.

    Args:
        inputs: ``(sample, objects, sft.target) -> (sample, objects)`` as the planner sees them
            (plans in the planner's canonical verbs, mentions it may name).
        output: ``canonical plan -> the benchmark's plan``.
        select: ``(sft record, its perceived objects, [(plan, logprob)], params) -> (best index,
            perceived Exec per candidate)``: the verifier on the perceived scene.
        goal_sentence: ``task text -> its goal sentence`` (the retrieval query ``goal``).
    """

    inputs: Callable[[dict, list[dict], str], tuple[dict, list[dict]]]
    output: Callable[[list[str]], list[str]]
    select: Callable[[dict, list[dict], list[tuple[list[str], float]], dict[str, Any]],
                     tuple[int, list[float]]]
    goal_sentence: Callable[[str], str]


@dataclass(frozen=True)
class Benchmark:
    """What one benchmark hands the pipeline.

    Args:
        name: the key under ``benchmarks`` in params.yaml and the samples' ``dataset`` column.
        title: how Table 1 names it.
        load: ``(root, prepare_cfg, progress) -> (samples rows, dataset-level notes)``.
        recognises: ``root -> bool``, whether a folder holds this benchmark's release (``gala
            evaluate --dataset DIR`` picks the reader by layout).
        object_rows: ``sample -> OBJECTS rows`` for a benchmark with its own scene (ALFRED's
            AI2-THOR poses); ``None``: the shared BDDL scene graph.
        score_sample: ``(sample, plan, executor_cfg) -> EVAL_SAMPLES fields`` for a benchmark with
            its own executor; ``None``: the shared BDDL simulator (``evaluate.simulator``).
        corr: ``"judge"``: Corr is the learned judge's verdict (fitted on human labels);
            ``"goal"``: the benchmark's goal check is exact, so Corr is the goal.
        variants: whether its instances come as normal / counterfactual variants (Table 1
            gives both columns) or not (one column).
        gold_failures: ``(samples, gold rows) -> (markdown, counts)`` for an own executor.
        twists: ``(root, sample_ids) -> {sample_id: what its counterfactual changes}``, where
            the benchmark knows it (the generated households' manifest); render prints it.
        area_truth: ``sample -> room`` for a benchmark whose whole scene is one room (ALFRED's
            FloorPlan numbering); ``None``: rooms come from the BDDL scene.
        attribute_rule: ``(objects rows -> ATTRIBUTE_SCORES rows, the rule in words)`` for a
            benchmark without counterfactual variants, whose attributes are set by rule.
        planner: the planner's hooks for a benchmark with its own action language
            (:class:`PlannerHooks`); ``None``: plans are the BDDL-style steps as written.
        failure_causes: ``(samples, plans, EVAL_SAMPLES rows) -> {cause: count}`` of the
            planner's plans that miss the goal.
    """

    name: str
    title: str
    load: Callable[[str | Path, dict[str, Any], bool], tuple[list[dict], list[str]]]
    recognises: Callable[[str | Path], bool]
    object_rows: Callable[[dict], list[dict]] | None = None
    score_sample: Callable[[dict, list[str] | None, dict[str, Any]], dict] | None = None
    corr: str = "judge"
    variants: bool = True
    gold_failures: Callable[[list[dict], list[dict]], tuple[str, dict]] | None = None
    twists: Callable[[str | Path, list[str]], dict[str, str]] | None = None
    area_truth: Callable[[dict], str | None] | None = None
    attribute_rule: tuple[Callable[[list[dict]], list[dict]], str] | None = None
    planner: PlannerHooks | None = None
    failure_causes: Callable[[list[dict], dict, list[dict]], dict] | None = None

    def __post_init__(self):
        if self.corr not in CORR_KINDS:
            raise ValueError(f"benchmark {self.name}: corr must be one of {CORR_KINDS}")


def get(name: str) -> Benchmark:
    """The benchmark ``name``, or a ConfigError listing the known ones."""
    if name not in BENCHMARKS:
        raise ConfigError(f"unknown benchmark {name!r}; known: {', '.join(BENCHMARKS)}",
                          path="params.yaml")
    return importlib.import_module(f"gala_core.benchmarks.{name}.benchmark").BENCHMARK


def of_sample(sample: dict) -> Benchmark:
    """The benchmark a samples row belongs to (its ``dataset`` column)."""
    return get(sample.get("dataset") or "actplan1k")


def of_samples(samples: list[dict]) -> dict[str, list[dict]]:
    """Samples grouped by their benchmark (``dataset`` column), in name order."""
    groups: dict[str, list[dict]] = {}
    for s in samples:
        groups.setdefault(s.get("dataset") or "actplan1k", []).append(s)
    return dict(sorted(groups.items()))


def detect_dataset(root: str | Path) -> str:
    """The benchmark whose release ``root`` holds, recognised by its layout; ActPlan-1K (the
    reader with the clearest errors for a folder that is none of them) when no other claims it."""
    for name in BENCHMARKS:
        if name != "actplan1k" and get(name).recognises(root):
            return name
    return "actplan1k"


def load_dataset(name: str, root: str | Path, cfg: dict[str, Any],
                 progress: bool = True) -> tuple[list[dict], list[str]]:
    """(samples rows, dataset-level notes) of benchmark ``name`` at ``root``, read with its
    ``prepare`` settings ``cfg`` (``benchmarks.<name>.prepare``; outside a stage,
    :func:`gala_core.params.conf_section` gives conf/'s)."""
    return get(name).load(root, dict(cfg), progress)

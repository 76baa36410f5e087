"""Stage fit-judge: ActPlan-1K's labelled train plans -> the committed Corr judge (JSON).

The judge is fitted on human correctness labels, which only ActPlan-1K ships, so the stage
exists for the benchmarks listed under ``human_labels`` (``fit-judge@actplan1k``, present when
ActPlan-1K is enabled) and reads that benchmark's ``samples.parquet``. The fitted file is
committed: with the generated households alone (a fresh clone) the stage does not exist and
``evaluate`` reads the shipped judge.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from gala_core.config import params_from, section
from gala_core.data.io import write_json
from gala_core.errors import ConfigError
from gala_core.pipeline.common import summary

LABELLED_SOURCES = ("gpt4v", "gemini")


@dataclass(frozen=True, kw_only=True)
class NegativeParams:
    """``evaluate.judge_fit.negatives``: synthetic negatives from train gold plans."""

    kinds: list[str]
    weights: list[float]  # searched by the CV; 0 = measured, left out of the fit
    seed: int
    min_unfinished_rejection: float


@dataclass(frozen=True, kw_only=True)
class JudgeFitParams:
    """``evaluate.judge_fit``: what the judge's cross-validated fit searches and requires."""

    split: str
    allow_non_train_split: bool
    C_grid: list[float]
    gold_weights: list[float]
    feature_sets: list[str]
    folds: int
    min_gold_acceptance: float
    max_rate_gap: float
    negatives: NegativeParams

    @classmethod
    def from_dict(cls, cfg: dict) -> JudgeFitParams:
        negatives = params_from(NegativeParams, cfg.get("negatives"),
                                "evaluate.judge_fit.negatives")
        return params_from(cls, cfg, "evaluate.judge_fit", ignore=("negatives",),
                           given={"negatives": negatives})


def training_rows(samples: list[dict], cfg: dict[str, Any], split: str = "train",
                  progress: bool = True) -> tuple[list[dict], list[dict]]:
    """(labelled, gold pairs) of the ``split`` instances, each a dict of judge features plus
    ``label`` / ``activity`` / ``source`` / ``exec``. Instances of other splits are never read."""
    from gala_core.evaluation import metrics as ev
    from gala_core.evaluation.reports import labelled_rows

    subset = [s for s in samples if s["split"] == split]
    if not subset:
        raise ConfigError(f"no instances in the {split!r} split to fit the judge on "
                          "(evaluate.judge_fit.split)", path="params.yaml")
    score_cfg = {**cfg, "judge": "goal"}  # features only: the verdict is what we fit
    sources = [*LABELLED_SOURCES, *ev.CROSS_GOLD]
    rows, _, _ = ev.run_sources(subset, sources, score_cfg, progress=progress)
    labelled = [{**ev.features_of(r), "label": label, "activity": r["activity"],
                 "source": src, "sample_id": r["sample_id"]}
                for src, r, label in labelled_rows(subset, rows)]
    gold = [{**ev.features_of(r), "activity": r["activity"], "source": src,
             "sample_id": r["sample_id"]}
            for src in ev.CROSS_GOLD for r in rows[src]
            if r["excluded"] is None and r["lcs"] is not None]
    return labelled, gold


def negative_rows(samples: list[dict], cfg: dict[str, Any], split: str = "train", *,
                  kinds: list[str] | None = None, seed: int = 0, progress: bool = True
                  ) -> list[dict]:
    """Synthetic negatives (:mod:`gala_core.evaluation.negatives`) of the ``split`` gold plans,
    each scored against the other gold style as its cross-style gold pair is: rows of judge
    features plus ``kind`` / ``activity`` / ``source`` (that gold pair) / ``sample_id``."""
    from gala_core.embeddings import shared_embedder
    from gala_core.evaluation import metrics as ev
    from gala_core.evaluation.negatives import KINDS, make_negatives

    subset = [s for s in samples if s["split"] == split]
    score_cfg = {**cfg, "judge": "goal"}
    embedder = shared_embedder()
    out: list[dict] = []
    for source, (plan_col, ref_col) in ev.CROSS_GOLD.items():
        negs = make_negatives(subset, plan_col, seed=seed, kinds=kinds or KINDS)
        refs = {s["sample_id"]: s[ref_col] for s in subset}
        # as for its cross-style gold pair: the gold plan a negative was made from is never
        # its reference (metrics.other_references leaves plan_col out: none is left here)
        more_refs = ev.other_references(subset, ref_col, plan_col)
        ref_cache: dict = {}
        for kind in (kinds or KINDS):
            chosen = [n for n in negs if n["kind"] == kind]
            plans = {n["sample_id"]: n["plan"] for n in chosen}
            rows = ev.score_samples([s for s in subset if s["sample_id"] in plans], plans, refs,
                                    score_cfg, embedder=embedder, progress=progress,
                                    desc=f"negatives {source} {kind}", ref_cache=ref_cache,
                                    more_references=more_refs)
            out.extend({**ev.features_of(r), "activity": r["activity"], "kind": kind,
                        "source": source, "sample_id": r["sample_id"]}
                       for r in rows if r["excluded"] is None and r["lcs"] is not None)
    return out


def fit_judge_stage(params: dict[str, Any], samples_path: str | Path, model_out: str | Path,
                    report_out: str | Path | None = None, progress: bool = True) -> dict:
    """Fit the judge on ``evaluate.judge_fit.split``; write the model JSON and the CV report."""
    from gala_core.evaluation.judge_fit import fit_judge

    cfg = section(params, "evaluate")
    fit = JudgeFitParams.from_dict(section(params, "evaluate.judge_fit"))
    split, neg = fit.split, fit.negatives
    if split != "train" and not fit.allow_non_train_split:
        # val (and test) are measured, never fitted on: a judge fitted there would make every
        # Corr figure on them optimistic
        raise ConfigError(f"evaluate.judge_fit.split is {split!r}: the judge is fitted on train "
                          "only; set evaluate.judge_fit.allow_non_train_split: true to fit on "
                          "another split on purpose (its figures are then not held out)",
                          path="params.yaml")
    t0 = time.perf_counter()
    from gala_core.data import schema
    from gala_core.data.io import read_table

    samples = read_table(samples_path, schema.SAMPLES).to_pylist()
    labelled, gold = training_rows(samples, cfg, split, progress)
    # no negative weight above 0: no negatives are made, the fit uses the human labels alone
    negatives = (negative_rows(samples, cfg, split, kinds=neg.kinds, seed=neg.seed,
                               progress=progress)
                 if any(w > 0 for w in neg.weights) else [])
    try:
        judge, cv = fit_judge(
            labelled, gold, C_grid=fit.C_grid, gold_weights=fit.gold_weights,
            feature_sets=fit.feature_sets, n_folds=fit.folds,
            min_gold_acceptance=fit.min_gold_acceptance, max_rate_gap=fit.max_rate_gap,
            negatives=negatives, negative_weights=neg.weights,
            min_unfinished_rejection=neg.min_unfinished_rejection)
    except (KeyError, ValueError) as exc:
        raise ConfigError(f"evaluate.judge_fit: {exc}", path="params.yaml") from None
    data = judge.to_json()
    data["meta"]["fit_split"] = split
    data["meta"]["activities"] = len({r["activity"] for r in labelled})
    write_json(data, model_out)
    report = {"split": split, **cv}
    if report_out:
        write_json(report, report_out)
    summary("fit-judge", f"fitted on {len(labelled)} labelled {split} plans + {len(gold)} gold "
                         f"pairs ({data['meta']['activities']} activities): features "
                         f"{cv['feature_set']}, C={cv['C']}, gold weight {cv['gold_weight']}, "
                         f"threshold {cv['threshold']}; out-of-fold MCC {cv['oof_mcc']:.3f}, "
                         f"gold acceptance {cv['oof_gold_acceptance']:.3f}, max rate gap "
                         f"{cv['oof_max_rate_gap']:.3f} (constraints "
                         f"{'met' if cv['constraints_met'] else 'NOT met'}); "
                         f"{time.perf_counter() - t0:.1f}s -> {model_out}")
    return report

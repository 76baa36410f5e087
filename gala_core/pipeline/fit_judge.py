"""Stage fit-judge: ActPlan-1K's labelled train plans -> the committed Corr judge (JSON).

The judge is fitted on human correctness labels, which only ActPlan-1K ships, so the stage
exists for the benchmarks listed under ``human_labels`` (``fit-judge@actplan1k``, present when
ActPlan-1K is enabled) and reads that benchmark's ``samples.parquet``. The fitted file is
committed: with the generated households alone (a fresh clone) the stage does not exist and
``evaluate`` reads the shipped judge.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from gala_core.config import section
from gala_core.data.io import write_json
from gala_core.errors import ConfigError
from gala_core.pipeline.common import summary

LABELLED_SOURCES = ("gpt4v", "gemini")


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
        ref_cache: dict = {}
        for kind in (kinds or KINDS):
            chosen = [n for n in negs if n["kind"] == kind]
            plans = {n["sample_id"]: n["plan"] for n in chosen}
            rows = ev.score_samples([s for s in subset if s["sample_id"] in plans], plans, refs,
                                    score_cfg, embedder=embedder, progress=progress,
                                    desc=f"negatives {source} {kind}", ref_cache=ref_cache)
            out.extend({**ev.features_of(r), "activity": r["activity"], "kind": kind,
                        "source": source, "sample_id": r["sample_id"]}
                       for r in rows if r["excluded"] is None and r["lcs"] is not None)
    return out


def fit_judge_stage(params: dict[str, Any], samples_path: str | Path, model_out: str | Path,
                    report_out: str | Path | None = None, progress: bool = True) -> dict:
    """Fit the judge on ``evaluate.judge_fit.split``; write the model JSON and the CV report."""
    from gala_core.evaluation.judge_fit import fit_judge

    cfg = section(params, "evaluate")
    fit_cfg = section(params, "evaluate.judge_fit")
    split = str(fit_cfg.get("split", "train"))
    if split != "train" and fit_cfg.get("allow_non_train_split") is not True:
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
    neg_cfg = fit_cfg.get("negatives") or {}
    negative_weights = [float(w) for w in neg_cfg.get("weights", [0.0])]
    # off by default (weights [0]): no negatives are made, the fit is today's
    negatives = (negative_rows(samples, cfg, split, kinds=list(neg_cfg.get("kinds") or []),
                               seed=int(neg_cfg.get("seed", 0)), progress=progress)
                 if any(w > 0 for w in negative_weights) else [])
    try:
        judge, cv = fit_judge(
            labelled, gold,
            C_grid=[float(c) for c in fit_cfg.get("C_grid", [0.03, 0.1, 0.3])],
            gold_weights=[float(w) for w in fit_cfg.get("gold_weights", [0.0, 0.25, 0.5, 1.0])],
            feature_sets=list(fit_cfg.get("feature_sets", ["all", "semantic"])),
            n_folds=int(fit_cfg.get("folds", 5)),
            min_gold_acceptance=float(fit_cfg.get("min_gold_acceptance", 0.85)),
            max_rate_gap=float(fit_cfg.get("max_rate_gap", 0.08)),
            negatives=negatives, negative_weights=negative_weights,
            min_unfinished_rejection=float(neg_cfg.get("min_unfinished_rejection", 0.0)))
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

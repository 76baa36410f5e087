"""Stage counterfactual-score: objects.parquet -> attribute_scores.parquet + metrics per split.

Scores every object attribute as detect wrote it (``embedding`` or ``llm`` backend, see
:mod:`gala_core.scene.counterfactual`), then measures the scores against the BDDL ground truth
(a counterfactual instance's objects vs the activity's normal problem) per split, beside two
baselines computed the same way: a predicate prior fitted on the fit split and the label's
best cosine to a task sentence. ``train_cv`` is the embedding scorer's leave-activity-out
cross-validation on the fit split (how it does on activities it was not fitted on).
ALFRED instances have no variants: their attributes are set by the benchmark's rule
(:func:`gala_core.benchmarks.alfred.scene.attribute_scores`, r = 0), not scored.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from gala_core.config import check_keys, require, section
from gala_core.data import schema
from gala_core.data.io import read_table, write_json, write_table
from gala_core.errors import ConfigError
from gala_core.pipeline.common import summary

BACKENDS = ("embedding", "llm")
CV_FOLDS = 5


# the keys of the counterfactual section each backend reads (any other key is an error)
EMBEDDING_KEYS = ("backend", "fit_split", "C", "goal_markers", "additive_cues",
                  "abnormal_anchors", "normal_anchors")
LLM_STAGE_KEYS = ("backend", "fit_split", "prompt", "retry_suffix", "use_frames")

def _truth_by_sample(samples: list[dict]) -> tuple[dict[str, dict], dict[str, Any]]:
    """sample_id -> {object_id: ObjectTruth} for counterfactual instances with a normal one,
    and sample_id -> that instance's parsed problem."""
    from gala_core.data.bddl import parse_problem
    from gala_core.errors import BddlError
    from gala_core.scene.counterfactual import ground_truth

    parsed: dict[str, Any] = {}

    def problem(s):
        if s["bddl"] not in parsed:
            try:
                parsed[s["bddl"]] = parse_problem(s["bddl"], s["bddl_path"] or "?")
            except BddlError:
                parsed[s["bddl"]] = None
        return parsed[s["bddl"]]

    normals: dict[tuple[str, str | None], dict] = {}
    for s in sorted(samples, key=lambda s: s["sample_id"]):
        if s["variant_index"] == 0 and s["bddl_ok"]:
            normals.setdefault((s["activity"], s["scene"]), s)
            normals.setdefault((s["activity"], None), s)
    out, problems = {}, {}
    for s in samples:
        if s["variant_index"] == 0 or not s["bddl_ok"]:
            continue
        normal = normals.get((s["activity"], s["scene"])) or normals.get((s["activity"], None))
        if normal is None or problem(s) is None or problem(normal) is None:
            continue
        out[s["sample_id"]] = ground_truth(problem(s), problem(normal))
        problems[s["sample_id"]] = problem(s)
    return out, problems


def _fit_rows(samples: list[dict], truth: dict, problems: dict, fit_split: str | None):
    """The fit split's counterfactual scene graphs straight from BDDL (label, attribute, task)
    with their targets, so the scorer is fitted the same whichever detect backend ran."""
    from gala_core.scene.counterfactual import init_attributes, row_target

    rows, items, targets, obj_truth, groups = [], [], [], [], []
    for s in sorted(samples, key=lambda s: s["sample_id"]):
        sid = s["sample_id"]
        if s["split"] != fit_split or sid not in truth:
            continue
        attrs = init_attributes(problems[sid])
        for obj in problems[sid].scene_objects():
            t = truth[sid][obj.name]
            for attribute in sorted(attrs.get(obj.name, ())):
                rows.append({"sample_id": sid, "object_id": obj.name, "attribute": attribute})
                items.append((obj.label, attribute, s["task"]))
                targets.append(row_target(t, attribute))
                obj_truth.append(t.positive)
                groups.append(s["activity"])
    return rows, items, targets, obj_truth, groups


def _feature_config(cfg: dict):
    from gala_core.scene.counterfactual import FeatureConfig

    def strings(key):
        value = cfg.get(key)
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value) or not value:
            raise ConfigError(f"parameter 'counterfactual.{key}' must be a non-empty list of "
                              f"strings, got {value!r}", path="params.yaml")
        return tuple(value)

    return FeatureConfig(strings("goal_markers"), strings("additive_cues"),
                         strings("abnormal_anchors"), strings("normal_anchors"))


def _scores_report(rows: list[dict], scores: np.ndarray, targets: list[bool | None],
                   obj_truth: list[bool | None]) -> dict:
    """Object-level (max over attributes) and atom-level (inroom aside) AUROC and AP."""
    from gala_core.scene.counterfactual import auroc, average_precision, is_inroom

    obj: dict[tuple[str, str], list] = {}
    atom_y, atom_s = [], []
    for row, r, t, ot in zip(rows, scores, targets, obj_truth):
        if ot is None or r is None or np.isnan(r):
            continue
        key = (row["sample_id"], row["object_id"])
        best = obj.setdefault(key, [ot, -np.inf])
        best[1] = max(best[1], float(r))
        if not is_inroom(row["attribute"]):
            atom_y.append(bool(t))
            atom_s.append(float(r))
    oy = [v[0] for v in obj.values()]
    os_ = [v[1] for v in obj.values()]

    def rnd(x):
        return None if x is None else round(x, 4)

    return {"object": {"auroc": rnd(auroc(oy, os_)), "ap": rnd(average_precision(oy, os_)),
                       "n": len(oy), "positives": int(sum(oy))},
            "atom": {"auroc": rnd(auroc(atom_y, atom_s)),
                     "ap": rnd(average_precision(atom_y, atom_s)),
                     "n": len(atom_y), "positives": int(sum(atom_y))}}


def counterfactual_score(params: dict[str, Any], samples_path: str | Path,
                         objects_path: str | Path, out: str | Path,
                         metrics_out: str | Path | None = None, progress: bool = True) -> dict:
    from gala_core.embeddings import shared_embedder

    cfg = section(params, "counterfactual")
    backend = require(cfg, "backend", str, "counterfactual")
    if backend not in BACKENDS:
        raise ConfigError(f"parameter 'counterfactual.backend' must be one of {list(BACKENDS)}, "
                          f"got {backend!r} (choose with `dvc exp run -S counterfactual=llm`)",
                          path="params.yaml")
    if backend == "embedding":
        check_keys(cfg, EMBEDDING_KEYS, "counterfactual")
    fit_split = cfg.get("fit_split")
    samples = read_table(samples_path, schema.SAMPLES).to_pylist()
    objects = read_table(objects_path, schema.OBJECTS).to_pylist()

    ruled, ruled_rows, rule_text = _rule_set_attributes(samples, objects)
    if ruled:
        samples = [s for s in samples if s["sample_id"] not in ruled]
        objects = [o for o in objects if o["sample_id"] not in ruled]
        if not samples:
            return _write_rule_only(ruled, ruled_rows, rule_text, out, metrics_out)
    by_id = {s["sample_id"]: s for s in samples}
    truth, problems_of = _truth_by_sample(samples)
    rows, items, targets, obj_truth, splits = _scored_rows(objects, by_id, truth)
    fit_rows, fit_items, fit_y, fit_obj, fit_groups = _fit_rows(samples, truth, problems_of,
                                                                fit_split)
    if not fit_rows and backend == "embedding":
        raise ConfigError(f"no counterfactual instance of split {fit_split!r} has a BDDL ground "
                          "truth to fit on (set counterfactual.fit_split to a split with "
                          "counterfactual and normal instances)", path="params.yaml")

    embedder = shared_embedder()
    metrics: dict[str, Any] = {"backend": backend, "fit_split": fit_split}
    problems: list[str | None] = [None] * len(rows)
    if backend == "embedding":
        scores, scorer_metrics = _score_embedding(cfg, items, fit_rows, fit_items, fit_y, fit_obj,
                                                  fit_groups, embedder, progress)
    else:
        scores, problems, scorer_metrics = _score_llm(params, cfg, rows, items, by_id, progress)
    metrics.update(scorer_metrics)

    out_rows = [{**row, "r": None if np.isnan(r) else round(float(r), 6), "backend": backend,
                 "problem": p} for row, r, p in zip(rows, scores, problems)]
    write_table(out_rows + ruled_rows, out, schema.ATTRIBUTE_SCORES)

    metrics.update(_split_reports(rows, items, scores, targets, obj_truth, splits, fit_rows, fit_y,
                                  embedder))
    unscored = sum(p is not None for p in problems)
    metrics["attributes"] = len(rows)
    if ruled_rows:
        metrics["by_rule"] = {"attributes": len(ruled_rows), "rule": rule_text}
    metrics["unscored"] = unscored
    if metrics_out:
        write_json(metrics, metrics_out)
    summary("counterfactual-score", _summary_text(backend, rows, splits, problems, unscored,
                                                  metrics))
    return metrics


def _rule_set_attributes(samples: list[dict],
                         objects: list[dict]) -> tuple[set[str], list[dict], str]:
    """(sample ids, ATTRIBUTE_SCORES rows, rule text) of the benchmarks without counterfactual
    variants, whose attributes are set by their own rule."""
    from gala_core.benchmarks import registry

    ruled, ruled_rows, rule_texts = set(), [], []
    for name, group in registry.of_samples(samples).items():
        rule = registry.get(name).attribute_rule
        if rule is not None:
            ids = {s["sample_id"] for s in group}
            ruled |= ids
            ruled_rows += rule[0]([o for o in objects if o["sample_id"] in ids])
            rule_texts.append(rule[1])
    return ruled, ruled_rows, "; ".join(rule_texts)


def _write_rule_only(ruled: set[str], ruled_rows: list[dict], rule_text: str, out: str | Path,
                     metrics_out: str | Path | None) -> dict:
    """Write the outputs when every instance's attributes are set by rule (nothing scored)."""
    write_table(ruled_rows, out, schema.ATTRIBUTE_SCORES)
    metrics = {"backend": "rule", "rule": rule_text,
               "attributes": len(ruled_rows), "unscored": 0}
    if metrics_out:
        write_json(metrics, metrics_out)
    summary("counterfactual-score", f"{len(ruled_rows)} attributes of {len(ruled)} "
                                    f"instances set by rule ({rule_text})")
    return metrics


def _scored_rows(objects: list[dict], by_id: dict[str, dict], truth: dict):
    """One row per detected object attribute to score: (rows, (label, attribute, task) items,
    targets, object truth, splits); targets and truth are None without a BDDL ground truth."""
    from gala_core.scene.counterfactual import row_target

    rows, items, targets, obj_truth, splits = [], [], [], [], []
    for o in objects:
        s = by_id.get(o["sample_id"])
        if s is None:
            continue
        t = truth.get(o["sample_id"], {}).get(o["object_id"])
        for attribute in o["attributes"]:
            rows.append({"sample_id": o["sample_id"], "object_id": o["object_id"],
                         "attribute": attribute})
            items.append((o["label"], attribute, s["task"]))
            targets.append(row_target(t, attribute) if t is not None else None)
            obj_truth.append(t.positive if t is not None else None)
            splits.append(s["split"])
    return rows, items, targets, obj_truth, splits


def _score_embedding(cfg: dict, items: list[tuple], fit_rows: list[dict], fit_items: list[tuple],
                     fit_y: list[bool], fit_obj: list[bool | None], fit_groups: list[str],
                     embedder, progress: bool) -> tuple[np.ndarray, dict[str, Any]]:
    """Scores of ``items`` by the logistic scorer fitted on the fit split's rows, and its
    metrics: ``train_cv`` (leave-activity-out CV on the fit split) and ``coefficients``."""
    from gala_core.scene.counterfactual import LogisticScorer, features

    metrics: dict[str, Any] = {}
    c = require(cfg, "C", float, "counterfactual")
    x_all = features(items + fit_items, embedder, _feature_config(cfg), progress=progress)
    x, x_fit = x_all[:len(items)], x_all[len(items):]
    # Leave-activity-out CV on the fit split: the estimate for unseen activities.
    activities = sorted(set(fit_groups))
    fold_of = {a: k % CV_FOLDS for k, a in enumerate(activities)}
    cv = np.full(len(fit_rows), np.nan)
    for fold in range(min(CV_FOLDS, len(activities))):
        tr = [i for i, g in enumerate(fit_groups) if fold_of[g] != fold]
        te = [i for i, g in enumerate(fit_groups) if fold_of[g] == fold]
        cv[te] = LogisticScorer(c).fit(x_fit[tr], [fit_y[i] for i in tr]).predict(x_fit[te])
    metrics["train_cv"] = _scores_report(fit_rows, cv, fit_y, fit_obj)
    scorer = LogisticScorer(c).fit(x_fit, fit_y)
    scores = scorer.predict(x)
    metrics["coefficients"] = scorer.coefficients()
    return scores, metrics


def _score_llm(params: dict[str, Any], cfg: dict, rows: list[dict], items: list[tuple],
               by_id: dict[str, dict],
               progress: bool) -> tuple[np.ndarray, list[str | None], dict[str, Any]]:
    """Scores parsed from the generator's answers (NaN where none parsed), each answer's
    problem, and the number of prompts generated."""
    from gala_core.scene.counterfactual import attribute_phrase
    from gala_core.scene.generative import generate_parsed, load_generator, parse_score

    template = require(cfg, "prompt", str, "counterfactual")
    retry = require(cfg, "retry_suffix", str, "counterfactual")
    generator = load_generator(cfg, "counterfactual", LLM_STAGE_KEYS)
    try:
        prompts = [template.format(task=task.strip(), object=label,
                                   attribute=attribute_phrase(attribute, f"the {label}"))
                   for label, attribute, task in items]
    except (KeyError, IndexError) as exc:
        raise ConfigError(f"parameter 'counterfactual.prompt' uses an unknown field {exc}; "
                          "it may use {task}, {object} and {attribute}",
                          path="params.yaml") from None
    images = None
    if cfg.get("use_frames"):
        root = Path(require(section(params, "dataset"), "root", str, "dataset"))
        images = [[str(root / f) for f in by_id[r["sample_id"]]["frames"]] for r in rows]
    answers = generate_parsed(generator, prompts, parse_score, retry, images=images,
                              progress=progress, desc="counterfactual[llm]")
    scores = np.array([np.nan if a.value is None else a.value for a in answers])
    problems = [a.problem for a in answers]
    return scores, problems, {"generated_prompts": generator.n_generated}


def _split_reports(rows: list[dict], items: list[tuple], scores: np.ndarray,
                   targets: list[bool | None], obj_truth: list[bool | None], splits: list[str],
                   fit_rows: list[dict], fit_y: list[bool], embedder) -> dict[str, dict]:
    """split -> the scores' report beside the predicate-prior and task-cosine baselines
    (splits without ground truth left out)."""
    from gala_core.scene.counterfactual import PredicatePrior, task_cosine

    out: dict[str, dict] = {}
    prior = PredicatePrior().fit([r["attribute"] for r in fit_rows], fit_y) if fit_rows else None
    prior_scores = prior.predict([r["attribute"] for r in rows]) if prior else None
    cosine_scores = task_cosine(items, embedder)
    for split in sorted(set(splits)):
        idx = [i for i in range(len(rows)) if splits[i] == split and obj_truth[i] is not None]
        if not idx:
            continue
        sub = ([rows[i] for i in idx], [targets[i] for i in idx], [obj_truth[i] for i in idx])
        m = _scores_report(sub[0], scores[idx], sub[1], sub[2])
        if prior_scores is not None:
            m["baseline_predicate_prior"] = _scores_report(sub[0], prior_scores[idx], sub[1],
                                                           sub[2])
        m["baseline_task_cosine"] = _scores_report(sub[0], cosine_scores[idx], sub[1], sub[2])
        out[split] = m
    return out


def _summary_text(backend: str, rows: list[dict], splits: list[str],
                  problems: list[str | None], unscored: int, metrics: dict) -> str:
    """The stage's summary line: object AUROC per split beside its baselines, train CV, and
    the first unscored attribute's problem."""
    parts = [f"{s} object AUROC {metrics[s]['object']['auroc']} (prior "
             f"{metrics[s].get('baseline_predicate_prior', {}).get('object', {}).get('auroc')}, "
             f"cosine "
             f"{metrics[s]['baseline_task_cosine']['object']['auroc']})"
             for s in sorted(set(splits)) if s in metrics]
    first_problem = next((p for p in problems if p), None)
    return (f"{backend}: {len(rows)} attributes scored; " + "; ".join(parts or ["no ground truth"])
            + (f"; train CV {metrics['train_cv']['object']['auroc']}" if "train_cv" in metrics
               else "")
            + (f"; {unscored} unscored (first: {first_problem})" if unscored else ""))

"""Stage area-label: hyperedges.parquet -> areas.parquet + area accuracy per split (metrics).

Labels every hyperedge from its members' labels (``embedding`` or ``llm`` backend, see
:mod:`gala_core.scene.areas`), then checks each label against the hyperedge's reference room
(the majority BDDL ``inroom`` of its members, :mod:`gala_core.scene.rooms`) through the
taxonomy's area -> rooms mapping. The embedding labeller is fitted on ``area_label.fit_split``
only; ``train_cv`` is its accuracy when each activity of that split is labelled by a labeller
fitted on the other activities (how it does on activities it has not seen).
"""

from __future__ import annotations

import collections
from pathlib import Path
from typing import Any

from gala_core.config import check_keys, require, section
from gala_core.data import schema
from gala_core.data.io import read_table, write_json, write_table
from gala_core.errors import ConfigError
from gala_core.pipeline.common import summary

BACKENDS = ("embedding", "llm")
CV_FOLDS = 5


# the keys of the area_label section each backend reads (any other key is an error)
_COMMON_KEYS = ("backend", "taxonomy", "fit_split")
EMBEDDING_KEYS = _COMMON_KEYS + ("anchor_template", "temperature", "zero_shot_weight",
                                 "neighbours", "neighbour_temperature", "prior_weight",
                                 "support_weight", "informative_weight")
LLM_STAGE_KEYS = _COMMON_KEYS + ("prompt", "retry_suffix", "free_text")

def reference_rooms(samples: list[dict], edges: list[dict]) -> tuple[
        list[str | None], dict[str, list[tuple[str, str | None, bool]]],
        list[list[str | None]]]:
    """Per hyperedge its reference room; per sample (label, room, holds its room) of every
    BDDL scene object (what the labeller is fitted on, whichever detect backend made the
    hyperedges; the third: the object has its own ``inroom`` atom); per hyperedge its
    members' own reference rooms (the object-level truth)."""
    from gala_core.benchmarks import registry
    from gala_core.data.bddl import parse_problem
    from gala_core.errors import BddlError
    from gala_core.scene.rooms import majority_room, object_rooms

    by_text: dict[str, tuple[dict[str, str | None], list[tuple[str, str | None, bool]]]] = {}
    rooms_of: dict[str, dict[str, str | None]] = {}
    scene: dict[str, list[tuple[str, str | None, bool]]] = {}
    whole_room: dict[str, str | None] = {}  # samples whose scene is one room (no BDDL)
    for s in samples:
        area_truth = registry.of_sample(s).area_truth
        if area_truth is not None:  # the benchmark knows the one room of its scene
            whole_room[s["sample_id"]] = area_truth(s)
            continue
        if not s["bddl_ok"]:
            continue
        if s["bddl"] not in by_text:
            try:
                problem = parse_problem(s["bddl"], s["bddl_path"] or "?")
            except BddlError:
                by_text[s["bddl"]] = ({}, [])
            else:
                rooms, direct = object_rooms(problem), problem.rooms
                by_text[s["bddl"]] = (rooms, [(o.label, rooms.get(o.name), o.name in direct)
                                              for o in problem.scene_objects()])
        rooms_of[s["sample_id"]], scene[s["sample_id"]] = by_text[s["bddl"]]
    members = [[whole_room[e["sample_id"]]] * len(e["member_ids"]) if e["sample_id"] in whole_room
               else [rooms_of.get(e["sample_id"], {}).get(m) for m in e["member_ids"]]
               for e in edges]
    ref = [whole_room[e["sample_id"]] if e["sample_id"] in whole_room else majority_room(m)
           for e, m in zip(edges, members)]
    for e in edges:  # a one-room scene: every perceived object is in that room
        if e["sample_id"] in whole_room:
            room = whole_room[e["sample_id"]]
            scene.setdefault(e["sample_id"], []).extend((lab, room, False)
                                                        for lab in e["member_labels"])
    return ref, scene, members


def _embedding_labeller(cfg: dict, taxonomy):
    from gala_core.embeddings import shared_embedder
    from gala_core.scene.areas import EmbeddingAreaLabeller

    w = "area_label"
    check_keys(cfg, EMBEDDING_KEYS, w)
    return EmbeddingAreaLabeller(
        taxonomy, shared_embedder(),
        anchor_template=require(cfg, "anchor_template", str, w),
        temperature=require(cfg, "temperature", float, w),
        zero_shot_weight=require(cfg, "zero_shot_weight", float, w),
        neighbours=require(cfg, "neighbours", int, w),
        neighbour_temperature=require(cfg, "neighbour_temperature", float, w),
        prior_weight=require(cfg, "prior_weight", float, w),
        support_weight=require(cfg, "support_weight", float, w),
        informative_weight=require(cfg, "informative_weight", float, w))


def _fit_examples(sample_ids, scene, taxonomy) -> tuple[list[tuple[str, str]], list[bool]]:
    """(label, area) of the objects of ``sample_ids`` with a mapped room, and per object
    whether it holds its room itself."""
    out, holds = [], []
    for sid in sorted(sample_ids):
        for label, room, holds_room in scene.get(sid, []):
            area = taxonomy.area_of_room(room)
            if area is not None:
                out.append((label, area))
                holds.append(holds_room)
    return out, holds


def area_label(params: dict[str, Any], samples_path: str | Path, hyperedges_path: str | Path,
               out: str | Path, metrics_out: str | Path | None = None,
               progress: bool = True) -> dict:
    from gala_core.scene.areas import AreaTaxonomy

    cfg = section(params, "area_label")
    backend = require(cfg, "backend", str, "area_label")
    if backend not in BACKENDS:
        raise ConfigError(f"parameter 'area_label.backend' must be one of {list(BACKENDS)}, got "
                          f"{backend!r} (choose with `dvc exp run -S area_label=llm`)",
                          path="params.yaml")
    taxonomy = AreaTaxonomy.from_cfg(cfg.get("taxonomy"), "area_label")
    samples = read_table(samples_path, schema.SAMPLES).to_pylist()
    edges = read_table(hyperedges_path, schema.HYPEREDGES).to_pylist()
    split_of = {s["sample_id"]: s["split"] for s in samples}
    ref_rooms, scene, member_rooms = reference_rooms(samples, edges)
    member_labels = [e["member_labels"] for e in edges]

    metrics: dict[str, Any] = {"backend": backend}
    if backend == "embedding":
        rows, backend_metrics = _label_embedding(cfg, taxonomy, samples, edges, member_labels,
                                                 (ref_rooms, member_rooms), scene, progress)
    else:
        rows, backend_metrics = _label_llm(cfg, taxonomy, edges, member_labels, progress)
    metrics.update(backend_metrics)

    write_table(rows, out, schema.AREAS)

    metrics.update(_split_accuracy([r["area_label"] for r in rows], edges, split_of,
                                   (ref_rooms, member_rooms), taxonomy, cfg.get("fit_split")))
    unlabelled = [r for r in rows if r["area_label"] is None]
    metrics["unlabelled"] = len(unlabelled)
    metrics["hyperedges"] = len(rows)
    if metrics_out:
        write_json(metrics, metrics_out)
    summary("area-label", _summary_text(backend, rows, unlabelled, metrics, split_of))
    return metrics


def _label_embedding(cfg: dict, taxonomy, samples: list[dict], edges: list[dict],
                     member_labels: list[list[str]], truth: tuple[list, list],
                     scene: dict[str, list[tuple[str, str | None, bool]]],
                     progress: bool) -> tuple[list[dict], dict[str, Any]]:
    """AREAS rows from the embedding labeller fitted on the fit split, and its metrics
    (``train_cv``: the leave-activity-out estimate on that split, made before the final fit)."""
    metrics: dict[str, Any] = {}
    activity_of = {s["sample_id"]: s["activity"] for s in samples}
    labeller = _embedding_labeller(cfg, taxonomy)
    fit_split = cfg.get("fit_split")
    fit_samples = {s["sample_id"] for s in samples if s["split"] == fit_split}
    fit_idx = [i for i, e in enumerate(edges) if e["sample_id"] in fit_samples]
    if fit_split is not None and fit_idx:
        metrics["train_cv"] = _train_cv(labeller, taxonomy, edges, member_labels, truth,
                                        scene, fit_samples, fit_idx, activity_of)
        metrics["train_cv"]["fit_split"] = fit_split
    labeller.fit(*(_fit_examples(fit_samples, scene, taxonomy) if fit_split is not None
                   else ([], [])))
    labelled = labeller.label(member_labels, progress=progress)
    rows = []
    for e, (area, conf) in zip(edges, labelled):
        rows.append({"sample_id": e["sample_id"], "hyperedge_id": e["hyperedge_id"],
                     "area_label": area, "confidence": conf, "backend": "embedding",
                     "prompt": None, "raw_output": None,
                     "problem": None if area is not None else "hyperedge has no members"})
    return rows, metrics


def _train_cv(labeller, taxonomy, edges: list[dict], member_labels: list[list[str]],
              truth: tuple[list, list], scene: dict[str, list[tuple[str, str | None, bool]]],
              fit_samples: set[str], fit_idx: list[int], activity_of: dict[str, str]) -> dict:
    """Area accuracy on the fit split when each activity's hyperedges are labelled by a
    labeller fitted on the other activities (CV_FOLDS folds of activities)."""

    activities = sorted({activity_of[sid] for sid in fit_samples})
    fold_of = {a: k % CV_FOLDS for k, a in enumerate(activities)}
    cv_pred: dict[int, str | None] = {}
    for fold in range(min(CV_FOLDS, len(activities))):
        held = [i for i in fit_idx if fold_of[activity_of[edges[i]["sample_id"]]] == fold]
        rest = {sid for sid in fit_samples if fold_of[activity_of[sid]] != fold}
        labeller.fit(*_fit_examples(rest, scene, taxonomy))
        for i, (area, _) in zip(held, labeller.label([member_labels[i] for i in held])):
            cv_pred[i] = area
    order = sorted(cv_pred)
    return _accuracy([cv_pred[i] for i in order], order, truth, taxonomy)


def _accuracy(predicted: list[str | None], idx: list[int], truth: tuple[list, list],
              taxonomy) -> dict:
    """Hyperedge-level accuracy (``accuracy``, ``n``) of the hyperedges ``idx`` and the
    object-level one (``object_accuracy``, ``objects``: each member under its hyperedge's
    label against its own room, what G_k shows of it)."""
    from gala_core.scene.areas import area_accuracy, object_accuracy

    ref_rooms, member_rooms = truth
    out = area_accuracy(predicted, [ref_rooms[i] for i in idx], taxonomy)
    obj = object_accuracy(predicted, [member_rooms[i] for i in idx], taxonomy)
    out.update(object_accuracy=obj["accuracy"], objects=obj["n"])
    return out


def _label_llm(cfg: dict, taxonomy, edges: list[dict], member_labels: list[list[str]],
               progress: bool) -> tuple[list[dict], dict[str, Any]]:
    """AREAS rows from prompting the generator with each hyperedge's member labels, and the
    number of prompts it generated."""
    from gala_core.scene.areas import labels_text
    from gala_core.scene.generative import generate_parsed, load_generator, parse_choice

    template = require(cfg, "prompt", str, "area_label")
    retry = require(cfg, "retry_suffix", str, "area_label")
    free_text = require(cfg, "free_text", bool, "area_label")
    generator = load_generator(cfg, "area_label", LLM_STAGE_KEYS)
    areas = ", ".join(a.replace("_", " ") for a in taxonomy.areas)
    try:
        prompts = [template.format(labels=labels_text(labels), areas=areas)
                   for labels in member_labels]
    except (KeyError, IndexError) as exc:
        raise ConfigError(f"parameter 'area_label.prompt' uses an unknown field {exc}; "
                          "it may use {labels} and {areas}", path="params.yaml") from None
    answers = generate_parsed(generator, prompts,
                              lambda t: parse_choice(t, taxonomy.areas, free_text), retry,
                              progress=progress, desc="area-label[llm]")
    rows = []
    for e, prompt, ans in zip(edges, prompts, answers):
        rows.append({"sample_id": e["sample_id"], "hyperedge_id": e["hyperedge_id"],
                     "area_label": ans.value, "confidence": None, "backend": "llm",
                     "prompt": prompt, "raw_output": ans.raw, "problem": ans.problem})
    return rows, {"generated_prompts": generator.n_generated}


def _split_accuracy(predicted: list[str | None], edges: list[dict], split_of: dict[str, str],
                    truth: tuple[list, list], taxonomy, fit_split: str | None) -> dict:
    """split -> area accuracy vs the reference rooms, beside the fit split's majority area."""
    from gala_core.scene.areas import area_accuracy

    ref_rooms = truth[0]
    out: dict[str, dict] = {}
    fit_areas = collections.Counter(taxonomy.area_of_room(ref_rooms[i]) for i, e in enumerate(edges)
                                    if split_of.get(e["sample_id"]) == fit_split)
    fit_areas.pop(None, None)
    majority = min(fit_areas, key=lambda a: (-fit_areas[a], a)) if fit_areas else None
    for split in sorted({s for s in split_of.values()}):
        idx = [i for i, e in enumerate(edges) if split_of.get(e["sample_id"]) == split]
        m = _accuracy([predicted[i] for i in idx], idx, truth, taxonomy)
        m["baseline_majority_area"] = area_accuracy([majority] * len(idx),
                                                    [ref_rooms[i] for i in idx], taxonomy)["accuracy"]
        out[split] = m
    return out


def _summary_text(backend: str, rows: list[dict], unlabelled: list[dict], metrics: dict,
                  split_of: dict[str, str]) -> str:
    """The stage's summary line: accuracy per split, train CV, the first unlabelled problem."""
    accs = ", ".join(f"{s} {metrics[s]['accuracy']}" for s in sorted(set(split_of.values()))
                     if metrics[s]["accuracy"] is not None)
    problem_note = (f"; {len(unlabelled)} unlabelled (first: {unlabelled[0]['problem']})"
                    if unlabelled else "")
    return (f"{backend}: {len(rows)} hyperedges labelled; accuracy vs reference "
            f"room: {accs or 'n/a'}"
            + (f" (train CV {metrics['train_cv']['accuracy']})"
               if "train_cv" in metrics else "") + problem_note)

"""Stage tricl-encode: Step 1's labelled hypergraphs -> TriCL embeddings, membership scores,
the refined knowledge G_k and the room probe.

Reads objects, hyperedges, incidence (Step 1), areas (z_j) and attribute scores (r_j), and
samples (splits; BDDL only for the probe's reference rooms). Trains TriCL on the instances of
``tricl.train_splits`` (or loads a checkpoint trained with the same params), encodes every
instance, and writes under ``out_dir``: ``node_embeddings.parquet``,
``hyperedge_embeddings.parquet``, ``membership.parquet``, ``knowledge.parquet``,
``encoder.pt`` and the dvclive log ``live/`` (one curve per loss term).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from tqdm import tqdm

from gala_core.config import require, section
from gala_core.data import schema
from gala_core.data.io import read_table, write_json, write_table
from gala_core.errors import ConfigError, GalaError
from gala_core.pipeline.common import summary

if TYPE_CHECKING:
    from gala_core.tricl.texts import TextParams

DEFAULT_TEXT_MODEL = "all-MiniLM-L6-v2"


def _group(rows: list[dict], key: str = "sample_id") -> dict[str, list[dict]]:
    out: dict[str, list[dict]] = {}
    for row in rows:
        out.setdefault(row[key], []).append(row)
    return out


def _reference_rooms(samples: list[dict]) -> dict[tuple[str, str], str | None]:
    """(sample_id, instance) -> reference room, for samples whose BDDL parsed; (sample_id, None)
    -> the room of a one-room scene (ALFRED: its FloorPlan's room) for every object in it."""
    from gala_core.benchmarks import registry
    from gala_core.data.bddl import parse_problem
    from gala_core.errors import BddlError
    from gala_core.scene.rooms import object_rooms

    out: dict[tuple[str, str], str | None] = {}
    for s in samples:
        area_truth = registry.of_sample(s).area_truth
        if area_truth is not None:  # the benchmark knows the one room of its scene
            out[(s["sample_id"], None)] = area_truth(s)
            continue
        if not s["bddl_ok"] or not s["bddl"]:
            continue
        try:
            problem = parse_problem(s["bddl"], s["bddl_path"] or s["sample_id"])
        except BddlError:
            continue
        for name, room in object_rooms(problem).items():
            out[(s["sample_id"], name)] = room
    return out


def probe_labels(samples: list[dict], node_rows: list[dict]
                 ) -> tuple[list[str | None], list[str], list[str]]:
    """(reference room or None, split, activity) of every node row (``sample_id``,
    ``object_id``): the room probe's targets and its cross-validation groups."""
    rooms_of = _reference_rooms(samples)
    split_of = {s["sample_id"]: s["split"] for s in samples}
    activity_of = {s["sample_id"]: s["activity"] for s in samples}
    rooms = [rooms_of.get((r["sample_id"], r["object_id"]), rooms_of.get((r["sample_id"], None)))
             for r in node_rows]
    return (rooms, [split_of[r["sample_id"]] for r in node_rows],
            [activity_of[r["sample_id"]] for r in node_rows])


@dataclass
class Instances:
    """Every instance with objects, ready for TriCL: ``per_sample`` rows (sample_id, split,
    objects, edges, pairs, area_labels, scores, node_texts, edge_texts, x, e_attr) and their
    ``graphs`` in the same order; ``samples`` is samples.parquet as read."""

    samples: list[dict]
    per_sample: list[dict]
    graphs: list
    in_dim: int
    missing_area: int
    unscored: int


def load_instances(text_p: TextParams, objects_path: str | Path, hyperedges_path: str | Path,
                   incidence_path: str | Path, areas_path: str | Path, scores_path: str | Path,
                   samples_path: str | Path, embed: Callable[[list[str]], np.ndarray]
                   ) -> Instances:
    """Read Step 1's hypergraphs with their area labels and scores, build the node texts c_i and
    hyperedge texts z_j (``text_p``: :class:`~gala_core.tricl.texts.TextParams`), encode each
    distinct text once with ``embed`` and make one PyG graph per instance."""
    import torch

    from gala_core.tricl.texts import encode_distinct, hyperedge_text, node_text
    from gala_core.tricl.train import make_graph

    samples = read_table(samples_path, schema.SAMPLES).to_pylist()
    objects = _group(read_table(objects_path, schema.OBJECTS).to_pylist())
    hyperedges = _group(read_table(hyperedges_path, schema.HYPEREDGES).to_pylist())
    incidence = _group(read_table(incidence_path, schema.INCIDENCE).to_pylist())
    area_of = {(a["sample_id"], a["hyperedge_id"]): a["area_label"]
               for a in read_table(areas_path, schema.AREAS).to_pylist()}
    score_of: dict[tuple[str, str], dict[str, float | None]] = {}
    for r in read_table(scores_path, schema.ATTRIBUTE_SCORES).to_pylist():
        score_of.setdefault((r["sample_id"], r["object_id"]), {})[r["attribute"]] = r["r"]
    split_of = {s["sample_id"]: s["split"] for s in samples}
    unknown = sorted(set(objects) - set(split_of))
    if unknown:
        raise GalaError(f"objects of sample {unknown[0]!r} that samples.parquet does not list "
                        "(rerun prepare and detect on the same dataset)", path=objects_path)

    # ------------------------------------------------------------------ texts and graphs
    sample_ids = [s["sample_id"] for s in samples if objects.get(s["sample_id"])]
    per_sample: list[dict] = []
    missing_area = unscored = 0
    for sid in sample_ids:
        objs, edges = objects[sid], hyperedges.get(sid, [])
        row = {o["object_id"]: i for i, o in enumerate(objs)}
        col = {e["hyperedge_id"]: j for j, e in enumerate(edges)}
        pairs = []
        for inc in incidence.get(sid, []):
            if inc["object_id"] not in row or inc["hyperedge_id"] not in col:
                raise GalaError(f"incidence row ({inc['object_id']}, {inc['hyperedge_id']}) of "
                                f"sample {sid!r} names an object or hyperedge that objects / "
                                "hyperedges.parquet lack (rerun cluster)", path=incidence_path)
            if inc["weight"] != 0:
                pairs.append((row[inc["object_id"]], col[inc["hyperedge_id"]]))
        labels = [area_of.get((sid, e["hyperedge_id"])) for e in edges]
        missing_area += sum(lab is None for lab in labels)
        scores = [score_of.get((sid, o["object_id"]), {}) for o in objs]
        unscored += sum(a not in sc for o, sc in zip(objs, scores) for a in o["attributes"])
        per_sample.append({
            "sample_id": sid, "split": split_of[sid], "objects": objs, "edges": edges,
            "pairs": sorted(set(pairs)), "area_labels": labels, "scores": scores,
            "node_texts": [node_text(o["label"], o["attributes"], sc, text_p)
                           for o, sc in zip(objs, scores)],
            "edge_texts": [hyperedge_text(lab, text_p) for lab in labels],
        })
    all_texts = [t for s in per_sample for t in s["node_texts"] + s["edge_texts"]]
    vectors = encode_distinct(all_texts, embed)
    in_dim = int(vectors.shape[1]) if vectors.ndim == 2 and vectors.shape[0] else 0
    if in_dim == 0:
        raise GalaError("no objects to encode (run detect and cluster first)", path=objects_path)
    graphs, offset = [], 0
    for s in per_sample:
        n, m = len(s["node_texts"]), len(s["edge_texts"])
        s["x"] = vectors[offset:offset + n]
        s["e_attr"] = vectors[offset + n:offset + n + m]
        offset += n + m
        index = torch.tensor(s["pairs"], dtype=torch.long).reshape(-1, 2).T.contiguous()
        graphs.append(make_graph(torch.from_numpy(np.ascontiguousarray(s["x"])),
                                 torch.from_numpy(np.ascontiguousarray(s["e_attr"])), index))
    return Instances(samples, per_sample, graphs, in_dim, missing_area, unscored)


def _no_features() -> dict:
    """The per-object columns of a G_k without objects."""
    return {"object_ids": [], "object_areas": [], "membership": [], "preferred_area": [],
            "preferred_score": [], "node_features": [], "area_features": []}


def _projections(per_sample: list[dict], encoded, fit_split: str, dim: int):
    """PCA of the node embeddings w_i and of the hyperedge embeddings d_j, each fitted on the
    fit split's instances: how TriCL's outputs reach the tiny planner (``dim`` wide)."""
    from sklearn.decomposition import PCA

    fit = [k for k, s in enumerate(per_sample) if s["split"] == fit_split] or \
        list(range(len(per_sample)))
    out = []
    for parts in (encoded.nodes, encoded.hyperedges):
        rows = np.concatenate([parts[k].numpy() for k in fit
                               if parts[k].shape[0]]).astype(np.float64)
        width = max(1, min(dim, rows.shape[0], rows.shape[1]))
        out.append(_Projection(PCA(n_components=width, svd_solver="full").fit(rows), dim))
    return out


class _Projection:
    """A fitted PCA whose output is always ``dim`` wide: a fit split with fewer nodes or
    hyperedges than ``dim`` (a handful of detections) leaves the trailing columns zero, so the
    planner's feature block keeps the width ``tricl.planner_dim`` promises."""

    def __init__(self, pca, dim: int):
        self.pca, self.dim = pca, dim

    def transform(self, x: np.ndarray) -> np.ndarray:
        out = np.zeros((x.shape[0], self.dim))
        if x.shape[0]:
            out[:, :self.pca.n_components_] = self.pca.transform(x.astype(np.float64))
        return out


def _scenes(samples: list[dict], per_sample: list[dict], encoded) -> list:
    """Every instance's refinement inputs with its benchmark's membership truth (each
    object's reference room) and its activity."""
    from gala_core.tricl.knowledge import Area, SceneKnowledge

    rooms_of = _reference_rooms(samples)
    activity_of = {s["sample_id"]: s["activity"] for s in samples}
    scenes = []
    for k, s in enumerate(per_sample):
        sid = s["sample_id"]
        areas = [Area(e["hyperedge_id"].rsplit("#", 1)[-1], s["area_labels"][j],
                      sorted(i for i, jj in s["pairs"] if jj == j), [j])
                 for j, e in enumerate(s["edges"])]
        truth = [rooms_of.get((sid, o["object_id"]), rooms_of.get((sid, None)))
                 for o in s["objects"]]
        scenes.append(SceneKnowledge(len(s["objects"]), areas, encoded.membership[k].numpy(),
                                     encoded.hyperedges[k].numpy(), truth, activity_of[sid]))
    return scenes


def _knowledge(params: dict[str, Any], samples: list[dict], per_sample: list[dict], encoded,
               text_p: TextParams, know_p, fit_split: str, dim: int) -> tuple[list[dict], dict]:
    """G_k of every instance (its XML with D's memberships, and per object the features the
    tiny planner reads), refined by the rule chosen on the fit split; and the report."""
    from gala_core.scene.areas import AreaTaxonomy
    from gala_core.tricl.knowledge import (
        ObjectNode,
        memberships,
        refine,
        refined_accuracy,
        select_rule,
        to_xml,
    )
    from gala_core.tricl.texts import flagged_attributes

    taxonomy = AreaTaxonomy.from_cfg(section(params, "area_label").get("taxonomy"),
                                     "area_label")
    scenes = _scenes(samples, per_sample, encoded)
    rule, report = select_rule([sc for sc, s in zip(scenes, per_sample)
                                if s["split"] == fit_split], know_p, taxonomy.covers)
    for split in sorted({s["split"] for s in per_sample} - {fit_split}):
        report[split] = refined_accuracy([sc for sc, s in zip(scenes, per_sample)
                                          if s["split"] == split], rule, taxonomy.covers)
    node_pca, edge_pca = _projections(per_sample, encoded, fit_split, dim)
    rows, counts = [], {"areas_before": 0, "areas_after": 0, "moved": 0, "merged": 0}
    for k, (s, sc) in enumerate(zip(per_sample, scenes)):
        nodes = [ObjectNode(o["object_id"], o["label"],
                            tuple(flagged_attributes(o["attributes"], r, text_p)))
                 for o, r in zip(s["objects"], s["scores"])]
        result = refine(sc.n_objects, sc.areas, sc.scores, sc.hyperedge_emb, rule)
        member = memberships(sc.n_objects, result.areas, sc.scores)
        area_of = {i: a for a in result.areas for i in a.members}
        node_f = node_pca.transform(encoded.nodes[k].numpy())
        edge_f = (edge_pca.transform(sc.hyperedge_emb) if len(sc.areas)
                  else np.zeros((0, dim)))
        features = {"object_ids": [o["object_id"] for o in s["objects"]],
                    "object_areas": [area_of[i].area_id if i in area_of else None
                                     for i in range(sc.n_objects)],
                    "membership": [m.own if m else None for m in member],
                    "preferred_area": [m.preferred if m else None for m in member],
                    "preferred_score": [m.preferred_score if m else None for m in member],
                    "node_features": np.round(node_f, 5).astype(np.float32).tolist(),
                    "area_features": [np.round(edge_f[area_of[i].parts].mean(axis=0), 5)
                                      .astype(np.float32).tolist() if i in area_of
                                      else [0.0] * dim
                                      for i in range(sc.n_objects)]}
        rows.append({"sample_id": s["sample_id"], "hypergraph_xml": to_xml(s["sample_id"], nodes,
                                                                           sc.areas),
                     "knowledge_xml": to_xml(s["sample_id"], nodes, result.areas, member),
                     "n_areas": len(result.areas), "n_moved": result.n_moved,
                     "n_merged": result.n_merged, **features})
        counts["moved"] += result.n_moved
        counts["merged"] += result.n_merged
        counts["areas_before"] += len(sc.areas)
        counts["areas_after"] += len(result.areas)
    return rows, {**counts, "refinement": report}


def _accuracy_text(gk: dict) -> str:
    fit = gk["refinement"]["fit"]
    others = [f"{split} {v['before']} -> {v['after']}" for split, v in gk["refinement"].items()
              if isinstance(v, dict) and "after" in v]
    return (f"train {fit['before']} -> {fit['after_oof']} (out of fold)"
            + (f", {', '.join(others)}" if others else ""))


def tricl_encode(params: dict[str, Any], objects_path: str | Path, hyperedges_path: str | Path,
                 incidence_path: str | Path, areas_path: str | Path, scores_path: str | Path,
                 samples_path: str | Path, out_dir: str | Path, metrics_out: str | Path | None,
                 checkpoint_in: str | Path | None = None,
                 embed: Callable[[list[str]], np.ndarray] | None = None,
                 progress: bool = True) -> dict:
    """Run the stage (module docstring); ``embed`` replaces E_θ (tests pass a small one)."""
    from gala_core.tricl.knowledge import KnowledgeParams, to_xml
    from gala_core.tricl.probe import probe_accuracy
    from gala_core.tricl.texts import TextParams
    from gala_core.tricl.train import (
        TrainParams,
        encode,
        load_checkpoint,
        save_checkpoint,
        train,
        trained_params,
    )

    t0 = time.perf_counter()
    cfg = section(params, "tricl")
    text_p = TextParams.from_dict(cfg.get("texts") or {})
    train_p = TrainParams.from_dict(cfg)
    know_p = KnowledgeParams.from_dict(cfg.get("knowledge") or {})
    probe_cfg = cfg.get("probe") or {}
    train_splits = require(cfg, "train_splits", (list, str), "tricl")
    if isinstance(train_splits, str):
        train_splits = [train_splits]
    if not isinstance(train_splits, list) or not train_splits:
        raise ConfigError(f"tricl.train_splits must be a non-empty list of splits, got "
                          f"{train_splits!r}", path="params.yaml")
    text_model = cfg.get("text_model") or None
    out_dir = Path(out_dir)

    if embed is None:
        from gala_core.embeddings import shared_embedder

        embed = shared_embedder(text_model).encode
    data = load_instances(text_p, objects_path, hyperedges_path, incidence_path, areas_path,
                          scores_path, samples_path, embed)
    samples, per_sample, graphs, in_dim = data.samples, data.per_sample, data.graphs, data.in_dim
    missing_area, unscored = data.missing_area, data.unscored

    # ------------------------------------------------------------------ train or load
    ckpt_params = trained_params(cfg, text_model or DEFAULT_TEXT_MODEL, in_dim)
    history: list[dict[str, float]] = []
    train_idx = [k for k, s in enumerate(per_sample) if s["split"] in train_splits]
    if checkpoint_in is not None:
        model = load_checkpoint(checkpoint_in, ckpt_params)
    else:
        if not train_idx:
            raise ConfigError(f"no instances in tricl.train_splits {train_splits} to train on "
                              f"(splits present: {sorted({s['split'] for s in per_sample})})",
                              path="params.yaml")
        from dvclive import Live

        live_dir = out_dir / "live"
        with Live(dir=str(live_dir), save_dvc_exp=False, dvcyaml=None, report=None) as live:
            def log_epoch(epoch: int, means: dict[str, float]) -> None:
                for name in ("loss", *train_p.losses):
                    live.log_metric(f"L_{name}" if name != "loss" else "L", means[name])
                live.next_step()

            model, history = train([graphs[k] for k in train_idx], in_dim, train_p,
                                   log_epoch=log_epoch, progress=progress)
        save_checkpoint(model, ckpt_params, out_dir / "encoder.pt")
    encoded = encode(model, graphs, num_threads=train_p.num_threads,
                     text_residual=train_p.text_residual)

    # ------------------------------------------------------------------ artifacts
    node_rows, edge_rows, member_rows = [], [], []
    for k, s in enumerate(tqdm(per_sample, desc="tricl-encode[knowledge]", unit="sample",
                               disable=not progress)):
        sid, objs, edges = s["sample_id"], s["objects"], s["edges"]
        w = encoded.nodes[k].numpy()
        d = encoded.hyperedges[k].numpy()
        scores = encoded.membership[k].numpy()
        member = {(i, j) for i, j in s["pairs"]}
        for i, o in enumerate(objs):
            node_rows.append({"sample_id": sid, "object_id": o["object_id"], "split": s["split"],
                              "text": s["node_texts"][i], "text_emb": s["x"][i].tolist(),
                              "node_emb": w[i].tolist()})
            for j, e in enumerate(edges):
                member_rows.append({"sample_id": sid, "object_id": o["object_id"],
                                    "hyperedge_id": e["hyperedge_id"],
                                    "member": (i, j) in member, "score": float(scores[i, j])})
        for j, e in enumerate(edges):
            edge_rows.append({"sample_id": sid, "hyperedge_id": e["hyperedge_id"],
                              "area_label": s["area_labels"][j], "text": s["edge_texts"][j],
                              "text_emb": s["e_attr"][j].tolist(), "hyperedge_emb": d[j].tolist()})
    knowledge_rows, gk = _knowledge(params, samples, per_sample, encoded, text_p, know_p,
                                    train_splits[0], require(cfg, "planner_dim", int, "tricl"))
    covered = {r["sample_id"] for r in knowledge_rows}
    for s in samples:  # instances without objects (excluded upstream) get an empty G_k
        if s["sample_id"] not in covered:
            empty = to_xml(s["sample_id"], [], [])
            knowledge_rows.append({"sample_id": s["sample_id"], "hypergraph_xml": empty,
                                   "knowledge_xml": empty, "n_areas": 0, "n_moved": 0,
                                   "n_merged": 0, **_no_features()})
    order = {s["sample_id"]: i for i, s in enumerate(samples)}
    knowledge_rows.sort(key=lambda r: order[r["sample_id"]])
    dim, text_dim = train_p.hidden_dim + (in_dim if train_p.text_residual else 0), in_dim
    write_table(node_rows, out_dir / "node_embeddings.parquet",
                schema.node_embeddings_schema(dim, text_dim))
    write_table(edge_rows, out_dir / "hyperedge_embeddings.parquet",
                schema.hyperedge_embeddings_schema(dim, text_dim))
    write_table(member_rows, out_dir / "membership.parquet", schema.MEMBERSHIP)
    write_table(knowledge_rows, out_dir / "knowledge.parquet", schema.KNOWLEDGE)

    # ------------------------------------------------------------------ probe and metrics
    rooms, splits, groups = probe_labels(samples, node_rows)
    probe_kw = {"C": require(probe_cfg, "C", list, "tricl.probe"),
                "folds": require(probe_cfg, "folds", int, "tricl.probe"),
                "max_iter": require(probe_cfg, "max_iter", int, "tricl.probe"),
                "fit_split": train_splits[0]}
    tricl_probe = probe_accuracy(np.array([r["node_emb"] for r in node_rows]), rooms, splits,
                                 groups, **probe_kw)
    text_probe = probe_accuracy(np.array([r["text_emb"] for r in node_rows]), rooms, splits,
                                groups, **probe_kw)
    probe = {split: {"tricl": tricl_probe[split]["accuracy"],
                     "text": text_probe[split]["accuracy"], "n": tricl_probe[split]["n"],
                     "C_tricl": tricl_probe[split]["C"], "C_text": text_probe[split]["C"]}
             for split in tricl_probe}
    metrics = {
        "probe": probe,
        "loss": {k: round(v, 6) for k, v in (history[-1] if history else {}).items()},
        "knowledge": gk,
        "instances": {"encoded": len(per_sample), "trained_on": len(train_idx)
                      if checkpoint_in is None else 0},
    }
    if metrics_out:
        write_json(metrics, metrics_out)
    shown = ", ".join(f"{split} {v['tricl']} vs text {v['text']}" for split, v in probe.items()
                      if split != probe_kw["fit_split"])
    notes = []
    if missing_area:
        notes.append(f"{missing_area} hyperedges without an area label (text "
                     f"{text_p.missing_area!r})")
    if unscored:
        notes.append(f"{unscored} attributes without a score (not flagged)")
    source = (f"checkpoint {checkpoint_in}" if checkpoint_in is not None else
              f"untrained: the control, L at initialisation on {len(train_idx)} instances"
              if train_p.untrained else
              f"{train_p.epochs} epochs on {len(train_idx)} {'+'.join(train_splits)} instances")
    final = (f", final L {history[-1]['loss']:.4f}" if history else "")
    summary("tricl-encode", f"{len(per_sample)} instances encoded ({source}{final}); room "
                            f"probe {shown or 'n/a'}; G_k: {gk['areas_before']} -> "
                            f"{gk['areas_after']} areas, {gk['moved']} nodes moved, "
                            f"{gk['merged']} areas merged; object area accuracy "
                            f"{_accuracy_text(gk)}"
                            + (f"; {'; '.join(notes)}" if notes else "")
                            + f" ({time.perf_counter() - t0:.1f}s)")
    return metrics

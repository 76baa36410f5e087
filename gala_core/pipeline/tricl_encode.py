"""Stage tricl-encode: Step 1's labelled hypergraphs -> TriCL embeddings, membership scores,
the refined knowledge G_k and the room probe.

Reads objects, hyperedges, incidence (Step 1), areas (z_j) and attribute scores (r_j), and
samples (splits; BDDL only for the probe's reference rooms). Trains TriCL on the instances of
``tricl.train_splits`` (or loads a checkpoint trained with the same params), encodes every
instance, and writes under ``out_dir``: ``node_embeddings.parquet``,
``hyperedge_embeddings.parquet``, ``membership.parquet``, ``knowledge.parquet``,
``encoder.pt`` and the dvclive log ``live/`` (one curve per loss term).

This module orchestrates; the instances (:mod:`gala_core.tricl.instances`), the reading of the
``tricl`` section (:mod:`gala_core.tricl.settings`) and the planner's projections and G_k rows
(:mod:`gala_core.tricl.features`) live in ``gala_core.tricl``, where joint training reads them
too.

Memory follows a chunk of instances, not the dataset: the inputs stay columnar (Arrow) and are
read a chunk of samples at a time, an instance keeps only its text ids and incidences (its
features are rows of one table of distinct text embeddings, :class:`IndexedGraphs`), every
output is encoded, built and streamed to Parquet a chunk at a time (:class:`ParquetStream`),
and the probe fits on at most ``tricl.probe.max_fit_nodes`` nodes and reads the rest back in
chunks.

G_k needs every instance before its first row: the refinement rule is chosen on the fit split
(:func:`~gala_core.tricl.knowledge.select_rule`) and the planner's projections of w_i and d_j
are PCAs fitted on it. The encoding pass keeps each instance's
:class:`~gala_core.tricl.knowledge.SceneKnowledge` (D's scores, d_j, the unrefined areas: small
arrays), the projections fit on at most ``tricl.planner_fit_rows`` rows, w_i read back from
``node_embeddings.parquet``, and a second pass streams ``knowledge.parquet``.

What does not depend on TriCL is kept between runs under ``out_dir/.cache`` (not a DVC out):
E_θ's table of the distinct texts, keyed on the model's bytes and the texts (a hit never loads
MiniLM), and the text-only probe, keyed on its inputs' bytes, params and code. A rerun that
changes only TriCL's params (a Table 2 cell) reads both and writes the same bytes.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
from tqdm import tqdm

from gala_core.config import section
from gala_core.data import schema
from gala_core.data.io import ParquetStream, write_json
from gala_core.errors import ConfigError
from gala_core.pipeline.common import summary
from gala_core.tricl.features import (
    RowReader,
    empty_knowledge,
    fit_projections,
    knowledge_row,
    object_nodes,
    scan_column,
)
from gala_core.tricl.instances import CHUNK, Instances, Subset, load_instances
from gala_core.tricl.settings import DEFAULT_TEXT_MODEL, TriclParams, tricl_params

# rows per Parquet row group, which a stream holds at once: embeddings (640 float32 columns:
# 21 MB), membership (ALFRED's ids are ~200 bytes a row: 13 MB), knowledge. Below these sizes a
# file is one row group, as pq.write_table writes it (the generated households' 5,618 nodes,
# 54,092 memberships and 360 knowledge rows keep their bytes).
EMBEDDING_ROW_GROUP = 8192
MEMBERSHIP_ROW_GROUP = 65536
KNOWLEDGE_ROW_GROUP = 1024  # two XML strings a row (ALFRED's: ~20 KB)
# under out_dir, beside the outputs but none of them: DVC neither tracks nor removes it, so a
# rerun reuses what did not change (E_θ's table, the text-only probe) and `dvc repro` stays a
# no-op; every entry is keyed on the bytes it was computed from
CACHE_DIR = ".cache"


def sample_rooms(sample: dict) -> tuple[dict[str, str | None], str | None]:
    """(instance -> reference room from the sample's BDDL, the room of a one-room scene): the
    room probe's targets. ALFRED knows its scene's one room (FloorPlan); a sample whose BDDL
    does not parse has none."""
    from gala_core.benchmarks import registry
    from gala_core.data.bddl import parse_problem
    from gala_core.errors import BddlError
    from gala_core.scene.rooms import object_rooms

    area_truth = registry.of_sample(sample).area_truth
    if area_truth is not None:  # the benchmark knows the one room of its scene
        return {}, area_truth(sample)
    if not sample.get("bddl_ok") or not sample.get("bddl"):
        return {}, None
    try:
        problem = parse_problem(sample["bddl"], sample.get("bddl_path") or sample["sample_id"])
    except BddlError:
        return {}, None
    return object_rooms(problem), None

def train_or_load(p: TriclParams, inst: Instances, out_dir: Path,
                  checkpoint_in: str | Path | None, progress: bool):
    """(model, per-epoch loss history, indices of the instances trained on): TriCL trained
    on the instances of ``tricl.train_splits`` (checkpoint and dvclive log written; no epoch
    under ``tricl.untrained``), or the checkpoint ``checkpoint_in`` when it was trained with
    the same params."""
    from gala_core.tricl.train import load_checkpoint, save_checkpoint, train, trained_params

    ckpt_params = trained_params(p.cfg, p.text_model or DEFAULT_TEXT_MODEL, inst.in_dim)
    train_idx = [k for k, split in enumerate(inst.splits) if split in p.train_splits]
    if checkpoint_in is not None:
        return load_checkpoint(checkpoint_in, ckpt_params), [], train_idx
    if not train_idx:
        raise ConfigError(f"no instances in tricl.train_splits {p.train_splits} to train on "
                          f"(splits present: {sorted(set(inst.splits))})", path="params.yaml")
    from dvclive import Live

    with Live(dir=str(out_dir / "live"), save_dvc_exp=False, dvcyaml=None, report=None) as live:
        def log_epoch(epoch: int, means: dict[str, float]) -> None:
            for name in ("loss", *p.train.losses):
                live.log_metric(f"L_{name}" if name != "loss" else "L", means[name])
            live.next_step()

        graphs = Subset(inst.graphs, train_idx)
        model, history = train(graphs, inst.in_dim, p.train, log_epoch=log_epoch,
                               progress=progress)
    save_checkpoint(model, ckpt_params, out_dir / "encoder.pt")
    return model, history, train_idx


def _fixed_lists(matrix: np.ndarray) -> pa.Array:
    """A (rows, dim) float32 matrix as a fixed-size list column."""
    flat = pa.array(np.ascontiguousarray(matrix, dtype=np.float32).reshape(-1))
    return pa.FixedSizeListArray.from_arrays(flat, matrix.shape[1])


def _table(columns: dict[str, Any], sch: pa.Schema) -> pa.Table:
    return pa.Table.from_arrays([columns[name] if isinstance(columns[name], pa.Array)
                                 else pa.array(columns[name], sch.field(name).type)
                                 for name in sch.names], schema=sch)


def instance_rows(inst: Instances, k: int, objs: list[dict], edges: list[dict],
                  area_labels: list[str | None], encoded: tuple, node_offset: int
                  ) -> tuple[dict[str, dict], Any]:
    """The node, hyperedge and membership columns of instance ``k`` (lists and arrays, joined
    per chunk by :func:`_chunk_tables`) from its encoding ``(w, d, scores)``, and its
    :class:`~gala_core.tricl.knowledge.SceneKnowledge` (the unrefined areas, D's scores, d_j,
    each object's reference room, the activity): what G_k is refined from once every instance
    is encoded (its nodes start at row ``node_offset``)."""
    from gala_core.tricl.knowledge import Area, SceneKnowledge

    sid, split = inst.sample_ids[k], inst.splits[k]
    w, d, scores = (t.numpy() for t in encoded)
    node_ids, edge_ids = inst.graphs.node_ids[k], inst.graphs.edge_ids[k]
    pairs = inst.graphs.pairs[k]
    n, m = len(objs), len(edges)
    oids, eids = [o["object_id"] for o in objs], [e["hyperedge_id"] for e in edges]
    member = np.zeros((n, m), dtype=bool)
    member[pairs[:, 0], pairs[:, 1]] = True
    columns = {
        "nodes": {"sample_id": [sid] * n, "object_id": oids, "split": [split] * n,
                  "text": [inst.texts[t] for t in node_ids], "text_emb": inst.table[node_ids],
                  "node_emb": w},
        "edges": {"sample_id": [sid] * m, "hyperedge_id": eids, "area_label": area_labels,
                  "text": [inst.texts[t] for t in edge_ids], "text_emb": inst.table[edge_ids],
                  "hyperedge_emb": d},
        "membership": {"sample_id": [sid] * (n * m),
                       "object_id": [o for o in oids for _ in range(m)],
                       "hyperedge_id": eids * n, "member": member.reshape(-1),
                       "score": scores.reshape(-1).astype(np.float32)}}
    areas = [Area(e["hyperedge_id"].rsplit("#", 1)[-1], area_labels[j],
                  [int(i) for i in pairs[pairs[:, 1] == j, 0]], [j]) for j, e in enumerate(edges)]
    scene = SceneKnowledge(n, areas, scores, d, inst.node_rooms[node_offset:node_offset + n],
                           inst.activities[k])
    return columns, scene


# the float32 matrix columns of each output (fixed-size lists); the others are flat
_MATRIX_COLUMNS = {"nodes": ("text_emb", "node_emb"), "edges": ("text_emb", "hyperedge_emb"),
                   "membership": ()}


def _chunk_tables(parts: list[dict[str, dict]], schemas: dict[str, pa.Schema]
                  ) -> dict[str, pa.Table]:
    """One table per output from the columns of a chunk's instances (:func:`instance_rows`),
    in instance order: one Arrow conversion per chunk, not per instance."""
    tables = {}
    for name, sch in schemas.items():
        columns: dict[str, Any] = {}
        for col in sch.names:
            values = [part[name][col] for part in parts]
            if col in _MATRIX_COLUMNS[name]:
                columns[col] = _fixed_lists(np.concatenate(values))
            elif isinstance(values[0], np.ndarray):
                columns[col] = np.concatenate(values)
            else:
                columns[col] = [v for value in values for v in value]
        tables[name] = _table(columns, sch)
    return tables


def write_outputs(model, inst: Instances, p: TriclParams, out_dir: Path, progress: bool
                  ) -> list:
    """Encode every instance a chunk at a time and stream its rows to the node, hyperedge and
    membership artifacts; returns every instance's
    :class:`~gala_core.tricl.knowledge.SceneKnowledge` (a few small arrays each: D's scores
    and d_j), from which :func:`refine_knowledge` writes G_k."""
    from gala_core.tricl.train import encode_chunks

    width = p.width(inst.in_dim)
    schemas = (schema.node_embeddings_schema(width, inst.in_dim),
               schema.hyperedge_embeddings_schema(width, inst.in_dim))
    scenes: list = []
    bar = tqdm(total=len(inst.sample_ids), desc="tricl-encode[encode]", unit="sample",
               disable=not progress)
    with ParquetStream(out_dir / "node_embeddings.parquet", schemas[0],
                       EMBEDDING_ROW_GROUP) as nodes, \
            ParquetStream(out_dir / "hyperedge_embeddings.parquet", schemas[1],
                          EMBEDDING_ROW_GROUP) as edges, \
            ParquetStream(out_dir / "membership.parquet", schema.MEMBERSHIP,
                          MEMBERSHIP_ROW_GROUP) as members:
        streams = {"nodes": nodes, "edges": edges, "membership": members}
        offsets = inst.node_offsets()
        for start, enc in encode_chunks(model, inst.graphs, CHUNK, p.train.num_threads,
                                        p.train.text_residual):
            if p.knowledge.scores == "masked":
                enc.membership = _masked_membership(model, inst, start, len(enc.nodes), p)
            scenes += _write_chunk(inst, start, enc, offsets, schemas, streams)
            pa.default_memory_pool().release_unused()  # Arrow's pool keeps freed pages
            bar.update(len(enc.nodes))
    bar.close()
    return scenes


def _masked_membership(model, inst: Instances, start: int, count: int, p: TriclParams
                       ) -> list:
    """D's scores of instances ``start`` .. ``start + count - 1`` with each node's own
    incidences hidden (``tricl.knowledge.scores: masked``), what membership.parquet and G_k
    then carry."""
    import torch

    from gala_core.tricl.masked import masked_scores
    from gala_core.tricl.train import deterministic

    with deterministic(p.train.num_threads):
        return [torch.from_numpy(masked_scores(model, inst.graphs[k]))
                for k in range(start, start + count)]


def _write_chunk(inst: Instances, start: int, enc, offsets: np.ndarray, schemas,
                 streams: dict) -> list:
    """Stream the rows of the encoded instances ``start`` .. (``enc``), one table per output
    for each run of instances up to a row group; returns their scenes."""
    first = inst.positions[start]
    chunk = inst.inputs.chunk(first, inst.positions[start + len(enc.nodes) - 1] + 1)
    schemas = {"nodes": schemas[0], "edges": schemas[1], "membership": schema.MEMBERSHIP}
    scenes, parts, rows = [], [], {"nodes": 0, "membership": 0}
    for i in range(len(enc.nodes)):
        k = start + i
        local = inst.positions[k] - first
        area_of = {a["hyperedge_id"]: a["area_label"] for a in chunk["areas"][local]}
        labels = [area_of.get(e["hyperedge_id"]) for e in chunk["hyperedges"][local]]
        columns, scene = instance_rows(
            inst, k, chunk["objects"][local], chunk["hyperedges"][local], labels,
            (enc.nodes[i], enc.hyperedges[i], enc.membership[i]), int(offsets[k]))
        parts.append(columns)
        scenes.append(scene)
        for name in rows:
            rows[name] += len(columns[name]["sample_id"])
        # a table at most about a row group (what the stream holds anyway), so a chunk of
        # large scenes (ALFRED's 180k memberships) is not converted at once
        if (i == len(enc.nodes) - 1 or rows["nodes"] >= EMBEDDING_ROW_GROUP
                or rows["membership"] >= MEMBERSHIP_ROW_GROUP):
            for name, table in _chunk_tables(parts, schemas).items():
                streams[name].write(table)
            parts, rows = [], {"nodes": 0, "membership": 0}
    return scenes


# ---------------------------------------------------------------- G_k: rule, projections, rows


def write_knowledge(inst: Instances, scenes: list, rule, projections, p: TriclParams,
                    node_file: Path, out_dir: Path, progress: bool) -> dict[str, int]:
    """Stream knowledge.parquet (samples.parquet's order, every sample: an empty G_k for one
    without objects), a chunk of instances at a time, w_i read back from ``node_file``;
    returns the refinement's counts."""
    counts = {"areas_before": 0, "areas_after": 0, "moved": 0, "merged": 0}
    reader = RowReader(node_file, "node_emb")
    done = 0  # sample positions below this have their knowledge row
    with ParquetStream(out_dir / "knowledge.parquet", schema.KNOWLEDGE,
                       KNOWLEDGE_ROW_GROUP) as out:
        for start in tqdm(range(0, len(scenes), CHUNK), desc="tricl-encode[knowledge]",
                          unit="chunk", disable=not progress):
            stop = min(len(scenes), start + CHUNK)
            first = inst.positions[start]
            objects = inst.inputs.objects.rows(first, inst.positions[stop - 1] + 1)
            for k in range(start, stop):
                out.write(empty_knowledge(inst, done, inst.positions[k]))
                done = inst.positions[k] + 1
                objs, sc = objects[inst.positions[k] - first], scenes[k]
                nodes = object_nodes(objs, inst.flags[k], p.text.readable_relations)
                row, result = knowledge_row(inst.sample_ids[k], nodes, sc,
                                            reader.take(sc.n_objects), rule, projections)
                out.write([row])
                counts["moved"] += result.n_moved
                counts["merged"] += result.n_merged
                counts["areas_before"] += len(sc.areas)
                counts["areas_after"] += len(result.areas)
        out.write(empty_knowledge(inst, done, len(inst.inputs.sample_ids)))
    return counts


def refine_knowledge(params: dict[str, Any], inst: Instances, scenes: list, p: TriclParams,
                     node_file: Path, out_dir: Path, progress: bool) -> dict:
    """G_k of every instance, refined by the rule chosen on the fit split (object-level area
    accuracy against the benchmark's reference rooms, out of fold by activity), written to
    knowledge.parquet; returns the metrics' knowledge block (counts, the choice's report and
    the rule's accuracy on every other split)."""
    from gala_core.scene.areas import AreaTaxonomy
    from gala_core.tricl.knowledge import refined_accuracy, select_rule

    taxonomy = AreaTaxonomy.from_cfg(section(params, "area_label").get("taxonomy"),
                                     "area_label")
    fit_split = p.train_splits[0]
    rule, report = select_rule([sc for sc, split in zip(scenes, inst.splits)
                                if split == fit_split], p.knowledge, taxonomy.covers)
    for split in sorted(set(inst.splits) - {fit_split}):
        report[split] = refined_accuracy([sc for sc, s in zip(scenes, inst.splits) if s == split],
                                         rule, taxonomy.covers)
    projections = fit_projections(inst, scenes, node_file, p)
    counts = write_knowledge(inst, scenes, rule, projections, p, node_file, out_dir, progress)
    return {**counts, "refinement": report}


# ---------------------------------------------------------------- probe
def text_encoder(p: TriclParams, out_dir: Path) -> Callable[[list[str]], np.ndarray]:
    """E_θ (``tricl.text_model``) through the stage's cache: MiniLM is loaded only when its
    table of these texts is not there already."""
    from gala_core.tricl.texts import CachedEncoder, model_fingerprint

    def load():  # not the process-wide shared_embedder: nothing else here needs the model
        from gala_core.embeddings import TextEmbedder

        return TextEmbedder(p.text_model).encode

    return CachedEncoder(out_dir / CACHE_DIR / "text_embeddings.npz",
                         lambda: model_fingerprint(p.text_model), load)


# a second process pays for its start (~2 s of imports) only when the probe is long: on
# ALFRED's ~130k nodes the text probe takes ~12 s, which training (one thread) then hides
BESIDE_TRAINING_MIN_NODES = 20_000


class TextProbe:
    """The room probe on the raw text features, started as soon as the instances are loaded:
    it reads nothing TriCL computes, so on a large set it runs in a second process (spawned:
    no torch or OpenMP state inherited) on the other core while TriCL trains on one. The
    same function on the same arrays with BLAS on one thread either way: the same figures.
    ``cache_file`` keeps them between runs (:func:`_cache_read`). ``splits`` and ``groups``:
    each node's split and activity, which the TriCL probe reads too."""

    def __init__(self, inst: Instances, p: TriclParams, cache_file: Path | None):
        node_inst = inst.node_instance()
        self.splits = np.asarray(inst.splits, dtype=object)[node_inst]
        self.groups = np.asarray(inst.activities, dtype=object)[node_inst]
        self.kw = probe_kwargs(p)
        self.args = (inst.table, np.concatenate(inst.graphs.node_ids), inst.node_rooms,
                     self.splits, self.groups, self.kw)
        self.cache_file = cache_file
        self.key = _text_probe_key(inst, self.args[1], self.kw)
        self.value = _cache_read(cache_file, self.key)
        self._pool = self._future = None
        if self.value is None and len(self.args[1]) >= BESIDE_TRAINING_MIN_NODES:
            import multiprocessing
            from concurrent.futures import ProcessPoolExecutor

            from gala_core.tricl.probe import text_probe

            self._pool = ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn"))
            self._future = self._pool.submit(text_probe, *self.args)

    def result(self) -> dict[str, dict]:
        if self.value is None:
            from gala_core.tricl.probe import text_probe

            if self._future is not None:
                try:
                    self.value = self._future.result()
                finally:
                    self._pool.shutdown()
            else:
                self.value = text_probe(*self.args)
            _cache_write(self.cache_file, self.key, self.value)
        return self.value


def probe_kwargs(p: TriclParams) -> dict:
    return {**p.probe, "fit_split": p.train_splits[0], "seed": p.train.seed}


def run_probes(inst: Instances, node_file: Path, text: TextProbe) -> dict[str, dict]:
    """The room probe on the TriCL node embeddings (read back from ``node_file``) and on the
    raw text embeddings (``text``, whose params and node splits both probes read): accuracy
    and chosen C per split, ``train_cv``'s fit size when capped."""
    from gala_core.tricl.probe import Features, probe_accuracy

    kw = text.kw
    tricl_probe = probe_accuracy(Features(scan=lambda: scan_column(node_file, "node_emb")),
                                 inst.node_rooms, text.splits, text.groups, **kw)
    text_probe = text.result()
    probe = {split: {"tricl": tricl_probe[split]["accuracy"],
                     "text": text_probe[split]["accuracy"], "n": tricl_probe[split]["n"],
                     "C_tricl": tricl_probe[split]["C"], "C_text": text_probe[split]["C"]}
             for split in tricl_probe}
    cv = f"{kw['fit_split']}_cv"
    if "fit_nodes" in tricl_probe[cv]:
        probe[cv]["fit_nodes"] = tricl_probe[cv]["fit_nodes"]
    return probe


def _text_probe_key(inst: Instances, node_ids: np.ndarray, kw: dict) -> str:
    """sha256 of everything the text probe reads: the text table and each node's row of it,
    rooms, splits and activities, the probe's params, its code and the libraries that fit it."""
    import hashlib
    import json
    from importlib.metadata import version

    import gala_core.tricl.probe as probe_module

    digest = hashlib.sha256()
    table = np.ascontiguousarray(inst.table)
    digest.update(f"{table.dtype} {table.shape}\n".encode())
    digest.update(table.tobytes())
    digest.update(np.ascontiguousarray(node_ids, dtype=np.int64).tobytes())
    digest.update(json.dumps([inst.node_rooms, inst.splits, inst.activities,
                              [len(ids) for ids in inst.graphs.node_ids], kw,
                              [version(lib) for lib in ("scikit-learn", "scipy", "numpy")]],
                             sort_keys=True).encode())
    digest.update(Path(probe_module.__file__).read_bytes())
    return digest.hexdigest()


def _cache_read(cache_file: Path | None, key: str) -> dict | None:
    """What :func:`_cache_write` stored under ``key`` in the JSON ``cache_file`` (one entry), or
    None: no file, another key, or a damaged file (a miss, rewritten after)."""
    import json

    if cache_file is not None and cache_file.is_file():
        try:
            stored = json.loads(cache_file.read_text(encoding="utf-8"))
            if isinstance(stored, dict) and stored.get("key") == key:
                return stored["value"]
        except (json.JSONDecodeError, UnicodeDecodeError, KeyError):
            pass
    return None


def _cache_write(cache_file: Path | None, key: str, value: dict) -> None:
    if cache_file is not None:
        write_json({"key": key, "value": value}, cache_file)


def _summarise(p: TriclParams, inst: Instances, metrics: dict, history: list,
               checkpoint_in, clock: _PhaseClock) -> None:
    probe, know = metrics["probe"], metrics["knowledge"]
    fit_split = p.train_splits[0]
    shown = ", ".join(f"{split} {v['tricl']} vs text {v['text']}" for split, v in probe.items()
                      if split != fit_split)
    notes = []
    if inst.missing_area:
        notes.append(f"{inst.missing_area} hyperedges without an area label (text "
                     f"{p.text.missing_area!r})")
    if inst.unscored:
        notes.append(f"{inst.unscored} attributes without a score (not flagged)")
    cv = probe.get(f"{fit_split}_cv", {})
    if "fit_nodes" in cv:
        notes.append(f"probe fit on {cv['fit_nodes']} of {cv['n']} {fit_split} nodes")
    trained_on = f"{metrics['instances']['trained_on']} {'+'.join(p.train_splits)} instances"
    source = (f"checkpoint {checkpoint_in}" if checkpoint_in is not None else
              f"untrained: the control, L at initialisation on {trained_on}"
              if p.train.untrained else f"{p.train.epochs} epochs on {trained_on}")
    final = (f", final L {history[-1]['loss']:.4f}" if history else "")
    summary("tricl-encode", f"{len(inst.sample_ids)} instances encoded ({source}{final}); room "
                            f"probe {shown or 'n/a'}; G_k: {know['areas_before']} -> "
                            f"{know['areas_after']} areas, {know['moved']} nodes moved, "
                            f"{know['merged']} areas merged; object area accuracy "
                            f"{_accuracy_text(know)}"
                            + (f"; {'; '.join(notes)}" if notes else "")
                            + f" ({clock.text(len(history))})")


def _accuracy_text(gk: dict) -> str:
    fit = gk["refinement"]["fit"]
    others = [f"{split} {v['before']} -> {v['after']}" for split, v in gk["refinement"].items()
              if isinstance(v, dict) and "after" in v]
    return (f"train {fit['before']} -> {fit['after_oof']} (out of fold)"
            + (f", {', '.join(others)}" if others else ""))


def _peak_rss_mb() -> float:
    """The process's peak resident set so far, in MB (ru_maxrss: KB on Linux, bytes on macOS)."""
    import resource
    import sys

    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / (1 << 20) if sys.platform == "darwin" else peak / 1024


class _PhaseClock:
    """Wall and CPU seconds of the stage's phases and the peak RSS at each phase's end (the
    phase where it rises is where the peak comes from), for its summary line (not an
    artifact)."""

    def __init__(self):
        self.phases: dict[str, tuple[float, float, float]] = {}
        self._last = (time.perf_counter(), time.process_time())
        self.start_rss = _peak_rss_mb()

    def mark(self, name: str) -> None:
        now = (time.perf_counter(), time.process_time())
        self.phases[name] = (now[0] - self._last[0], now[1] - self._last[1], _peak_rss_mb())
        self._last = now

    def text(self, epochs: int) -> str:
        """'12.0s wall, 11.0s CPU, peak RSS 1.2 GB (0.3 GB at start): load 2.1s (2.0s CPU,
        peak 1.0 GB), train 8.0s (7.9s CPU, 4.0s CPU/epoch, peak 1.2 GB), ...'."""
        wall = sum(w for w, _, _ in self.phases.values())
        cpu = sum(c for _, c, _ in self.phases.values())
        peak = max([self.start_rss] + [r for _, _, r in self.phases.values()])
        parts = []
        for name, (w, c, rss) in self.phases.items():
            per = f", {c / epochs:.1f}s CPU/epoch" if name == "train" and epochs else ""
            parts.append(f"{name} {w:.1f}s ({c:.1f}s CPU{per}, peak {rss / 1024:.2f} GB)")
        return (f"{wall:.1f}s wall, {cpu:.1f}s CPU, peak RSS {peak / 1024:.2f} GB "
                f"({self.start_rss / 1024:.2f} GB at start): " + ", ".join(parts))


def tricl_encode(params: dict[str, Any], objects_path: str | Path, hyperedges_path: str | Path,
                 incidence_path: str | Path, areas_path: str | Path, scores_path: str | Path,
                 samples_path: str | Path, out_dir: str | Path, metrics_out: str | Path | None,
                 checkpoint_in: str | Path | None = None,
                 embed: Callable[[list[str]], np.ndarray] | None = None,
                 progress: bool = True) -> dict:
    """Run the stage (module docstring); ``embed`` replaces E_θ (tests pass a small one)."""
    clock = _PhaseClock()
    p = tricl_params(params)
    out_dir = Path(out_dir)
    clock.mark("imports")  # tricl_params imported torch and PyG: ~1 GB before any data
    if embed is None:
        embed = text_encoder(p, out_dir)
    inst = load_instances(p.text, objects_path, hyperedges_path, incidence_path, areas_path,
                          scores_path, samples_path, embed, progress=progress,
                          rooms=sample_rooms)
    clock.mark("load")
    text_probe = TextProbe(inst, p, out_dir / CACHE_DIR / "text_probe.json")
    model, history, train_idx = train_or_load(p, inst, out_dir, checkpoint_in, progress)
    clock.mark("train")
    scenes = write_outputs(model, inst, p, out_dir, progress)
    clock.mark("outputs")
    node_file = out_dir / "node_embeddings.parquet"
    knowledge = refine_knowledge(params, inst, scenes, p, node_file, out_dir, progress)
    del scenes
    clock.mark("knowledge")
    probe = run_probes(inst, node_file, text_probe)
    clock.mark("probe")
    metrics = {
        "probe": probe,
        "loss": {k: round(v, 6) for k, v in (history[-1] if history else {}).items()},
        "knowledge": knowledge,
        "instances": {"encoded": len(inst.sample_ids), "trained_on": len(train_idx)
                      if checkpoint_in is None else 0},
    }
    if metrics_out:
        write_json(metrics, metrics_out)
    _summarise(p, inst, metrics, history, checkpoint_in, clock)
    return metrics

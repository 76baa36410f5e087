"""Stage tricl-encode: Step 1's labelled hypergraphs -> TriCL embeddings, membership scores,
the refined knowledge G_k and the room probe.

Reads objects, hyperedges, incidence (Step 1), areas (z_j) and attribute scores (r_j), and
samples (splits; BDDL only for the probe's reference rooms). Trains TriCL on the instances of
``tricl.train_splits`` (or loads a checkpoint trained with the same params), encodes every
instance, and writes under ``out_dir``: ``node_embeddings.parquet``,
``hyperedge_embeddings.parquet``, ``membership.parquet``, ``knowledge.parquet``,
``encoder.pt`` and the dvclive log ``live/`` (one curve per loss term).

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
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pyarrow as pa
from tqdm import tqdm

from gala_core.config import require, section
from gala_core.data import schema
from gala_core.data.io import ParquetStream, read_table, write_json
from gala_core.errors import ConfigError, GalaError
from gala_core.pipeline.common import summary

if TYPE_CHECKING:
    from gala_core.tricl.texts import TextParams

DEFAULT_TEXT_MODEL = "all-MiniLM-L6-v2"
# instances per chunk: the encoder's batch, and what the load and output passes hold at once
CHUNK = 256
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
SAMPLE_COLUMNS = ("sample_id", "split", "activity", "dataset", "bddl_ok", "bddl", "bddl_path",
                  "meta_json")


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


@dataclass
class Grouped:
    """An input table with its rows grouped by sample, in samples.parquet's order (rows of a
    sample keep their file order): sample position p owns rows ``offsets[p]:offsets[p + 1]``."""

    table: pa.Table
    offsets: np.ndarray

    @classmethod
    def of(cls, table: pa.Table, sample_ids: pa.Array) -> tuple[Grouped, list[str]]:
        """The grouped table and the sample ids of its rows that samples.parquet lacks (those
        rows are left out), sorted."""
        import pyarrow.compute as pc

        codes = pc.index_in(table["sample_id"], value_set=sample_ids).fill_null(-1).to_numpy()
        order = np.argsort(codes, kind="stable")
        unknown = order[codes[order] < 0]
        order = order[codes[order] >= 0]
        offsets = np.searchsorted(codes[order], np.arange(len(sample_ids) + 1))
        missing = sorted(set(table["sample_id"].take(pa.array(unknown)).to_pylist()))
        return cls(table.take(pa.array(order)), offsets), missing

    def rows(self, first: int, last: int) -> list[list[dict]]:
        """The rows of sample positions ``first`` .. ``last - 1``, one list per sample."""
        lo, hi = int(self.offsets[first]), int(self.offsets[last])
        rows = self.table.slice(lo, hi - lo).to_pylist()
        return [rows[self.offsets[p] - lo:self.offsets[p + 1] - lo] for p in range(first, last)]


@dataclass
class Inputs:
    """Step 1's artifacts the output pass reads again, columnar and grouped by sample
    (incidence and scores are read by the load pass only, samples a chunk at a time)."""

    sample_ids: list[str]
    objects: Grouped
    hyperedges: Grouped
    areas: Grouped

    def chunk(self, first: int, last: int) -> dict[str, list[list[dict]]]:
        return {name: getattr(self, name).rows(first, last)
                for name in ("objects", "hyperedges", "areas")}


def read_inputs(objects_path, hyperedges_path, areas_path, samples_path) -> Inputs:
    ids = read_table(samples_path, schema.SAMPLES, ["sample_id"]).column("sample_id")
    ids = ids.combine_chunks()
    objects, unknown = Grouped.of(read_table(objects_path, schema.OBJECTS, [
        "sample_id", "object_id", "label", "attributes"]), ids)
    if unknown:
        raise GalaError(f"objects of sample {unknown[0]!r} that samples.parquet does not list "
                        "(rerun prepare and detect on the same dataset)", path=objects_path)
    hyperedges = _grouped(hyperedges_path, schema.HYPEREDGES, ["sample_id", "hyperedge_id"], ids)
    areas = _grouped(areas_path, schema.AREAS, ["sample_id", "hyperedge_id", "area_label"], ids)
    return Inputs(ids.to_pylist(), objects, hyperedges, areas)


def _grouped(path, sch: pa.Schema, columns: list[str], ids: pa.Array) -> Grouped:
    return Grouped.of(read_table(path, sch, columns), ids)[0]


def sample_batches(samples_path, batch_rows: int):
    """samples.parquet's :data:`SAMPLE_COLUMNS` as row dicts, ``batch_rows`` rows at a time,
    in file order (the BDDL and ALFRED's metadata are large: never all at once)."""
    import pyarrow.parquet as pq

    missing = [c for c in SAMPLE_COLUMNS if c not in pq.read_schema(samples_path).names]
    if missing:
        raise GalaError(f"artifact lacks columns {missing}; rerun the stage that writes it",
                        path=samples_path)
    rows: list[dict] = []
    for batch in pq.ParquetFile(samples_path).iter_batches(batch_size=batch_rows,
                                                           columns=list(SAMPLE_COLUMNS)):
        rows += batch.to_pylist()  # Parquet may cut batches short: re-cut them exactly
        while len(rows) >= batch_rows:
            yield rows[:batch_rows]
            rows = rows[batch_rows:]
    if rows:
        yield rows


@dataclass
class Instances:
    """Every instance with objects, ready for TriCL, in samples.parquet's order: per instance
    its sample position, id, split and activity, its graph (``graphs``: node and hyperedge text
    ids into ``texts`` / ``table``, incidence pairs) and the counterfactual flag of each of its
    objects' attributes (flattened); per node its reference room (``node_rooms``)."""

    inputs: Inputs
    positions: list[int]
    sample_ids: list[str]
    splits: list[str]
    activities: list[str]
    flags: list[np.ndarray]
    node_rooms: list[str | None]
    texts: list[str]
    graphs: Any  # IndexedGraphs
    in_dim: int
    missing_area: int
    unscored: int

    @property
    def table(self) -> np.ndarray:
        return self.graphs.table

    def node_instance(self) -> np.ndarray:
        """The instance index of every node, in node order."""
        sizes = [len(ids) for ids in self.graphs.node_ids]
        return np.repeat(np.arange(len(sizes)), sizes)

    def node_offsets(self) -> np.ndarray:
        """The first node row of every instance (and the number of nodes, last)."""
        return np.concatenate([[0], np.cumsum([len(ids) for ids in self.graphs.node_ids])])


def _instance(sid: str, objs: list[dict], edges: list[dict], incidence: list[dict],
              areas: list[dict], scores: list[dict], text_p: TextParams, text_id: dict,
              incidence_path) -> dict:
    """One instance's text ids, pairs, flags and counts (texts get ids in ``text_id``)."""
    from gala_core.tricl.texts import hyperedge_text, is_counterfactual, node_text

    row = {o["object_id"]: i for i, o in enumerate(objs)}
    col = {e["hyperedge_id"]: j for j, e in enumerate(edges)}
    pairs = set()
    for inc in incidence:
        if inc["object_id"] not in row or inc["hyperedge_id"] not in col:
            raise GalaError(f"incidence row ({inc['object_id']}, {inc['hyperedge_id']}) of "
                            f"sample {sid!r} names an object or hyperedge that objects / "
                            "hyperedges.parquet lack (rerun cluster)", path=incidence_path)
        if inc["weight"] != 0:
            pairs.add((row[inc["object_id"]], col[inc["hyperedge_id"]]))
    area_of = {a["hyperedge_id"]: a["area_label"] for a in areas}
    labels = [area_of.get(e["hyperedge_id"]) for e in edges]
    score_of: dict[str, dict[str, float | None]] = {}
    for r in scores:
        score_of.setdefault(r["object_id"], {})[r["attribute"]] = r["r"]
    per_object = [score_of.get(o["object_id"], {}) for o in objs]
    texts = [node_text(o["label"], o["attributes"], sc, text_p)
             for o, sc in zip(objs, per_object)]
    texts += [hyperedge_text(lab, text_p) for lab in labels]
    ids = np.array([text_id.setdefault(t, len(text_id)) for t in texts], dtype=np.int64)
    flags = np.array([is_counterfactual(sc.get(a), text_p.counterfactual_threshold)
                      for o, sc in zip(objs, per_object) for a in o["attributes"]], dtype=bool)
    return {"node_ids": ids[:len(objs)], "edge_ids": ids[len(objs):],
            "pairs": np.array(sorted(pairs), dtype=np.int64).reshape(-1, 2), "flags": flags,
            "missing_area": sum(lab is None for lab in labels),
            "unscored": sum(a not in sc for o, sc in zip(objs, per_object)
                            for a in o["attributes"])}


def load_instances(text_p: TextParams, objects_path: str | Path, hyperedges_path: str | Path,
                   incidence_path: str | Path, areas_path: str | Path, scores_path: str | Path,
                   samples_path: str | Path, embed: Callable[[list[str]], np.ndarray],
                   progress: bool = False) -> Instances:
    """Read Step 1's hypergraphs with their area labels and scores, build the node texts c_i and
    hyperedge texts z_j (``text_p``: :class:`~gala_core.tricl.texts.TextParams`), encode each
    distinct text once with ``embed`` and index one graph per instance into that table."""
    from gala_core.tricl.train import IndexedGraphs

    inputs = read_inputs(objects_path, hyperedges_path, areas_path, samples_path)
    ids = pa.array(inputs.sample_ids, pa.string())
    extra = {"incidence": _grouped(incidence_path, schema.INCIDENCE,
                                   ["sample_id", "object_id", "hyperedge_id", "weight"], ids),
             "scores": _grouped(scores_path, schema.ATTRIBUTE_SCORES,
                                ["sample_id", "object_id", "attribute", "r"], ids)}
    text_id: dict[str, int] = {}
    parts: dict[str, list] = {k: [] for k in ("positions", "sample_ids", "splits", "activities",
                                              "node_ids", "edge_ids", "pairs", "flags",
                                              "node_rooms")}
    counts = {"missing_area": 0, "unscored": 0}
    n = len(inputs.sample_ids)
    batches = sample_batches(samples_path, CHUNK)
    for first in tqdm(range(0, n, CHUNK), desc="tricl-encode[load]", unit="chunk",
                      disable=not progress):
        last = min(n, first + CHUNK)
        chunk = {**inputs.chunk(first, last),
                 **{name: g.rows(first, last) for name, g in extra.items()}}
        for k, sample in enumerate(next(batches)):
            objs = chunk["objects"][k]
            if not objs:
                continue  # no objects: an empty G_k, no graph
            inst = _instance(sample["sample_id"], objs, *(chunk[name][k] for name in (
                "hyperedges", "incidence", "areas", "scores")), text_p, text_id, incidence_path)
            by_name, scene = sample_rooms(sample)
            parts["node_rooms"] += [by_name[o["object_id"]] if o["object_id"] in by_name
                                    else scene for o in objs]
            for key, value in (("positions", first + k), ("sample_ids", sample["sample_id"]),
                               ("splits", sample["split"]), ("activities", sample["activity"])):
                parts[key].append(value)
            for key in ("node_ids", "edge_ids", "pairs", "flags"):
                parts[key].append(inst[key])
            for key in counts:
                counts[key] += inst[key]
    del extra
    pa.default_memory_pool().release_unused()  # Arrow's pool keeps freed pages
    texts, table = _embed_texts(text_id, embed, objects_path)
    remap = np.empty(len(text_id), dtype=np.int64)  # first-seen id -> sorted position
    remap[[text_id[t] for t in texts]] = np.arange(len(texts))
    graphs = IndexedGraphs(table, [remap[i] for i in parts["node_ids"]],
                           [remap[i] for i in parts["edge_ids"]], parts["pairs"])
    return Instances(inputs, parts["positions"], parts["sample_ids"], parts["splits"],
                     parts["activities"], parts["flags"], parts["node_rooms"], texts, graphs,
                     int(table.shape[1]), counts["missing_area"], counts["unscored"])


def _embed_texts(text_id: dict[str, int], embed: Callable[[list[str]], np.ndarray],
                 objects_path) -> tuple[list[str], np.ndarray]:
    """The distinct texts, sorted, and their E_θ rows (float32), ``embed`` called once."""
    from gala_core.tricl.texts import encode_distinct

    texts = sorted(text_id)
    table = encode_distinct(texts, embed) if texts else np.zeros((0, 0), np.float32)
    if table.ndim != 2 or table.shape[0] == 0 or table.shape[1] == 0:
        raise GalaError("no objects to encode (run detect and cluster first)", path=objects_path)
    return texts, np.ascontiguousarray(table)


@dataclass
class StageParams:
    """The stage's reading of the ``tricl`` section."""

    cfg: dict
    text: Any  # TextParams
    train: Any  # TrainParams
    knowledge: Any  # KnowledgeParams
    probe: dict
    train_splits: list[str]
    text_model: str | None
    planner_dim: int  # the planner's projections of w_i and d_j (tricl.planner_dim)
    planner_fit_rows: int  # at most this many rows in each projection's fit (0: no cap)

    def width(self, in_dim: int) -> int:
        """w_i's and d_j's width downstream: the encoder's, with its own text input beside it
        under ``tricl.text_residual``."""
        return self.train.hidden_dim + (in_dim if self.train.text_residual else 0)


def stage_params(params: dict[str, Any]) -> StageParams:
    from gala_core.tricl.knowledge import KnowledgeParams
    from gala_core.tricl.texts import TextParams
    from gala_core.tricl.train import TrainParams

    cfg = section(params, "tricl")
    probe_cfg = cfg.get("probe") or {}
    probe = {"C": require(probe_cfg, "C", list, "tricl.probe"),
             "folds": require(probe_cfg, "folds", int, "tricl.probe"),
             "max_iter": require(probe_cfg, "max_iter", int, "tricl.probe"),
             "max_fit_nodes": require(probe_cfg, "max_fit_nodes", int, "tricl.probe")}
    if probe["max_fit_nodes"] < 0:
        raise ConfigError("tricl.probe.max_fit_nodes must be >= 0 (0: no cap)",
                          path="params.yaml")
    train_splits = require(cfg, "train_splits", (list, str), "tricl")
    if isinstance(train_splits, str):
        train_splits = [train_splits]
    if not isinstance(train_splits, list) or not train_splits:
        raise ConfigError(f"tricl.train_splits must be a non-empty list of splits, got "
                          f"{train_splits!r}", path="params.yaml")
    planner_dim = require(cfg, "planner_dim", int, "tricl")
    fit_rows = require(cfg, "planner_fit_rows", int, "tricl")
    if planner_dim < 1 or fit_rows < 0:
        raise ConfigError(f"tricl.planner_dim must be >= 1 and tricl.planner_fit_rows >= 0 "
                          f"(0: no cap), got {planner_dim} and {fit_rows}", path="params.yaml")
    return StageParams(cfg, TextParams.from_dict(cfg.get("texts") or {}),
                       TrainParams.from_dict(cfg),
                       KnowledgeParams.from_dict(cfg.get("knowledge") or {}), probe,
                       train_splits, cfg.get("text_model") or None, planner_dim, fit_rows)


def train_or_load(p: StageParams, inst: Instances, out_dir: Path,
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

        graphs = _Subset(inst.graphs, train_idx)
        model, history = train(graphs, inst.in_dim, p.train, log_epoch=log_epoch,
                               progress=progress)
    save_checkpoint(model, ckpt_params, out_dir / "encoder.pt")
    return model, history, train_idx


class _Subset:
    """``graphs[k]`` for the indices ``index``, read lazily (a list of graphs would hold every
    training graph's features at once)."""

    def __init__(self, graphs, index: list[int]):
        self.graphs, self.index = graphs, index

    def __len__(self) -> int:
        return len(self.index)

    def __getitem__(self, k: int):
        return self.graphs[self.index[k]]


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


def write_outputs(model, inst: Instances, p: StageParams, out_dir: Path, progress: bool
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
            scenes += _write_chunk(inst, start, enc, offsets, schemas, streams)
            pa.default_memory_pool().release_unused()  # Arrow's pool keeps freed pages
            bar.update(len(enc.nodes))
    bar.close()
    return scenes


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
def _no_features() -> dict:
    """The per-object columns of a G_k without objects."""
    return {"object_ids": [], "object_areas": [], "membership": [], "preferred_area": [],
            "preferred_score": [], "node_features": [], "area_features": []}


def _empty_knowledge(inst: Instances, first: int, last: int) -> list[dict]:
    """Knowledge rows of the sample positions ``first`` .. ``last - 1``, which have no objects
    (excluded upstream): an empty G_k each."""
    from gala_core.tricl.knowledge import to_xml

    rows = []
    for sid in inst.inputs.sample_ids[first:last]:
        empty = to_xml(sid, [], [])
        rows.append({"sample_id": sid, "hypergraph_xml": empty, "knowledge_xml": empty,
                     "n_areas": 0, "n_moved": 0, "n_merged": 0, **_no_features()})
    return rows


class _Projection:
    """A fitted PCA whose output is always ``dim`` wide: a fit split with fewer nodes or
    hyperedges than ``dim`` (a handful of detections) leaves the trailing columns zero, so the
    planner's feature block keeps the width ``tricl.planner_dim`` promises (all zero when there
    was nothing to fit)."""

    def __init__(self, pca, dim: int):
        self.pca, self.dim = pca, dim

    def transform(self, x: np.ndarray) -> np.ndarray:
        out = np.zeros((x.shape[0], self.dim))
        if x.shape[0] and self.pca is not None:
            out[:, :self.pca.n_components_] = self.pca.transform(x.astype(np.float64))
        return out


def fit_projection(rows: np.ndarray, dim: int) -> _Projection:
    """The PCA of ``rows`` (float64), at most ``dim`` components, as a ``dim``-wide
    :class:`_Projection`."""
    from sklearn.decomposition import PCA

    if rows.shape[0] == 0:
        return _Projection(None, dim)
    width = max(1, min(dim, rows.shape[0], rows.shape[1]))
    return _Projection(PCA(n_components=width, svd_solver="full").fit(rows), dim)


def _edge_blocks(scenes: list):
    """(first row, d_j block) of every instance's hyperedges, in hyperedge order."""
    first = 0
    for sc in scenes:
        yield first, sc.hyperedge_emb
        first += len(sc.areas)


def fit_mask(splits: list[str], train_splits: list[str]) -> np.ndarray:
    """Which instances the planner's projections fit on: those of ``train_splits[0]``; when it
    has none, those of every ``tricl.train_splits`` split (what TriCL itself may see), never a
    split TriCL was not trained on (an empty train split must not fit the PCA on val).

    Raises:
        ConfigError: when no instance is in any of ``train_splits``.
    """
    fit = np.array([split == train_splits[0] for split in splits], dtype=bool)
    if not fit.any():
        fit = np.array([split in train_splits for split in splits], dtype=bool)
    if not fit.any():
        raise ConfigError(f"no instances in tricl.train_splits {train_splits} to fit the "
                          f"planner's projections on (splits present: {sorted(set(splits))})",
                          path="params.yaml")
    return fit


def _projections(inst: Instances, scenes: list, node_file: Path, p: StageParams
                 ) -> tuple[_Projection, _Projection]:
    """PCA of the node embeddings w_i (read back from ``node_file``) and of the hyperedge
    embeddings d_j, each fitted on the instances of :func:`fit_mask`, on at most ``tricl.planner_fit_rows`` rows (a seeded sample, as the probe's cap): how
    TriCL's outputs reach the tiny planner (``tricl.planner_dim`` wide)."""
    from gala_core.tricl.probe import Features, fit_subset

    fit = fit_mask(inst.splits, p.train_splits)
    node_rows = np.flatnonzero(fit[inst.node_instance()])
    edge_rows = np.flatnonzero(np.repeat(fit, [len(sc.areas) for sc in scenes]))
    out = []
    for features, rows in ((Features(scan=lambda: _scan_column(node_file, "node_emb")),
                            node_rows),
                           (Features(scan=lambda: _edge_blocks(scenes)), edge_rows)):
        sample = fit_subset(rows, p.planner_fit_rows, p.train.seed)
        out.append(fit_projection(features.take(sample) if len(sample) else np.zeros((0, 0)),
                                  p.planner_dim))
    return out[0], out[1]


class _RowReader:
    """The rows of a fixed-size list column of a Parquet file in order, ``take(n)`` at a time
    (one batch of the file held at once)."""

    def __init__(self, path: Path, column: str):
        self._blocks = _scan_column(path, column)
        self._rest: np.ndarray | None = None

    def take(self, n: int) -> np.ndarray:
        parts, have = [], 0
        while have < n:
            if self._rest is None or not len(self._rest):
                self._rest = next(self._blocks)[1]
            part = self._rest[:n - have]
            self._rest = self._rest[n - have:]
            parts.append(part)
            have += len(part)
        return np.concatenate(parts) if parts else np.zeros((0, 0), np.float32)


def _object_nodes(objs: list[dict], flags: np.ndarray, readable: bool) -> list:
    """The XML's object nodes: each attribute readable, with its counterfactual flag."""
    from gala_core.tricl.knowledge import ObjectNode
    from gala_core.tricl.texts import readable_attribute

    nodes, f = [], 0
    for o in objs:
        attrs = o["attributes"]
        nodes.append(ObjectNode(o["object_id"], o["label"], tuple(
            (readable_attribute(a, readable), bool(flag))
            for a, flag in zip(attrs, flags[f:f + len(attrs)]))))
        f += len(attrs)
    return nodes


def knowledge_row(sid: str, nodes: list, sc, w: np.ndarray, rule,
                  projections: tuple[_Projection, _Projection]) -> tuple[dict, Any]:
    """One instance's knowledge row (its XML before and after refinement, G_k's with D's
    memberships, and per object the features the tiny planner reads) and its refinement."""
    from gala_core.tricl.knowledge import memberships, refine, to_xml

    node_pca, edge_pca = projections
    dim = node_pca.dim
    result = refine(sc.n_objects, sc.areas, sc.scores, sc.hyperedge_emb, rule)
    member = memberships(sc.n_objects, result.areas, sc.scores)
    area_of = {i: a for a in result.areas for i in a.members}
    node_f = node_pca.transform(w)
    edge_f = edge_pca.transform(sc.hyperedge_emb)  # (0, dim) for an instance without areas
    features = {"object_ids": [node.object_id for node in nodes],
                "object_areas": [area_of[i].area_id if i in area_of else None
                                 for i in range(sc.n_objects)],
                "membership": [m.own if m else None for m in member],
                "preferred_area": [m.preferred if m else None for m in member],
                "preferred_score": [m.preferred_score if m else None for m in member],
                "node_features": np.round(node_f, 5).astype(np.float32).tolist(),
                "area_features": [np.round(edge_f[area_of[i].parts].mean(axis=0), 5)
                                  .astype(np.float32).tolist() if i in area_of else [0.0] * dim
                                  for i in range(sc.n_objects)]}
    row = {"sample_id": sid, "hypergraph_xml": to_xml(sid, nodes, sc.areas),
           "knowledge_xml": to_xml(sid, nodes, result.areas, member),
           "n_areas": len(result.areas), "n_moved": result.n_moved,
           "n_merged": result.n_merged, **features}
    return row, result


def write_knowledge(inst: Instances, scenes: list, rule, projections, p: StageParams,
                    node_file: Path, out_dir: Path, progress: bool) -> dict[str, int]:
    """Stream knowledge.parquet (samples.parquet's order, every sample: an empty G_k for one
    without objects), a chunk of instances at a time, w_i read back from ``node_file``;
    returns the refinement's counts."""
    counts = {"areas_before": 0, "areas_after": 0, "moved": 0, "merged": 0}
    reader = _RowReader(node_file, "node_emb")
    done = 0  # sample positions below this have their knowledge row
    with ParquetStream(out_dir / "knowledge.parquet", schema.KNOWLEDGE,
                       KNOWLEDGE_ROW_GROUP) as out:
        for start in tqdm(range(0, len(scenes), CHUNK), desc="tricl-encode[knowledge]",
                          unit="chunk", disable=not progress):
            stop = min(len(scenes), start + CHUNK)
            first = inst.positions[start]
            objects = inst.inputs.objects.rows(first, inst.positions[stop - 1] + 1)
            for k in range(start, stop):
                out.write(_empty_knowledge(inst, done, inst.positions[k]))
                done = inst.positions[k] + 1
                objs, sc = objects[inst.positions[k] - first], scenes[k]
                nodes = _object_nodes(objs, inst.flags[k], p.text.readable_relations)
                row, result = knowledge_row(inst.sample_ids[k], nodes, sc,
                                            reader.take(sc.n_objects), rule, projections)
                out.write([row])
                counts["moved"] += result.n_moved
                counts["merged"] += result.n_merged
                counts["areas_before"] += len(sc.areas)
                counts["areas_after"] += len(result.areas)
        out.write(_empty_knowledge(inst, done, len(inst.inputs.sample_ids)))
    return counts


def refine_knowledge(params: dict[str, Any], inst: Instances, scenes: list, p: StageParams,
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
    projections = _projections(inst, scenes, node_file, p)
    counts = write_knowledge(inst, scenes, rule, projections, p, node_file, out_dir, progress)
    return {**counts, "refinement": report}


# ---------------------------------------------------------------- probe
class _Rows:
    """Rows ``ids[index]`` of ``table``: a node's text features without a per-node copy."""

    def __init__(self, table: np.ndarray, ids: np.ndarray):
        self.table, self.ids = table, ids

    def __getitem__(self, index: np.ndarray) -> np.ndarray:
        return self.table[self.ids[index]]


def _scan_column(path: Path, column: str, batch_rows: int = 16384):
    """(first row, float32 block) of a fixed-size list column, one batch at a time."""
    import pyarrow.parquet as pq

    first = 0
    for batch in pq.ParquetFile(path).iter_batches(batch_size=batch_rows, columns=[column]):
        values = batch.column(0)
        block = values.flatten().to_numpy().reshape(len(values), -1)
        yield first, block
        first += len(values)


def text_encoder(p: StageParams, out_dir: Path) -> Callable[[list[str]], np.ndarray]:
    """E_θ (``tricl.text_model``) through the stage's cache: MiniLM is loaded only when its
    table of these texts is not there already."""
    from gala_core.tricl.texts import CachedEncoder, model_fingerprint

    def load():  # not the process-wide shared_embedder: nothing else here needs the model
        from gala_core.embeddings import TextEmbedder

        return TextEmbedder(p.text_model).encode

    return CachedEncoder(out_dir / CACHE_DIR / "text_embeddings.npz",
                         lambda: model_fingerprint(p.text_model), load)


def run_probes(inst: Instances, node_file: Path, p: StageParams,
               cache_file: Path | None = None) -> dict[str, dict]:
    """The room probe on the TriCL node embeddings (read back from ``node_file``) and on the
    raw text embeddings: accuracy and chosen C per split, ``train_cv``'s fit size when capped.
    The text probe does not depend on TriCL: ``cache_file`` keeps it between runs."""
    from gala_core.tricl.probe import Features, probe_accuracy

    node_inst = inst.node_instance()
    splits = np.asarray(inst.splits, dtype=object)[node_inst]
    groups = np.asarray(inst.activities, dtype=object)[node_inst]
    kw = {**p.probe, "fit_split": p.train_splits[0], "seed": p.train.seed}
    node_ids = np.concatenate(inst.graphs.node_ids)
    tricl_probe = probe_accuracy(Features(scan=lambda: _scan_column(node_file, "node_emb")),
                                 inst.node_rooms, splits, groups, **kw)
    text_probe = _cached(cache_file, _text_probe_key(inst, node_ids, kw), lambda: probe_accuracy(
        Features(_Rows(inst.table, node_ids)), inst.node_rooms, splits, groups, **kw))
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


def _cached(cache_file: Path | None, key: str, compute: Callable[[], dict]) -> dict:
    """``compute()``, or what it returned before under ``key`` in the JSON ``cache_file``
    (one entry; a damaged or stale file is a miss, then rewritten)."""
    import json

    if cache_file is not None and cache_file.is_file():
        try:
            stored = json.loads(cache_file.read_text(encoding="utf-8"))
            if isinstance(stored, dict) and stored.get("key") == key:
                return stored["value"]
        except (json.JSONDecodeError, UnicodeDecodeError, KeyError):
            pass
    value = compute()
    if cache_file is not None:
        write_json({"key": key, "value": value}, cache_file)
    return value


def _summarise(p: StageParams, inst: Instances, metrics: dict, history: list,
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
    p = stage_params(params)
    out_dir = Path(out_dir)
    clock.mark("imports")  # stage_params imported torch and PyG: ~1 GB before any data
    if embed is None:
        embed = text_encoder(p, out_dir)
    inst = load_instances(p.text, objects_path, hyperedges_path, incidence_path, areas_path,
                          scores_path, samples_path, embed, progress=progress)
    clock.mark("load")
    model, history, train_idx = train_or_load(p, inst, out_dir, checkpoint_in, progress)
    clock.mark("train")
    scenes = write_outputs(model, inst, p, out_dir, progress)
    clock.mark("outputs")
    node_file = out_dir / "node_embeddings.parquet"
    knowledge = refine_knowledge(params, inst, scenes, p, node_file, out_dir, progress)
    del scenes
    clock.mark("knowledge")
    probe = run_probes(inst, node_file, p, out_dir / CACHE_DIR / "text_probe.json")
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
